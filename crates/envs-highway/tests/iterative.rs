//! The multigrid evaluation of `mdp_core::IterativeEvaluator` on the highway MDP, the
//! hard case of the project for it: its dynamics are nearly deterministic and cyclic,
//! where the gridworld's diffuse. On the default road (86,515 states) the visitation of
//! planned policies must be certified by the multigrid itself (no fallback to the sparse
//! LU after 600 GMRES iterations) and agree with the LU within its certificate, and a
//! rough values solve (to `1e-2`, uncapped: the tolerance of value iteration's Newton
//! steps until they were loosened to 0.15, so stricter than theirs now) must also
//! converge without it. A W-cycle that over-corrected on every level fails this
//! test: a rough values solve ran into the fallback (docs/performance-log.md).

use envs_highway::{HighwayConfig, HighwayMdp};
use mdp_core::{Evaluator, IterativeEvaluator, policy_reward};
use solvers::{Planner, ValueIteration};

#[test]
fn planned_policies_are_evaluated_without_the_lu_fallback() {
    let world = HighwayMdp::new(&HighwayConfig::default()).unwrap();
    let (mdp, features) = (world.mdp(), world.features());
    let k = features.n_features();
    let vi = ValueIteration::default();
    let mut planner = vi.prepare(mdp).unwrap();
    let mut iterative = IterativeEvaluator::new(mdp);
    let exact = Evaluator::new(mdp).unwrap();
    let mut warm: Option<Vec<f64>> = None;
    // Three reward directions with mixed signs over the six features (collisions,
    // off-road, the lanes), as the IRL loop's `w` are.
    for j in 0..3 {
        let w: Vec<f64> = (0..k).map(|i| (((i * 7 + j * 3) % 5) as f64 - 2.0) / 3.0).collect();
        let reward = features.reward(&w).unwrap();
        let plan = planner.plan(&reward, None).unwrap();
        iterative.set_policy(&plan.policy).unwrap();

        let d = iterative.visitation(1e-10, warm.as_deref()).unwrap();
        assert!(!d.exact_fallback, "reward {j}: the visitation fell back to the LU after {} iterations", d.iterations);
        assert!(d.residual <= 1e-10, "reward {j}: residual {}", d.residual);
        let d_exact = exact.factorize(&plan.policy).unwrap().visitation();
        let error: f64 = d.solution.iter().zip(&d_exact).map(|(a, b)| (a - b).abs()).sum();
        assert!(error <= d.error_bound + 1e-9, "reward {j}: visitation off by {error}, certified {}", d.error_bound);

        // A rough solve like a Newton step of value iteration's (tighter), on the same policy.
        let r = policy_reward(&reward, &plan.policy);
        let v = iterative.values_for(&r, 1e-2, None).unwrap();
        assert!(!v.exact_fallback, "reward {j}: a rough values solve fell back after {} iterations", v.iterations);
        warm = Some(d.solution);
    }
}
