//! Exact feature expectations (Eq. 4) against closed forms and against the Monte Carlo
//! estimate of Eq. 5 within a Hoeffding interval.

use mdp_core::{
    Features, Mixture, Policy, Reward, TabularMdp, Transition, discounted_visitation, empirical_feature_expectations,
    epsilon_horizon, feature_expectations, policy_values, sample_trajectories,
};
use rand::rngs::StdRng;
use rand::{RngExt, SeedableRng};

/// A random MDP: every (s, a) row has 1 to 3 successors with random probabilities.
fn random_mdp(seed: u64, n: usize, m: usize, gamma: f64) -> TabularMdp {
    let mut rng = StdRng::seed_from_u64(seed);
    let mut transitions = Vec::new();
    for state in 0..n {
        for action in 0..m {
            let count = rng.random_range(1..=3usize);
            let raw: Vec<f64> = (0..count).map(|_| rng.random::<f64>() + 0.1).collect();
            let total: f64 = raw.iter().sum();
            for p in raw {
                transitions.push(Transition {
                    state,
                    action,
                    next_state: rng.random_range(0..n),
                    probability: p / total,
                });
            }
        }
    }
    let mut initial: Vec<f64> = (0..n).map(|_| rng.random::<f64>()).collect();
    let total: f64 = initial.iter().sum();
    initial.iter_mut().for_each(|x| *x /= total);
    TabularMdp::new(n, m, gamma, initial, transitions).unwrap()
}

fn random_features(seed: u64, n: usize, k: usize) -> Features {
    let mut rng = StdRng::seed_from_u64(seed);
    Features::state(n, k, (0..n * k).map(|_| rng.random::<f64>()).collect()).unwrap()
}

#[test]
fn visitation_sums_to_the_effective_horizon() {
    for (seed, gamma) in [(1, 0.5), (2, 0.9), (3, 0.99)] {
        let mdp = random_mdp(seed, 30, 3, gamma);
        let d = discounted_visitation(&mdp, &Policy::uniform(30, 3).unwrap()).unwrap();
        let total: f64 = d.iter().sum();
        assert!((total - 1.0 / (1.0 - gamma)).abs() < 1e-10 / (1.0 - gamma), "sum {total}");
        assert!(d.iter().all(|&x| x >= -1e-12));
    }
}

#[test]
fn a_two_state_chain_matches_its_closed_form() {
    // State 0 moves to 1 with probability p, stays otherwise; state 1 is absorbing.
    // d(0) = sum_t gamma^t (1-p)^t = 1 / (1 - gamma (1 - p)); d(1) = 1/(1-gamma) - d(0).
    let (gamma, p) = (0.9, 0.3);
    let t = |state, next_state, probability| Transition { state, action: 0, next_state, probability };
    let mdp = TabularMdp::new(2, 1, gamma, vec![1.0, 0.0], [t(0, 1, p), t(0, 0, 1.0 - p), t(1, 1, 1.0)]).unwrap();
    let policy = Policy::deterministic(vec![0, 0], 1).unwrap();
    let d = discounted_visitation(&mdp, &policy).unwrap();
    let d0 = 1.0 / (1.0 - gamma * (1.0 - p));
    assert!((d[0] - d0).abs() < 1e-12);
    assert!((d[1] - (1.0 / (1.0 - gamma) - d0)).abs() < 1e-12);
    // Values of R = (1, 0): V(0) = d(0) from state 0, V(1) = 0.
    let v = policy_values(&mdp, &Reward::State(vec![1.0, 0.0]), &policy).unwrap();
    assert!((v[0] - d0).abs() < 1e-12 && v[1].abs() < 1e-12);
}

/// `|mean - expectation| <= (b - a) sqrt(ln(2 / delta) / (2 m))` with probability at
/// least `1 - delta` for `m` independent values in `[a, b]` (Hoeffding).
fn hoeffding(range: f64, m: usize, delta: f64) -> f64 {
    range * ((2.0 / delta).ln() / (2.0 * m as f64)).sqrt()
}

#[test]
fn exact_feature_expectations_match_monte_carlo() {
    let gamma = 0.9;
    let (n, m, k) = (20, 3, 4);
    let mdp = random_mdp(11, n, m, gamma);
    let features = random_features(12, n, k);
    let mut rng = StdRng::seed_from_u64(13);
    let probabilities: Vec<f64> = (0..n)
        .flat_map(|_| {
            let raw: Vec<f64> = (0..m).map(|_| rng.random::<f64>()).collect();
            let total: f64 = raw.iter().sum();
            raw.into_iter().map(move |x| x / total)
        })
        .collect();
    let policy = Policy::stochastic(probabilities, m).unwrap();
    let exact = feature_expectations(&mdp, &features, &policy).unwrap();
    // Truncating at footnote 4's horizon for epsilon = 1e-3 biases each component by
    // at most 1e-3; each trajectory's sum lies in [0, 1/(1-gamma)].
    let horizon = epsilon_horizon(gamma, 1e-3).unwrap();
    let trials = 4000;
    let trajectories = sample_trajectories(&mdp, &policy, trials, horizon, &mut rng);
    let estimate = empirical_feature_expectations(&features, gamma, &trajectories).unwrap();
    // delta = 1e-6 per component (union bound over k: 4e-6 false-alarm rate in all).
    let bound = hoeffding(1.0 / (1.0 - gamma), trials, 1e-6) + 1e-3;
    for (e, x) in estimate.iter().zip(&exact) {
        assert!((e - x).abs() <= bound, "estimate {e} vs exact {x}, bound {bound}");
    }
}

#[test]
fn a_mixture_flips_its_coin_once_per_trajectory() {
    // Two deterministic policies on a chain where the choice is visible: state 0 goes
    // to 1 (action 0) or to 2 (action 1); 1 and 2 are absorbing. phi = indicator of 1.
    let t = |state, action, next_state| Transition { state, action, next_state, probability: 1.0 };
    let mdp = TabularMdp::new(
        3,
        2,
        0.9,
        vec![1.0, 0.0, 0.0],
        [t(0, 0, 1), t(0, 1, 2), t(1, 0, 1), t(1, 1, 1), t(2, 0, 2), t(2, 1, 2)],
    )
    .unwrap();
    let features = Features::from_rows(&[vec![0.0], vec![1.0], vec![0.0]]).unwrap();
    let left = Policy::deterministic(vec![0, 0, 0], 2).unwrap();
    let right = Policy::deterministic(vec![1, 0, 0], 2).unwrap();
    let mixture = Mixture::new(vec![left.clone(), right.clone()], vec![0.3, 0.7]).unwrap();
    let exact = mixture.feature_expectations(&mdp, &features).unwrap();
    let a = feature_expectations(&mdp, &features, &left).unwrap();
    let b = feature_expectations(&mdp, &features, &right).unwrap();
    assert!((exact[0] - (0.3 * a[0] + 0.7 * b[0])).abs() < 1e-12);
    let mut rng = StdRng::seed_from_u64(5);
    let trials = 20_000;
    let trajectories: Vec<_> = (0..trials).map(|_| mixture.sample_trajectory(&mdp, 200, &mut rng)).collect();
    // Each trajectory follows one component throughout: all its states after 0 agree.
    for (component, trajectory) in &trajectories {
        let expected = if *component == 0 { 1 } else { 2 };
        assert!(trajectory.states[1..].iter().all(|&s| s == expected));
    }
    let sample: Vec<_> = trajectories.into_iter().map(|(_, t)| t).collect();
    let estimate = empirical_feature_expectations(&features, 0.9, &sample).unwrap();
    let bound = hoeffding(10.0, trials, 1e-6) + 0.9f64.powi(200) * 10.0;
    assert!((estimate[0] - exact[0]).abs() <= bound, "{} vs {}", estimate[0], exact[0]);
}

#[test]
fn state_action_features_weight_the_policy() {
    // One state, two actions; phi(s, a) = e_a. mu = (pi(0), pi(1)) / (1 - gamma).
    let t = |action| Transition { state: 0, action, next_state: 0, probability: 1.0 };
    let mdp = TabularMdp::new(1, 2, 0.5, vec![1.0], [t(0), t(1)]).unwrap();
    let features = Features::state_action(1, 2, 2, vec![1.0, 0.0, 0.0, 1.0]).unwrap();
    let policy = Policy::stochastic(vec![0.25, 0.75], 2).unwrap();
    let mu = feature_expectations(&mdp, &features, &policy).unwrap();
    assert!((mu[0] - 0.5).abs() < 1e-12 && (mu[1] - 1.5).abs() < 1e-12, "{mu:?}");
}

/// A zero horizon is refused at once: the empty trajectory it would give is one that
/// `Trajectory::validate` and Eq. 5's estimate refuse.
#[test]
#[should_panic(expected = "the horizon must be at least 1 step")]
fn a_zero_horizon_is_refused() {
    let mdp = random_mdp(1, 3, 2, 0.9);
    let policy = Policy::deterministic(vec![0; 3], 2).unwrap();
    mdp_core::sample_trajectory(&mdp, &policy, 0, &mut StdRng::seed_from_u64(0));
}
