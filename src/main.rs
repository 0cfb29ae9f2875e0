//! `apprentice`: apprenticeship learning via inverse reinforcement learning (Abbeel &
//! Ng, ICML 2004) on your own MDP. See `apprentice --help` and `docs/formats.md`.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use apprentice::format::{self, FormatError, MdpFile};
use apprentice::output::write_atomically;
use clap::{Args, Parser, Subcommand};
use solvers::Planner;

#[derive(Debug, Parser)]
#[command(name = "apprentice", version, about = "Apprenticeship learning via inverse reinforcement learning (Abbeel & Ng, 2004)")]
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
    #[arg(long, default_value_t = 0.3)]
    slip: f64,
    /// Discount factor.
    #[arg(long, default_value_t = 0.99)]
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
            let first = rendered.lines().next().unwrap_or("invalid arguments");
            eprintln!("{}; see --help", first.trim_end());
            return ExitCode::from(2);
        }
    };
    let result = match cli.command {
        Command::Solve(args) => solve(&args),
        Command::Gridworld(args) => gridworld(&args),
        Command::Sample(args) => sample(&args),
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
