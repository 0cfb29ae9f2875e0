//! Property-based checks of the planners over random MDPs (issue #6;
//! docs/verification.md).
//!
//! - `planners`: value iteration and policy iteration agree with each other and with
//!   an independent dense value iteration (`mdp_core::testing::oracle_optimal_values`),
//!   every certified bound of the crate documentation holds against the exact values
//!   of the returned policies, and the Bellman residual of the returned values is
//!   within the stated tolerance. Cold and warm starts, state and state-action rewards.
//!
//! Case counts: `PROPTEST_CASES` (default below); seed: `PROPTEST_RNG_SEED`.

use mdp_core::Reward;
use mdp_core::testing::{self, MdpSpec, oracle_optimal_values, oracle_values};
use proptest::prelude::*;
use solvers::{Plan, Planner, PolicyIteration, SWITCH_THRESHOLD, ValueIteration, bellman_backup};

/// Cases under `cargo test`.
const PLANNERS_CASES: u32 = 256;
/// Relative slack for rounding on top of the certified bounds (values are sums of up
/// to `1 / (1 - gamma)` terms, each exact to about `1e-16`), and the oracle's own
/// accuracy (`ORACLE_VI_TOLERANCE = 1e-12`), relative to `max |R| / (1 - gamma)`.
const ROUNDING: f64 = 1e-10;

fn max_abs_diff(x: &[f64], y: &[f64]) -> f64 {
    x.iter().zip(y).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max)
}

fn planner_case() -> impl Strategy<Value = (MdpSpec, Reward, f64, Option<Vec<f64>>)> {
    testing::mdp().prop_flat_map(|spec| {
        let (n, m) = (spec.n_states, spec.n_actions);
        // Tolerance 10^-e, e in 2..=10; warm start up to 5x the value scale either way.
        let warm = proptest::option::of(proptest::collection::vec(-5.0..=5.0f64, n));
        (Just(spec), testing::reward(n, m), (2..=10i32).prop_map(|e| 10f64.powi(-e)), warm)
    })
}

/// The certificate of a plan against the exact values of its policy and `V*`:
/// `0 <= V* - V^pi <= suboptimality` state by state (up to rounding).
fn check_certificate(
    spec: &MdpSpec,
    reward: &Reward,
    plan: &Plan,
    v_star: &[f64],
    what: &str,
) -> Result<(), TestCaseError> {
    let slack = ROUNDING * reward.max_abs() / (1.0 - spec.gamma);
    let v_pi = oracle_values(spec, reward, &plan.policy);
    for (s, (x, y)) in v_star.iter().zip(&v_pi).enumerate() {
        let loss = x - y;
        prop_assert!(loss >= -slack, "{}: state {}: V^pi exceeds V* by {}", what, s, -loss);
        prop_assert!(
            loss <= plan.suboptimality + slack,
            "{}: state {}: loss {} above the bound {}",
            what,
            s,
            loss,
            plan.suboptimality
        );
    }
    Ok(())
}

fn check_planners(spec: &MdpSpec, reward: &Reward, tolerance: f64, warm: Option<&[f64]>) -> Result<(), TestCaseError> {
    let mdp = spec.mdp();
    let gamma = spec.gamma;
    let max_r = reward.max_abs();
    let scale = max_r / (1.0 - gamma);
    let slack = ROUNDING * scale;
    let warm: Option<Vec<f64>> = warm.map(|w| w.iter().map(|x| x * scale).collect());
    let v_star = oracle_optimal_values(spec, reward);

    // Policy iteration: values are V^pi, pi optimal up to the switching threshold.
    let exact = PolicyIteration::default().plan(&mdp, reward, warm.as_deref()).unwrap();
    let pi_bound = SWITCH_THRESHOLD * max_r / (1.0 - gamma).powi(2) + slack;
    prop_assert!(exact.suboptimality <= pi_bound, "policy iteration bound {} above {}", exact.suboptimality, pi_bound);
    prop_assert!(max_abs_diff(&exact.values, &v_star) <= pi_bound + slack, "policy iteration values off V*");
    prop_assert!(
        max_abs_diff(&exact.values, &oracle_values(spec, reward, &exact.policy)) <= slack,
        "values are not V^pi"
    );
    check_certificate(spec, reward, &exact, &v_star, "policy iteration")?;
    // Its Bellman residual: exact values of an optimal policy are a fixed point of T.
    let residual = bellman_backup(&mdp, reward, &exact.values).unwrap().residual();
    prop_assert!(residual <= (1.0 - gamma) * pi_bound + slack, "policy iteration residual {}", residual);

    // Value iteration: values and policy within tolerance * max|R| / (1 - gamma).
    let vi = ValueIteration { tolerance, ..ValueIteration::default() };
    let plan = vi.plan(&mdp, reward, warm.as_deref()).unwrap();
    let target = tolerance * scale;
    prop_assert!(plan.suboptimality <= target, "value iteration bound {} above target {}", plan.suboptimality, target);
    let error = max_abs_diff(&plan.values, &v_star);
    prop_assert!(error <= target + slack, "value iteration values off V* by {}, target {}", error, target);
    check_certificate(spec, reward, &plan, &v_star, "value iteration")?;
    // The residual of the returned (shifted) values is at most half the span of the
    // last check's residual, which the stopping rule keeps below
    // tolerance * max|R| / max(gamma, 1/2) <= 2 tolerance * max|R|.
    let residual = bellman_backup(&mdp, reward, &plan.values).unwrap().residual();
    prop_assert!(
        residual <= tolerance * max_r + slack,
        "value iteration residual {} above {}",
        residual,
        tolerance * max_r
    );

    // The two planners agree: values within the sum of their bounds, and each policy's
    // exact values within its bound of V* (checked above), so of each other.
    let gap = max_abs_diff(&plan.values, &exact.values);
    prop_assert!(gap <= target + pi_bound + 2.0 * slack, "planners disagree by {}", gap);
    let v_vi = oracle_values(spec, reward, &plan.policy);
    let v_pi = oracle_values(spec, reward, &exact.policy);
    let gap = max_abs_diff(&v_vi, &v_pi);
    prop_assert!(gap <= plan.suboptimality + exact.suboptimality + 2.0 * slack, "policies' values differ by {}", gap);
    Ok(())
}

proptest! {
    #![proptest_config(testing::config(PLANNERS_CASES))]

    #[test]
    fn planners((spec, reward, tolerance, warm) in planner_case()) {
        check_planners(&spec, &reward, tolerance, warm.as_deref())?;
    }
}
