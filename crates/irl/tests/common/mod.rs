//! Helpers shared by the integration tests of `irl`.

use mdp_core::{Features, TabularMdp, Transition};
use rand::{RngExt, rngs::StdRng};

/// A random MDP\R drawn from `rng`: `n` states, `a` actions, 3 successors per
/// (state, action), `k` random features in [0, 1], uniform start. The caller may keep
/// drawing from `rng` (for true weights, say).
pub fn random_mdp(rng: &mut StdRng, n: usize, a: usize, k: usize, gamma: f64) -> (TabularMdp, Features) {
    let mut transitions = Vec::new();
    for state in 0..n {
        for action in 0..a {
            let p: Vec<f64> = (0..3).map(|_| rng.random::<f64>() + 0.05).collect();
            let total: f64 = p.iter().sum();
            for p in p {
                let next_state = rng.random_range(0..n);
                transitions.push(Transition { state, action, next_state, probability: p / total });
            }
        }
    }
    let mdp = TabularMdp::new(n, a, gamma, vec![1.0 / n as f64; n], transitions).unwrap();
    let features = Features::state(n, k, (0..n * k).map(|_| rng.random::<f64>()).collect()).unwrap();
    (mdp, features)
}
