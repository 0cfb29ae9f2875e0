//! Planners for tabular MDPs with a known reward: the "RL algorithm" that the
//! apprenticeship loop of Abbeel & Ng (2004, Sec. 3, step 4) calls once per iteration.
//!
//! - [`ValueIteration`]: Gauss-Seidel sweeps, stopped by a certificate. The fast one,
//!   for the inner loop.
//! - [`PolicyIteration`]: exact evaluation (a sparse LU, or from
//!   [`ACCELERATION_MIN_STATES`] states a multigrid solve certified to `1e-13` relative)
//!   plus greedy improvement. The exact one, for when values must match an LP to many
//!   digits.
//! - Helpers: [`bellman_backup`] (one Jacobi backup with its residual and the bounds it
//!   certifies), [`greedy_policy`], [`q_values`].
//!
//! Both planners implement [`Planner`], and every [`Plan`] carries a *certified* bound on
//! the suboptimality of its policy, `Plan::suboptimality >= max_s (V*(s) - V^pi(s))` (up
//! to floating-point rounding).
//!
//! # The bounds
//! Write `Q_V(s, a) = R(s, a) + gamma sum_s' P(s' | s, a) V(s')`, `T V = max_a Q_V`, and
//! `T_pi V = Q_V(., pi(.))`. Both are monotone, `gamma`-contractions in the sup norm, and
//! `T (V + c 1) = T V + gamma c 1`; `V*` is the fixed point of `T`, `V^pi` that of `T_pi`.
//! Take any `V`, its residual `r = T V - V` with `r- = min_s r(s)`, `r+ = max_s r(s)`,
//! `span(r) = r+ - r-`, and a greedy policy `pi`, so that `T_pi V = T V`.
//!
//! 1. *Value bounds* (MacQueen 1966; Puterman 1994, Sec. 6.6):
//!    `V + r- / (1 - gamma) <= V* <= V + r+ / (1 - gamma)`, and the same for `V^pi`.
//!    With `e = V* - V` and `M = max e`: `e = (T V* - T V) + r`, and
//!    `T V* - T V <= gamma P_{pi*} e <= gamma M`, so `M <= gamma M + r+`, i.e.
//!    `M <= r+ / (1 - gamma)`; the lower bound uses `T V* - T V >= T_pi V* - T_pi V =
//!    gamma P_pi e`. For `V^pi` repeat with `T_pi`, whose residual at `V` is the same `r`.
//! 2. *Greedy policy* (Williams and Baird 1993; Puterman 1994, Thm. 6.3.1):
//!    `V* - V^pi = (T V* - T V) + (T_pi V - T_pi V^pi) <= gamma max(V* - V) + gamma max(V - V^pi)`,
//!    so by 1, `0 <= V* - V^pi <= gamma span(r) / (1 - gamma) <= 2 gamma ||r||_inf / (1 - gamma)`.
//!    The last form is the Williams-Baird bound; for Jacobi iterates `V_{n+1} = T V_n`,
//!    `||r|| <= gamma ||V_{n+1} - V_n||` gives Puterman's stopping rule. The span form is
//!    never worse and ignores the error along the constant vector, which does not change
//!    the greedy policy and which value iteration removes only at the rate `gamma`.
//! 3. *Evaluated policy*: if `V = V^mu` exactly then `r >= 0` and
//!    `V* - V^mu = (T V* - T V^mu) + r <= gamma max(V* - V^mu) + ||r||`, so
//!    `0 <= V* - V^mu <= ||r||_inf / (1 - gamma)` (tight at `gamma = 0`).
//!
//! [`Backup`] returns these numbers for any `V`.
//!
//! # Value iteration: sweeps and the stopping rule
//! Each sweep updates `V(s) <- (T V)(s)` in place, state by state (Gauss-Seidel), in
//! alternating directions, so that information crosses the state space both ways. All
//! actions' `Q` of a state come from its one successor block (re-laid out once per plan so
//! that the probabilities of one successor for all actions are contiguous), and two
//! interleaved halves of the states are swept at once so that the processor overlaps
//! their updates. A Gauss-Seidel sweep in any order is again a `gamma`-contraction in the
//! sup norm with fixed point `V*` (Puterman 1994, Ch. 6), so the sweeps converge,
//! but its change `V_{n+1} - V_n` is not the residual of any single vector. The
//! certificate therefore comes from a separate Jacobi pass `r = T V - V` (a *check*), run
//! when the last sweep's change would itself pass the rule, when a warm start is given
//! (it may already be converged), and as the last sweep allowed. The run stops at the
//! first check with
//!
//! `max(gamma, 1/2) span(T V - V) / (1 - gamma) <= tolerance * max|R| / (1 - gamma)`,
//!
//! that is, with `tolerance` relative to the largest possible `|V|`. It returns
//! - `policy`: greedy w.r.t. `V` (lowest action index among ties), with
//!   `suboptimality = gamma span(r) / (1 - gamma)` (bound 2), so at most the target;
//! - `values = V + c 1` with `c = (r+ + r-) / (2 (1 - gamma))`, the middle of the
//!   interval of bound 1, so `||values - V*||_inf <= span(r) / (2 (1 - gamma))`, also at
//!   most the target. The shift does not change the greedy policy.
//!
//! A check that fails is not wasted: its Jacobi step, moved down to its lower bound
//! `W = T V + gamma r- / (1 - gamma) <= V*`, replaces `V`. That `W` is a sub-solution
//! (`T W >= W`), from which the sweeps increase monotonically to `V*`; this makes warm
//! starts from another reward's values safe (from one that overshoots somewhere, the
//! sweeps were 3x slower than a cold start on the gridworld). `iterations` counts sweeps
//! and checks; reaching `max_iterations` is [`SolverError::NotConverged`] with the
//! left-hand side of the rule at the last check (the last sweep allowed is always a
//! check). A zero reward returns at once (`V* = 0`, every policy optimal). A warm start
//! is first clamped to `|V| <= max|R| / (1 - gamma)`, the box that holds `V*` (so no
//! entry moves away from it): far outside it, `T V - V` would round to zero.
//! Tolerances below about `1e-13` may be out of reach of floating point: use
//! [`PolicyIteration`] for exact values.
//!
//! ## Multigrid Newton steps (large MDPs)
//! On MDPs with at least [`ACCELERATION_MIN_STATES`] states, every 16 sweeps a check is
//! forced, and a failed check is followed by a rough Newton (policy iteration) step
//! instead of the lower-bound shift: `V <- V + e` with `e` an approximate solution, to a
//! relative residual of 0.15 or for at most 15 GMRES iterations, whichever comes first,
//! of `(I - gamma P_pi) e = T V - V` for the greedy `pi` (so that `V + e` approximates
//! `V^pi`), by [`mdp_core::IterativeEvaluator::values_capped`]'s aggregation-multigrid
//! GMRES. Gauss-Seidel sweeps remove local errors quickly but the value levels of whole
//! regions (each basin that the greedy policy stays in) only at
//! about the rate `gamma`; the Newton step moves those at once. On the 128 x 128
//! gridworld with the IRL loop's rewards this cut the sweeps from about 380 to about 78
//! (4.1 Newton steps of about 2.5 GMRES iterations per plan, measured with the W-cycle).
//! Nothing in the certificate changes: the run still stops only at a Jacobi check that
//! passes the rule above, so the guarantees are the same; `iterations` counts sweeps
//! and checks (not the multigrid's inner iterations). [`Planner::prepare`] builds the
//! successor-major layout and the multigrid hierarchy once per MDP.
//!
//! ## Exact Newton steps (discounts close to 1)
//! Sweeps alone need about `log(1 / tolerance) / (1 - gamma)` of them on an MDP that
//! mixes slowly (a gridworld), over the default `max_iterations` of a million from
//! `gamma = 0.99999`. So a smaller MDP that has swept 10,000 times without passing the
//! rule takes the same Newton step exactly instead, one sparse LU of `I - gamma P_pi`
//! (the values become `V^pi` of the greedy policy), every 16 sweeps from then on: policy
//! iteration's steps with the same certificate. At `gamma = 0.99` no plan comes near
//! that many sweeps, so those runs are unchanged.
//!
//! # Policy iteration
//! Starts from the greedy policy w.r.t. the warm start (or w.r.t. zero values, i.e. the
//! immediate reward), evaluates it exactly, and switches a state's action only if some
//! action beats the current one by more than [`SWITCH_THRESHOLD`]` * max|R| / (1 - gamma)`,
//! so that ties and rounding cannot make it cycle. Each switch is a strict improvement, so
//! it terminates; at the end `suboptimality = ||T V^pi - V^pi||_inf / (1 - gamma)` (bound 3),
//! at most `SWITCH_THRESHOLD * max|R| / (1 - gamma)^2` plus rounding.
//!
//! # Example
//! ```
//! use mdp_core::{Reward, TabularMdp, Transition};
//! use solvers::{Planner, PolicyIteration, ValueIteration};
//!
//! // Action 0 stays, action 1 switches; only state 1 pays. Optimal: go to 1 and stay.
//! let t = |state, action, next_state| Transition { state, action, next_state, probability: 1.0 };
//! let mdp = TabularMdp::new(2, 2, 0.9, vec![1.0, 0.0], [t(0, 0, 0), t(0, 1, 1), t(1, 0, 1), t(1, 1, 0)])?;
//! let reward = Reward::State(vec![0.0, 1.0]);
//!
//! let exact = PolicyIteration::default().plan(&mdp, &reward, None)?;
//! assert_eq!(exact.policy.as_deterministic(), Some(&[1, 0][..]));
//! assert!((exact.values[1] - 10.0).abs() < 1e-12 && (exact.values[0] - 9.0).abs() < 1e-12);
//!
//! let vi = ValueIteration { tolerance: 1e-8, ..ValueIteration::default() };
//! let plan = vi.plan(&mdp, &reward, None)?;
//! assert_eq!(plan.policy, exact.policy);
//! // Both the values and the policy are certified to 1e-8 * max|R| / (1 - gamma).
//! assert!(plan.suboptimality <= 1e-8 * 1.0 / (1.0 - 0.9));
//! assert!(plan.values.iter().zip(&exact.values).all(|(v, x)| (v - x).abs() <= 1e-7));
//! # Ok::<(), solvers::SolverError>(())
//! ```
//!
//! # References
//! - M. L. Puterman, *Markov Decision Processes*, Wiley 1994, Sec. 6.3 and 6.6.
//! - R. J. Williams and L. C. Baird, *Tight performance bounds on greedy policies based
//!   on imperfect value functions*, Tech. Rep. NU-CCS-93-14, Northeastern Univ., 1993.
//! - J. MacQueen, *A modified dynamic programming method for Markovian decision
//!   problems*, J. Math. Anal. Appl. 14, 1966.

mod backup;
mod kernel;
mod policy_iteration;
mod value_iteration;

pub use backup::{Backup, bellman_backup, greedy_policy, q_values};
pub use policy_iteration::{PolicyIteration, SWITCH_THRESHOLD};
pub use value_iteration::{ACCELERATION_MIN_STATES, SPLIT_MIN_STATES, ValueIteration};

use mdp_core::{MdpError, Policy, Reward, TabularMdp};

/// Errors of the planners.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum SolverError {
    /// The MDP, reward or warm start is inconsistent.
    #[error(transparent)]
    Mdp(#[from] MdpError),
    /// A tolerance or iteration limit is invalid.
    #[error("{name} = {} is invalid: {why}", mdp_core::shown(*value))]
    Config {
        /// Parameter name.
        name: &'static str,
        /// The offending value.
        value: f64,
        /// What is expected.
        why: &'static str,
    },
    /// A reward or a vector of values holds NaN or an infinity.
    #[error("{what} entry {index} is {value:?}, expected a finite number")]
    NonFinite {
        /// `"reward"`, `"warm start"` or `"values"`.
        what: &'static str,
        /// Position of the entry (`state * n_actions + action` for state-action rewards).
        index: usize,
        /// The offending value.
        value: f64,
    },
    /// The iteration limit was hit before the stopping rule held.
    #[error(
        "{planner} did not converge in {iterations} iterations: its certified bound {bound:e} is above the target \
         {tolerance:e} (both in the values' units, not relative)"
    )]
    NotConverged {
        /// Planner name.
        planner: &'static str,
        /// Iterations done.
        iterations: usize,
        /// The certified bound reached (for value iteration, the larger of its policy and
        /// value bounds at the last check).
        bound: f64,
        /// The bound asked for, in the values' units (a planner's relative `tolerance`
        /// times its scale, e.g. `max|R| / (1 - gamma)` for value iteration).
        tolerance: f64,
    },
}

/// `Result` with [`SolverError`].
pub type Result<T, E = SolverError> = std::result::Result<T, E>;

/// What a planner returns.
#[derive(Debug, Clone, PartialEq)]
pub struct Plan {
    /// State values: `V*` up to the planner's accuracy (see [`ValueIteration`] and
    /// [`PolicyIteration`] for what each guarantees).
    pub values: Vec<f64>,
    /// A deterministic policy greedy with respect to `values` (up to rounding, and for
    /// policy iteration up to ties within [`SWITCH_THRESHOLD`]).
    pub policy: Policy,
    /// A certified bound on `max_s (V*(s) - V^policy(s))`: how far the returned policy
    /// is from optimal, in the reward's units.
    pub suboptimality: f64,
    /// Sweeps and checks (value iteration) or policy evaluations (policy iteration) done.
    pub iterations: usize,
}

/// A planner: given an MDP\R and a reward, an (approximately) optimal policy.
pub trait Planner: Sync {
    /// A short name for reports.
    fn name(&self) -> &'static str;

    /// Solves the MDP with `reward`, starting from `warm_start` values if given.
    fn plan(&self, mdp: &TabularMdp, reward: &Reward, warm_start: Option<&[f64]>) -> Result<Plan>;

    /// Binds the planner to `mdp` for many rewards, so that what depends on the MDP
    /// alone (memory layouts, multigrid hierarchies) is built once, as the IRL loop
    /// needs. The answers are those of [`Planner::plan`]. The default binds nothing.
    fn prepare<'a>(&'a self, mdp: &'a TabularMdp) -> Result<Box<dyn PreparedPlanner + 'a>> {
        Ok(Box::new(Unprepared { planner: self, mdp }))
    }
}

/// A planner bound to one MDP by [`Planner::prepare`].
pub trait PreparedPlanner {
    /// Solves the bound MDP with `reward`, starting from `warm_start` values if given.
    fn plan(&mut self, reward: &Reward, warm_start: Option<&[f64]>) -> Result<Plan>;
}

/// The default [`Planner::prepare`]: every call goes to [`Planner::plan`].
struct Unprepared<'a, P: ?Sized> {
    planner: &'a P,
    mdp: &'a TabularMdp,
}

impl<P: Planner + ?Sized> PreparedPlanner for Unprepared<'_, P> {
    fn plan(&mut self, reward: &Reward, warm_start: Option<&[f64]>) -> Result<Plan> {
        self.planner.plan(self.mdp, reward, warm_start)
    }
}

/// The optimal plan, exactly: value iteration to a tight bound (tolerance 1e-8, cheap
/// with the multigrid Newton steps of large MDPs), then policy iteration from its
/// values, which ends on a policy whose values solve Bellman's equation up to the
/// sparse LU's rounding (or, from [`ACCELERATION_MIN_STATES`] states, to the iterative
/// evaluation's certificate; [`Plan::suboptimality`] bounds the rest). What the CLI's
/// `solve` and the experiments' experts use. From 1e-4 to 1e-8, policy iteration's
/// steps fell from 5 to 2 at 128 x 128 and from 13 to 3 at 1024 x 1024 (12.9 s for
/// the whole `apprentice solve` there, against 21.7 s).
pub fn optimal_plan(mdp: &TabularMdp, reward: &Reward) -> Result<Plan> {
    let warm = ValueIteration { tolerance: 1e-8, ..ValueIteration::default() }.plan(mdp, reward, None)?;
    PolicyIteration::default().plan(mdp, reward, Some(&warm.values))
}
