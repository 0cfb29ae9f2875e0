//! The planners of large MDPs (at least `ACCELERATION_MIN_STATES` states), where both
//! use the multigrid: policy iteration against the sparse LU and Bellman's optimality
//! equation, value iteration against policy iteration.

use envs_gridworld::{Gridworld, GridworldConfig};
use mdp_core::{Evaluator, policy_reward};
use solvers::{ACCELERATION_MIN_STATES, Planner, PolicyIteration, ValueIteration, q_values};

#[test]
fn iterative_policy_iteration_matches_the_lu() {
    // Policy iteration evaluates iteratively here; the oracle is the sparse LU's values
    // of the returned policy, and their Bellman optimality residual.
    let config = GridworldConfig { size: 64, macrocell: 8, ..GridworldConfig::default() };
    let world = Gridworld::new(&config, 5).unwrap();
    let other = Gridworld::new(&config, 6).unwrap();
    let mdp = world.mdp();
    assert!(mdp.n_states() >= ACCELERATION_MIN_STATES);
    let mixed: Vec<f64> = world.true_weights().iter().zip(other.true_weights()).map(|(a, b)| a - b).collect();
    let evaluator = Evaluator::new(mdp).unwrap();
    for w in [world.true_weights().to_vec(), mixed] {
        let reward = world.features().reward(&w).unwrap();
        let scale = reward.max_abs() / (1.0 - mdp.gamma());
        let plan = PolicyIteration::default().plan(mdp, &reward, None).unwrap();
        let v_lu = evaluator.factorize(&plan.policy).unwrap().values_for(&policy_reward(&reward, &plan.policy));
        let gap = plan.values.iter().zip(&v_lu).fold(0.0f64, |m, (a, b)| m.max((a - b).abs()));
        assert!(gap <= 1e-12 * scale, "values off the LU's by {gap}");
        let q = q_values(mdp, &reward, &v_lu).unwrap();
        let residual = q
            .chunks_exact(mdp.n_actions())
            .zip(&v_lu)
            .fold(0.0f64, |m, (row, v)| m.max((row.iter().fold(f64::NEG_INFINITY, |a, &b| a.max(b)) - v).abs()));
        assert!(residual <= 1e-11 * scale, "Bellman residual {residual}");
        // The Bellman residual of the returned values is at most the switch threshold
        // (1e-12 max|R| / (1 - gamma)) plus (1 + gamma) times their certified error
        // (1e-13 max|R| / (1 - gamma)); the bound is the residual over 1 - gamma.
        assert!(plan.suboptimality <= 1.2e-12 * scale / (1.0 - mdp.gamma()), "bound {}", plan.suboptimality);
        // optimal_plan warm-starts policy iteration, its first evaluation included, from
        // value iteration's values: its values are as close to the LU's of its policy,
        // and that policy is as good (the policies may differ where actions tie).
        let warm = solvers::optimal_plan(mdp, &reward).unwrap();
        let v_warm = evaluator.factorize(&warm.policy).unwrap().values_for(&policy_reward(&reward, &warm.policy));
        let gap = warm.values.iter().zip(&v_warm).fold(0.0f64, |m, (a, b)| m.max((a - b).abs()));
        assert!(gap <= 1e-12 * scale, "optimal_plan's values off the LU's by {gap}");
        assert!(warm.suboptimality <= 1.2e-12 * scale / (1.0 - mdp.gamma()), "bound {}", warm.suboptimality);
        let loss = v_lu.iter().zip(&v_warm).fold(0.0f64, |m, (a, b)| m.max((a - b).abs()));
        assert!(loss <= 2.4e-12 * scale / (1.0 - mdp.gamma()), "the two optimal policies differ in value by {loss}");
    }
}

#[test]
fn accelerated_value_iteration_is_certified() {
    let config = GridworldConfig { size: 64, macrocell: 8, ..GridworldConfig::default() };
    for seed in 0..2 {
        let world = Gridworld::new(&config, seed).unwrap();
        let mdp = world.mdp();
        assert!(mdp.n_states() >= ACCELERATION_MIN_STATES);
        let other = Gridworld::new(&config, seed + 10).unwrap();
        // The true reward, and a mixed-sign one like those of the IRL loop.
        let mixed: Vec<f64> = world.true_weights().iter().zip(other.true_weights()).map(|(a, b)| a - b).collect();
        for w in [world.true_weights().to_vec(), mixed] {
            let reward = world.features().reward(&w).unwrap();
            let scale = reward.max_abs() / (1.0 - mdp.gamma());
            let exact = PolicyIteration::default().plan(mdp, &reward, None).unwrap();
            let evaluator = Evaluator::new(mdp).unwrap();
            for tolerance in [1e-3, 1e-6] {
                let vi = ValueIteration { tolerance, ..ValueIteration::default() };
                let plan = vi.plan(mdp, &reward, None).unwrap();
                assert!(plan.suboptimality <= tolerance * scale, "seed {seed}: bound {}", plan.suboptimality);
                let v_pi = evaluator.factorize(&plan.policy).unwrap().values_for(&policy_reward(&reward, &plan.policy));
                for (s, ((v_star, v_pi), v)) in exact.values.iter().zip(&v_pi).zip(&plan.values).enumerate() {
                    let loss = v_star - v_pi;
                    assert!(loss >= -1e-10 * scale && loss <= plan.suboptimality + 1e-10 * scale, "state {s}: {loss}");
                    assert!((v - v_star).abs() <= tolerance * scale, "state {s}: value {v} against {v_star}");
                }
                // Bound to the MDP, the planner answers the same, to the bit.
                let mut prepared = vi.prepare(mdp).unwrap();
                for _ in 0..2 {
                    let again = prepared.plan(&reward, None).unwrap();
                    assert_eq!(again.policy, plan.policy);
                    assert_eq!(again.values, plan.values);
                    assert_eq!(again.iterations, plan.iterations);
                }
            }
        }
    }
}

#[test]
fn the_default_preparation_forwards_to_plan() {
    let config = GridworldConfig { size: 16, macrocell: 4, ..GridworldConfig::default() };
    let world = Gridworld::new(&config, 3).unwrap();
    let reward = world.features().reward(world.true_weights()).unwrap();
    let pi = PolicyIteration::default();
    let direct = pi.plan(world.mdp(), &reward, None).unwrap();
    let prepared = pi.prepare(world.mdp()).unwrap().plan(&reward, None).unwrap();
    assert_eq!(prepared.policy, direct.policy);
    assert_eq!(prepared.values, direct.values);
    let vi = ValueIteration { max_iterations: 0, ..ValueIteration::default() };
    assert!(vi.prepare(world.mdp()).is_err());
}

#[test]
fn split_sweeps_give_the_same_numbers_on_one_thread_and_two() {
    // From 2^18 states, the sweeps of value iteration and of the multigrid run as two
    // blocks on rayon tasks: the numbers must not depend on the number of threads, nor
    // on whether the caller is already on a rayon pool (from outside, the solves move
    // onto the global pool themselves), and the plan must still meet its certificate
    // (checked by an independent backup).
    let config = GridworldConfig { size: 512, macrocell: 64, ..GridworldConfig::default() };
    let world = Gridworld::new(&config, 3).unwrap();
    let mdp = world.mdp();
    assert!(mdp.n_states() >= solvers::SPLIT_MIN_STATES);
    let reward = world.features().reward(world.true_weights()).unwrap();
    let solve = || {
        let plan = ValueIteration::default().plan(mdp, &reward, None).unwrap();
        let mut evaluator = mdp_core::IterativeEvaluator::new(mdp);
        evaluator.set_policy(&plan.policy).unwrap();
        let d = evaluator.visitation(1e-10, None).unwrap();
        (plan, d)
    };
    let run = |threads: usize| rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap().install(solve);
    let (one, d_one) = run(1);
    assert!(rayon::current_thread_index().is_none(), "the test's own thread is not on a pool");
    for (other, d_other) in [run(2), solve()] {
        // Every field: values, policy, bound and sweep count.
        assert_eq!(one, other);
        assert_eq!(d_one, d_other);
    }
    let scale = reward.max_abs() / (1.0 - mdp.gamma());
    assert!(one.suboptimality <= 1e-6 * scale);
    let backup = solvers::bellman_backup(mdp, &reward, &one.values).unwrap();
    let residual = backup.values.iter().zip(&one.values).fold(0.0f64, |m, (a, b)| m.max((a - b).abs()));
    // The returned values are within 1e-6 scale of V*, so one backup moves them by at
    // most (1 + gamma) times that.
    assert!(residual <= 2e-6 * scale, "Bellman residual {residual}");
    assert!(d_one.error_bound <= 1e-10 / (1.0 - mdp.gamma()) + 1e-15);
    assert!((d_one.solution.iter().sum::<f64>() * (1.0 - mdp.gamma()) - 1.0).abs() < 1e-8);
}
