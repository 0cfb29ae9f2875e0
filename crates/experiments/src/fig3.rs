//! Figure 3: convergence of the max-margin and projection methods (Sec. 5.1).
//!
//! For each of `runs` gridworld instances (true weights drawn as in footnote 7 from
//! [`run_seed`]`(seed, instance)`), the expert is the optimal policy for `w*`,
//! `mu_E` is exact (Eq. 4), and both methods run `iterations` planner calls with
//! `epsilon = 0` from the same random `pi^(0)`. The distance at iteration `i` is
//! `(1 - gamma) t` after `i` planner calls (the paper rescales the feature expectations
//! by `1 - gamma` so that they lie in `[0, 1]^k`): for projection
//! `(1 - gamma) ||mu_E - mu_bar^(i)||_2`, for max-margin `(1 - gamma)` times the
//! distance from `mu_E` to the convex hull of `mu^(0..=i)`, the paper's `t^(i+1)`.
//! Iteration 0 is the random policy. A run that stops early because the planner finds
//! nothing better keeps its last distance for the remaining iterations (the method
//! holds the same point).

use envs_gridworld::{Gridworld, GridworldConfig};
use irl::Method;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::{ExperimentError, Result, mean_stderr, run_seed};

/// The parameters of Figure 3.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Fig3Config {
    /// Grid cells per side (128).
    pub size: usize,
    /// Macrocell side (16, so 64 features).
    pub macrocell: usize,
    /// Instances of `w*` (40).
    pub runs: usize,
    /// Planner calls per method (30).
    pub iterations: usize,
    /// Base seed.
    pub seed: u64,
}

impl Fig3Config {
    /// The paper's scale: 128x128, 16x16 macrocells, 40 runs, 30 iterations.
    pub fn paper() -> Self {
        Self { size: 128, macrocell: 16, runs: 40, iterations: 30, seed: 2004 }
    }

    /// A small version for CI: 32x32 with 8x8 macrocells (16 features), 4 runs, 10 iterations.
    pub fn quick() -> Self {
        Self { size: 32, macrocell: 8, runs: 4, iterations: 10, seed: 2004 }
    }

    fn grid(&self) -> GridworldConfig {
        GridworldConfig { size: self.size, macrocell: self.macrocell, ..GridworldConfig::default() }
    }

    /// Checks the fields.
    pub fn validate(&self) -> Result<()> {
        self.grid().validate()?;
        if self.runs == 0 {
            return Err(ExperimentError::Config("fig3: runs must be at least 1".into()));
        }
        Ok(())
    }
}

/// One instance of Figure 3: both methods' distance curves.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Fig3Run {
    /// Instance index in `0..runs`.
    pub instance: usize,
    /// `(1 - gamma) t` after `0..=iterations` planner calls, max-margin.
    pub max_margin: Vec<f64>,
    /// `(1 - gamma) t` after `0..=iterations` planner calls, projection.
    pub projection: Vec<f64>,
    /// Seconds each method took (planner calls included, expert excluded).
    pub seconds: [f64; 2],
}

/// One point of the figure: a method's mean distance at one iteration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Fig3Row {
    /// `max-margin` or `projection`.
    pub method: String,
    /// Planner calls made.
    pub iteration: usize,
    /// Mean `(1 - gamma) t` over the runs.
    pub mean: f64,
    /// One standard error.
    pub stderr: f64,
    /// Number of runs averaged.
    pub runs: usize,
}

/// Runs instance `instance` of Figure 3.
pub fn run(config: &Fig3Config, instance: usize) -> Result<Fig3Run> {
    config.validate()?;
    let seed = run_seed(config.seed, instance as u64);
    let world = Gridworld::new(&config.grid(), seed)?;
    let (mdp, features) = (world.mdp(), world.features());
    let expert = solvers::optimal_plan(mdp, &features.reward(world.true_weights())?)?;
    let mu_expert = irl::mu_expert_exact(mdp, features, &expert.policy)?;
    let planner = solvers::ValueIteration::default();
    let scale = 1.0 - mdp.gamma();
    let mut curves = Vec::new();
    let mut seconds = [0.0; 2];
    for (slot, method) in [Method::MaxMargin, Method::Projection].into_iter().enumerate() {
        let started = std::time::Instant::now();
        let irl_config = irl::Config { method, epsilon: 0.0, max_iterations: config.iterations, seed };
        let outcome = irl::apprenticeship(mdp, features, &mu_expert, &planner, &irl_config)?;
        seconds[slot] = started.elapsed().as_secs_f64();
        let mut curve: Vec<f64> = outcome.iterations.iter().map(|it| scale * it.t).collect();
        let last = *curve.last().expect("entry 0 exists");
        curve.resize(config.iterations + 1, last);
        curves.push(curve);
    }
    let projection = curves.pop().expect("two curves");
    let max_margin = curves.pop().expect("two curves");
    Ok(Fig3Run { instance, max_margin, projection, seconds })
}

/// Runs every instance in parallel; the result is in instance order and does not
/// depend on the number of threads.
pub fn run_all(config: &Fig3Config) -> Result<Vec<Fig3Run>> {
    config.validate()?;
    (0..config.runs).into_par_iter().map(|i| run(config, i)).collect()
}

/// Mean and standard error per method and iteration, over the given runs.
pub fn summarize(config: &Fig3Config, runs: &[Fig3Run]) -> Vec<Fig3Row> {
    let mut rows = Vec::new();
    for method in ["max-margin", "projection"] {
        for iteration in 0..=config.iterations {
            let values: Vec<f64> = runs
                .iter()
                .filter_map(|r| {
                    if method == "max-margin" { &r.max_margin } else { &r.projection }.get(iteration).copied()
                })
                .collect();
            let (mean, stderr) = mean_stderr(&values);
            rows.push(Fig3Row { method: method.to_owned(), iteration, mean, stderr, runs: values.len() });
        }
    }
    rows
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn runs_are_reproducible_and_curves_decrease() {
        let config = Fig3Config { size: 16, macrocell: 4, runs: 2, iterations: 6, seed: 5 };
        // run_all checks the config as run does (no runs is not an empty success).
        let none = run_all(&Fig3Config { runs: 0, ..config.clone() }).unwrap_err();
        assert_eq!(none.to_string(), "fig3: runs must be at least 1");
        let a = run(&config, 1).unwrap();
        let b = run(&config, 1).unwrap();
        assert_eq!(a.max_margin, b.max_margin);
        assert_eq!(a.projection, b.projection);
        for curve in [&a.max_margin, &a.projection] {
            assert_eq!(curve.len(), 7);
            assert!(curve.windows(2).all(|w| w[1] <= w[0] * (1.0 + 1e-9)), "{curve:?}");
            // (1 - gamma) mu lies in [0, 1]^k, so the scaled distance is at most sqrt(k) = 4.
            assert!(curve.iter().all(|&d| (0.0..=4.0).contains(&d)));
        }
        // The first point, computed apart: `(1 - gamma) ||mu_E - mu(pi^(0))||_2` with
        // pi^(0)'s actions drawn as Sec. 3's step 1 says (irl's docs: uniform, from
        // `StdRng::seed_from_u64(seed)`), both `mu` by the sparse LU.
        use rand::{RngExt, SeedableRng};
        let seed = run_seed(config.seed, 1);
        let world = Gridworld::new(&config.grid(), seed).unwrap();
        let (mdp, features) = (world.mdp(), world.features());
        let expert = solvers::optimal_plan(mdp, &features.reward(world.true_weights()).unwrap()).unwrap();
        let mu_e = mdp_core::feature_expectations(mdp, features, &expert.policy).unwrap();
        let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
        let actions = (0..mdp.n_states()).map(|_| rng.random_range(0..mdp.n_actions())).collect();
        let pi0 = mdp_core::Policy::deterministic(actions, mdp.n_actions()).unwrap();
        let mu0 = mdp_core::feature_expectations(mdp, features, &pi0).unwrap();
        let d0 = mu_e.iter().zip(&mu0).map(|(a, b)| (a - b) * (a - b)).sum::<f64>().sqrt();
        for curve in [&a.max_margin, &a.projection] {
            let expected = (1.0 - mdp.gamma()) * d0;
            assert!((curve[0] - expected).abs() <= 1e-9 * expected, "{} against {expected}", curve[0]);
        }
        // Both methods start from the same pi^(0) and take the same first step (to the
        // second-order cone solver's accuracy).
        assert!((a.max_margin[0] - a.projection[0]).abs() < 1e-6 * a.max_margin[0]);
        assert!((a.max_margin[1] - a.projection[1]).abs() < 1e-6 * a.max_margin[0]);
        let parallel = run_all(&config).unwrap();
        assert_eq!(parallel[1].projection, a.projection);
        // Rows read back from text that does not outlive them (a file's contents).
        let rows = summarize(&config, &parallel);
        let text: String = serde_json::to_string(&rows).unwrap();
        let read: Vec<Fig3Row> = serde_json::from_str(&text).unwrap();
        assert_eq!(read, rows);
    }
}
