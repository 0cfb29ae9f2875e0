//! Figure 4 extended with the methods beyond the paper: LPAL (the dual LP of Sec. 6),
//! MWAL and maximum-entropy IRL, against the number `m` of expert trajectories; and
//! the wall time per run of all five IRL methods on one 128x128 instance.
//!
//! The setup is [`fig4`](crate::fig4)'s, field for field ([`Fig4MethodsConfig::base`]
//! is a [`Fig4Config`]): the same instances (true weights from [`run_seed`]`(seed,
//! i)`), the same optimal expert, the same nested samples of `max(m_values)`
//! trajectories of `horizon` steps, so that these curves and those of
//! [`fig4::run`](crate::fig4::run) describe the same runs (the `expert` curve is
//! recorded here too, by the sparse LU, and equals fig4's within `1e-12 max|w*|`: fig4
//! scores it by the multigrid). For each `m` the three methods learn from
//! `mu_hat_E` (Eq. 5) on all 64 macrocell features (footnote 7's `w*` is in the
//! simplex, as LPAL and MWAL assume), and the performance `(1 - gamma) w* . mu` of
//! their output is recorded exactly (Eq. 4): LPAL's policy, MWAL's uniform mixture,
//! MaxEnt's soft-optimal policy.
//!
//! MWAL runs [`Fig4MethodsConfig::mwal_iterations`] iterations rather than its
//! paper's `T` (about `2e7` here), and MaxEnt at most
//! [`Fig4MethodsConfig::maxent_iterations`] gradient steps, stopping at the same
//! `(1 - gamma) t <= scaled_epsilon` as the projection runs of Figure 4.

use std::time::Instant;

use envs_gridworld::{Gridworld, GridworldConfig};
use irl::{BeyondOutcome, LpalConfig, MaxEntConfig, Method, MwalConfig};
use mdp_core::{Features, TabularMdp, dot};
use rand::SeedableRng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::fig4::{Fig4Config, Fig4Row};
use crate::{ExperimentError, Result, mean_stderr, run_seed};

/// The curve names, in the order of [`Fig4MethodsPoint::values`].
pub const METHODS: [&str; 4] = ["expert", "lpal", "mwal", "maxent"];

/// The parameters of the extended Figure 4.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Fig4MethodsConfig {
    /// The instances, samples and stopping rule of Figure 4.
    pub base: Fig4Config,
    /// MWAL's `T` (its paper's would be about `2e7`).
    pub mwal_iterations: usize,
    /// MaxEnt's most gradient steps.
    pub maxent_iterations: usize,
}

impl Fig4MethodsConfig {
    /// [`Fig4Config::paper`], MWAL with 100 iterations, MaxEnt with at most 100 steps.
    pub fn paper() -> Self {
        Self { base: Fig4Config::paper(), mwal_iterations: 100, maxent_iterations: 100 }
    }

    /// [`Fig4Config::quick`], MWAL with 30 iterations, MaxEnt with at most 30 steps.
    pub fn quick() -> Self {
        Self { base: Fig4Config::quick(), mwal_iterations: 30, maxent_iterations: 30 }
    }

    /// Checks the fields.
    pub fn validate(&self) -> Result<()> {
        self.base.validate()?;
        if self.mwal_iterations == 0 {
            return Err(ExperimentError::Config("fig4-methods: mwal_iterations must be at least 1".into()));
        }
        Ok(())
    }
}

/// The performances at one `m`, aligned with [`METHODS`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Fig4MethodsPoint {
    /// Number of trajectories.
    pub m: usize,
    /// `(1 - gamma) w* . mu` per curve, in the order of [`METHODS`].
    pub values: Vec<f64>,
    /// Iterations of LPAL (interior-point), MWAL (`T`) and MaxEnt (gradient steps).
    pub iterations: [usize; 3],
    /// Whether each of LPAL, MWAL and MaxEnt reported convergence.
    pub converged: [bool; 3],
}

/// One instance of the extended Figure 4.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Fig4MethodsRun {
    /// Instance index (the same instance as [`fig4::run`](crate::fig4::run)'s).
    pub instance: usize,
    /// One point per `m`.
    pub points: Vec<Fig4MethodsPoint>,
}

fn grid(config: &Fig4Config) -> GridworldConfig {
    GridworldConfig { size: config.size, macrocell: config.macrocell, ..GridworldConfig::default() }
}

/// `(1 - gamma) w* . mu` of an outcome's output (its policy or mixture).
fn performance(mdp: &TabularMdp, w_star: &[f64], outcome: &BeyondOutcome) -> f64 {
    (1.0 - mdp.gamma()) * dot(w_star, &outcome.point())
}

fn mwal_config(scaled_epsilon: f64, iterations: usize, gamma: f64) -> MwalConfig {
    MwalConfig { epsilon: scaled_epsilon / (1.0 - gamma), iterations: Some(iterations) }
}

fn maxent_config(scaled_epsilon: f64, max_iterations: usize, gamma: f64) -> MaxEntConfig {
    MaxEntConfig { tolerance: scaled_epsilon / (1.0 - gamma), max_iterations, ..MaxEntConfig::default() }
}

/// The three methods on one `mu_hat_E`.
fn learn_all(
    mdp: &TabularMdp,
    features: &Features,
    mu_hat: &[f64],
    config: &Fig4MethodsConfig,
) -> Result<[BeyondOutcome; 3]> {
    let (gamma, epsilon) = (mdp.gamma(), config.base.scaled_epsilon);
    let planner = solvers::ValueIteration::default();
    Ok([
        irl::lpal(mdp, features, mu_hat, &LpalConfig::default())?,
        irl::mwal(mdp, features, mu_hat, &planner, &mwal_config(epsilon, config.mwal_iterations, gamma))?,
        irl::maxent(mdp, features, mu_hat, &maxent_config(epsilon, config.maxent_iterations, gamma))?,
    ])
}

/// Runs instance `instance` of the extended Figure 4.
pub fn run(config: &Fig4MethodsConfig, instance: usize) -> Result<Fig4MethodsRun> {
    config.validate()?;
    let base = &config.base;
    // Exactly fig4::run's instance, expert and samples.
    let seed = run_seed(base.seed, instance as u64);
    let world = Gridworld::new(&grid(base), seed)?;
    let (mdp, features, w_star) = (world.mdp(), world.features(), world.true_weights());
    let scale = 1.0 - mdp.gamma();
    let expert = solvers::optimal_plan(mdp, &features.reward(w_star)?)?;
    let expert_value = scale * dot(w_star, &mdp_core::feature_expectations(mdp, features, &expert.policy)?);
    let m_max = *base.m_values.last().expect("validated non-empty");
    let mut rng = rand::rngs::StdRng::seed_from_u64(run_seed(seed, 1));
    let demos = mdp_core::sample_trajectories(mdp, &expert.policy, m_max, base.horizon, &mut rng);
    let mut points = Vec::new();
    for &m in &base.m_values {
        let mu_hat = irl::mu_expert_empirical(mdp, features, &demos[..m])?;
        let outcomes = learn_all(mdp, features, &mu_hat, config)?;
        let mut values = vec![expert_value];
        values.extend(outcomes.iter().map(|o| performance(mdp, w_star, o)));
        points.push(Fig4MethodsPoint {
            m,
            values,
            iterations: outcomes.each_ref().map(|o| o.iterations),
            converged: outcomes.each_ref().map(|o| o.converged),
        });
    }
    Ok(Fig4MethodsRun { instance, points })
}

/// Runs every instance in parallel, in instance order.
pub fn run_all(config: &Fig4MethodsConfig) -> Result<Vec<Fig4MethodsRun>> {
    config.validate()?;
    (0..config.base.instances).into_par_iter().map(|i| run(config, i)).collect()
}

/// Mean and standard error per curve and `m`, as [`Fig4Row`]s.
pub fn summarize(config: &Fig4MethodsConfig, runs: &[Fig4MethodsRun]) -> Vec<Fig4Row> {
    let mut rows = Vec::new();
    for (index, method) in METHODS.iter().enumerate() {
        for &m in &config.base.m_values {
            let values: Vec<f64> =
                runs.iter().filter_map(|r| r.points.iter().find(|p| p.m == m).map(|p| p.values[index])).collect();
            let (mean, stderr) = mean_stderr(&values);
            rows.push(Fig4Row { method: method.to_string(), m, mean, stderr, instances: values.len() });
        }
    }
    rows
}

/// The parameters of [`time_per_run`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TimingConfig {
    /// Grid cells per side (128).
    pub size: usize,
    /// Macrocell side (16).
    pub macrocell: usize,
    /// The instance's seed (its true weights, as in Figure 3).
    pub seed: u64,
    /// Projection, max-margin and MaxEnt stop at `(1 - gamma) t <= scaled_epsilon`.
    pub scaled_epsilon: f64,
    /// Most planner calls of projection and max-margin (30, as in the paper).
    pub iterations: usize,
    /// MWAL's `T`.
    pub mwal_iterations: usize,
    /// MaxEnt's most gradient steps.
    pub maxent_iterations: usize,
}

impl TimingConfig {
    /// One 128x128 instance with 64 features, 30 iterations for the paper's methods
    /// (stopping at `(1 - gamma) t <= 1e-3`), MWAL with 100 iterations and MaxEnt with
    /// at most 100 gradient steps.
    pub fn paper() -> Self {
        Self {
            size: 128,
            macrocell: 16,
            seed: 2004,
            scaled_epsilon: 1e-3,
            iterations: 30,
            mwal_iterations: 100,
            maxent_iterations: 100,
        }
    }
}

/// The wall time of one run of one method.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MethodTiming {
    /// `projection`, `max-margin`, `lpal`, `mwal` or `maxent`.
    pub method: String,
    /// Wall time of the run, from `mu_E` to the output policy or mixture, in seconds.
    pub seconds: f64,
    /// Planner calls (projection, max-margin, MWAL), interior-point iterations (LPAL)
    /// or gradient steps (MaxEnt).
    pub iterations: usize,
    /// Whether the method reported convergence.
    pub converged: bool,
    /// `(1 - gamma) w* . mu` of the output.
    pub performance: f64,
    /// `(1 - gamma) w* . mu_E`.
    pub expert_performance: f64,
}

/// Wall time per run of all five methods (projection, max-margin, LPAL, MWAL, MaxEnt)
/// on one instance (by default 128x128) with an exact expert (Eq. 4), one after the
/// other on the calling thread, for the documentation's table. The paper's methods and
/// MWAL plan with [`solvers::ValueIteration`]; their time includes the output mixture
/// (the closest-point QP).
pub fn time_per_run(config: &TimingConfig) -> Result<Vec<MethodTiming>> {
    let world = Gridworld::new(
        &GridworldConfig { size: config.size, macrocell: config.macrocell, ..GridworldConfig::default() },
        config.seed,
    )?;
    let (mdp, features, w_star) = (world.mdp(), world.features(), world.true_weights());
    let gamma = mdp.gamma();
    let scale = 1.0 - gamma;
    let expert = solvers::optimal_plan(mdp, &features.reward(w_star)?)?;
    let mu_e = irl::mu_expert_exact(mdp, features, &expert.policy)?;
    let expert_performance = scale * dot(w_star, &mu_e);
    let planner = solvers::ValueIteration::default();
    let mut timings = Vec::new();
    let mut record = |method: &str, start: Instant, iterations, converged, point: &[f64]| {
        let seconds = start.elapsed().as_secs_f64();
        let performance = scale * dot(w_star, point);
        timings.push(MethodTiming {
            method: method.to_owned(),
            seconds,
            iterations,
            converged,
            performance,
            expert_performance,
        });
    };
    for (name, method) in [("projection", Method::Projection), ("max-margin", Method::MaxMargin)] {
        let start = Instant::now();
        let irl_config = irl::Config {
            method,
            epsilon: config.scaled_epsilon / scale,
            max_iterations: config.iterations,
            seed: config.seed,
        };
        let outcome = irl::apprenticeship(mdp, features, &mu_e, &planner, &irl_config)?;
        let mixture = outcome.mixture()?;
        record(name, start, outcome.iterations.len() - 1, outcome.converged(), &mixture.point);
    }
    let start = Instant::now();
    let outcome = irl::lpal(mdp, features, &mu_e, &LpalConfig::default())?;
    record("lpal", start, outcome.iterations, outcome.converged, &outcome.point());
    let start = Instant::now();
    let outcome =
        irl::mwal(mdp, features, &mu_e, &planner, &mwal_config(config.scaled_epsilon, config.mwal_iterations, gamma))?;
    record("mwal", start, outcome.iterations, outcome.converged, &outcome.point());
    let start = Instant::now();
    let outcome =
        irl::maxent(mdp, features, &mu_e, &maxent_config(config.scaled_epsilon, config.maxent_iterations, gamma))?;
    record("maxent", start, outcome.iterations, outcome.converged, &outcome.point());
    Ok(timings)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn small() -> Fig4MethodsConfig {
        Fig4MethodsConfig {
            base: Fig4Config {
                size: 16,
                macrocell: 4,
                instances: 1,
                m_values: vec![1, 50],
                horizon: crate::fig4::default_horizon(0.99, 1e-3),
                scaled_epsilon: 1e-3,
                iterations: 15,
                seed: 3,
            },
            mwal_iterations: 50,
            maxent_iterations: 50,
        }
    }

    #[test]
    fn the_extra_curves_share_fig4s_instances_and_rank_sensibly() {
        let config = small();
        let run = run(&config, 0).unwrap();
        let base = crate::fig4::run(&config.base, 0).unwrap();
        assert_eq!(run.points.len(), 2);
        for (point, base_point) in run.points.iter().zip(&base.points) {
            assert_eq!(point.values.len(), METHODS.len());
            // The same instance and expert as Figure 4.
            assert!((point.values[0] - base_point.values[0]).abs() < 1e-12);
            // No output beats the optimal expert on w*.
            assert!(point.values.iter().all(|&v| v <= point.values[0] + 1e-9), "{point:?}");
        }
        // With 50 trajectories LPAL (whose guarantee is for w* in the simplex) and
        // MaxEnt (which matches mu_hat) are close to the expert (footnote 4's horizon
        // truncates mu_hat by 1% at most).
        let last = &run.points[1].values;
        assert!(last[0] - last[1] < 0.05 * last[0], "{last:?}");
        assert!(last[0] - last[3] < 0.05 * last[0], "{last:?}");
        assert!(run.points.iter().all(|p| p.converged[0] && p.iterations[1] == 50), "{:?}", run.points);
        let rows = summarize(&config, &[run]);
        assert_eq!(rows.len(), METHODS.len() * 2);
        assert!(rows.iter().all(|r| r.instances == 1 && r.mean.is_finite()));
    }

    #[test]
    fn time_per_run_reports_all_five_methods() {
        let config = TimingConfig {
            size: 16,
            macrocell: 8,
            seed: 1,
            scaled_epsilon: 1e-3,
            iterations: 10,
            mwal_iterations: 20,
            maxent_iterations: 20,
        };
        let timings = time_per_run(&config).unwrap();
        let names: Vec<&str> = timings.iter().map(|t| t.method.as_str()).collect();
        assert_eq!(names, ["projection", "max-margin", "lpal", "mwal", "maxent"]);
        for t in &timings {
            assert!(t.seconds >= 0.0 && t.performance <= t.expert_performance + 1e-9, "{t:?}");
        }
        // With the exact expert and w* in the simplex, LPAL's margin B >= 0 guarantees
        // it the expert's performance; the expert is optimal, so they are equal.
        let lpal = &timings[2];
        assert!(lpal.performance >= lpal.expert_performance - 1e-6, "{lpal:?}");
    }
}
