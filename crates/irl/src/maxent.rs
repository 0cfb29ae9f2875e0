//! Maximum-entropy IRL (Ziebart, Maas, Bagnell & Dey, AAAI 2008) for the
//! infinite-horizon discounted MDPs of this crate.
//!
//! # The soft-optimal policy
//! For a reward `R = w . phi` the soft Bellman equation
//!
//! `Q(s, a) = R(s, a) + gamma sum_s' P(s' | s, a) V(s')`, `V(s) = log sum_a exp Q(s, a)`
//!
//! has a unique solution (the right-hand side is a `gamma`-contraction in the sup
//! norm), and the soft-optimal policy is `pi_w(a | s) = exp(Q(s, a) - V(s))`: the
//! policy maximising the discounted reward plus the discounted entropy of its
//! actions. [`soft_plan`] solves it by *soft policy iteration*: evaluate the current
//! policy (with the entropy-augmented reward `r_pi(s) = sum_a pi(a | s) (R(s, a) - log
//! pi(a | s))`), then set `pi <- exp(Q - log sum_a exp Q)`, computed as `exp(Q - max
//! Q)` divided by its sum. With exact evaluations it improves monotonically, like
//! policy iteration, and converges fast (it is Newton's method on the soft Bellman
//! equation). No `S x A x S` tensor is built.
//!
//! # What a soft plan guarantees
//! The soft Bellman residual `||log sum_a exp Q_V(., a) - V||_inf` of *any* `V` bounds
//! `||V - V*||_inf` by that residual over `1 - gamma` (the soft Bellman operator is a
//! `gamma`-contraction). [`SoftPlan::residual`] is computed from the returned values
//! themselves, so this certificate holds however they were obtained. For values `V`
//! of a policy `pi` the residual splits as
//!
//! `log sum_a exp Q_V - V = (r_pi + gamma P_pi V - V) + KL(pi || exp(Q_V - log sum_a exp Q_V))`,
//!
//! the linear (evaluation) residual, zero for exact values, plus a KL divergence,
//! second order in the policy's error. So the policy whose values first pass the
//! tolerance is accurate only to the square root of it; one more step is taken, and its
//! soft-greedy successor (accurate to first order in the residual) is returned with its
//! own values and visitation. How each step evaluates its policy depends on the size:
//!
//! - **Fewer than 4096 states: exact.** One sparse LU per step ([`mdp_core::Evaluator`]);
//!   the values and the discounted visitation `d` are those of the policy up to rounding.
//! - **4096 states or more: certified iterative.** Each step is solved by the
//!   multigrid-preconditioned GMRES of [`mdp_core::IterativeEvaluator`], warm-started
//!   from the previous step's values (whose linear residual for the new policy is exactly
//!   their soft residual). The steps before the last are inexact Newton steps: they only
//!   reduce that residual by `min(0.1, residual / (max |R| + ln |A|))`, which keeps the
//!   quadratic convergence at a fraction of the work. The returned step has a linear
//!   residual at most a tenth of the target, so its `V` is within
//!   `0.1 tolerance (max |R| + ln |A|) / (1 - gamma)` of the policy's exact values, and
//!   its visitation is certified to `||d - d_pi||_1 <= 1e-10 / (1 - gamma)` (each entry
//!   of the feature expectations from it within `1e-10 max |phi| / (1 - gamma)`, about
//!   `1e-8 max |phi|` at `gamma = 0.99`). The work per step grows about linearly with the
//!   MDP, where an LU grows faster; if the GMRES iteration limit is reached the evaluator
//!   falls back to the LU, and the same bounds hold.
//!
//! # Learning `w`
//! The discounted MaxEnt dual `g(w) = D . V_w - w . mu_E` is convex and smooth, with
//! gradient `mu(pi_w) - mu_E` (`d V_w / d w` is the discounted feature count of
//! `pi_w`), so its minimiser matches the expert's feature expectations whenever they
//! are attainable by a policy of full support. [`maxent`] minimises it by gradient
//! descent with Barzilai-Borwein step lengths and a non-monotone Armijo backtracking
//! line search on `g` (Grippo-Lampariello-Lucidi, memory 10), from `w = 0`, each
//! soft solve warm-started from the previous values; it stops when `||mu_E -
//! mu(pi_w)||_2 <= tolerance` or after `max_iterations` steps, with `mu(pi_w)` from the
//! visitation as above (exact below 4096 states, certified far below any useful
//! tolerance from 4096 on, where it is computed only for the steps the line search
//! accepts, warm-started from the previous one). When `mu_E` (an estimate from few
//! demonstrations, say) is not attainable, `g` is unbounded below and `w` grows until
//! the iteration limit.

use std::collections::VecDeque;

use mdp_core::{
    Evaluator, Features, IterativeEvaluator, MuSolver, Policy, Reward, TabularMdp, dot, features_from_visitation,
};
use solvers::SolverError;

use crate::beyond::{BeyondIteration, BeyondMethod, BeyondOutcome, check_inputs, distance};
use crate::error::{IrlError, Result, check_finite, check_length};
use crate::learn::MU_TOLERANCE;

/// Most soft policy-iteration steps of one [`soft_plan`].
pub const SOFT_MAX_ITERATIONS: usize = 200;

/// The parameters of [`maxent`].
#[derive(Debug, Clone, PartialEq)]
pub struct MaxEntConfig {
    /// Stop when `||mu_E - mu(pi_w)||_2 <= tolerance` (unscaled, like
    /// [`Config::epsilon`](crate::Config::epsilon)).
    pub tolerance: f64,
    /// Most gradient steps.
    pub max_iterations: usize,
    /// The soft Bellman residual at which [`soft_plan`] stops, relative to
    /// `max |R| + ln |A|` (the scale of one step's entropy-augmented reward).
    pub soft_tolerance: f64,
}

impl Default for MaxEntConfig {
    /// `tolerance = 0.1`, 200 steps, `soft_tolerance = 1e-10`.
    fn default() -> Self {
        Self { tolerance: 0.1, max_iterations: 200, soft_tolerance: 1e-10 }
    }
}

impl MaxEntConfig {
    /// Checks that the tolerances are finite, `tolerance >= 0` and `soft_tolerance > 0`.
    pub fn validate(&self) -> Result<()> {
        if !(self.tolerance.is_finite() && self.tolerance >= 0.0) {
            return Err(IrlError::Config {
                name: "tolerance",
                value: self.tolerance,
                why: "expected a finite non-negative distance",
            });
        }
        check_soft_tolerance("soft_tolerance", self.soft_tolerance)
    }
}

/// Checks a soft-planning tolerance; `name` is what the caller calls it.
fn check_soft_tolerance(name: &'static str, value: f64) -> Result<()> {
    if value.is_finite() && value > 0.0 {
        Ok(())
    } else {
        Err(IrlError::Config { name, value, why: "expected a finite positive number" })
    }
}

/// The solution of the soft Bellman equation for one reward.
#[derive(Debug, Clone, PartialEq)]
pub struct SoftPlan {
    /// `V`, the soft values of [`SoftPlan::policy`] (entropy-augmented reward): exact
    /// below 4096 states, within `0.1 tolerance (max |R| + ln |A|) / (1 - gamma)` of
    /// them (sup norm, certified) from 4096 states on.
    pub values: Vec<f64>,
    /// The stochastic policy `exp(Q_U - log sum_a exp Q_U)` for the values `U` of the
    /// previous step, which already met the tolerance; `V` are its values.
    pub policy: Policy,
    /// Its discounted state visitation `d` (sums to `1 / (1 - gamma)`): exact below
    /// 4096 states, certified to `||d - d_pi||_1 <= 1e-10 / (1 - gamma)` from 4096 on.
    pub visitation: Vec<f64>,
    /// The soft Bellman residual `||log sum_a exp Q_V(., a) - V||_inf`; the distance
    /// from `V` to the soft-optimal values is at most `residual / (1 - gamma)`.
    pub residual: f64,
    /// Soft policy-iteration steps, i.e. policy evaluations: one sparse LU each below
    /// 4096 states, one (warm-started, possibly truncated) iterative solve each from 4096
    /// on. The returned plan's visitation is one more solve on the iterative path.
    pub iterations: usize,
}

/// Solves the soft Bellman equation for `reward` by soft policy iteration (see the
/// module documentation for what is guaranteed below and from 4096 states), until the
/// residual is at most `tolerance * (max |R| + ln |A|)`; the plan returned is the step
/// after the one that met it. It starts from the soft-greedy policy `exp(Q_U - log
/// sum_a exp Q_U)` of the values `U = warm_start` (zero if `None`), as a
/// [`Planner`](solvers::Planner)'s warm start: the previous reward's values give a close
/// start when the reward changes a little.
///
/// Errors if the reward or the warm start do not fit `mdp`, or with
/// [`SolverError::NotConverged`] after [`SOFT_MAX_ITERATIONS`] steps.
pub fn soft_plan(mdp: &TabularMdp, reward: &Reward, tolerance: f64, warm_start: Option<&[f64]>) -> Result<SoftPlan> {
    check_soft_tolerance("tolerance", tolerance)?;
    let mut evaluator = SoftEvaluator::new(mdp)?;
    soft_solve(&mut evaluator, reward, tolerance, warm_start)?.into_plan(&mut evaluator, None)
}

/// The soft-greedy policy table `exp(Q_V - log sum_a exp Q_V)` for `values`, and the
/// soft Bellman residual `||log sum_a exp Q_V - V||_inf`.
fn soft_greedy(mdp: &TabularMdp, reward: &Reward, values: &[f64]) -> Result<(Vec<f64>, f64)> {
    let mut table = solvers::q_values(mdp, reward, values)?;
    let mut residual: f64 = 0.0;
    for (row, &v) in table.chunks_exact_mut(mdp.n_actions()).zip(values) {
        let max = row.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        row.iter_mut().for_each(|q| *q = (*q - max).exp());
        let sum: f64 = row.iter().sum();
        residual = residual.max((max + sum.ln() - v).abs());
        // Divide by the sum rather than subtract the log-sum-exp in the exponent:
        // with |Q| ~ 1e5 the latter's rounding (an ulp of 1e5 is 1.5e-11) leaves rows
        // summing to 1 +- 1e-11, which evaluation amplifies by |V| / (1 - gamma).
        row.iter_mut().for_each(|p| *p /= sum);
    }
    if residual.is_nan() {
        return Err(IrlError::NonFinite { what: "soft values", index: 0, value: residual });
    }
    Ok((table, residual))
}

/// On the iterative path, the returned step's linear residual `||r_pi - (I - gamma
/// P_pi) V||_inf` is at most this fraction of the soft target: its `V` is then within
/// `FINAL_FRACTION * target / (1 - gamma)` of the policy's exact values.
const FINAL_FRACTION: f64 = 0.1;

/// On the iterative path, each step before the last is an inexact Newton step: it
/// reduces the linear residual of its warm start (the previous step's soft residual
/// `rho`) by the factor `min(FORCING, rho / scale)`, with `scale = max |R| + ln |A|`, or
/// only to the final accuracy if that is looser. The factor falls with `rho`, so the
/// steps keep the quadratic convergence of exact soft policy iteration (about as many
/// steps; on the 128x128 gridworld, for a quarter of the inner iterations).
const FORCING: f64 = 0.1;

/// How each soft policy-iteration step evaluates its policy: one sparse LU (exact) on
/// MDPs of fewer than [`MuSolver::ITERATIVE_MIN_STATES`] states, the multigrid-preconditioned
/// iterative solve (certified by its residual) on larger ones.
enum SoftEvaluator<'m> {
    Exact(Evaluator<'m>),
    Iterative(Box<IterativeEvaluator<'m>>),
}

impl<'m> SoftEvaluator<'m> {
    fn new(mdp: &'m TabularMdp) -> Result<Self> {
        Ok(if mdp.n_states() >= MuSolver::ITERATIVE_MIN_STATES {
            SoftEvaluator::Iterative(Box::new(IterativeEvaluator::new(mdp)))
        } else {
            SoftEvaluator::Exact(Evaluator::new(mdp)?)
        })
    }

    fn mdp(&self) -> &'m TabularMdp {
        match self {
            SoftEvaluator::Exact(evaluator) => evaluator.mdp(),
            SoftEvaluator::Iterative(evaluator) => evaluator.mdp(),
        }
    }

    /// The values of `policy` for the per-state rewards `soft_reward`: exact, or from
    /// `warm` to a linear residual of at most `accuracy` (sup norm). With `last`, the exact
    /// path also returns the visitation from the same factorisation; the iterative path
    /// leaves it to [`SoftEvaluator::visitation`].
    fn evaluate(
        &mut self,
        policy: &Policy,
        soft_reward: &[f64],
        accuracy: f64,
        warm: &[f64],
        last: bool,
    ) -> Result<(Vec<f64>, Option<Vec<f64>>)> {
        match self {
            SoftEvaluator::Exact(evaluator) => {
                let system = evaluator.factorize(policy)?;
                Ok((system.values_for(soft_reward), last.then(|| system.visitation())))
            }
            SoftEvaluator::Iterative(evaluator) => {
                evaluator.set_policy(policy)?;
                let scale = soft_reward.iter().fold(0.0f64, |m, r| m.max(r.abs()));
                let relative = if scale > 0.0 { (accuracy / scale).min(1.0) } else { 0.0 };
                Ok((evaluator.values_for(soft_reward, relative, Some(warm))?.solution, None))
            }
        }
    }

    /// The discounted visitation of `policy`: exact, or certified within `MU_TOLERANCE /
    /// (1 - gamma)` in the 1-norm, iterated from `warm` if given.
    fn visitation(&mut self, policy: &Policy, warm: Option<&[f64]>) -> Result<Vec<f64>> {
        match self {
            SoftEvaluator::Exact(evaluator) => Ok(evaluator.factorize(policy)?.visitation()),
            SoftEvaluator::Iterative(evaluator) => {
                evaluator.set_policy(policy)?;
                Ok(evaluator.visitation(MU_TOLERANCE, warm)?.solution)
            }
        }
    }
}

/// A [`SoftPlan`] whose visitation may still be missing (the iterative path computes it
/// only for the plans the line search accepts).
struct SoftSolution {
    values: Vec<f64>,
    policy: Policy,
    visitation: Option<Vec<f64>>,
    residual: f64,
    iterations: usize,
}

impl SoftSolution {
    fn into_plan(self, evaluator: &mut SoftEvaluator<'_>, warm_visitation: Option<&[f64]>) -> Result<SoftPlan> {
        let visitation = match self.visitation {
            Some(visitation) => visitation,
            None => evaluator.visitation(&self.policy, warm_visitation)?,
        };
        let Self { values, policy, residual, iterations, .. } = self;
        Ok(SoftPlan { values, policy, visitation, residual, iterations })
    }
}

fn soft_solve(
    evaluator: &mut SoftEvaluator<'_>,
    reward: &Reward,
    tolerance: f64,
    warm_start: Option<&[f64]>,
) -> Result<SoftSolution> {
    let mdp = evaluator.mdp();
    let (n, n_actions) = (mdp.n_states(), mdp.n_actions());
    let scale = reward.max_abs() + (n_actions as f64).ln();
    let target = tolerance * scale;
    let final_accuracy = FINAL_FRACTION * target;
    let mut values = match warm_start {
        Some(v) => {
            check_length("soft warm start values", v, n)?;
            check_finite("soft warm start values", v)?;
            v.to_vec()
        }
        None => vec![0.0; n],
    };
    let (table, mut residual) = soft_greedy(mdp, reward, &values)?;
    let mut policy = Policy::stochastic(table, n_actions)?;
    let mut passed = false;
    for iteration in 1..=SOFT_MAX_ITERATIONS {
        let soft_reward: Vec<f64> = (0..n)
            .map(|s| {
                let mut r = 0.0;
                policy.for_each_action(s, |a, p| r += p * (reward.get(s, a) - p.ln()));
                r
            })
            .collect();
        // `policy` is soft-greedy for the previous `values` U, so U's linear residual
        // for it, `r_pi + gamma P_pi U - U = log sum_a exp Q_U - U`, is U's soft
        // residual: the iterative solve starts there and, before the last step, only
        // reduces it by the forcing factor.
        let forcing = FORCING.min(residual / scale.max(f64::MIN_POSITIVE));
        let accuracy = if passed { final_accuracy } else { final_accuracy.max(forcing * residual) };
        let (step_values, visitation) = evaluator.evaluate(&policy, &soft_reward, accuracy, &values, passed)?;
        values = step_values;
        let (table, step_residual) = soft_greedy(mdp, reward, &values)?;
        residual = step_residual;
        if passed {
            return Ok(SoftSolution { values, policy, visitation, residual, iterations: iteration });
        }
        // The soft residual is the linear residual plus a KL divergence, second order
        // in the policy's error: a policy that passes may still be off to first order
        // in the square root of the tolerance. Its soft-greedy successor is accurate to
        // first order in the residual, so that is the one returned, with its own values.
        passed = residual <= target;
        policy = Policy::stochastic(table, n_actions)?;
    }
    Err(SolverError::NotConverged {
        planner: "soft policy iteration",
        iterations: SOFT_MAX_ITERATIONS,
        bound: residual,
        tolerance: target,
    }
    .into())
}

/// A soft solve for `w`, with the MaxEnt dual `g(w) = D . V_w - w . mu_E`, before its
/// gradient is known.
struct Candidate {
    w: Vec<f64>,
    solution: SoftSolution,
    objective: f64,
}

/// One evaluated point of the MaxEnt dual.
struct Point {
    w: Vec<f64>,
    plan: SoftPlan,
    mu: Vec<f64>,
    /// `g(w) = D . V_w - w . mu_E`.
    objective: f64,
    /// `mu(pi_w) - mu_E`.
    gradient: Vec<f64>,
}

/// Memory of the non-monotone line search.
const LINE_SEARCH_MEMORY: usize = 10;
/// Armijo's sufficient-decrease constant.
const ARMIJO: f64 = 1e-4;
/// Step halvings before the line search gives up.
const MAX_HALVINGS: usize = 50;

/// Maximum-entropy IRL (see the module documentation): the soft-optimal policy of the
/// reward `w . phi` whose feature expectations match `mu_E`.
///
/// The outcome holds that one stochastic policy with weight 1, its `mu` (exact below
/// 4096 states, each entry certified within `1e-10 max |phi| / (1 - gamma)` from 4096
/// on), the final `w`, and one history entry per accepted step (`t` the gradient norm).
/// `converged` says whether `||mu_E - mu(pi_w)||_2 <= tolerance`. `w` is not
/// normalised: its scale is the inverse temperature of the soft-optimal policy.
pub fn maxent(
    mdp: &TabularMdp,
    features: &Features,
    mu_expert: &[f64],
    config: &MaxEntConfig,
) -> Result<BeyondOutcome> {
    config.validate()?;
    let k = check_inputs(mdp, features, mu_expert)?;
    let mut evaluator = SoftEvaluator::new(mdp)?;
    let solve = |evaluator: &mut SoftEvaluator<'_>, w: Vec<f64>, warm: Option<&[f64]>| -> Result<Candidate> {
        let solution = soft_solve(evaluator, &features.reward(&w)?, config.soft_tolerance, warm)?;
        let objective = dot(mdp.initial(), &solution.values) - dot(&w, mu_expert);
        Ok(Candidate { w, solution, objective })
    };
    let accept = |evaluator: &mut SoftEvaluator<'_>, c: Candidate, warm: Option<&[f64]>| -> Result<Point> {
        let plan = c.solution.into_plan(evaluator, warm)?;
        let mu = features_from_visitation(features, &plan.policy, &plan.visitation);
        let gradient: Vec<f64> = mu.iter().zip(mu_expert).map(|(m, e)| m - e).collect();
        Ok(Point { w: c.w, plan, mu, objective: c.objective, gradient })
    };
    let entry =
        |p: &Point| BeyondIteration { t: distance(mu_expert, &p.mu), w: p.w.clone(), mu: p.mu.clone(), policy: None };

    let first = solve(&mut evaluator, vec![0.0; k], None)?;
    let mut current = accept(&mut evaluator, first, None)?;
    let mut history = vec![entry(&current)];
    let mut recent = VecDeque::from([current.objective]);
    let first_step = (1.0 - mdp.gamma()).powi(2);
    let mut step = first_step;
    let mut steps = 0;
    let mut converged = false;
    'descent: loop {
        let gg = dot(&current.gradient, &current.gradient);
        if gg.sqrt() <= config.tolerance {
            converged = true;
            break;
        }
        if steps == config.max_iterations {
            break;
        }
        let reference = recent.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        let mut halvings = 0;
        let next = loop {
            let w: Vec<f64> = current.w.iter().zip(&current.gradient).map(|(w, g)| w - step * g).collect();
            match solve(&mut evaluator, w, Some(&current.plan.values)) {
                Ok(candidate) => {
                    // Round-off, plus how far each computed g may be from the true one
                    // (|V - V*| <= residual / (1 - gamma) entrywise).
                    let slack = 1e-12 * (1.0 + reference.abs())
                        + (current.plan.residual + candidate.solution.residual) / (1.0 - mdp.gamma());
                    if candidate.objective <= reference - ARMIJO * step * gg + slack {
                        break accept(&mut evaluator, candidate, Some(&current.plan.visitation))?;
                    }
                }
                // A step so long that the soft values are out of floating-point reach
                // is rejected like one that does not decrease g.
                Err(IrlError::Planner(SolverError::NotConverged { .. })) => {}
                Err(e) => return Err(e),
            }
            halvings += 1;
            if halvings > MAX_HALVINGS {
                // No decrease even for tiny steps: round-off has the last word.
                break 'descent;
            }
            step *= 0.5;
        };
        // Barzilai-Borwein: s.s / s.y, with s = w' - w and y = g' - g (s.y >= 0 by convexity).
        let s: Vec<f64> = next.w.iter().zip(&current.w).map(|(a, b)| a - b).collect();
        let y: Vec<f64> = next.gradient.iter().zip(&current.gradient).map(|(a, b)| a - b).collect();
        let sy = dot(&s, &y);
        step = if sy > 0.0 { dot(&s, &s) / sy } else { 2.0 * step };
        step = step.clamp(1e-8 * first_step, 1e8 * first_step);
        current = next;
        steps += 1;
        history.push(entry(&current));
        recent.push_back(current.objective);
        if recent.len() > LINE_SEARCH_MEMORY {
            recent.pop_front();
        }
    }
    if let Some(last) = history.last_mut() {
        last.policy = Some(0);
    }
    Ok(BeyondOutcome {
        method: BeyondMethod::MaxEnt,
        mu_expert: mu_expert.to_vec(),
        policies: vec![current.plan.policy],
        mus: vec![current.mu],
        weights: vec![1.0],
        w: current.w,
        history,
        iterations: steps,
        converged,
        game_value: None,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use envs_gridworld::{Gridworld, GridworldConfig};
    use mdp_core::{Transition, feature_expectations};

    #[test]
    fn soft_values_of_a_single_state_in_closed_form() {
        // One state, two self-loop actions with rewards 0 and 1:
        // V = log(e^(0 + g V) + e^(1 + g V)) = g V + log(1 + e), so V = log(1 + e) / (1 - g).
        let t = |action| Transition { state: 0, action, next_state: 0, probability: 1.0 };
        let mdp = TabularMdp::new(1, 2, 0.5, vec![1.0], [t(0), t(1)]).unwrap();
        let reward = Reward::StateAction { n_actions: 2, values: vec![0.0, 1.0] };
        let plan = soft_plan(&mdp, &reward, 1e-12, None).unwrap();
        let v = (1.0 + 1f64.exp()).ln() / 0.5;
        assert!((plan.values[0] - v).abs() < 1e-10, "{} vs {v}", plan.values[0]);
        let p1 = 1f64.exp() / (1.0 + 1f64.exp());
        assert!((plan.policy.probability(0, 1) - p1).abs() < 1e-10);
        assert!(matches!(soft_plan(&mdp, &reward, 0.0, None), Err(IrlError::Config { name: "tolerance", .. })));
    }

    /// The 64x64 gridworld with 8x8 macrocells: 4096 states, the smallest MDP on the
    /// iterative path.
    fn large_world() -> Gridworld {
        let world =
            Gridworld::new(&GridworldConfig { size: 64, macrocell: 8, ..GridworldConfig::default() }, 4).unwrap();
        assert!(world.mdp().n_states() >= MuSolver::ITERATIVE_MIN_STATES);
        world
    }

    /// `max_s |log sum_a exp Q_V(s, a) - V(s)|`, with `Q_V` summed here from the MDP's
    /// successor blocks (not by `solvers::q_values`).
    fn soft_bellman_residual(mdp: &TabularMdp, reward: &Reward, values: &[f64]) -> f64 {
        let mut residual: f64 = 0.0;
        for (s, &v) in values.iter().enumerate() {
            let block = mdp.block(s);
            let q: Vec<f64> = (0..mdp.n_actions())
                .map(|a| {
                    let next: f64 =
                        block.successors.iter().zip(block.row(a)).map(|(&t, p)| p * values[t as usize]).sum();
                    reward.get(s, a) + mdp.gamma() * next
                })
                .collect();
            let max = q.iter().copied().fold(f64::NEG_INFINITY, f64::max);
            let lse = max + q.iter().map(|x| (x - max).exp()).sum::<f64>().ln();
            residual = residual.max((lse - v).abs());
        }
        residual
    }

    fn sup_distance(a: &[f64], b: &[f64]) -> f64 {
        a.iter().zip(b).fold(0.0, |m: f64, (x, y)| m.max((x - y).abs()))
    }

    #[test]
    fn iterative_soft_plan_matches_the_lu_within_its_certificates() {
        let world = large_world();
        let (mdp, phi) = (world.mdp(), world.features());
        let gamma = mdp.gamma();
        let (n, n_actions) = (mdp.n_states(), mdp.n_actions());
        // A peaked soft policy: |R| up to about 20 (the inverse temperatures maxent reaches).
        let w: Vec<f64> = world.true_weights().iter().map(|x| 40.0 * x).collect();
        let reward = phi.reward(&w).unwrap();
        let tolerance = 1e-10;
        let target = tolerance * (reward.max_abs() + (n_actions as f64).ln());
        // Rounding of the LU's own answers and of the residuals, in value units.
        let rounding = 1e-12 * reward.max_abs().max(1.0) / (1.0 - gamma);

        let iterative = soft_plan(mdp, &reward, tolerance, None).unwrap();
        let mut exact_evaluator = SoftEvaluator::Exact(Evaluator::new(mdp).unwrap());
        let exact = soft_solve(&mut exact_evaluator, &reward, tolerance, None)
            .unwrap()
            .into_plan(&mut exact_evaluator, None)
            .unwrap();

        // Both solve the soft Bellman equation to the tolerance, and the residuals they
        // report are those recomputed here.
        for plan in [&iterative, &exact] {
            let residual = soft_bellman_residual(mdp, &reward, &plan.values);
            assert!(plan.residual <= target, "residual {:e} above {target:e}", plan.residual);
            assert!(
                (residual - plan.residual).abs() <= 1e-12 * (1.0 + reward.max_abs()),
                "{residual:e} vs {:e}",
                plan.residual
            );
        }
        // Both are within residual / (1 - gamma) of V*, hence of each other.
        let gap = sup_distance(&iterative.values, &exact.values);
        let bound = (iterative.residual + exact.residual) / (1.0 - gamma) + rounding;
        assert!(gap <= bound, "soft values differ by {gap:e}, certified {bound:e}");

        // The iterative values and visitation of its own policy, against the LU's.
        let lu = Evaluator::new(mdp).unwrap();
        let system = lu.factorize(&iterative.policy).unwrap();
        let soft_reward: Vec<f64> = (0..n)
            .map(|s| {
                let mut r = 0.0;
                iterative.policy.for_each_action(s, |a, p| r += p * (reward.get(s, a) - p.ln()));
                r
            })
            .collect();
        let gap = sup_distance(&iterative.values, &system.values_for(&soft_reward));
        let bound = FINAL_FRACTION * target / (1.0 - gamma) + rounding;
        assert!(gap <= bound, "values of the policy off by {gap:e}, certified {bound:e}");
        let d_exact = system.visitation();
        let gap: f64 = iterative.visitation.iter().zip(&d_exact).map(|(a, b)| (a - b).abs()).sum();
        let bound = MU_TOLERANCE / (1.0 - gamma) + 1e-12 / (1.0 - gamma);
        assert!(gap <= bound, "visitation off by {gap:e} in the 1-norm, certified {bound:e}");
        // Truncated steps do not cost soft policy-iteration steps (a few more at most).
        assert!(iterative.iterations <= exact.iterations + 3, "{} vs {}", iterative.iterations, exact.iterations);

        // Warm-started from its own values, one more step suffices to pass and one to return.
        let again = soft_plan(mdp, &reward, tolerance, Some(&iterative.values)).unwrap();
        assert!(again.iterations <= 2, "{} steps from a converged start", again.iterations);
        assert!(sup_distance(&again.values, &iterative.values) <= 2.0 * target / (1.0 - gamma) + rounding);
    }

    #[test]
    fn maxent_on_the_iterative_path_matches_a_soft_optimal_expert() {
        // The expert is soft-optimal for some w, so mu_E is attainable; maxent must match
        // it, with mu certified against the exact (LU) feature expectations.
        let world = large_world();
        let (mdp, phi) = (world.mdp(), world.features());
        let w: Vec<f64> = world.true_weights().iter().map(|x| 10.0 * x).collect();
        let expert = soft_plan(mdp, &phi.reward(&w).unwrap(), 1e-10, None).unwrap();
        let mu_e = feature_expectations(mdp, phi, &expert.policy).unwrap();
        let config = MaxEntConfig { tolerance: 0.1, max_iterations: 200, ..MaxEntConfig::default() };
        let outcome = maxent(mdp, phi, &mu_e, &config).unwrap();
        assert!(outcome.converged, "not converged after {} steps: t = {}", outcome.iterations, outcome.distance());
        let exact = feature_expectations(mdp, phi, &outcome.policies[0]).unwrap();
        let max_phi = 1.0;
        let bound = MU_TOLERANCE * max_phi / (1.0 - mdp.gamma()) + 1e-10;
        let gap = sup_distance(&outcome.mus[0], &exact);
        assert!(gap <= bound, "mu off by {gap:e}, certified {bound:e}");
        assert!(distance(&mu_e, &exact) <= config.tolerance + bound * (phi.n_features() as f64).sqrt());
    }
}
