//! Gauss-Seidel value iteration with a certified stopping rule.

use mdp_core::{Evaluator, IterativeEvaluator, Policy, Reward, TabularMdp};

use crate::backup::{WARM_START, check_inputs, jacobi, with_terms};
use crate::kernel::{Kernel, SuccessorMajor, with_kernel};
use crate::{Plan, Planner, PreparedPlanner, Result, SolverError};

/// Value iteration by in-place (Gauss-Seidel) sweeps in alternating directions, stopped
/// by a certificate computed from a Jacobi Bellman residual.
///
/// Stops once both the greedy policy's suboptimality and the values' error are certified
/// to be at most `tolerance * max|R| / (1 - gamma)`, i.e. `tolerance` relative to the
/// largest possible `|V|`; see the crate documentation for the rule and its proof.
#[derive(Debug, Clone, PartialEq)]
pub struct ValueIteration {
    /// Accuracy relative to `max|R| / (1 - gamma)`; finite and positive.
    pub tolerance: f64,
    /// Limit on the number of sweeps (Gauss-Seidel sweeps and residual checks); at least 1.
    pub max_iterations: usize,
}

impl Default for ValueIteration {
    fn default() -> Self {
        Self { tolerance: 1e-6, max_iterations: 1_000_000 }
    }
}

impl ValueIteration {
    /// Checks the parameters.
    pub fn validate(&self) -> Result<()> {
        if !(self.tolerance.is_finite() && self.tolerance > 0.0) {
            return Err(SolverError::Config {
                name: "tolerance",
                value: self.tolerance,
                why: "expected a finite positive number",
            });
        }
        if self.max_iterations == 0 {
            return Err(SolverError::Config { name: "max_iterations", value: 0.0, why: "expected at least 1" });
        }
        Ok(())
    }

    pub(crate) fn solve<K: Kernel + Sync>(
        &self,
        mdp: &TabularMdp,
        kernel: &K,
        scale: f64,
        warm: Option<&[f64]>,
        mut accelerator: Option<&mut IterativeEvaluator<'_>>,
    ) -> Result<Plan> {
        if mdp.n_states() >= SPLIT_MIN_STATES && rayon::current_thread_index().is_none() {
            return mdp_core::on_pool_with_helper(|| self.solve(mdp, kernel, scale, warm, accelerator));
        }
        let (n, gamma) = (mdp.n_states(), mdp.gamma());
        let target = self.tolerance * scale / (1.0 - gamma);
        // The stopping rule is `weight * span(T V - V) <= target`, with the larger of the
        // weights of the two bounds: `gamma / (1 - gamma)` for the policy and
        // `1 / (2 (1 - gamma))` for the shifted values.
        let weight = gamma.max(0.5) / (1.0 - gamma);
        // `|V*| <= max|R| / (1 - gamma)`, so a warm start clamped to that box is no
        // farther from `V*` in any state. It also keeps `T V - V` free of cancellation: from
        // `[3e16, 3e16]` (far outside) the residual rounded to zero and a wrong policy
        // passed the rule.
        let bound = scale / (1.0 - gamma);
        let mut values = warm.map_or_else(|| vec![0.0; n], |w| w.iter().map(|v| v.clamp(-bound, bound)).collect());
        let mut next = vec![0.0; n];
        let mut actions = vec![0; n];
        let mut split = SplitSweeps::new(mdp);
        let mut iterations = 0;
        // A warm start may already be converged: check it before sweeping.
        let mut check = warm.is_some();
        let mut forward = true;
        let mut since_check = 0;
        // Exact Newton steps for a small MDP whose sweeps alone are too slow (see
        // `EXACT_STEPS_AFTER`), built at the first.
        let mut exact: Option<Evaluator<'_>> = None;
        loop {
            // The last allowed sweep is always a check, so that a failure reports a bound.
            if check || iterations + 1 == self.max_iterations {
                split.merge(&mut values);
                let (lo, hi) = split_jacobi(kernel, &values, &mut next, &mut actions);
                iterations += 1;
                let span = hi - lo;
                if weight * span <= target {
                    // MacQueen: V + lo / (1 - gamma) <= V* <= V + hi / (1 - gamma).
                    let shift = 0.5 * (lo + hi) / (1.0 - gamma);
                    values.iter_mut().for_each(|v| *v += shift);
                    let policy = Policy::deterministic(actions, mdp.n_actions())?;
                    let suboptimality = gamma * span / (1.0 - gamma);
                    return Ok(Plan { values, policy, suboptimality, iterations });
                }
                if iterations >= self.max_iterations {
                    let bound = weight * span;
                    return Err(SolverError::NotConverged {
                        planner: self.name(),
                        iterations,
                        bound,
                        tolerance: target,
                    });
                }
                if let Some(evaluator) = accelerator.as_deref_mut() {
                    // A Newton (policy iteration) step: `V^pi = V + (I - gamma P_pi)^{-1} (T V - V)`
                    // for the greedy `pi`, solved only roughly by the multigrid. It moves
                    // the slow components (whole regions whose values are too low) at once.
                    next.iter_mut().zip(&values).for_each(|(r, v)| *r -= v);
                    evaluator.set_policy(&Policy::deterministic(actions.clone(), mdp.n_actions())?)?;
                    let step = evaluator.values_capped(&next, CORRECTION_TOLERANCE, CORRECTION_MAX_ITERATIONS)?;
                    values.iter_mut().zip(&step.solution).for_each(|(v, e)| *v += e);
                    check = false;
                    since_check = 0;
                    continue;
                }
                if exact.is_some() || iterations >= EXACT_STEPS_AFTER {
                    // The same Newton step, exact (one sparse LU): `V` becomes `V^pi`.
                    let evaluator = match &mut exact {
                        Some(evaluator) => evaluator,
                        None => exact.insert(Evaluator::new(mdp)?),
                    };
                    next.iter_mut().zip(&values).for_each(|(r, v)| *r -= v);
                    let policy = Policy::deterministic(actions.clone(), mdp.n_actions())?;
                    let step = evaluator.factorize(&policy)?.values_for(&next);
                    values.iter_mut().zip(&step).for_each(|(v, e)| *v += e);
                    check = false;
                    since_check = 0;
                    continue;
                }
                // Keep the Jacobi step, moved down to its MacQueen lower bound
                // `T V + gamma lo / (1 - gamma) <= V*`. That vector `W` is a sub-solution,
                // `T W >= W` (since `T T V - T V >= gamma P_pi (T V - V) >= gamma lo`), so the
                // sweeps from it increase monotonically to `V*`. From below, Gauss-Seidel
                // sweeps converge much faster here than from a warm start that overshoots
                // somewhere (3x fewer sweeps on the gridworld for a changed reward).
                let shift = gamma * lo / (1.0 - gamma);
                next.iter_mut().for_each(|v| *v += shift);
                std::mem::swap(&mut values, &mut next);
                check = false;
                continue;
            }
            let (lo, hi) = split.sweep(kernel, &mut values, forward);
            forward = !forward;
            iterations += 1;
            since_check += 1;
            // The sweep's own change is not a certificate (it is not `T V - V` for one
            // `V`) but predicts it: check when it would pass.
            let stepping = accelerator.is_some() || exact.is_some();
            check = weight * (hi - lo) <= target
                || (stepping && since_check >= CORRECTION_EVERY)
                || (!stepping && iterations == EXACT_STEPS_AFTER);
        }
    }
}

/// Relative accuracy of the rough Newton steps of an accelerated run. With `1e-2`, the
/// IRL loop's 30 plans at 128 x 128 took 116 steps of 4.1 GMRES iterations (2181
/// sweeps); with `0.15`, 124 steps of 2.5 (2343 sweeps), and the whole run 0.75 s
/// instead of 0.86 s (docs/performance-log.md).
const CORRECTION_TOLERANCE: f64 = 0.15;
/// Sweeps between two Newton steps of an accelerated run.
const CORRECTION_EVERY: usize = 16;
/// Most GMRES iterations of one Newton step; it is not certified (the stopping rule
/// certifies the plan) and stops there. On the 128 x 128 gridworld the steps take about
/// 2.5 (with the W-cycle); on the highway MDP a few took hundreds (at `1e-2`), and were
/// better cut short (docs/performance-log.md).
const CORRECTION_MAX_ITERATIONS: usize = 15;

/// MDPs with fewer states are solved by sweeps alone (the multigrid does not pay), and
/// after 10,000 sweeps by exact Newton steps (see the crate documentation).
pub const ACCELERATION_MIN_STATES: usize = 4096;

/// Sweeps after which an MDP of fewer than [`ACCELERATION_MIN_STATES`] states takes
/// exact Newton (policy iteration) steps, one sparse LU each, every
/// [`CORRECTION_EVERY`] sweeps: sweeps alone need about `log(1 / tolerance) / (1 -
/// gamma)` of them, more than the default `max_iterations` for `gamma` of `0.99999`
/// and above. At `gamma = 0.99` a plan takes a few thousand at most, so no such plan
/// reaches this.
const EXACT_STEPS_AFTER: usize = 10_000;

/// Chains of updates interleaved by [`sweep`].
const LANES: usize = 2;

/// MDPs of at least this many states are swept (and checked) as two blocks of states
/// on two rayon tasks; below it the tasks cost more than they save (with a worker kept
/// ready for them; without it, 2^18 was best). From this size a solve called from
/// outside rayon's pool runs on one of its threads, with a helper task that keeps
/// another worker ready (`mdp_core::on_pool_with_helper`): the two-half tasks of the
/// sweeps and of the multigrid's Newton steps are then cheap joins within the pool, not
/// jobs injected from outside and waited for. The numbers are the same, only the
/// threads differ.
pub const SPLIT_MIN_STATES: usize = 1 << 13;

/// In-place Gauss-Seidel sweeps, as two blocks of states on two rayon tasks from
/// [`SPLIT_MIN_STATES`] states on.
///
/// The first block is swept in place in the values, the second in place in its own copy
/// `shadow`; each reads the other's values as they were before the sweep. The blocks
/// depend only on the number of states, so the numbers do not depend on the number of
/// threads. Between two sweeps only the values that each block reads of the other (the
/// states `lo..mid` and `mid..hi`, about one row of the grid on a gridworld) are
/// exchanged; [`SplitSweeps::merge`] brings the second block back before anything else
/// reads the values.
struct SplitSweeps {
    /// `n / 2` for a split MDP, else `None`.
    mid: Option<usize>,
    /// The states `mid..n` have no successor below `lo`, the states `0..mid` none from `hi` on.
    lo: usize,
    hi: usize,
    shadow: Vec<f64>,
    /// Whether `shadow[mid..]` holds the second block's current values.
    live: bool,
}

impl SplitSweeps {
    fn new(mdp: &TabularMdp) -> Self {
        if mdp.n_states() < SPLIT_MIN_STATES {
            return Self { mid: None, lo: 0, hi: 0, shadow: Vec::new(), live: false };
        }
        Self::halves(mdp)
    }

    /// Split at `n / 2`, whatever the size.
    fn halves(mdp: &TabularMdp) -> Self {
        let n = mdp.n_states();
        let mid = n / 2;
        let successors =
            |states: std::ops::Range<usize>| states.flat_map(|s| mdp.block(s).successors.iter().map(|&j| j as usize));
        let lo = successors(mid..n).fold(mid, usize::min);
        let hi = successors(0..mid).fold(mid, |h, j| h.max(j + 1));
        Self { mid: Some(mid), lo, hi, shadow: vec![0.0; n], live: false }
    }

    /// One sweep; returns the smallest and largest change.
    fn sweep<K: Kernel + Sync>(&mut self, kernel: &K, values: &mut [f64], forward: bool) -> (f64, f64) {
        let n = kernel.n_states();
        let Some(mid) = self.mid else {
            return sweep_states(kernel, values, 0, n, forward);
        };
        let (lo, hi) = (self.lo, self.hi);
        if self.live {
            values[mid..hi].copy_from_slice(&self.shadow[mid..hi]);
            self.shadow[lo..mid].copy_from_slice(&values[lo..mid]);
        } else {
            self.shadow[lo..].copy_from_slice(&values[lo..]);
            self.live = true;
        }
        let other = &mut self.shadow[..];
        let ((lo, hi), (lo2, hi2)) = rayon::join(
            || sweep_states(kernel, values, 0, mid, forward),
            || sweep_states(kernel, other, mid, n, forward),
        );
        (lo.min(lo2), hi.max(hi2))
    }

    /// Brings the second block's values back into `values`.
    fn merge(&mut self, values: &mut [f64]) {
        if let (Some(mid), true) = (self.mid, self.live) {
            values[mid..].copy_from_slice(&self.shadow[mid..]);
            self.live = false;
        }
    }
}

/// [`jacobi`], on two rayon tasks from [`SPLIT_MIN_STATES`] states on (the same numbers).
fn split_jacobi<K: Kernel + Sync>(kernel: &K, values: &[f64], next: &mut [f64], actions: &mut [usize]) -> (f64, f64) {
    let n = kernel.n_states();
    if n < SPLIT_MIN_STATES {
        return jacobi(kernel, values, next, actions);
    }
    let mid = n / 2;
    let (next_a, next_b) = next.split_at_mut(mid);
    let (actions_a, actions_b) = actions.split_at_mut(mid);
    let ((lo, hi), (lo2, hi2)) = rayon::join(
        || jacobi_states(kernel, values, next_a, actions_a, 0),
        || jacobi_states(kernel, values, next_b, actions_b, mid),
    );
    (lo.min(lo2), hi.max(hi2))
}

/// `next[i] = (T V)(first + i)` and its greedy action; returns the range of the change.
fn jacobi_states<K: Kernel>(
    kernel: &K,
    values: &[f64],
    next: &mut [f64],
    actions: &mut [usize],
    first: usize,
) -> (f64, f64) {
    let mut range = Range::default();
    for (i, (out, greedy)) in next.iter_mut().zip(actions.iter_mut()).enumerate() {
        let (v, a) = kernel.value_action(first + i, values);
        *out = v;
        *greedy = a;
        range.add(v - values[first + i]);
    }
    (range.lo, range.hi)
}

/// One in-place Gauss-Seidel sweep over the states `start..end`.
///
/// Forward, the states go in the order `start + i, start + i + h` for `i = 0..h`, `h =
/// (end - start) / 2`, then the last one if the count is odd; backward in the exact
/// reverse. Any order makes a Gauss-Seidel sweep; this one interleaves two chains of
/// updates that rarely depend on each other, so that the processor overlaps them. In
/// the plain order each update waits for the one before, often a neighbour's: measured
/// 1.6x slower on the gridworld (10.9 against 6.5 ns per state at 128 x 128), for the
/// same number of sweeps within 1%.
fn sweep_states<K: Kernel>(kernel: &K, values: &mut [f64], start: usize, end: usize, forward: bool) -> (f64, f64) {
    let h = (end - start) / LANES;
    let tail = start + LANES * h;
    let mut range = Range::default();
    if forward {
        for i in start..start + h {
            for lane in 0..LANES {
                update(kernel, values, i + lane * h, &mut range);
            }
        }
        for s in tail..end {
            update(kernel, values, s, &mut range);
        }
    } else {
        for s in (tail..end).rev() {
            update(kernel, values, s, &mut range);
        }
        for i in (start..start + h).rev() {
            for lane in (0..LANES).rev() {
                update(kernel, values, i + lane * h, &mut range);
            }
        }
    }
    (range.lo, range.hi)
}

/// `V(s) <- (T V)(s)`, recording the change.
#[inline(always)]
fn update<K: Kernel>(kernel: &K, values: &mut [f64], state: usize, range: &mut Range) {
    let v = kernel.value(state, values);
    range.add(v - values[state]);
    values[state] = v;
}

/// A running minimum and maximum.
struct Range {
    lo: f64,
    hi: f64,
}

impl Default for Range {
    fn default() -> Self {
        Self { lo: f64::INFINITY, hi: f64::NEG_INFINITY }
    }
}

impl Range {
    #[inline(always)]
    fn add(&mut self, x: f64) {
        self.lo = if x < self.lo { x } else { self.lo };
        self.hi = if x > self.hi { x } else { self.hi };
    }
}

/// The plan for a zero reward: every policy is optimal and `V* = 0`.
pub(crate) fn zero_plan(mdp: &TabularMdp) -> Result<Plan> {
    Ok(Plan {
        values: vec![0.0; mdp.n_states()],
        policy: Policy::deterministic(vec![0; mdp.n_states()], mdp.n_actions())?,
        suboptimality: 0.0,
        iterations: 0,
    })
}

impl Planner for ValueIteration {
    fn name(&self) -> &'static str {
        "value iteration"
    }

    fn plan(&self, mdp: &TabularMdp, reward: &Reward, warm_start: Option<&[f64]>) -> Result<Plan> {
        self.validate()?;
        let scale = check_inputs(mdp, reward, warm_start, WARM_START)?;
        if scale == 0.0 {
            return zero_plan(mdp);
        }
        PreparedValueIteration::new(self, mdp).run(reward, scale, warm_start)
    }

    fn prepare<'a>(&'a self, mdp: &'a TabularMdp) -> Result<Box<dyn PreparedPlanner + 'a>> {
        self.validate()?;
        Ok(Box::new(PreparedValueIteration::new(self, mdp)))
    }
}

/// [`ValueIteration`] bound to one MDP: the successor-major copy of its transitions and
/// the multigrid hierarchy of its accelerated steps are built once, for every reward.
struct PreparedValueIteration<'a> {
    vi: &'a ValueIteration,
    mdp: &'a TabularMdp,
    model: SuccessorMajor,
    accelerator: Option<IterativeEvaluator<'a>>,
}

impl<'a> PreparedValueIteration<'a> {
    fn new(vi: &'a ValueIteration, mdp: &'a TabularMdp) -> Self {
        let accelerator = (mdp.n_states() >= ACCELERATION_MIN_STATES).then(|| IterativeEvaluator::new(mdp));
        Self { vi, mdp, model: SuccessorMajor::new(mdp), accelerator }
    }

    fn run(&mut self, reward: &Reward, scale: f64, warm_start: Option<&[f64]>) -> Result<Plan> {
        let (vi, mdp, model) = (self.vi, self.mdp, &self.model);
        let accelerator = self.accelerator.as_mut();
        with_terms!(reward, |terms| with_kernel!(mdp, model, terms, |kernel| vi.solve(
            mdp,
            &kernel,
            scale,
            warm_start,
            accelerator
        )))
    }
}

impl PreparedPlanner for PreparedValueIteration<'_> {
    fn plan(&mut self, reward: &Reward, warm_start: Option<&[f64]>) -> Result<Plan> {
        let scale = check_inputs(self.mdp, reward, warm_start, WARM_START)?;
        if scale == 0.0 {
            return zero_plan(self.mdp);
        }
        self.run(reward, scale, warm_start)
    }
}

#[cfg(test)]
mod tests {
    use mdp_core::{MdpError, Transition};

    use super::*;

    /// Three states in a line, `gamma = 0.9`: action 0 moves left, action 1 right (walls
    /// keep the agent in place); only the right end pays.
    fn line() -> (TabularMdp, Reward) {
        let t = |state, action, next_state| Transition { state, action, next_state, probability: 1.0 };
        let mdp = TabularMdp::new(
            3,
            2,
            0.9,
            vec![1.0, 0.0, 0.0],
            [t(0, 0, 0), t(0, 1, 1), t(1, 0, 0), t(1, 1, 2), t(2, 0, 1), t(2, 1, 2)],
        )
        .unwrap();
        (mdp, Reward::State(vec![0.0, 0.0, 1.0]))
    }

    #[test]
    fn parameters_are_validated() {
        for tolerance in [0.0, -1e-6, f64::NAN, f64::INFINITY] {
            let vi = ValueIteration { tolerance, ..ValueIteration::default() };
            assert!(matches!(vi.validate(), Err(SolverError::Config { name: "tolerance", .. })), "{tolerance}");
        }
        let vi = ValueIteration { max_iterations: 0, ..ValueIteration::default() };
        assert!(matches!(vi.validate(), Err(SolverError::Config { name: "max_iterations", .. })));
        let (mdp, reward) = line();
        assert!(matches!(vi.plan(&mdp, &reward, None), Err(SolverError::Config { .. })));
        assert!(ValueIteration::default().validate().is_ok());
    }

    #[test]
    fn one_sweep_is_not_enough() {
        let (mdp, reward) = line();
        let vi = ValueIteration { max_iterations: 1, ..ValueIteration::default() };
        match vi.plan(&mdp, &reward, None) {
            Err(SolverError::NotConverged { planner: "value iteration", iterations: 1, bound, tolerance }) => {
                assert!(bound > tolerance, "bound {bound}, tolerance {tolerance}");
                assert!((tolerance - 1e-6 * 1.0 / (1.0 - 0.9)).abs() < 1e-18);
            }
            other => panic!("expected NotConverged, got {other:?}"),
        }
        let err = vi.plan(&mdp, &reward, None).unwrap_err();
        assert!(err.to_string().starts_with("value iteration did not converge in 1 iterations"), "{err}");
    }

    #[test]
    fn warm_starts_are_checked() {
        let (mdp, reward) = line();
        let vi = ValueIteration::default();
        let err = vi.plan(&mdp, &reward, Some(&[0.0, 0.0])).unwrap_err();
        assert_eq!(
            err,
            SolverError::Mdp(MdpError::Mismatch { what: "warm start values against mdp states", got: 2, expected: 3 })
        );
        let err = vi.plan(&mdp, &reward, Some(&[0.0, f64::NAN, 0.0])).unwrap_err();
        assert!(matches!(err, SolverError::NonFinite { what: "warm start", index: 1, .. }), "{err:?}");
        assert_eq!(err.to_string(), "warm start entry 1 is NaN, expected a finite number");
    }

    #[test]
    fn rewards_are_checked() {
        let (mdp, _) = line();
        let vi = ValueIteration::default();
        let short = Reward::State(vec![1.0, 0.0]);
        assert!(matches!(vi.plan(&mdp, &short, None), Err(SolverError::Mdp(MdpError::Mismatch { got: 2, .. }))));
        let wrong_actions = Reward::StateAction { n_actions: 3, values: vec![0.0; 9] };
        assert!(matches!(
            vi.plan(&mdp, &wrong_actions, None),
            Err(SolverError::Mdp(MdpError::Mismatch { got: 3, expected: 2, .. }))
        ));
        let ragged = Reward::StateAction { n_actions: 2, values: vec![0.0; 7] };
        assert!(matches!(vi.plan(&mdp, &ragged, None), Err(SolverError::Mdp(MdpError::Mismatch { .. }))));
        // `max_abs` alone would read a NaN as zero.
        let nan = Reward::State(vec![f64::NAN, 0.0, 0.0]);
        assert!(matches!(vi.plan(&mdp, &nan, None), Err(SolverError::NonFinite { what: "reward", index: 0, .. })));
        let huge = Reward::State(vec![f64::MAX, 0.0, 0.0]);
        let err = vi.plan(&mdp, &huge, None).unwrap_err();
        assert!(matches!(err, SolverError::Config { name: "max |reward|", .. }));
        // The value in exponent form, not its 309 digits.
        assert_eq!(
            err.to_string(),
            "max |reward| = 1.7976931348623157e308 is invalid: the value scale max |reward| / (1 - gamma) overflows"
        );
    }

    #[test]
    fn a_zero_reward_returns_at_once() {
        let (mdp, _) = line();
        let zero = Reward::StateAction { n_actions: 2, values: vec![0.0; 6] };
        for warm in [None, Some(&[5.0, -1.0, 2.0][..])] {
            let plan = ValueIteration::default().plan(&mdp, &zero, warm).unwrap();
            assert_eq!(plan.iterations, 0);
            assert!(plan.suboptimality.abs() < f64::MIN_POSITIVE);
            assert!(plan.values.iter().all(|v| v.abs() < f64::MIN_POSITIVE));
            assert_eq!(plan.policy.as_deterministic(), Some(&[0, 0, 0][..]));
        }
    }

    #[test]
    fn the_bounds_can_be_tight() {
        // Two states, gamma = 1/2: action 0 stays, action 1 switches; R = (0, 1), so
        // V* = (1, 2). From V = 0: T V = (0, 1), span 1, so the policy bound is
        // gamma span / (1 - gamma) = 1 and the value bound span / (2 (1 - gamma)) = 1; the
        // target with tolerance 1/2 is 1/2 * 1 / (1 - gamma) = 1 and the first check passes.
        // Greedy w.r.t. 0 ties in state 0 and keeps action 0: the policy (stay, stay) is
        // worth (0, 2), a loss of exactly 1; the values V + 1 = (1, 1) are off by exactly 1.
        let t = |state, action, next_state| Transition { state, action, next_state, probability: 1.0 };
        let mdp = TabularMdp::new(2, 2, 0.5, vec![1.0, 0.0], [t(0, 0, 0), t(0, 1, 1), t(1, 0, 1), t(1, 1, 0)]).unwrap();
        let reward = Reward::State(vec![0.0, 1.0]);
        let vi = ValueIteration { tolerance: 0.5, ..ValueIteration::default() };
        let plan = vi.plan(&mdp, &reward, Some(&[0.0, 0.0])).unwrap();
        assert_eq!(plan.iterations, 1);
        assert_eq!(plan.policy.as_deterministic(), Some(&[0, 0][..]));
        let v_pi = mdp_core::policy_values(&mdp, &reward, &plan.policy).unwrap();
        assert!((v_pi[0] - 0.0).abs() < 1e-15 && (v_pi[1] - 2.0).abs() < 1e-15, "{v_pi:?}");
        assert!((plan.suboptimality - 1.0).abs() < 1e-15, "{}", plan.suboptimality);
        assert!((plan.values[0] - 1.0).abs() < 1e-15 && (plan.values[1] - 1.0).abs() < 1e-15, "{:?}", plan.values);
    }

    #[test]
    fn below_gamma_one_half_the_values_bound_decides() {
        // The MDP above at gamma = 1/4: V* = (1/3, 4/3). From V = 0, span(T V - V) = 1;
        // the policy bound gamma span / (1 - gamma) = 1/3 meets the target 1/4 * 1 / (1 -
        // gamma) = 1/3, but the values bound span / (2 (1 - gamma)) = 2/3 does not
        // (stopping there would give the shifted values (2/3, 2/3), 2/3 from V*(1)): the
        // rule must weigh the span by max(gamma, 1/2) and go on.
        let t = |state, action, next_state| Transition { state, action, next_state, probability: 1.0 };
        let mdp =
            TabularMdp::new(2, 2, 0.25, vec![1.0, 0.0], [t(0, 0, 0), t(0, 1, 1), t(1, 0, 1), t(1, 1, 0)]).unwrap();
        let reward = Reward::State(vec![0.0, 1.0]);
        let target = 0.25 / (1.0 - 0.25);
        let plan = ValueIteration { tolerance: 0.25, ..ValueIteration::default() }
            .plan(&mdp, &reward, Some(&[0.0, 0.0]))
            .unwrap();
        assert!(plan.iterations > 1, "stopped at the first check: {plan:?}");
        let v_star = [1.0 / 3.0, 4.0 / 3.0];
        for (v, exact) in plan.values.iter().zip(v_star) {
            assert!((v - exact).abs() <= target, "{v} against {exact}");
        }
        assert!(plan.suboptimality <= target, "{}", plan.suboptimality);
    }

    #[test]
    fn a_near_miss_warm_start_is_not_accepted() {
        // Warm start V* + a perturbation that misses the stopping rule by a factor 2: the
        // first check must fail, and the answer still meet the target.
        let (mdp, reward) = line();
        let v_star = [8.1, 9.0, 10.0];
        let tolerance = 1e-6;
        let target = tolerance * 1.0 / (1.0 - 0.9);
        // V = V* - (0, 0, d): (T V - V) = (0, -0.9 d, 0.1 d) (state 2 stays), span d; the
        // rule is max(gamma, 1/2) span / (1 - gamma) = 9 d <= target. (Below V*(2) = 10,
        // which is the bound max|R| / (1 - gamma) that a warm start is clamped to.)
        let d = 2.0 * target / 9.0;
        let warm = [v_star[0], v_star[1], v_star[2] - d];
        let plan = ValueIteration { tolerance, ..ValueIteration::default() }.plan(&mdp, &reward, Some(&warm)).unwrap();
        assert!(plan.iterations > 1);
        assert!(plan.suboptimality <= target);
        for (v, exact) in plan.values.iter().zip(v_star) {
            assert!((v - exact).abs() <= target, "{v} against {exact}");
        }
    }

    #[test]
    fn the_line_is_solved_in_closed_form() {
        // Go right everywhere: V*(2) = 1 / (1 - gamma) = 10, V*(1) = 9, V*(0) = 8.1.
        let (mdp, reward) = line();
        let plan = ValueIteration { tolerance: 1e-10, ..ValueIteration::default() }.plan(&mdp, &reward, None).unwrap();
        assert_eq!(plan.policy.as_deterministic(), Some(&[1, 1, 1][..]));
        let tolerance = 1e-10 * 10.0;
        for (v, exact) in plan.values.iter().zip([8.1, 9.0, 10.0]) {
            assert!((v - exact).abs() <= tolerance, "{v} against {exact}");
        }
        assert!(plan.suboptimality <= tolerance);
        // Warm-started from its own answer, the first check passes.
        let again = ValueIteration { tolerance: 1e-10, ..ValueIteration::default() }
            .plan(&mdp, &reward, Some(&plan.values))
            .unwrap();
        assert_eq!(again.iterations, 1);
    }

    /// The split sweeps exchange only the bands the halves read of each other; they give
    /// the bits of the plain definition (each half reads a copy of the other's values as
    /// they were before the sweep), on a banded MDP and on one with long jumps.
    #[test]
    fn split_sweeps_exchange_only_what_the_halves_read() {
        use crate::backup::StateReward;
        use crate::kernel::ActionMajor;
        let (n, n_actions) = (61, 2);
        for (jump, band) in [(3, (27, 33)), (40, (0, 61))] {
            let mut transitions = Vec::new();
            for s in 0..n {
                for a in 0..n_actions {
                    // Moves by `step` either way, or stays where a move would leave the line.
                    let step = if a == 0 { 1 } else { jump };
                    let (up, down) = (if s + step < n { 0.5 } else { 0.0 }, if s >= step { 0.3 } else { 0.0 });
                    transitions.push(Transition { state: s, action: a, next_state: s, probability: 1.0 - up - down });
                    if up > 0.0 {
                        transitions.push(Transition { state: s, action: a, next_state: s + step, probability: up });
                    }
                    if down > 0.0 {
                        transitions.push(Transition { state: s, action: a, next_state: s - step, probability: down });
                    }
                }
            }
            let mdp = TabularMdp::new(n, n_actions, 0.95, vec![1.0 / n as f64; n], transitions).unwrap();
            let reward: Vec<f64> = (0..n).map(|s| ((s * 7919) % 13) as f64 / 13.0 - 0.4).collect();
            let kernel = ActionMajor { mdp: &mdp, reward: StateReward(&reward) };
            let mut split = SplitSweeps::halves(&mdp);
            let mid = n / 2;
            assert_eq!((split.lo, split.hi), band);
            let mut values: Vec<f64> = (0..n).map(|s| (s % 5) as f64 * 0.1).collect();
            let mut plain = values.clone();
            for sweep in 0..5 {
                let forward = sweep % 3 != 1;
                let got = split.sweep(&kernel, &mut values, forward);
                let mut other = plain.clone();
                let a = sweep_states(&kernel, &mut plain, 0, mid, forward);
                let b = sweep_states(&kernel, &mut other, mid, n, forward);
                plain[mid..].copy_from_slice(&other[mid..]);
                assert_eq!(got, (a.0.min(b.0), a.1.max(b.1)));
                if sweep == 2 {
                    split.merge(&mut values);
                    assert_eq!(values, plain);
                }
            }
            split.merge(&mut values);
            assert!(values.iter().zip(&plain).all(|(x, y)| x.to_bits() == y.to_bits()), "jump {jump}");
        }
    }

    /// A warm start far outside `|V| <= max|R| / (1 - gamma)` is clamped to that box:
    /// from `[3e16, 3e16]` the residual `T V - V` used to round to zero, and the plan
    /// certified the wrong policy `[0, 0]` with values `[-8, -8]`.
    #[test]
    fn huge_warm_starts_are_clamped_not_certified() {
        let t = |state, action, next_state| Transition { state, action, next_state, probability: 1.0 };
        // Action 0 stays, action 1 moves to the other state; state 0 pays 1.
        let mdp = TabularMdp::new(2, 2, 0.9, vec![0.5, 0.5], [t(0, 0, 0), t(0, 1, 1), t(1, 0, 1), t(1, 1, 0)]).unwrap();
        let reward = Reward::State(vec![1.0, 0.0]);
        for warm in [[3e16, 3e16], [1e17, 1e17], [1e308, -1e308], [-1e300, 5.0]] {
            let plan = ValueIteration::default().plan(&mdp, &reward, Some(&warm)).unwrap();
            assert_eq!(plan.policy.as_deterministic(), Some(&[0, 1][..]), "warm {warm:?}");
            for (v, exact) in plan.values.iter().zip([10.0, 9.0]) {
                assert!((v - exact).abs() <= 1e-6 * 10.0, "warm {warm:?}: {v} against {exact}");
            }
        }
    }

    /// Discounts close to 1: the sweeps alone would need about `log(1 / tolerance) /
    /// (1 - gamma)` of them (over the default limit from `0.99999`), so after
    /// `EXACT_STEPS_AFTER` the plan takes exact Newton steps. Checked against the line's
    /// closed form `V*(s) = gamma^(2 - s) / (1 - gamma)` and against policy iteration.
    #[test]
    fn discounts_close_to_one_converge_by_exact_steps() {
        for gamma in [0.99999, 0.9999999, 1.0 - 1e-12] {
            let t = |state, action, next_state| Transition { state, action, next_state, probability: 1.0 };
            let mdp = TabularMdp::new(
                3,
                2,
                gamma,
                vec![1.0, 0.0, 0.0],
                [t(0, 0, 0), t(0, 1, 1), t(1, 0, 0), t(1, 1, 2), t(2, 0, 1), t(2, 1, 2)],
            )
            .unwrap();
            let reward = line().1;
            let plan = ValueIteration::default().plan(&mdp, &reward, None).unwrap();
            assert!(plan.iterations > EXACT_STEPS_AFTER, "gamma {gamma}: {} sweeps", plan.iterations);
            assert!(plan.iterations < EXACT_STEPS_AFTER + 100, "gamma {gamma}: {} sweeps", plan.iterations);
            assert_eq!(plan.policy.as_deterministic(), Some(&[1, 1, 1][..]));
            let target = ValueIteration::default().tolerance / (1.0 - gamma);
            for s in 0..3 {
                let exact = gamma.powi(2 - s as i32) / (1.0 - gamma);
                assert!(
                    (plan.values[s] - exact).abs() <= target,
                    "gamma {gamma}, state {s}: {} against {exact}",
                    plan.values[s]
                );
            }
            assert!(plan.suboptimality <= target);
            // Policy iteration's tie threshold, `1e-12 max|R| / (1 - gamma)`, is 1 at the last.
            if gamma < 0.9999999 + 1e-12 {
                let pi = crate::PolicyIteration::default().plan(&mdp, &reward, None).unwrap();
                assert_eq!(pi.policy, plan.policy, "gamma {gamma}");
            }
        }
    }
}
