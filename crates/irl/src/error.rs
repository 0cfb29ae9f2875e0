//! The one error type of `irl`.

use mdp_core::MdpError;
use solvers::SolverError;

/// Everything that can go wrong in the apprenticeship loop, the convex-hull geometry
/// or the baselines.
///
/// Messages are lowercase and name the offending value, so that a command-line tool
/// can print them as they are.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum IrlError {
    /// The MDP, features, a policy or a trajectory is inconsistent.
    #[error(transparent)]
    Mdp(#[from] MdpError),
    /// The planner (the "RL algorithm" of Sec. 3, step 4) failed.
    #[error(transparent)]
    Planner(#[from] SolverError),
    /// A [`Config`](crate::Config) field is outside its domain.
    #[error("{name} = {} is invalid: {why}", mdp_core::shown(*value))]
    Config {
        /// Field name.
        name: &'static str,
        /// The offending value.
        value: f64,
        /// What is expected.
        why: &'static str,
    },
    /// The conic solver (Clarabel) did not return a certified optimum.
    ///
    /// `status` is Clarabel's status (`MaxIterations`, `NumericalError`, ...), or
    /// `AlmostSolved` / `Solved` followed by the primal-dual gap that made us refuse
    /// the answer.
    #[error("the {problem} was not solved{}: solver status {status}", iteration.map_or(String::new(), |i| format!(" (iteration {i})")))]
    Solver {
        /// `"max-margin step"` (Eq. 10-12) or `"closest-point problem"` (end of Sec. 3).
        problem: &'static str,
        /// The solver's status, with the certified gap when that was the reason.
        status: String,
        /// The apprenticeship iteration whose policies were in the problem, if any.
        iteration: Option<usize>,
    },
    /// A number that must be finite is NaN or infinite.
    #[error("{what} entry {index} is {value:?}, expected a finite number")]
    NonFinite {
        /// Which vector.
        what: &'static str,
        /// Position of the entry.
        index: usize,
        /// The offending value.
        value: f64,
    },
    /// An entry is finite but too large for the computation that uses it (the
    /// distances between feature expectations would overflow).
    #[error("{what} entry {index} is {value:e}, expected at most {limit:e} in absolute value")]
    TooLarge {
        /// Which vector.
        what: &'static str,
        /// Position of the entry.
        index: usize,
        /// The offending value.
        value: f64,
        /// The largest absolute value accepted.
        limit: f64,
    },
    /// A weight that must be non-negative is negative.
    #[error("{what} entry {index} is {value:?}, expected a non-negative number")]
    Negative {
        /// Which vector.
        what: &'static str,
        /// Position of the entry.
        index: usize,
        /// The offending value.
        value: f64,
    },
    /// Two sizes that must agree do not.
    #[error("{what} has {got} entries, expected {expected}")]
    Length {
        /// What disagrees.
        what: &'static str,
        /// Entries given.
        got: usize,
        /// Entries expected.
        expected: usize,
    },
    /// A set that must not be empty is empty.
    #[error("{0} is empty")]
    Empty(&'static str),
    /// The baselines of Sec. 5.1 need the expert's actions.
    #[error("trajectory {0} has no actions, but the baselines learn the expert's actions")]
    MissingActions(usize),
    /// A region id of the parameterized baselines (Sec. 5.1) is not below the number
    /// of states: there are at most as many regions as states.
    #[error(
        "region map: state {state} is in region {region}, expected a region id below {n_states} (the number of states)"
    )]
    Region {
        /// The state whose region is out of range (the first one).
        state: usize,
        /// Its region id.
        region: usize,
        /// The number of states, `regions.len()`.
        n_states: usize,
    },
}

/// `Result` with [`IrlError`].
pub type Result<T, E = IrlError> = std::result::Result<T, E>;

/// The largest feature expectation accepted (in absolute value): squares of
/// differences stay finite, so distances do not overflow.
pub(crate) const MAX_FEATURE_EXPECTATION: f64 = 1e150;

/// Checks that no entry of `values` exceeds [`MAX_FEATURE_EXPECTATION`] in absolute
/// value.
pub(crate) fn check_not_too_large(what: &'static str, values: &[f64]) -> Result<()> {
    match values.iter().position(|x| x.abs() > MAX_FEATURE_EXPECTATION) {
        Some(index) => Err(IrlError::TooLarge { what, index, value: values[index], limit: MAX_FEATURE_EXPECTATION }),
        None => Ok(()),
    }
}

/// Checks that every entry of `values` is finite.
pub(crate) fn check_finite(what: &'static str, values: &[f64]) -> Result<()> {
    match values.iter().position(|v| !v.is_finite()) {
        Some(index) => Err(IrlError::NonFinite { what, index, value: values[index] }),
        None => Ok(()),
    }
}

/// Checks that `values` has `expected` entries.
pub(crate) fn check_length(what: &'static str, values: &[f64], expected: usize) -> Result<()> {
    if values.len() == expected { Ok(()) } else { Err(IrlError::Length { what, got: values.len(), expected }) }
}
