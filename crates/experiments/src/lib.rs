//! The experiments of Abbeel & Ng (2004), Sec. 5, as library functions: a config in,
//! data out. `cargo xtask reproduce-figures` drives them, writes the files and plots;
//! you can call them from your own code just as well.
//!
//! - [`fig3`]: convergence of max-margin and projection on the 128x128 gridworld with
//!   an exact expert (Figure 3).
//! - [`fig4`]: performance against the number of expert trajectories, for the two IRL
//!   variants of footnote 8 and the three baselines of Sec. 5.1 (Figure 4).
//! - [`fig4_methods`]: the same measure for the methods beyond the paper (LPAL, MWAL,
//!   MaxEnt) beside projection.
//! - [`table1`]: the highway's five driving styles, each demonstrated, learned and
//!   compared feature by feature (Table 1).
//!
//! Each experiment is a list of independent runs (one per gridworld instance), each
//! with its own seed derived from the config's seed and the run's index by
//! [`run_seed`], so that a run's numbers do not depend on which other runs are done,
//! in which order, or on how many threads do them. `run_all` helpers run them in
//! parallel with rayon and return them in index order.
//!
//! # Example
//! ```
//! use experiments::fig3::{self, Fig3Config};
//!
//! // A small version of Figure 3: 2 instances of a 16x16 grid, 5 iterations.
//! let config = Fig3Config { size: 16, macrocell: 4, runs: 2, iterations: 5, seed: 1 };
//! let runs = fig3::run_all(&config)?;
//! let rows = fig3::summarize(&config, &runs);
//! // one row per method and iteration 0..=5
//! assert_eq!(rows.len(), 2 * 6);
//! assert!(rows.iter().all(|r| r.runs == 2 && r.mean >= 0.0));
//! # Ok::<(), experiments::ExperimentError>(())
//! ```

pub mod fig3;
pub mod fig4;
pub mod fig4_methods;
pub mod table1;

/// Errors of the experiments: a lower layer failed, or a config is invalid.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ExperimentError {
    /// The gridworld could not be built.
    #[error(transparent)]
    Gridworld(#[from] envs_gridworld::GridworldError),
    /// An MDP-level failure.
    #[error(transparent)]
    Mdp(#[from] mdp_core::MdpError),
    /// A planner failed.
    #[error(transparent)]
    Solver(#[from] solvers::SolverError),
    /// The learning loop failed.
    #[error(transparent)]
    Irl(#[from] irl::IrlError),
    /// The highway world (Table 1) could not be built or simulated.
    #[error(transparent)]
    Highway(#[from] envs_highway::HighwayError),
    /// A config field is invalid.
    #[error("{0}")]
    Config(String),
}

/// `Result` with [`ExperimentError`].
pub type Result<T, E = ExperimentError> = std::result::Result<T, E>;

/// The seed of run `index` of an experiment seeded with `seed` (SplitMix64 of both, so
/// neighbouring runs get unrelated streams).
pub fn run_seed(seed: u64, index: u64) -> u64 {
    let mut z = seed ^ index.wrapping_mul(0x9E37_79B9_7F4A_7C15).wrapping_add(0x6A09_E667_F3BC_C909);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// Mean and standard error `s / sqrt(n)` (0 for a single value).
pub fn mean_stderr(values: &[f64]) -> (f64, f64) {
    let n = values.len() as f64;
    if values.is_empty() {
        return (f64::NAN, f64::NAN);
    }
    let mean = values.iter().sum::<f64>() / n;
    if values.len() < 2 {
        return (mean, 0.0);
    }
    let var = values.iter().map(|x| (x - mean) * (x - mean)).sum::<f64>() / (n - 1.0);
    (mean, (var / n).sqrt())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn standard_errors_match_the_textbook() {
        let (m, se) = mean_stderr(&[1.0, 2.0, 3.0, 4.0]);
        assert!((m - 2.5).abs() < 1e-15);
        // sample variance 5/3, se = sqrt(5/3 / 4)
        assert!((se - (5.0f64 / 12.0).sqrt()).abs() < 1e-15);
        assert!(mean_stderr(&[]).0.is_nan());
        assert!(mean_stderr(&[7.0]).1.abs() < 1e-15);
    }

    #[test]
    fn run_seeds_differ_and_repeat() {
        assert_eq!(run_seed(3, 4), run_seed(3, 4));
        let seeds: std::collections::BTreeSet<u64> = (0..1000).map(|i| run_seed(0, i)).collect();
        assert_eq!(seeds.len(), 1000);
        assert_ne!(run_seed(0, 1), run_seed(1, 0));
    }
}
