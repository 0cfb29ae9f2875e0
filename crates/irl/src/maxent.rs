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
//! policy exactly (one sparse LU, [`mdp_core::Evaluator`], with the entropy-augmented
//! reward `sum_a pi(a | s) (R(s, a) - log pi(a | s))`), then set `pi <- exp(Q -
//! log sum_a exp Q)`, computed as `exp(Q - max Q)` divided by its sum. Like policy iteration it improves monotonically and
//! converges fast (it is Newton's method on the soft Bellman equation). Once the soft
//! Bellman residual `||log sum_a exp Q_V(., a) - V||_inf` of the evaluated values is
//! below the tolerance (which bounds `||V - V*||_inf` by that residual over
//! `1 - gamma`), one more step is taken and its policy returned with its exact values:
//! the residual of an evaluated policy is a KL divergence, second order in the
//! policy's error, so the policy that first passes is accurate only to the square root
//! of the tolerance, its soft-greedy successor to the tolerance itself. Each step costs
//! one factorisation; no `S x A x S` tensor is built.
//!
//! # Learning `w`
//! The discounted MaxEnt dual `g(w) = D . V_w - w . mu_E` is convex and smooth, with
//! gradient `mu(pi_w) - mu_E` (`d V_w / d w` is the discounted feature count of
//! `pi_w`), so its minimiser matches the expert's feature expectations whenever they
//! are attainable by a policy of full support. [`maxent`] minimises it by gradient
//! descent with Barzilai-Borwein step lengths and a non-monotone Armijo backtracking
//! line search on `g` (Grippo-Lampariello-Lucidi, memory 10), from `w = 0`, each
//! soft solve warm-started from the previous values; it stops when `||mu_E -
//! mu(pi_w)||_2 <= tolerance` or after `max_iterations` steps. When `mu_E` (an estimate
//! from few demonstrations, say) is not attainable, `g` is unbounded below and `w`
//! grows until the iteration limit.

use std::collections::VecDeque;

use mdp_core::{Evaluator, Features, Policy, Reward, TabularMdp, dot, features_from_visitation};
use solvers::SolverError;

use crate::beyond::{BeyondIteration, BeyondMethod, BeyondOutcome, check_inputs, distance};
use crate::error::{IrlError, Result, check_finite, check_length};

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
        check_soft_tolerance(self.soft_tolerance)
    }
}

fn check_soft_tolerance(value: f64) -> Result<()> {
    if value.is_finite() && value > 0.0 {
        Ok(())
    } else {
        Err(IrlError::Config { name: "soft_tolerance", value, why: "expected a finite positive number" })
    }
}

/// The solution of the soft Bellman equation for one reward.
#[derive(Debug, Clone)]
pub struct SoftPlan {
    /// `V`, the exact soft values of [`SoftPlan::policy`] (entropy-augmented reward).
    pub values: Vec<f64>,
    /// The stochastic policy `exp(Q_U - log sum_a exp Q_U)` for the values `U` of the
    /// previous step, which already met the tolerance; `V` are its exact values.
    pub policy: Policy,
    /// Its discounted state visitation `d` (sums to `1 / (1 - gamma)`).
    pub visitation: Vec<f64>,
    /// The soft Bellman residual `||log sum_a exp Q_V(., a) - V||_inf`; the distance
    /// from `V` to the soft-optimal values is at most `residual / (1 - gamma)`.
    pub residual: f64,
    /// Soft policy-iteration steps (factorisations).
    pub iterations: usize,
}

/// Solves the soft Bellman equation for `reward` by soft policy iteration (see the
/// module documentation), until the residual is at most `tolerance * (max |R| + ln
/// |A|)`. It starts from the soft-greedy policy `exp(Q_U - log sum_a exp Q_U)` of the
/// values `U = warm_start` (zero if `None`), as a [`Planner`](solvers::Planner)'s warm
/// start: the previous reward's values give a close start when the reward changes a
/// little.
///
/// Errors if the reward or the warm start do not fit `mdp`, or with
/// [`SolverError::NotConverged`] after [`SOFT_MAX_ITERATIONS`] steps.
pub fn soft_plan(mdp: &TabularMdp, reward: &Reward, tolerance: f64, warm_start: Option<&[f64]>) -> Result<SoftPlan> {
    check_soft_tolerance(tolerance)?;
    soft_plan_with(&Evaluator::new(mdp)?, reward, tolerance, warm_start)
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

fn soft_plan_with(
    evaluator: &Evaluator<'_>,
    reward: &Reward,
    tolerance: f64,
    warm_start: Option<&[f64]>,
) -> Result<SoftPlan> {
    let mdp = evaluator.mdp();
    let (n, n_actions) = (mdp.n_states(), mdp.n_actions());
    let target = tolerance * (reward.max_abs() + (n_actions as f64).ln());
    let zeros;
    let start = match warm_start {
        Some(v) => {
            check_length("soft warm start values", v, n)?;
            check_finite("soft warm start values", v)?;
            v
        }
        None => {
            zeros = vec![0.0; n];
            &zeros
        }
    };
    let mut policy = Policy::stochastic(soft_greedy(mdp, reward, start)?.0, n_actions)?;
    let mut residual = f64::INFINITY;
    let mut passed = false;
    for iteration in 1..=SOFT_MAX_ITERATIONS {
        let system = evaluator.factorize(&policy)?;
        let soft_reward: Vec<f64> = (0..n)
            .map(|s| {
                let mut r = 0.0;
                policy.for_each_action(s, |a, p| r += p * (reward.get(s, a) - p.ln()));
                r
            })
            .collect();
        let values = system.values_for(&soft_reward);
        let (table, step_residual) = soft_greedy(mdp, reward, &values)?;
        residual = step_residual;
        if passed {
            let visitation = system.visitation();
            return Ok(SoftPlan { values, policy, visitation, residual, iterations: iteration });
        }
        // The residual of an evaluated policy is a KL divergence, second order in the
        // policy's error: a policy that passes may still be off to first order in the
        // square root of the tolerance. Its soft-greedy successor is accurate to first
        // order in the residual, so that is the one returned, with its own values.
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
/// The outcome holds that one stochastic policy with weight 1, its exact `mu`, the
/// final `w`, and one history entry per accepted step (`t` the gradient norm).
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
    let evaluator = Evaluator::new(mdp)?;
    let evaluate = |w: Vec<f64>, warm: Option<&[f64]>| -> Result<Point> {
        let plan = soft_plan_with(&evaluator, &features.reward(&w)?, config.soft_tolerance, warm)?;
        let mu = features_from_visitation(features, &plan.policy, &plan.visitation);
        let objective = dot(mdp.initial(), &plan.values) - dot(&w, mu_expert);
        let gradient: Vec<f64> = mu.iter().zip(mu_expert).map(|(m, e)| m - e).collect();
        Ok(Point { w, plan, mu, objective, gradient })
    };
    let entry =
        |p: &Point| BeyondIteration { t: distance(mu_expert, &p.mu), w: p.w.clone(), mu: p.mu.clone(), policy: None };

    let mut current = evaluate(vec![0.0; k], None)?;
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
            match evaluate(w, Some(&current.plan.values)) {
                Ok(candidate) => {
                    // Round-off, plus how far each computed g may be below the true one
                    // (V <= V* <= V + residual / (1 - gamma)).
                    let slack = 1e-12 * (1.0 + reference.abs())
                        + (current.plan.residual + candidate.plan.residual) / (1.0 - mdp.gamma());
                    if candidate.objective <= reference - ARMIJO * step * gg + slack {
                        break candidate;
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
    use mdp_core::Transition;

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
        assert!(matches!(soft_plan(&mdp, &reward, 0.0, None), Err(IrlError::Config { .. })));
    }
}
