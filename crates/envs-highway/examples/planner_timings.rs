//! Times the planner and the two visitation solvers on the default highway MDP (86,515
//! states), for three reward directions with mixed signs as the IRL loop's `w` are:
//! value iteration (default tolerance, its multigrid Newton steps), the sparse LU's
//! visitation (`Evaluator`, symbolic and numeric factorisation), and the multigrid's
//! certified at `1e-10` from a cold start (`IterativeEvaluator`, hierarchy included).
//!
//! `cargo run --release -p envs-highway --example planner_timings`

use std::time::Instant;

use envs_highway::{HighwayConfig, HighwayMdp};
use mdp_core::{Evaluator, IterativeEvaluator};
use solvers::{Planner, ValueIteration};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let start = Instant::now();
    let world = HighwayMdp::new(&HighwayConfig::default())?;
    println!("build: {:.3} s", start.elapsed().as_secs_f64());
    let (mdp, features) = (world.mdp(), world.features());
    let k = features.n_features();
    let planner = ValueIteration::default();
    let mut prepared = planner.prepare(mdp)?;
    for j in 0..3 {
        let w: Vec<f64> = (0..k).map(|i| (((i * 7 + j * 3) % 5) as f64 - 2.0) / 3.0).collect();
        let reward = features.reward(&w)?;

        let start = Instant::now();
        let plan = prepared.plan(&reward, None)?;
        let plan_s = start.elapsed().as_secs_f64();

        let start = Instant::now();
        Evaluator::new(mdp)?.factorize(&plan.policy)?.visitation();
        let lu_s = start.elapsed().as_secs_f64();

        let start = Instant::now();
        let mut iterative = IterativeEvaluator::new(mdp);
        iterative.set_policy(&plan.policy)?;
        let d = iterative.visitation(1e-10, None)?;
        let multigrid_s = start.elapsed().as_secs_f64();

        println!(
            "reward {j}: value iteration {plan_s:.3} s ({} sweeps and checks), LU visitation {lu_s:.3} s, \
             multigrid visitation {multigrid_s:.3} s ({} GMRES iterations)",
            plan.iterations, d.iterations
        );
    }
    Ok(())
}
