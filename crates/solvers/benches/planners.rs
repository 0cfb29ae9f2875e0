//! Planner benchmarks on the paper's gridworld (seed 0, its true weights).
//!
//! - `optimal_policy/value_iteration/<size>`: `ValueIteration::default()` from zero values.
//! - `optimal_policy/value_iteration_warm/<size>`: the same from the optimal values of a
//!   nearby reward (`w* + 0.05 w'`, `w'` the true weights of seed 1), as in the IRL loop.
//! - `optimal_policy/policy_iteration/<size>`: `PolicyIteration::default()`, small sizes.
//! - `feature_expectations/<size>`: exact `mu(pi)` of the optimal policy (one sparse LU).
//! - `feature_expectations_iterative/<size>`: the same by `IterativeEvaluator` (multigrid
//!   GMRES), certified to `||d - d*||_1 <= 1e-10 / (1 - gamma)`, hierarchy built once.
//!
//! Run with `cargo bench -p solvers`; results are in docs/performance.md.

use std::hint::black_box;
use std::time::Duration;

use criterion::{BenchmarkId, Criterion, criterion_group, criterion_main};
use envs_gridworld::{Gridworld, GridworldConfig};
use mdp_core::{IterativeEvaluator, Reward, feature_expectations, features_from_visitation};
use solvers::{Planner, PolicyIteration, ValueIteration};

const SIZES: [usize; 4] = [32, 64, 128, 256];
const POLICY_ITERATION_SIZES: [usize; 2] = [32, 64];

struct Instance {
    world: Gridworld,
    reward: Reward,
    nearby_values: Vec<f64>,
}

fn instance(size: usize) -> Instance {
    let config = GridworldConfig { size, ..GridworldConfig::default() };
    let world = Gridworld::new(&config, 0).expect("gridworld");
    let other = Gridworld::new(&config, 1).expect("gridworld");
    let reward = world.features().reward(world.true_weights()).expect("reward");
    let nearby: Vec<f64> = world.true_weights().iter().zip(other.true_weights()).map(|(w, v)| w + 0.05 * v).collect();
    let nearby = world.features().reward(&nearby).expect("reward");
    let nearby_values = ValueIteration::default().plan(world.mdp(), &nearby, None).expect("plan").values;
    Instance { world, reward, nearby_values }
}

fn planners(c: &mut Criterion) {
    let instances: Vec<(usize, Instance)> = SIZES.iter().map(|&size| (size, instance(size))).collect();

    let mut group = c.benchmark_group("optimal_policy");
    group.sample_size(10).warm_up_time(Duration::from_secs(1)).measurement_time(Duration::from_secs(3));
    let vi = ValueIteration::default();
    for (size, inst) in &instances {
        group.bench_with_input(BenchmarkId::new("value_iteration", size), inst, |b, inst| {
            b.iter(|| vi.plan(black_box(inst.world.mdp()), black_box(&inst.reward), None).expect("plan"))
        });
    }
    for (size, inst) in &instances {
        group.bench_with_input(BenchmarkId::new("value_iteration_warm", size), inst, |b, inst| {
            b.iter(|| {
                vi.plan(black_box(inst.world.mdp()), black_box(&inst.reward), Some(&inst.nearby_values)).expect("plan")
            })
        });
    }
    let pi = PolicyIteration::default();
    for (size, inst) in instances.iter().filter(|(size, _)| POLICY_ITERATION_SIZES.contains(size)) {
        group.bench_with_input(BenchmarkId::new("policy_iteration", size), inst, |b, inst| {
            b.iter(|| pi.plan(black_box(inst.world.mdp()), black_box(&inst.reward), None).expect("plan"))
        });
    }
    group.finish();

    let mut group = c.benchmark_group("feature_expectations");
    group.sample_size(10).warm_up_time(Duration::from_secs(1)).measurement_time(Duration::from_secs(3));
    for (size, inst) in &instances {
        let policy = vi.plan(inst.world.mdp(), &inst.reward, None).expect("plan").policy;
        group.bench_with_input(BenchmarkId::from_parameter(size), inst, |b, inst| {
            b.iter(|| {
                feature_expectations(black_box(inst.world.mdp()), black_box(inst.world.features()), black_box(&policy))
                    .expect("feature expectations")
            })
        });
    }
    group.finish();

    let mut group = c.benchmark_group("feature_expectations_iterative");
    group.sample_size(10).warm_up_time(Duration::from_secs(1)).measurement_time(Duration::from_secs(3));
    for (size, inst) in &instances {
        let policy = vi.plan(inst.world.mdp(), &inst.reward, None).expect("plan").policy;
        let mut evaluator = IterativeEvaluator::new(inst.world.mdp());
        group.bench_with_input(BenchmarkId::from_parameter(size), inst, |b, inst| {
            b.iter(|| {
                evaluator.set_policy(black_box(&policy)).expect("policy");
                let d = evaluator.visitation(1e-10, None).expect("visitation").solution;
                features_from_visitation(inst.world.features(), &policy, &d)
            })
        });
    }
    group.finish();
}

criterion_group!(benches, planners);
criterion_main!(benches);
