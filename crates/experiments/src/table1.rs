//! Table 1: the five driving styles of Sec. 5.2, demonstrated and learned.
//!
//! For each style, its scripted driver ([`envs_highway::Style`]) drives one
//! demonstration of [`Table1Config::samples`] ticks (1200, 2 minutes at 10 Hz) in the
//! simulator from seed [`run_seed`]`(seed, style index)`. Its feature expectations
//! `mu_hat_E` (Eq. 5, the MDP's discount) are matched by the projection method
//! (Sec. 3.1) for [`Table1Config::iterations`] planner calls (30, as in the paper),
//! planning on the exact discretised MDP ([`envs_highway::HighwayMdp`]) by value
//! iteration. Then one output is picked ([`pick`]) and its feature expectations are
//! estimated by Monte Carlo in the simulator ([`monte_carlo`]).
//!
//! # The pick
//! The paper chose a policy "by inspection", picking one "with acceptable
//! performance" (Sec. 3). Automated: among the returned policies `pi^(0..=n)`, the one
//! whose exact `(1 - gamma) mu^(i)` is closest to `(1 - gamma) mu_hat_E` in the
//! largest deviation over all 15 features (L-infinity), if that deviation is
//! acceptable, at most [`ACCEPTABLE_GAP`]; otherwise the algorithm's own output, the
//! mixture of Sec. 3 (the closest point of the convex hull, at most `k + 1`
//! policies). A single policy is preferred because it is one driver with one reward,
//! as in the paper's table. The weights shown are the `w^(i)` the picked policy was
//! planned for (for a mixture, those of its heaviest component), scaled to
//! `||w||_2 = 1` (the direction the planner is given).
//!
//! Table 1's numbers are feature expectations scaled by `1 - gamma`, so each is a
//! discounted fraction of time in `[0, 1]`, and the five lane features sum to 1.
//!
//! # The paper's `mu_hat_E` column
//! Every entry of the paper's `mu_hat_E` rows is within `5e-5` of a multiple of
//! `1/1200` (`0.1325 = 159/1200`, `0.4667 = 560/1200`, ...; docs/highway.md): most
//! likely the plain, undiscounted fraction of the demonstration's 1200 ticks, not Eq.
//! 5's discounted sum. Ours learns from Eq. 5, as the paper's method says, so each row
//! also carries that plain fraction of its demonstration ([`Table1Row::expert_share`]),
//! the number to set beside the paper's column. The paper's learned rows are not such
//! multiples (they are Monte Carlo estimates) and say nothing of their discounting.
//!
//! # Example
//! One style on a smaller road (3 car lengths ahead, 1 behind: 8,125 states), with
//! fewer iterations and drives than the paper's scale ([`Table1Config::paper`]):
//!
//! ```
//! use envs_highway::{HighwayConfig, Style};
//! use experiments::table1::{self, Table1Config};
//!
//! let highway = HighwayConfig { view_ahead: 3, view_behind: 1, ..HighwayConfig::default() };
//! let config = Table1Config { highway, samples: 600, iterations: 6, rollouts: 200, horizon: 459, seed: 9 };
//! let world = table1::world(&config)?;
//! let run = table1::run(&world, &config, Style::RightLaneNice)?;
//! let row = &run.row;
//! // The lanes' shares of the demonstration's ticks sum to 1; its discounted,
//! // (1 - gamma)-scaled mu_hat_E to 1 - 0.99^600 (Eq. 5 over 600 ticks).
//! let shares: f64 = row.expert_share.values()[1..].iter().sum();
//! let discounted: f64 = row.expert.values()[1..].iter().sum();
//! assert!((shares - 1.0).abs() < 1e-12 && (discounted - (1.0 - 0.99f64.powi(600))).abs() < 1e-9);
//! println!("{}: {} within {:.3} of the demonstration", row.style, row.pick, row.expert.max_gap(&row.learned));
//! # Ok::<(), experiments::ExperimentError>(())
//! ```

use envs_highway::{Highway, HighwayConfig, HighwayMdp, Lane, Style};
use irl::{Iteration, Method, Outcome};
use mdp_core::{Policy, Trajectory};
use rand::rngs::StdRng;
use rand::{RngExt, SeedableRng};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::{ExperimentError, Result, run_seed};

/// The largest deviation of a single policy's `(1 - gamma) mu` from the
/// demonstration's, over all 15 features, that the [`pick`] accepts (0.05, the goal
/// of Table 1's reproduction).
pub const ACCEPTABLE_GAP: f64 = 0.05;

/// The most of the discounted weight, `gamma^horizon`, that a Monte Carlo drive may
/// leave out (0.05, [`ACCEPTABLE_GAP`]: a larger truncation would bias the column by
/// more than the gap the table accepts).
pub const MAX_TRUNCATION: f64 = ACCEPTABLE_GAP;

/// The parameters of Table 1.
#[derive(Debug, Clone, PartialEq)]
pub struct Table1Config {
    /// The simulator (its defaults).
    pub highway: HighwayConfig,
    /// Ticks per demonstration (1200: the paper's 2 minutes at 10 Hz).
    pub samples: usize,
    /// Planner calls of the learning loop (30, as in the paper).
    pub iterations: usize,
    /// Monte Carlo drives for `mu(pi~)` (2000).
    pub rollouts: usize,
    /// Ticks per Monte Carlo drive (`ceil(log_gamma 1e-3)`, 688 at `gamma = 0.99`:
    /// truncation changes `(1 - gamma) mu` by at most 1e-3). It does not follow a
    /// `gamma` changed afterwards: [`Table1Config::validate`] refuses a horizon that
    /// leaves more than [`MAX_TRUNCATION`] of the discounted weight out.
    pub horizon: usize,
    /// Base seed.
    pub seed: u64,
}

impl Table1Config {
    /// The paper's scale: 1200 samples, 30 iterations; 2000 Monte Carlo drives.
    pub fn paper() -> Self {
        let highway = HighwayConfig::default();
        let horizon = mdp_core::epsilon_horizon(highway.gamma, 1e-3 / (1.0 - highway.gamma)).expect("valid gamma");
        Self { highway, samples: 1200, iterations: 30, rollouts: 2000, horizon, seed: 2004 }
    }

    /// A small version for CI: the same simulator and demonstrations, 10 iterations,
    /// 300 Monte Carlo drives.
    pub fn quick() -> Self {
        Self { iterations: 10, rollouts: 300, ..Self::paper() }
    }

    /// Checks the fields.
    pub fn validate(&self) -> Result<()> {
        self.highway.validate()?;
        for (name, value) in [("samples", self.samples), ("rollouts", self.rollouts), ("horizon", self.horizon)] {
            if value == 0 {
                return Err(ExperimentError::Config(format!("table1: {name} must be at least 1")));
            }
        }
        let gamma = self.highway.gamma;
        let left_out = gamma.powf(self.horizon as f64);
        if left_out > MAX_TRUNCATION {
            let needed = (MAX_TRUNCATION.ln() / gamma.ln()).ceil();
            return Err(ExperimentError::Config(format!(
                "table1: horizon {} leaves {left_out:.3} of the discounted weight out at gamma {gamma} (at most \
                 {MAX_TRUNCATION}: at least {needed} ticks)",
                self.horizon
            )));
        }
        Ok(())
    }
}

/// The six features of Table 1, in its order, as `(1 - gamma)`-scaled values.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Columns {
    /// Distance 0 to the closest car in our lane.
    pub collision: f64,
    /// On the left shoulder.
    #[serde(rename = "offroad-left")]
    pub offroad_left: f64,
    /// In the left lane.
    #[serde(rename = "left-lane")]
    pub left_lane: f64,
    /// In the middle lane.
    #[serde(rename = "middle-lane")]
    pub middle_lane: f64,
    /// In the right lane.
    #[serde(rename = "right-lane")]
    pub right_lane: f64,
    /// On the right shoulder.
    #[serde(rename = "offroad-right")]
    pub offroad_right: f64,
}

/// Table 1's column names, in order.
pub const COLUMNS: [&str; 6] = ["collision", "offroad-left", "left-lane", "middle-lane", "right-lane", "offroad-right"];

impl Columns {
    /// The six of a 15-feature vector (already scaled as wanted).
    pub fn of(config: &HighwayConfig, phi: &[f64]) -> Self {
        let lane = |l: Lane| phi[l.index()];
        Self {
            collision: phi[config.collision_feature()],
            offroad_left: lane(Lane::OffroadLeft),
            left_lane: lane(Lane::Left),
            middle_lane: lane(Lane::Middle),
            right_lane: lane(Lane::Right),
            offroad_right: lane(Lane::OffroadRight),
        }
    }

    /// The values in [`COLUMNS`] order.
    pub fn values(&self) -> [f64; 6] {
        [self.collision, self.offroad_left, self.left_lane, self.middle_lane, self.right_lane, self.offroad_right]
    }

    /// The largest absolute difference to `other`.
    pub fn max_gap(&self, other: &Columns) -> f64 {
        self.values().iter().zip(other.values()).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max)
    }
}

/// What was picked from a learning run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum Pick {
    /// The returned policy `pi^(i)`.
    Policy(usize),
    /// The output mixture: `(i, lambda_i)` for its components.
    Mixture(Vec<(usize, f64)>),
}

impl Pick {
    /// `pi^(7)` or `mixture of pi^(3) 0.41, pi^(9) 0.59`.
    pub fn describe(&self) -> String {
        match self {
            Pick::Policy(i) => format!("pi^({i})"),
            Pick::Mixture(parts) => {
                // Two decimals, or two digits of a weight below 0.005 (which would show as 0.00).
                let weight = |l: f64| if l < 0.005 { format!("{l:.1e}") } else { format!("{l:.2}") };
                let parts: Vec<String> = parts.iter().map(|(i, l)| format!("pi^({i}) {}", weight(*l))).collect();
                format!("mixture of {}", parts.join(", "))
            }
        }
    }

    /// `(i, lambda_i)` of the components (one, with weight 1, for a single policy).
    pub fn components(&self) -> Vec<(usize, f64)> {
        match self {
            Pick::Policy(i) => vec![(*i, 1.0)],
            Pick::Mixture(parts) => parts.clone(),
        }
    }
}

/// One learning run from one demonstration.
#[derive(Debug, Clone)]
pub struct Learned {
    /// `mu_hat_E` (Eq. 5), unscaled, all 15 features.
    pub mu_expert: Vec<f64>,
    /// The run of the projection method.
    pub outcome: Outcome,
    /// The policy or mixture picked.
    pub pick: Pick,
    /// Its exact feature expectations on the MDP (Eq. 4), unscaled.
    pub mu_exact: Vec<f64>,
    /// Its feature expectations estimated in the simulator, unscaled.
    pub mu_monte_carlo: Vec<f64>,
    /// One standard error of each Monte Carlo estimate, unscaled.
    pub stderr_monte_carlo: Vec<f64>,
    /// The reward weights of the picked policy (heaviest component), `||w||_2 = 1`; all
    /// zeros if that is `pi^(0)`, which was drawn, not planned.
    pub weights: Vec<f64>,
    /// Seconds for learning (planner calls and exact evaluations).
    pub seconds_learning: f64,
    /// Seconds for the Monte Carlo estimate.
    pub seconds_monte_carlo: f64,
}

/// One row of Table 1, and what it came from.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Table1Row {
    /// The style's name ([`Style::name`]).
    pub style: String,
    /// `(1 - gamma) mu_hat_E` from the demonstration (Eq. 5): what the learner matches.
    pub expert: Columns,
    /// The demonstration's undiscounted fraction of ticks, `(1 / samples) sum_t
    /// phi(s_t)`: what the paper's `mu_hat_E` column appears to be (module docs).
    pub expert_share: Columns,
    /// `(1 - gamma) mu(pi~)` of the picked output, by Monte Carlo in the simulator.
    pub learned: Columns,
    /// The weights of the reward the picked policy was planned for (`||w||_2 = 1`
    /// over all 15; all zeros for `pi^(0)`, which was drawn, not planned).
    pub weights: Columns,
    /// The scripted driver's exact `(1 - gamma) mu` (Eq. 4 on the MDP): what the
    /// demonstration estimates.
    pub expert_exact: Columns,
    /// The picked output's exact `(1 - gamma) mu` on the MDP.
    pub learned_exact: Columns,
    /// The largest Monte Carlo standard error of `learned`.
    pub learned_stderr: f64,
    /// [`Pick::describe`].
    pub pick: String,
    /// `(1 - gamma) t` of the last iteration (15 features).
    pub final_distance: f64,
    /// Seconds: demonstration and learning, then Monte Carlo.
    pub seconds: [f64; 2],
}

/// A style's scripted demonstration of `samples` ticks from
/// `Highway::new(world.config(), seed)`: the states, the actions and, per tick, the
/// simulator's features.
pub fn demonstrate(world: &HighwayMdp, style: Style, samples: usize, seed: u64) -> Result<(Trajectory, Vec<Vec<f64>>)> {
    let mut sim = Highway::new(world.config(), seed)?;
    let mut states = Vec::with_capacity(samples);
    let mut actions = Vec::with_capacity(samples);
    let mut features = Vec::with_capacity(samples);
    for _ in 0..samples {
        states.push(world.space().encode(&sim)?);
        features.push(sim.features());
        let action = style.action(&sim);
        actions.push(action.index());
        sim.step(action);
    }
    Ok((Trajectory { states, actions: Some(actions) }, features))
}

/// The scripted driver of `style` as a policy of the MDP (the rules read nothing but
/// the state, so each state has one action).
pub fn style_policy(world: &HighwayMdp, style: Style) -> Result<Policy> {
    let space = world.space();
    let config = world.config();
    let actions = (0..space.n_states())
        .map(|s| {
            let sim = Highway::at(config, &space.state(s), 0)?;
            Ok(style.action(&sim).index())
        })
        .collect::<Result<Vec<usize>>>()?;
    Ok(Policy::deterministic(actions, Lane::ALL.len())?)
}

/// Learns from demonstrations' states: the projection method for `iterations`
/// planner calls, the [`pick`], and its Monte Carlo estimate.
pub fn learn(world: &HighwayMdp, demonstrations: &[Trajectory], config: &Table1Config) -> Result<Learned> {
    learn_observed(world, demonstrations, config, &mut |_| {})
}

/// [`learn`], calling `on_iteration` after each policy of the loop (for progress).
pub fn learn_observed(
    world: &HighwayMdp,
    demonstrations: &[Trajectory],
    config: &Table1Config,
    on_iteration: &mut dyn FnMut(&Iteration),
) -> Result<Learned> {
    config.validate()?;
    check_world(world, config)?;
    let started = std::time::Instant::now();
    let (mdp, features) = (world.mdp(), world.features());
    let mu_expert = irl::mu_expert_empirical(mdp, features, demonstrations)?;
    let planner = solvers::ValueIteration::default();
    let irl_config =
        irl::Config { method: Method::Projection, epsilon: 0.0, max_iterations: config.iterations, seed: config.seed };
    let outcome = irl::apprenticeship_observed(mdp, features, &mu_expert, &planner, &irl_config, on_iteration)?;
    let pick = pick(&outcome, mdp.gamma())?;
    let components = pick.components();
    let scale = 1.0 - mdp.gamma();
    let mut mu_exact = vec![0.0; features.n_features()];
    for &(i, lambda) in &components {
        mu_exact.iter_mut().zip(&outcome.iterations[i].mu).for_each(|(m, x)| *m += lambda * x);
    }
    let w = &outcome.iterations[heaviest(&components)].w;
    let norm = w.iter().map(|x| x * x).sum::<f64>().sqrt();
    let weights = w.iter().map(|x| if norm > 0.0 { x / norm } else { 0.0 }).collect();
    let seconds_learning = started.elapsed().as_secs_f64();
    let started = std::time::Instant::now();
    let policies: Vec<(&Policy, f64)> = components.iter().map(|&(i, l)| (&outcome.iterations[i].policy, l)).collect();
    let (mean, stderr) =
        monte_carlo(world, &policies, config.rollouts, config.horizon, run_seed(config.seed, 1 << 20))?;
    let unscale = |v: Vec<f64>| v.into_iter().map(|x| x / scale).collect::<Vec<f64>>();
    Ok(Learned {
        mu_expert,
        outcome,
        pick,
        mu_exact,
        mu_monte_carlo: unscale(mean),
        stderr_monte_carlo: unscale(stderr),
        weights,
        seconds_learning,
        seconds_monte_carlo: started.elapsed().as_secs_f64(),
    })
}

/// `world` must be the MDP of `config.highway`.
fn check_world(world: &HighwayMdp, config: &Table1Config) -> Result<()> {
    if *world.config() != config.highway {
        return Err(ExperimentError::Config(
            "table1: the world was built from another highway config than config.highway".into(),
        ));
    }
    Ok(())
}

/// The index of the component with the largest weight (the first on ties).
fn heaviest(components: &[(usize, f64)]) -> usize {
    components.iter().fold((0, f64::NEG_INFINITY), |b, &(i, l)| if l > b.1 { (i, l) } else { b }).0
}

/// The pick rule of the module docs.
pub fn pick(outcome: &Outcome, gamma: f64) -> Result<Pick> {
    if !(0.0..1.0).contains(&gamma) {
        return Err(ExperimentError::Config(format!("table1: pick with gamma {gamma}: expected [0, 1)")));
    }
    let scale = 1.0 - gamma;
    let gap = |mu: &[f64]| mu.iter().zip(&outcome.mu_expert).map(|(a, b)| scale * (a - b).abs()).fold(0.0, f64::max);
    let (best, best_gap) = outcome
        .iterations
        .iter()
        .enumerate()
        .map(|(i, it)| (i, gap(&it.mu)))
        .fold((0, f64::INFINITY), |b, (i, g)| if g < b.1 { (i, g) } else { b });
    if best_gap <= ACCEPTABLE_GAP {
        return Ok(Pick::Policy(best));
    }
    let mixture = outcome.mixture()?;
    Ok(Pick::Mixture(mixture.weights.iter().enumerate().filter(|(_, l)| **l > 0.0).map(|(i, &l)| (i, l)).collect()))
}

/// `(1 - gamma) mu` of a mixture (component `i` with probability `lambda_i` per drive)
/// by `rollouts` drives of `horizon` ticks in the simulator: the mean and one standard
/// error per feature. Drive `r` uses seed [`run_seed`]`(seed, r)`; the result does not
/// depend on the number of threads.
pub fn monte_carlo(
    world: &HighwayMdp,
    mixture: &[(&Policy, f64)],
    rollouts: usize,
    horizon: usize,
    seed: u64,
) -> Result<(Vec<f64>, Vec<f64>)> {
    let (config, space) = (world.config(), world.space());
    check_mixture(world, mixture)?;
    if rollouts == 0 || horizon == 0 {
        return Err(ExperimentError::Config(format!(
            "monte_carlo: {rollouts} rollouts of {horizon} ticks: both must be at least 1"
        )));
    }
    let k = config.n_features();
    let gamma = config.gamma;
    let drives: Vec<Vec<f64>> = (0..rollouts)
        .into_par_iter()
        .map(|r| {
            let seed = run_seed(seed, r as u64);
            let mut coin = StdRng::seed_from_u64(seed ^ 0x5bd1_e995);
            let u: f64 = coin.random();
            let mut acc = 0.0;
            let policy = mixture
                .iter()
                .find(|(_, l)| {
                    acc += l;
                    u < acc
                })
                .unwrap_or(&mixture[mixture.len() - 1])
                .0;
            let mut sim = Highway::new(config, seed)?;
            let mut sum = vec![0.0; k];
            let mut discount = 1.0 - gamma;
            for _ in 0..horizon {
                let s = space.encode(&sim)?;
                sum.iter_mut().zip(sim.features()).for_each(|(a, f)| *a += discount * f);
                discount *= gamma;
                sim.step(Lane::ALL[policy.sample_action(s, &mut coin)]);
            }
            Ok(sum)
        })
        .collect::<Result<_>>()?;
    let n = rollouts as f64;
    let mean: Vec<f64> = (0..k).map(|j| drives.iter().map(|d| d[j]).sum::<f64>() / n).collect();
    let stderr = (0..k)
        .map(|j| {
            if rollouts < 2 {
                return 0.0;
            }
            let var = drives.iter().map(|d| (d[j] - mean[j]).powi(2)).sum::<f64>() / (n - 1.0);
            (var / n).sqrt()
        })
        .collect();
    Ok((mean, stderr))
}

/// A mixture to drive: at least one policy, each of the world's states and five
/// actions, with weights that are a probability distribution.
fn check_mixture(world: &HighwayMdp, mixture: &[(&Policy, f64)]) -> Result<()> {
    if mixture.is_empty() {
        return Err(ExperimentError::Config("a mixture needs at least one policy".into()));
    }
    for (i, (policy, _)) in mixture.iter().enumerate() {
        check_policy(world, policy).map_err(|e| ExperimentError::Config(format!("mixture component {i}: {e}")))?;
    }
    let weights: Vec<f64> = mixture.iter().map(|(_, l)| *l).collect();
    let sum: f64 = weights.iter().sum();
    if weights.iter().any(|l| !(l.is_finite() && *l >= 0.0)) || (sum - 1.0).abs() > 1e-9 {
        return Err(ExperimentError::Config(format!(
            "the mixture's weights {weights:?} are not a probability distribution"
        )));
    }
    Ok(())
}

/// A policy of `world`: one row per state, one probability per lane.
fn check_policy(world: &HighwayMdp, policy: &Policy) -> Result<()> {
    let (n, m) = (world.space().n_states(), Lane::ALL.len());
    if policy.n_states() != n || policy.n_actions() != m {
        return Err(ExperimentError::Config(format!(
            "a policy of {} states and {} actions, where the highway has {n} states and {m} actions",
            policy.n_states(),
            policy.n_actions()
        )));
    }
    Ok(())
}

/// One style's run: its row and what was learned.
#[derive(Debug, Clone)]
pub struct StyleRun {
    /// The row of Table 1.
    pub row: Table1Row,
    /// The learning run behind it (the policies, to drive or draw).
    pub learned: Learned,
}

/// Runs one style: its demonstration, learning, the pick and its estimate. `world`
/// must be the MDP of `config.highway` ([`world`]); another is refused.
pub fn run(world: &HighwayMdp, config: &Table1Config, style: Style) -> Result<StyleRun> {
    config.validate()?;
    check_world(world, config)?;
    let started = std::time::Instant::now();
    let index = Style::ALL.iter().position(|&s| s == style).expect("a style") as u64;
    let (demonstration, tick_features) = demonstrate(world, style, config.samples, run_seed(config.seed, index))?;
    let mut share = vec![0.0; world.config().n_features()];
    for phi in &tick_features {
        share.iter_mut().zip(phi).for_each(|(a, f)| *a += f);
    }
    share.iter_mut().for_each(|a| *a /= tick_features.len() as f64);
    let learned = learn(world, std::slice::from_ref(&demonstration), config)?;
    let expert_policy = style_policy(world, style)?;
    let expert_exact = irl::mu_expert_exact(world.mdp(), world.features(), &expert_policy)?;
    let scale = 1.0 - world.config().gamma;
    let scaled = |v: &[f64]| Columns::of(world.config(), &v.iter().map(|x| scale * x).collect::<Vec<f64>>());
    let stderr =
        Columns::of(world.config(), &learned.stderr_monte_carlo).values().iter().fold(0.0, |m: f64, &x| m.max(x));
    let row = Table1Row {
        style: style.name().to_owned(),
        expert: scaled(&learned.mu_expert),
        expert_share: Columns::of(world.config(), &share),
        learned: scaled(&learned.mu_monte_carlo),
        weights: Columns::of(world.config(), &learned.weights),
        expert_exact: scaled(&expert_exact),
        learned_exact: scaled(&learned.mu_exact),
        learned_stderr: scale * stderr,
        pick: learned.pick.describe(),
        final_distance: scale * learned.outcome.final_t(),
        seconds: [started.elapsed().as_secs_f64() - learned.seconds_monte_carlo, learned.seconds_monte_carlo],
    };
    Ok(StyleRun { row, learned })
}

/// Runs the five styles (in parallel) on `world`; in the paper's order.
pub fn run_all(world: &HighwayMdp, config: &Table1Config) -> Result<Vec<StyleRun>> {
    Style::ALL.par_iter().map(|&style| run(world, config, style)).collect()
}

/// The MDP of `config.highway`.
pub fn world(config: &Table1Config) -> Result<HighwayMdp> {
    Ok(HighwayMdp::new(&config.highway)?)
}

/// The paper's Table 1 (Abbeel & Ng 2004): per style, `mu_hat_E`, `mu(pi~)` and `w~`
/// over [`COLUMNS`].
pub const PAPER: [(&str, [[f64; 6]; 3]); 5] = [
    (
        "nice",
        [
            [0.0000, 0.0000, 0.1325, 0.2033, 0.5983, 0.0658],
            [0.0001, 0.0004, 0.0904, 0.2287, 0.6041, 0.0764],
            [-0.0767, -0.0439, 0.0077, 0.0078, 0.0318, -0.0035],
        ],
    ),
    (
        "nasty",
        [
            [0.1167, 0.0000, 0.0633, 0.4667, 0.4700, 0.0000],
            [0.1332, 0.0000, 0.1045, 0.3196, 0.5759, 0.0000],
            [0.2340, -0.1098, 0.0092, 0.0487, 0.0576, -0.0056],
        ],
    ),
    (
        "right-lane-nice",
        [
            [0.0000, 0.0000, 0.0000, 0.0033, 0.7058, 0.2908],
            [0.0000, 0.0000, 0.0000, 0.0000, 0.7447, 0.2554],
            [-0.1056, -0.0051, -0.0573, -0.0386, 0.0929, 0.0081],
        ],
    ),
    (
        "right-lane-nasty",
        [
            [0.0600, 0.0000, 0.0000, 0.0033, 0.2908, 0.7058],
            [0.0569, 0.0000, 0.0000, 0.0000, 0.2666, 0.7334],
            [0.1079, -0.0001, -0.0487, -0.0666, 0.0590, 0.0564],
        ],
    ),
    (
        "middle-lane",
        [
            [0.0600, 0.0000, 0.0000, 1.0000, 0.0000, 0.0000],
            [0.0542, 0.0000, 0.0000, 1.0000, 0.0000, 0.0000],
            [0.0094, -0.0108, -0.2765, 0.8126, -0.5099, -0.0154],
        ],
    ),
];

impl Learned {
    /// The policy to show: the picked one, or the mixture's heaviest component.
    pub fn shown_policy(&self) -> &Policy {
        &self.outcome.iterations[heaviest(&self.pick.components())].policy
    }
}

/// Drives `policy` for `ticks` ticks from `Highway::new(world.config(), seed)`,
/// calling `visit` with the simulator before each tick (and once after the last).
pub fn drive(
    world: &HighwayMdp,
    policy: &Policy,
    ticks: usize,
    seed: u64,
    visit: &mut dyn FnMut(&Highway),
) -> Result<()> {
    check_policy(world, policy)?;
    let mut sim = Highway::new(world.config(), seed)?;
    // The policy's own stream, apart from the traffic's (as in `monte_carlo`): with one
    // seed for both, a stochastic policy's moves followed the cars.
    let mut rng = StdRng::seed_from_u64(seed ^ 0x5bd1_e995);
    for _ in 0..ticks {
        visit(&sim);
        let s = world.space().encode(&sim)?;
        sim.step(Lane::ALL[policy.sample_action(s, &mut rng)]);
    }
    visit(&sim);
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use irl::Termination;

    /// A smaller road (3 car lengths ahead, 1 behind: 8,125 states) and a shorter run.
    fn small() -> Table1Config {
        let highway = HighwayConfig { view_ahead: 3, view_behind: 1, ..HighwayConfig::default() };
        Table1Config { highway, samples: 600, iterations: 6, rollouts: 400, horizon: 459, seed: 9 }
    }

    #[test]
    fn a_style_is_learned_reproducibly_and_its_estimate_matches_the_exact_value() {
        let config = small();
        let world = world(&config).unwrap();
        let a = run(&world, &config, Style::RightLaneNice).unwrap().row;
        let b = run(&world, &config, Style::RightLaneNice).unwrap().row;
        assert_eq!((&a.expert, &a.learned, &a.weights, &a.pick), (&b.expert, &b.learned, &b.weights, &b.pick));
        // Monte Carlo in the simulator against Eq. 4 on the MDP: Hoeffding at 1e-6 over
        // 400 drives is 0.098; truncation after 459 ticks adds 0.01.
        let bound = ((2.0f64 / 1e-6).ln() / 800.0).sqrt() + 0.01;
        assert!(a.learned.max_gap(&a.learned_exact) <= bound, "{:?} vs {:?}", a.learned, a.learned_exact);
        // The plain share of ticks: whole numbers of ticks, the lanes summing to 1, and
        // the same as the MDP's features averaged along the demonstration's states.
        let ticks = a.expert_share.values().map(|v| v * config.samples as f64);
        assert!(ticks.iter().all(|t| (t - t.round()).abs() < 1e-9), "{ticks:?}");
        assert!((ticks[1..].iter().sum::<f64>() - config.samples as f64).abs() < 1e-9, "{ticks:?}");
        let index = Style::ALL.iter().position(|&s| s == Style::RightLaneNice).unwrap() as u64;
        let (demo, _) =
            demonstrate(&world, Style::RightLaneNice, config.samples, run_seed(config.seed, index)).unwrap();
        let mut mean = vec![0.0; config.highway.n_features()];
        for &s in &demo.states {
            world.features().row(s, 0).add_scaled_to(&mut mean, 1.0);
        }
        let mean: Vec<f64> = mean.iter().map(|m| m / config.samples as f64).collect();
        assert!(a.expert_share.max_gap(&Columns::of(&config.highway, &mean)) < 1e-12, "{mean:?}");
        let lanes = a.learned.values()[1..].iter().sum::<f64>();
        assert!((lanes - 1.0).abs() < 0.011, "the lane indicators sum to 1 up to truncation: {lanes}");
        assert!(a.expert.right_lane > 0.5 && a.expert.max_gap(&a.learned) <= 0.1, "{a:?}");
        assert!((a.weights.values().iter().map(|w| w * w).sum::<f64>()).sqrt() <= 1.0 + 1e-12);
        // The config is checked, and the world must be the one it describes.
        let err = run(&world, &Table1Config { samples: 0, ..config.clone() }, Style::RightLaneNice).unwrap_err();
        assert_eq!(err.to_string(), "table1: samples must be at least 1");
        let other = Table1Config { highway: HighwayConfig { view_ahead: 4, ..config.highway.clone() }, ..config };
        let err = run(&world, &other, Style::RightLaneNice).unwrap_err();
        assert!(err.to_string().contains("another highway config"), "{err}");
    }

    #[test]
    fn the_pick_prefers_an_acceptable_single_policy_and_falls_back_to_the_mixture() {
        let policy = Policy::deterministic(vec![0, 0], 5).unwrap();
        let it = |mu: Vec<f64>| Iteration { t: 0.0, w: vec![0.0; 2], mu, policy: policy.clone() };
        // gamma = 0.9: scaled gaps are 0.1 times the unscaled ones.
        let outcome = |mus: Vec<Vec<f64>>| Outcome {
            method: Method::Projection,
            mu_expert: vec![5.0, 5.0],
            point_weights: vec![1.0 / mus.len() as f64; mus.len()],
            iterations: mus.into_iter().map(it).collect(),
            termination: Termination::MaxIterations,
            clipped: 0,
        };
        // pi^(1) is 0.04 from mu_E in the scaled units: acceptable.
        assert_eq!(
            pick(&outcome(vec![vec![0.0, 10.0], vec![5.4, 5.0], vec![10.0, 0.0]]), 0.9).unwrap(),
            Pick::Policy(1)
        );
        // No single policy within 0.05, but their midpoint is mu_E.
        match pick(&outcome(vec![vec![0.0, 10.0], vec![10.0, 0.0]]), 0.9).unwrap() {
            Pick::Mixture(parts) => {
                assert_eq!(parts.len(), 2);
                assert!(parts.iter().all(|(_, l)| (l - 0.5).abs() < 1e-6), "{parts:?}");
            }
            other => panic!("expected the mixture, got {other:?}"),
        }
    }

    #[test]
    fn a_horizon_too_short_for_gamma_and_a_bad_mixture_are_refused() {
        // The quick config's 688 ticks, kept while gamma moves to 0.999, leave
        // 0.999^688 = 0.50 of the weight out.
        let highway = HighwayConfig { gamma: 0.999, ..HighwayConfig::default() };
        let err = Table1Config { highway, ..Table1Config::quick() }.validate().unwrap_err().to_string();
        assert!(err.contains("horizon 688 leaves 0.502") && err.contains("at least 2995 ticks"), "{err}");
        // The test config's 459 ticks at 0.99 leave 0.0099 out: accepted.
        small().validate().unwrap();
        let config = small();
        let world = world(&config).unwrap();
        let n = world.space().n_states();
        let policy = Policy::uniform(n, 5).unwrap();
        let err = |mixture: &[(&Policy, f64)], rollouts| monte_carlo(&world, mixture, rollouts, 10, 0).unwrap_err();
        assert!(err(&[], 10).to_string().contains("at least one policy"));
        assert!(err(&[(&policy, 0.3)], 10).to_string().contains("not a probability distribution"));
        assert!(err(&[(&policy, f64::NAN)], 10).to_string().contains("not a probability distribution"));
        assert!(err(&[(&policy, 1.0)], 0).to_string().contains("at least 1"));
        let four = Policy::uniform(n, 4).unwrap();
        assert!(err(&[(&four, 1.0)], 10).to_string().contains("4 actions, where the highway has"));
        let small_policy = Policy::uniform(10, 5).unwrap();
        let message = drive(&world, &small_policy, 5, 0, &mut |_| {}).unwrap_err().to_string();
        assert!(message.contains("a policy of 10 states"), "{message}");
    }

    #[test]
    fn small_mixture_weights_are_shown_not_rounded_to_zero() {
        assert_eq!(Pick::Policy(3).describe(), "pi^(3)");
        let pick = Pick::Mixture(vec![(0, 0.997), (6, 0.003)]);
        assert_eq!(pick.describe(), "mixture of pi^(0) 1.00, pi^(6) 3.0e-3");
    }
}
