//! `apprentice`: apprenticeship learning via inverse reinforcement learning (Abbeel &
//! Ng, ICML 2004) on your own MDP. See `apprentice --help` and `docs/formats.md`.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use apprentice::format::{self, FormatError, MdpFile};
use apprentice::output::write_atomically;
use clap::{Args, Parser, Subcommand};
use solvers::Planner;

mod highway;

#[derive(Debug, Parser)]
#[command(
    name = "apprentice",
    version,
    about = "Apprenticeship learning via inverse reinforcement learning (Abbeel & Ng, 2004)"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Optimal values and policy of an MDP for the reward R = w . phi.
    Solve(SolveArgs),
    /// Writes the paper's gridworld (Sec. 5.1, footnote 7), with sampled true weights.
    Gridworld(GridworldArgs),
    /// Demonstrations of the optimal policy for R = w . phi (the expert of Sec. 5.1).
    Sample(SampleArgs),
    /// Apprenticeship learning (Sec. 3): max-margin or projection, from demonstrations
    /// or an exact expert.
    Learn(LearnArgs),
    /// The driving simulator of Sec. 5.2: drive it yourself and learn from your drive.
    Highway(highway::HighwayArgs),
}

#[derive(Debug, Clone, Copy, clap::ValueEnum)]
enum MethodArg {
    /// Sec. 3.1: the projection method (no QP).
    Projection,
    /// Sec. 3, Eq. 10-12: the max-margin method (a second-order cone program).
    MaxMargin,
}

#[derive(Debug, Args)]
#[command(group(clap::ArgGroup::new("expert").required(true).args(["demos", "exact_expert"])))]
struct LearnArgs {
    /// MDP file (JSON or .npz).
    #[arg(long)]
    mdp: PathBuf,
    /// Demonstrations file: mu_E is their empirical feature expectations (Eq. 5).
    #[arg(long)]
    demos: Option<PathBuf>,
    /// The expert is the optimal policy for the file's reward_weights, and mu_E is exact (Eq. 4).
    #[arg(long)]
    exact_expert: bool,
    /// Which version of step 2.
    #[arg(long, value_enum, default_value_t = MethodArg::Projection)]
    method: MethodArg,
    /// Stop when t <= epsilon (unscaled feature expectations); 0 runs all iterations.
    #[arg(long, default_value_t = irl::Config::default().epsilon, allow_negative_numbers = true)]
    epsilon: f64,
    /// Most planner calls.
    #[arg(long, default_value_t = irl::Config::default().max_iterations)]
    max_iterations: usize,
    /// Seed of the random initial policy pi^(0).
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Print exactly one JSON object with the whole run on stdout.
    #[arg(long)]
    json: bool,
}

#[derive(Debug, Args)]
struct SampleArgs {
    /// MDP file (JSON or .npz).
    #[arg(long)]
    mdp: PathBuf,
    /// Reward weights of the expert (default: the MDP file's reward_weights).
    #[arg(long)]
    weights: Option<PathBuf>,
    /// Number of trajectories m.
    #[arg(long)]
    trajectories: usize,
    /// Steps per trajectory (default: ceil(log_gamma 0.01), footnote 4's horizon for an
    /// error of 0.01 in the (1 - gamma)-scaled feature expectations).
    #[arg(long)]
    horizon: Option<usize>,
    /// Seed of the sampling RNG.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Output demonstrations file.
    #[arg(long)]
    out: PathBuf,
}

#[derive(Debug, Args)]
struct SolveArgs {
    /// MDP file (JSON or .npz, see docs/formats.md).
    #[arg(long)]
    mdp: PathBuf,
    /// Reward weights: a JSON array of k numbers (default: the MDP file's reward_weights).
    #[arg(long)]
    weights: Option<PathBuf>,
    /// Print exactly one JSON object {"values", "policy", "objective"} on stdout.
    #[arg(long)]
    json: bool,
}

#[derive(Debug, Args)]
struct GridworldArgs {
    /// Cells per side.
    #[arg(long, default_value_t = 128)]
    size: usize,
    /// Cells per macrocell side (one feature per macrocell).
    #[arg(long, default_value_t = 16)]
    macrocell: usize,
    /// Probability that an action fails and a uniformly random compass move happens.
    #[arg(long, default_value_t = 0.3, allow_negative_numbers = true)]
    slip: f64,
    /// Discount factor.
    #[arg(long, default_value_t = 0.99, allow_negative_numbers = true)]
    discount: f64,
    /// Seed of the true weights.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Output file (default: stdout).
    #[arg(long)]
    out: Option<PathBuf>,
}

/// A failure, and whether the user's input caused it.
#[derive(Debug)]
enum Failure {
    /// Bad input: a file, a flag, a value. Exit code 2.
    Input(String),
    /// Something failed while computing. Exit code 1.
    Internal(String),
}

impl From<FormatError> for Failure {
    fn from(e: FormatError) -> Self {
        Failure::Input(e.to_string())
    }
}

fn main() -> ExitCode {
    let cli = match Cli::try_parse() {
        Ok(cli) => cli,
        Err(e) if !e.use_stderr() => {
            // --help and --version
            let _ = e.print();
            return ExitCode::SUCCESS;
        }
        Err(e) => {
            // clap's message without its usage block, on one line
            let rendered = e.render().to_string();
            let message = rendered.split("\n\n").next().unwrap_or("error: invalid arguments");
            let joined: Vec<&str> = message.lines().map(str::trim).filter(|l| !l.is_empty()).collect();
            eprintln!("{}; see --help", joined.join(" "));
            return ExitCode::from(2);
        }
    };
    let result = match cli.command {
        Command::Solve(args) => solve(&args),
        Command::Gridworld(args) => gridworld(&args),
        Command::Sample(args) => sample(&args),
        Command::Learn(args) => learn(&args),
        Command::Highway(args) => highway::run(&args),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(Failure::Input(message)) => {
            eprintln!("error: {message}");
            ExitCode::from(2)
        }
        Err(Failure::Internal(message)) => {
            eprintln!("error: {message}");
            ExitCode::from(1)
        }
    }
}

fn input(e: impl std::fmt::Display) -> Failure {
    Failure::Input(e.to_string())
}

fn internal(e: impl std::fmt::Display) -> Failure {
    Failure::Internal(e.to_string())
}

/// Writes to stdout; a closed pipe (`apprentice ... | head`) ends the output quietly.
fn print(bytes: &[u8]) -> Result<(), Failure> {
    let mut stdout = std::io::stdout().lock();
    match stdout.write_all(bytes).and_then(|()| stdout.flush()) {
        Err(e) if e.kind() != std::io::ErrorKind::BrokenPipe => Err(internal(format!("writing to stdout: {e}"))),
        _ => Ok(()),
    }
}

/// The reward weights from `--weights` or the MDP file.
fn weights(file: &MdpFile, mdp_path: &Path, weights: Option<&Path>) -> Result<Vec<f64>, Failure> {
    match weights {
        Some(path) => Ok(format::read_weights(path, file.features.n_features())?),
        None => file.reward_weights.clone().ok_or_else(|| {
            Failure::Input(format!("{}: no reward_weights in the file; pass --weights FILE", mdp_path.display()))
        }),
    }
}

/// Exact optimal values: value iteration to a loose bound, then policy iteration from
/// its values, which ends on a policy whose values solve Bellman's equation exactly
/// (up to the sparse LU's rounding).
fn optimal_plan(mdp: &mdp_core::TabularMdp, reward: &mdp_core::Reward) -> Result<solvers::Plan, Failure> {
    let vi = solvers::ValueIteration { tolerance: 1e-4, ..Default::default() };
    let warm = vi.plan(mdp, reward, None).map_err(internal)?;
    solvers::PolicyIteration::default().plan(mdp, reward, Some(&warm.values)).map_err(internal)
}

fn solve(args: &SolveArgs) -> Result<(), Failure> {
    let file = format::read_mdp(&args.mdp)?;
    let w = weights(&file, &args.mdp, args.weights.as_deref())?;
    let reward = file.features.reward(&w).map_err(input)?;
    let plan = optimal_plan(&file.mdp, &reward)?;
    let objective = mdp_core::objective(&file.mdp, &plan.values);
    let actions = plan.policy.as_deterministic().expect("planners return deterministic policies");
    if args.json {
        let out = serde_json::json!({ "values": plan.values, "policy": actions, "objective": objective });
        print(format!("{out}\n").as_bytes())
    } else {
        let mdp = &file.mdp;
        let mut counts = vec![0usize; mdp.n_actions()];
        actions.iter().for_each(|&a| counts[a] += 1);
        let summary = format!(
            "states {}, actions {}, discount {}\nobjective sum_s D(s) V*(s) = {objective}\n\
             suboptimality bound {:e} ({} improvement steps)\nstates per action {counts:?}; --json prints every value and action\n",
            mdp.n_states(),
            mdp.n_actions(),
            mdp.gamma(),
            plan.suboptimality,
            plan.iterations,
        );
        print(summary.as_bytes())
    }
}

fn gridworld(args: &GridworldArgs) -> Result<(), Failure> {
    let config = envs_gridworld::GridworldConfig {
        size: args.size,
        macrocell: args.macrocell,
        slip: args.slip,
        gamma: args.discount,
        ..Default::default()
    };
    let world = envs_gridworld::Gridworld::new(&config, args.seed).map_err(input)?;
    let json = format::mdp_to_json(world.mdp(), world.features(), Some(world.true_weights()));
    let bytes = format::mdp_json_bytes(&json);
    match &args.out {
        Some(path) => write_atomically(path, &bytes).map_err(|e| input(format!("{}: {e}", path.display()))),
        None => print(&bytes),
    }
}

/// The default trajectory length: `H = ceil(log_gamma(0.01))`, the horizon of footnote 4
/// for which truncation changes `(1 - gamma) mu` by at most 0.01.
fn default_horizon(gamma: f64) -> usize {
    mdp_core::epsilon_horizon(gamma, 0.01 / (1.0 - gamma)).expect("gamma was validated")
}

fn sample(args: &SampleArgs) -> Result<(), Failure> {
    use rand::SeedableRng;
    if args.trajectories == 0 {
        return Err(input("--trajectories must be at least 1"));
    }
    if args.horizon == Some(0) {
        return Err(input("--horizon must be at least 1"));
    }
    let file = format::read_mdp(&args.mdp)?;
    let w = weights(&file, &args.mdp, args.weights.as_deref())?;
    let reward = file.features.reward(&w).map_err(input)?;
    let plan = optimal_plan(&file.mdp, &reward)?;
    let horizon = args.horizon.unwrap_or_else(|| default_horizon(file.mdp.gamma()));
    let mut rng = rand::rngs::StdRng::seed_from_u64(args.seed);
    let trajectories = mdp_core::sample_trajectories(&file.mdp, &plan.policy, args.trajectories, horizon, &mut rng);
    let bytes = serde_json::to_vec(&format::demos_to_json(&trajectories)).map_err(internal)?;
    write_atomically(&args.out, &bytes).map_err(|e| input(format!("{}: {e}", args.out.display())))?;
    eprintln!("wrote {} trajectories of {horizon} steps to {}", trajectories.len(), args.out.display());
    Ok(())
}

fn learn(args: &LearnArgs) -> Result<(), Failure> {
    if !(args.epsilon.is_finite() && args.epsilon >= 0.0) {
        return Err(input(format!("--epsilon {} is invalid: expected a finite non-negative number", args.epsilon)));
    }
    let started = std::time::Instant::now();
    let file = format::read_mdp(&args.mdp)?;
    let (mdp, features) = (&file.mdp, &file.features);
    let k = features.n_features();
    let mu_expert = match &args.demos {
        Some(path) => {
            let trajectories = format::read_demos(path, mdp.n_states(), mdp.n_actions(), k)?;
            irl::mu_expert_empirical(mdp, features, &trajectories).map_err(input)?
        }
        None => {
            let w = weights(&file, &args.mdp, None)?;
            let plan = optimal_plan(mdp, &features.reward(&w).map_err(input)?)?;
            irl::mu_expert_exact(mdp, features, &plan.policy).map_err(internal)?
        }
    };
    let config = irl::Config {
        method: match args.method {
            MethodArg::Projection => irl::Method::Projection,
            MethodArg::MaxMargin => irl::Method::MaxMargin,
        },
        epsilon: args.epsilon,
        max_iterations: args.max_iterations,
        seed: args.seed,
    };
    let planner = solvers::ValueIteration::default();
    let scale = 1.0 - mdp.gamma();
    let quiet = args.json;
    let mut index = 0;
    let mut on_iteration = |it: &irl::Iteration| {
        index += 1;
        if !quiet {
            eprintln!(
                "policy {:>3}: t = {:.6e}  (1 - gamma) t = {:.6e}  elapsed {:.2} s",
                index - 1,
                it.t,
                scale * it.t,
                started.elapsed().as_secs_f64()
            );
        }
    };
    let outcome = irl::apprenticeship_observed(mdp, features, &mu_expert, &planner, &config, &mut on_iteration)
        .map_err(internal)?;
    let mixture = outcome.mixture().map_err(internal)?;
    let method = match args.method {
        MethodArg::Projection => "projection",
        MethodArg::MaxMargin => "max-margin",
    };
    if args.json {
        let policies: Vec<serde_json::Value> = outcome.iterations.iter().map(|it| policy_json(&it.policy)).collect();
        let iterations: Vec<serde_json::Value> =
            outcome.iterations.iter().map(|it| serde_json::json!({ "t": it.t, "w": it.w, "mu": it.mu })).collect();
        let out = serde_json::json!({
            "method": method,
            "converged": outcome.converged(),
            "iterations": iterations,
            "expert_feature_expectations": mu_expert,
            "policies": policies,
            "mixture": { "weights": mixture.weights, "feature_expectations": mixture.point },
            "distance": mixture.distance,
        });
        print(format!("{out}\n").as_bytes())
    } else {
        let n = outcome.iterations.len();
        let used = mixture.weights.iter().filter(|w| **w > 0.0).count();
        let summary = format!(
            "{method}: {:?} after {} planner calls in {:.2} s\n\
             final t = {:.6e} ((1 - gamma) t = {:.6e})\n\
             mixture of {used} of {n} policies at distance {:.6e} ((1 - gamma) distance = {:.6e}) from mu_E\n",
            outcome.termination,
            n - 1,
            started.elapsed().as_secs_f64(),
            outcome.final_t(),
            scale * outcome.final_t(),
            mixture.distance,
            scale * mixture.distance,
        );
        print(summary.as_bytes())
    }
}

/// A policy as JSON: action indices if deterministic, else one probability row per state.
fn policy_json(policy: &mdp_core::Policy) -> serde_json::Value {
    match policy.as_deterministic() {
        Some(actions) => serde_json::json!(actions),
        None => {
            let rows: Vec<Vec<f64>> = (0..policy.n_states())
                .map(|s| (0..policy.n_actions()).map(|a| policy.probability(s, a)).collect())
                .collect();
            serde_json::json!(rows)
        }
    }
}
