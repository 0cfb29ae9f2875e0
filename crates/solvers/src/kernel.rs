//! The Bellman backup of one state, in two memory layouts.
//!
//! [`TabularMdp`] stores each state's probabilities action-major (one row per action).
//! Value iteration copies them once per plan into a successor-major layout, where the
//! `n_actions` probabilities of one successor are contiguous: a sweep then loads each
//! successor value once and updates all actions' expectations with short fixed-width
//! vector operations (the width is a const generic, `1..=8`; wider action sets use the
//! action-major layout).
//!
//! Both layouts sum `E_a = sum_j P(s_j | s, a) V(s_j)` in the order of the successors
//! and form `Q = R(s, a) + gamma E_a` the same way, so they agree to the last bit.

use mdp_core::TabularMdp;

use crate::backup::{RewardTerms, backup_state, backup_value, q_term};

/// One state's backup: `(T V)(s)`, with or without the greedy action.
pub(crate) trait Kernel {
    /// Number of states.
    fn n_states(&self) -> usize;
    /// `(T V)(s)`.
    fn value(&self, state: usize, values: &[f64]) -> f64;
    /// `(T V)(s)` and the greedy action (the lowest index among ties).
    fn value_action(&self, state: usize, values: &[f64]) -> (f64, usize);
}

/// The action-major layout of [`TabularMdp`] itself.
pub(crate) struct ActionMajor<'m, R> {
    pub(crate) mdp: &'m TabularMdp,
    pub(crate) reward: R,
}

impl<R: RewardTerms> Kernel for ActionMajor<'_, R> {
    #[inline(always)]
    fn n_states(&self) -> usize {
        self.mdp.n_states()
    }
    #[inline(always)]
    fn value(&self, state: usize, values: &[f64]) -> f64 {
        backup_value(self.mdp.block(state), values, self.reward, state, self.mdp.gamma())
    }
    #[inline(always)]
    fn value_action(&self, state: usize, values: &[f64]) -> (f64, usize) {
        backup_state(self.mdp.block(state), values, self.reward, state, self.mdp.gamma())
    }
}

/// A successor-major copy of an MDP's transitions.
pub(crate) struct SuccessorMajor {
    gamma: f64,
    /// `starts[s]..starts[s + 1]` indexes `successors` for state `s`.
    starts: Vec<usize>,
    successors: Vec<u32>,
    /// For successor entry `i` of any state, `probabilities[i * n_actions + a]`.
    probabilities: Vec<f64>,
}

/// The widest action set with a fixed-width kernel.
pub(crate) const MAX_WIDTH: usize = 8;

impl SuccessorMajor {
    /// The copy, or an empty model if the MDP has more than [`MAX_WIDTH`] actions (the
    /// action-major kernel serves those).
    pub(crate) fn new(mdp: &TabularMdp) -> Self {
        let (n, n_actions) = (mdp.n_states(), mdp.n_actions());
        if n_actions > MAX_WIDTH {
            return Self { gamma: mdp.gamma(), starts: vec![0], successors: Vec::new(), probabilities: Vec::new() };
        }
        let entries = mdp.n_successor_entries();
        let mut starts = Vec::with_capacity(n + 1);
        let mut successors = Vec::with_capacity(entries);
        let mut probabilities = Vec::with_capacity(entries * n_actions);
        starts.push(0);
        for s in 0..n {
            let block = mdp.block(s);
            successors.extend_from_slice(block.successors);
            for j in 0..block.successors.len() {
                probabilities.extend((0..n_actions).map(|a| block.row(a)[j]));
            }
            starts.push(successors.len());
        }
        Self { gamma: mdp.gamma(), starts, successors, probabilities }
    }

    /// The kernel for `A` actions; `A` must be the MDP's number of actions.
    pub(crate) fn kernel<const A: usize, R: RewardTerms>(&self, reward: R) -> Fixed<'_, A, R> {
        assert_eq!(
            self.probabilities.len(),
            self.successors.len() * A,
            "kernel width differs from the number of actions"
        );
        Fixed { model: self, reward }
    }
}

/// [`SuccessorMajor`] with the number of actions known at compile time.
pub(crate) struct Fixed<'a, const A: usize, R> {
    model: &'a SuccessorMajor,
    reward: R,
}

impl<const A: usize, R: RewardTerms> Fixed<'_, A, R> {
    /// `E_a` for every action.
    #[inline(always)]
    fn expectations(&self, state: usize, values: &[f64]) -> [f64; A] {
        let m = self.model;
        let (lo, hi) = (m.starts[state], m.starts[state + 1]);
        let (rows, _) = m.probabilities[lo * A..hi * A].as_chunks::<A>();
        let mut e = [0.0; A];
        for (&next, p) in m.successors[lo..hi].iter().zip(rows) {
            let v = values[next as usize];
            for a in 0..A {
                e[a] += p[a] * v;
            }
        }
        e
    }
}

impl<const A: usize, R: RewardTerms> Kernel for Fixed<'_, A, R> {
    #[inline(always)]
    fn n_states(&self) -> usize {
        self.model.starts.len() - 1
    }
    #[inline(always)]
    fn value(&self, state: usize, values: &[f64]) -> f64 {
        let e = self.expectations(state, values);
        let gamma = self.model.gamma;
        if R::STATE_ONLY {
            // `max_a fl(gamma E_a) = fl(gamma max_a E_a)`: rounding is monotone and gamma >= 0.
            let mut best = f64::NEG_INFINITY;
            for e in e {
                best = if e > best { e } else { best };
            }
            return self.reward.state(state) + gamma * best;
        }
        let mut best = f64::NEG_INFINITY;
        for (a, e) in e.into_iter().enumerate() {
            let q = q_term(self.reward, state, a, gamma, e);
            best = if q > best { q } else { best };
        }
        self.reward.state(state) + best
    }
    #[inline(always)]
    fn value_action(&self, state: usize, values: &[f64]) -> (f64, usize) {
        let e = self.expectations(state, values);
        let (mut best, mut best_action) = (f64::NEG_INFINITY, 0);
        for (a, e) in e.into_iter().enumerate() {
            let q = q_term(self.reward, state, a, self.model.gamma, e);
            if q > best {
                best = q;
                best_action = a;
            }
        }
        (self.reward.state(state) + best, best_action)
    }
}

/// Calls `$body` with `$kernel` bound to the fastest kernel for `$mdp` and the reward
/// reading `$terms`; `$model` must be a `SuccessorMajor` of `$mdp`.
macro_rules! with_kernel {
    ($mdp:expr, $model:expr, $terms:expr, |$kernel:ident| $body:expr) => {
        match $mdp.n_actions() {
            1 => {
                let $kernel = $model.kernel::<1, _>($terms);
                $body
            }
            2 => {
                let $kernel = $model.kernel::<2, _>($terms);
                $body
            }
            3 => {
                let $kernel = $model.kernel::<3, _>($terms);
                $body
            }
            4 => {
                let $kernel = $model.kernel::<4, _>($terms);
                $body
            }
            5 => {
                let $kernel = $model.kernel::<5, _>($terms);
                $body
            }
            6 => {
                let $kernel = $model.kernel::<6, _>($terms);
                $body
            }
            7 => {
                let $kernel = $model.kernel::<7, _>($terms);
                $body
            }
            8 => {
                let $kernel = $model.kernel::<8, _>($terms);
                $body
            }
            // Wider than `MAX_WIDTH`.
            _ => {
                let $kernel = $crate::kernel::ActionMajor { mdp: $mdp, reward: $terms };
                $body
            }
        }
    };
}
pub(crate) use with_kernel;

#[cfg(test)]
mod tests {
    use mdp_core::{Reward, Transition};
    use rand::rngs::StdRng;
    use rand::{RngExt, SeedableRng};

    use super::*;
    use crate::backup::with_terms;

    #[track_caller]
    fn check_same<K1: Kernel, K2: Kernel>(a: &K1, b: &K2, values: &[f64]) {
        assert_eq!(a.n_states(), b.n_states());
        for s in 0..a.n_states() {
            let (va, aa) = a.value_action(s, values);
            let (vb, ab) = b.value_action(s, values);
            assert_eq!(va.to_bits(), vb.to_bits(), "state {s}: {va} against {vb}");
            assert_eq!(aa, ab, "state {s}");
            assert_eq!(a.value(s, values).to_bits(), va.to_bits(), "state {s}: value against value_action");
            assert_eq!(b.value(s, values).to_bits(), vb.to_bits(), "state {s}: value against value_action");
        }
    }

    #[test]
    fn both_layouts_agree_to_the_last_bit() {
        let mut rng = StdRng::seed_from_u64(11);
        for n_actions in 1..=10 {
            let n = 12;
            let mut transitions = Vec::new();
            for s in 0..n {
                for a in 0..n_actions {
                    let m = rng.random_range(1..=5);
                    let w: Vec<f64> = (0..m).map(|_| rng.random_range(0.1..1.0)).collect();
                    let total: f64 = w.iter().sum();
                    for p in w {
                        let probability = p / total;
                        transitions.push(Transition {
                            state: s,
                            action: a,
                            next_state: rng.random_range(0..n),
                            probability,
                        });
                    }
                }
            }
            let mdp = TabularMdp::new(n, n_actions, 0.95, vec![1.0 / n as f64; n], transitions).unwrap();
            let model = SuccessorMajor::new(&mdp);
            // Rounded values make exact ties between actions likely.
            let values: Vec<f64> = (0..n).map(|_| (rng.random_range(-4.0..4.0f64)).round()).collect();
            let state = Reward::State((0..n).map(|_| rng.random_range(-1.0..1.0)).collect());
            let state_action = Reward::StateAction {
                n_actions,
                values: (0..n * n_actions).map(|_| rng.random_range(-1.0..1.0f64).round()).collect(),
            };
            for reward in [&state, &state_action] {
                with_terms!(reward, |terms| {
                    let reference = ActionMajor { mdp: &mdp, reward: terms };
                    with_kernel!(&mdp, model, terms, |kernel| check_same(&kernel, &reference, &values));
                });
            }
        }
    }
}
