//! LPAL: apprenticeship learning as one linear program over state-action visitation
//! rates, the dual-LP method that Sec. 6 of the paper proposes (Syed, Bowling &
//! Schapire, *Apprenticeship learning using linear programming*, ICML 2008).
//!
//! # The LP
//! Variables `y(s, a) = (1 - gamma) x(s, a) >= 0`, the normalised discounted
//! state-action visitation, and the margin `B`:
//!
//! ```text
//! maximise   B
//! subject to sum_a y(s, a) - gamma sum_{s', a'} P(s | s', a') y(s', a') = (1 - gamma) D(s)   for every s
//!            sum_{s, a} y(s, a) phi_i(s, a) - (1 - gamma) mu_E,i >= B                         for every i
//!            y >= 0
//! ```
//!
//! The flow constraints make `y` the visitation of the policy
//! `pi(a | s) = y(s, a) / sum_a y(s, a)` (uniform where the visitation is zero), so `B`
//! is the game value `v*` of [`game_margin`](crate::game_margin): the best scaled
//! margin over the expert that any policy attains against the worst reward in the
//! simplex. One policy attains it; LPAL needs no planner and no mixture.
//!
//! # Certificate
//! The LP's dual gives, for the feature rows, simplex weights `w` (a minimax reward)
//! and, for the flow rows, values `v` with `v >= T_w v` at the optimum. Whatever the
//! solver's accuracy, `lower = min_i (1 - gamma) (mu_i(pi) - mu_E,i)` (with `mu(pi)`
//! exact, Eq. 4) and `upper = (1 - gamma) (D . v - w . mu_E) + max_s (T_w v - v)(s)`
//! bracket `v*` (MacQueen's bound `V*_w <= v + max(T_w v - v) / (1 - gamma)`). The
//! answer is accepted only if Clarabel reports `Solved` or `AlmostSolved` *and* the
//! bracket is narrower than [`LpalConfig::certificate_tolerance`]; if it is not, the LP
//! is solved once more with Clarabel's gap and feasibility tolerances at 1e-11 (its
//! defaults are 1e-8). If that bracket is still too wide, the second answer is returned
//! with `converged: false` and its bracket, as the iterative methods return an answer
//! short of their target.
//!
//! # Size
//! `|S| |A| + 1` variables, `|S|` equality rows, `k + |S| |A|` inequality rows; the
//! matrix has one column per `(s, a)` with its successors, its non-zero features and
//! one bound, so it stays sparse (no `S x A x S` tensor).

use clarabel::algebra::CscMatrix;
use clarabel::solver::{DefaultSettings, DefaultSolver, IPSolver, SolverStatus, SupportedConeT};
use mdp_core::{Features, MuSolver, Policy, TabularMdp, dot};

use crate::beyond::{BeyondIteration, BeyondMethod, BeyondOutcome, GameValue, check_inputs, distance, game_margin};
use crate::error::{IrlError, Result};

const PROBLEM: &str = "lpal linear program";

/// The parameters of [`lpal`].
#[derive(Debug, Clone, PartialEq)]
pub struct LpalConfig {
    /// Widest accepted bracket `upper - lower` on the game value, on the `(1 - gamma)`
    /// scale (where values lie in `[-1, 1]`).
    pub certificate_tolerance: f64,
    /// Most interior-point iterations.
    pub max_solver_iterations: u32,
}

impl Default for LpalConfig {
    /// `certificate_tolerance = 1e-6`, 200 interior-point iterations (Clarabel's default).
    fn default() -> Self {
        Self { certificate_tolerance: 1e-6, max_solver_iterations: 200 }
    }
}

impl LpalConfig {
    /// Checks that the tolerance is finite and positive.
    pub fn validate(&self) -> Result<()> {
        if !(self.certificate_tolerance.is_finite() && self.certificate_tolerance > 0.0) {
            return Err(IrlError::Config {
                name: "certificate_tolerance",
                value: self.certificate_tolerance,
                why: "expected a finite positive number",
            });
        }
        if self.max_solver_iterations == 0 {
            return Err(IrlError::Config { name: "max_solver_iterations", value: 0.0, why: "expected at least 1" });
        }
        Ok(())
    }
}

/// The LP's solution in detail, as [`lpal_solution`] returns it.
#[derive(Debug, Clone, PartialEq)]
pub struct LpalSolution {
    /// `x(s, a)`, the discounted state-action visitation (row `s * n_actions + a`),
    /// unscaled: `sum_a x(s, a) - gamma sum_{s', a'} P(s | s', a') x(s', a') = D(s)`,
    /// `sum x = 1 / (1 - gamma)`.
    pub visitation: Vec<f64>,
    /// The LP's optimum `B`, the game value on the `(1 - gamma)` scale.
    pub game_value: f64,
    /// The policy, its exact `mu`, the dual weights and the certified bracket.
    pub outcome: BeyondOutcome,
}

/// LPAL (see the module documentation): the policy whose visitation solves the LP.
///
/// The outcome holds that one stochastic policy with weight 1, its exact `mu`, the
/// dual weights `w` (a minimax reward in the simplex), one history entry and the
/// certified bracket on the game value. Assumes `w*` in the simplex; for signed
/// weights see [`with_complements`](crate::with_complements).
///
/// Errors if the inputs do not fit, or if Clarabel's status is not `Solved` /
/// `AlmostSolved` ([`IrlError::Solver`], naming the status). A solution whose bracket
/// stays wider than [`LpalConfig::certificate_tolerance`] after the refined second solve
/// comes back with `converged: false` (`game_value` holds its bracket): on one of
/// Figure 4's 200 `(instance, m)` pairs Clarabel stopped `AlmostSolved` twice with a
/// bracket of 1.7e-6 against the 1e-6 asked for.
pub fn lpal(mdp: &TabularMdp, features: &Features, mu_expert: &[f64], config: &LpalConfig) -> Result<BeyondOutcome> {
    Ok(lpal_solution(mdp, features, mu_expert, config)?.outcome)
}

/// [`lpal`] with the visitation variables and the LP's `B`.
pub fn lpal_solution(
    mdp: &TabularMdp,
    features: &Features,
    mu_expert: &[f64],
    config: &LpalConfig,
) -> Result<LpalSolution> {
    let settings =
        DefaultSettings { verbose: false, max_iter: config.max_solver_iterations, ..DefaultSettings::default() };
    lpal_with(mdp, features, mu_expert, config, settings)
}

/// Clarabel's gap and feasibility tolerances for the second attempt, when the first
/// solution's certified bracket is wider than asked (Clarabel's defaults are 1e-8).
const REFINED_TOLERANCE: f64 = 1e-11;

/// [`lpal_attempt`], and if its bracket is too wide, once more with Clarabel's tolerances
/// at [`REFINED_TOLERANCE`]: on a Figure 4 instance (16,384 states, 64 features) the
/// default tolerances left a bracket of 2.5e-6 against the 1e-6 asked for. The second
/// answer is returned uncertified (`converged: false`) if its bracket is too wide too.
fn lpal_with(
    mdp: &TabularMdp,
    features: &Features,
    mu_expert: &[f64],
    config: &LpalConfig,
    settings: DefaultSettings<f64>,
) -> Result<LpalSolution> {
    let refined = DefaultSettings {
        tol_gap_abs: REFINED_TOLERANCE,
        tol_gap_rel: REFINED_TOLERANCE,
        tol_feas: REFINED_TOLERANCE,
        ..settings.clone()
    };
    let first = lpal_attempt(mdp, features, mu_expert, config, settings)?;
    if first.outcome.converged {
        return Ok(first);
    }
    lpal_attempt(mdp, features, mu_expert, config, refined)
}

/// One solve of the LP; `converged` says whether its bracket is within the tolerance.
fn lpal_attempt(
    mdp: &TabularMdp,
    features: &Features,
    mu_expert: &[f64],
    config: &LpalConfig,
    settings: DefaultSettings<f64>,
) -> Result<LpalSolution> {
    config.validate()?;
    let k = check_inputs(mdp, features, mu_expert)?;
    let (n, n_actions, gamma) = (mdp.n_states(), mdp.n_actions(), mdp.gamma());
    let n_pairs = n * n_actions;
    let b_col = n_pairs;
    // Rows: 0..n flow (zero cone); n..n+k feature margins and n+k.. bounds (non-negative).
    let (flow, margin, bound) = (0, n, n + k);
    let mut rows = Vec::new();
    let mut cols = Vec::new();
    let mut vals = Vec::new();
    for s in 0..n {
        let block = mdp.block(s);
        for a in 0..n_actions {
            let col = s * n_actions + a;
            rows.push(flow + s);
            cols.push(col);
            vals.push(1.0);
            for (&next, &p) in block.successors.iter().zip(block.row(a)) {
                if p != 0.0 {
                    // Duplicates (next == s) are summed by the constructor.
                    rows.push(flow + next as usize);
                    cols.push(col);
                    vals.push(-gamma * p);
                }
            }
            for (i, f) in features.row(s, a).iter() {
                rows.push(margin + i);
                cols.push(col);
                vals.push(-f);
            }
            rows.push(bound + col);
            cols.push(col);
            vals.push(-1.0);
        }
    }
    for i in 0..k {
        rows.push(margin + i);
        cols.push(b_col);
        vals.push(1.0);
    }
    let n_rows = n + k + n_pairs;
    let mut b = vec![0.0; n_rows];
    for (s, &d) in mdp.initial().iter().enumerate() {
        b[flow + s] = (1.0 - gamma) * d;
    }
    for (i, &e) in mu_expert.iter().enumerate() {
        b[margin + i] = -(1.0 - gamma) * e;
    }
    let mut q = vec![0.0; n_pairs + 1];
    q[b_col] = -1.0;
    let a_matrix = CscMatrix::new_from_triplets(n_rows, n_pairs + 1, rows, cols, vals);
    let p_matrix = CscMatrix::zeros((n_pairs + 1, n_pairs + 1));
    let cones = [SupportedConeT::ZeroConeT(n), SupportedConeT::NonnegativeConeT(k + n_pairs)];
    let fail = |status: String| IrlError::Solver { problem: PROBLEM, status, iteration: None };
    let mut solver = DefaultSolver::new(&p_matrix, &q, &a_matrix, &b, &cones, settings)
        .map_err(|e| fail(format!("setup failed: {e}")))?;
    solver.solve();
    let solution = &solver.solution;
    let status = solution.status;
    if !matches!(status, SolverStatus::Solved | SolverStatus::AlmostSolved) {
        return Err(fail(status.to_string()));
    }
    if solution.x.iter().chain(&solution.z).any(|v| !v.is_finite()) {
        return Err(fail(format!("{status} with a non-finite solution")));
    }
    let y: Vec<f64> = solution.x[..n_pairs].iter().map(|v| v.max(0.0)).collect();
    let game_value = solution.x[b_col];
    let solver_iterations = solution.iterations as usize;

    // The policy of the visitation, and its exact feature expectations.
    let mut table = vec![1.0 / n_actions as f64; n_pairs];
    for (row, ys) in table.chunks_exact_mut(n_actions).zip(y.chunks_exact(n_actions)) {
        let total: f64 = ys.iter().sum();
        if total > 0.0 {
            row.iter_mut().zip(ys).for_each(|(p, v)| *p = v / total);
        }
    }
    let policy = Policy::stochastic(table, n_actions)?;
    let mu = MuSolver::exact(mdp)?.mu(features, &policy)?;
    let lower = game_margin(&mu, mu_expert, gamma);

    // The dual: simplex weights on the margins, values on the flow rows.
    let raw_w: Vec<f64> = solution.z[margin..margin + k].iter().map(|v| v.max(0.0)).collect();
    let total: f64 = raw_w.iter().sum();
    if total <= 0.0 {
        return Err(fail(format!("{status} with no positive dual weight")));
    }
    let w: Vec<f64> = raw_w.iter().map(|v| v / total).collect();
    let values = &solution.z[flow..flow + n];
    let backup = solvers::bellman_backup(mdp, &features.reward(&w)?, values)?;
    let upper = (1.0 - gamma) * (dot(mdp.initial(), values) - dot(&w, mu_expert)) + backup.residual_max;
    let gap = upper - lower;
    if gap.is_nan() {
        return Err(fail(format!("{status} with a NaN game-value bracket")));
    }
    let certified = gap <= config.certificate_tolerance;
    let visitation = y.iter().map(|v| v / (1.0 - gamma)).collect();
    let outcome = BeyondOutcome {
        method: BeyondMethod::Lpal,
        mu_expert: mu_expert.to_vec(),
        history: vec![BeyondIteration { t: distance(mu_expert, &mu), w: w.clone(), mu: mu.clone(), policy: Some(0) }],
        policies: vec![policy],
        mus: vec![mu],
        weights: vec![1.0],
        w,
        iterations: solver_iterations,
        converged: certified,
        game_value: Some(GameValue { lower, upper }),
    };
    Ok(LpalSolution { visitation, game_value, outcome })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::test_support::two_states;

    #[test]
    fn lpal_balances_two_features_in_closed_form() {
        // mu_E = 0: the margin is min(y_0, y_1) over visitations with y_0 + y_1 = 1 and
        // y_0 >= 1 - gamma (the start); every split is reachable, so B = 1/2.
        let (mdp, phi) = two_states();
        let s = lpal_solution(&mdp, &phi, &[0.0, 0.0], &LpalConfig::default()).unwrap();
        assert!((s.game_value - 0.5).abs() < 1e-7, "B = {}", s.game_value);
        let total: f64 = s.visitation.iter().sum();
        assert!((total - 10.0).abs() < 1e-6);
        let gv = s.outcome.game_value.unwrap();
        assert!(gv.lower <= 0.5 + 1e-9 && gv.upper >= 0.5 - 1e-9, "{gv:?}");
        assert!((s.outcome.w[0] - 0.5).abs() < 1e-5, "w = {:?}", s.outcome.w);
    }

    #[test]
    fn solver_failures_are_errors_naming_the_status() {
        let (mdp, phi) = two_states();
        let one = DefaultSettings { verbose: false, max_iter: 1, ..DefaultSettings::default() };
        let err = lpal_with(&mdp, &phi, &[0.0, 0.0], &LpalConfig::default(), one).unwrap_err();
        assert_eq!(err.to_string(), "the lpal linear program was not solved: solver status MaxIterations");
        // A first solve too rough for the certificate is refined once, then accepted.
        let rough = DefaultSettings {
            verbose: false,
            tol_gap_abs: 1e-2,
            tol_gap_rel: 1e-2,
            tol_feas: 1e-2,
            ..DefaultSettings::default()
        };
        let first = lpal_attempt(&mdp, &phi, &[0.3, 0.2], &LpalConfig::default(), rough.clone()).unwrap();
        assert!(!first.outcome.converged, "the rough solve should not be certified");
        let refined = lpal_with(&mdp, &phi, &[0.3, 0.2], &LpalConfig::default(), rough).unwrap();
        let gv = refined.outcome.game_value.unwrap();
        assert!(gv.upper - gv.lower <= 1e-6, "{gv:?}");
        assert!(refined.outcome.converged);
        // A bracket no solve can meet: the refined answer comes back uncertified.
        let strict = LpalConfig { certificate_tolerance: 1e-300, ..LpalConfig::default() };
        let uncertified = lpal(&mdp, &phi, &[0.3, 0.2], &strict).unwrap();
        let gv = uncertified.game_value.unwrap();
        assert!(!uncertified.converged && gv.upper - gv.lower > 1e-300, "{gv:?}");
        assert!(gv.lower <= gv.upper + 1e-12 && (gv.lower - refined.game_value).abs() < 1e-6, "{gv:?}");
        let bad = LpalConfig { certificate_tolerance: 0.0, ..LpalConfig::default() };
        assert!(matches!(lpal(&mdp, &phi, &[0.0, 0.0], &bad), Err(IrlError::Config { .. })));
        assert!(matches!(lpal(&mdp, &phi, &[0.0], &LpalConfig::default()), Err(IrlError::Length { .. })));
    }
}
