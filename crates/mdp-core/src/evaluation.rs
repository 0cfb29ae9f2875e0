//! Exact policy evaluation: discounted state visitation, values and feature
//! expectations (Eq. 4) by one sparse LU of `I - gamma P_pi^T`.

use faer::Mat;
use faer::linalg::solvers::Solve;
use faer::sparse::linalg::solvers::{Lu, SymbolicLu};
use faer::sparse::{SparseColMat, SymbolicSparseColMat};

use crate::features::{check_finite, dot};
use crate::multilevel::{Hierarchy, Numeric, OVER_CORRECTIONS, SPLIT_MIN, Side, smoothed_for};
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
    ///
    /// # Panics
    /// If `reward_pi` does not have one entry per state (a caller's bug: the
    /// checked form is [`policy_values`]).
    pub fn values_for(&self, reward_pi: &[f64]) -> Vec<f64> {
        let n = self.evaluator.mdp.n_states();
        assert_eq!(reward_pi.len(), n, "values_for: {} rewards for {n} states", reward_pi.len());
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
///
/// # Panics
/// If `reward` and `policy` differ in their number of states (or, for a state-action
/// reward, of actions); [`Reward::check`] says whether a reward fits an MDP.
pub fn policy_reward(reward: &Reward, policy: &Policy) -> Vec<f64> {
    assert_eq!(
        reward.n_states(),
        policy.n_states(),
        "policy_reward: a reward of {} states for a policy of {}",
        reward.n_states(),
        policy.n_states()
    );
    if let Reward::StateAction { n_actions, .. } = reward {
        assert_eq!(
            *n_actions,
            policy.n_actions(),
            "policy_reward: a reward of {n_actions} actions for a policy of {}",
            policy.n_actions()
        );
    }
    (0..policy.n_states())
        .map(|s| {
            let mut r = 0.0;
            policy.for_each_action(s, |a, p| r += p * reward.get(s, a));
            r
        })
        .collect()
}

/// `mu = sum_s d(s) sum_a pi(a|s) phi(s, a)` for a visitation `d`: `O(k)` work per
/// `(state, action)` the policy uses with dense features, `O(nnz)` of its row with
/// sparse ones.
///
/// # Panics
/// If `features`, `policy` and `visitation` do not have the same number of states, or
/// state-action features and `policy` the same number of actions.
pub fn features_from_visitation(features: &Features, policy: &Policy, visitation: &[f64]) -> Vec<f64> {
    assert!(
        features.n_states() == policy.n_states() && visitation.len() == policy.n_states(),
        "features_from_visitation: features of {} states, a policy of {}, a visitation of {}",
        features.n_states(),
        policy.n_states(),
        visitation.len()
    );
    if let crate::FeatureKind::StateAction { n_actions } = features.kind() {
        assert_eq!(
            n_actions,
            policy.n_actions(),
            "features_from_visitation: features of {n_actions} actions for a policy of {}",
            policy.n_actions()
        );
    }
    let mut mu = vec![0.0; features.n_features()];
    for (s, &ds) in visitation.iter().enumerate() {
        if ds == 0.0 {
            continue;
        }
        policy.for_each_action(s, |a, p| {
            let w = ds * p;
            features.row(s, a).add_scaled_to(&mut mu, w);
        });
    }
    mu
}

/// Exact discounted state visitation `d` of `policy` (see [`PolicySystem::visitation`]).
pub fn discounted_visitation(mdp: &TabularMdp, policy: &Policy) -> Result<Vec<f64>> {
    Ok(Evaluator::new(mdp)?.factorize(policy)?.visitation())
}

/// Exact feature expectations `mu(pi) = E[sum_t gamma^t phi(s_t) | pi]` (Eq. 4), by the
/// sparse LU at any size (for large MDPs see [`IterativeEvaluator`], crate docs).
pub fn feature_expectations(mdp: &TabularMdp, features: &Features, policy: &Policy) -> Result<Vec<f64>> {
    check_features(mdp, features)?;
    let d = discounted_visitation(mdp, policy)?;
    Ok(features_from_visitation(features, policy, &d))
}

/// Exact values `V^pi` for `reward`.
pub fn policy_values(mdp: &TabularMdp, reward: &Reward, policy: &Policy) -> Result<Vec<f64>> {
    reward.check(mdp)?;
    Ok(Evaluator::new(mdp)?.factorize(policy)?.values_for(&policy_reward(reward, policy)))
}

/// The objective `E_{s0 ~ D}[V(s0)] = sum_s D(s) V(s)` (Eq. 1).
///
/// # Panics
/// If `values` does not have one entry per state.
pub fn objective(mdp: &TabularMdp, values: &[f64]) -> f64 {
    assert_eq!(values.len(), mdp.n_states(), "objective: {} values for {} states", values.len(), mdp.n_states());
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

/// Inner GMRES iterations an [`IterativeEvaluator`] spends on one system before it
/// falls back to the exact sparse LU.
pub const ITERATIVE_MAX_ITERATIONS: usize = 600;

/// Iterative evaluation of the policies of one MDP, each answer certified by its residual.
///
/// The same systems as [`Evaluator`], `(I - gamma P_pi^T) d = D` and
/// `(I - gamma P_pi) v = r_pi`, solved by restarted GMRES preconditioned with an
/// aggregation multigrid (Gauss-Seidel smoothing; the aggregates and every level's
/// sparsity pattern are built once per MDP, by the first solve that needs them, only
/// the numbers are filled in per policy): the visitation on smoothed aggregation (with
/// candidates relaxed for each policy) and a V-cycle; the values on plain aggregation
/// and a W-cycle below 2^17 states, whose set-up is cheaper, and on smoothed
/// aggregation from there, where its set-up pays. The W-cycle's finest coarse
/// correction is scaled by 1.5, which suits diffuse dynamics such as the gridworld's,
/// unless the evaluator's first values solve on plain aggregation does not meet its
/// target with it within 15 iterations (the cap of value iteration's rough Newton
/// steps): that solve then runs again with the correction unscaled, and keeps that if
/// it meets the target or gets closer (nearly deterministic dynamics such as the
/// highway's, where 1.5 stalls and every Newton step of `highway learn` ran into its
/// cap). So the values that an evaluator gives may depend on the first values system
/// it solved (a fresh evaluator asked the same questions in the same order gives
/// the same numbers); its visitations do not. The work per solve is close to linear
/// in the number of transitions, where a sparse LU grows faster and needs much more
/// memory.
///
/// # What the answer guarantees
/// Let `x` be the answer and `rho` its true residual, recomputed at the end.
/// - Visitation: `||d - d*||_1 <= ||D - (I - gamma P_pi^T) d||_1 / (1 - gamma)`, because
///   `(I - gamma P_pi^T)^{-1} = sum_t gamma^t (P_pi^T)^t` and `P_pi^T` does not increase
///   the 1-norm. Feature expectations from `d` are then off by at most
///   `max_{s,a} ||phi(s, a)||_inf` times that bound in every entry.
/// - Values: `||v - v*||_inf <= ||r_pi - (I - gamma P_pi) v||_inf / (1 - gamma)`, because
///   `P_pi` does not increase the sup norm.
///
/// `tolerance` is relative: the visitation stops at `||rho||_1 <= tolerance` (so
/// `||d - d*||_1 <= tolerance ||d*||_1`, since `||d*||_1 = 1 / (1 - gamma)`), the values at
/// `||rho||_inf <= tolerance ||r_pi||_inf` (so `||v - v*||_inf <= tolerance
/// ||r_pi||_inf / (1 - gamma)`, relative to the largest possible value). If
/// [`ITERATIVE_MAX_ITERATIONS`] inner iterations are not enough, the system is solved by
/// the sparse LU of [`Evaluator`] instead, and the bound is that of its residual
/// ([`IterativeEvaluator::values_capped`] alone stops at its own cap instead).
///
/// Everything runs in a fixed order: the same inputs in the same order give the same
/// numbers, on one thread or more. Small systems are solved on the calling thread; from
/// 2^11 states (or nodes) the levels (those whose halves are weakly coupled) are swept and
/// combined as two fixed halves on rayon's pool (a solve called from outside the pool
/// moves onto one of its threads, with a helper task that keeps another worker ready
/// for the halves).
#[derive(Debug)]
pub struct IterativeEvaluator<'m> {
    mdp: &'m TabularMdp,
    /// The systems on the plain and on the smoothed hierarchy, each made on first use.
    stages: [Option<Stage<'m>>; 2],
    policy: Option<Policy>,
}

/// One hierarchy of the MDP with the current policy's numbers on it.
#[derive(Debug)]
struct Stage<'m> {
    hierarchy: &'m Hierarchy,
    numeric: Numeric,
    /// Whether `numeric` holds the current policy (filled in by its first solve).
    assembled: bool,
    /// Whether the coarse correction's scaling on plain aggregation was chosen (by the
    /// first solve on this stage, see [`OVER_CORRECTIONS`]).
    scaling_chosen: bool,
}

/// An answer of [`IterativeEvaluator`] with its certificate.
#[derive(Debug, Clone, PartialEq)]
pub struct Certified {
    /// The visitation `d` or the values `v`.
    pub solution: Vec<f64>,
    /// The true residual: `||D - (I - gamma P_pi^T) d||_1` or `||r_pi - (I - gamma P_pi) v||_inf`.
    pub residual: f64,
    /// `residual / (1 - gamma)`: a bound on `||d - d*||_1` or `||v - v*||_inf`.
    pub error_bound: f64,
    /// Inner GMRES iterations (each one multigrid cycle); 0 if the warm start was accepted as it was.
    /// For an evaluator's first values solve, those of the run it kept (not the probes
    /// of the coarse scalings that it set aside).
    pub iterations: usize,
    /// Whether the sparse LU had to be used.
    pub exact_fallback: bool,
}

impl<'m> IterativeEvaluator<'m> {
    /// An evaluator of `mdp`, on its aggregation hierarchies (patterns that do not depend
    /// on the policy), which the first evaluator of an MDP to need one builds and the
    /// others share.
    pub fn new(mdp: &'m TabularMdp) -> Self {
        Self { mdp, stages: [None, None], policy: None }
    }

    /// The MDP this evaluator belongs to.
    pub fn mdp(&self) -> &'m TabularMdp {
        self.mdp
    }

    /// Number of nodes on each level of the visitation's hierarchy, finest (the states)
    /// first.
    pub fn level_sizes(&self) -> Vec<usize> {
        self.mdp.hierarchy(smoothed_for(self.mdp.n_states(), Side::Visitation)).sizes()
    }

    /// Makes `policy` the current one: the solves below refer to it. Its systems are
    /// filled in on every level of a hierarchy by the first solve that needs them (the
    /// current policy set again keeps them, as policy iteration does when it evaluates
    /// a policy tightly after roughly).
    pub fn set_policy(&mut self, policy: &Policy) -> Result<()> {
        check_policy(self.mdp, policy)?;
        if self.policy.as_ref() != Some(policy) {
            self.stages.iter_mut().flatten().for_each(|stage| stage.assembled = false);
            self.policy = Some(policy.clone());
        }
        Ok(())
    }

    /// The discounted state visitation of the current policy, certified to
    /// `||d - d*||_1 <= tolerance / (1 - gamma)` (see the type's documentation), from
    /// `warm` if given (else from `D / (1 - gamma)`, which has the right total).
    pub fn visitation(&mut self, tolerance: f64, warm: Option<&[f64]>) -> Result<Certified> {
        let mdp = self.mdp;
        let start = match warm {
            Some(w) => {
                check_length("warm start visitation", w.len(), mdp.n_states())?;
                check_finite("warm start visitation", w)?;
                w.to_vec()
            }
            None => mdp.initial().iter().map(|x| x / (1.0 - mdp.gamma())).collect(),
        };
        self.solve(Side::Visitation, mdp.initial(), start, tolerance, None)
    }

    /// The values of the current policy for per-state rewards `reward_pi` (see
    /// [`policy_reward`]), certified to `||v - v*||_inf <= tolerance ||r_pi||_inf / (1 -
    /// gamma)`, from `warm` if given (else from zero).
    pub fn values_for(&mut self, reward_pi: &[f64], tolerance: f64, warm: Option<&[f64]>) -> Result<Certified> {
        let n = self.mdp.n_states();
        check_length("per-state rewards", reward_pi.len(), n)?;
        check_finite("per-state rewards", reward_pi)?;
        let start = match warm {
            Some(w) => {
                check_length("warm start values", w.len(), n)?;
                check_finite("warm start values", w)?;
                w.to_vec()
            }
            None => vec![0.0; n],
        };
        self.solve(Side::Values, reward_pi, start, tolerance, None)
    }

    /// A rough solve of the values of the current policy, from zero: like
    /// [`IterativeEvaluator::values_for`], but after `max_iterations` inner iterations it
    /// stops where it is, without the fallback to the sparse LU. The answer's `residual`
    /// and `error_bound` say how far it got; they can exceed `tolerance`. For uses that
    /// need an improvement rather than a certificate, such as value iteration's Newton
    /// steps, where one slow solve costs more than the steps it would save.
    pub fn values_capped(&mut self, reward_pi: &[f64], tolerance: f64, max_iterations: usize) -> Result<Certified> {
        let n = self.mdp.n_states();
        check_length("per-state rewards", reward_pi.len(), n)?;
        check_finite("per-state rewards", reward_pi)?;
        self.solve(Side::Values, reward_pi, vec![0.0; n], tolerance, Some(max_iterations))
    }

    /// Solves one system to `tolerance`; after `cap` inner iterations if given (then
    /// without a fallback), else after [`ITERATIVE_MAX_ITERATIONS`] and the sparse LU.
    ///
    /// A system large enough for the two-half rayon tasks (see [`SPLIT_MIN`]) is solved
    /// on a thread of rayon's pool, so that each split is a cheap join within the pool
    /// rather than a job injected from outside and waited for (with value iteration's
    /// sweeps moved likewise, the 30 projection iterations of the 512 x 512 gridworld
    /// took 27.6 s instead of 31.8 s, and those of the million-state run 136 s instead of
    /// 151 s; docs/performance-log.md). A helper task spins on `rayon::yield_now` meanwhile
    /// ([`crate::on_pool_with_helper`]), so that the halves, tasks of tens of
    /// microseconds, are taken at once rather than after waking a sleeping worker. The
    /// numbers are the same, only the threads differ.
    fn solve(&mut self, side: Side, b: &[f64], x: Vec<f64>, tolerance: f64, cap: Option<usize>) -> Result<Certified> {
        if b.len() >= SPLIT_MIN && rayon::current_thread_index().is_none() {
            return crate::on_pool_with_helper(|| self.solve_here(side, b, x, tolerance, cap));
        }
        self.solve_here(side, b, x, tolerance, cap)
    }

    /// [`IterativeEvaluator::solve`] on the calling thread.
    fn solve_here(
        &mut self,
        side: Side,
        b: &[f64],
        x: Vec<f64>,
        tolerance: f64,
        cap: Option<usize>,
    ) -> Result<Certified> {
        if !(tolerance.is_finite() && tolerance >= 0.0) {
            return Err(MdpError::Parameter {
                name: "tolerance",
                value: tolerance,
                why: "expected a finite non-negative relative residual",
            });
        }
        let Some(policy) = self.policy.as_ref() else {
            return Err(MdpError::NoData("policy of the iterative evaluator (call set_policy first)"));
        };
        let mdp = self.mdp;
        let smoothed = smoothed_for(mdp.n_states(), side);
        let stage = self.stages[usize::from(smoothed)].get_or_insert_with(|| {
            let hierarchy = mdp.hierarchy(smoothed);
            Stage { hierarchy, numeric: Numeric::new(hierarchy), assembled: false, scaling_chosen: smoothed }
        });
        let (h, gamma, numeric) = (stage.hierarchy, mdp.gamma(), &mut stage.numeric);
        if !stage.assembled {
            numeric.assemble(h, mdp, policy);
            stage.assembled = true;
        }
        numeric.prepare(h, side);
        let norm = |r: &[f64]| match side {
            Side::Visitation => r.iter().map(|v| v.abs()).sum::<f64>(),
            Side::Values => r.iter().fold(0.0f64, |m, v| m.max(v.abs())),
        };
        let target = match side {
            Side::Visitation => tolerance * b.iter().map(|v| v.abs()).sum::<f64>(),
            Side::Values => tolerance * b.iter().fold(0.0f64, |m, v| m.max(v.abs())),
        };
        let limit = cap.unwrap_or(ITERATIVE_MAX_ITERATIONS);
        // A cycle that broke down (a zero coarse diagonal, on an MDP unlike any
        // measured) would leave NaN behind: `met` is false on NaN, so such a solve goes
        // to the sparse LU, or, capped, back to its start (zero).
        let met = |residual: f64| residual <= target;
        let mut r = vec![0.0; b.len()];
        let mut iterate = |numeric: &mut Numeric, mut x: Vec<f64>, limit: usize| {
            numeric.residual0(h, side, b, &x, &mut r);
            let mut residual = norm(&r);
            let mut iterations = 0;
            // GMRES works in the 2-norm; aim at the 2-norm that the certificate's norm
            // would have with the current ratio of norms, and tighten after a miss.
            let mut ratio = norm2(&r) / residual.max(f64::MIN_POSITIVE);
            while !met(residual) && residual.is_finite() && iterations < limit {
                let target2 = 0.5 * target * ratio;
                iterations += numeric.gmres(h, 0, side, b, &mut x, target2, limit - iterations);
                numeric.residual0(h, side, b, &x, &mut r);
                residual = norm(&r);
                ratio = (norm2(&r) / residual.max(f64::MIN_POSITIVE)).min(ratio * 0.5);
            }
            Run { x, residual, iterations }
        };
        let Run { mut x, mut residual, iterations } = if stage.scaling_chosen {
            iterate(numeric, x, limit)
        } else {
            // The first values solve on plain aggregation runs with the scalings of the
            // coarse correction in turn, for at most `SCALING_PROBE` iterations each,
            // until one meets the target, and keeps that one; if none does, the one
            // that got closest (the first on a tie), which then solves again from the
            // start up to the solve's own limit (so that the answer is that of a solve
            // with the kept scaling alone). A scaling that stalls would make every
            // capped solve (the rough Newton steps) useless, and every uncapped one end
            // in the LU.
            stage.scaling_chosen = true;
            let probe = limit.min(SCALING_PROBE);
            let closeness = |run: &Run| if run.residual.is_nan() { f64::INFINITY } else { run.residual };
            let mut best: Option<(f64, Run)> = None;
            for scaling in OVER_CORRECTIONS {
                numeric.over_correction = scaling;
                let run = iterate(numeric, x.clone(), probe);
                let done = met(run.residual);
                if done || best.as_ref().is_none_or(|(_, b)| closeness(&run) < closeness(b)) {
                    best = Some((scaling, run));
                }
                if done {
                    break;
                }
            }
            let (scaling, run) = best.expect("at least one scaling");
            numeric.over_correction = scaling;
            if met(run.residual) || !run.residual.is_finite() || run.iterations >= limit {
                run
            } else {
                iterate(numeric, x, limit)
            }
        };
        if !residual.is_finite() && cap.is_some() {
            x.fill(0.0);
            numeric.residual0(h, side, b, &x, &mut r);
            residual = norm(&r);
        }
        let mut exact_fallback = false;
        if !met(residual) && cap.is_none() {
            let evaluator = Evaluator::new(self.mdp)?;
            let system = evaluator.factorize(policy)?;
            x = system.solve(b, side == Side::Values);
            numeric.residual0(h, side, b, &x, &mut r);
            residual = norm(&r);
            exact_fallback = true;
        }
        Ok(Certified { solution: x, residual, error_bound: residual / (1.0 - gamma), iterations, exact_fallback })
    }
}

/// Iterations that the first values solve on plain aggregation gives each scaling of
/// the coarse correction before it chooses one (see [`OVER_CORRECTIONS`]): the cap of
/// value iteration's rough Newton steps, whose solves are the ones a stalling scaling
/// makes useless.
const SCALING_PROBE: usize = 15;

/// Where one run of GMRES got: the iterate, its residual (in the certificate's norm) and
/// the inner iterations it took.
struct Run {
    x: Vec<f64>,
    residual: f64,
    iterations: usize,
}

fn check_length(what: &'static str, got: usize, expected: usize) -> Result<()> {
    if got == expected { Ok(()) } else { Err(MdpError::Mismatch { what, got, expected }) }
}

fn norm2(a: &[f64]) -> f64 {
    a.iter().map(|x| x * x).sum::<f64>().sqrt()
}

/// Feature expectations `mu(pi)` (Eq. 4) of the policies of one MDP, one after another,
/// by the method that suits its size: the sparse LU ([`Evaluator`], exact) below
/// [`MuSolver::ITERATIVE_MIN_STATES`] states; from there the multigrid
/// [`IterativeEvaluator`] (work and memory about linear in the states), each visitation
/// certified within `tolerance / (1 - gamma)` in the 1-norm, so each entry of `mu`
/// within `tolerance max|phi| / (1 - gamma)`, and started from the last one it
/// computed (which only saves iterations). What the IRL loop uses for its `mu^(i)`.
///
/// ```
/// use mdp_core::{Features, MuSolver, Policy, TabularMdp, Transition};
///
/// // Two states; action 0 stays, action 1 switches. Start in state 0.
/// let t = |state, action, next_state| Transition { state, action, next_state, probability: 1.0 };
/// let mdp = TabularMdp::new(2, 2, 0.9, vec![1.0, 0.0],
///     [t(0, 0, 0), t(0, 1, 1), t(1, 0, 1), t(1, 1, 0)])?;
/// let phi = Features::from_rows(&[vec![1.0, 0.0], vec![0.0, 1.0]])?;
/// let mut solver = MuSolver::new(&mdp, 1e-12)?;
/// // Stay: mu = (1, 0) / (1 - gamma). Switch: (1, gamma) / (1 - gamma^2).
/// let stay = solver.mu(&phi, &Policy::deterministic(vec![0, 0], 2)?)?;
/// let switch = solver.mu(&phi, &Policy::deterministic(vec![1, 1], 2)?)?;
/// assert!((stay[0] - 10.0).abs() < 1e-12 && stay[1] == 0.0);
/// assert!((switch[1] - 0.9 / (1.0 - 0.81)).abs() < 1e-12);
/// # Ok::<(), mdp_core::MdpError>(())
/// ```
#[derive(Debug)]
pub struct MuSolver<'m> {
    method: MuMethod<'m>,
}

#[derive(Debug)]
enum MuMethod<'m> {
    Exact(Evaluator<'m>),
    Iterative { evaluator: Box<IterativeEvaluator<'m>>, tolerance: f64, last: Option<Vec<f64>> },
}

impl<'m> MuSolver<'m> {
    /// MDPs with at least this many states get the multigrid from [`MuSolver::new`].
    pub const ITERATIVE_MIN_STATES: usize = 4096;

    /// The sparse LU below [`MuSolver::ITERATIVE_MIN_STATES`] states, the multigrid to
    /// `tolerance` (relative, as in [`IterativeEvaluator::visitation`]: finite and
    /// non-negative) from there on.
    pub fn new(mdp: &'m TabularMdp, tolerance: f64) -> Result<Self> {
        if !(tolerance.is_finite() && tolerance >= 0.0) {
            return Err(MdpError::Parameter {
                name: "tolerance",
                value: tolerance,
                why: "expected a finite non-negative relative residual",
            });
        }
        if mdp.n_states() >= Self::ITERATIVE_MIN_STATES {
            let evaluator = Box::new(IterativeEvaluator::new(mdp));
            Ok(Self { method: MuMethod::Iterative { evaluator, tolerance, last: None } })
        } else {
            Self::exact(mdp)
        }
    }

    /// The sparse LU whatever the size.
    pub fn exact(mdp: &'m TabularMdp) -> Result<Self> {
        Ok(Self { method: MuMethod::Exact(Evaluator::new(mdp)?) })
    }

    /// `mu(policy)` for `features` of this MDP.
    pub fn mu(&mut self, features: &Features, policy: &Policy) -> Result<Vec<f64>> {
        match &mut self.method {
            MuMethod::Exact(evaluator) => {
                check_features(evaluator.mdp(), features)?;
                let d = evaluator.factorize(policy)?.visitation();
                Ok(features_from_visitation(features, policy, &d))
            }
            MuMethod::Iterative { evaluator, tolerance, last } => {
                check_features(evaluator.mdp(), features)?;
                evaluator.set_policy(policy)?;
                let d = evaluator.visitation(*tolerance, last.as_deref())?.solution;
                let mu = features_from_visitation(features, policy, &d);
                // Kept as the next solve's start (moved, not copied).
                *last = Some(d);
                Ok(mu)
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use rand::{RngExt, SeedableRng, rngs::StdRng};

    use super::*;
    use crate::Transition;

    /// A `side x side` grid, four compass actions that slip to a uniform compass move
    /// with probability `slip` (walls keep the agent in place), uniform start.
    fn grid(side: usize, slip: f64, gamma: f64) -> TabularMdp {
        let n = side * side;
        let moves: [(isize, isize); 4] = [(-1, 0), (0, 1), (1, 0), (0, -1)];
        let target = |s: usize, m: usize| {
            let (r, c) = ((s / side) as isize + moves[m].0, (s % side) as isize + moves[m].1);
            if r < 0 || c < 0 || r >= side as isize || c >= side as isize { s } else { r as usize * side + c as usize }
        };
        let mut transitions = Vec::new();
        for s in 0..n {
            for a in 0..4 {
                for m in 0..4 {
                    let p = slip / 4.0 + if m == a { 1.0 - slip } else { 0.0 };
                    transitions.push(Transition { state: s, action: a, next_state: target(s, m), probability: p });
                }
            }
        }
        TabularMdp::new(n, 4, gamma, vec![1.0 / n as f64; n], transitions).unwrap()
    }

    /// Rewards and right-hand sides are checked like the planners' inputs: a wrong
    /// layout or a NaN is an error, never values computed from it (a review found
    /// `policy_values` reading a 3-action reward on a 2-action MDP, and `values_for`
    /// certifying `[NaN, NaN]` with a residual of 0).
    #[test]
    fn bad_rewards_and_right_hand_sides_are_errors() {
        let mdp = grid(2, 0.2, 0.9);
        let policy = Policy::uniform(4, 4).unwrap();
        let bad = [
            Reward::StateAction { n_actions: 3, values: vec![1.0; 12] },
            Reward::StateAction { n_actions: 0, values: vec![] },
            Reward::StateAction { n_actions: 4, values: vec![1.0; 15] },
            Reward::State(vec![1.0; 3]),
            Reward::State(vec![f64::NAN, 0.0, 0.0, 0.0]),
        ];
        for reward in &bad {
            assert!(policy_values(&mdp, reward, &policy).is_err(), "{reward:?}");
        }
        let err = policy_values(&mdp, &bad[4], &policy).unwrap_err();
        assert_eq!(err.to_string(), "reward entry 0 is NaN, expected a finite number");
        assert!(policy_values(&mdp, &Reward::State(vec![1.0; 4]), &policy).is_ok());

        let mut evaluator = IterativeEvaluator::new(&mdp);
        evaluator.set_policy(&policy).unwrap();
        let nan = [f64::NAN, 1.0, 0.0, 0.0];
        assert!(matches!(evaluator.values_for(&nan, 1e-8, None), Err(MdpError::NonFinite { index: 0, .. })));
        assert!(evaluator.values_capped(&nan, 1e-2, 5).is_err());
        assert!(evaluator.values_for(&[1.0; 4], 1e-8, Some(&[0.0, f64::INFINITY, 0.0, 0.0])).is_err());
        assert!(evaluator.visitation(1e-8, Some(&[f64::NAN; 4])).is_err());
        let ok = evaluator.values_for(&[1.0; 4], 1e-8, None).unwrap();
        assert!(ok.solution.iter().all(|v| (v - 10.0).abs() < 1e-6), "{:?}", ok.solution);
    }

    fn random_policy(mdp: &TabularMdp, seed: u64, stochastic: bool) -> Policy {
        let mut rng = StdRng::seed_from_u64(seed);
        let (n, k) = (mdp.n_states(), mdp.n_actions());
        if stochastic {
            let mut p: Vec<f64> = (0..n * k).map(|_| rng.random::<f64>()).collect();
            for row in p.chunks_exact_mut(k) {
                let sum: f64 = row.iter().sum();
                row.iter_mut().for_each(|x| *x /= sum);
            }
            Policy::stochastic(p, k).unwrap()
        } else {
            // Blocks of one action, so that the flow has long paths and traps.
            Policy::deterministic((0..n).map(|s| (s / 7 + s / 97) % k).collect(), k).unwrap()
        }
    }

    /// The iterative answers agree with the sparse LU within their certified bounds,
    /// and the bounds meet the tolerance.
    #[track_caller]
    fn check_against_lu(mdp: &TabularMdp, policy: &Policy, tolerance: f64) {
        let gamma = mdp.gamma();
        let exact = Evaluator::new(mdp).unwrap();
        let exact = exact.factorize(policy).unwrap();
        let mut iterative = IterativeEvaluator::new(mdp);
        iterative.set_policy(policy).unwrap();
        // Rounding of the LU's own answer, in the norms of the bounds.
        let rounding = 1e-12 / (1.0 - gamma);

        let d = iterative.visitation(tolerance, None).unwrap();
        let d_lu = exact.visitation();
        let error: f64 = d.solution.iter().zip(&d_lu).map(|(a, b)| (a - b).abs()).sum();
        assert!(d.error_bound <= tolerance / (1.0 - gamma), "bound {} above the target", d.error_bound);
        assert!(error <= d.error_bound + rounding, "visitation off by {error}, certified {}", d.error_bound);
        assert!(!d.exact_fallback, "the multigrid should converge here");

        let reward: Vec<f64> = (0..mdp.n_states()).map(|s| ((s * 37) % 11) as f64 / 10.0 - 0.5).collect();
        let v = iterative.values_for(&reward, tolerance, None).unwrap();
        let v_lu = exact.values_for(&reward);
        let error = v.solution.iter().zip(&v_lu).fold(0.0f64, |m, (a, b)| m.max((a - b).abs()));
        let scale = reward.iter().fold(0.0f64, |m, r| m.max(r.abs()));
        assert!(v.error_bound <= tolerance * scale / (1.0 - gamma));
        assert!(error <= v.error_bound + rounding * scale, "values off by {error}, certified {}", v.error_bound);

        // Warm-started from its own answer, nothing is left to do.
        let again = iterative.values_for(&reward, tolerance, Some(&v.solution)).unwrap();
        assert_eq!(again.iterations, 0);
        assert_eq!(again.solution, v.solution);
    }

    #[test]
    fn iterative_evaluation_matches_the_lu_on_grids() {
        for (side, gamma) in [(3, 0.9), (24, 0.99), (50, 0.99), (50, 0.999)] {
            let mdp = grid(side, 0.3, gamma);
            for (seed, stochastic) in [(1, false), (2, true)] {
                for tolerance in [1e-6, 1e-11] {
                    check_against_lu(&mdp, &random_policy(&mdp, seed, stochastic), tolerance);
                }
            }
        }
        let levels = IterativeEvaluator::new(&grid(50, 0.3, 0.99)).level_sizes();
        assert!(levels.len() >= 3 && levels[0] == 2500, "{levels:?}");
        assert!(levels.windows(2).all(|w| w[1] < w[0]), "{levels:?}");
    }

    /// The hierarchy a solve of `side` ran on.
    fn ran_on<'m>(evaluator: &IterativeEvaluator<'m>, side: Side) -> &'m Hierarchy {
        let smoothed = smoothed_for(evaluator.mdp.n_states(), side);
        evaluator.stages[usize::from(smoothed)].as_ref().expect("a solve of that side").hierarchy
    }

    /// The evaluators of one MDP, and of its clones, share its two hierarchies (the
    /// visitation's, the values'), built by the first to need each; the answers do not
    /// depend on which evaluator built them.
    #[test]
    fn evaluators_of_one_mdp_share_its_hierarchies() {
        let mdp = grid(30, 0.3, 0.99);
        let policy = random_policy(&mdp, 3, false);
        let reward: Vec<f64> = (0..mdp.n_states()).map(|s| (s % 7) as f64 - 3.0).collect();
        let solve = |mdp| {
            let mut evaluator = IterativeEvaluator::new(mdp);
            evaluator.set_policy(&policy).unwrap();
            let d = evaluator.visitation(1e-10, None).unwrap().solution;
            let v = evaluator.values_for(&reward, 1e-10, None).unwrap().solution;
            (evaluator, [d, v])
        };
        let (first, answers) = solve(&mdp);
        let clone = mdp.clone();
        let fresh_mdp = grid(30, 0.3, 0.99);
        let ((second, _), (third, _), (fresh, fresh_answers)) = (solve(&mdp), solve(&clone), solve(&fresh_mdp));
        for side in [Side::Visitation, Side::Values] {
            assert!(std::ptr::eq(ran_on(&first, side), ran_on(&second, side)));
            assert!(std::ptr::eq(ran_on(&first, side), ran_on(&third, side)));
            assert!(!std::ptr::eq(ran_on(&first, side), ran_on(&fresh, side)));
        }
        for (a, b) in answers.iter().zip(&fresh_answers) {
            assert!(a.iter().zip(b).all(|(x, y)| x.to_bits() == y.to_bits()));
        }
        // Below 2^17 states the two sides run on two hierarchies: smoothed aggregation
        // for the visitation, plain for the values.
        assert!(ran_on(&first, Side::Visitation).smoothed());
        assert!(!ran_on(&first, Side::Values).smoothed());
    }

    /// Setting the current policy again keeps its assembled numbers; another policy
    /// discards them; the answers are the same either way.
    #[test]
    fn setting_the_current_policy_again_keeps_its_numbers() {
        let mdp = grid(30, 0.3, 0.99);
        let (a, b) = (random_policy(&mdp, 3, false), random_policy(&mdp, 4, true));
        let mut evaluator = IterativeEvaluator::new(&mdp);
        let assembled = |e: &IterativeEvaluator<'_>| e.stages.iter().flatten().map(|s| s.assembled).collect::<Vec<_>>();
        let visitation = |e: &mut IterativeEvaluator<'_>, p: &Policy| {
            e.set_policy(p).unwrap();
            e.visitation(1e-10, None).unwrap().solution
        };
        let first = visitation(&mut evaluator, &a);
        evaluator.set_policy(&a).unwrap();
        assert_eq!(assembled(&evaluator), [true]);
        let again = visitation(&mut evaluator, &a);
        evaluator.set_policy(&b).unwrap();
        assert_eq!(assembled(&evaluator), [false]);
        let other = visitation(&mut evaluator, &b);
        let back = visitation(&mut evaluator, &a);
        assert!(first != other);
        for d in [&again, &back] {
            assert!(first.iter().zip(d).all(|(x, y)| x.to_bits() == y.to_bits()));
        }
    }

    /// Every visitation, and from 2^17 states the values too, run on smoothed
    /// aggregation (from 2^11 its sweeps split in two halves): the same certificates
    /// against the LU.
    #[test]
    fn smoothed_aggregation_matches_the_lu_on_a_large_grid() {
        let mdp = grid(363, 0.3, 0.99);
        let n = mdp.n_states();
        assert!(n >= crate::multilevel::SPLIT_MIN);
        assert!(smoothed_for(n, Side::Values) && smoothed_for(n, Side::Visitation));
        let below = crate::multilevel::SMOOTHED_MIN_STATES - 1;
        assert!(!smoothed_for(below, Side::Values) && smoothed_for(below, Side::Visitation));
        for (seed, stochastic) in [(1, false), (2, true)] {
            check_against_lu(&mdp, &random_policy(&mdp, seed, stochastic), 1e-10);
        }
        assert!(mdp.hierarchy(true).smoothed());
    }

    /// Absorbing states that no other state reaches, alone in their aggregates, get
    /// zero smoothed columns (the smoother solves their rows exactly), hence zero
    /// coarse rows, columns and diagonals; the smoothed hierarchy sets such a diagonal
    /// to 1 (without that, the cycle divided by zero, as it did on the highway MDP,
    /// whose unreached states have zero relaxed candidates for `A^T`).
    #[test]
    fn absorbing_states_keep_the_smoothed_hierarchy_sound() {
        let base = grid(50, 0.3, 0.99);
        let (n, absorbing) = (base.n_states(), 7);
        let mut transitions = Vec::new();
        for s in 0..n {
            for a in 0..4 {
                let block = base.block(s);
                for (&next, &p) in block.successors.iter().zip(block.row(a)) {
                    transitions.push(Transition { state: s, action: a, next_state: next as usize, probability: p });
                }
            }
        }
        for s in n..n + absorbing {
            for a in 0..4 {
                transitions.push(Transition { state: s, action: a, next_state: s, probability: 1.0 });
            }
        }
        let total = n + absorbing;
        let mdp = TabularMdp::new(total, 4, 0.99, vec![1.0 / total as f64; total], transitions).unwrap();
        for (seed, stochastic) in [(1, false), (2, true)] {
            check_against_lu(&mdp, &random_policy(&mdp, seed, stochastic), 1e-10);
        }
    }

    #[test]
    fn iterative_evaluation_matches_the_lu_on_random_mdps() {
        // Dense-ish random transitions: poor coarsening, few levels.
        let mut rng = StdRng::seed_from_u64(11);
        let (n, k) = (300, 3);
        let mut transitions = Vec::new();
        for s in 0..n {
            for a in 0..k {
                let targets: Vec<usize> = (0..4).map(|_| rng.random_range(0..n)).collect();
                for &t in &targets {
                    transitions.push(Transition { state: s, action: a, next_state: t, probability: 0.25 });
                }
            }
        }
        let mut initial = vec![0.0; n];
        initial[0] = 0.5;
        initial[17] = 0.5;
        let mdp = TabularMdp::new(n, k, 0.95, initial, transitions).unwrap();
        check_against_lu(&mdp, &random_policy(&mdp, 3, true), 1e-10);
        check_against_lu(&mdp, &random_policy(&mdp, 4, false), 1e-10);
    }

    /// A visitation on a grid large enough for the split halves and below the downwind
    /// bound (its finest level swept in the policy's downwind order, each half's order
    /// found on its own task) gives the same bits on one thread as on two.
    #[test]
    fn downwind_visitations_do_not_depend_on_the_threads() {
        let mdp = grid(50, 0.3, 0.99);
        assert!(mdp.n_states() >= crate::multilevel::SPLIT_MIN);
        let policy = random_policy(&mdp, 4, false);
        let solve = |threads: usize| {
            let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
            pool.install(|| {
                let mut evaluator = IterativeEvaluator::new(&mdp);
                evaluator.set_policy(&policy).unwrap();
                evaluator.visitation(1e-10, None).unwrap()
            })
        };
        let (one, two) = (solve(1), solve(2));
        assert!(one.iterations > 0 && !one.exact_fallback);
        assert_eq!(one.iterations, two.iterations);
        assert!(one.solution.iter().zip(&two.solution).all(|(a, b)| a.to_bits() == b.to_bits()));
    }

    #[test]
    fn iterative_answers_do_not_depend_on_history() {
        let mdp = grid(30, 0.3, 0.99);
        let (p1, p2) = (random_policy(&mdp, 1, false), random_policy(&mdp, 2, true));
        let mut a = IterativeEvaluator::new(&mdp);
        a.set_policy(&p1).unwrap();
        let first = a.visitation(1e-9, None).unwrap();
        a.set_policy(&p2).unwrap();
        a.visitation(1e-9, None).unwrap();
        a.set_policy(&p1).unwrap();
        let again = a.visitation(1e-9, None).unwrap();
        assert_eq!(first.solution, again.solution);
        assert_eq!(first.iterations, again.iterations);
    }

    /// The first values solve on plain aggregation keeps the scaling 1.5 of the coarse
    /// correction if it meets the target within the probe's 15 iterations, else the
    /// unscaled correction if that meets it or gets closer: a capped first solve's answer
    /// is, to the bit, the answer of a solve with the kept scaling alone, an uncapped
    /// first solve makes the same choice and goes on to the target without the LU, and
    /// later solves keep the choice. With the cap of value iteration's Newton steps (15
    /// iterations to `1e-2`), 1.5 meets the target on a diffuse grid (slip 0.3), and on
    /// a nearly deterministic one (slip 0.02) it does not, where 1 gets closer.
    #[test]
    fn the_first_values_solve_keeps_a_coarse_scaling_that_converges() {
        for (mdp, seed, kept) in [(grid(40, 0.3, 0.99), 5, 1.5), (grid(40, 0.02, 0.99), 6, 1.0)] {
            let policy = random_policy(&mdp, seed, false);
            let r: Vec<f64> = (0..mdp.n_states()).map(|s| ((s * 7919) % 13) as f64 / 13.0 - 0.5).collect();
            let (tolerance, cap) = (1e-2, 15);
            let mut chosen = IterativeEvaluator::new(&mdp);
            chosen.set_policy(&policy).unwrap();
            let first = chosen.values_capped(&r, tolerance, cap).unwrap();
            let scaling = chosen.stages[0].as_ref().unwrap().numeric.over_correction;
            assert_eq!(scaling.to_bits(), f64::to_bits(kept), "slip of grid {seed}");
            // Each scaling alone, on a fresh evaluator whose choice is made for it.
            let alone: Vec<Certified> = OVER_CORRECTIONS
                .iter()
                .map(|&s| {
                    let mut e = IterativeEvaluator::new(&mdp);
                    e.set_policy(&policy).unwrap();
                    e.values_capped(&r, tolerance, 1).unwrap();
                    let stage = e.stages[0].as_mut().unwrap();
                    (stage.numeric.over_correction, stage.scaling_chosen) = (s, true);
                    e.values_capped(&r, tolerance, cap).unwrap()
                })
                .collect();
            let target = tolerance * r.iter().fold(0.0f64, |m, v| m.max(v.abs()));
            let k = OVER_CORRECTIONS.iter().position(|&s| s.to_bits() == scaling.to_bits()).unwrap();
            assert_eq!(first.solution, alone[k].solution);
            assert_eq!(first.iterations, alone[k].iterations);
            // What made the choice: 1.5 met the target, or it did not and 1 got closer.
            match k {
                0 => assert!(alone[0].residual <= target),
                _ => assert!(alone[0].residual > target && alone[1].residual < alone[0].residual),
            }
            // An uncapped first solve chooses the same, and needs no LU.
            let mut uncapped = IterativeEvaluator::new(&mdp);
            uncapped.set_policy(&policy).unwrap();
            let v = uncapped.values_for(&r, tolerance, None).unwrap();
            assert_eq!(uncapped.stages[0].as_ref().unwrap().numeric.over_correction.to_bits(), scaling.to_bits());
            assert!(!v.exact_fallback && v.residual <= target, "grid {seed}: {} after {}", v.residual, v.iterations);
            // A later solve keeps it.
            chosen.set_policy(&random_policy(&mdp, seed + 10, false)).unwrap();
            chosen.values_capped(&r, tolerance, cap).unwrap();
            assert_eq!(chosen.stages[0].as_ref().unwrap().numeric.over_correction.to_bits(), scaling.to_bits());
        }
    }

    /// The transposed matrices of the visitation are filled in lazily, once per policy:
    /// a visitation solve must use the policy set last, whatever was solved before.
    #[test]
    fn a_visitation_uses_the_policy_set_last() {
        let mdp = grid(30, 0.3, 0.99);
        let (p1, p2) = (random_policy(&mdp, 1, false), random_policy(&mdp, 2, true));
        let reward: Vec<f64> = (0..mdp.n_states()).map(|s| ((s * 37) % 11) as f64 / 10.0 - 0.5).collect();
        let mut fresh = IterativeEvaluator::new(&mdp);
        fresh.set_policy(&p2).unwrap();
        let expected = fresh.visitation(1e-10, None).unwrap();
        let mut used = IterativeEvaluator::new(&mdp);
        used.set_policy(&p1).unwrap();
        used.visitation(1e-10, None).unwrap();
        used.set_policy(&p2).unwrap();
        used.values_for(&reward, 1e-10, None).unwrap();
        let got = used.visitation(1e-10, None).unwrap();
        assert_eq!(got.solution, expected.solution);
        let d_lu = Evaluator::new(&mdp).unwrap().factorize(&p2).unwrap().visitation();
        let error: f64 = got.solution.iter().zip(&d_lu).map(|(a, b)| (a - b).abs()).sum();
        assert!(error <= got.error_bound + 1e-12 / (1.0 - mdp.gamma()), "off the LU by {error}");
    }

    /// A capped values solve stops at its cap without the LU, its bound holds against
    /// the LU's values, and, given room, it is the certified solve.
    #[test]
    fn capped_values_solves_stop_at_the_cap() {
        let mdp = grid(40, 0.3, 0.999);
        let policy = random_policy(&mdp, 1, false);
        let lu = Evaluator::new(&mdp).unwrap();
        let exact = lu.factorize(&policy).unwrap();
        let mut iterative = IterativeEvaluator::new(&mdp);
        iterative.set_policy(&policy).unwrap();
        let reward: Vec<f64> = (0..mdp.n_states()).map(|s| ((s * 37) % 11) as f64 / 10.0 - 0.5).collect();
        let full = iterative.values_for(&reward, 1e-12, None).unwrap();
        assert!(!full.exact_fallback && full.iterations > 2, "{} iterations", full.iterations);

        let capped = iterative.values_capped(&reward, 1e-12, 2).unwrap();
        assert_eq!(capped.iterations, 2);
        assert!(!capped.exact_fallback);
        let scale = reward.iter().fold(0.0f64, |m, r| m.max(r.abs()));
        assert!(capped.residual > 1e-12 * scale, "two iterations should not reach the tolerance");
        let v_lu = exact.values_for(&reward);
        let error = v_lu.iter().zip(&capped.solution).fold(0.0f64, |m, (a, b)| m.max((a - b).abs()));
        assert!(error <= capped.error_bound * (1.0 + 1e-9), "values off by {error}, bound {}", capped.error_bound);
        assert!(error > 1e-9, "two iterations should leave an error, got {error}");

        let roomy = iterative.values_capped(&reward, 1e-12, ITERATIVE_MAX_ITERATIONS).unwrap();
        assert_eq!(roomy.iterations, full.iterations);
        assert_eq!(roomy.solution, full.solution);
    }

    #[test]
    fn mu_solver_matches_the_lu_within_its_certificate() {
        // Three features in [0, 1] per state, not indicators.
        let rows = |n: usize| -> Vec<Vec<f64>> {
            (0..n).map(|s| vec![(s % 5) as f64 / 4.0, ((s * 7) % 11) as f64 / 10.0, 1.0]).collect()
        };
        // 64 x 64 = 4096 states: the multigrid, warm-started from one policy to the next.
        let mdp = grid(64, 0.3, 0.99);
        assert_eq!(mdp.n_states(), MuSolver::ITERATIVE_MIN_STATES);
        let phi = Features::from_rows(&rows(mdp.n_states())).unwrap();
        let tolerance = 1e-12;
        let mut solver = MuSolver::new(&mdp, tolerance).unwrap();
        assert!(matches!(solver.method, MuMethod::Iterative { .. }));
        let policies = [random_policy(&mdp, 1, false), random_policy(&mdp, 2, true), random_policy(&mdp, 1, false)];
        for (i, policy) in policies.iter().enumerate() {
            let got = solver.mu(&phi, policy).unwrap();
            let lu = feature_expectations(&mdp, &phi, policy).unwrap();
            // Each entry within tolerance max|phi| / (1 - gamma), plus the LU's rounding.
            let bound = tolerance / (1.0 - mdp.gamma()) + 1e-12 * lu[2];
            let error = got.iter().zip(&lu).fold(0.0f64, |m, (a, b)| m.max((a - b).abs()));
            assert!(error <= bound, "policy {i}: {error:e} > {bound:e}");
        }
        // Below that size, the LU itself.
        let small = grid(8, 0.3, 0.99);
        let phi_small = Features::from_rows(&rows(64)).unwrap();
        let policy = random_policy(&small, 3, true);
        let mut solver = MuSolver::new(&small, tolerance).unwrap();
        assert_eq!(solver.mu(&phi_small, &policy).unwrap(), feature_expectations(&small, &phi_small, &policy).unwrap());
        // Bad inputs are errors.
        assert!(matches!(solver.mu(&phi, &policy), Err(MdpError::Mismatch { got: 4096, expected: 64, .. })));
        assert!(matches!(MuSolver::new(&small, f64::NAN), Err(MdpError::Parameter { name: "tolerance", .. })));
        assert!(matches!(MuSolver::new(&small, -1.0), Err(MdpError::Parameter { name: "tolerance", .. })));
    }

    #[test]
    fn iterative_inputs_are_checked() {
        let mdp = grid(4, 0.3, 0.9);
        let mut evaluator = IterativeEvaluator::new(&mdp);
        assert!(matches!(evaluator.visitation(1e-8, None), Err(MdpError::NoData(_))));
        let wrong = Policy::deterministic(vec![0; 3], 4).unwrap();
        assert!(matches!(evaluator.set_policy(&wrong), Err(MdpError::Mismatch { got: 3, expected: 16, .. })));
        evaluator.set_policy(&Policy::uniform(16, 4).unwrap()).unwrap();
        assert!(matches!(evaluator.visitation(f64::NAN, None), Err(MdpError::Parameter { name: "tolerance", .. })));
        assert!(matches!(evaluator.visitation(1e-8, Some(&[0.0; 3])), Err(MdpError::Mismatch { got: 3, .. })));
        assert!(matches!(evaluator.values_for(&[0.0; 5], 1e-8, None), Err(MdpError::Mismatch { got: 5, .. })));
        // A tolerance of zero is out of reach of rounding: the LU answers.
        let exact = evaluator.visitation(0.0, None).unwrap();
        assert!(exact.exact_fallback);
        assert!(exact.error_bound < 1e-12);
    }
}
