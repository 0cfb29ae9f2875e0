//! Time per run of the five methods on one 128x128 gridworld with an exact expert
//! (the table in docs/reproduction.md):
//!
//! ```sh
//! cargo run --release -p experiments --example method_timings
//! ```

fn main() -> Result<(), experiments::ExperimentError> {
    let config = experiments::fig4_methods::TimingConfig::paper();
    println!("| method | seconds | iterations | converged | (1-gamma) w* . mu | expert |");
    println!("|---|---:|---:|---|---:|---:|");
    for t in experiments::fig4_methods::time_per_run(&config)? {
        println!(
            "| {} | {:.2} | {} | {} | {:.6} | {:.6} |",
            t.method, t.seconds, t.iterations, t.converged, t.performance, t.expert_performance
        );
    }
    Ok(())
}
