//! What the methods beyond the paper share: their common output ([`BeyondOutcome`]),
//! the game value they approximate, exact feature expectations of the policies they
//! return, and the complement-feature construction for signed weights.
//!
//! # The game (LPAL and MWAL)
//! Both methods assume the true weights lie in the simplex, `w* >= 0`, `sum w* = 1`,
//! and play the zero-sum game of Syed & Schapire (2007) whose payoff is the scaled
//! feature advantage `(1 - gamma) w . (mu(psi) - mu_E)`. Its value is
//!
//! `v* = max_psi min_i (1 - gamma) (mu_i(psi) - mu_E,i) = min_{w in simplex} max_psi (1 - gamma) w . (mu(psi) - mu_E)`
//!
//! (see [`game_margin`]). A policy (or mixture) `psi` with margin `m` does at least `m`
//! better than the expert on every reward `w . phi` with `w` in the simplex, on the
//! `(1 - gamma)`-scaled value scale; `v* >= 0` when `mu_E` is attainable.
//!
//! # Signed weights
//! For `w*` of any sign, run LPAL or MWAL on the features `[phi, 1 - phi]`
//! ([`with_complements`]) with `mu_E` extended the same way
//! ([`complement_expectations`]). A signed `w` with `||w||_1 <= 1` becomes
//! `u = [w+, w-]` ([`split_signed_weights`]), `u . [phi, 1 - phi] = w . phi + ||w-||_1`,
//! a constant shift that changes no preference between policies. So a margin `m` over
//! the `2k` features guarantees `(1 - gamma) w . (mu(psi) - mu_E) >= ||w||_1 m` for every
//! signed `w`. The price: feature `i` and its complement have opposite advantages, so
//! the game value becomes `-min_psi (1 - gamma) ||mu(psi) - mu_E||_inf <= 0`, zero
//! exactly when `mu_E` is attainable. The methods then *match* the expert in the
//! `inf`-norm (Abbeel and Ng's guarantee with `||w||_1 <= 1` in place of `||w||_2 <= 1`)
//! and can no longer promise to beat it.

use std::collections::HashMap;
use std::hash::{Hash, Hasher};

use mdp_core::{FeatureKind, Features, Mixture, Policy, TabularMdp, dot};

use crate::error::{IrlError, Result};

/// Which method produced a [`BeyondOutcome`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BeyondMethod {
    /// [`lpal`](crate::lpal): the dual LP of Sec. 6 (Syed, Bowling & Schapire 2008).
    Lpal,
    /// [`mwal`](crate::mwal): multiplicative weights (Syed & Schapire 2007).
    Mwal,
    /// [`maxent`](crate::maxent): maximum-entropy IRL (Ziebart et al. 2008), discounted.
    MaxEnt,
}

impl BeyondMethod {
    /// The name used in reports and the command line: `lpal`, `mwal` or `maxent`.
    pub fn name(self) -> &'static str {
        match self {
            BeyondMethod::Lpal => "lpal",
            BeyondMethod::Mwal => "mwal",
            BeyondMethod::MaxEnt => "maxent",
        }
    }
}

/// One step of a method's history, in the shape of [`Iteration`](crate::Iteration).
#[derive(Debug, Clone, PartialEq)]
pub struct BeyondIteration {
    /// `||mu_E - current point||_2`: LPAL, its policy's `mu`; MWAL, the running average
    /// of `mu^(1..=t)` (the feature expectations of its mixture so far); MaxEnt,
    /// `mu(pi_w)`, i.e. the norm of the gradient.
    pub t: f64,
    /// The reward weights of this step: LPAL, the LP's dual weights; MWAL, `W / sum W`
    /// that `pi^(t)` was planned for; MaxEnt, the current `w`.
    pub w: Vec<f64>,
    /// The exact feature expectations (Eq. 4) of this step's policy.
    pub mu: Vec<f64>,
    /// Index into [`BeyondOutcome::policies`] of this step's policy, if it was kept
    /// (MaxEnt keeps only its last policy).
    pub policy: Option<usize>,
}

/// A certified bracket `lower <= v* <= upper` on the game value (see the module
/// documentation), on the `(1 - gamma)`-scaled value scale.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GameValue {
    /// The margin [`game_margin`] of the method's output: attained, hence `<= v*`.
    pub lower: f64,
    /// An upper bound on `v*` from the method's reward weights (weak duality).
    pub upper: f64,
}

/// What [`lpal`](crate::lpal), [`mwal`](crate::mwal) and [`maxent`](crate::maxent)
/// return: policies, their mixture and the history, like [`Outcome`](crate::Outcome).
#[derive(Debug, Clone, PartialEq)]
pub struct BeyondOutcome {
    /// The method that ran.
    pub method: BeyondMethod,
    /// The expert's feature expectations the run matched.
    pub mu_expert: Vec<f64>,
    /// The distinct policies of the output (LPAL and MaxEnt: one stochastic policy;
    /// MWAL: its iterates, equal ones merged).
    pub policies: Vec<Policy>,
    /// `mu(policies[j])`, exact (Eq. 4), unscaled.
    pub mus: Vec<Vec<f64>>,
    /// Mixture weights aligned with `policies`, summing to one (MWAL: the share of its
    /// `T` iterations that returned each policy, i.e. the uniform mixture of its paper).
    pub weights: Vec<f64>,
    /// The method's final reward weights: LPAL, the dual weights of its feature
    /// constraints (a minimax `w` of the game); MWAL, the average of its `w^(t)`;
    /// MaxEnt, the `w` whose soft-optimal policy is the output.
    pub w: Vec<f64>,
    /// One entry per step (LPAL: one).
    pub history: Vec<BeyondIteration>,
    /// Iterations: LPAL, interior-point iterations; MWAL, `T`; MaxEnt, gradient steps.
    pub iterations: usize,
    /// LPAL: always (the answer is certified or an error); MWAL: the certified gap
    /// `upper - lower` of [`BeyondOutcome::game_value`] is at most `(1 - gamma)
    /// epsilon`; MaxEnt: the gradient norm reached the tolerance.
    pub converged: bool,
    /// LPAL and MWAL: the certified bracket on the game value. MaxEnt: `None`.
    pub game_value: Option<GameValue>,
}

impl BeyondOutcome {
    /// The feature expectations of the output mixture, `sum_j weights_j mus_j`.
    pub fn point(&self) -> Vec<f64> {
        let mut p = vec![0.0; self.mu_expert.len()];
        for (mu, &l) in self.mus.iter().zip(&self.weights) {
            p.iter_mut().zip(mu).for_each(|(x, m)| *x += l * m);
        }
        p
    }

    /// `||mu_E - point||_2`.
    pub fn distance(&self) -> f64 {
        let p = self.point();
        p.iter().zip(&self.mu_expert).map(|(a, b)| (a - b) * (a - b)).sum::<f64>().sqrt()
    }

    /// The output as a mixture policy of Sec. 2 (components with positive weight).
    pub fn mixture(&self) -> Result<Mixture> {
        let (policies, weights) =
            self.policies.iter().zip(&self.weights).filter(|(_, w)| **w > 0.0).map(|(p, &w)| (p.clone(), w)).unzip();
        Ok(Mixture::new(policies, weights)?)
    }
}

/// The scaled margin `min_i (1 - gamma) (mu_i - mu_E,i)` of feature expectations `mu`:
/// the game's payoff against the worst simplex reward (see the module documentation).
pub fn game_margin(mu: &[f64], mu_expert: &[f64], gamma: f64) -> f64 {
    mu.iter().zip(mu_expert).map(|(m, e)| (1.0 - gamma) * (m - e)).fold(f64::INFINITY, f64::min)
}

/// The features `[phi, 1 - phi]` (`2k` of them, state or state-action as `features`),
/// with which LPAL and MWAL cover signed weights (see the module documentation).
pub fn with_complements(features: &Features) -> Result<Features> {
    let k = features.n_features();
    let (rows, n_actions) = match features.kind() {
        FeatureKind::State => (features.n_states(), 1),
        FeatureKind::StateAction { n_actions } => (features.n_states() * n_actions, n_actions),
    };
    let mut values = Vec::with_capacity(rows * 2 * k);
    for row in 0..rows {
        let phi = features.to_dense(row / n_actions, row % n_actions);
        values.extend_from_slice(&phi);
        values.extend(phi.iter().map(|x| 1.0 - x));
    }
    Ok(match features.kind() {
        FeatureKind::State => Features::state(features.n_states(), 2 * k, values)?,
        FeatureKind::StateAction { n_actions } => {
            Features::state_action(features.n_states(), n_actions, 2 * k, values)?
        }
    })
}

/// The feature expectations of [`with_complements`]: `[mu, 1 / (1 - gamma) - mu]`
/// (every policy's discounted visitation sums to `1 / (1 - gamma)`).
pub fn complement_expectations(mu: &[f64], gamma: f64) -> Vec<f64> {
    let total = 1.0 / (1.0 - gamma);
    mu.iter().copied().chain(mu.iter().map(|m| total - m)).collect()
}

/// Signed weights `w` as non-negative weights `[w+, w-]` on [`with_complements`]'s
/// features, with the same preferences between policies; in the simplex when
/// `||w||_1 = 1`.
pub fn split_signed_weights(w: &[f64]) -> Vec<f64> {
    w.iter().map(|x| x.max(0.0)).chain(w.iter().map(|x| (-x).max(0.0))).collect()
}

/// Checks `features` and `mu_expert` against `mdp` and returns `k`.
pub(crate) fn check_inputs(mdp: &TabularMdp, features: &Features, mu_expert: &[f64]) -> Result<usize> {
    if features.n_states() != mdp.n_states() {
        return Err(IrlError::Length {
            what: "feature map (states)",
            got: features.n_states(),
            expected: mdp.n_states(),
        });
    }
    if let FeatureKind::StateAction { n_actions } = features.kind()
        && n_actions != mdp.n_actions()
    {
        return Err(IrlError::Length { what: "feature map (actions)", got: n_actions, expected: mdp.n_actions() });
    }
    let k = features.n_features();
    crate::learn::check_mu_expert(mu_expert, k)?;
    Ok(k)
}

/// `||a - b||_2`.
pub(crate) fn distance(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| (x - y) * (x - y)).sum::<f64>().sqrt()
}

/// Distinct policies with their feature expectations and multiplicities.
#[derive(Default)]
pub(crate) struct PolicySet {
    pub policies: Vec<Policy>,
    pub mus: Vec<Vec<f64>>,
    pub counts: Vec<usize>,
    index: HashMap<u64, Vec<usize>>,
}

fn policy_hash(policy: &Policy) -> u64 {
    let mut h = std::collections::hash_map::DefaultHasher::new();
    match policy.as_deterministic() {
        Some(actions) => actions.hash(&mut h),
        None => {
            for s in 0..policy.n_states() {
                for a in 0..policy.n_actions() {
                    policy.probability(s, a).to_bits().hash(&mut h);
                }
            }
        }
    }
    h.finish()
}

impl PolicySet {
    /// Adds one occurrence of `policy` and returns its index; `mu` is computed only
    /// for a policy not seen before.
    pub(crate) fn add(&mut self, policy: Policy, mu: impl FnOnce(&Policy) -> Result<Vec<f64>>) -> Result<usize> {
        let key = policy_hash(&policy);
        if let Some(&j) = self.index.get(&key).and_then(|c| c.iter().find(|&&j| self.policies[j] == policy)) {
            self.counts[j] += 1;
            return Ok(j);
        }
        let j = self.policies.len();
        self.mus.push(mu(&policy)?);
        self.policies.push(policy);
        self.counts.push(1);
        self.index.entry(key).or_default().push(j);
        Ok(j)
    }
}

/// `x / sum x` for non-negative `x` with a positive sum.
pub(crate) fn normalized(x: &[f64]) -> Vec<f64> {
    let total: f64 = x.iter().sum();
    x.iter().map(|v| v / total).collect()
}

/// `w . (mu - mu_E)`.
pub(crate) fn advantage(w: &[f64], mu: &[f64], mu_expert: &[f64]) -> f64 {
    dot(w, mu) - dot(w, mu_expert)
}

#[cfg(test)]
mod tests {
    use super::*;
    use mdp_core::{Transition, feature_expectations};

    #[test]
    fn complements_shift_signed_rewards_by_a_constant() {
        let t = |state, action, next_state| Transition { state, action, next_state, probability: 1.0 };
        let mdp = TabularMdp::new(2, 2, 0.9, vec![1.0, 0.0], [t(0, 0, 0), t(0, 1, 1), t(1, 0, 1), t(1, 1, 0)]).unwrap();
        let phi = Features::from_rows(&[vec![1.0, 0.25], vec![0.0, 0.5]]).unwrap();
        let both = with_complements(&phi).unwrap();
        assert_eq!(both.to_dense(1, 0), [0.0, 0.5, 1.0, 0.5]);
        let policy = Policy::deterministic(vec![1, 0], 2).unwrap();
        let mu = feature_expectations(&mdp, &phi, &policy).unwrap();
        let extended = feature_expectations(&mdp, &both, &policy).unwrap();
        for (a, b) in extended.iter().zip(complement_expectations(&mu, 0.9)) {
            assert!((a - b).abs() < 1e-12, "{extended:?}");
        }
        // u . [mu, 1/(1-g) - mu] = w . mu + ||w-||_1 / (1 - g).
        let w = [0.3, -0.7];
        let u = split_signed_weights(&w);
        assert!((dot(&u, &extended) - (dot(&w, &mu) + 0.7 / 0.1)).abs() < 1e-12);
        assert!((game_margin(&[1.0, 3.0], &[0.5, 2.0], 0.9) - 0.05).abs() < 1e-15);
    }
}
