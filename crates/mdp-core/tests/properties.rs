//! Property-based checks of mdp-core over random MDPs (issue #6; docs/verification.md).
//!
//! - `mixture`: the mixture policy of Sec. 2. Its exact feature expectations are the
//!   `lambda`-weighted sum of its components' (linearity of expectation), and a Monte
//!   Carlo estimate from `Mixture::sample_trajectory` (the coin flipped once per
//!   trajectory) agrees within a Hoeffding interval.
//!
//! Case counts: `PROPTEST_CASES` (default below); seed: `PROPTEST_RNG_SEED`.

use mdp_core::testing::{self, MdpSpec, oracle_feature_expectations};
use mdp_core::{Mixture, Policy, empirical_feature_expectations, feature_expectations};
use proptest::prelude::*;
use rand::SeedableRng;
use rand::rngs::StdRng;

/// Cases under `cargo test`.
const MIXTURE_CASES: u32 = 64;
/// Trajectories per Monte Carlo estimate.
const TRAJECTORIES: usize = 2000;
/// False-alarm probability of each of a case's two Hoeffding checks (each a union over
/// features, or over components): at most `2e-9` per case, so at most `8e-6` over the
/// 4000 cases of `cargo xtask prop`.
const ALPHA: f64 = 1e-9;
/// Round-off allowed between two exact computations of `mu`, relative to `1 / (1 - gamma)`.
const ROUND_OFF: f64 = 1e-10;

fn mixture_case() -> impl Strategy<Value = (MdpSpec, Vec<Policy>, Vec<f64>, u64)> {
    testing::mdp().prop_flat_map(|spec| {
        let (n, m) = (spec.n_states, spec.n_actions);
        (1..=4usize).prop_flat_map(move |c| {
            (
                Just(spec.clone()),
                proptest::collection::vec(testing::policy(n, m), c),
                testing::simplex_weights(c),
                any::<u64>(),
            )
        })
    })
}

/// Hoeffding's two-sided radius for the mean of `m` samples in `[0, 1]`, with
/// confidence `1 - alpha` jointly over `count` means (union bound).
fn hoeffding(m: usize, count: usize, alpha: f64) -> f64 {
    ((2.0 * count as f64 / alpha).ln() / (2.0 * m as f64)).sqrt()
}

fn check_mixture(spec: &MdpSpec, policies: &[Policy], lambda: &[f64], seed: u64) -> Result<(), TestCaseError> {
    let (mdp, phi) = (spec.mdp(), spec.features());
    let (k, gamma, scale) = (spec.k(), spec.gamma, spec.horizon_scale());
    let mixture = Mixture::new(policies.to_vec(), lambda.to_vec()).unwrap();

    // Exact: mu(mixture) = sum_i lambda_i mu(pi_i), against the dense oracle.
    let mut expected = vec![0.0; k];
    for (policy, &l) in policies.iter().zip(lambda) {
        let mu_i = oracle_feature_expectations(spec, policy);
        let sparse = feature_expectations(&mdp, &phi, policy).unwrap();
        for (a, b) in sparse.iter().zip(&mu_i) {
            prop_assert!((a - b).abs() <= ROUND_OFF * scale, "component mu {sparse:?} vs oracle {mu_i:?}");
        }
        expected.iter_mut().zip(&mu_i).for_each(|(e, m)| *e += l * m);
    }
    let exact = mixture.feature_expectations(&mdp, &phi).unwrap();
    for (a, b) in exact.iter().zip(&expected) {
        prop_assert!((a - b).abs() <= ROUND_OFF * scale, "mixture mu {exact:?} vs sum lambda_i mu_i {expected:?}");
    }

    // Monte Carlo. Each trajectory's (1 - gamma) sum_t gamma^t phi(s_t) lies in [0, 1],
    // so Hoeffding bounds each component of the estimate around the H-step truncated
    // mu, which differs from mu by at most gamma^H / (1 - gamma) (footnote 4); H makes
    // that a hundredth of the Hoeffding radius.
    let tau = hoeffding(TRAJECTORIES, k, ALPHA);
    let horizon = ((0.01 * tau).ln() / gamma.ln()).ceil() as usize;
    let mut rng = StdRng::seed_from_u64(seed);
    let mut counts = vec![0usize; policies.len()];
    let mut trajectories = Vec::with_capacity(TRAJECTORIES);
    for _ in 0..TRAJECTORIES {
        let (i, trajectory) = mixture.sample_trajectory(&mdp, horizon, &mut rng);
        prop_assert!(i < policies.len());
        prop_assert_eq!(trajectory.states.len(), horizon);
        counts[i] += 1;
        // The coin is flipped once: every action of the trajectory is one its component
        // can take.
        let actions = trajectory.actions.as_ref().unwrap();
        for (t, (&s, &a)) in trajectory.states.iter().zip(actions).enumerate() {
            prop_assert!(
                policies[i].probability(s, a) > 0.0,
                "step {t}: action {a} in state {s} is impossible for component {i}, the one drawn for the trajectory"
            );
        }
        trajectories.push(trajectory);
    }
    let estimate = empirical_feature_expectations(&phi, gamma, &trajectories).unwrap();
    let radius = (tau + gamma.powi(horizon as i32)) / (1.0 - gamma);
    for (c, (e, x)) in estimate.iter().zip(&exact).enumerate() {
        prop_assert!((e - x).abs() <= radius, "feature {c}: estimate {e}, exact {x}, Hoeffding radius {radius}");
    }
    // The coin's bias: each component's frequency within Hoeffding of lambda_i, and a
    // component of weight zero is never drawn.
    let radius = hoeffding(TRAJECTORIES, policies.len(), ALPHA);
    for (i, (&n, &l)) in counts.iter().zip(lambda).enumerate() {
        let freq = n as f64 / TRAJECTORIES as f64;
        prop_assert!((freq - l).abs() <= radius, "component {i}: frequency {freq}, lambda {l}, radius {radius}");
        if l == 0.0 {
            prop_assert_eq!(n, 0, "component {} has weight 0 but was drawn", i);
        }
    }
    Ok(())
}

proptest! {
    #![proptest_config(testing::config(MIXTURE_CASES))]

    #[test]
    fn mixture((spec, policies, lambda, seed) in mixture_case()) {
        check_mixture(&spec, &policies, &lambda, seed)?;
    }
}
