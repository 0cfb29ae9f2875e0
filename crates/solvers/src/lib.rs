//! Planners for tabular MDPs with a known reward: the "RL algorithm" that the
//! apprenticeship loop of Abbeel & Ng (2004, Sec. 3, step 4) calls once per iteration.

use mdp_core::{MdpError, Policy, Reward, TabularMdp};

/// Errors of the planners.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum SolverError {
    /// The MDP, reward or warm start is inconsistent.
    #[error(transparent)]
    Mdp(#[from] MdpError),
    /// A tolerance or iteration limit is invalid.
    #[error("{name} = {value} is invalid: {why}")]
    Config {
        /// Parameter name.
        name: &'static str,
        /// The offending value.
        value: f64,
        /// What is expected.
        why: &'static str,
    },
    /// The iteration limit was hit before the stopping rule held.
    #[error("{planner} did not converge in {iterations} iterations (bound {bound:e} above tolerance {tolerance:e})")]
    NotConverged {
        /// Planner name.
        planner: &'static str,
        /// Iterations done.
        iterations: usize,
        /// The certified bound reached.
        bound: f64,
        /// The bound asked for.
        tolerance: f64,
    },
}

/// `Result` with [`SolverError`].
pub type Result<T, E = SolverError> = std::result::Result<T, E>;

/// What a planner returns.
#[derive(Debug, Clone)]
pub struct Plan {
    /// State values: `V*` up to the planner's accuracy.
    pub values: Vec<f64>,
    /// The greedy (deterministic) policy with respect to `values`.
    pub policy: Policy,
    /// A certified bound on `max_s (V*(s) - V^policy(s))`: how far the returned policy
    /// is from optimal, in the reward's units.
    pub suboptimality: f64,
    /// Sweeps (value iteration) or improvement steps (policy iteration) done.
    pub iterations: usize,
}

/// A planner: given an MDP\R and a reward, an (approximately) optimal policy.
pub trait Planner: Sync {
    /// A short name for reports.
    fn name(&self) -> &'static str;

    /// Solves the MDP with `reward`, starting from `warm_start` values if given.
    fn plan(&self, mdp: &TabularMdp, reward: &Reward, warm_start: Option<&[f64]>) -> Result<Plan>;
}
