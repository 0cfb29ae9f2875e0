//! Exact policy evaluation: discounted state visitation, values and feature
//! expectations (Eq. 4) by one sparse LU of `I - gamma P_pi^T`.

use faer::Mat;
use faer::linalg::solvers::Solve;
use faer::sparse::linalg::solvers::{Lu, SymbolicLu};
use faer::sparse::{SparseColMat, SymbolicSparseColMat};

use crate::features::dot;
use crate::{Features, MdpError, Mixture, Policy, Result, Reward, TabularMdp};

/// Exact evaluation of the policies of one MDP.
///
/// The matrix `A = I - gamma P_pi^T` has, in column `s`, the rows `{s} U succ(s)`
/// whatever the policy, so its sparsity pattern and the symbolic LU (the fill-reducing
/// ordering and the elimination structure) are computed once here and reused for every
/// policy; only the numeric factorisation is redone per policy.
///
/// `A d = D` gives the discounted state visitation `d(s) = sum_t gamma^t P(s_t = s)`,
/// and `A^T v = r_pi` the values `v = V^pi`, from the same factorisation.
#[derive(Debug)]
pub struct Evaluator<'m> {
    mdp: &'m TabularMdp,
    pattern: SymbolicSparseColMat<usize>,
    symbolic: SymbolicLu<usize>,
    /// Position of the diagonal entry in each column's slice of the values.
    diagonal: Vec<usize>,
    /// For each column, the position in that column of each successor.
    successor_slot: Vec<usize>,
}

/// One factorised policy: answers visitation and value queries by triangular solves.
#[derive(Debug)]
pub struct PolicySystem<'e, 'm> {
    evaluator: &'e Evaluator<'m>,
    lu: Lu<usize, f64>,
}

impl<'m> Evaluator<'m> {
    /// Prepares the pattern and symbolic factorisation of `I - gamma P_pi^T` for `mdp`.
    pub fn new(mdp: &'m TabularMdp) -> Result<Self> {
        let n = mdp.n_states();
        let mut col_ptr = Vec::with_capacity(n + 1);
        let mut row_idx = Vec::with_capacity(mdp.n_successor_entries() + n);
        let mut diagonal = Vec::with_capacity(n);
        let mut successor_slot = Vec::with_capacity(mdp.n_successor_entries());
        col_ptr.push(0);
        for s in 0..n {
            let succ = mdp.block(s).successors;
            let split = succ.partition_point(|&x| (x as usize) < s);
            let has_self = succ.get(split).is_some_and(|&x| x as usize == s);
            let start = row_idx.len();
            row_idx.extend(succ[..split].iter().map(|&x| x as usize));
            diagonal.push(split);
            row_idx.push(s);
            let rest = if has_self { split + 1 } else { split };
            row_idx.extend(succ[rest..].iter().map(|&x| x as usize));
            for j in 0..succ.len() {
                successor_slot.push(if j < split || has_self { j } else { j + 1 });
            }
            debug_assert!(row_idx[start..].windows(2).all(|w| w[0] < w[1]));
            col_ptr.push(row_idx.len());
        }
        let pattern = SymbolicSparseColMat::new_checked(n, n, col_ptr, None, row_idx);
        let symbolic = SymbolicLu::try_new(pattern.as_ref()).map_err(|e| MdpError::Factorization(format!("{e:?}")))?;
        Ok(Self { mdp, pattern, symbolic, diagonal, successor_slot })
    }

    /// The MDP this evaluator belongs to.
    pub fn mdp(&self) -> &'m TabularMdp {
        self.mdp
    }

    /// Factorises `I - gamma P_pi^T` for `policy`.
    pub fn factorize(&self, policy: &Policy) -> Result<PolicySystem<'_, 'm>> {
        let mdp = self.mdp;
        check_policy(mdp, policy)?;
        let gamma = mdp.gamma();
        let col_ptr = self.pattern.col_ptr();
        let mut values = vec![0.0; self.pattern.row_idx().len()];
        let mut slot_base = 0;
        for s in 0..mdp.n_states() {
            let column = &mut values[col_ptr[s]..col_ptr[s + 1]];
            column[self.diagonal[s]] = 1.0;
            let block = mdp.block(s);
            let slots = &self.successor_slot[slot_base..slot_base + block.successors.len()];
            slot_base += block.successors.len();
            policy.for_each_action(s, |a, pa| {
                for (&slot, &p) in slots.iter().zip(block.row(a)) {
                    column[slot] -= gamma * pa * p;
                }
            });
        }
        let matrix = SparseColMat::new(self.pattern.clone(), values);
        let lu = Lu::try_new_with_symbolic(self.symbolic.clone(), matrix.as_ref())
            .map_err(|e| MdpError::Factorization(format!("{e:?}")))?;
        Ok(PolicySystem { evaluator: self, lu })
    }
}

impl PolicySystem<'_, '_> {
    /// Discounted state visitation from `D`: `d = (I - gamma P_pi^T)^{-1} D`, so that
    /// `sum_s d(s) = 1 / (1 - gamma)`.
    pub fn visitation(&self) -> Vec<f64> {
        self.solve(self.evaluator.mdp.initial(), false)
    }

    /// Values `V^pi = (I - gamma P_pi)^{-1} r_pi` for per-state expected rewards
    /// `r_pi(s) = sum_a pi(a|s) R(s, a)`.
    pub fn values_for(&self, reward_pi: &[f64]) -> Vec<f64> {
        self.solve(reward_pi, true)
    }

    fn solve(&self, rhs: &[f64], transpose: bool) -> Vec<f64> {
        let b = Mat::from_fn(rhs.len(), 1, |i, _| rhs[i]);
        let x = if transpose { self.lu.solve_transpose(&b) } else { self.lu.solve(&b) };
        (0..rhs.len()).map(|i| x[(i, 0)]).collect()
    }
}

fn check_policy(mdp: &TabularMdp, policy: &Policy) -> Result<()> {
    if policy.n_states() != mdp.n_states() {
        return Err(MdpError::Mismatch {
            what: "policy states against mdp states",
            got: policy.n_states(),
            expected: mdp.n_states(),
        });
    }
    if policy.n_actions() != mdp.n_actions() {
        return Err(MdpError::Mismatch {
            what: "policy actions against mdp actions",
            got: policy.n_actions(),
            expected: mdp.n_actions(),
        });
    }
    Ok(())
}

fn check_features(mdp: &TabularMdp, features: &Features) -> Result<()> {
    if features.n_states() != mdp.n_states() {
        return Err(MdpError::Mismatch {
            what: "feature rows against mdp states",
            got: features.n_states(),
            expected: mdp.n_states(),
        });
    }
    if let crate::FeatureKind::StateAction { n_actions } = features.kind()
        && n_actions != mdp.n_actions()
    {
        return Err(MdpError::Mismatch {
            what: "feature actions against mdp actions",
            got: n_actions,
            expected: mdp.n_actions(),
        });
    }
    Ok(())
}

/// `r_pi(s) = sum_a pi(a|s) R(s, a)`.
pub fn policy_reward(reward: &Reward, policy: &Policy) -> Vec<f64> {
    (0..policy.n_states())
        .map(|s| {
            let mut r = 0.0;
            policy.for_each_action(s, |a, p| r += p * reward.get(s, a));
            r
        })
        .collect()
}

/// `mu = sum_s d(s) sum_a pi(a|s) phi(s, a)` for a visitation `d`.
pub fn features_from_visitation(features: &Features, policy: &Policy, visitation: &[f64]) -> Vec<f64> {
    let mut mu = vec![0.0; features.n_features()];
    for (s, &ds) in visitation.iter().enumerate() {
        if ds == 0.0 {
            continue;
        }
        policy.for_each_action(s, |a, p| {
            let w = ds * p;
            mu.iter_mut().zip(features.phi(s, a)).for_each(|(m, f)| *m += w * f);
        });
    }
    mu
}

/// Exact discounted state visitation `d` of `policy` (see [`PolicySystem::visitation`]).
pub fn discounted_visitation(mdp: &TabularMdp, policy: &Policy) -> Result<Vec<f64>> {
    Ok(Evaluator::new(mdp)?.factorize(policy)?.visitation())
}

/// Exact feature expectations `mu(pi) = E[sum_t gamma^t phi(s_t) | pi]` (Eq. 4).
pub fn feature_expectations(mdp: &TabularMdp, features: &Features, policy: &Policy) -> Result<Vec<f64>> {
    check_features(mdp, features)?;
    let d = discounted_visitation(mdp, policy)?;
    Ok(features_from_visitation(features, policy, &d))
}

/// Exact values `V^pi` for `reward`.
pub fn policy_values(mdp: &TabularMdp, reward: &Reward, policy: &Policy) -> Result<Vec<f64>> {
    if reward.n_states() != mdp.n_states() {
        return Err(MdpError::Mismatch {
            what: "reward states against mdp states",
            got: reward.n_states(),
            expected: mdp.n_states(),
        });
    }
    Ok(Evaluator::new(mdp)?.factorize(policy)?.values_for(&policy_reward(reward, policy)))
}

/// The objective `E_{s0 ~ D}[V(s0)] = sum_s D(s) V(s)` (Eq. 1).
pub fn objective(mdp: &TabularMdp, values: &[f64]) -> f64 {
    dot(mdp.initial(), values)
}

impl Mixture {
    /// `mu = sum_i lambda_i mu(pi_i)` (Sec. 2, by linearity of expectation).
    pub fn feature_expectations(&self, mdp: &TabularMdp, features: &Features) -> Result<Vec<f64>> {
        check_features(mdp, features)?;
        let evaluator = Evaluator::new(mdp)?;
        let mut mu = vec![0.0; features.n_features()];
        for (policy, &lambda) in self.policies().iter().zip(self.weights()) {
            if lambda == 0.0 {
                continue;
            }
            let d = evaluator.factorize(policy)?.visitation();
            let mu_i = features_from_visitation(features, policy, &d);
            mu.iter_mut().zip(&mu_i).for_each(|(m, x)| *m += lambda * x);
        }
        Ok(mu)
    }
}
