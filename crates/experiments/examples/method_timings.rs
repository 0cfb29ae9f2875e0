//! Time per run of the five methods on one 128x128 gridworld with an exact expert
//! (the table in docs/reproduction.md):
//!
//! ```sh
//! cargo run --release -p experiments --example method_timings
//! ```
//!
//! With the argument `maxent` only MaxEnt runs, on the same instance and with the same
//! configuration as in the table (`TimingConfig::paper`), and its row is printed:
//!
//! ```sh
//! cargo run --release -p experiments --example method_timings -- maxent
//! ```

use std::time::Instant;

use envs_gridworld::{Gridworld, GridworldConfig};
use experiments::fig4_methods::{MethodTiming, TimingConfig};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let config = TimingConfig::paper();
    let timings = match std::env::args().nth(1).as_deref() {
        None => experiments::fig4_methods::time_per_run(&config)?,
        Some("maxent") => vec![maxent_only(&config)?],
        Some(other) => return Err(format!("unknown method filter {other:?}, expected `maxent` or nothing").into()),
    };
    println!("| method | seconds | iterations | converged | (1-gamma) w* . mu | expert |");
    println!("|---|---:|---:|---|---:|---:|");
    for t in timings {
        println!(
            "| {} | {:.2} | {} | {} | {:.6} | {:.6} |",
            t.method, t.seconds, t.iterations, t.converged, t.performance, t.expert_performance
        );
    }
    Ok(())
}

/// MaxEnt's row of `time_per_run`, without running the other four methods.
fn maxent_only(config: &TimingConfig) -> Result<MethodTiming, Box<dyn std::error::Error>> {
    let world = Gridworld::new(
        &GridworldConfig { size: config.size, macrocell: config.macrocell, ..GridworldConfig::default() },
        config.seed,
    )?;
    let (mdp, features, w_star) = (world.mdp(), world.features(), world.true_weights());
    let scale = 1.0 - mdp.gamma();
    let expert = solvers::optimal_plan(mdp, &features.reward(w_star)?)?;
    let mu_e = irl::mu_expert_exact(mdp, features, &expert.policy)?;
    let maxent_config = irl::MaxEntConfig {
        tolerance: config.scaled_epsilon / scale,
        max_iterations: config.maxent_iterations,
        ..irl::MaxEntConfig::default()
    };
    let start = Instant::now();
    let outcome = irl::maxent(mdp, features, &mu_e, &maxent_config)?;
    let seconds = start.elapsed().as_secs_f64();
    Ok(MethodTiming {
        method: "maxent".to_owned(),
        seconds,
        iterations: outcome.iterations,
        converged: outcome.converged,
        performance: scale * mdp_core::dot(w_star, &outcome.point()),
        expert_performance: scale * mdp_core::dot(w_star, &mu_e),
    })
}
