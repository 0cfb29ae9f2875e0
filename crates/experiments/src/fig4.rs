//! Figure 4: performance against the number `m` of sampled expert trajectories
//! (Sec. 5.1, footnotes 8-9).
//!
//! For each of `instances` gridworlds (true weights from [`run_seed`]`(seed, i)`), the
//! expert is the optimal policy for `w*`. It is sampled for `max(m_values)`
//! trajectories of `horizon` steps from one seeded RNG, and the estimate for `m` uses
//! the first `m` of them, so the curves of one instance are nested samples. For each
//! `m` the performance `(1 - gamma) w* . mu(pi)` (Eq. 4; exact below 4096 states, else
//! certified within `1e-10 max|w*|`, see [`run`]) is recorded for:
//!
//! - `expert`: the expert itself (independent of `m`);
//! - `irl-all-features`: the projection method on all 64 macrocell features, from
//!   `mu_hat_E` (Eq. 5); the performance of the best policy of the returned set under
//!   `w*` (the paper's measure); the mixture's is recorded too (`-mixture`);
//! - `irl-nonzero-features`: the same on only the features whose `w*` is non-zero
//!   (footnote 8);
//! - `mimic`, `parameterized-stochastic`, `parameterized-majority`: the baselines of
//!   Sec. 5.1, from the same `m` trajectories, with macrocells as regions.

use envs_gridworld::{Gridworld, GridworldConfig};
use irl::Method;
use mdp_core::{Features, MuSolver, Policy, TabularMdp, Trajectory, dot};
use rand::SeedableRng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::{ExperimentError, Result, mean_stderr, run_seed};

/// The curve names, in the order of [`Fig4Point::values`].
pub const METHODS: [&str; 8] = [
    "expert",
    "irl-all-features",
    "irl-nonzero-features",
    "mimic",
    "parameterized-stochastic",
    "parameterized-majority",
    "irl-all-features-mixture",
    "irl-nonzero-features-mixture",
];

/// The parameters of Figure 4.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Fig4Config {
    /// Grid cells per side (128).
    pub size: usize,
    /// Macrocell side (16).
    pub macrocell: usize,
    /// Instances of `w*` (20).
    pub instances: usize,
    /// Numbers of trajectories, increasing.
    pub m_values: Vec<usize>,
    /// Steps per trajectory.
    pub horizon: usize,
    /// Stop the IRL loop when `(1 - gamma) t <= scaled_epsilon`.
    pub scaled_epsilon: f64,
    /// Most planner calls per IRL run.
    pub iterations: usize,
    /// Base seed.
    pub seed: u64,
}

/// Footnote 4's horizon `H_epsilon` for the loop's own `epsilon = scaled_epsilon / (1 -
/// gamma)`: `ceil(log_gamma scaled_epsilon)`, a truncation error of at most
/// `scaled_epsilon` in `(1 - gamma) mu`; 688 at `gamma = 0.99` and `1e-3`.
///
/// A shorter horizon would put the stopping rule out of reach: with indicator features
/// every `(1 - gamma) mu(pi)` sums to 1, and truncated trajectories give a `(1 - gamma)
/// mu_hat_E` that sums to `1 - gamma^H`, at a distance of at least `gamma^H / sqrt(k)`
/// from every policy's (0.00124 with 64 features at `H = 459`, above `1e-3`).
pub fn default_horizon(gamma: f64, scaled_epsilon: f64) -> usize {
    mdp_core::epsilon_horizon(gamma, scaled_epsilon / (1.0 - gamma)).expect("a discount in (0, 1)")
}

impl Fig4Config {
    /// The paper's scale: 128x128, 20 instances, m from 1 to 1000 (3 decades).
    pub fn paper() -> Self {
        let scaled_epsilon = 1e-3;
        Self {
            size: 128,
            macrocell: 16,
            instances: 20,
            m_values: vec![1, 2, 5, 10, 20, 50, 100, 200, 500, 1000],
            horizon: default_horizon(0.99, scaled_epsilon),
            scaled_epsilon,
            iterations: 30,
            seed: 2004,
        }
    }

    /// A small version for CI.
    pub fn quick() -> Self {
        Self {
            size: 32,
            macrocell: 8,
            instances: 3,
            m_values: vec![1, 10, 100],
            horizon: Self::paper().horizon,
            scaled_epsilon: Self::paper().scaled_epsilon,
            iterations: 10,
            seed: 2004,
        }
    }

    fn grid(&self) -> GridworldConfig {
        GridworldConfig { size: self.size, macrocell: self.macrocell, ..GridworldConfig::default() }
    }

    /// Checks the fields.
    pub fn validate(&self) -> Result<()> {
        self.grid().validate()?;
        let bad = |m: &str| Err(ExperimentError::Config(format!("fig4: {m}")));
        if self.instances == 0 {
            return bad("instances must be at least 1");
        }
        if self.m_values.is_empty() || self.m_values.contains(&0) || !self.m_values.is_sorted() {
            return bad("m_values must be positive and increasing");
        }
        if self.horizon == 0 {
            return bad("horizon must be at least 1");
        }
        if !(self.scaled_epsilon.is_finite() && self.scaled_epsilon >= 0.0) {
            return bad("scaled_epsilon must be finite and non-negative");
        }
        Ok(())
    }
}

/// The performances at one `m`, aligned with [`METHODS`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Fig4Point {
    /// Number of trajectories.
    pub m: usize,
    /// `(1 - gamma) w* . mu(pi)` per curve, in the order of [`METHODS`].
    pub values: Vec<f64>,
    /// Planner calls of the two IRL runs (all features, non-zero features).
    pub planner_calls: [usize; 2],
}

/// One instance of Figure 4.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Fig4Run {
    /// Instance index.
    pub instance: usize,
    /// Number of non-zero true weights (the dimension of `irl-nonzero-features`).
    pub nonzero_features: usize,
    /// One point per `m`.
    pub points: Vec<Fig4Point>,
}

/// One point of the figure.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Fig4Row {
    /// A name of [`METHODS`].
    pub method: String,
    /// Number of trajectories.
    pub m: usize,
    /// Mean performance over the instances.
    pub mean: f64,
    /// One standard error.
    pub stderr: f64,
    /// Instances averaged.
    pub instances: usize,
}

/// The projection run of one curve, from `mu_hat_E` (Eq. 5) of `demos`.
fn learn(
    mdp: &TabularMdp,
    features: &Features,
    demos: &[Trajectory],
    config: &Fig4Config,
    seed: u64,
) -> Result<irl::Outcome> {
    let mu_hat = irl::mu_expert_empirical(mdp, features, demos)?;
    let irl_config = irl::Config {
        method: Method::Projection,
        epsilon: config.scaled_epsilon / (1.0 - mdp.gamma()),
        max_iterations: config.iterations,
        seed,
    };
    Ok(irl::apprenticeship(mdp, features, &mu_hat, &solvers::ValueIteration::default(), &irl_config)?)
}

/// `(1 - gamma) w* . mu` of the run's best policy under `w*` (the paper's measure) and of
/// its mixture, given `mu` of each of its policies and `w*` on the same features.
fn performance(outcome: &irl::Outcome, mus: &[Vec<f64>], true_weights: &[f64], scale: f64) -> Result<(f64, f64)> {
    let best = mus.iter().map(|mu| dot(true_weights, mu)).fold(f64::NEG_INFINITY, f64::max);
    let mixture = outcome.mixture()?;
    let mixture_value: f64 = mixture.weights.iter().zip(mus).map(|(l, mu)| l * dot(true_weights, mu)).sum();
    Ok((scale * best, scale * mixture_value))
}

/// Runs instance `instance` of Figure 4.
pub fn run(config: &Fig4Config, instance: usize) -> Result<Fig4Run> {
    config.validate()?;
    let seed = run_seed(config.seed, instance as u64);
    let world = Gridworld::new(&config.grid(), seed)?;
    let (mdp, features, w_star) = (world.mdp(), world.features(), world.true_weights());
    let scale = 1.0 - mdp.gamma();
    let expert = solvers::optimal_plan(mdp, &features.reward(w_star)?)?;
    // The policies no IRL run scores (the expert, the baselines): exact below 4096 states,
    // else certified within 1e-12 / (1 - gamma) in the 1-norm of their visitations, so
    // (indicator features) each score within 1e-12 max|w*|.
    let mut scorer = MuSolver::new(mdp, irl::EXPERT_TOLERANCE)?;
    let expert_value = scale * dot(w_star, &scorer.mu(features, &expert.policy)?);
    let m_max = *config.m_values.last().expect("validated non-empty");
    let mut rng = rand::rngs::StdRng::seed_from_u64(run_seed(seed, 1));
    let demos = mdp_core::sample_trajectories(mdp, &expert.policy, m_max, config.horizon, &mut rng);
    let nonzero = world.nonzero_features();
    let reduced = features.select(&nonzero)?;
    let nonzero_weights: Vec<f64> = nonzero.iter().map(|&j| w_star[j]).collect();
    let regions = world.regions();
    let mut points = Vec::new();
    for &m in &config.m_values {
        let sample = &demos[..m];
        let all_run = learn(mdp, features, sample, config, seed)?;
        let (all, all_mixture) = performance(&all_run, &all_run.mus(), w_star, scale)?;
        let nz_run = learn(mdp, &reduced, sample, config, seed)?;
        // w* is zero off the non-zero features: w* . mu(pi) = w*_nz . mu_nz(pi), the
        // run's own mu (exact below 4096 states, else certified as in every IRL run:
        // each score within 1e-10 max|w*|).
        let (nz, nz_mixture) = performance(&nz_run, &nz_run.mus(), &nonzero_weights, scale)?;
        let mut value = |policy: &Policy| -> Result<f64> { Ok(scale * dot(w_star, &scorer.mu(features, policy)?)) };
        let mimic = value(&irl::mimic(sample, mdp.n_states(), mdp.n_actions())?)?;
        let stochastic = value(&irl::parameterized_stochastic(sample, &regions, mdp.n_actions())?)?;
        let majority = value(&irl::parameterized_majority(sample, &regions, mdp.n_actions())?)?;
        points.push(Fig4Point {
            m,
            values: vec![expert_value, all, nz, mimic, stochastic, majority, all_mixture, nz_mixture],
            planner_calls: [all_run.iterations.len() - 1, nz_run.iterations.len() - 1],
        });
    }
    Ok(Fig4Run { instance, nonzero_features: nonzero.len(), points })
}

/// Runs every instance in parallel, in instance order.
pub fn run_all(config: &Fig4Config) -> Result<Vec<Fig4Run>> {
    config.validate()?;
    (0..config.instances).into_par_iter().map(|i| run(config, i)).collect()
}

/// Mean and standard error per curve and `m`.
pub fn summarize(config: &Fig4Config, runs: &[Fig4Run]) -> Vec<Fig4Row> {
    let mut rows = Vec::new();
    for (index, method) in METHODS.iter().enumerate() {
        for &m in &config.m_values {
            let values: Vec<f64> =
                runs.iter().filter_map(|r| r.points.iter().find(|p| p.m == m).map(|p| p.values[index])).collect();
            let (mean, stderr) = mean_stderr(&values);
            rows.push(Fig4Row { method: method.to_string(), m, mean, stderr, instances: values.len() });
        }
    }
    rows
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_horizon_keeps_the_stopping_rule_within_reach() {
        for config in [Fig4Config::paper(), Fig4Config::quick()] {
            let (h, epsilon) = (config.horizon, config.scaled_epsilon);
            assert_eq!(h, default_horizon(0.99, epsilon));
            // Footnote 4: the smallest H with gamma^H <= epsilon (1 - gamma) / (1 - gamma).
            assert!(0.99f64.powi(h as i32) <= epsilon && 0.99f64.powi(h as i32 - 1) > epsilon, "{h}");
            // The floor on the distance from mu_hat_E to every mu(pi) (indicator features).
            let k = ((config.size / config.macrocell) as f64).powi(2);
            assert!(0.99f64.powi(h as i32) / k.sqrt() < epsilon);
        }
        assert_eq!(default_horizon(0.99, 1e-3), 688);
        // The horizon used before: its floor, 0.00124, was above the rule's 1e-3.
        assert!(0.99f64.powi(459) / 8.0 > 1e-3);
    }

    #[test]
    fn the_nonzero_curves_match_mu_on_all_the_features() {
        // `run`'s non-zero-features scores come from the run's own mu (w* is zero off
        // those features); here they are recomputed from mu on all the features, by the
        // LU. (On 256 states the run's own mu is the LU's too; at the paper's scale it is
        // the multigrid's, certified.)
        let config = Fig4Config { size: 16, macrocell: 4, m_values: vec![3], iterations: 10, ..Fig4Config::paper() };
        let point = run(&config, 0).unwrap().points.remove(0);
        let seed = run_seed(config.seed, 0);
        let world = Gridworld::new(&config.grid(), seed).unwrap();
        let (mdp, features, w_star) = (world.mdp(), world.features(), world.true_weights());
        assert!(world.nonzero_features().len() < w_star.len(), "the instance should have zero weights");
        let expert = solvers::optimal_plan(mdp, &features.reward(w_star).unwrap()).unwrap().policy;
        let mut rng = rand::rngs::StdRng::seed_from_u64(run_seed(seed, 1));
        let demos = mdp_core::sample_trajectories(mdp, &expert, 3, config.horizon, &mut rng);
        let reduced = features.select(&world.nonzero_features()).unwrap();
        let nz_run = learn(mdp, &reduced, &demos, &config, seed).unwrap();
        assert_eq!(nz_run.iterations.len() - 1, point.planner_calls[1]);
        let all: Vec<Vec<f64>> = nz_run
            .iterations
            .iter()
            .map(|it| mdp_core::feature_expectations(mdp, features, &it.policy).unwrap())
            .collect();
        let scale = 1.0 - mdp.gamma();
        let values: Vec<f64> = all.iter().map(|mu| scale * dot(w_star, mu)).collect();
        let best = values.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        let weights = nz_run.mixture().unwrap().weights;
        assert_eq!(weights.len(), values.len());
        let mixture: f64 = weights.iter().zip(&values).map(|(l, v)| l * v).sum();
        assert!((point.values[2] - best).abs() <= 1e-12, "{} against {best}", point.values[2]);
        assert!((point.values[7] - mixture).abs() <= 1e-12, "{} against {mixture}", point.values[7]);
    }

    #[test]
    fn a_small_instance_ranks_the_methods_sensibly() {
        let config = Fig4Config {
            size: 16,
            macrocell: 4,
            instances: 1,
            m_values: vec![1, 50],
            horizon: 200,
            scaled_epsilon: 1e-3,
            iterations: 15,
            seed: 3,
        };
        let run = run(&config, 0).unwrap();
        assert_eq!(run.points.len(), 2);
        let expert = run.points[0].values[0];
        for point in &run.points {
            assert_eq!(point.values.len(), METHODS.len());
            // No policy beats the optimal expert on w*.
            assert!(point.values.iter().all(|&v| v <= expert + 1e-9), "{point:?}");
        }
        // With 50 trajectories, IRL on the non-zero features is close to the expert.
        let last = &run.points[1].values;
        assert!(expert - last[2] < 0.1 * expert.abs().max(1e-3), "{last:?}");
    }
}
