//! Property-based checks of the paper's bounds over random MDPs, feature maps, gammas,
//! `k` and epsilons (issue #6; each property, its equation and what a failure means
//! are in docs/verification.md).
//!
//! - `theorem1`: both methods, every iteration under the proof's bound (Eq. 17), and
//!   (where it is below the cap) the number of planner calls under the proof's
//!   explicit form of Eq. 14.
//! - `lemma3`: each step shrinks the distance by at least the factor of Eq. 16 (and
//!   by the sharper intermediate inequality of its proof), and the projection
//!   coefficient lies in `[0, 1]`, when `mu_E` is attainable.
//! - `eq13`: after termination, for `||w||_2 <= 1` some returned policy has
//!   `w . mu^(i) >= w . mu_E - epsilon` (Eq. 13).
//! - `theorem2`: with `m >= 2k / (epsilon (1 - gamma))^2 log(2k / delta)` trajectories,
//!   `||mu_E - mu_hat_E||_inf <= epsilon / (2 sqrt k)` in at least a `1 - delta` share
//!   of repeated trials (a binomial test), and the end-to-end guarantee (Eq. 15, 20).
//! - `caratheodory`: the reduction keeps the point on at most `k + 1` points, and the
//!   output mixture of a run is the hull's closest point to `mu_E`, within `epsilon`
//!   after convergence (Eq. 6-9, footnote 6).
//! - `degradation`: with `R* = w* . phi + residual`, the loss against the expert is at
//!   most `|w* . (mu - mu_E)| + 2 ||residual||_inf / (1 - gamma)` (end of Sec. 4).
//!
//! All runs use the exact planner (policy iteration), as the proofs assume. Case
//! counts: `PROPTEST_CASES` (defaults below); seed: `PROPTEST_RNG_SEED`. Setting
//! `IRL_PROPERTY_STATS=1` prints one line per case with how tight the bounds were.

use irl::{Config, Method, Outcome, Termination, apprenticeship, best_policy, closest_point};
use mdp_core::testing::{self, MdpSpec, oracle_feature_expectations, oracle_objective, oracle_values};
use mdp_core::{Features, Mixture, Policy, Reward, TabularMdp, dot};
use proptest::prelude::*;
use rand::SeedableRng;
use rand::rngs::StdRng;
use solvers::{Planner, PolicyIteration};

/// Cases under `cargo test` (`cargo xtask prop` runs more).
const THEOREM1_CASES: u32 = 64;
const LEMMA3_CASES: u32 = 64;
const EQ13_CASES: u32 = 64;
const THEOREM2_CASES: u32 = 32;
const CARATHEODORY_CASES: u32 = 64;
const DEGRADATION_CASES: u32 = 64;

/// The most planner calls a run may make, whatever Eq. 14 allows (it allows up to
/// millions for small epsilon); a run stopped by this cap before Eq. 14's count is
/// inconclusive for the count, not a failure.
const ITERATION_CAP: usize = 2000;
/// Round-off in the projection method's arithmetic, relative to `1 / (1 - gamma)`.
const ROUND_OFF: f64 = 1e-9;
/// The max-margin `t` comes from an interior-point solve accurate to about 1e-8 of the
/// data scale, and is accepted with a certified bracket of `CERTIFICATE_TOLERANCE =
/// 1e-6` of it; relative to `1 / (1 - gamma)`.
const SOCP_SLACK: f64 = 2e-6;

fn norm(x: &[f64]) -> f64 {
    dot(x, x).sqrt()
}

fn diff(a: &[f64], b: &[f64]) -> Vec<f64> {
    a.iter().zip(b).map(|(x, y)| x - y).collect()
}

fn stats() -> bool {
    std::env::var_os("IRL_PROPERTY_STATS").is_some()
}

// ---------------------------------------------------------------------------------
// The proof's constants (Appendix A)

/// `sqrt(k) / (1 - gamma)`: the diameter of `[0, 1 / (1 - gamma)]^k`, which holds every
/// feature expectation, so also the largest possible `t^(1)`.
fn diameter(k: usize, gamma: f64) -> f64 {
    (k as f64).sqrt() / (1.0 - gamma)
}

/// The factor by which the proof of Theorem 1 shrinks `t` per iteration while `t >
/// epsilon`: `sqrt(k) / sqrt(k + (1 - gamma)^2 epsilon^2)`.
///
/// This is the factor of the explicit iteration count after Eq. 17, and a tightening of
/// the paper's proof: Lemma 3's proof bounds the norms of the points in `M` by `k / (1 -
/// gamma)` (Eq. 16's factor has `k` where this has `sqrt(k)`); their true bound is the
/// diameter of `[0, 1 / (1 - gamma)]^k`, `sqrt(k) / (1 - gamma)`, which gives this
/// factor. Eq. 17 as printed has `sqrt(k) / sqrt(k^2 + ...)`, which does not hold: it
/// would claim that `t` roughly halves per iteration for `k = 4`.
fn rho_theorem1(k: usize, gamma: f64, epsilon: f64) -> f64 {
    let k = k as f64;
    (k / (k + (1.0 - gamma).powi(2) * epsilon * epsilon)).sqrt()
}

/// Eq. 17 in the proof's form: `t^(i+1) <= rho^i sqrt(k) / (1 - gamma)` after `i`
/// planner calls (`t^(1) <= sqrt(k) / (1 - gamma)`, and each call shrinks `t` by
/// `rho` while `t > epsilon`). The paper writes `rho^i` for `t^(i)`, one factor more
/// than the proof gives.
fn eq17_bound(k: usize, gamma: f64, epsilon: f64, calls: usize) -> f64 {
    (calls as f64 * rho_theorem1(k, gamma, epsilon).ln()).exp() * diameter(k, gamma)
}

/// The proof's explicit form of Eq. 14: `t <= epsilon` once the number of planner
/// calls `i` satisfies `i >= log(sqrt(k) / ((1 - gamma) epsilon)) / log(sqrt((1 -
/// gamma)^2 epsilon^2 + k) / sqrt(k))`; the smallest such integer.
fn eq14_calls(k: usize, gamma: f64, epsilon: f64) -> usize {
    let kf = k as f64;
    let numerator = (kf.sqrt() / ((1.0 - gamma) * epsilon)).ln();
    if numerator <= 0.0 {
        return 0;
    }
    let denominator = (((1.0 - gamma).powi(2) * epsilon * epsilon + kf).sqrt() / kf.sqrt()).ln();
    let calls = (numerator / denominator).ceil();
    if calls > 1e15 { usize::MAX } else { calls as usize }
}

/// Eq. 16: `||mu_E - mu_tilde^(i+1)|| / ||mu_E - mu_bar^(i)|| <= k / sqrt(k^2 + (1 -
/// gamma)^2 ||mu_E - mu_bar^(i)||^2)`.
fn eq16_factor(k: usize, gamma: f64, distance: f64) -> f64 {
    let k = k as f64;
    k / (k * k + (1.0 - gamma).powi(2) * distance * distance).sqrt()
}

// ---------------------------------------------------------------------------------
// Cases

/// The expert: optimal for true weights `w*` with `||w*||_1 <= 1` (the paper's
/// experiments; `mu_E` is a vertex of the set of feature expectations), a given
/// deterministic or stochastic policy, or the mixture (Sec. 2) of the optimal policies
/// of 2 to 4 weight vectors (a point inside the hull of vertices), or the mixture of an
/// optimal policy and the same policy with one state's action changed (a point on a
/// segment between neighbouring vertices, often on the boundary: the slow case of the
/// projection method). The theorems do not need the expert to be optimal; in every
/// case `mu_E` is attainable.
#[derive(Debug, Clone)]
enum Expert {
    Optimal(Vec<f64>),
    Given(Policy),
    Mixture(Vec<Vec<f64>>, Vec<f64>),
    Edge { w: Vec<f64>, state: usize, action: usize, lambda: f64 },
}

fn optimal_policy(mdp: &TabularMdp, features: &Features, w: &[f64]) -> Policy {
    PolicyIteration::default().plan(mdp, &features.reward(w).unwrap(), None).unwrap().policy
}

impl Expert {
    fn mixture(&self, mdp: &TabularMdp, features: &Features) -> Mixture {
        match self {
            Expert::Optimal(w) => Mixture::new(vec![optimal_policy(mdp, features, w)], vec![1.0]),
            Expert::Given(policy) => Mixture::new(vec![policy.clone()], vec![1.0]),
            Expert::Mixture(ws, lambda) => {
                Mixture::new(ws.iter().map(|w| optimal_policy(mdp, features, w)).collect(), lambda.clone())
            }
            Expert::Edge { w, state, action, lambda } => {
                let vertex = optimal_policy(mdp, features, w);
                let mut actions = vertex.as_deterministic().expect("planners return deterministic policies").to_vec();
                actions[*state] = *action;
                let neighbour = Policy::deterministic(actions, mdp.n_actions()).unwrap();
                Mixture::new(vec![vertex, neighbour], vec![*lambda, 1.0 - lambda])
            }
        }
        .unwrap()
    }
}

fn expert(spec: &MdpSpec) -> impl Strategy<Value = Expert> + use<> {
    let (n, m, k) = (spec.n_states, spec.n_actions, spec.k());
    let mixture = (2..=4usize).prop_flat_map(move |c| {
        (proptest::collection::vec(testing::l1_ball_weights(k), c), testing::simplex_weights(c))
            .prop_map(|(ws, lambda)| Expert::Mixture(ws, lambda))
    });
    let edge = (testing::l1_ball_weights(k), 0..n, 0..m, 0.0..=1.0f64)
        .prop_map(|(w, state, action, lambda)| Expert::Edge { w, state, action, lambda });
    prop_oneof![
        testing::l1_ball_weights(k).prop_map(Expert::Optimal),
        testing::policy(n, m).prop_map(Expert::Given),
        mixture,
        edge,
    ]
}

/// A learning problem: an MDP, an expert, `epsilon = 10^e sqrt(k) / (1 - gamma)` (a
/// fraction of the diameter of the set of feature expectations) with `e` in `range`,
/// and the seed of `pi^(0)`.
#[derive(Debug, Clone)]
struct Problem {
    spec: MdpSpec,
    expert: Expert,
    log_epsilon: f64,
    seed: u64,
}

fn problem(log_epsilon: std::ops::RangeInclusive<f64>) -> impl Strategy<Value = Problem> {
    problem_with(testing::Sizes::default(), log_epsilon)
}

fn problem_with(sizes: testing::Sizes, log_epsilon: std::ops::RangeInclusive<f64>) -> impl Strategy<Value = Problem> {
    testing::mdp_with(sizes).prop_flat_map(move |spec| {
        (expert(&spec), log_epsilon.clone(), 0..1000u64, Just(spec))
            .prop_map(|(expert, log_epsilon, seed, spec)| Problem { spec, expert, log_epsilon, seed })
    })
}

/// A problem in which the loop has a step to check: at least two actions (with one,
/// every policy is the expert), and `mu^(0)` farther than `epsilon` from `mu_E` (else
/// the loop stops before its first planner call). Without these, over half the cases
/// of `theorem1` and `lemma3` checked no step or one (a mutation audit's count).
fn stepping_problem(log_epsilon: std::ops::RangeInclusive<f64>) -> impl Strategy<Value = Problem> {
    let sizes = testing::Sizes { actions: 2..=4, ..testing::Sizes::default() };
    problem_with(sizes, log_epsilon).prop_filter("mu^(0) within epsilon of mu_E: no step to check", |p| {
        let b = p.build();
        learn(&b, &b.mu_expert, Method::Projection, b.epsilon, 0, p.seed).iterations[0].t > b.epsilon
    })
}

/// A built problem: the checked MDP and features, the expert's policy and exact `mu_E`.
struct Built {
    mdp: TabularMdp,
    features: Features,
    expert: Mixture,
    mu_expert: Vec<f64>,
    k: usize,
    gamma: f64,
    epsilon: f64,
}

impl Problem {
    fn build(&self) -> Built {
        let (mdp, features) = (self.spec.mdp(), self.spec.features());
        let expert = self.expert.mixture(&mdp, &features);
        let mut mu_expert = vec![0.0; self.spec.k()];
        for (policy, l) in expert.policies().iter().zip(expert.weights()) {
            let mu = oracle_feature_expectations(&self.spec, policy);
            mu_expert.iter_mut().zip(&mu).for_each(|(e, x)| *e += l * x);
        }
        let (k, gamma) = (self.spec.k(), self.spec.gamma);
        let epsilon = 10f64.powf(self.log_epsilon) * diameter(k, gamma);
        Built { mdp, features, expert, mu_expert, k, gamma, epsilon }
    }
}

fn learn(b: &Built, mu_expert: &[f64], method: Method, epsilon: f64, max_iterations: usize, seed: u64) -> Outcome {
    let config = Config { method, epsilon, max_iterations, seed };
    apprenticeship(&b.mdp, &b.features, mu_expert, &PolicyIteration::default(), &config).unwrap()
}

/// Slack on a `t` of `method`, absolute.
fn slack(method: Method, gamma: f64) -> f64 {
    let relative = match method {
        Method::Projection => ROUND_OFF,
        Method::MaxMargin => SOCP_SLACK,
    };
    relative / (1.0 - gamma)
}

const METHODS: [Method; 2] = [Method::Projection, Method::MaxMargin];

// ---------------------------------------------------------------------------------
// theorem1

fn check_theorem1(p: &Problem) -> Result<(), TestCaseError> {
    let b = p.build();
    let n_bound = eq14_calls(b.k, b.gamma, b.epsilon);
    for method in METHODS {
        let cap = n_bound.min(ITERATION_CAP);
        let outcome = learn(&b, &b.mu_expert, method, b.epsilon, cap, p.seed);
        let slack = slack(method, b.gamma);
        let mut tightness: f64 = 0.0;
        for (calls, it) in outcome.iterations.iter().enumerate() {
            let bound = eq17_bound(b.k, b.gamma, b.epsilon, calls);
            prop_assert!(
                it.t <= bound + slack,
                "{:?}: after {} calls t = {} above Eq. 17's {}",
                method,
                calls,
                it.t,
                bound
            );
            tightness = tightness.max(it.t / bound);
        }
        let calls = outcome.iterations.len() - 1;
        match outcome.termination {
            Termination::Converged => {
                prop_assert!(outcome.final_t() <= b.epsilon);
                prop_assert!(calls <= n_bound, "{:?}: {} calls, Eq. 14 allows {}", method, calls, n_bound);
            }
            // Only the cap, below Eq. 14's count, may stop a run early.
            Termination::MaxIterations => {
                prop_assert!(cap < n_bound, "{:?}: hit the limit {} = Eq. 14's count", method, cap)
            }
            Termination::NoImprovement => {
                prop_assert!(
                    false,
                    "{:?}: no improvement at t = {} > epsilon = {} with mu_E attainable",
                    method,
                    outcome.final_t(),
                    b.epsilon
                )
            }
        }
        if stats() {
            eprintln!(
                "theorem1 stats: {method:?} k {} gamma {:.3} epsilon/diameter {:.2e} calls {calls} eq14 {n_bound} max t/eq17 {tightness:.3e} {:?}",
                b.k,
                b.gamma,
                b.epsilon / diameter(b.k, b.gamma),
                outcome.termination
            );
        }
    }
    Ok(())
}

// ---------------------------------------------------------------------------------
// lemma3

fn check_lemma3(p: &Problem) -> Result<(), TestCaseError> {
    let b = p.build();
    for method in METHODS {
        let outcome = learn(&b, &b.mu_expert, method, b.epsilon, 60, p.seed);
        let slack = slack(method, b.gamma);
        let mut worst: f64 = 0.0;
        for (i, pair) in outcome.iterations.windows(2).enumerate() {
            let (d, next) = (pair[0].t, pair[1].t);
            if d <= slack {
                continue;
            }
            // Eq. 16, as printed (the diameter bounded by k / (1 - gamma)).
            let factor = eq16_factor(b.k, b.gamma, d);
            prop_assert!(
                next <= factor * d + slack,
                "{:?}: step {}: t {} -> {}, Eq. 16 allows {}",
                method,
                i,
                d,
                next,
                factor * d
            );
            // The proof's intermediate inequality, with the new point's actual distance
            // a = ||mu^(i+1) - mu_E|| instead of its bound: t'^2 <= a^2 d^2 / (a^2 + d^2).
            let a = norm(&diff(&pair[1].mu, &b.mu_expert));
            let sharp = (a * a * d * d / (a * a + d * d)).sqrt();
            prop_assert!(
                next <= sharp + slack,
                "{:?}: step {}: t {} -> {}, Lemma 3's proof allows {}",
                method,
                i,
                d,
                next,
                sharp
            );
            worst = worst.max(next / (factor * d));
        }
        if method == Method::Projection {
            // "The point mu_tilde^(i+1) is a convex combination of mu_bar^(i) and
            // mu^(i+1)": replay Sec. 3.1 and check each coefficient (before any clipping)
            // is in [0, 1], up to round-off, and that the replay gives the same t.
            let mut mu_bar = outcome.iterations[0].mu.clone();
            for (i, it) in outcome.iterations.iter().enumerate().skip(1) {
                let d = diff(&it.mu, &mu_bar);
                let dd = dot(&d, &d);
                if dd <= 0.0 {
                    break;
                }
                let raw = dot(&d, &diff(&b.mu_expert, &mu_bar)) / dd;
                let tolerance = ROUND_OFF * (1.0 + norm(&diff(&b.mu_expert, &mu_bar)) / dd.sqrt());
                prop_assert!(
                    (-tolerance..=1.0 + tolerance).contains(&raw),
                    "step {}: projection coefficient {} outside [0, 1]",
                    i,
                    raw
                );
                let alpha = raw.clamp(0.0, 1.0);
                mu_bar.iter_mut().zip(&d).for_each(|(m, x)| *m += alpha * x);
                let t = norm(&diff(&b.mu_expert, &mu_bar));
                prop_assert!((t - it.t).abs() <= slack, "step {}: replayed t {} against {}", i, t, it.t);
            }
        }
        prop_assert!(
            outcome.termination != Termination::NoImprovement,
            "{:?}: no improvement with mu_E attainable",
            method
        );
        if stats() {
            eprintln!(
                "lemma3 stats: {method:?} k {} steps {} max ratio/eq16 {worst:.3}",
                b.k,
                outcome.iterations.len() - 1
            );
        }
    }
    Ok(())
}

// ---------------------------------------------------------------------------------
// eq13

fn check_eq13(p: &Problem, ws: &[Vec<f64>]) -> Result<(), TestCaseError> {
    let b = p.build();
    let eps = b.epsilon;
    for method in METHODS {
        let outcome = learn(&b, &b.mu_expert, method, eps, ITERATION_CAP, p.seed);
        if !outcome.converged() {
            // Eq. 13 speaks of a run that terminated with t <= epsilon; theorem1 checks
            // that runs do terminate.
            prop_assert_eq!(outcome.termination, Termination::MaxIterations);
            continue;
        }
        let slack = slack(method, b.gamma);
        let mus = outcome.mus();
        // The given directions, the worst one for the method's own point mu_bar (from it
        // towards mu_E: for max-margin the w of Eq. 10-12 at the optimum, mu_bar being
        // the hull's closest point), and the coordinate axes both ways.
        let mut directions = ws.to_vec();
        let own: Vec<f64> =
            (0..b.k).map(|c| mus.iter().zip(&outcome.point_weights).map(|(mu, l)| l * mu[c]).sum()).collect();
        let towards = diff(&b.mu_expert, &own);
        if norm(&towards) > 0.0 {
            directions.push(towards.iter().map(|x| x / norm(&towards)).collect());
        }
        for c in 0..b.k {
            for sign in [1.0, -1.0] {
                let mut e = vec![0.0; b.k];
                e[c] = sign;
                directions.push(e);
            }
        }
        for w in &directions {
            prop_assert!(norm(w) <= 1.0 + 1e-12);
            let target = dot(w, &b.mu_expert) - eps;
            let best = mus.iter().map(|mu| dot(w, mu)).fold(f64::NEG_INFINITY, f64::max);
            prop_assert!(
                best >= target - slack,
                "{:?}: w = {:?}: max_i w . mu^(i) = {} < w . mu_E - epsilon = {}",
                method,
                w,
                best,
                target
            );
            // best_policy automates "pick the best returned policy" (Sec. 3).
            let chosen = best_policy(&outcome, w).unwrap();
            prop_assert!(dot(w, &mus[chosen]) >= best - 1e-12 * best.abs().max(1.0), "best_policy is not the best");
        }
    }
    Ok(())
}

// ---------------------------------------------------------------------------------
// theorem2

/// Trials per case of the binomial test.
const TRIALS: usize = 20;
/// Trials per case (the first ones) that also run the learning loop end to end.
const END_TO_END_TRIALS: usize = 2;
/// False-alarm probability of each case's binomial test: over the 4000 cases of `cargo
/// xtask prop`, a correct implementation fails a run with probability at most 4e-3.
const BINOMIAL_ALPHA: f64 = 1e-6;

/// `P(Bin(n, p) >= f)`.
fn binomial_tail(n: usize, p: f64, f: usize) -> f64 {
    assert!(0.0 < p && p < 1.0, "p = {p}");
    let ln_choose = |n: usize, j: usize| -> f64 { (1..=j).map(|i| ((n - j + i) as f64 / i as f64).ln()).sum() };
    (f..=n).map(|j| (ln_choose(n, j) + j as f64 * p.ln() + (n - j) as f64 * (1.0 - p).ln()).exp()).sum()
}

/// The Theorem 2 case: a problem, its `delta` and `epsilon(1 - gamma) / sqrt(k)`.
fn theorem2_case() -> impl Strategy<Value = (Problem, f64, f64)> {
    (problem(-1.0..=-1.0), 0.05..=0.5f64, 0.2..=0.6f64)
}

fn check_theorem2(p: &Problem, delta: f64, relative: f64, ws: &[Vec<f64>]) -> Result<(), TestCaseError> {
    let b = p.build();
    let (k, gamma) = (b.k, b.gamma);
    let kf = k as f64;
    let epsilon = relative * kf.sqrt() / (1.0 - gamma);
    // Theorem 2's sample size and radius.
    let m = (2.0 * kf / (epsilon * (1.0 - gamma)).powi(2) * (2.0 * kf / delta).ln()).ceil() as usize;
    let radius = epsilon / (2.0 * kf.sqrt());
    // Trajectories stop after H steps (footnote 4): that moves mu_hat by at most
    // gamma^H / (1 - gamma), made a thousandth of the radius and added to it.
    let horizon = ((1e-3 * radius * (1.0 - gamma)).ln() / gamma.ln()).ceil() as usize;
    let truncation = gamma.powi(horizon as i32) / (1.0 - gamma);
    let mut failures = 0;
    let mut worst: f64 = 0.0;
    for trial in 0..TRIALS {
        let mut rng = StdRng::seed_from_u64(p.seed.wrapping_mul(1_000_003).wrapping_add(trial as u64));
        let demos: Vec<_> = (0..m).map(|_| b.expert.sample_trajectory(&b.mdp, horizon, &mut rng).1).collect();
        let mu_hat = irl::mu_expert_empirical(&b.mdp, &b.features, &demos).unwrap();
        let error = diff(&mu_hat, &b.mu_expert).iter().fold(0.0, |e: f64, x| e.max(x.abs()));
        worst = worst.max(error / radius);
        let good = error <= radius + truncation;
        if !good {
            failures += 1;
        }
        if trial < END_TO_END_TRIALS && good {
            // Eq. 19-20: on the good event ||mu_E - mu_hat_E||_2 <= epsilon / 2; run to
            // t <= epsilon / 2 and the output mixture is within epsilon of mu_E. A run
            // that stops because nothing improves has reached the hull's closest point to
            // mu_hat_E, which is no farther than mu_E (attainable), so the same holds.
            for method in METHODS {
                let outcome = learn(&b, &mu_hat, method, epsilon / 2.0, ITERATION_CAP, p.seed);
                prop_assert!(outcome.termination != Termination::MaxIterations, "{:?}: did not terminate", method);
                let learned = outcome.mixture().unwrap();
                let mu_mix = learned.mixture.feature_expectations(&b.mdp, &b.features).unwrap();
                // The truncation bias is per entry (the inf-norm): sqrt(k) of it in the
                // 2-norm, once on the way to mu_hat_E and once back.
                let slack = slack(method, gamma) + 2.0 * (b.k as f64).sqrt() * truncation;
                let distance = norm(&diff(&mu_mix, &b.mu_expert));
                prop_assert!(
                    distance <= epsilon + slack,
                    "{:?}: Eq. 20: ||mu_tilde - mu_E|| = {} > epsilon = {}",
                    method,
                    distance,
                    epsilon
                );
                // Eq. 15 for true rewards with ||w*||_1 <= 1.
                for w in ws {
                    let loss = dot(w, &b.mu_expert) - dot(w, &mu_mix);
                    prop_assert!(
                        loss <= epsilon + slack,
                        "{:?}: Eq. 15: loss {} > epsilon {} for w* = {:?}",
                        method,
                        loss,
                        epsilon,
                        w
                    );
                }
            }
        }
    }
    // Under the theorem each trial fails with probability at most delta.
    let p_value = binomial_tail(TRIALS, delta, failures);
    prop_assert!(
        p_value >= BINOMIAL_ALPHA,
        "{} of {} trials had ||mu_E - mu_hat_E||_inf > epsilon / (2 sqrt k) = {} with m = {}: P(Bin({}, delta = {}) >= {}) = {:e}",
        failures,
        TRIALS,
        radius,
        m,
        TRIALS,
        delta,
        failures,
        p_value
    );
    if stats() {
        eprintln!(
            "theorem2 stats: k {k} gamma {gamma:.3} m {m} delta {delta:.3} failures {failures}/{TRIALS} max error/radius {worst:.3}"
        );
    }
    Ok(())
}

// ---------------------------------------------------------------------------------
// caratheodory

/// Points for Caratheodory: feature expectations of random policies of a random MDP
/// (the real use), or points of a small integer grid (repeated and affinely dependent
/// points), with simplex weights (some zero) times a positive total.
fn caratheodory_case() -> impl Strategy<Value = (Vec<Vec<f64>>, Vec<f64>, usize)> {
    let from_policies = testing::mdp().prop_flat_map(|spec| {
        let (n, m) = (spec.n_states, spec.n_actions);
        (Just(spec), proptest::collection::vec(testing::policy(n, m), 1..=16)).prop_map(|(spec, policies)| {
            policies.iter().map(|p| oracle_feature_expectations(&spec, p)).collect::<Vec<_>>()
        })
    });
    let grid = (1..=5usize).prop_flat_map(|k| {
        proptest::collection::vec(proptest::collection::vec((0..3u8).prop_map(f64::from), k), 1..=16)
    });
    prop_oneof![from_policies, grid].prop_flat_map(|points: Vec<Vec<f64>>| {
        let n = points.len();
        let k = points[0].len();
        (Just(points), testing::simplex_weights(n), prop_oneof![Just(1.0), 0.1..=10.0f64])
            .prop_map(move |(points, lambda, total)| (points, lambda.iter().map(|l| l * total).collect(), k))
    })
}

fn check_caratheodory(points: &[Vec<f64>], weights: &[f64], k: usize) -> Result<(), TestCaseError> {
    let reduced = irl::caratheodory(points, weights).unwrap();
    let scale = points.iter().flatten().fold(1.0, |m: f64, x| m.max(x.abs()));
    let total: f64 = weights.iter().sum();
    let support = reduced.iter().filter(|&&x| x > 0.0).count();
    prop_assert!(support <= k + 1, "support {} > k + 1 = {}", support, k + 1);
    prop_assert!(reduced.iter().all(|&x| x >= 0.0), "negative weight {:?}", reduced);
    for (r, w) in reduced.iter().zip(weights) {
        prop_assert!(*w > 0.0 || *r == 0.0, "the support grew: {:?} from {:?}", reduced, weights);
    }
    prop_assert!((reduced.iter().sum::<f64>() - total).abs() <= 1e-12 * total, "the total changed");
    let combine = |lambda: &[f64]| -> Vec<f64> {
        (0..k).map(|c| points.iter().zip(lambda).map(|(p, l)| l * p[c]).sum()).collect()
    };
    let (before, after) = (combine(weights), combine(&reduced));
    let moved = norm(&diff(&before, &after));
    prop_assert!(moved <= 1e-9 * scale * total, "the point moved by {}: {:?} -> {:?}", moved, before, after);
    Ok(())
}

/// The output mixture of a learning run (end of Sec. 3, footnote 6): at most `k + 1`
/// policies, its exact feature expectations are its `point`, which is as close to
/// `mu_E` as the closest point of the hull of the returned `mu^(i)` and no farther than
/// the method's own point.
fn check_output_mixture(p: &Problem) -> Result<(), TestCaseError> {
    let b = p.build();
    for method in METHODS {
        let outcome = learn(&b, &b.mu_expert, method, b.epsilon, ITERATION_CAP, p.seed);
        let slack = slack(method, b.gamma);
        let learned = outcome.mixture().unwrap();
        prop_assert!(
            learned.mixture.policies().len() <= b.k + 1,
            "{:?}: {} policies",
            method,
            learned.mixture.policies().len()
        );
        // The oracle: the QP over the distinct points (the same hull).
        let mut distinct: Vec<Vec<f64>> = Vec::new();
        for mu in outcome.mus() {
            if !distinct.contains(&mu) {
                distinct.push(mu);
            }
        }
        let closest = closest_point(&distinct, &b.mu_expert).unwrap();
        let mu_mix = learned.mixture.feature_expectations(&b.mdp, &b.features).unwrap();
        let scale = 1.0 / (1.0 - b.gamma);
        prop_assert!(norm(&diff(&mu_mix, &learned.point)) <= 1e-9 * scale, "{:?}: mixture mu is not its point", method);
        // The reduction keeps the closest point: the mixture is as close as the QP's
        // answer over the distinct points (both exact to round-off: Wolfe's active-set
        // method polishes the cone solver's answer).
        let qp = ROUND_OFF * scale;
        prop_assert!(
            (learned.distance - closest.distance).abs() <= qp,
            "{:?}: mixture at {}, closest point at {}",
            method,
            learned.distance,
            closest.distance
        );
        // Independently of the QP: the point is the hull's closest to mu_E exactly when
        // no returned mu^(j) lies beyond the plane through it normal to mu_E - point,
        // `(mu^(j) - point) . (mu_E - point) <= 0` (the optimality condition of a
        // projection onto a convex set). A point merely in the hull and closer than the
        // method's own (such as mu_bar) fails it. Slack: round-off times the diameter
        // (with the cone solver's answer alone it had to be its 1e-8 accuracy times it).
        let to_expert = diff(&b.mu_expert, &learned.point);
        let optimality = qp * diameter(b.k, b.gamma);
        for (j, mu) in distinct.iter().enumerate() {
            let beyond = dot(&diff(mu, &learned.point), &to_expert);
            prop_assert!(
                beyond <= optimality,
                "{:?}: mu^({}) is {} beyond the plane at the mixture's point (allowed {})",
                method,
                j,
                beyond,
                optimality
            );
        }
        prop_assert!(
            learned.distance <= outcome.final_t() + slack,
            "{:?}: mixture at {} farther than the method's point at {} (slack {})",
            method,
            learned.distance,
            outcome.final_t(),
            slack
        );
        if outcome.converged() {
            prop_assert!(
                learned.distance <= b.epsilon + slack,
                "{:?}: converged but the mixture is at {}",
                method,
                learned.distance
            );
        }
    }
    Ok(())
}

// ---------------------------------------------------------------------------------
// degradation

/// The residual bound of the degradation property, with `||residual||_inf` at most
/// `10^e`, `e` in `[-3, 0]`.
fn degradation_case() -> impl Strategy<Value = (Problem, Vec<f64>, Vec<f64>)> {
    problem(-2.0..=-1.0).prop_flat_map(|p| {
        let (n, k) = (p.spec.n_states, p.spec.k());
        let residual = (proptest::collection::vec(-1.0..=1.0f64, n), -3.0..=0.0f64)
            .prop_map(|(r, e)| r.iter().map(|x| x * 10f64.powf(e)).collect::<Vec<_>>());
        (Just(p), testing::l1_ball_weights(k), residual)
    })
}

fn check_degradation(p: &Problem, w_star: &[f64], residual: &[f64]) -> Result<(), TestCaseError> {
    let b = p.build();
    let gamma = b.gamma;
    // R*(s) = w* . phi(s) + residual(s); the expert is optimal for R*, which lies outside
    // the span of the features.
    let r_star: Vec<f64> = p.spec.linear_reward(w_star).iter().zip(residual).map(|(r, e)| r + e).collect();
    let reward = Reward::State(r_star);
    let expert = PolicyIteration::default().plan(&b.mdp, &reward, None).unwrap().policy;
    let mu_expert = oracle_feature_expectations(&p.spec, &expert);
    let v_expert = oracle_objective(&p.spec, &oracle_values(&p.spec, &reward, &expert));
    let sup = residual.iter().fold(0.0, |m: f64, x| m.max(x.abs()));
    let span = residual.iter().fold(f64::NEG_INFINITY, |m: f64, x| m.max(*x))
        - residual.iter().fold(f64::INFINITY, |m: f64, x| m.min(*x));
    for method in METHODS {
        let outcome = learn(&b, &mu_expert, method, b.epsilon, ITERATION_CAP, p.seed);
        if !outcome.converged() {
            prop_assert_eq!(outcome.termination, Termination::MaxIterations);
            continue;
        }
        let learned = outcome.mixture().unwrap();
        // The mixture's value: the coin is flipped once, so it is the lambda-weighted sum.
        let v_mix: f64 = learned
            .mixture
            .policies()
            .iter()
            .zip(learned.mixture.weights())
            .map(|(pi, l)| l * oracle_objective(&p.spec, &oracle_values(&p.spec, &reward, pi)))
            .sum();
        let mu_mix = learned.mixture.feature_expectations(&b.mdp, &b.features).unwrap();
        let linear = dot(w_star, &diff(&mu_mix, &mu_expert)).abs();
        let loss = (v_mix - v_expert).abs();
        let rounding = 1e-9 / (1.0 - gamma);
        // V_R*(pi) = w* . mu(pi) + residual . d_pi with sum_s d_pi(s) = 1 / (1 - gamma), so
        // |V(pi) - V(pi_E)| <= |w* . (mu - mu_E)| + span(residual) / (1 - gamma)
        //                  <= |w* . (mu - mu_E)| + 2 ||residual||_inf / (1 - gamma).
        let stated = linear + 2.0 * sup / (1.0 - gamma);
        prop_assert!(loss <= stated + rounding, "{:?}: loss {} above the stated bound {}", method, loss, stated);
        let sharp = linear + span / (1.0 - gamma);
        prop_assert!(loss <= sharp + rounding, "{:?}: loss {} above the span bound {}", method, loss, sharp);
        // And in terms of epsilon: ||w*||_2 <= ||w*||_1 <= 1 and ||mu - mu_E||_2 <= epsilon.
        let slack = slack(method, gamma);
        prop_assert!(loss <= b.epsilon + 2.0 * sup / (1.0 - gamma) + slack + rounding);
        if stats() {
            eprintln!(
                "degradation stats: {method:?} residual {sup:.2e} loss {loss:.3e} linear part {linear:.3e} (loss - linear) / (2 sup / (1 - gamma)) {:.3}",
                (loss - linear) / (2.0 * sup / (1.0 - gamma)).max(f64::MIN_POSITIVE)
            );
        }
    }
    Ok(())
}

// ---------------------------------------------------------------------------------
// The properties. Each test function is named as its property, so that `cargo xtask
// prop` can run one with `--exact`.

proptest! {
    #![proptest_config(testing::config(THEOREM1_CASES))]
    /// Half the cases have `epsilon` of `10^-1.25` to `10^-0.8` diameters, where Eq. 14's
    /// count (149 to 1,824 calls, whatever `k` and `gamma`) is below `ITERATION_CAP`, so
    /// that a run still above `epsilon` after that many calls fails; the other half
    /// small epsilons, where the count is out of reach (6,912 calls and up) and only
    /// Eq. 17 and the termination are checked.
    #[test]
    fn theorem1(p in prop_oneof![stepping_problem(-1.25..=-0.8), stepping_problem(-4.0..=-1.5)]) {
        check_theorem1(&p)?;
    }
}

proptest! {
    #![proptest_config(testing::config(LEMMA3_CASES))]
    #[test]
    fn lemma3(p in stepping_problem(-4.0..=-2.0)) {
        check_lemma3(&p)?;
    }
}

proptest! {
    #![proptest_config(testing::config(EQ13_CASES))]
    #[test]
    fn eq13((p, ws) in problem(-3.0..=-1.0).prop_flat_map(|p| {
        let k = p.spec.k();
        (Just(p), proptest::collection::vec(testing::unit_ball_weights(k), 8))
    })) {
        check_eq13(&p, &ws)?;
    }
}

proptest! {
    #![proptest_config(testing::config(THEOREM2_CASES))]
    #[test]
    fn theorem2(((p, delta, relative), ws) in theorem2_case().prop_flat_map(|c| {
        let k = c.0.spec.k();
        (Just(c), proptest::collection::vec(testing::l1_ball_weights(k), 4))
    })) {
        check_theorem2(&p, delta, relative, &ws)?;
    }
}

proptest! {
    #![proptest_config(testing::config(CARATHEODORY_CASES))]
    #[test]
    fn caratheodory((points, weights, k) in caratheodory_case(), p in problem(-3.0..=-1.0)) {
        check_caratheodory(&points, &weights, k)?;
        check_output_mixture(&p)?;
    }
}

proptest! {
    #![proptest_config(testing::config(DEGRADATION_CASES))]
    #[test]
    fn degradation((p, w_star, residual) in degradation_case()) {
        check_degradation(&p, &w_star, &residual)?;
    }
}

#[test]
fn the_bounds_match_hand_computed_values() {
    // k = 4, gamma = 0.5, epsilon = 1: rho^2 = 4 / (4 + 0.25) and the diameter is 4.
    let rho = rho_theorem1(4, 0.5, 1.0);
    assert!((rho * rho - 4.0 / 4.25).abs() < 1e-15);
    assert!((eq17_bound(4, 0.5, 1.0, 2) - 4.0 * 4.0 / 4.25).abs() < 1e-12);
    // ln(4) / ln(sqrt(4.25 / 4)) = 45.7...: 46 calls.
    assert_eq!(eq14_calls(4, 0.5, 1.0), 46);
    assert_eq!(eq14_calls(4, 0.5, 5.0), 0, "epsilon above the diameter: no call needed");
    // With epsilon = 10^e diameters the count depends on e alone: theorem1's two ranges.
    for (k, gamma) in [(1, 0.0), (4, 0.5), (12, 0.95)] {
        let at = |e: f64| eq14_calls(k, gamma, 10f64.powf(e) * diameter(k, gamma));
        assert_eq!((at(-0.8), at(-1.25), at(-1.5)), (149, 1824, 6912), "k {k} gamma {gamma}");
        assert!(at(-1.25) < ITERATION_CAP && at(-1.5) > ITERATION_CAP);
    }
    assert!((eq16_factor(4, 0.5, 2.0) - 4.0 / 17f64.sqrt()).abs() < 1e-15);
    // P(Bin(3, 1/2) >= 2) = 1/2, P(Bin(20, 0.1) >= 0) = 1.
    assert!((binomial_tail(3, 0.5, 2) - 0.5).abs() < 1e-12);
    assert!((binomial_tail(20, 0.1, 0) - 1.0).abs() < 1e-12);
}
