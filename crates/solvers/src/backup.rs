//! The Bellman backup `(T V)(s) = max_a [R(s, a) + gamma sum_s' P(s' | s, a) V(s')]`,
//! its greedy policy and the error bounds that follow from its residual.

use mdp_core::{MdpError, Policy, Reward, SuccessorBlock, TabularMdp};

use crate::kernel::{ActionMajor, Kernel};
use crate::{Result, SolverError};

/// How a kernel reads the reward: `R(s, a) = state(s) + action(s, a)`.
///
/// State rewards have `action = 0` and `STATE_ONLY`: the maximum over the actions is then
/// taken over `gamma E_a` alone (`0.0 + x` is not folded away by the compiler, because
/// of `-0.0`, so the kernels skip it explicitly) and `R(s)` is added once.
pub(crate) trait RewardTerms: Copy {
    /// Whether `action` is identically zero (the reward depends on the state alone).
    const STATE_ONLY: bool;
    fn state(self, state: usize) -> f64;
    fn action(self, state: usize, action: usize) -> f64;
}

#[derive(Clone, Copy)]
pub(crate) struct StateReward<'a>(pub(crate) &'a [f64]);

impl RewardTerms for StateReward<'_> {
    const STATE_ONLY: bool = true;
    #[inline(always)]
    fn state(self, state: usize) -> f64 {
        self.0[state]
    }
    #[inline(always)]
    fn action(self, _state: usize, _action: usize) -> f64 {
        0.0
    }
}

#[derive(Clone, Copy)]
pub(crate) struct StateActionReward<'a> {
    pub(crate) values: &'a [f64],
    pub(crate) n_actions: usize,
}

impl RewardTerms for StateActionReward<'_> {
    const STATE_ONLY: bool = false;
    #[inline(always)]
    fn state(self, _state: usize) -> f64 {
        0.0
    }
    #[inline(always)]
    fn action(self, state: usize, action: usize) -> f64 {
        self.values[state * self.n_actions + action]
    }
}

/// `R(s, a) - R(s) + gamma E_a`, the part of `Q(s, a)` that depends on the action.
#[inline(always)]
pub(crate) fn q_term<R: RewardTerms>(reward: R, state: usize, action: usize, gamma: f64, expectation: f64) -> f64 {
    if R::STATE_ONLY { gamma * expectation } else { reward.action(state, action) + gamma * expectation }
}

/// Calls `$body` with `$terms` bound to the monomorphised reading of `$reward`.
macro_rules! with_terms {
    ($reward:expr, |$terms:ident| $body:expr) => {
        match $reward {
            mdp_core::Reward::State(values) => {
                let $terms = $crate::backup::StateReward(values);
                $body
            }
            mdp_core::Reward::StateAction { n_actions, values } => {
                let $terms = $crate::backup::StateActionReward { values, n_actions: *n_actions };
                $body
            }
        }
    };
}
pub(crate) use with_terms;

/// `sum_j row[j] * values[successors[j]]`, summed in the order of `successors`.
#[inline(always)]
fn expectation(row: &[f64], successors: &[u32], values: &[f64]) -> f64 {
    let mut acc = 0.0;
    for (p, &next) in row.iter().zip(successors) {
        acc += p * values[next as usize];
    }
    acc
}

/// Calls `f(action, E_a)` with `E_a = sum_s' P(s' | s, a) V(s')`, in increasing action order.
#[inline(always)]
fn for_each_expectation(block: SuccessorBlock<'_>, values: &[f64], mut f: impl FnMut(usize, f64)) {
    let k = block.successors.len();
    // `split_at` rather than `chunks_exact`, which divides by `k` in every state.
    let mut rest = block.probabilities;
    let mut action = 0;
    while !rest.is_empty() {
        let (row, tail) = rest.split_at(k);
        rest = tail;
        f(action, expectation(row, block.successors, values));
        action += 1;
    }
}

/// The backed-up value of one state and its greedy action (the lowest index among ties).
///
/// All actions are computed from the one successor block: the successor values are read
/// from the same few cache lines.
#[inline(always)]
pub(crate) fn backup_state<R: RewardTerms>(
    block: SuccessorBlock<'_>,
    values: &[f64],
    reward: R,
    state: usize,
    gamma: f64,
) -> (f64, usize) {
    let mut best = f64::NEG_INFINITY;
    let mut best_action = 0;
    for_each_expectation(block, values, |action, e| {
        let q = q_term(reward, state, action, gamma, e);
        if q > best {
            best = q;
            best_action = action;
        }
    });
    (reward.state(state) + best, best_action)
}

/// The backed-up value of one state, without the argmax; equal to `backup_state(..).0`.
#[inline(always)]
pub(crate) fn backup_value<R: RewardTerms>(
    block: SuccessorBlock<'_>,
    values: &[f64],
    reward: R,
    state: usize,
    gamma: f64,
) -> f64 {
    let mut best = f64::NEG_INFINITY;
    for_each_expectation(block, values, |action, e| {
        let q = q_term(reward, state, action, gamma, e);
        best = if q > best { q } else { best };
    });
    reward.state(state) + best
}

/// `Q(state, action)` for one action.
#[inline(always)]
pub(crate) fn q_value<R: RewardTerms>(
    block: SuccessorBlock<'_>,
    values: &[f64],
    reward: R,
    state: usize,
    action: usize,
    gamma: f64,
) -> f64 {
    reward.state(state) + q_term(reward, state, action, gamma, expectation(block.row(action), block.successors, values))
}

/// One Jacobi backup `next = T values`, the greedy actions w.r.t. `values`, and the
/// smallest and largest entry of the residual `T values - values`.
pub(crate) fn jacobi<K: Kernel>(kernel: &K, values: &[f64], next: &mut [f64], actions: &mut [usize]) -> (f64, f64) {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for (s, (out, greedy)) in next.iter_mut().zip(actions.iter_mut()).enumerate().take(kernel.n_states()) {
        let (v, a) = kernel.value_action(s, values);
        *out = v;
        *greedy = a;
        let d = v - values[s];
        lo = if d < lo { d } else { lo };
        hi = if d > hi { d } else { hi };
    }
    (lo, hi)
}

/// How errors name the values that [`check_inputs`] checks.
#[derive(Clone, Copy)]
pub(crate) struct Values {
    pub(crate) name: &'static str,
    pub(crate) length: &'static str,
}

/// Values handed to a helper.
pub(crate) const VALUES: Values = Values { name: "values", length: "values against mdp states" };
/// A planner's warm start.
pub(crate) const WARM_START: Values = Values { name: "warm start", length: "warm start values against mdp states" };

/// Checks that `reward` and the optional `values` fit `mdp` and are finite; returns
/// the reward scale `max |R|`.
pub(crate) fn check_inputs(mdp: &TabularMdp, reward: &Reward, values: Option<&[f64]>, what: Values) -> Result<f64> {
    let n = mdp.n_states();
    reward.check(mdp).map_err(|e| match e {
        MdpError::NonFinite { what, index, value } => SolverError::NonFinite { what, index, value },
        e => e.into(),
    })?;
    if let Some(values) = values {
        if values.len() != n {
            return Err(MdpError::Mismatch { what: what.length, got: values.len(), expected: n }.into());
        }
        if let Some(index) = values.iter().position(|v| !v.is_finite()) {
            return Err(SolverError::NonFinite { what: what.name, index, value: values[index] });
        }
    }
    let scale = reward.max_abs();
    if !(scale / (1.0 - mdp.gamma())).is_finite() {
        return Err(SolverError::Config {
            name: "max |reward|",
            value: scale,
            why: "the value scale max |reward| / (1 - gamma) overflows",
        });
    }
    Ok(scale)
}

/// The result of one Bellman backup of some values `V` (see [`bellman_backup`]).
#[derive(Debug, Clone, PartialEq)]
pub struct Backup {
    /// `T V`.
    pub values: Vec<f64>,
    /// The greedy policy w.r.t. `V`: `argmax_a Q_V(s, a)`, the lowest action index among
    /// ties. It satisfies `T_policy V = T V`.
    pub policy: Policy,
    /// `min_s (T V - V)(s)`.
    pub residual_min: f64,
    /// `max_s (T V - V)(s)`.
    pub residual_max: f64,
    gamma: f64,
}

impl Backup {
    /// The Bellman residual `||T V - V||_inf`.
    pub fn residual(&self) -> f64 {
        self.residual_max.abs().max(self.residual_min.abs())
    }

    /// The span `max_s (T V - V)(s) - min_s (T V - V)(s)`, at most twice the residual.
    pub fn span(&self) -> f64 {
        self.residual_max - self.residual_min
    }

    /// A certified bound on `max_s (V*(s) - V^pi(s))` for the greedy policy `pi` =
    /// [`Backup::policy`]: `gamma span(T V - V) / (1 - gamma)`, which is at most the
    /// Williams-Baird bound `2 gamma ||T V - V||_inf / (1 - gamma)`. See the crate
    /// documentation for the derivation.
    pub fn greedy_suboptimality(&self) -> f64 {
        self.gamma * self.span() / (1.0 - self.gamma)
    }

    /// When `V` is the exact value `V^mu` of a policy `mu`, a certified bound on
    /// `max_s (V*(s) - V^mu(s))`: `||T V - V||_inf / (1 - gamma)`.
    pub fn evaluated_policy_suboptimality(&self) -> f64 {
        self.residual() / (1.0 - self.gamma)
    }

    /// Componentwise bounds on `V*` (MacQueen 1966; Puterman 1994, Sec. 6.6):
    /// `V + min(T V - V) / (1 - gamma) <= V* <= V + max(T V - V) / (1 - gamma)`,
    /// returned as the two constants added to `V`.
    pub fn optimal_value_offsets(&self) -> (f64, f64) {
        (self.residual_min / (1.0 - self.gamma), self.residual_max / (1.0 - self.gamma))
    }
}

/// One Jacobi Bellman backup of `values`: `T V`, the greedy policy w.r.t. `V` and the
/// residual `T V - V`, from which [`Backup`] derives certified bounds.
///
/// Errors if the reward or `values` do not fit `mdp` or hold a non-finite number.
pub fn bellman_backup(mdp: &TabularMdp, reward: &Reward, values: &[f64]) -> Result<Backup> {
    check_inputs(mdp, reward, Some(values), VALUES)?;
    let n = mdp.n_states();
    let mut next = vec![0.0; n];
    let mut actions = vec![0; n];
    let (lo, hi) =
        with_terms!(reward, |terms| jacobi(&ActionMajor { mdp, reward: terms }, values, &mut next, &mut actions));
    Ok(Backup {
        values: next,
        policy: Policy::deterministic(actions, mdp.n_actions())?,
        residual_min: lo,
        residual_max: hi,
        gamma: mdp.gamma(),
    })
}

/// The greedy policy w.r.t. `values`: in each state the action maximising
/// `Q_V(s, a) = R(s, a) + gamma sum_s' P(s' | s, a) V(s')`, the lowest index among ties.
pub fn greedy_policy(mdp: &TabularMdp, reward: &Reward, values: &[f64]) -> Result<Policy> {
    Ok(bellman_backup(mdp, reward, values)?.policy)
}

/// The action values `Q_V(s, a)` as a row-major `n_states x n_actions` table.
pub fn q_values(mdp: &TabularMdp, reward: &Reward, values: &[f64]) -> Result<Vec<f64>> {
    check_inputs(mdp, reward, Some(values), VALUES)?;
    let (n, n_actions, gamma) = (mdp.n_states(), mdp.n_actions(), mdp.gamma());
    let mut q = vec![0.0; n * n_actions];
    with_terms!(reward, |terms| {
        for (s, row) in q.chunks_exact_mut(n_actions).enumerate() {
            let block = mdp.block(s);
            for (a, out) in row.iter_mut().enumerate() {
                *out = q_value(block, values, terms, s, a, gamma);
            }
        }
    });
    Ok(q)
}

#[cfg(test)]
mod tests {
    use mdp_core::Transition;

    use super::*;

    /// Two states, `gamma = 0.5`: action 0 stays, action 1 switches; `R = (0, 1)`.
    /// `V* = (1, 2)`: switch in 0, stay in 1.
    fn switch() -> (TabularMdp, Reward) {
        let t = |state, action, next_state| Transition { state, action, next_state, probability: 1.0 };
        let mdp = TabularMdp::new(2, 2, 0.5, vec![1.0, 0.0], [t(0, 0, 0), t(0, 1, 1), t(1, 0, 1), t(1, 1, 0)]).unwrap();
        (mdp, Reward::State(vec![0.0, 1.0]))
    }

    #[test]
    fn the_backup_of_the_optimal_values_is_a_fixed_point() {
        let (mdp, reward) = switch();
        let backup = bellman_backup(&mdp, &reward, &[1.0, 2.0]).unwrap();
        assert!(backup.residual() < 1e-15 && backup.span() < 1e-15);
        assert!(backup.greedy_suboptimality() < 1e-15 && backup.evaluated_policy_suboptimality() < 1e-15);
        assert_eq!(backup.policy.as_deterministic(), Some(&[1, 0][..]));
        let q = q_values(&mdp, &reward, &[1.0, 2.0]).unwrap();
        for (x, y) in q.iter().zip([0.5, 1.0, 2.0, 1.5]) {
            assert!((x - y).abs() < 1e-15, "{q:?}");
        }
    }

    #[test]
    fn the_bounds_follow_the_residual() {
        // From V = 0: T V = (0, 1), r = (0, 1); greedy (stay, stay) ties in 0 and keeps action 0.
        let (mdp, reward) = switch();
        let backup = bellman_backup(&mdp, &reward, &[0.0, 0.0]).unwrap();
        assert_eq!(backup.values, vec![0.0, 1.0]);
        assert_eq!(backup.policy.as_deterministic(), Some(&[0, 0][..]));
        assert!((backup.residual_min).abs() < 1e-15 && (backup.residual_max - 1.0).abs() < 1e-15);
        // gamma span / (1 - gamma) = 1; the greedy policy's values are (0, 2): loss 1, tight.
        assert!((backup.greedy_suboptimality() - 1.0).abs() < 1e-15);
        // MacQueen: V* in V + [0, 2], and V* = (1, 2) is.
        let (lo, hi) = backup.optimal_value_offsets();
        assert!(lo.abs() < 1e-15 && (hi - 2.0).abs() < 1e-15);
        assert_eq!(greedy_policy(&mdp, &reward, &[0.0, 0.0]).unwrap(), backup.policy);
    }

    #[test]
    fn helpers_check_their_inputs() {
        let (mdp, reward) = switch();
        let err = bellman_backup(&mdp, &reward, &[0.0]).unwrap_err();
        assert_eq!(
            err,
            SolverError::Mdp(MdpError::Mismatch { what: "values against mdp states", got: 1, expected: 2 })
        );
        assert!(matches!(
            q_values(&mdp, &reward, &[0.0, f64::INFINITY]),
            Err(SolverError::NonFinite { what: "values", index: 1, .. })
        ));
        assert!(greedy_policy(&mdp, &Reward::State(vec![0.0; 3]), &[0.0, 0.0]).is_err());
    }
}
