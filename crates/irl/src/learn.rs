//! The apprenticeship loop of Sec. 3 (max-margin) and Sec. 3.1 (projection).

use mdp_core::{FeatureKind, Features, Mixture, MuSolver, Policy, TabularMdp, dot};
use rand::{RngExt, SeedableRng, rngs::StdRng};
use solvers::Planner;

use crate::error::{IrlError, Result, check_finite, check_length, check_not_too_large};
use crate::geometry::{caratheodory, closest_point, max_margin};

/// The two versions of step 2 of the algorithm.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Method {
    /// Sec. 3, Eq. 10-12: the max-margin (SVM-like) step, a second-order cone program.
    MaxMargin,
    /// Sec. 3.1: the projection step, no QP solver needed.
    Projection,
}

/// The parameters of one learning run.
#[derive(Debug, Clone, PartialEq)]
pub struct Config {
    /// Max-margin or projection.
    pub method: Method,
    /// Stop when `t <= epsilon` (step 3). An absolute distance in the units of the
    /// feature expectations as given, i.e. *not* rescaled by `1 - gamma` as in the
    /// paper's Fig. 3; by Eq. 6-9 it is also the guarantee in value units: the output
    /// mixture is within `epsilon` of the expert's value on every reward `w . phi` with
    /// `||w||_2 <= 1`, whose values lie in `[-sqrt(k), sqrt(k)] / (1 - gamma)`.
    /// `0` never converges (unless the distance is exactly zero): the run goes on
    /// until [`Termination::MaxIterations`] or [`Termination::NoImprovement`].
    pub epsilon: f64,
    /// The most planner calls (policies `pi^(1)`, `pi^(2)`, ...) to make.
    pub max_iterations: usize,
    /// Seed of the random initial policy `pi^(0)` (step 1).
    pub seed: u64,
}

impl Default for Config {
    /// Projection (the paper found it slightly faster, Sec. 5.1), `epsilon = 0.1`,
    /// 100 iterations, seed 0.
    ///
    /// `epsilon = 0.1` is 0.1% of the largest value `1 / (1 - gamma) = 100` of a
    /// reward bounded by 1 at the paper's `gamma = 0.99` (1e-3 on Fig. 3's rescaled
    /// axis; our Figure 3's means after 30 iterations are 1.9e-3 for max-margin and
    /// 5.8e-3 for projection, docs/figures/fig3.csv). Much smaller
    /// values make the projection method, a Frank-Wolfe step that zig-zags when `mu_E`
    /// is a vertex of the attainable set, use all its iterations.
    fn default() -> Self {
        Self { method: Method::Projection, epsilon: 0.1, max_iterations: 100, seed: 0 }
    }
}

impl Config {
    /// Checks that `epsilon` is finite and non-negative.
    pub fn validate(&self) -> Result<()> {
        if !(self.epsilon.is_finite() && self.epsilon >= 0.0) {
            return Err(IrlError::Config {
                name: "epsilon",
                value: self.epsilon,
                why: "expected a finite non-negative distance",
            });
        }
        Ok(())
    }
}

/// Why the loop stopped.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Termination {
    /// `t <= epsilon` (step 3): the output mixture is within `epsilon` of `mu_E`.
    Converged,
    /// The planner's policy does not beat the current point in the direction `w`
    /// it was planned for (projection: the new coefficient is `<= 0` or `mu^(i)`
    /// coincides with `mu_bar`; max-margin: `w . mu^(i) <= max_j w . mu^(j)` for the
    /// earlier `j`, within 1e-10 of the data scale). With an exact planner no policy
    /// can then bring the hull closer to `mu_E` along `w`, and the next iteration
    /// would plan for the same reward again, so the loop stops. This happens when
    /// `mu_E` (e.g. estimated from demonstrations, footnote 11) lies outside the set
    /// of attainable feature expectations.
    NoImprovement,
    /// [`Config::max_iterations`] planner calls were made.
    MaxIterations,
}

/// One policy of the run and what the method knew after adding it.
#[derive(Debug, Clone, PartialEq)]
pub struct Iteration {
    /// The distance the method holds once this policy is included, the paper's
    /// `t^(i+1)` for entry `i`: projection, `||mu_E - mu_bar^(i)||_2` (Sec. 3.1);
    /// max-margin, the optimum of Eq. 10-12 over `mu^(0..=i)`, which by duality is
    /// the distance from `mu_E` to the convex hull of `mu^(0..=i)` (as the cone solver
    /// returns it: to its tolerances, about 1e-8 of the data's scale). Entry 0 holds
    /// `||mu_E - mu^(0)||_2` (max-margin's, the same problem over `mu^(0)` alone).
    pub t: f64,
    /// The weights `w^(i)` this policy was planned for, as the paper defines them:
    /// max-margin's `||w||_2 <= 1` (to the cone solver's tolerances, about 1e-8),
    /// projection's unnormalised `mu_E - mu_bar^(i-1)`.
    /// (The planner receives `w / ||w||_2`, which has the same optimal policies.)
    /// Entry 0 is all zeros: `pi^(0)` is random, not planned.
    pub w: Vec<f64>,
    /// `mu^(i) = mu(pi^(i))` (Eq. 4): exact by sparse LU on MDPs of fewer than 4096
    /// states; on larger ones by the iterative [`mdp_core::IterativeEvaluator`], every
    /// entry certified within `1e-10 max phi / (1 - gamma)` of the exact value.
    pub mu: Vec<f64>,
    /// `pi^(i)`.
    pub policy: Policy,
}

/// What [`apprenticeship`] returns.
#[derive(Debug, Clone, PartialEq)]
pub struct Outcome {
    /// The method that ran.
    pub method: Method,
    /// The expert's feature expectations the run matched.
    pub mu_expert: Vec<f64>,
    /// Entry `i` holds `pi^(i)`, `mu^(i)`, `w^(i)` and `t^(i+1)`.
    pub iterations: Vec<Iteration>,
    /// Why the loop stopped.
    pub termination: Termination,
    /// Simplex weights over [`Outcome::iterations`] of the method's own point, whose
    /// distance to `mu_E` is the last `t`: projection, `mu_bar^(n)`, tracked exactly as
    /// the loop runs; max-margin, the closest point of the hull of all `mu^(i)`.
    pub point_weights: Vec<f64>,
    /// How many projection coefficients fell outside `[0, 1]` and were clipped
    /// (Lemma 3 puts them in `[0, 1]` for an exact planner and `mu_E` in the set of
    /// attainable feature expectations). Always 0 for max-margin.
    pub clipped: usize,
}

/// The output mixture policy (end of Sec. 3 and footnote 6).
#[derive(Debug, Clone, PartialEq)]
pub struct LearnedMixture {
    /// The components with non-zero weight, at most `k + 1` of them.
    pub mixture: Mixture,
    /// The same weights aligned with [`Outcome::iterations`] (zero for unused ones).
    pub weights: Vec<f64>,
    /// `sum_i weights_i mu^(i)`.
    pub point: Vec<f64>,
    /// `||mu_E - point||_2`.
    pub distance: f64,
}

impl Outcome {
    /// Whether the run stopped with `t <= epsilon`.
    pub fn converged(&self) -> bool {
        self.termination == Termination::Converged
    }

    /// The distance of the last iteration.
    pub fn final_t(&self) -> f64 {
        self.iterations.last().map_or(f64::INFINITY, |it| it.t)
    }

    /// The feature expectations `mu^(0..=n)`, one per policy.
    pub fn mus(&self) -> Vec<Vec<f64>> {
        self.iterations.iter().map(|it| it.mu.clone()).collect()
    }

    /// The mixture of the returned policies closest to `mu_E`: the QP at the end of
    /// Sec. 3 ([`closest_point`]) over all `mu^(i)`, reduced to at most `k + 1`
    /// policies by [`caratheodory`] (footnote 6). For a converged run its
    /// `distance` is at most `epsilon` (up to the solver's 1e-8 of the data scale), so by
    /// Eq. 6-9 it performs within `epsilon` of the expert on every reward `w . phi`
    /// with `||w||_2 <= 1`.
    pub fn mixture(&self) -> Result<LearnedMixture> {
        let mus = self.mus();
        // A long projection run revisits the same few policies (hence identical mu)
        // hundreds of times; the hull is that of the distinct points, and solving on
        // them keeps the QP small and well posed. Weights go to first occurrences.
        let mut distinct: Vec<usize> = Vec::new();
        for (i, mu) in mus.iter().enumerate() {
            if !distinct.iter().any(|&j| mus[j] == *mu) {
                distinct.push(i);
            }
        }
        let points: Vec<Vec<f64>> = distinct.iter().map(|&i| mus[i].clone()).collect();
        let closest = closest_point(&points, &self.mu_expert)?;
        let reduced = caratheodory(&points, &closest.weights)?;
        let mut weights = vec![0.0; mus.len()];
        distinct.iter().zip(&reduced).for_each(|(&i, &w)| weights[i] = w);
        let (policies, lambda): (Vec<Policy>, Vec<f64>) = self
            .iterations
            .iter()
            .zip(&weights)
            .filter(|(_, w)| **w > 0.0)
            .map(|(it, &w)| (it.policy.clone(), w))
            .unzip();
        let mixture = Mixture::new(policies, lambda)?;
        let mut point = vec![0.0; self.mu_expert.len()];
        for (mu, &w) in mus.iter().zip(&weights) {
            point.iter_mut().zip(mu).for_each(|(p, m)| *p += w * m);
        }
        let distance = distance(&self.mu_expert, &point);
        Ok(LearnedMixture { mixture, weights, point, distance })
    }
}

/// The index of the returned policy with the largest `w . mu^(i)`: the paper's
/// "examine the policies and pick one" step (Sec. 3, after Eq. 13) automated for a
/// known reward. By Eq. 13, for a converged run and `||w||_2 <= 1` that policy is
/// within `epsilon` of the expert. Ties go to the lowest index.
pub fn best_policy(outcome: &Outcome, w: &[f64]) -> Result<usize> {
    check_length("reward weights", w, outcome.mu_expert.len())?;
    check_finite("reward weights", w)?;
    if outcome.iterations.is_empty() {
        return Err(IrlError::Empty("outcome's iterations"));
    }
    let values = outcome.iterations.iter().map(|it| dot(w, &it.mu));
    let (best, _) = values.enumerate().fold((0, f64::NEG_INFINITY), |b, (i, v)| if v > b.1 { (i, v) } else { b });
    Ok(best)
}

fn distance(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| (x - y) * (x - y)).sum::<f64>().sqrt()
}

/// Checks that `features` belong to `mdp`.
pub(crate) fn check_features(mdp: &TabularMdp, features: &Features) -> Result<()> {
    if features.n_states() != mdp.n_states() {
        return Err(IrlError::Length {
            what: "feature map (states)",
            got: features.n_states(),
            expected: mdp.n_states(),
        });
    }
    if let FeatureKind::StateAction { n_actions } = features.kind()
        && n_actions != mdp.n_actions()
    {
        return Err(IrlError::Length { what: "feature map (actions)", got: n_actions, expected: mdp.n_actions() });
    }
    Ok(())
}

/// Apprenticeship learning via inverse reinforcement learning (Sec. 3 and 3.1).
///
/// 1. `pi^(0)` is a deterministic policy with actions drawn uniformly from
///    `StdRng::seed_from_u64(config.seed)`; `mu^(0)` is exact.
/// 2. After each policy `pi^(i)` the method computes `t` and the next `w`:
///    max-margin solves Eq. 10-12 over `mu^(0..=i)`; projection moves `mu_bar` to the
///    orthogonal projection of `mu_E` onto the segment from `mu_bar^(i-1)` to
///    `mu^(i)` (coefficient clipped to `[0, 1]`) and sets `w = mu_E - mu_bar^(i)`.
/// 3. The loop stops when `t <= epsilon`, when the policy made no progress (see
///    [`Termination::NoImprovement`]) or after `config.max_iterations` planner calls.
/// 4. Otherwise the planner is called with the reward `(w / ||w||_2) . phi` and no
///    warm start, and `mu` of its policy is computed (Eq. 4): exactly by sparse LU on
///    MDPs of fewer than 4096 states, else by the multigrid
///    [`mdp_core::IterativeEvaluator`] certified to `||d - d*||_1 <= 1e-10 / (1 - gamma)`
///    (warm-started from the previous policy's visitation, which only saves iterations).
///    The planner is bound to the MDP once ([`solvers::Planner::prepare`]), and a policy
///    met before gets the `mu` computed for it then.
///
/// No warm start is passed: consecutive rewards differ in direction (and, for
/// projection, in scale), not by a small perturbation, so the previous values are not
/// in general closer to the new `V*` than zero is; and a cold start makes each
/// `pi^(i)` a function of `w^(i)` alone (reproducible, and a deterministic planner
/// asked twice for the same reward answers the same, which
/// [`Termination::NoImprovement`] relies on).
///
/// `mu_expert` is `mu_E` (or its estimate, Eq. 5), one finite entry per feature.
pub fn apprenticeship(
    mdp: &TabularMdp,
    features: &Features,
    mu_expert: &[f64],
    planner: &dyn Planner,
    config: &Config,
) -> Result<Outcome> {
    apprenticeship_observed(mdp, features, mu_expert, planner, config, &mut |_| {})
}

/// [`apprenticeship`], calling `on_iteration` with each entry of the history as soon
/// as it is known (entry 0 first), for progress reports.
pub fn apprenticeship_observed(
    mdp: &TabularMdp,
    features: &Features,
    mu_expert: &[f64],
    planner: &dyn Planner,
    config: &Config,
    on_iteration: &mut dyn FnMut(&Iteration),
) -> Result<Outcome> {
    config.validate()?;
    check_features(mdp, features)?;
    let k = features.n_features();
    check_mu_expert(mu_expert, k)?;

    let mut mu_solver = MuSolver::new(mdp, MU_TOLERANCE)?;
    let mut planner = planner.prepare(mdp)?;

    // Step 1: a random deterministic policy.
    let mut rng = StdRng::seed_from_u64(config.seed);
    let actions = (0..mdp.n_states()).map(|_| rng.random_range(0..mdp.n_actions())).collect();
    let policy = Policy::deterministic(actions, mdp.n_actions())?;
    let mu = mu_solver.mu(features, &policy)?;

    let mut state = match config.method {
        Method::Projection => State::projection(mu_expert, &mu),
        Method::MaxMargin => State::max_margin(mu_expert, &mu)?,
    };
    let mut iterations = vec![Iteration { t: state.t(), w: vec![0.0; k], mu, policy }];
    on_iteration(&iterations[0]);
    let mut no_improvement = false;
    let termination = loop {
        let i = iterations.len() - 1;
        if iterations[i].t <= config.epsilon {
            break Termination::Converged;
        }
        if no_improvement {
            break Termination::NoImprovement;
        }
        if i == config.max_iterations {
            break Termination::MaxIterations;
        }
        // Step 4: plan for R = w . phi (direction only).
        let w = state.next_w().to_vec();
        let norm = dot(&w, &w).sqrt();
        let unit: Vec<f64> = if norm > 0.0 { w.iter().map(|x| x / norm).collect() } else { w.clone() };
        let reward = features.reward(&unit)?;
        let plan = planner.plan(&reward, None)?;
        // Step 5. A policy met before has the same mu (and must, for NoImprovement).
        let mu = match iterations.iter().find(|it| it.policy == plan.policy) {
            Some(earlier) => earlier.mu.clone(),
            None => mu_solver.mu(features, &plan.policy)?,
        };
        // Step 2 of the next round.
        no_improvement = state.add(&mu, i + 1)?;
        iterations.push(Iteration { t: state.t(), w, mu, policy: plan.policy });
        on_iteration(&iterations[i + 1]);
    };

    let (point_weights, clipped) = match state {
        State::Projection { lambda, clipped, .. } => (lambda, clipped),
        State::MaxMargin { mus, .. } => (closest_point(&mus, mu_expert)?.weights, 0),
    };
    Ok(Outcome {
        method: config.method,
        mu_expert: mu_expert.to_vec(),
        iterations,
        termination,
        point_weights,
        clipped,
    })
}

/// Checks `mu_E`: `k` finite entries, none so large that the distances between feature
/// expectations (sums of squares) overflow (`t = inf` was reported for `mu_E = [1e300,
/// -1e300]`). Shared by every method.
pub(crate) fn check_mu_expert(mu_expert: &[f64], k: usize) -> Result<()> {
    check_length("expert feature expectations", mu_expert, k)?;
    check_finite("expert feature expectations", mu_expert)?;
    check_not_too_large("expert feature expectations", mu_expert)
}

/// The certified relative accuracy of iterative feature expectations: the visitation is
/// within `MU_TOLERANCE / (1 - gamma)` of the exact one in the 1-norm, so every entry of
/// `mu` is within `MU_TOLERANCE * max phi / (1 - gamma)` of its exact value (about 1e-8 at
/// the paper's gamma), far below the distances the loop resolves.
pub(crate) const MU_TOLERANCE: f64 = 1e-10;

/// What each method carries from one iteration to the next.
enum State {
    /// Sec. 3.1: the current point `mu_bar` and its weights over the policies so far.
    Projection { mu_expert: Vec<f64>, mu_bar: Vec<f64>, lambda: Vec<f64>, w: Vec<f64>, t: f64, clipped: usize },
    /// Sec. 3: all `mu^(j)` so far and the last solution of Eq. 10-12.
    MaxMargin { mu_expert: Vec<f64>, mus: Vec<Vec<f64>>, w: Vec<f64>, t: f64 },
}

/// `max |x|` over the vectors, at least `f64::MIN_POSITIVE`: the scale of relative
/// tolerances.
fn data_scale<'a>(vectors: impl IntoIterator<Item = &'a [f64]>) -> f64 {
    vectors.into_iter().flatten().fold(f64::MIN_POSITIVE, |m, x| m.max(x.abs()))
}

/// Relative size below which a step of the loop counts as no progress.
const PROGRESS_TOLERANCE: f64 = 1e-10;

impl State {
    /// `mu_bar^(0) = mu^(0)` and `w^(1) = mu_E - mu^(0)` (Sec. 3.1).
    fn projection(mu_expert: &[f64], mu0: &[f64]) -> Self {
        let w: Vec<f64> = mu_expert.iter().zip(mu0).map(|(e, m)| e - m).collect();
        let t = dot(&w, &w).sqrt();
        State::Projection { mu_expert: mu_expert.to_vec(), mu_bar: mu0.to_vec(), lambda: vec![1.0], w, t, clipped: 0 }
    }

    /// Eq. 10-12 over `mu^(0)` alone.
    fn max_margin(mu_expert: &[f64], mu0: &[f64]) -> Result<Self> {
        let mus = vec![mu0.to_vec()];
        let m = max_margin(&mus, mu_expert, Some(0))?;
        Ok(State::MaxMargin { mu_expert: mu_expert.to_vec(), mus, w: m.w, t: m.t })
    }

    fn t(&self) -> f64 {
        match self {
            State::Projection { t, .. } | State::MaxMargin { t, .. } => *t,
        }
    }

    /// The weights the next policy is planned for.
    fn next_w(&self) -> &[f64] {
        match self {
            State::Projection { w, .. } | State::MaxMargin { w, .. } => w,
        }
    }

    /// Includes `mu^(i)`, planned for [`State::next_w`]; returns whether it made no
    /// progress (see [`Termination::NoImprovement`]).
    fn add(&mut self, mu: &[f64], iteration: usize) -> Result<bool> {
        match self {
            State::Projection { mu_expert, mu_bar, lambda, w, t, clipped } => {
                // The projection of mu_E onto the line through mu_bar and mu (Sec. 3.1).
                lambda.push(0.0);
                let d: Vec<f64> = mu.iter().zip(mu_bar.iter()).map(|(a, b)| a - b).collect();
                let dd = dot(&d, &d);
                let scale = data_scale([mu, &mu_bar[..], &mu_expert[..]]);
                if dd.sqrt() <= 1e-12 * scale {
                    return Ok(true);
                }
                let raw =
                    d.iter().zip(mu_expert.iter().zip(mu_bar.iter())).map(|(di, (e, b))| di * (e - b)).sum::<f64>()
                        / dd;
                if !(0.0..=1.0).contains(&raw) {
                    *clipped += 1;
                }
                // Clipping keeps mu_bar in the hull; Lemma 3 puts raw in [0, 1] anyway
                // for an exact planner and mu_E attainable.
                let alpha = raw.clamp(0.0, 1.0);
                if alpha <= 0.0 {
                    return Ok(true);
                }
                if alpha < 1.0 {
                    mu_bar.iter_mut().zip(&d).for_each(|(b, di)| *b += alpha * di);
                } else {
                    // Exactly mu^(i), not mu_bar + (mu^(i) - mu_bar) with its rounding.
                    mu_bar.copy_from_slice(mu);
                }
                let last = lambda.len() - 1;
                lambda.iter_mut().for_each(|l| *l *= 1.0 - alpha);
                lambda[last] = alpha;
                *w = mu_expert.iter().zip(mu_bar.iter()).map(|(e, b)| e - b).collect();
                *t = dot(w, w).sqrt();
                Ok(false)
            }
            State::MaxMargin { mu_expert, mus, w, t } => {
                let n = dot(w, w).sqrt();
                let scale = data_scale(mus.iter().map(Vec::as_slice).chain([mu, &mu_expert[..]]));
                let best_before = mus.iter().map(|m| dot(w, m)).fold(f64::NEG_INFINITY, f64::max);
                let no_progress = n == 0.0 || dot(w, mu) - best_before <= PROGRESS_TOLERANCE * scale * n;
                mus.push(mu.to_vec());
                let m = max_margin(mus, mu_expert, Some(iteration))?;
                *w = m.w;
                *t = m.t;
                Ok(no_progress)
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use envs_gridworld::{Gridworld, GridworldConfig};
    use mdp_core::feature_expectations;
    use solvers::ValueIteration;

    use super::*;

    #[test]
    fn iterative_feature_expectations_match_the_lu() {
        // 4096 states: step 5 uses the multigrid; every mu must be within its certificate
        // of the sparse LU's.
        let config = GridworldConfig { size: 64, macrocell: 8, ..GridworldConfig::default() };
        let world = Gridworld::new(&config, 4).unwrap();
        let (mdp, phi) = (world.mdp(), world.features());
        assert!(mdp.n_states() >= MuSolver::ITERATIVE_MIN_STATES);
        let planner = ValueIteration::default();
        let expert = planner.plan(mdp, &phi.reward(world.true_weights()).unwrap(), None).unwrap().policy;
        let mu_expert = feature_expectations(mdp, phi, &expert).unwrap();
        let config = Config { method: Method::Projection, epsilon: 0.0, max_iterations: 6, seed: 1 };
        let outcome = apprenticeship(mdp, phi, &mu_expert, &planner, &config).unwrap();
        assert_eq!(outcome.iterations.len(), 7);
        let bound = MU_TOLERANCE / (1.0 - mdp.gamma()) + 1e-10;
        for (i, it) in outcome.iterations.iter().enumerate() {
            let exact = feature_expectations(mdp, phi, &it.policy).unwrap();
            let error = it.mu.iter().zip(&exact).fold(0.0f64, |m, (a, b)| m.max((a - b).abs()));
            assert!(error <= bound, "policy {i}: mu off by {error}");
        }
        assert!(outcome.iterations.windows(2).all(|p| p[1].t <= p[0].t * (1.0 + 1e-12)));
    }
}
