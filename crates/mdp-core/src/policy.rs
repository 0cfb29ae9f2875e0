//! Stationary policies and the mixture policy of Sec. 2.

use rand::{Rng, RngExt};

use crate::mdp::{check_distribution, sample_cumulative, sample_row};
use crate::{MdpError, Result};

/// A stationary policy: a distribution over actions in every state.
///
/// Deterministic policies (what an exact planner returns) are stored as one action
/// per state; stochastic ones as a row-major `n_states x n_actions` table.
#[derive(Debug, Clone, PartialEq)]
pub struct Policy {
    n_actions: usize,
    repr: Repr,
}

#[derive(Debug, Clone, PartialEq)]
enum Repr {
    Deterministic(Vec<usize>),
    Stochastic(Vec<f64>),
}

impl Policy {
    /// The deterministic policy taking `actions[s]` in state `s`.
    pub fn deterministic(actions: Vec<usize>, n_actions: usize) -> Result<Self> {
        if actions.is_empty() {
            return Err(MdpError::NoData("policy"));
        }
        if let Some(s) = actions.iter().position(|&a| a >= n_actions) {
            return Err(MdpError::ActionIndex { what: format!("policy at state {s}"), action: actions[s], n_actions });
        }
        Ok(Self { n_actions, repr: Repr::Deterministic(actions) })
    }

    /// The stochastic policy with `pi(a | s) = probabilities[s * n_actions + a]`;
    /// every row must be a distribution.
    pub fn stochastic(probabilities: Vec<f64>, n_actions: usize) -> Result<Self> {
        if probabilities.is_empty() || n_actions == 0 {
            return Err(MdpError::NoData("policy"));
        }
        if !probabilities.len().is_multiple_of(n_actions) {
            return Err(MdpError::Length {
                what: "stochastic policy table",
                got: probabilities.len(),
                expected: probabilities.len().div_ceil(n_actions) * n_actions,
            });
        }
        for row in probabilities.chunks_exact(n_actions) {
            check_distribution("policy row", row)?;
        }
        Ok(Self { n_actions, repr: Repr::Stochastic(probabilities) })
    }

    /// The uniformly random policy.
    pub fn uniform(n_states: usize, n_actions: usize) -> Result<Self> {
        let Some(len) = n_states.checked_mul(n_actions) else {
            return Err(MdpError::Parameter {
                name: "states x actions",
                value: n_states as f64 * n_actions as f64,
                why: "overflows the address space",
            });
        };
        Self::stochastic(vec![1.0 / n_actions as f64; len], n_actions)
    }

    /// Number of states.
    pub fn n_states(&self) -> usize {
        match &self.repr {
            Repr::Deterministic(a) => a.len(),
            Repr::Stochastic(p) => p.len() / self.n_actions,
        }
    }

    /// Number of actions.
    pub fn n_actions(&self) -> usize {
        self.n_actions
    }

    /// The actions, if the policy is deterministic.
    pub fn as_deterministic(&self) -> Option<&[usize]> {
        match &self.repr {
            Repr::Deterministic(a) => Some(a),
            Repr::Stochastic(_) => None,
        }
    }

    /// `pi(action | state)`: 0 for an action the policy does not have.
    ///
    /// # Panics
    /// If `state` is not one of the policy's states.
    #[inline]
    pub fn probability(&self, state: usize, action: usize) -> f64 {
        match &self.repr {
            Repr::Deterministic(a) => f64::from(u8::from(a[state] == action)),
            Repr::Stochastic(_) if action >= self.n_actions => {
                assert!(state < self.n_states(), "state {state} of a policy of {} states", self.n_states());
                0.0
            }
            Repr::Stochastic(p) => p[state * self.n_actions + action],
        }
    }

    /// Calls `f(action, pi(action | state))` for every action with positive probability.
    #[inline]
    pub fn for_each_action(&self, state: usize, mut f: impl FnMut(usize, f64)) {
        match &self.repr {
            Repr::Deterministic(a) => f(a[state], 1.0),
            Repr::Stochastic(p) => {
                let row = &p[state * self.n_actions..(state + 1) * self.n_actions];
                row.iter().enumerate().filter(|(_, p)| **p > 0.0).for_each(|(a, &p)| f(a, p));
            }
        }
    }

    /// Draws `a ~ pi(. | state)`.
    pub fn sample_action<R: Rng + ?Sized>(&self, state: usize, rng: &mut R) -> usize {
        match &self.repr {
            Repr::Deterministic(a) => a[state],
            Repr::Stochastic(p) => sample_row(&p[state * self.n_actions..(state + 1) * self.n_actions], rng.random()),
        }
    }
}

/// The mixture policy of Sec. 2: policy `i` is picked with probability `lambda_i` once,
/// at the start of a trajectory, and followed for the whole trajectory. Its feature
/// expectations are `sum_i lambda_i mu(pi_i)`.
#[derive(Debug, Clone, PartialEq)]
pub struct Mixture {
    policies: Vec<Policy>,
    weights: Vec<f64>,
    cdf: Vec<f64>,
}

impl Mixture {
    /// A mixture of `policies` with weights `lambda` (non-negative, summing to 1 within
    /// `1e-9`); all policies must share the number of states and actions.
    pub fn new(policies: Vec<Policy>, weights: Vec<f64>) -> Result<Self> {
        if policies.is_empty() {
            return Err(MdpError::NoData("mixture"));
        }
        if weights.len() != policies.len() {
            return Err(MdpError::Mismatch {
                what: "mixture weights against policies",
                got: weights.len(),
                expected: policies.len(),
            });
        }
        check_distribution("mixture weights", &weights)?;
        let (n_states, n_actions) = (policies[0].n_states(), policies[0].n_actions());
        for p in &policies {
            if p.n_states() != n_states {
                return Err(MdpError::Mismatch {
                    what: "states of a mixture component",
                    got: p.n_states(),
                    expected: n_states,
                });
            }
            if p.n_actions() != n_actions {
                return Err(MdpError::Mismatch {
                    what: "actions of a mixture component",
                    got: p.n_actions(),
                    expected: n_actions,
                });
            }
        }
        let mut acc = 0.0;
        let cdf = weights
            .iter()
            .map(|w| {
                acc += w;
                acc
            })
            .collect();
        Ok(Self { policies, weights, cdf })
    }

    /// The component policies.
    pub fn policies(&self) -> &[Policy] {
        &self.policies
    }

    /// The mixture weights `lambda`, aligned with [`Mixture::policies`].
    pub fn weights(&self) -> &[f64] {
        &self.weights
    }

    /// Flips the coin of Sec. 2: the index of the component to follow for a whole
    /// trajectory.
    pub fn sample_component<R: Rng + ?Sized>(&self, rng: &mut R) -> usize {
        sample_cumulative(&self.cdf, rng.random())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn policies_are_validated() {
        assert!(matches!(Policy::deterministic(vec![0, 2], 2), Err(MdpError::ActionIndex { action: 2, .. })));
        assert!(matches!(Policy::stochastic(vec![0.5, 0.6], 2), Err(MdpError::DistributionSum { .. })));
        assert!(matches!(Policy::stochastic(vec![0.5, 0.5, 1.0], 2), Err(MdpError::Length { .. })));
        // Sizes that overflow are an error that says so, not a wrapped product.
        assert!(matches!(Policy::uniform(usize::MAX / 2 + 1, 2), Err(MdpError::Parameter { .. })));
        // An action the policy does not have has probability 0, stochastic or not (the
        // stochastic form read the next state's row).
        let stochastic = Policy::stochastic(vec![0.25, 0.75, 1.0, 0.0], 2).unwrap();
        let deterministic = Policy::deterministic(vec![1, 0], 2).unwrap();
        assert_eq!(stochastic.probability(0, 2).to_bits(), 0.0f64.to_bits());
        assert_eq!(deterministic.probability(0, 2).to_bits(), 0.0f64.to_bits());
        assert_eq!(stochastic.probability(0, 1).to_bits(), 0.75f64.to_bits());
        let p = Policy::uniform(3, 4).unwrap();
        assert_eq!(p.n_states(), 3);
        assert!((p.probability(2, 3) - 0.25).abs() < 1e-15);
        let d = Policy::deterministic(vec![1, 0], 2).unwrap();
        assert!((d.probability(0, 1) - 1.0).abs() < 1e-15 && d.probability(0, 0).abs() < 1e-15);
        let m = Mixture::new(vec![d.clone(), d], vec![0.25, 0.75]).unwrap();
        assert_eq!(m.weights(), &[0.25, 0.75]);
        assert!(matches!(Mixture::new(vec![p.clone()], vec![0.5]), Err(MdpError::DistributionSum { .. })));
        assert!(matches!(
            Mixture::new(vec![p, Policy::uniform(2, 4).unwrap()], vec![0.5, 0.5]),
            Err(MdpError::Mismatch { .. })
        ));
    }
}
