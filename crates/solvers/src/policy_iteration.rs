//! Policy iteration with exact evaluation: sparse LU, or a certified multigrid solve on
//! large MDPs.

use mdp_core::{Evaluator, IterativeEvaluator, Policy, Reward, TabularMdp, policy_reward};

use crate::backup::{RewardTerms, WARM_START, backup_state, check_inputs, q_value, with_terms};
use crate::value_iteration::{ACCELERATION_MIN_STATES, zero_plan};
use crate::{Plan, Planner, Result, SolverError};

/// Relative threshold below which an improvement is a tie: an action replaces the
/// current one only if its `Q` is larger by more than `SWITCH_THRESHOLD * max|R| / (1 - gamma)`.
///
/// The LU evaluation is accurate to about `1e-16 * cond(I - gamma P_pi)`, with
/// `cond <= (1 + gamma) / (1 - gamma)` in the sup norm, far below this threshold for any
/// `gamma` up to `0.9999`; the iterative one (large MDPs) is certified to a tenth of it.
pub const SWITCH_THRESHOLD: f64 = 1e-12;

/// Howard's policy iteration: exact evaluation of the current deterministic policy,
/// then greedy improvement, until no state improves.
///
/// On MDPs of fewer than [`ACCELERATION_MIN_STATES`] states each evaluation is one
/// sparse LU of `I - gamma P_pi` ([`mdp_core::Evaluator`], symbolic factorisation
/// shared by all policies). On larger ones it is [`mdp_core::IterativeEvaluator`]'s
/// multigrid solve, warm-started from the previous policy's values (the first from the
/// plan's warm start, if one is given, else from zero): rough at first
/// (`1e-7` relative, switching only actions that are better by more than twice that
/// error, so each switch is a true improvement), then, once no such switch is left,
/// certified to `||v - V^pi||_inf <= 1e-13 max|R| / (1 - gamma)` and improved by the
/// usual rule until no state improves. Its work and memory grow about linearly with
/// the MDP, where the LU's grow faster (5 s and 3 GB per factorisation were reported at
/// a million states).
///
/// Use it when exact values are needed: the returned values are `V^pi` to rounding (or
/// to that certificate), and `pi` is optimal up to [`SWITCH_THRESHOLD`] (see the crate
/// documentation); [`Plan::suboptimality`] is computed from the returned values.
#[derive(Debug, Clone, PartialEq)]
pub struct PolicyIteration {
    /// Limit on the number of policy evaluations; at least 1.
    pub max_iterations: usize,
}

impl Default for PolicyIteration {
    fn default() -> Self {
        Self { max_iterations: 1_000 }
    }
}

impl PolicyIteration {
    /// Checks the parameters.
    pub fn validate(&self) -> Result<()> {
        if self.max_iterations == 0 {
            return Err(SolverError::Config { name: "max_iterations", value: 0.0, why: "expected at least 1" });
        }
        Ok(())
    }

    fn solve<R: RewardTerms>(
        &self,
        mdp: &TabularMdp,
        reward: &Reward,
        terms: R,
        scale: f64,
        warm: Option<&[f64]>,
    ) -> Result<Plan> {
        let (n, n_actions, gamma) = (mdp.n_states(), mdp.n_actions(), mdp.gamma());
        let threshold = SWITCH_THRESHOLD * scale / (1.0 - gamma);
        let mut evaluator = PolicyEvaluator::new(mdp, warm)?;
        let zeros;
        let start = match warm {
            Some(values) => values,
            None => {
                zeros = vec![0.0; n];
                &zeros
            }
        };
        let mut actions: Vec<usize> = (0..n).map(|s| backup_state(mdp.block(s), start, terms, s, gamma).1).collect();
        let mut bound = f64::INFINITY;
        // Iterative evaluations start rough (see `ROUGH_TOLERANCE`); `rough` is the
        // accuracy of the current one, zero once they are tight.
        let mut rough = if evaluator.is_exact() { 0.0 } else { ROUGH_TOLERANCE };
        for iterations in 1..=self.max_iterations {
            let policy = Policy::deterministic(actions.clone(), n_actions)?;
            let accuracy = if rough > 0.0 { rough } else { EVALUATION_TOLERANCE };
            let values = evaluator.values(&policy, &policy_reward(reward, &policy), accuracy)?;
            // A rough evaluation is off by at most `rough * scale / (1 - gamma)`, so a
            // switch by more than twice that (plus the threshold) is a true improvement.
            let margin = threshold + 2.0 * rough * scale / (1.0 - gamma);
            let mut residual: f64 = 0.0;
            let mut improved = false;
            for (s, action) in actions.iter_mut().enumerate() {
                let block = mdp.block(s);
                let (best, best_action) = backup_state(block, &values, terms, s, gamma);
                residual = residual.max((best - values[s]).abs());
                if best > q_value(block, &values, terms, s, *action, gamma) + margin {
                    *action = best_action;
                    improved = true;
                }
            }
            bound = residual / (1.0 - gamma);
            if !improved {
                if rough > 0.0 {
                    // No clear improvement left: evaluate the same policy tightly.
                    rough = 0.0;
                    continue;
                }
                return Ok(Plan { values, policy, suboptimality: bound, iterations });
            }
        }
        Err(SolverError::NotConverged {
            planner: self.name(),
            iterations: self.max_iterations,
            bound,
            tolerance: threshold / (1.0 - gamma),
        })
    }
}

/// Relative accuracy of the iterative evaluations of large MDPs: a tenth of
/// [`SWITCH_THRESHOLD`], so that no action switches on an evaluation error.
const EVALUATION_TOLERANCE: f64 = 0.1 * SWITCH_THRESHOLD;

/// Relative accuracy of the first iterative evaluations of large MDPs: an action then
/// switches only if it is better by more than twice their error bound (plus the
/// threshold), so every switch improves the policy; once no such switch is left, the
/// policy is evaluated to [`EVALUATION_TOLERANCE`] and the usual rule takes over. The
/// rough steps need a fraction of the inner iterations of tight ones.
const ROUGH_TOLERANCE: f64 = 1e-7;

/// How [`PolicyIteration`] evaluates a policy: one sparse LU on MDPs of fewer than
/// [`ACCELERATION_MIN_STATES`] states; on larger ones the multigrid
/// [`IterativeEvaluator`] (linear work and memory), warm-started from the previous
/// policy's values and certified to `||v - v^pi||_inf <= tolerance ||r_pi||_inf / (1 -
/// gamma)`.
enum PolicyEvaluator<'m> {
    Exact(Evaluator<'m>),
    Iterative { evaluator: Box<IterativeEvaluator<'m>>, last: Option<Vec<f64>> },
}

impl<'m> PolicyEvaluator<'m> {
    /// The evaluator for `mdp`; an iterative one starts its first solve from `warm`. A
    /// warm start close to `V*` (value iteration's, in [`crate::optimal_plan`]) leaves the
    /// first evaluation little to do: on the 128 x 128 gridworld the expert's policy
    /// iteration took 8-13 ms instead of 21-26 ms, the same policies on the 60 worlds of
    /// Figures 3 and 4 (docs/performance-log.md).
    fn new(mdp: &'m TabularMdp, warm: Option<&[f64]>) -> Result<Self> {
        Ok(if mdp.n_states() >= ACCELERATION_MIN_STATES {
            let last = warm.map(<[f64]>::to_vec);
            PolicyEvaluator::Iterative { evaluator: Box::new(IterativeEvaluator::new(mdp)), last }
        } else {
            PolicyEvaluator::Exact(Evaluator::new(mdp)?)
        })
    }

    fn is_exact(&self) -> bool {
        matches!(self, PolicyEvaluator::Exact(_))
    }

    /// `V^pi`: exact, or certified to `tolerance` relative (see [`IterativeEvaluator`]).
    fn values(&mut self, policy: &Policy, reward_pi: &[f64], tolerance: f64) -> Result<Vec<f64>> {
        Ok(match self {
            PolicyEvaluator::Exact(evaluator) => evaluator.factorize(policy)?.values_for(reward_pi),
            PolicyEvaluator::Iterative { evaluator, last } => {
                evaluator.set_policy(policy)?;
                let values = evaluator.values_for(reward_pi, tolerance, last.as_deref())?.solution;
                *last = Some(values.clone());
                values
            }
        })
    }
}

impl Planner for PolicyIteration {
    fn name(&self) -> &'static str {
        "policy iteration"
    }

    fn plan(&self, mdp: &TabularMdp, reward: &Reward, warm_start: Option<&[f64]>) -> Result<Plan> {
        self.validate()?;
        let scale = check_inputs(mdp, reward, warm_start, WARM_START)?;
        if scale == 0.0 {
            return zero_plan(mdp);
        }
        with_terms!(reward, |terms| self.solve(mdp, reward, terms, scale, warm_start))
    }

    /// Binds nothing (each plan builds its own evaluator), but checks the config at
    /// once, as [`ValueIteration`](crate::ValueIteration)'s does.
    fn prepare<'a>(&'a self, mdp: &'a TabularMdp) -> Result<Box<dyn crate::PreparedPlanner + 'a>> {
        self.validate()?;
        Ok(Box::new(crate::Unprepared { planner: self, mdp }))
    }
}

#[cfg(test)]
mod tests {
    use mdp_core::{MdpError, Transition};

    use super::*;

    /// Two states, `gamma = 0.5`: action 0 stays, action 1 switches. State 0 pays 1 for
    /// staying; state 1 pays 3 for switching. Greedy w.r.t. zero values is (stay, switch),
    /// worth `V(0) = 2`, `V(1) = 3 + V(0) / 2 = 4`; switching in 0 is worth `0 + 4 / 2 = 2`,
    /// a tie that must not flip the policy.
    fn tie() -> (TabularMdp, Reward) {
        let t = |state, action, next_state| Transition { state, action, next_state, probability: 1.0 };
        let mdp = TabularMdp::new(2, 2, 0.5, vec![0.5, 0.5], [t(0, 0, 0), t(0, 1, 1), t(1, 0, 1), t(1, 1, 0)]).unwrap();
        (mdp, Reward::StateAction { n_actions: 2, values: vec![1.0, 0.0, 0.0, 3.0] })
    }

    #[test]
    fn ties_do_not_flip_the_policy() {
        let (mdp, reward) = tie();
        let plan = PolicyIteration::default().plan(&mdp, &reward, None).unwrap();
        assert_eq!(plan.iterations, 1);
        assert_eq!(plan.policy.as_deterministic(), Some(&[0, 1][..]));
        assert!((plan.values[0] - 2.0).abs() < 1e-14 && (plan.values[1] - 4.0).abs() < 1e-14);
        assert!(plan.suboptimality < 1e-13);
    }

    #[test]
    fn one_evaluation_is_not_enough_from_a_bad_start() {
        let (mdp, reward) = tie();
        // Values that make (switch, stay) greedy: worth V(0) = V(1) / 2, V(1) = 0.
        let pi = PolicyIteration { max_iterations: 1 };
        match pi.plan(&mdp, &reward, Some(&[0.0, 10.0])) {
            Err(SolverError::NotConverged { planner: "policy iteration", iterations: 1, bound, .. }) => {
                // V^mu = 0 and T 0 = (1, 3): residual 3, bound 3 / (1 - 1/2).
                assert!((bound - 6.0).abs() < 1e-12, "{bound}");
            }
            other => panic!("expected NotConverged, got {other:?}"),
        }
        let plan = PolicyIteration::default().plan(&mdp, &reward, Some(&[0.0, 10.0])).unwrap();
        assert_eq!(plan.policy.as_deterministic(), Some(&[0, 1][..]));
    }

    #[test]
    fn inputs_are_checked() {
        let (mdp, reward) = tie();
        assert!(matches!(PolicyIteration { max_iterations: 0 }.validate(), Err(SolverError::Config { .. })));
        // prepare checks it too, before any plan.
        assert!(matches!(PolicyIteration { max_iterations: 0 }.prepare(&mdp), Err(SolverError::Config { .. })));
        let err = PolicyIteration::default().plan(&mdp, &reward, Some(&[1.0, 2.0, 3.0])).unwrap_err();
        assert_eq!(
            err,
            SolverError::Mdp(MdpError::Mismatch { what: "warm start values against mdp states", got: 3, expected: 2 })
        );
        let zero = Reward::State(vec![0.0, 0.0]);
        let plan = PolicyIteration::default().plan(&mdp, &zero, Some(&[1.0, 2.0])).unwrap();
        assert_eq!(plan.iterations, 0);
        assert!(plan.values.iter().all(|v| v.abs() < f64::MIN_POSITIVE));
    }
}
