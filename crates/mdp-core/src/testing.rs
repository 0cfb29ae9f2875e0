//! Test utilities (feature `testing`): shrinkable [`proptest`](mod@proptest) strategies for random
//! MDPs\R, feature maps, policies, rewards and weight vectors, and dense oracles that
//! compute feature expectations and values without any of this crate's sparse code.
//!
//! Every workspace crate's property tests (`tests/properties.rs`) draw their cases from
//! here, so that "a random MDP" means the same thing everywhere, and take their
//! [`ProptestConfig`] from [`config`], which honours `PROPTEST_CASES` (the case count;
//! `cargo xtask prop` raises it) and `PROPTEST_RNG_SEED` (the seed; without it a fixed
//! seed makes `cargo test` reproducible).
//!
//! # What a random MDP is
//! [`mdp`] (with [`Sizes::default`]): 2 to 12 states, 1 to 4 actions, `k` = 1 to 5
//! features, `gamma` in `[0.5, 0.95]`; every `(s, a)` row has 1 to 4 successors (so
//! some rows are deterministic) with weights in `[0.05, 1]` normalised to sum to 1;
//! the start distribution has random weights (uniform if they are all zero); feature
//! values are 0, 1 or uniform in `[0, 1]`, so both indicator features (as in the
//! paper's gridworld) and continuous ones occur. Everything shrinks towards fewer
//! states, actions and features, `gamma = 0.5`, single successors and zero features.
//!
//! # Oracles
//! [`MdpSpec`] keeps the raw numbers, and the oracles work on them densely:
//! [`oracle_visitation`] sums the series `d = sum_t gamma^t (P_pi^T)^t D` until its tail
//! `gamma^t / (1 - gamma)` is below [`ORACLE_TAIL`] (relative to the scale `1 / (1 -
//! gamma)`), [`oracle_values`] does the same for `V^pi`, and [`oracle_optimal_values`]
//! runs Jacobi value iteration until the MacQueen bounds pin `V*` to
//! [`ORACLE_VI_TOLERANCE`] relative to `max |R| / (1 - gamma)`. They share no code with the sparse LU of
//! [`crate::Evaluator`] or with the planners.

use std::ops::RangeInclusive;

use proptest::collection::vec;
use proptest::prelude::*;
pub use proptest::test_runner::Config as ProptestConfig;

use crate::{Features, Policy, Reward, TabularMdp, Transition};

/// The seed `cargo test` uses when `PROPTEST_RNG_SEED` is not set, so that a plain
/// `cargo test` sees the same cases on every run. `cargo xtask prop` draws a fresh seed
/// and prints it.
pub const DEFAULT_SEED: u64 = 2004;

/// Relative size of the neglected tail of the oracles' series (see the module
/// documentation).
pub const ORACLE_TAIL: f64 = 1e-14;

/// Relative width of the bounds on `V*` at which [`oracle_optimal_values`] stops (above
/// the rounding of values of size `max |R| / (1 - gamma)`).
pub const ORACLE_VI_TOLERANCE: f64 = 1e-12;

/// The case count: `PROPTEST_CASES` if it is set to a number, else `default`.
pub fn cases(default: u32) -> u32 {
    std::env::var("PROPTEST_CASES").ok().and_then(|v| v.trim().parse().ok()).unwrap_or(default)
}

/// The proptest configuration of a property with `default_cases` cases under `cargo
/// test`.
///
/// - `cases`: `PROPTEST_CASES` if set, else `default_cases`.
/// - The seed: `PROPTEST_RNG_SEED` if set, else [`DEFAULT_SEED`]; it is printed to
///   stderr, which the test harness shows when the test fails, so a failure can be
///   replayed with `PROPTEST_RNG_SEED=<seed> PROPTEST_CASES=<cases>`.
/// - No failure persistence (no `proptest-regressions` files in the source tree): the
///   seed and the shrunk case in the failure message are the record.
/// - Shrinking is capped at 256 steps (`PROPTEST_MAX_SHRINK_ITERS` overrides), because a
///   case of the apprenticeship properties runs a whole learning loop.
pub fn config(default_cases: u32) -> ProptestConfig {
    let mut config =
        ProptestConfig { cases: cases(default_cases), failure_persistence: None, ..ProptestConfig::default() };
    let seed = match std::env::var("PROPTEST_RNG_SEED").ok().and_then(|v| v.trim().parse().ok()) {
        Some(seed) => seed,
        None => {
            config.rng_seed = proptest::test_runner::RngSeed::Fixed(DEFAULT_SEED);
            DEFAULT_SEED
        }
    };
    if std::env::var_os("PROPTEST_MAX_SHRINK_ITERS").is_none() {
        config.max_shrink_iters = 256;
    }
    eprintln!("proptest: {} cases, seed {seed} (replay with PROPTEST_RNG_SEED={seed})", config.cases);
    config
}

/// Ranges of the sizes of a random MDP.
#[derive(Debug, Clone)]
pub struct Sizes {
    /// Number of states.
    pub states: RangeInclusive<usize>,
    /// Number of actions.
    pub actions: RangeInclusive<usize>,
    /// Number of features `k`.
    pub features: RangeInclusive<usize>,
    /// Discount factor.
    pub gamma: RangeInclusive<f64>,
}

impl Default for Sizes {
    /// States 2..=12, actions 1..=4, `k` 1..=5, `gamma` in `[0.5, 0.95]`.
    fn default() -> Self {
        Self { states: 2..=12, actions: 1..=4, features: 1..=5, gamma: 0.5..=0.95 }
    }
}

/// A random MDP\R with state features, as plain numbers (what the oracles read).
#[derive(Debug, Clone)]
pub struct MdpSpec {
    /// Number of states.
    pub n_states: usize,
    /// Number of actions.
    pub n_actions: usize,
    /// Discount factor.
    pub gamma: f64,
    /// Start distribution (sums to 1).
    pub initial: Vec<f64>,
    /// Row `s * n_actions + a`: `(next_state, probability)` pairs summing to 1; a next
    /// state may repeat (the probabilities add up).
    pub rows: Vec<Vec<(usize, f64)>>,
    /// `phi(s)`, one row of `k` values in `[0, 1]` per state.
    pub phi: Vec<Vec<f64>>,
}

impl MdpSpec {
    /// Builds a spec from unnormalised numbers: `initial` weights (all zero means
    /// uniform) and `(next_state, weight)` rows with positive weights.
    pub fn from_weights(
        n_actions: usize,
        gamma: f64,
        initial: Vec<f64>,
        rows: Vec<Vec<(usize, f64)>>,
        phi: Vec<Vec<f64>>,
    ) -> Self {
        let n_states = phi.len();
        assert_eq!(rows.len(), n_states * n_actions, "one row per (state, action)");
        let total: f64 = initial.iter().sum();
        let initial = if total > 0.0 {
            initial.iter().map(|w| w / total).collect()
        } else {
            vec![1.0 / n_states as f64; n_states]
        };
        let rows = rows
            .into_iter()
            .map(|row| {
                let total: f64 = row.iter().map(|(_, w)| w).sum();
                assert!(total > 0.0, "a row needs a positive weight");
                row.into_iter().map(|(next, w)| (next, w / total)).collect()
            })
            .collect();
        Self { n_states, n_actions, gamma, initial, rows, phi }
    }

    /// Number of features `k`.
    pub fn k(&self) -> usize {
        self.phi.first().map_or(0, Vec::len)
    }

    /// `1 / (1 - gamma)`: the largest feature expectation and the scale of tolerances.
    pub fn horizon_scale(&self) -> f64 {
        1.0 / (1.0 - self.gamma)
    }

    /// The checked [`TabularMdp`] (panics if the spec is invalid, which the strategies
    /// never produce).
    pub fn mdp(&self) -> TabularMdp {
        let transitions = self.rows.iter().enumerate().flat_map(|(row, entries)| {
            let (state, action) = (row / self.n_actions, row % self.n_actions);
            entries.iter().map(move |&(next_state, probability)| Transition { state, action, next_state, probability })
        });
        TabularMdp::new(self.n_states, self.n_actions, self.gamma, self.initial.clone(), transitions)
            .expect("a generated mdp is valid")
    }

    /// The checked state [`Features`].
    pub fn features(&self) -> Features {
        Features::from_rows(&self.phi).expect("generated features are valid")
    }

    /// `P(next | state, action)` as a dense row-major `[state][action][next]` array.
    pub fn dense_transitions(&self) -> Vec<f64> {
        let n = self.n_states;
        let mut p = vec![0.0; n * self.n_actions * n];
        for (row, entries) in self.rows.iter().enumerate() {
            for &(next, probability) in entries {
                p[row * n + next] += probability;
            }
        }
        p
    }

    /// The state reward `R(s) = w . phi(s)` computed from the raw rows.
    pub fn linear_reward(&self, w: &[f64]) -> Vec<f64> {
        self.phi.iter().map(|row| row.iter().zip(w).map(|(f, x)| f * x).sum()).collect()
    }
}

/// One feature value: 0, 1 or uniform in `[0, 1]`.
pub fn feature_value() -> impl Strategy<Value = f64> {
    prop_oneof![Just(0.0), Just(1.0), 0.0..=1.0]
}

/// A random MDP\R with features, with sizes drawn from `sizes`.
pub fn mdp_with(sizes: Sizes) -> impl Strategy<Value = MdpSpec> {
    (sizes.states, sizes.actions, sizes.features, sizes.gamma).prop_flat_map(|(n, n_actions, k, gamma)| {
        let row = vec((0..n, 0.05..=1.0f64), 1..=n.min(4));
        (Just(n_actions), Just(gamma), vec(0.0..=1.0f64, n), vec(row, n * n_actions), vec(vec(feature_value(), k), n))
            .prop_map(|(n_actions, gamma, initial, rows, phi)| {
                MdpSpec::from_weights(n_actions, gamma, initial, rows, phi)
            })
    })
}

/// A random MDP\R with features of the default [`Sizes`].
pub fn mdp() -> impl Strategy<Value = MdpSpec> {
    mdp_with(Sizes::default())
}

/// A deterministic policy on `n_states` states and `n_actions` actions.
pub fn deterministic_policy(n_states: usize, n_actions: usize) -> impl Strategy<Value = Policy> {
    vec(0..n_actions, n_states).prop_map(move |a| Policy::deterministic(a, n_actions).expect("valid actions"))
}

/// A stochastic policy: each row has weights in `[0, 1]`, normalised (uniform if all
/// zero), so some actions have probability zero.
pub fn stochastic_policy(n_states: usize, n_actions: usize) -> impl Strategy<Value = Policy> {
    vec(prop_oneof![Just(0.0), 0.0..=1.0f64], n_states * n_actions).prop_map(move |w| {
        let p: Vec<f64> = w
            .chunks_exact(n_actions)
            .flat_map(|row| {
                let total: f64 = row.iter().sum();
                let uniform = 1.0 / n_actions as f64;
                row.iter().map(move |x| if total > 0.0 { x / total } else { uniform }).collect::<Vec<_>>()
            })
            .collect();
        Policy::stochastic(p, n_actions).expect("rows are distributions")
    })
}

/// A deterministic or a stochastic policy.
pub fn policy(n_states: usize, n_actions: usize) -> BoxedStrategy<Policy> {
    prop_oneof![deterministic_policy(n_states, n_actions), stochastic_policy(n_states, n_actions)].boxed()
}

/// A reward on states or on state-action pairs, entries uniform in `[-1, 1]` times a
/// scale `10^e`, `e` in `-3..=3`.
pub fn reward(n_states: usize, n_actions: usize) -> impl Strategy<Value = Reward> {
    let state = vec(-1.0..=1.0f64, n_states).prop_map(Reward::State).boxed();
    let state_action = vec(-1.0..=1.0f64, n_states * n_actions)
        .prop_map(move |values| Reward::StateAction { n_actions, values })
        .boxed();
    (prop_oneof![state, state_action], -3..=3i32).prop_map(|(reward, e)| {
        let scale = 10f64.powi(e);
        match reward {
            Reward::State(v) => Reward::State(v.into_iter().map(|x| x * scale).collect()),
            Reward::StateAction { n_actions, values } => {
                Reward::StateAction { n_actions, values: values.into_iter().map(|x| x * scale).collect() }
            }
        }
    })
}

/// A direction: `k` entries in `[-1, 1]`, at least one of them non-zero.
fn direction(k: usize) -> impl Strategy<Value = Vec<f64>> {
    vec(-1.0..=1.0f64, k).prop_map(|mut v| {
        if v.iter().all(|x| *x == 0.0) {
            v[0] = 1.0;
        }
        v
    })
}

/// Weights in the Euclidean unit ball `||w||_2 <= 1` (the `w` of Eq. 8-13): a random
/// direction scaled to a radius in `[0, 1]`, which is 1 (the sphere) half of the time.
pub fn unit_ball_weights(k: usize) -> impl Strategy<Value = Vec<f64>> {
    (direction(k), prop_oneof![Just(1.0), 0.0..=1.0f64]).prop_map(|(v, r)| {
        let norm = v.iter().map(|x| x * x).sum::<f64>().sqrt();
        v.iter().map(|x| r * x / norm).collect()
    })
}

/// True weights with `||w*||_1 <= 1` (Sec. 2, so that `|R*| <= 1`): a random direction
/// scaled to an l1 radius in `[0, 1]`, which is 1 half of the time.
pub fn l1_ball_weights(k: usize) -> impl Strategy<Value = Vec<f64>> {
    (direction(k), prop_oneof![Just(1.0), 0.0..=1.0f64]).prop_map(|(v, r)| {
        let norm: f64 = v.iter().map(|x| x.abs()).sum();
        v.iter().map(|x| r * x / norm).collect()
    })
}

/// Simplex weights over `n` items: random weights in `[0, 1]`, some exactly zero,
/// normalised (the first item gets everything if all are zero).
pub fn simplex_weights(n: usize) -> impl Strategy<Value = Vec<f64>> {
    vec(prop_oneof![Just(0.0), 0.0..=1.0f64], n).prop_map(|mut w| {
        let total: f64 = w.iter().sum();
        if total > 0.0 {
            w.iter_mut().for_each(|x| *x /= total);
        } else {
            w[0] = 1.0;
        }
        w
    })
}

/// Number of terms after which `gamma^t / (1 - gamma) <= ORACLE_TAIL / (1 - gamma)`.
fn series_length(gamma: f64) -> usize {
    if gamma == 0.0 { 1 } else { (ORACLE_TAIL.ln() / gamma.ln()).ceil() as usize + 1 }
}

/// `P_pi(next | s) = sum_a pi(a | s) P(next | s, a)`, dense row-major.
fn policy_matrix(spec: &MdpSpec, policy: &Policy) -> Vec<f64> {
    let (n, m) = (spec.n_states, spec.n_actions);
    let p = spec.dense_transitions();
    let mut out = vec![0.0; n * n];
    for s in 0..n {
        for a in 0..m {
            let pa = policy.probability(s, a);
            if pa > 0.0 {
                for next in 0..n {
                    out[s * n + next] += pa * p[(s * m + a) * n + next];
                }
            }
        }
    }
    out
}

/// The discounted state visitation `d = sum_t gamma^t (P_pi^T)^t D`, densely.
pub fn oracle_visitation(spec: &MdpSpec, policy: &Policy) -> Vec<f64> {
    let n = spec.n_states;
    let p = policy_matrix(spec, policy);
    let mut dist = spec.initial.clone();
    let mut d = vec![0.0; n];
    let mut discount = 1.0;
    for _ in 0..series_length(spec.gamma) {
        d.iter_mut().zip(&dist).for_each(|(x, y)| *x += discount * y);
        let mut next = vec![0.0; n];
        for s in 0..n {
            if dist[s] != 0.0 {
                for t in 0..n {
                    next[t] += dist[s] * p[s * n + t];
                }
            }
        }
        dist = next;
        discount *= spec.gamma;
    }
    d
}

/// The feature expectations `mu(pi) = sum_s d(s) phi(s)` (Eq. 4), densely.
pub fn oracle_feature_expectations(spec: &MdpSpec, policy: &Policy) -> Vec<f64> {
    let d = oracle_visitation(spec, policy);
    let mut mu = vec![0.0; spec.k()];
    for (ds, row) in d.iter().zip(&spec.phi) {
        mu.iter_mut().zip(row).for_each(|(m, f)| *m += ds * f);
    }
    mu
}

/// `R(s, a)` of a state or state-action reward.
fn reward_at(reward: &Reward, n_actions: usize, s: usize, a: usize) -> f64 {
    match reward {
        Reward::State(r) => r[s],
        Reward::StateAction { values, .. } => values[s * n_actions + a],
    }
}

/// The values `V^pi` for `reward`, by the series `sum_t gamma^t P_pi^t r_pi`, densely.
pub fn oracle_values(spec: &MdpSpec, reward: &Reward, policy: &Policy) -> Vec<f64> {
    let (n, m) = (spec.n_states, spec.n_actions);
    let p = policy_matrix(spec, policy);
    let r: Vec<f64> =
        (0..n).map(|s| (0..m).map(|a| policy.probability(s, a) * reward_at(reward, m, s, a)).sum()).collect();
    // V = r + gamma P V, iterated from 0: the n-th iterate is the n-term series.
    let mut v = vec![0.0; n];
    for _ in 0..series_length(spec.gamma) {
        v = (0..n).map(|s| r[s] + spec.gamma * (0..n).map(|t| p[s * n + t] * v[t]).sum::<f64>()).collect();
    }
    v
}

/// The objective `sum_s D(s) V(s)` (Eq. 1) of values `v`.
pub fn oracle_objective(spec: &MdpSpec, v: &[f64]) -> f64 {
    spec.initial.iter().zip(v).map(|(d, x)| d * x).sum()
}

/// The optimal values `V*` for `reward`, by Jacobi value iteration stopped when the
/// MacQueen bounds `V + min(TV - V) / (1 - gamma) <= V* <= V + max(TV - V) / (1 - gamma)`
/// are [`ORACLE_VI_TOLERANCE`] apart relative to `max |R| / (1 - gamma)` (or after
/// 100,000 sweeps); returns the middle of the bounds.
pub fn oracle_optimal_values(spec: &MdpSpec, reward: &Reward) -> Vec<f64> {
    let (n, m, gamma) = (spec.n_states, spec.n_actions, spec.gamma);
    let p = spec.dense_transitions();
    let scale = (0..n).flat_map(|s| (0..m).map(move |a| (s, a))).map(|(s, a)| reward_at(reward, m, s, a).abs());
    let scale = scale.fold(0.0, f64::max) / (1.0 - gamma);
    let mut v = vec![0.0; n];
    for _ in 0..100_000 {
        let next: Vec<f64> = (0..n)
            .map(|s| {
                (0..m)
                    .map(|a| {
                        let e: f64 = (0..n).map(|t| p[(s * m + a) * n + t] * v[t]).sum();
                        reward_at(reward, m, s, a) + gamma * e
                    })
                    .fold(f64::NEG_INFINITY, f64::max)
            })
            .collect();
        let (lo, hi) = next.iter().zip(&v).fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), (x, y)| {
            let r = x - y;
            (lo.min(r), hi.max(r))
        });
        v = next;
        // After the step, the bounds around the new iterate are gamma times as wide.
        if gamma * (hi - lo) / (1.0 - gamma) <= ORACLE_VI_TOLERANCE * scale {
            let shift = gamma * 0.5 * (lo + hi) / (1.0 - gamma);
            return v.iter().map(|x| x + shift).collect();
        }
    }
    v
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{feature_expectations, objective, policy_values};
    use proptest::test_runner::TestRunner;

    #[test]
    fn generated_mdps_are_valid_and_the_oracles_agree_with_the_sparse_code() {
        let mut runner = TestRunner::new(config(32));
        let strategy = mdp().prop_flat_map(|spec| {
            let (n, m) = (spec.n_states, spec.n_actions);
            (Just(spec), policy(n, m), reward(n, m))
        });
        runner
            .run(&strategy, |(spec, policy, reward)| {
                let sizes = Sizes::default();
                prop_assert!(sizes.states.contains(&spec.n_states) && sizes.actions.contains(&spec.n_actions));
                prop_assert!(sizes.features.contains(&spec.k()) && sizes.gamma.contains(&spec.gamma));
                let (mdp, phi) = (spec.mdp(), spec.features());
                let scale = spec.horizon_scale();
                let mu = feature_expectations(&mdp, &phi, &policy).unwrap();
                let oracle = oracle_feature_expectations(&spec, &policy);
                for (a, b) in mu.iter().zip(&oracle) {
                    prop_assert!((a - b).abs() <= 1e-10 * scale, "{mu:?} vs {oracle:?}");
                }
                let v = policy_values(&mdp, &reward, &policy).unwrap();
                let vo = oracle_values(&spec, &reward, &policy);
                let vscale = reward.max_abs() * scale;
                for (a, b) in v.iter().zip(&vo) {
                    prop_assert!((a - b).abs() <= 1e-10 * vscale, "{v:?} vs {vo:?}");
                }
                prop_assert!((objective(&mdp, &v) - oracle_objective(&spec, &vo)).abs() <= 1e-10 * vscale);
                // V* dominates V^pi.
                let v_star = oracle_optimal_values(&spec, &reward);
                prop_assert!(v_star.iter().zip(&vo).all(|(a, b)| *a >= b - 1e-10 * vscale));
                Ok(())
            })
            .unwrap();
    }

    #[test]
    fn weights_lie_in_their_balls() {
        let mut runner = TestRunner::new(config(64));
        let strategy = (1..=5usize).prop_flat_map(|k| (unit_ball_weights(k), l1_ball_weights(k), simplex_weights(k)));
        runner
            .run(&strategy, |(w2, w1, lambda)| {
                prop_assert!(w2.iter().map(|x| x * x).sum::<f64>() <= 1.0 + 1e-12);
                prop_assert!(w1.iter().map(|x| x.abs()).sum::<f64>() <= 1.0 + 1e-12);
                prop_assert!(lambda.iter().all(|&x| x >= 0.0));
                prop_assert!((lambda.iter().sum::<f64>() - 1.0).abs() <= 1e-12);
                Ok(())
            })
            .unwrap();
    }
}
