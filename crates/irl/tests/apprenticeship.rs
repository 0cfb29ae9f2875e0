//! The apprenticeship loop (Sec. 3, 3.1) on small gridworlds (Sec. 5.1) and random
//! MDPs, checked against independent oracles: exact mixture feature expectations
//! (`Mixture::feature_expectations`), the closest-point QP (duality with Eq. 10-12),
//! the guarantee of Eq. 6-9 and Eq. 13.

mod common;

use envs_gridworld::{Gridworld, GridworldConfig};
use irl::{
    Config, IrlError, Method, Outcome, Termination, apprenticeship, best_policy, closest_point, mu_expert_exact,
};
use mdp_core::{Features, Policy, TabularMdp, dot};
use rand::{RngExt, SeedableRng, rngs::StdRng};
use solvers::{Planner, PolicyIteration, ValueIteration};

/// Slack for round-off in recomputed distances (relative to the scale of `mu`).
const ROUND_OFF: f64 = 1e-9;
/// Slack for the SOCP's interior-point accuracy (relative to the scale of `mu`).
const SOCP_SLACK: f64 = 1e-6;

fn norm(x: &[f64]) -> f64 {
    dot(x, x).sqrt()
}

fn diff(a: &[f64], b: &[f64]) -> Vec<f64> {
    a.iter().zip(b).map(|(x, y)| x - y).collect()
}

/// A random MDP\R (see `common::random_mdp`) and true weights with `||w*||_1 = 1`,
/// drawn from the same stream after it.
fn random_mdp(seed: u64, n: usize, a: usize, k: usize, gamma: f64) -> (TabularMdp, Features, Vec<f64>) {
    let mut rng = StdRng::seed_from_u64(seed);
    let (mdp, features) = common::random_mdp(&mut rng, n, a, k, gamma);
    let w: Vec<f64> = (0..k).map(|_| rng.random::<f64>() * 2.0 - 1.0).collect();
    let l1: f64 = w.iter().map(|x| x.abs()).sum();
    (mdp, features, w.iter().map(|x| x / l1).collect())
}

fn gridworld(seed: u64) -> Gridworld {
    Gridworld::new(&GridworldConfig { size: 16, macrocell: 4, ..Default::default() }, seed).unwrap()
}

/// The expert of Sec. 5.1: optimal for the true weights; `mu_E` exact.
fn expert(mdp: &TabularMdp, features: &Features, w_true: &[f64]) -> (Policy, Vec<f64>) {
    let policy = PolicyIteration::default().plan(mdp, &features.reward(w_true).unwrap(), None).unwrap().policy;
    let mu = mu_expert_exact(mdp, features, &policy).unwrap();
    (policy, mu)
}

/// Everything a converged run promises, checked against independent oracles.
#[track_caller]
fn check_converged(mdp: &TabularMdp, features: &Features, w_true: &[f64], mu_e: &[f64], outcome: &Outcome, eps: f64) {
    let k = features.n_features();
    let scale = 1.0 / (1.0 - mdp.gamma());
    assert_eq!(outcome.termination, Termination::Converged, "t = {:?}", ts(outcome));
    assert!(outcome.converged());
    assert!(outcome.final_t() <= eps);

    // History aligned with policies: entry 0 is the random policy, w = 0, t = ||mu_E - mu^(0)||.
    let first = &outcome.iterations[0];
    assert!(first.w.iter().all(|&x| x.abs() < f64::MIN_POSITIVE));
    let t0 = norm(&diff(mu_e, &first.mu));
    let slack0 = match outcome.method {
        Method::Projection => ROUND_OFF,
        Method::MaxMargin => SOCP_SLACK,
    };
    assert!((first.t - t0).abs() <= slack0 * scale, "t0 {} vs {t0}", first.t);
    for it in &outcome.iterations {
        assert_eq!(it.mu.len(), k);
        let exact = mu_expert_exact(mdp, features, &it.policy).unwrap();
        assert!(norm(&diff(&exact, &it.mu)) <= ROUND_OFF * scale, "mu^(i) is mu(pi^(i))");
    }

    // t never increases (projection: Lemma 3 with clipping; max-margin: more constraints).
    for pair in outcome.iterations.windows(2) {
        assert!(pair[1].t <= pair[0].t + slack0 * scale, "t increased: {:?}", ts(outcome));
    }

    // The method's own point: weights over the policies reproduce the last t.
    let pw = &outcome.point_weights;
    assert_eq!(pw.len(), outcome.iterations.len());
    assert!(pw.iter().all(|&x| x >= 0.0) && (pw.iter().sum::<f64>() - 1.0).abs() < 1e-12);
    let own: Vec<f64> = (0..k).map(|c| outcome.iterations.iter().zip(pw).map(|(it, l)| l * it.mu[c]).sum()).collect();
    assert!((norm(&diff(mu_e, &own)) - outcome.final_t()).abs() <= slack0 * scale);

    if outcome.method == Method::MaxMargin {
        // Duality: the SOCP's t over mu^(0..=i) is the distance to their hull.
        let mus = outcome.mus();
        for (i, it) in outcome.iterations.iter().enumerate() {
            let d = closest_point(&mus[..=i], mu_e).unwrap().distance;
            assert!((it.t - d).abs() <= SOCP_SLACK * scale, "iteration {i}: t {} vs distance {d}", it.t);
        }
    } else {
        assert_eq!(outcome.clipped, 0, "Lemma 3: coefficients in [0, 1] with an exact planner");
    }

    // The output mixture (end of Sec. 3, footnote 6), recomputed independently.
    let learned = outcome.mixture().unwrap();
    assert!(learned.mixture.policies().len() <= k + 1);
    assert_eq!(learned.weights.iter().filter(|&&w| w > 0.0).count(), learned.mixture.policies().len());
    let mu_mix = learned.mixture.feature_expectations(mdp, features).unwrap();
    let distance = norm(&diff(mu_e, &mu_mix));
    assert!(distance <= eps + ROUND_OFF * scale, "mixture distance {distance}");
    assert!((distance - learned.distance).abs() <= ROUND_OFF * scale);
    assert!(learned.distance <= outcome.final_t() + SOCP_SLACK * scale, "the hull's closest point is no farther");

    // Eq. 6-9 for the true w* (||w*||_2 <= ||w*||_1 = 1), and Eq. 13 for best_policy.
    assert!(norm(w_true) <= 1.0 + 1e-12);
    let gap = (dot(w_true, &mu_mix) - dot(w_true, mu_e)).abs();
    assert!(gap <= eps + ROUND_OFF * scale, "|w* . (mu_mix - mu_E)| = {gap}");
    let best = best_policy(outcome, w_true).unwrap();
    let value = dot(w_true, &outcome.iterations[best].mu);
    assert!(value >= dot(w_true, mu_e) - eps - ROUND_OFF * scale);
    assert!(outcome.iterations.iter().all(|it| dot(w_true, &it.mu) <= value));
}

fn ts(outcome: &Outcome) -> Vec<f64> {
    outcome.iterations.iter().map(|it| it.t).collect()
}

#[test]
fn both_methods_converge_on_small_gridworlds() {
    // 16 x 16 with 4 x 4 macrocells, gamma = 0.99 (mu up to 100). With all 16
    // features, epsilon = 0.3 (3e-3 on the rescaled scale of Fig. 3); with only the
    // non-zero-reward features (footnote 8), epsilon = 1e-3. The projection method
    // is a Frank-Wolfe step with exact line search and can zig-zag for long when mu_E
    // is a vertex of the attainable set (Theorem 1 bounds it, not tightly), so the
    // instances are ones both methods finish in a few dozen iterations.
    let planner = PolicyIteration::default();
    for (seed, selected, epsilon) in [(2, false, 0.3), (3, false, 0.3), (2, true, 1e-3), (4, true, 1e-3)] {
        let world = gridworld(seed);
        let columns: Vec<usize> =
            if selected { world.nonzero_features() } else { (0..world.features().n_features()).collect() };
        let features = world.features().select(&columns).unwrap();
        let w_true: Vec<f64> = columns.iter().map(|&c| world.true_weights()[c]).collect();
        let mdp = world.mdp();
        let (_, mu_e) = expert(mdp, &features, &w_true);
        for method in [Method::Projection, Method::MaxMargin] {
            let config = Config { method, epsilon, max_iterations: 60, seed };
            let outcome = apprenticeship(mdp, &features, &mu_e, &planner, &config).unwrap();
            eprintln!("gridworld {seed} (k = {}) {method:?}: {} iterations", columns.len(), outcome.iterations.len());
            check_converged(mdp, &features, &w_true, &mu_e, &outcome, config.epsilon);
        }
    }
}

#[test]
fn both_methods_converge_on_a_gridworld_with_value_iteration() {
    // The planner of the paper's experiments (footnote 8: "an exact MDP solver using
    // value iteration"), which in floating point stops at a tolerance: its policies are
    // optimal to 1e-6 of max|V|, so mu^(i) need not be a vertex and Lemma 3's
    // coefficient may leave [0, 1] (then it is clipped).
    let world = gridworld(3);
    let (mdp, features) = (world.mdp(), world.features());
    let (_, mu_e) = expert(mdp, features, world.true_weights());
    let planner = ValueIteration::default();
    for method in [Method::Projection, Method::MaxMargin] {
        let config = Config { method, epsilon: 0.3, max_iterations: 60, seed: 3 };
        let outcome = apprenticeship(mdp, features, &mu_e, &planner, &config).unwrap();
        eprintln!("gridworld 3 (value iteration) {method:?}: {} iterations", outcome.iterations.len());
        assert!(outcome.converged(), "{method:?}: {:?}", ts(&outcome));
        let learned = outcome.mixture().unwrap();
        let mu_mix = learned.mixture.feature_expectations(mdp, features).unwrap();
        assert!(norm(&diff(&mu_e, &mu_mix)) <= config.epsilon + ROUND_OFF * 100.0);
        let gap = (dot(world.true_weights(), &mu_mix) - dot(world.true_weights(), &mu_e)).abs();
        assert!(gap <= config.epsilon + ROUND_OFF * 100.0, "Eq. 6-9: {gap}");
    }
}

#[test]
fn both_methods_converge_on_random_mdps() {
    let planner = PolicyIteration::default();
    for seed in 0..6 {
        let (n, a, k) = (10 + 4 * seed as usize, 2 + seed as usize % 3, 3 + seed as usize % 3);
        let (mdp, features, w_true) = random_mdp(seed, n, a, k, 0.9);
        let (_, mu_e) = expert(&mdp, &features, &w_true);
        for method in [Method::Projection, Method::MaxMargin] {
            let config = Config { method, epsilon: 1e-3, max_iterations: 200, seed };
            let outcome = apprenticeship(&mdp, &features, &mu_e, &planner, &config).unwrap();
            eprintln!("random mdp {seed} ({n} x {a}, k = {k}) {method:?}: {} iterations", outcome.iterations.len());
            check_converged(&mdp, &features, &w_true, &mu_e, &outcome, config.epsilon);
        }
    }
}

#[test]
fn unattainable_expert_stops_with_no_improvement() {
    // mu_E = mu* + 2 w*: outside the attainable set, whose closest point is mu*
    // (every mu has w* . mu <= w* . mu*). The projection coefficient towards mu* then
    // exceeds 1 (Lemma 3 assumes mu_E attainable) and is clipped; after that the
    // planner returns pi* again and nothing improves.
    let (mdp, features, w_true) = random_mdp(42, 20, 3, 4, 0.9);
    let (_, mu_star) = expert(&mdp, &features, &w_true);
    let mu_e: Vec<f64> = mu_star.iter().zip(&w_true).map(|(m, w)| m + 2.0 * w).collect();
    let expected = 2.0 * norm(&w_true);
    let planner = PolicyIteration::default();
    for method in [Method::Projection, Method::MaxMargin] {
        let config = Config { method, epsilon: 1e-3, max_iterations: 100, seed: 5 };
        let outcome = apprenticeship(&mdp, &features, &mu_e, &planner, &config).unwrap();
        assert_eq!(outcome.termination, Termination::NoImprovement, "{method:?}: {:?}", ts(&outcome));
        assert!(!outcome.converged());
        assert!((outcome.final_t() - expected).abs() < 1e-6, "{method:?}: t {} vs {expected}", outcome.final_t());
        if method == Method::Projection {
            assert!(outcome.clipped >= 1);
        }
        let learned = outcome.mixture().unwrap();
        assert!((learned.distance - expected).abs() < 1e-6);
        assert!(norm(&diff(&learned.point, &mu_star)) < 1e-5);
    }
}

#[test]
fn iteration_limits_seeds_and_epsilon_zero() {
    let (mdp, features, w_true) = random_mdp(7, 15, 3, 3, 0.9);
    let (_, mu_e) = expert(&mdp, &features, &w_true);
    let planner = PolicyIteration::default();
    for method in [Method::Projection, Method::MaxMargin] {
        // No planner call: only the random pi^(0).
        let config = Config { method, epsilon: 1e-3, max_iterations: 0, seed: 9 };
        let outcome = apprenticeship(&mdp, &features, &mu_e, &planner, &config).unwrap();
        assert_eq!(outcome.iterations.len(), 1);
        assert_eq!(outcome.termination, Termination::MaxIterations);
        // epsilon = 0: runs until the limit (or until nothing improves).
        let config = Config { method, epsilon: 0.0, max_iterations: 3, seed: 9 };
        let outcome = apprenticeship(&mdp, &features, &mu_e, &planner, &config).unwrap();
        assert!(outcome.iterations.len() <= 4);
        assert!(outcome.converged() == (outcome.final_t() <= 0.0));
    }
    // The seed fixes pi^(0), and the whole run with an exact planner.
    let run = |seed| {
        let config = Config { seed, ..Config::default() };
        apprenticeship(&mdp, &features, &mu_e, &planner, &config).unwrap()
    };
    let (a, b, c) = (run(1), run(1), run(2));
    // Every t, w, mu and policy, and the mixture built from them.
    assert_eq!(a, b);
    assert_eq!(a.mixture().unwrap(), b.mixture().unwrap());
    assert_ne!(a.iterations[0].policy, c.iterations[0].policy);
    assert!(a.iterations[0].policy.as_deterministic().is_some());
}

#[test]
fn bad_inputs_are_errors() {
    let (mdp, features, w_true) = random_mdp(3, 8, 2, 3, 0.9);
    let (_, mu_e) = expert(&mdp, &features, &w_true);
    let planner = PolicyIteration::default();
    for method in [Method::Projection, Method::MaxMargin] {
        let config = Config { method, ..Config::default() };
        let err = apprenticeship(&mdp, &features, &[f64::NAN, 0.0, 0.0], &planner, &config).unwrap_err();
        assert!(matches!(err, IrlError::NonFinite { index: 0, .. }), "{err:?}");
        let err = apprenticeship(&mdp, &features, &mu_e[..2], &planner, &config).unwrap_err();
        assert!(matches!(err, IrlError::Length { got: 2, expected: 3, .. }), "{err:?}");
        // Finite but so large that the distances overflow (t was reported as inf).
        let err = apprenticeship(&mdp, &features, &[1e300, -1e300, 0.0], &planner, &config).unwrap_err();
        assert!(matches!(err, IrlError::TooLarge { index: 0, limit: 1e150, .. }), "{err:?}");
        for epsilon in [-1.0, f64::NAN, f64::INFINITY] {
            let err =
                apprenticeship(&mdp, &features, &mu_e, &planner, &Config { epsilon, ..config.clone() }).unwrap_err();
            assert!(matches!(err, IrlError::Config { name: "epsilon", .. }), "{err:?}");
        }
        let other = Features::state(9, 3, vec![0.5; 27]).unwrap();
        let err = apprenticeship(&mdp, &other, &mu_e, &planner, &config).unwrap_err();
        assert!(matches!(err, IrlError::Length { .. }), "{err:?}");
    }
    assert!(Config::default().validate().is_ok());
    let err = Config { epsilon: -1.0, ..Config::default() }.validate().unwrap_err();
    assert_eq!(err.to_string(), "epsilon = -1 is invalid: expected a finite non-negative distance");
    let outcome = apprenticeship(&mdp, &features, &mu_e, &planner, &Config::default()).unwrap();
    assert!(matches!(best_policy(&outcome, &[1.0]), Err(IrlError::Length { .. })));
    assert!(matches!(best_policy(&outcome, &[f64::NAN, 0.0, 0.0]), Err(IrlError::NonFinite { .. })));
    // An outcome with no iteration (its fields are public) has no best policy.
    let empty = irl::Outcome { iterations: Vec::new(), ..outcome };
    assert!(matches!(best_policy(&empty, &[1.0, 0.0, 0.0]), Err(IrlError::Empty(_))));
}
