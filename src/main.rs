//! `apprentice`: apprenticeship learning via inverse reinforcement learning (Abbeel &
//! Ng, ICML 2004) on your own MDP. See `apprentice --help` and `docs/formats.md`.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use apprentice::format::{self, FormatError, MdpFile};
use apprentice::output::write_atomically;
use clap::{Args, Parser, Subcommand};

/// `eprintln!` that cannot panic: `eprintln!` panics when standard error is gone (a
/// closed pipe, a full disk, a closed terminal), and a message is not worth a crash;
/// the exit status still tells.
macro_rules! note {
    ($($arg:tt)*) => {{
        use std::io::Write as _;
        let _ = writeln!(std::io::stderr(), $($arg)*);
    }};
}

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
    /// LPAL (Syed, Bowling & Schapire 2008): the dual LP of Sec. 6 over visitation rates;
    /// assumes true weights in the simplex (see --complement-features).
    Lpal,
    /// MWAL (Syed & Schapire 2007): multiplicative weights; --max-iterations is its T;
    /// assumes true weights in the simplex (see --complement-features).
    Mwal,
    /// Maximum-entropy IRL (Ziebart et al. 2008), discounted; --epsilon is its gradient tolerance.
    Maxent,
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
    /// Stop when t <= epsilon (unscaled feature expectations); with 0, only an exact
    /// match (t = 0, after which w = 0 plans nothing) stops before --max-iterations.
    /// For mwal its accuracy (positive), for maxent its gradient tolerance.
    #[arg(long, default_value_t = irl::Config::default().epsilon, allow_hyphen_values = true)]
    epsilon: f64,
    /// Most planner calls (for mwal its number of rounds T, from 1 to 1000000; for
    /// maxent its number of gradient steps).
    #[arg(long, default_value_t = irl::Config::default().max_iterations, allow_hyphen_values = true)]
    max_iterations: usize,
    /// Seed of the random initial policy pi^(0).
    #[arg(long, default_value_t = 0, allow_hyphen_values = true)]
    seed: u64,
    /// Accuracy of the planner (value iteration) of projection, max-margin and MWAL,
    /// relative to max|R| / (1 - gamma): each planned policy is certified within
    /// planner_tolerance * max|R| / (1 - gamma) of optimal for its reward (from 2 on
    /// that certifies nothing: every policy is within 2 max|R| / (1 - gamma)).
    #[arg(long, default_value_t = solvers::ValueIteration::default().tolerance, allow_hyphen_values = true)]
    planner_tolerance: f64,
    /// For lpal and mwal, which assume true weights in the simplex (w* >= 0, sum 1):
    /// learn on the features [phi, 1 - phi] instead, which covers signed weights. Every
    /// vector printed then has 2k entries, the complements after the features.
    #[arg(long)]
    complement_features: bool,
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
    /// Number of trajectories m (with the horizon, at most 100,000,000 steps in all).
    #[arg(long, allow_hyphen_values = true)]
    trajectories: usize,
    /// Steps per trajectory (default: footnote 4's horizon for learn's default epsilon,
    /// ceil(log_gamma(0.1 (1 - gamma))), 688 steps at gamma = 0.99).
    #[arg(long, allow_hyphen_values = true)]
    horizon: Option<usize>,
    /// Seed of the sampling RNG.
    #[arg(long, default_value_t = 0, allow_hyphen_values = true)]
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
    /// Reward weights: a JSON array of k numbers, or an MDP file (JSON or .npz) whose
    /// reward_weights to use (default: the MDP file's reward_weights).
    #[arg(long)]
    weights: Option<PathBuf>,
    /// Print exactly one JSON object {"objective", "policy", "values"} on stdout.
    #[arg(long)]
    json: bool,
}

#[derive(Debug, Args)]
struct GridworldArgs {
    /// Cells per side.
    #[arg(long, default_value_t = 128, allow_hyphen_values = true)]
    size: usize,
    /// Cells per macrocell side (one feature per macrocell; if it does not divide --size,
    /// the last row and column of macrocells are narrower).
    #[arg(long, default_value_t = 16, allow_hyphen_values = true)]
    macrocell: usize,
    /// Probability that an action fails and a uniformly random compass move happens.
    #[arg(long, default_value_t = 0.3, allow_hyphen_values = true)]
    slip: f64,
    /// Discount factor, in [0, 1 - 1e-8].
    #[arg(long, default_value_t = 0.99, allow_hyphen_values = true)]
    discount: f64,
    /// Seed of the true weights.
    #[arg(long, default_value_t = 0, allow_hyphen_values = true)]
    seed: u64,
    /// Write the features in the sparse form (the one non-zero of each state) instead
    /// of dense rows; needed when states x features exceeds 2^26.
    #[arg(long)]
    sparse_features: bool,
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
    /// Ended by a signal after saving its work and saying so: exit code `128 +` the
    /// signal's number, as a shell reports a process the signal killed.
    Signal(i32),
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
            note!("{}; see --help", joined.join(" "));
            return ExitCode::from(2);
        }
    };
    // A signal that ends a command while it writes a file removes the partial file; the
    // drive in the terminal instead saves itself on these signals (a scripted drive is
    // watched as any other command). Without the watcher (it could not be started) the
    // command still runs, as before.
    if !matches!(&cli.command, Command::Highway(args) if args.plays()) {
        let _ = apprentice::output::remove_temporaries_on_signals();
    }
    let result = match cli.command {
        Command::Solve(args) => solve(&args),
        Command::Gridworld(args) => gridworld(&args),
        Command::Sample(args) => sample(&args),
        Command::Learn(args) => learn(&args),
        Command::Highway(args) => highway::run(&args),
    };
    let say = |message: &str| note!("error: {}", one_line(message));
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(Failure::Input(message)) => {
            say(&message);
            ExitCode::from(2)
        }
        Err(Failure::Internal(message)) => {
            say(&message);
            ExitCode::from(1)
        }
        Err(Failure::Signal(signal)) => ExitCode::from(u8::try_from(128 + signal).unwrap_or(1)),
    }
}

/// A message on one line: control characters echoed from a file are escaped.
fn one_line(message: &str) -> String {
    message.chars().flat_map(|c| if c.is_control() { c.escape_default().collect() } else { vec![c] }).collect()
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

/// The weights of `--weights`, else the MDP file's `reward_weights`; `hint` says what
/// to do without either.
fn weights(file: &MdpFile, mdp_path: &Path, weights: Option<&Path>, hint: &str) -> Result<Vec<f64>, Failure> {
    match weights {
        Some(path) => Ok(format::read_weights(path, file.features.n_features())?),
        None => file
            .reward_weights
            .clone()
            .ok_or_else(|| Failure::Input(format!("{}: no reward_weights in the file; {hint}", mdp_path.display()))),
    }
}

/// The reward `w . phi`, refused as bad input when its values `max |R| / (1 - gamma)`
/// would overflow (weights of `1e308`), before a planner meets it; `source` is the file
/// the weights came from, named in the message.
fn reward(
    mdp: &mdp_core::TabularMdp,
    features: &mdp_core::Features,
    w: &[f64],
    source: &Path,
) -> Result<mdp_core::Reward, Failure> {
    let reward = features.reward(w).map_err(input)?;
    let scale = reward.max_abs();
    if !(scale / (1.0 - mdp.gamma())).is_finite() {
        return Err(input(format!(
            "{}: the reward weights give max |R| = {scale:e}, whose values max |R| / (1 - gamma) overflow",
            source.display()
        )));
    }
    Ok(reward)
}

/// What `solve` and `sample` say without weights.
const PASS_WEIGHTS: &str = "pass --weights FILE";

fn solve(args: &SolveArgs) -> Result<(), Failure> {
    let file = format::read_mdp(&args.mdp)?;
    let w = weights(&file, &args.mdp, args.weights.as_deref(), PASS_WEIGHTS)?;
    let reward = reward(&file.mdp, &file.features, &w, args.weights.as_deref().unwrap_or(&args.mdp))?;
    let plan = solvers::optimal_plan(&file.mdp, &reward).map_err(internal)?;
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
            "states {}, actions {}, discount {}\nobjective sum_s D(s) V*(s) = {}\n\
             suboptimality bound {:e} ({} improvement steps)\nstates per action {counts:?}; --json prints every value and action\n",
            mdp.n_states(),
            mdp.n_actions(),
            mdp.gamma(),
            format::shown(objective),
            plan.suboptimality,
            plan.iterations,
        );
        print(summary.as_bytes())
    }
}

/// Bytes a gridworld takes per state in `apprentice gridworld` (the MDP and the JSON text
/// it writes), at least: 1297 were measured with --sparse-features at 512 x 512 and at
/// 1024 x 1024 (peaks of 332 MB and 1.33 GB, `/usr/bin/time -v`, 2026-12-15). The
/// dense form needs [`GRIDWORLD_BYTES_PER_DENSE_VALUE`] more per feature value. The
/// bounds are below what was measured, so that a size that fits is not refused; a
/// bound of half the measured figure let `--size 2048 --sparse-features` under `ulimit
/// -v 3000000` pass and abort on an allocation (a black-box review).
const GRIDWORLD_BYTES_PER_STATE: f64 = 1200.0;

/// [`GRIDWORLD_BYTES_PER_STATE`] for `--slip 0`, where each action has one successor
/// instead of four: 649 measured with --sparse-features at 512 x 512, and 617 with 4
/// dense features (a review found the bound for slip refused `--size 1024 --slip 0
/// --sparse-features` under `ulimit -v 1000000`, which fits).
const GRIDWORLD_BYTES_PER_STATE_WITHOUT_SLIP: f64 = 560.0;

/// Bytes a dense feature value adds to [`GRIDWORLD_BYTES_PER_STATE`], at least: 10.8
/// measured at 256 x 256 (256 features per state, peak 260 MB).
const GRIDWORLD_BYTES_PER_DENSE_VALUE: f64 = 8.0;

/// Bytes `apprentice sample` takes per step and per trajectory (the trajectories and
/// the JSON text), at least: 21-23 per step measured with trajectories of 100 to 10^7
/// steps, and 184 in all per trajectory of one step (peak 1.80 GB for 10^7 of them,
/// `/usr/bin/time -v`, 2026-12-15).
const SAMPLE_BYTES_PER_STEP: f64 = 18.0;
const SAMPLE_BYTES_PER_TRAJECTORY: f64 = 150.0;

/// Refuses work that needs more memory than this machine has in all, saying what needs
/// it, instead of letting an allocation abort the process. Where the machine's memory
/// cannot be read, nothing is refused.
fn check_memory(needed: f64, what: impl FnOnce() -> String) -> Result<(), Failure> {
    match apprentice::memory::available() {
        Some(total) if needed > total => Err(input(format!(
            "{} needs at least {:.1} GB, more than the {:.1} GB of memory this process may use",
            what(),
            needed / 1e9,
            total / 1e9
        ))),
        _ => Ok(()),
    }
}

fn gridworld(args: &GridworldArgs) -> Result<(), Failure> {
    if let Some(out) = &args.out {
        apprentice::output::check_writable(out).map_err(input)?;
    }
    let config = envs_gridworld::GridworldConfig {
        size: args.size,
        macrocell: args.macrocell,
        slip: args.slip,
        gamma: args.discount,
        ..Default::default()
    };
    config.validate().map_err(|e| match e {
        // Named by the flag, as the other commands name theirs.
        envs_gridworld::GridworldError::Config { name, value, why } => {
            let flag = match name {
                "gamma" => "--discount",
                "slip" => "--slip",
                "size" => "--size",
                "macrocell" => "--macrocell",
                other => other,
            };
            input(format!("{flag} {} is invalid: {why}", format::shown(value)))
        }
        e => input(e),
    })?;
    format::check_discount("--discount", config.gamma).map_err(input)?;
    let dense_values = (config.size * config.size).saturating_mul(config.n_macrocells());
    if !args.sparse_features && dense_values > format::DENSE_FEATURES_MAX {
        return Err(input(format!(
            "--size {} --macrocell {} makes {} states x {} features = {dense_values} dense feature values \
             (more than {}); pass --sparse-features to write the sparse form",
            config.size,
            config.macrocell,
            config.size * config.size,
            config.n_macrocells(),
            format::DENSE_FEATURES_MAX,
        )));
    }
    let states = (config.size * config.size) as f64;
    let dense = if args.sparse_features { 0.0 } else { GRIDWORLD_BYTES_PER_DENSE_VALUE * config.n_macrocells() as f64 };
    let per_state = if config.slip == 0.0 { GRIDWORLD_BYTES_PER_STATE_WITHOUT_SLIP } else { GRIDWORLD_BYTES_PER_STATE };
    check_memory((per_state + dense) * states, || {
        format!("--size {}: the gridworld of {} states", config.size, config.size * config.size)
    })?;
    let world = envs_gridworld::Gridworld::new(&config, args.seed).map_err(input)?;
    let (mdp, features, w) = (world.mdp(), world.features(), Some(world.true_weights()));
    let json = if args.sparse_features {
        format::mdp_to_json_sparse(mdp, features, w)
    } else {
        format::mdp_to_json(mdp, features, w)
    };
    let bytes = format::mdp_json_bytes(&json);
    match &args.out {
        Some(path) => write_atomically(path, &bytes).map_err(|e| input(format!("{}: {e}", path.display()))),
        None => print(&bytes),
    }
}

/// The default trajectory length: footnote 4's horizon `H_epsilon = ceil(log_gamma(epsilon
/// (1 - gamma)))` for `learn`'s default `epsilon` (0.1), so that truncation changes `mu`
/// by at most that `epsilon` (688 steps at `gamma = 0.99`). A shorter default would put
/// `learn`'s default stopping rule out of reach with indicator features (see
/// `experiments::fig4::default_horizon`).
fn default_horizon(gamma: f64) -> usize {
    mdp_core::epsilon_horizon(gamma, irl::Config::default().epsilon).expect("gamma was validated")
}

/// Most steps `apprentice sample` writes, over all its trajectories.
const MAX_SAMPLE_STEPS: usize = 100_000_000;

fn sample(args: &SampleArgs) -> Result<(), Failure> {
    use rand::SeedableRng;
    if args.trajectories == 0 {
        return Err(input("--trajectories must be at least 1"));
    }
    if args.horizon == Some(0) {
        return Err(input("--horizon must be at least 1"));
    }
    apprentice::output::check_writable(&args.out).map_err(input)?;
    apprentice::output::check_not_input(&args.out, "--out", &args.mdp, "--mdp").map_err(input)?;
    if let Some(weights) = &args.weights {
        apprentice::output::check_not_input(&args.out, "--out", weights, "--weights").map_err(input)?;
    }
    let file = format::read_mdp(&args.mdp)?;
    let horizon = args.horizon.unwrap_or_else(|| default_horizon(file.mdp.gamma()));
    let steps = match args.trajectories.checked_mul(horizon) {
        Some(steps) if steps <= MAX_SAMPLE_STEPS => steps,
        _ => {
            let default = if args.horizon.is_none() { " (the default for this discount)" } else { "" };
            return Err(input(format!(
                "--trajectories {} x --horizon {horizon}{default} is more than the {MAX_SAMPLE_STEPS} steps that sample writes at most",
                args.trajectories
            )));
        }
    };
    let needed = SAMPLE_BYTES_PER_STEP * steps as f64 + SAMPLE_BYTES_PER_TRAJECTORY * args.trajectories as f64;
    check_memory(needed, || format!("--trajectories {} x --horizon {horizon}: {steps} steps", args.trajectories))?;
    let w = weights(&file, &args.mdp, args.weights.as_deref(), PASS_WEIGHTS)?;
    let reward = reward(&file.mdp, &file.features, &w, args.weights.as_deref().unwrap_or(&args.mdp))?;
    let plan = solvers::optimal_plan(&file.mdp, &reward).map_err(internal)?;
    let mut rng = rand::rngs::StdRng::seed_from_u64(args.seed);
    let trajectories = mdp_core::sample_trajectories(&file.mdp, &plan.policy, args.trajectories, horizon, &mut rng);
    let count = trajectories.len();
    let bytes = serde_json::to_vec(&format::demos_to_json(trajectories)).map_err(internal)?;
    write_atomically(&args.out, &bytes).map_err(|e| input(format!("{}: {e}", args.out.display())))?;
    note!("wrote {count} trajectories of {horizon} steps to {}", args.out.display());
    Ok(())
}

fn learn(args: &LearnArgs) -> Result<(), Failure> {
    if !(args.epsilon.is_finite() && args.epsilon >= 0.0) {
        return Err(input(format!(
            "--epsilon {} is invalid: expected a finite non-negative number",
            format::shown(args.epsilon)
        )));
    }
    if !(args.planner_tolerance.is_finite() && args.planner_tolerance > 0.0) {
        return Err(input(format!(
            "--planner-tolerance {} is invalid: expected a finite positive number",
            format::shown(args.planner_tolerance)
        )));
    }
    if let MethodArg::Mwal = args.method {
        if args.epsilon <= 0.0 {
            return Err(input("--epsilon must be positive for mwal"));
        }
        if !(1..=irl::MWAL_MAX_ITERATIONS).contains(&args.max_iterations) {
            return Err(input(format!(
                "--max-iterations {} is invalid for mwal: its number of rounds T must be from 1 to {}",
                args.max_iterations,
                irl::MWAL_MAX_ITERATIONS
            )));
        }
    }
    if args.complement_features && !matches!(args.method, MethodArg::Lpal | MethodArg::Mwal) {
        return Err(input(
            "--complement-features is for --method lpal and mwal, whose weights lie in the simplex; \
             the other methods take signed weights as they are",
        ));
    }
    let started = std::time::Instant::now();
    let file = format::read_mdp(&args.mdp)?;
    let mdp = &file.mdp;
    let complemented;
    let features = if args.complement_features {
        let f = &file.features;
        let rows = match f.kind() {
            mdp_core::FeatureKind::State => f.n_states(),
            mdp_core::FeatureKind::StateAction { n_actions } => f.n_states() * n_actions,
        };
        let values = rows as f64 * 2.0 * f.n_features() as f64;
        check_memory(8.0 * values, || {
            format!("{}: --complement-features makes {values} dense feature values", args.mdp.display())
        })?;
        complemented = irl::with_complements(f).map_err(internal)?;
        &complemented
    } else {
        &file.features
    };
    let k = features.n_features();
    let (least, why) = least_bytes_per_feature(args);
    check_memory(least * k as f64, || format!("{}: learning with n_features = {k} ({why})", args.mdp.display()))?;
    let mu_expert = match &args.demos {
        Some(path) => {
            // Their optional `features` field has the file's features, not the complements.
            let trajectories = format::read_demos(path, mdp.n_states(), mdp.n_actions(), file.features.n_features())?;
            irl::mu_expert_empirical(mdp, features, &trajectories).map_err(input)?
        }
        None => {
            let w = weights(&file, &args.mdp, None, "--exact-expert plans for them; learn from --demos FILE instead")?;
            let plan = solvers::optimal_plan(mdp, &reward(mdp, &file.features, &w, &args.mdp)?).map_err(internal)?;
            irl::mu_expert_exact(mdp, features, &plan.policy).map_err(internal)?
        }
    };
    let report = match args.method {
        MethodArg::Projection | MethodArg::MaxMargin => learn_paper(args, mdp, features, &mu_expert, started)?,
        MethodArg::Lpal | MethodArg::Mwal | MethodArg::Maxent => learn_beyond(args, mdp, features, &mu_expert)?,
    };
    let scale = 1.0 - mdp.gamma();
    if args.json {
        // Serialised straight from the report: a `serde_json::Value` tree holds about 32
        // bytes per number (MWAL's 100 rounds of 100,000 features peaked at 1.69 GB
        // through one, at 0.44 GB now, and at 0.17 GB without --json).
        let mut bytes = serde_json::to_vec(&LearnJson::new(&report, &mu_expert)).map_err(internal)?;
        bytes.push(b'\n');
        print(&bytes)
    } else {
        let used = report.weights.iter().filter(|w| **w > 0.0).count();
        let final_t = report.iterations.last().map_or(f64::NAN, |it| it.0);
        let summary = format!(
            "{}: {} ({:.2} s)\n\
             final t = {:.6e} ((1 - gamma) t = {:.6e})\n\
             mixture of {used} of {} policies at distance {:.6e} ((1 - gamma) distance = {:.6e}) from mu_E\n",
            report.method,
            report.stopped,
            started.elapsed().as_secs_f64(),
            final_t,
            scale * final_t,
            report.policies.len(),
            report.distance,
            scale * report.distance,
        );
        print(summary.as_bytes())
    }
}

/// The least memory `args.method` needs per feature, and why, so that `learn` refuses a
/// run that cannot fit at all (a 147-byte file declaring `n_features = 1e8` was killed
/// by the kernel's OOM killer in LPAL). Each bound is what the method holds whatever
/// its number of iterations (a run may converge long before `--max-iterations`, so
/// each further iteration's 16 bytes per feature are not counted) or, for MWAL, which
/// always runs its `T` rounds, what those rounds keep. The measured figures are peaks
/// of `/usr/bin/time -v` on a 2-state MDP with 10^6 features, 2026-12-15.
fn least_bytes_per_feature(args: &LearnArgs) -> (f64, String) {
    const FIRST: &str = "8 bytes per feature for each of mu_E, mu and w";
    match args.method {
        MethodArg::Projection | MethodArg::Maxent => (24.0, FIRST.to_owned()),
        // Clarabel's cone program over mu^(0) alone: 1003 bytes per feature measured.
        MethodArg::MaxMargin => (900.0, "at least 900 bytes per feature for the cone program of Eq. 10-12".to_owned()),
        // Clarabel's linear program, a row per feature: 524 bytes per feature measured.
        MethodArg::Lpal => (450.0, "at least 450 bytes per feature for the linear program".to_owned()),
        // Each round's w and mu: 1661 bytes per feature measured for T = 100.
        MethodArg::Mwal => {
            let t = args.max_iterations;
            (24.0 + 16.0 * t as f64, format!("{FIRST}, and 16 bytes per feature for each of its {t} rounds"))
        }
    }
}

/// What `learn` prints, whatever the method.
struct LearnReport {
    method: &'static str,
    converged: bool,
    /// How the run ended, in words.
    stopped: String,
    /// `(t, w, mu)` per entry of the history.
    iterations: Vec<(f64, Vec<f64>, Vec<f64>)>,
    policies: Vec<mdp_core::Policy>,
    /// Mixture weights aligned with `policies`.
    weights: Vec<f64>,
    point: Vec<f64>,
    distance: f64,
}

/// The paper's methods (Sec. 3, 3.1), with a progress line per policy.
fn learn_paper(
    args: &LearnArgs,
    mdp: &mdp_core::TabularMdp,
    features: &mdp_core::Features,
    mu_expert: &[f64],
    started: std::time::Instant,
) -> Result<LearnReport, Failure> {
    let (method, name) = match args.method {
        MethodArg::MaxMargin => (irl::Method::MaxMargin, "max-margin"),
        _ => (irl::Method::Projection, "projection"),
    };
    let config = irl::Config { method, epsilon: args.epsilon, max_iterations: args.max_iterations, seed: args.seed };
    let scale = 1.0 - mdp.gamma();
    let quiet = args.json;
    let mut index = 0;
    let mut on_iteration = |it: &irl::Iteration| {
        index += 1;
        if !quiet {
            note!(
                "policy {:>3}: t = {:.6e}  (1 - gamma) t = {:.6e}  elapsed {:.2} s",
                index - 1,
                it.t,
                scale * it.t,
                started.elapsed().as_secs_f64()
            );
        }
    };
    let planner = planner(args);
    let outcome = irl::apprenticeship_observed(mdp, features, mu_expert, &planner, &config, &mut on_iteration)
        .map_err(internal)?;
    let mixture = outcome.mixture().map_err(internal)?;
    let calls = outcome.iterations.len() - 1;
    let stopped = match outcome.termination {
        irl::Termination::Converged => format!("converged (t <= epsilon) after {calls} planner calls"),
        irl::Termination::NoImprovement => {
            format!("stopped after {calls} planner calls, no new policy improving along w")
        }
        irl::Termination::MaxIterations => format!("stopped after {calls} planner calls (--max-iterations)"),
    };
    let converged = outcome.converged();
    // Moved into the report, not copied.
    let (iterations, policies) = outcome.iterations.into_iter().map(|it| ((it.t, it.w, it.mu), it.policy)).unzip();
    Ok(LearnReport {
        method: name,
        converged,
        stopped,
        iterations,
        policies,
        weights: mixture.weights,
        point: mixture.point,
        distance: mixture.distance,
    })
}

/// The inner planner of projection, max-margin and MWAL.
fn planner(args: &LearnArgs) -> solvers::ValueIteration {
    solvers::ValueIteration { tolerance: args.planner_tolerance, ..Default::default() }
}

/// The methods beyond the paper: LPAL, MWAL (`--max-iterations` is its `T`, `--epsilon`
/// its accuracy) and MaxEnt (`--epsilon` is its gradient tolerance).
fn learn_beyond(
    args: &LearnArgs,
    mdp: &mdp_core::TabularMdp,
    features: &mdp_core::Features,
    mu_expert: &[f64],
) -> Result<LearnReport, Failure> {
    let outcome = match args.method {
        MethodArg::Lpal => irl::lpal(mdp, features, mu_expert, &irl::LpalConfig::default()),
        MethodArg::Mwal => {
            let config = irl::MwalConfig { epsilon: args.epsilon, iterations: Some(args.max_iterations) };
            irl::mwal(mdp, features, mu_expert, &planner(args), &config)
        }
        _ => {
            let config = irl::MaxEntConfig {
                tolerance: args.epsilon,
                max_iterations: args.max_iterations,
                ..irl::MaxEntConfig::default()
            };
            irl::maxent(mdp, features, mu_expert, &config)
        }
    }
    .map_err(internal)?;
    // What `outcome.iterations` counts (not the entries of the history).
    let unit = match args.method {
        MethodArg::Lpal => "interior-point iterations",
        MethodArg::Mwal => "rounds",
        _ => "gradient steps",
    };
    Ok(LearnReport {
        method: outcome.method.name(),
        converged: outcome.converged,
        stopped: format!(
            "{} after {} {unit}",
            if outcome.converged { "converged" } else { "stopped" },
            outcome.iterations
        ),
        point: outcome.point(),
        distance: outcome.distance(),
        iterations: outcome.history.into_iter().map(|h| (h.t, h.w, h.mu)).collect(),
        weights: outcome.weights,
        policies: outcome.policies,
    })
}

/// `learn --json`'s object (docs/formats.md), its keys in alphabetical order at every
/// level, as `serde_json` orders a map.
#[derive(serde::Serialize)]
struct LearnJson<'a> {
    converged: bool,
    distance: f64,
    expert_feature_expectations: &'a [f64],
    iterations: Vec<IterationJson<'a>>,
    method: &'static str,
    mixture: MixtureJson<'a>,
    policies: Vec<PolicyJson<'a>>,
}

#[derive(serde::Serialize)]
struct IterationJson<'a> {
    mu: &'a [f64],
    t: f64,
    w: &'a [f64],
}

#[derive(serde::Serialize)]
struct MixtureJson<'a> {
    feature_expectations: &'a [f64],
    weights: &'a [f64],
}

impl<'a> LearnJson<'a> {
    fn new(report: &'a LearnReport, mu_expert: &'a [f64]) -> Self {
        Self {
            converged: report.converged,
            distance: report.distance,
            expert_feature_expectations: mu_expert,
            iterations: report.iterations.iter().map(|(t, w, mu)| IterationJson { mu, t: *t, w }).collect(),
            method: report.method,
            mixture: MixtureJson { feature_expectations: &report.point, weights: &report.weights },
            policies: report.policies.iter().map(PolicyJson).collect(),
        }
    }
}

/// A policy as JSON: action indices if deterministic, else one probability row per state.
struct PolicyJson<'a>(&'a mdp_core::Policy);

impl serde::Serialize for PolicyJson<'_> {
    fn serialize<S: serde::Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        use serde::ser::SerializeSeq;
        let policy = self.0;
        if let Some(actions) = policy.as_deterministic() {
            return actions.serialize(serializer);
        }
        let mut rows = serializer.serialize_seq(Some(policy.n_states()))?;
        for s in 0..policy.n_states() {
            let row: Vec<f64> = (0..policy.n_actions()).map(|a| policy.probability(s, a)).collect();
            rows.serialize_element(&row)?;
        }
        rows.end()
    }
}
