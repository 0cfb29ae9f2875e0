//! The planners on small instances of the paper's gridworld.

use envs_gridworld::{Gridworld, GridworldConfig};
use mdp_core::{Evaluator, policy_reward};
use solvers::{Planner, PolicyIteration, ValueIteration};

#[test]
fn value_iteration_is_certified_on_small_gridworlds() {
    let config = GridworldConfig { size: 16, macrocell: 4, ..GridworldConfig::default() };
    for seed in 0..3 {
        let world = Gridworld::new(&config, seed).unwrap();
        let mdp = world.mdp();
        let reward = world.features().reward(world.true_weights()).unwrap();
        let scale = reward.max_abs() / (1.0 - mdp.gamma());
        let exact = PolicyIteration::default().plan(mdp, &reward, None).unwrap();
        let evaluator = Evaluator::new(mdp).unwrap();
        for tolerance in [1e-3, 1e-6] {
            let plan = ValueIteration { tolerance, ..ValueIteration::default() }.plan(mdp, &reward, None).unwrap();
            assert!(plan.suboptimality <= tolerance * scale, "seed {seed}: bound {}", plan.suboptimality);
            let v_pi = evaluator.factorize(&plan.policy).unwrap().values_for(&policy_reward(&reward, &plan.policy));
            for (s, ((v_star, v_pi), v)) in exact.values.iter().zip(&v_pi).zip(&plan.values).enumerate() {
                let loss = v_star - v_pi;
                assert!(
                    loss >= -1e-11 * scale && loss <= plan.suboptimality + 1e-11 * scale,
                    "seed {seed}, state {s}: {loss}"
                );
                assert!((v - v_star).abs() <= tolerance * scale, "seed {seed}, state {s}: value {v} against {v_star}");
            }
        }
        // Warm-started from the optimal values of another instance's reward.
        let other = Gridworld::new(&config, seed + 10).unwrap();
        let other_reward = world.features().reward(other.true_weights()).unwrap();
        let start = ValueIteration::default().plan(mdp, &other_reward, None).unwrap().values;
        let warm = ValueIteration::default().plan(mdp, &reward, Some(&start)).unwrap();
        let gap = exact.values.iter().zip(&warm.values).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
        assert!(gap <= 1e-6 * scale, "seed {seed}: warm start off by {gap}");
    }
}
