//! The discretised MDP against the simulator it was built from: one-step transition
//! frequencies against the table's probabilities, features state by state, and exact
//! feature expectations (Eq. 4) against Monte Carlo drives, within Hoeffding bounds.

use std::collections::BTreeMap;

use envs_highway::{DiscreteState, Highway, HighwayConfig, HighwayMdp, Lane, StateSpace, Style};
use mdp_core::{Policy, feature_expectations};

/// Hoeffding: the mean of `n` draws in `[0, 1]` is within this of its expectation with
/// probability at least `1 - delta`.
fn hoeffding(n: usize, delta: f64) -> f64 {
    ((2.0 / delta).ln() / (2.0 * n as f64)).sqrt()
}

/// A smaller road (3 car lengths ahead, 1 behind) with denser traffic, so that every
/// kind of transition is common.
fn small() -> HighwayConfig {
    HighwayConfig { view_ahead: 3, view_behind: 1, spawn_probability: 0.3, ..HighwayConfig::default() }
}

/// Draws `trials` one-step transitions of the simulator from `state` under `action`
/// (a fresh random stream each) and compares their frequencies with the table.
#[track_caller]
fn check_one_step(world: &HighwayMdp, state: usize, action: Lane, trials: usize) {
    let space = world.space();
    let s = space.state(state);
    let mut counts: BTreeMap<usize, usize> = BTreeMap::new();
    for trial in 0..trials {
        let mut sim = Highway::at(world.config(), &s, 1_000_003 * state as u64 + trial as u64).unwrap();
        assert_eq!(space.encode(&sim).unwrap(), state);
        sim.step(action);
        *counts.entry(space.encode(&sim).unwrap()).or_default() += 1;
    }
    let block = world.mdp().block(state);
    let row = block.row(action.index());
    let bound = hoeffding(trials, 1e-9);
    for (&next, &p) in block.successors.iter().zip(row) {
        let freq = counts.get(&(next as usize)).copied().unwrap_or(0) as f64 / trials as f64;
        assert!(
            (freq - p).abs() <= bound,
            "{s:?} {action:?} -> {:?}: simulated {freq}, table {p}",
            space.state(next as usize)
        );
    }
    for (&next, &count) in &counts {
        let p = world.mdp().probability(state, action.index(), next);
        assert!(
            p > 0.0,
            "{s:?} {action:?}: the simulator reached {:?} ({count} times), the table says 0",
            space.state(next)
        );
    }
}

#[test]
fn one_step_frequencies_match_the_table() {
    let world = HighwayMdp::new(&small()).unwrap();
    let space = world.space();
    let k = world.config().ticks_per_car_length();
    // Where cars may appear (the last phase) with 0 to 3 empty lanes, a car about to
    // leave, and mid lane change; and a deterministic tick.
    let cases = [
        DiscreteState { phase: k - 1, lateral: 6, cells: [None, None, None] },
        DiscreteState { phase: k - 1, lateral: 7, cells: [Some(4), None, Some(2)] },
        DiscreteState { phase: k - 1, lateral: 0, cells: [Some(0), Some(1), None] },
        DiscreteState { phase: k - 1, lateral: 12, cells: [Some(1), Some(2), Some(3)] },
        DiscreteState { phase: 2, lateral: 4, cells: [Some(3), None, Some(0)] },
    ];
    for s in cases {
        for action in Lane::ALL {
            check_one_step(&world, space.index(&s), action, 4000);
        }
    }
}

#[test]
fn every_state_and_action_steps_inside_the_table() {
    let world = HighwayMdp::new(&small()).unwrap();
    let space = world.space();
    for state in 0..space.n_states() {
        let s = space.state(state);
        let sim = Highway::at(world.config(), &s, state as u64).unwrap();
        assert_eq!(world.features().to_dense(state, 0), sim.features(), "{s:?}");
        for action in Lane::ALL {
            let mut next = Highway::at(world.config(), &s, state as u64 * 5 + action.index() as u64).unwrap();
            next.step(action);
            let reached = space.encode(&next).unwrap();
            assert!(world.mdp().probability(state, action.index(), reached) > 0.0, "{s:?} {action:?}");
        }
    }
}

/// A scripted driver as a policy of the MDP.
fn style_policy(world: &HighwayMdp, style: Style) -> Policy {
    let space: &StateSpace = world.space();
    let actions = (0..space.n_states())
        .map(|s| style.action(&Highway::at(world.config(), &space.state(s), 0).unwrap()).index())
        .collect();
    Policy::deterministic(actions, 5).unwrap()
}

#[test]
fn exact_feature_expectations_match_monte_carlo_drives() {
    let config = HighwayConfig::default();
    let world = HighwayMdp::new(&config).unwrap();
    assert_eq!(world.mdp().n_states(), 86_515);
    let gamma = config.gamma;
    // (1 - gamma) sum_{t >= H} gamma^t = gamma^H <= 1e-3.
    let horizon = 688;
    let drives = 4000;
    for style in [Style::Nice, Style::RightLaneNasty] {
        let policy = style_policy(&world, style);
        let exact = feature_expectations(world.mdp(), world.features(), &policy).unwrap();
        let mut mean = vec![0.0; config.n_features()];
        for seed in 0..drives {
            let mut sim = Highway::new(&config, seed).unwrap();
            let mut discount = 1.0 - gamma;
            for _ in 0..horizon {
                let s = world.space().encode(&sim).unwrap();
                mean.iter_mut().zip(sim.features()).for_each(|(m, f)| *m += discount * f / drives as f64);
                discount *= gamma;
                sim.step(Lane::ALL[policy.as_deterministic().unwrap()[s]]);
            }
        }
        // Each drive's scaled sum of one feature is in [0, 1]; truncation adds 1e-3.
        let bound = hoeffding(drives as usize, 1e-6 / 15.0) + 1e-3;
        for (j, (m, e)) in mean.iter().zip(&exact).enumerate() {
            let e = (1.0 - gamma) * e;
            assert!((m - e).abs() <= bound, "{style:?} feature {j}: Monte Carlo {m}, exact {e}, bound {bound}");
        }
    }
}
