//! How long a large gridworld takes to build, and what its sparse features cost in the
//! IRL loop against the same features stored densely.
//!
//! ```text
//! cargo run --release -p envs-gridworld --example scale -- 1024 16
//! ```
//!
//! Arguments: cells per side (default 1024), cells per macrocell side (default 16).
//! The dense comparison runs only when the dense matrix has at most 2^26 values.

use std::time::Instant;

use envs_gridworld::{Gridworld, GridworldConfig};
use mdp_core::{Features, Policy, features_from_visitation};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1).map(|a| a.parse::<usize>());
    let size = args.next().transpose()?.unwrap_or(1024);
    let macrocell = args.next().transpose()?.unwrap_or(16);
    let config = GridworldConfig { size, macrocell, ..GridworldConfig::default() };

    let start = Instant::now();
    let world = Gridworld::new(&config, 1)?;
    let (n, k) = (world.mdp().n_states(), world.features().n_features());
    println!("{size} x {size}, {k} features: built in {:.2} s", start.elapsed().as_secs_f64());

    // A visitation to weigh the features with: the start distribution, under the
    // uniform policy (the cost does not depend on the numbers).
    let policy = Policy::uniform(n, 4)?;
    let visitation = world.mdp().initial().to_vec();
    let time = |name: &str, features: &Features| -> Result<(), Box<dyn std::error::Error>> {
        let repeats = 10;
        let start = Instant::now();
        for _ in 0..repeats {
            std::hint::black_box(features.reward(world.true_weights())?);
        }
        let reward = start.elapsed().as_secs_f64() / f64::from(repeats);
        let start = Instant::now();
        for _ in 0..repeats {
            std::hint::black_box(features_from_visitation(features, &policy, &visitation));
        }
        let mu = start.elapsed().as_secs_f64() / f64::from(repeats);
        println!("{name}: reward {:.3} ms, features_from_visitation {:.3} ms", reward * 1e3, mu * 1e3);
        Ok(())
    };
    time("sparse", world.features())?;
    if n * k <= 1 << 26 {
        let dense: Vec<f64> = (0..n).flat_map(|s| world.features().to_dense(s, 0)).collect();
        time("dense ", &Features::state(n, k, dense)?)?;
    }
    Ok(())
}
