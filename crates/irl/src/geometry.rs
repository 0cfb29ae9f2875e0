//! Convex-hull geometry of feature expectations: the max-margin step (Eq. 10-12), the
//! closest point of the hull (the QP at the end of Sec. 3) and Caratheodory's
//! reduction (footnote 6).
//!
//! See the crate documentation, "Numerics", for the scaling and the certificates.

use clarabel::algebra::CscMatrix;
use clarabel::solver::{DefaultSettings, DefaultSolver, IPSolver, SolverStatus, SupportedConeT};
use mdp_core::dot;

use crate::error::{IrlError, Result, check_finite, check_length, check_not_too_large};

/// Width of the primal-dual bracket on the distance, relative to the data scale
/// `c = max_j ||mu_j - mu_E||_inf`, below which a conic solution is accepted (see the
/// crate documentation, "Numerics").
pub const CERTIFICATE_TOLERANCE: f64 = 1e-6;

/// Mixture weights below this (after the QP) are set to zero before renormalising.
const WEIGHT_CUTOFF: f64 = 1e-9;

/// The point of the convex hull of some feature expectations closest to `mu_E`.
///
/// `distance` is certified (to [`CERTIFICATE_TOLERANCE`]) by the cone solver's
/// primal-dual bracket, and `weights` are, in the normal case, those of Wolfe's
/// active-set method, whose point meets the optimality condition
/// `(mu_j - point) . (mu_E - point) <= 0` for every `j` to round-off (tested to `1e-12`
/// of `max_j ||mu_j - mu_E||^2` in coordinates centred at `mu_E`, also on affinely
/// dependent points; `point` itself carries the round-off of the input's coordinates).
/// Only if that method stalls on round-off, or where the cone solver's point is closer
/// by more than round-off, are the weights the cone solver's (polished on its optimal face), which
/// are good to its `1e-8` and no better: where the points are affinely dependent many
/// weightings give nearly the same distance, and the point can then be off by more
/// than the distance is (7.7e-5 and 3.0e-9 on three collinear points).
#[derive(Debug, Clone, PartialEq)]
pub struct ClosestPoint {
    /// Simplex weights `lambda`, aligned with the input points.
    pub weights: Vec<f64>,
    /// `sum_j lambda_j mu_j`, recomputed from `weights`.
    pub point: Vec<f64>,
    /// `||mu_E - point||_2`, recomputed from `point`.
    pub distance: f64,
}

/// The max-margin step's answer: `w` with `||w||_2 <= 1` and the margin `t`.
#[derive(Debug, Clone)]
pub(crate) struct Margin {
    pub w: Vec<f64>,
    pub t: f64,
}

/// Checks a set of points against `mu_expert` and returns `k`.
fn check_points(mus: &[Vec<f64>], mu_expert: &[f64]) -> Result<usize> {
    let k = mu_expert.len();
    if k == 0 {
        return Err(IrlError::Empty("expert feature expectations"));
    }
    check_finite("expert feature expectations", mu_expert)?;
    check_not_too_large("expert feature expectations", mu_expert)?;
    if mus.is_empty() {
        return Err(IrlError::Empty("set of feature expectations"));
    }
    for mu in mus {
        // The expert's length is the one expected: say so, since either may be wrong.
        check_length("feature expectations of a policy, against the expert's,", mu, k)?;
        check_finite("feature expectations of a policy", mu)?;
        check_not_too_large("feature expectations of a policy", mu)?;
    }
    Ok(k)
}

/// `(mu_j - mu_E) / c` for every point, and `c = max_j ||mu_j - mu_E||_inf`.
fn centred(mus: &[Vec<f64>], mu_expert: &[f64]) -> (Vec<Vec<f64>>, f64) {
    let scale = mus.iter().flat_map(|mu| mu.iter().zip(mu_expert).map(|(a, b)| (a - b).abs())).fold(0.0, f64::max);
    let inv = if scale > 0.0 { 1.0 / scale } else { 0.0 };
    let d = mus.iter().map(|mu| mu.iter().zip(mu_expert).map(|(a, b)| (a - b) * inv).collect()).collect();
    (d, scale)
}

fn norm(x: &[f64]) -> f64 {
    dot(x, x).sqrt()
}

/// `sum_j weights_j points_j`.
fn combination(points: &[Vec<f64>], weights: &[f64]) -> Vec<f64> {
    let mut p = vec![0.0; points[0].len()];
    for (point, &l) in points.iter().zip(weights) {
        if l != 0.0 {
            p.iter_mut().zip(point).for_each(|(x, y)| *x += l * y);
        }
    }
    p
}

/// Non-negative weights summing to one: negatives and entries below
/// [`WEIGHT_CUTOFF`] (relative to the largest) become zero, the rest is rescaled.
/// `None` if nothing positive is left.
fn clean_simplex(raw: &[f64]) -> Option<Vec<f64>> {
    let max = raw.iter().copied().filter(|x| x.is_finite()).fold(0.0, f64::max);
    if max <= 0.0 {
        return None;
    }
    let mut w: Vec<f64> = raw.iter().map(|&x| if x.is_finite() && x > WEIGHT_CUTOFF * max { x } else { 0.0 }).collect();
    let sum: f64 = w.iter().sum();
    w.iter_mut().for_each(|x| *x /= sum);
    Some(w)
}

/// Bounds on the distance from the origin to the hull of the centred points
/// `d_j = (mu_j - mu_E) / c`. Any simplex `lambda` gives the upper bound
/// `||sum_j lambda_j d_j||`; any `w` gives, with `u = w / max(1, ||w||)`, the lower
/// bound `max(0, min_j -u . d_j)` (weak duality of Eq. 10-12).
fn upper_bound(d: &[Vec<f64>], lambda: &[f64]) -> f64 {
    norm(&combination(d, lambda))
}

fn lower_bound(d: &[Vec<f64>], w: &[f64]) -> f64 {
    margin(d, w).max(0.0)
}

/// The margin `min_j -u . d_j` that `u = w / max(1, ||w||)` attains (Eq. 10's objective).
fn margin(d: &[Vec<f64>], w: &[f64]) -> f64 {
    let scale = norm(w).max(1.0);
    d.iter().map(|dj| -dot(w, dj) / scale).fold(f64::INFINITY, f64::min)
}

/// Default Clarabel settings, silenced.
fn settings() -> DefaultSettings<f64> {
    DefaultSettings { verbose: false, ..DefaultSettings::default() }
}

/// Runs Clarabel and returns `(x, z)`, or the status as an error. The certificate is
/// checked by the caller, which knows how to read `x` and `z`.
struct Conic {
    p: CscMatrix<f64>,
    q: Vec<f64>,
    a: CscMatrix<f64>,
    b: Vec<f64>,
    cones: Vec<SupportedConeT<f64>>,
}

impl Conic {
    fn solve(&self, settings: DefaultSettings<f64>, problem: &'static str, iteration: Option<usize>) -> Result<Solved> {
        let fail = |status: String| IrlError::Solver { problem, status, iteration };
        let mut solver = DefaultSolver::new(&self.p, &self.q, &self.a, &self.b, &self.cones, settings)
            .map_err(|e| fail(format!("setup failed: {e}")))?;
        solver.solve();
        let s = &solver.solution;
        match s.status {
            SolverStatus::Solved | SolverStatus::AlmostSolved => {}
            status => return Err(fail(status.to_string())),
        }
        if s.x.iter().chain(&s.z).any(|v| !v.is_finite()) {
            return Err(fail(format!("{} with a non-finite solution", s.status)));
        }
        Ok(Solved { x: s.x.clone(), z: s.z.clone(), status: s.status })
    }
}

struct Solved {
    x: Vec<f64>,
    z: Vec<f64>,
    status: SolverStatus,
}

/// Refuses a solution whose bracket is wider than [`CERTIFICATE_TOLERANCE`].
fn certify(
    (lower, upper): (f64, f64),
    status: SolverStatus,
    problem: &'static str,
    iteration: Option<usize>,
) -> Result<()> {
    // The bounds bracket the optimum up to rounding: a lower bound above the upper one
    // by more than the tolerance is as suspect as a wide bracket.
    let gap = (upper - lower).abs();
    if gap <= CERTIFICATE_TOLERANCE {
        Ok(())
    } else {
        Err(IrlError::Solver {
            problem,
            status: format!(
                "{status} with primal-dual bracket [{lower:e}, {upper:e}] wider than {CERTIFICATE_TOLERANCE:e} (scaled)"
            ),
            iteration,
        })
    }
}

/// The max-margin step, Eq. 10-12: `max_{t, w} t` s.t. `w . mu_E >= w . mu_j + t` for
/// every `j`, `||w||_2 <= 1`, as a second-order cone program, certified by its
/// primal-dual bracket; then, where `mu_E` is outside the hull, made exact through the
/// closest point (Wolfe's method): `w = (mu_E - p) / ||mu_E - p||`.
pub(crate) fn max_margin(mus: &[Vec<f64>], mu_expert: &[f64], iteration: Option<usize>) -> Result<Margin> {
    max_margin_with(mus, mu_expert, iteration, settings())
}

/// [`max_margin`] with given solver settings (tests force failures through them).
pub(crate) fn max_margin_with(
    mus: &[Vec<f64>],
    mu_expert: &[f64],
    iteration: Option<usize>,
    settings: DefaultSettings<f64>,
) -> Result<Margin> {
    const PROBLEM: &str = "max-margin step";
    let k = check_points(mus, mu_expert)?;
    let n = mus.len();
    // d_j = (mu_j - mu_E) / c, so the margin rows read `d_j . w + t <= 0`.
    let (d, scale) = centred(mus, mu_expert);
    if scale == 0.0 {
        // Every mu_j equals mu_E: the margin is 0 whatever w.
        return Ok(Margin { w: vec![0.0; k], t: 0.0 });
    }
    // x = [w (k), t]; minimise -t.
    let mut q = vec![0.0; k + 1];
    q[k] = -1.0;
    // Rows 0..n:  d_j . w + t + s_j = 0,          s_j >= 0   (Eq. 11)
    // Row n:      0 + s = 1                       (the cone's head)
    // Rows n+1..: -w_c + s = 0                    (s_head, s_tail) in SOC (Eq. 12)
    let (mut rows, mut cols, mut vals) = (Vec::new(), Vec::new(), Vec::new());
    for (j, dj) in d.iter().enumerate() {
        for (c, &v) in dj.iter().enumerate() {
            if v != 0.0 {
                rows.push(j);
                cols.push(c);
                vals.push(v);
            }
        }
        rows.push(j);
        cols.push(k);
        vals.push(1.0);
    }
    for c in 0..k {
        rows.push(n + 1 + c);
        cols.push(c);
        vals.push(-1.0);
    }
    let mut b = vec![0.0; n + 1 + k];
    b[n] = 1.0;
    let conic = Conic {
        p: CscMatrix::zeros((k + 1, k + 1)),
        q,
        a: CscMatrix::new_from_triplets(n + 1 + k, k + 1, rows, cols, vals),
        b,
        cones: vec![SupportedConeT::NonnegativeConeT(n), SupportedConeT::SecondOrderConeT(k + 1)],
    };
    let solved = conic.solve(settings, PROBLEM, iteration)?;
    let w = solved.x[..k].to_vec();
    let t = solved.x[k];
    // The duals of the margin rows sum to one at the optimum (stationarity in t) and
    // are the closest-point weights: the dual problem is the QP of Sec. 3.
    let lambda = clean_simplex(&solved.z[..n]).ok_or_else(|| IrlError::Solver {
        problem: PROBLEM,
        status: format!("{} with no positive dual weight", solved.status),
        iteration,
    })?;
    let (lower, upper) = (lower_bound(&d, &w), upper_bound(&d, &lambda));
    certify((lower, upper), solved.status, PROBLEM, iteration)?;
    // The interior-point w is good to about the square root of the solver's tolerance
    // (the margin is flat to second order at the optimum: 1e-3 was measured). Where
    // mu_E is outside the hull the optimum is unique: the unit normal from the hull's
    // closest point x to mu_E (the SVM reading of Sec. 3), which Wolfe's method gives
    // to round-off; its t is the margin that w attains, `min_j w . (mu_E - mu_j)`. It
    // is taken where it attains the cone solver's margin up to round-off (the cone
    // solver's own w is near-optimal, so ties are the rule): not where mu_E is in the
    // hull up to round-off, whose normal is noise.
    if let Some(weights) = min_norm_point(&d) {
        let support: Vec<usize> = (0..n).filter(|&j| weights[j] > 0.0).collect();
        let x = affine_nearest(&d, &support).unwrap_or_else(|| combination(&d, &weights));
        let nx = norm(&x);
        if nx > EXACT_MARGIN_MIN {
            let exact: Vec<f64> = x.iter().map(|v| -v / nx).collect();
            let t_exact = margin(&d, &exact);
            // `lower` (at least 0) is the certified bound the cone solver's w attains.
            if t_exact >= margin(&d, &w).max(lower) - EXACT_MARGIN_MIN {
                return Ok(Margin { w: exact, t: t_exact.max(0.0) * scale + 0.0 });
            }
        }
    }
    // w = 0 is feasible with t = 0, so t* >= 0: a negative t is solver round-off.
    // (`+ 0.0` turns a -0 into 0.)
    // Rounding can order a tight bracket the wrong way by an ulp.
    Ok(Margin { w, t: t.clamp(lower.min(upper), lower.max(upper)) * scale + 0.0 })
}

/// Below this distance from the hull (in units of `c`, the data's scale) the max-margin
/// step keeps the cone solver's answer: `mu_E` is then in the hull up to round-off,
/// `t* = 0`, and no `w` is singled out. Also the round-off allowed when the exact `w`'s
/// margin is compared with the cone solver's.
const EXACT_MARGIN_MIN: f64 = 1e-12;

/// The point of the convex hull of `mus` closest to `mu_expert` (Sec. 3, after
/// Eq. 13): `min ||mu_E - mu||_2` s.t. `mu = sum_j lambda_j mu_j`, `lambda >= 0`,
/// `sum_j lambda_j = 1`.
///
/// Solved lifted to `x = [lambda, y, r]` with `y = M lambda - mu_E` (on centred,
/// scaled data), which keeps the problem sparse and well conditioned, minimising
/// `r >= ||y||_2`: the QP's second-order-cone form. Minimising `||y||^2` instead would
/// let the solver's absolute gap of 1e-8 on the objective leave the distance itself
/// uncertain by 1e-4 when `mu_E` is close to the hull. The weights are
/// cleaned (negatives and entries below 1e-9 of the largest set to zero, then
/// renormalised) and polished: on the optimal face that strict complementarity
/// names (`lambda_j` above its dual), the exact affine projection is solved by least
/// squares and kept if it stays in the simplex and is no farther. Then Wolfe's
/// min-norm-point algorithm solves the problem exactly (to round-off) and its weights
/// replace these whenever it ends; the cone solver's bracket still certifies the
/// distance. `point` and `distance` are recomputed from the final weights, so the
/// three fields agree exactly. Errors if the points are empty, of different
/// lengths, non-finite or beyond `1e150` in absolute value (where distances would
/// overflow), or if the solver does not return a certified optimum.
pub fn closest_point(mus: &[Vec<f64>], mu_expert: &[f64]) -> Result<ClosestPoint> {
    closest_point_with(mus, mu_expert, settings())
}

pub(crate) fn closest_point_with(
    mus: &[Vec<f64>],
    mu_expert: &[f64],
    settings: DefaultSettings<f64>,
) -> Result<ClosestPoint> {
    const PROBLEM: &str = "closest-point problem";
    let k = check_points(mus, mu_expert)?;
    let n = mus.len();
    let finish = |weights: Vec<f64>| {
        let point = combination(mus, &weights);
        let distance = norm(&point.iter().zip(mu_expert).map(|(p, e)| e - p).collect::<Vec<_>>());
        ClosestPoint { weights, point, distance }
    };
    let (d, scale) = centred(mus, mu_expert);
    if n == 1 || scale == 0.0 {
        let mut weights = vec![0.0; n];
        weights[0] = 1.0;
        return Ok(finish(weights));
    }
    // x = [lambda (n), y (k), r]; minimise r subject to ||y||_2 <= r. (The norm, not
    // its square: the solver's absolute gap then bounds the distance itself.)
    // Rows 0..k:       D lambda - y = 0   (zero cone)
    // Row k:           1' lambda = 1      (zero cone)
    // Rows k+1..k+1+n: -lambda + s = 0    (s >= 0)
    // Rows k+1+n..:    (r, y) - s = 0     (s in the second-order cone)
    let (mut rows, mut cols, mut vals) = (Vec::new(), Vec::new(), Vec::new());
    for (j, dj) in d.iter().enumerate() {
        for (r, &v) in dj.iter().enumerate() {
            if v != 0.0 {
                rows.push(r);
                cols.push(j);
                vals.push(v);
            }
        }
        rows.push(k);
        cols.push(j);
        vals.push(1.0);
        rows.push(k + 1 + j);
        cols.push(j);
        vals.push(-1.0);
    }
    let soc = k + 1 + n;
    for r in 0..k {
        rows.extend([r, soc + 1 + r]);
        cols.extend([n + r, n + r]);
        vals.extend([-1.0, -1.0]);
    }
    rows.push(soc);
    cols.push(n + k);
    vals.push(-1.0);
    let mut b = vec![0.0; soc + k + 1];
    b[k] = 1.0;
    let mut q = vec![0.0; n + k + 1];
    q[n + k] = 1.0;
    let conic = Conic {
        p: CscMatrix::zeros((n + k + 1, n + k + 1)),
        q,
        a: CscMatrix::new_from_triplets(soc + k + 1, n + k + 1, rows, cols, vals),
        b,
        cones: vec![
            SupportedConeT::ZeroConeT(k + 1),
            SupportedConeT::NonnegativeConeT(n),
            SupportedConeT::SecondOrderConeT(k + 1),
        ],
    };
    let solved = conic.solve(settings, PROBLEM, None)?;
    let mut weights = clean_simplex(&solved.x[..n]).ok_or_else(|| IrlError::Solver {
        problem: PROBLEM,
        status: format!("{} with no positive weight", solved.status),
        iteration: None,
    })?;
    // Strict complementarity names the optimal face: lambda_j > 0 = z_j on it,
    // lambda_j = 0 < z_j off it (z_j: the dual of lambda_j >= 0).
    let face: Vec<f64> = weights.iter().zip(&solved.z[k + 1..]).map(|(&l, &z)| if l > z { l } else { 0.0 }).collect();
    if let Some(polished) = polish(&d, &face)
        && norm(&combination(&d, &polished)) <= norm(&combination(&d, &weights))
    {
        weights = polished;
    }
    // Where the points are nearly affinely dependent the interior-point support can
    // carry spurious points, and then the face's projection leaves the simplex.
    // Wolfe's active-set method finds the exact face from scratch, and its answer meets
    // the optimality condition to round-off, so it is taken whenever it ends. (Its
    // distance cannot tell it from the others' near the optimum: the distance is flat to
    // second order there, so weights off by 1e-12 give the same distance to the bit.)
    // Only a cone answer closer by more than round-off (of the centred data, whose
    // entries are at most 1) is kept: where round-off stalls Wolfe's method early.
    if let Some(exact) = min_norm_point(&d)
        && norm(&combination(&d, &exact)) <= norm(&combination(&d, &weights)) + 1e-14
    {
        weights = exact;
    }
    // Certificate: the duals of the rows `D lambda - y = 0` are the max-margin `w`
    // (up to sign; both signs give valid bounds), and `-y / ||y||` from the cleaned
    // point is another candidate.
    let y = combination(&d, &weights);
    let ny = norm(&y);
    let from_point: Vec<f64> = if ny > 0.0 { y.iter().map(|v| -v / ny).collect() } else { vec![0.0; k] };
    let dual = &solved.z[..k];
    let negated: Vec<f64> = dual.iter().map(|v| -v).collect();
    let lower = [&from_point[..], dual, &negated].iter().map(|u| lower_bound(&d, u)).fold(0.0, f64::max);
    certify((lower, ny), solved.status, PROBLEM, None)?;
    Ok(finish(weights))
}

/// Active-set polish of interior-point weights: on their support `S`, the exact
/// minimiser of `||sum_{j in S} lambda_j d_j||` subject to `sum lambda = 1` (the
/// projection of the origin onto the affine hull of the support), by least squares
/// in `lambda_j, j != r`, with `lambda_r = 1 - sum_{j != r} lambda_j` for the `r` of
/// largest weight. `None` if the support's points are affinely dependent (to 1e-12) or
/// the minimiser leaves the simplex, i.e. the interior-point support was not the
/// optimal face.
fn polish(d: &[Vec<f64>], weights: &[f64]) -> Option<Vec<f64>> {
    let support: Vec<usize> = (0..weights.len()).filter(|&j| weights[j] > 0.0).collect();
    let r = *support.iter().max_by(|&&a, &&b| weights[a].total_cmp(&weights[b]))?;
    let others: Vec<usize> = support.iter().copied().filter(|&j| j != r).collect();
    let mut polished = vec![0.0; weights.len()];
    if others.is_empty() {
        polished[r] = 1.0;
        return Some(polished);
    }
    // Normal equations G x = h with G = E'E, h = -E' d_r, E = [d_j - d_r].
    let m = others.len();
    let e: Vec<Vec<f64>> = others.iter().map(|&j| d[j].iter().zip(&d[r]).map(|(a, b)| a - b).collect()).collect();
    let mut g = vec![0.0; m * (m + 1)];
    for a in 0..m {
        for b in 0..m {
            g[a * (m + 1) + b] = dot(&e[a], &e[b]);
        }
        g[a * (m + 1) + m] = -dot(&e[a], &d[r]);
    }
    let x = solve_augmented(&mut g, m)?;
    for (&j, &xj) in others.iter().zip(&x) {
        polished[j] = xj;
    }
    polished[r] = 1.0 - x.iter().sum::<f64>();
    if polished.iter().any(|l| l.is_nan() || *l < -1e-12) {
        return None;
    }
    clean_simplex(&polished)
}

/// Tests of [`min_norm_point`]: the optimality gap `x . x - min_j d_j . x` at which it
/// stops, relative to `||x|| max_j ||d_j||` (the size of the round-off in `d_j . x`:
/// a gap relative to `max_j ||d_j||^2` would let the distance be off by its square
/// root), the gap, relative to `max_j ||d_j||^2`, below which a point where round-off
/// stalls it is still returned, and positive weights.
const WOLFE_OPTIMALITY: f64 = 1e-15;
const WOLFE_STALL: f64 = 1e-12;
const WOLFE_POSITIVE: f64 = 1e-12;

/// Wolfe's min-norm-point algorithm (P. Wolfe, *Finding the nearest point in a
/// polytope*, Math. Programming 11, 1976): the simplex weights of the point of the
/// hull of `d` nearest the origin. An active-set method: its set `S` (the corral)
/// stays affinely independent; each major cycle adds the point most opposed to the
/// current `x`, each minor cycle moves to the affine hull's nearest point or, if that
/// leaves the simplex, as far towards it as the simplex allows, dropping the weights
/// that reach zero. It ends when no point is beyond the plane through `x` normal to
/// it: the optimality condition `d_j . x >= x . x` for all `j`, to round-off. If
/// round-off stalls it first, the last point is returned if its gap is below
/// [`WOLFE_STALL`], else `None` (the caller keeps its other answer).
fn min_norm_point(d: &[Vec<f64>]) -> Option<Vec<f64>> {
    let n = d.len();
    let squares: Vec<f64> = d.iter().map(|x| dot(x, x)).collect();
    let largest = squares.iter().copied().fold(0.0, f64::max);
    let longest = largest.sqrt();
    let first = (0..n).min_by(|&a, &b| squares[a].total_cmp(&squares[b]))?;
    let (mut corral, mut lambda) = (vec![first], vec![1.0]);
    let mut x = d[first].clone();
    let weights = |corral: &[usize], lambda: &[f64]| {
        let mut weights = vec![0.0; n];
        corral.iter().zip(lambda).for_each(|(&i, &l)| weights[i] = l);
        weights
    };
    // Each major cycle lowers ||x|| strictly (Wolfe's theorem), so no corral repeats;
    // the cap only bounds a run that round-off stalls.
    for _ in 0..10 * n + 100 {
        let (j, v) = (0..n).map(|j| (j, dot(&d[j], &x))).min_by(|a, b| a.1.total_cmp(&b.1))?;
        let gap = dot(&x, &x) - v;
        if gap <= WOLFE_OPTIMALITY * longest * norm(&x) {
            return Some(weights(&corral, &lambda));
        }
        let stalled = (gap <= WOLFE_STALL * largest).then(|| weights(&corral, &lambda));
        if corral.contains(&j) {
            return stalled;
        }
        corral.push(j);
        lambda.push(0.0);
        loop {
            let Some(alpha) = affine_minimizer(d, &corral) else {
                return stalled;
            };
            if alpha.iter().all(|&a| a > WOLFE_POSITIVE) {
                lambda = alpha;
                break;
            }
            // The largest step from lambda towards alpha that stays in the simplex.
            let (hit, theta) = lambda
                .iter()
                .zip(&alpha)
                .enumerate()
                .filter(|(_, (_, a))| **a <= WOLFE_POSITIVE)
                .map(|(i, (&l, &a))| (i, if l - a > 0.0 { l / (l - a) } else { 0.0 }))
                .min_by(|a, b| a.1.total_cmp(&b.1))?;
            if corral[hit] == j && theta == 0.0 {
                return stalled;
            }
            lambda.iter_mut().zip(&alpha).for_each(|(l, a)| *l = (1.0 - theta) * *l + theta * a);
            lambda[hit] = 0.0;
            let kept: Vec<(usize, f64)> =
                corral.iter().copied().zip(lambda.iter().copied()).filter(|&(_, l)| l > WOLFE_POSITIVE).collect();
            corral = kept.iter().map(|&(i, _)| i).collect();
            lambda = kept.iter().map(|&(_, l)| l).collect();
            if corral.is_empty() {
                return stalled;
            }
            let sum: f64 = lambda.iter().sum();
            lambda.iter_mut().for_each(|l| *l /= sum);
        }
        x = vec![0.0; d[0].len()];
        for (&i, &l) in corral.iter().zip(&lambda) {
            x.iter_mut().zip(&d[i]).for_each(|(xi, di)| *xi += l * di);
        }
    }
    None
}

/// The weights (summing to one, aligned with `corral`) of the point of the affine hull
/// of `d[corral]` nearest the origin: `d_r + E beta` with `E = [d_j - d_r]`, `r` the
/// first of the corral, `beta` the least-squares solution by a QR factorisation of
/// `E` (classical Gram-Schmidt, orthogonalised twice). `None` if the points are
/// affinely dependent to `1e-12`.
fn affine_minimizer(d: &[Vec<f64>], corral: &[usize]) -> Option<Vec<f64>> {
    let base = &d[corral[0]];
    let m = corral.len() - 1;
    let (q, r) = differences_qr(d, corral)?;
    // R beta = -Q' d_r, by back substitution.
    let mut beta: Vec<f64> = q.iter().map(|qi| -dot(qi, base)).collect();
    for i in (0..m).rev() {
        let known: f64 = (i + 1..m).map(|c| r[i * m + c] * beta[c]).sum();
        beta[i] = (beta[i] - known) / r[i * m + i];
    }
    let mut weights = Vec::with_capacity(m + 1);
    weights.push(1.0 - beta.iter().sum::<f64>());
    weights.extend(beta);
    Some(weights)
}

/// The point of the affine hull of `d[corral]` nearest the origin, as the component of
/// `d_r` orthogonal to the differences `d_j - d_r` (projected out twice): unlike
/// `sum_j lambda_j d_j`, whose round-off is absolute (of the size of the points), its
/// direction stays accurate when it is far smaller than the points.
fn affine_nearest(d: &[Vec<f64>], corral: &[usize]) -> Option<Vec<f64>> {
    let (q, _) = differences_qr(d, corral)?;
    let mut x = d[corral[0]].clone();
    for _ in 0..2 {
        for qi in &q {
            let h = dot(qi, &x);
            x.iter_mut().zip(qi).for_each(|(xk, qk)| *xk -= h * qk);
        }
    }
    Some(x)
}

/// `Q` (columns as vectors) and `R` (`m x m`, row-major) of `E = [d_j - d_r]`, `r` the
/// first of the corral, by classical Gram-Schmidt orthogonalised twice; `None` if the
/// points are affinely dependent to `1e-12`.
fn differences_qr(d: &[Vec<f64>], corral: &[usize]) -> Option<(Vec<Vec<f64>>, Vec<f64>)> {
    let base = &d[corral[0]];
    let m = corral.len() - 1;
    let mut q: Vec<Vec<f64>> = Vec::with_capacity(m);
    let mut r = vec![0.0; m * m];
    for (c, &j) in corral[1..].iter().enumerate() {
        let mut v: Vec<f64> = d[j].iter().zip(base).map(|(a, b)| a - b).collect();
        let length = norm(&v);
        for _ in 0..2 {
            for (i, qi) in q.iter().enumerate() {
                let h = dot(qi, &v);
                r[i * m + c] += h;
                v.iter_mut().zip(qi).for_each(|(vk, qk)| *vk -= h * qk);
            }
        }
        let rest = norm(&v);
        if rest.is_nan() || rest <= 1e-12 * length {
            return None;
        }
        r[c * m + c] = rest;
        v.iter_mut().for_each(|vk| *vk /= rest);
        q.push(v);
    }
    Some((q, r))
}

/// Solves the `m x m` system stored row-major with its right-hand side as column
/// `m` (`m x (m + 1)`), by Gaussian elimination with partial pivoting; `None` if a
/// pivot falls below `1e-12` of the largest diagonal entry.
fn solve_augmented(g: &mut [f64], m: usize) -> Option<Vec<f64>> {
    let w = m + 1;
    let tiny = 1e-12 * (0..m).map(|i| g[i * w + i].abs()).fold(0.0, f64::max);
    for col in 0..m {
        let pivot_row = (col..m).max_by(|&a, &b| g[a * w + col].abs().total_cmp(&g[b * w + col].abs()))?;
        let pivot = g[pivot_row * w + col].abs();
        if pivot.is_nan() || pivot <= tiny {
            return None;
        }
        if pivot_row != col {
            for c in 0..w {
                g.swap(pivot_row * w + c, col * w + c);
            }
        }
        for r in col + 1..m {
            let f = g[r * w + col] / g[col * w + col];
            if f != 0.0 {
                for c in col..w {
                    g[r * w + c] -= f * g[col * w + c];
                }
            }
        }
    }
    let mut x = vec![0.0; m];
    for i in (0..m).rev() {
        let tail: f64 = (i + 1..m).map(|c| g[i * w + c] * x[c]).sum();
        x[i] = (g[i * w + m] - tail) / g[i * w + i];
    }
    Some(x)
}

/// Caratheodory's reduction (footnote 6): weights with the same combination
/// `sum_j lambda_j mu_j` (and the same sum) supported on at most `k + 1` points.
///
/// While the support has more than `k + 1` points, the `(k + 1) x |support|` matrix
/// `[M; 1']` restricted to the support has a null vector `v` (`M v = 0`,
/// `sum v = 0`); moving along `-v` until the first weight hits zero keeps the point
/// and the sum and drops one point. The null vector comes from Gauss-Jordan
/// elimination with full pivoting on rows scaled to `[-1, 1]`, so it is accurate to
/// round-off whatever the conditioning of the points.
///
/// `weights` must be finite and non-negative with a positive sum, one per point.
pub fn caratheodory(mus: &[Vec<f64>], weights: &[f64]) -> Result<Vec<f64>> {
    if mus.is_empty() {
        return Err(IrlError::Empty("set of feature expectations"));
    }
    let k = mus[0].len();
    for mu in mus {
        check_length("feature expectations of a policy", mu, k)?;
        check_finite("feature expectations of a policy", mu)?;
    }
    check_length("mixture weights", weights, mus.len())?;
    check_finite("mixture weights", weights)?;
    if let Some(index) = weights.iter().position(|&w| w < 0.0) {
        return Err(IrlError::Negative { what: "mixture weights", index, value: weights[index] });
    }
    if weights.iter().all(|&w| w == 0.0) {
        return Err(IrlError::Empty("support of the mixture weights"));
    }
    let total: f64 = weights.iter().sum();
    let mut lambda = weights.to_vec();
    let mut support: Vec<usize> = (0..mus.len()).filter(|&j| lambda[j] > 0.0).collect();
    let scale = support.iter().flat_map(|&j| mus[j].iter()).fold(0.0, |m: f64, x| m.max(x.abs()));
    let inv = if scale > 0.0 { 1.0 / scale } else { 1.0 };
    while support.len() > k + 1 {
        let m = k + 1;
        let s = support.len();
        let mut a = vec![0.0; m * s];
        for (col, &j) in support.iter().enumerate() {
            for r in 0..k {
                a[r * s + col] = mus[j][r] * inv;
            }
            a[k * s + col] = 1.0;
        }
        let mut v = null_vector(&mut a, m, s);
        if !v.iter().any(|&x| x > 0.0) {
            v.iter_mut().for_each(|x| *x = -*x);
        }
        let (hit, step) = support
            .iter()
            .zip(&v)
            .enumerate()
            .filter(|(_, (_, vj))| **vj > 0.0)
            .map(|(col, (&j, &vj))| (col, lambda[j] / vj))
            .fold((usize::MAX, f64::INFINITY), |best, cur| if cur.1 < best.1 { cur } else { best });
        assert!(hit != usize::MAX, "a null vector with sum 0 has a positive entry");
        for (col, &j) in support.iter().enumerate() {
            lambda[j] = if col == hit { 0.0 } else { (lambda[j] - step * v[col]).max(0.0) };
        }
        support.retain(|&j| lambda[j] > 0.0);
    }
    let sum: f64 = lambda.iter().sum();
    lambda.iter_mut().for_each(|x| *x *= total / sum);
    Ok(lambda)
}

/// A null vector of the row-major `m x s` matrix `a` (`s > m`), by Gauss-Jordan
/// elimination with full pivoting; `a` is overwritten. Pivots below `1e-12` of the
/// largest entry count as zero, which only adds free columns.
fn null_vector(a: &mut [f64], m: usize, s: usize) -> Vec<f64> {
    debug_assert!(s > m);
    let tiny = 1e-12 * a.iter().fold(0.0, |x: f64, y| x.max(y.abs()));
    let mut perm: Vec<usize> = (0..s).collect();
    let mut rank = 0;
    while rank < m {
        // Full pivot search over the remaining block.
        let (mut pr, mut pc, mut best) = (rank, rank, 0.0);
        for r in rank..m {
            for c in rank..s {
                let v = a[r * s + perm[c]].abs();
                if v > best {
                    (pr, pc, best) = (r, c, v);
                }
            }
        }
        if best <= tiny {
            break;
        }
        if pr != rank {
            for c in 0..s {
                a.swap(pr * s + c, rank * s + c);
            }
        }
        perm.swap(pc, rank);
        let col = perm[rank];
        let pivot = a[rank * s + col];
        for c in 0..s {
            a[rank * s + c] /= pivot;
        }
        for r in 0..m {
            if r != rank {
                let f = a[r * s + col];
                if f != 0.0 {
                    for c in 0..s {
                        a[r * s + c] -= f * a[rank * s + c];
                    }
                }
            }
        }
        rank += 1;
    }
    // Free column perm[rank] gets 1; pivot variable i gets -a[i, free].
    let free = perm[rank];
    let mut v = vec![0.0; s];
    v[free] = 1.0;
    for i in 0..rank {
        v[perm[i]] = -a[i * s + free];
    }
    v
}

#[cfg(test)]
mod tests {
    #[test]
    fn a_bracket_inverted_by_rounding_is_accepted_and_a_wrong_one_is_not() {
        // Seen on a 128x128 instance: lower = 2.073230632363944 > upper = 2.0732306323639436.
        let (lower, upper) = (2.073230632363944, 2.0732306323639436);
        assert!(certify((lower, upper), SolverStatus::Solved, "test", Some(1)).is_ok());
        assert!(certify((upper + 1e-3, upper), SolverStatus::Solved, "test", Some(1)).is_err());
    }

    use super::*;

    #[test]
    fn on_collinear_points_the_distance_and_the_point_are_exact() {
        // Three points on the x axis; mu_E = (1.5, 1): the closest point is (1.5, 0),
        // at distance 1, reached by many weightings of the three. (The cone solver's
        // weights alone were 7.7e-5 off in the point and 3.0e-9 in the distance.)
        let mus = [vec![0.0, 0.0], vec![1.0, 0.0], vec![2.0, 0.0]];
        let c = closest_point(&mus, &[1.5, 1.0]).unwrap();
        assert!((c.distance - 1.0).abs() <= 1e-15, "{}", c.distance);
        let off = ((c.point[0] - 1.5).powi(2) + c.point[1].powi(2)).sqrt();
        assert!(off <= 1e-15, "{:?}", c.point);
    }
    use rand::{RngExt, SeedableRng, rngs::StdRng};

    /// The closest point is polished to round-off; the SOCP is good to its 1e-8.
    const TOL: f64 = 1e-11;
    const SOCP_TOL: f64 = 1e-7;

    #[track_caller]
    fn check_closest(mus: &[Vec<f64>], e: &[f64], point: &[f64], distance: f64) -> ClosestPoint {
        let cp = closest_point(mus, e).unwrap();
        assert!((cp.distance - distance).abs() < TOL, "distance {} expected {distance}", cp.distance);
        for (a, b) in cp.point.iter().zip(point) {
            assert!((a - b).abs() < TOL, "point {:?} expected {point:?}", cp.point);
        }
        assert!((cp.weights.iter().sum::<f64>() - 1.0).abs() < 1e-12);
        assert!(cp.weights.iter().all(|&w| w >= 0.0));
        cp
    }

    #[test]
    fn closest_point_matches_closed_forms_in_2d() {
        // Segment [(0,0), (2,0)], mu_E = (1, 1): the foot of the perpendicular (1, 0).
        let seg = [vec![0.0, 0.0], vec![2.0, 0.0]];
        let cp = check_closest(&seg, &[1.0, 1.0], &[1.0, 0.0], 1.0);
        assert!((cp.weights[0] - 0.5).abs() < TOL);
        // Beyond the end of the segment: the end point.
        let cp = check_closest(&seg, &[3.0, 4.0], &[2.0, 0.0], 17f64.sqrt());
        assert!(cp.weights[0].abs() < TOL);
        // Triangle (0,0), (1,0), (0,1): mu_E = (1, 1) projects to (1/2, 1/2) on the
        // hypotenuse; (-1, -1) to the vertex (0, 0); an interior point to itself.
        let tri = [vec![0.0, 0.0], vec![1.0, 0.0], vec![0.0, 1.0]];
        let cp = check_closest(&tri, &[1.0, 1.0], &[0.5, 0.5], 0.5f64.sqrt());
        assert!(cp.weights[0].abs() < TOL);
        let cp = check_closest(&tri, &[-1.0, -1.0], &[0.0, 0.0], 2f64.sqrt());
        assert!((cp.weights[0] - 1.0).abs() < TOL);
        check_closest(&tri, &[0.2, 0.3], &[0.2, 0.3], 0.0);
        // At the scale of gamma = 0.99 (mu up to 100) the answer scales exactly.
        let big: Vec<Vec<f64>> = tri.iter().map(|p| p.iter().map(|x| 100.0 * x).collect()).collect();
        check_closest(&big, &[100.0, 100.0], &[50.0, 50.0], 50.0 * 2f64.sqrt());
        // One point, and points all equal to mu_E.
        check_closest(&[vec![1.0, 2.0]], &[0.0, 0.0], &[1.0, 2.0], 5f64.sqrt());
        check_closest(&[vec![1.0, 2.0], vec![1.0, 2.0]], &[1.0, 2.0], &[1.0, 2.0], 0.0);
    }

    /// How far the point of `weights` is from the hull's closest to `e`: the largest
    /// `(mu_j - p) . (e - p)` (the optimality condition of a projection onto a convex
    /// set, which is `<= 0` for every `j` exactly at the closest point), over
    /// `max_j ||mu_j - e||^2`.
    fn violation(mus: &[Vec<f64>], e: &[f64], weights: &[f64]) -> f64 {
        let p = combination(mus, weights);
        let to_e: Vec<f64> = e.iter().zip(&p).map(|(a, b)| a - b).collect();
        let size = mus.iter().map(|mu| mu.iter().zip(e).map(|(a, b)| (a - b).powi(2)).sum::<f64>()).fold(0.0, f64::max);
        let worst = mus.iter().map(|mu| dot(&mu.iter().zip(&p).map(|(a, b)| a - b).collect::<Vec<_>>(), &to_e));
        worst.fold(f64::NEG_INFINITY, f64::max) / size
    }

    #[test]
    fn nearly_dependent_points_get_the_exact_closest_point() {
        // mu_E and the 15 mu^(i) of a projection run (`apprentice learn --exact-expert
        // --method projection --seed 13` on a random 7-feature MDP, gamma = 0.99, found by
        // an outside review): the cone solver's support carried three spurious points,
        // so the face's projection left the simplex and the distance was 3.9e-7 (1.1e-4
        // relative) above the exact one, (mu_9 - p) . (mu_E - p) = 9.3e-5 > 0.
        let e = [
            43.63462323902048,
            27.291568934738738,
            39.53140947799874,
            26.623154795687295,
            55.58901952860782,
            10.789711346458157,
            53.587647871406595,
        ];
        #[rustfmt::skip]
        let mus = [
            [31.717931458578505, 27.99527897964364, 22.290200827737053, 17.98865408380657, 37.85994980429576, 35.6157443861746, 40.08934971483467],
            [42.63437745993469, 27.797421217304763, 39.378280706503055, 26.635377033528556, 56.57268359004704, 10.471673649013136, 53.30277048103175],
            [50.989695157174936, 23.094410394980546, 32.32558643321584, 15.412740703450783, 32.420983173918714, 32.870544299302125, 35.13384435859949],
            [37.73788548155599, 26.765471702413684, 49.28590488710441, 30.761139964200943, 34.91954721490163, 26.041821646950684, 60.01656511947871],
            [50.302679342196086, 22.344171461738785, 38.91069695735658, 16.209434511942714, 45.05869185026091, 10.920425880536337, 48.753078234025516],
            [50.8044471683478, 27.426556808248524, 36.8381669132675, 22.895625174405893, 55.53848377912894, 10.624426714821853, 52.30460394694441],
            [37.13264091891109, 25.93784822124883, 48.63325018028134, 31.101089527555924, 39.47576678553643, 22.93706488475158, 61.27908167385583],
            [43.74444072873021, 27.30593772119683, 39.39016136284916, 26.566982312826074, 55.48428094188575, 10.640067571892473, 53.62733458375601],
            [16.590435319477383, 30.956151234852356, 48.469227098100404, 47.555329108902164, 23.21983574527702, 65.13370837396894, 25.465524685177428],
            [20.73199839904221, 20.186296997783785, 59.31570744934603, 28.430857106729, 37.65872343441536, 43.14668231247715, 34.728470023882515],
            [30.940016707976994, 30.05793950662701, 43.06122323648161, 26.593717852938074, 57.83501925082231, 21.919868587852022, 54.15574315720003],
            [39.435178089784216, 27.047049683556093, 40.47621913847153, 26.971361656837924, 57.93023834162582, 14.43184778565653, 53.603124630013866],
            [42.53145969722177, 27.726131047672464, 39.46855429609782, 26.7115618268715, 56.63355812228486, 10.582984725352695, 53.26403245639545],
            [50.62089879520794, 27.415715455027108, 36.98967603111474, 23.012601696761042, 55.65516311787053, 10.76795745740191, 52.284348989575314],
            [43.63422140126519, 27.290186741838003, 39.529308311848844, 26.62450748555824, 55.58894058237614, 10.791200822839027, 53.590542338116364],
        ];
        let mus: Vec<Vec<f64>> = mus.iter().map(|m| m.to_vec()).collect();
        let cp = closest_point(&mus, &e).unwrap();
        let v = violation(&mus, &e, &cp.weights);
        assert!(v <= 1e-13, "violation {v:e}, distance {}", cp.distance);
        assert!(cp.weights.iter().all(|&w| w >= 0.0) && (cp.weights.iter().sum::<f64>() - 1.0).abs() < 1e-15);
        // The support is the optimal face: five points, each with its weight.
        assert_eq!(cp.weights.iter().filter(|&&w| w > 0.0).count(), 5, "{:?}", cp.weights);
    }

    #[test]
    fn a_nearly_flat_simplex_around_mu_e_gets_distance_zero() {
        // Four points in R^6 on a slab 1e-5 thick with mu_E their centroid (an outside
        // review's case): Wolfe's method stopped by a gap test relative to max ||d_j||^2
        // returned a point 6.2e-7 away, where weights of 1/4 give 5.9e-15.
        let mus = vec![
            vec![
                57.85171135028164,
                -3.225492407101976,
                -12.384022373668463,
                38.25992750389975,
                -19.264697295598037,
                34.732895678410344,
            ],
            vec![
                54.507182985402316,
                -1.8805182938477905,
                -45.11392092535354,
                -6.685930233883685,
                22.28628354809148,
                86.59453478261942,
            ],
            vec![
                50.7124332212116,
                1.357722429123595,
                -45.181377239631075,
                -10.337190306721174,
                27.030654421703918,
                89.1850370483174,
            ],
            vec![
                41.573960842026445,
                9.186809150109733,
                -44.67737614519771,
                -18.278903724498722,
                37.69369497988263,
                94.41209384559146,
            ],
        ];
        let e = [
            51.1613220997305,
            1.3596302195708874,
            -36.8391741709627,
            0.7394758096990397,
            16.936483913519993,
            76.23114033873466,
        ];
        let cp = closest_point(&mus, &e).unwrap();
        assert!(cp.distance <= 1e-13, "distance {:e}, weights {:?}", cp.distance, cp.weights);
    }

    /// Case `case` of a random set: 1 to 6 features, up to `3 k + 4` points in
    /// `[0, 100]^k`; every third set on a random line or plane through its first point,
    /// with a point repeated (which makes the conic support ambiguous); `mu_E` at the
    /// points' centre moved by up to `spreads[case % 3] / 2` in each entry.
    fn random_set(rng: &mut StdRng, case: usize, spreads: [f64; 3]) -> (Vec<Vec<f64>>, Vec<f64>) {
        let k = 1 + case % 6;
        let n = 1 + rng.random_range(0..3 * k + 4);
        let mut mus: Vec<Vec<f64>> = (0..n).map(|_| (0..k).map(|_| 100.0 * rng.random::<f64>()).collect()).collect();
        if case.is_multiple_of(3) && n > 2 {
            let dirs: Vec<Vec<f64>> = (0..2).map(|_| (0..k).map(|_| rng.random::<f64>() - 0.5).collect()).collect();
            let base = mus[0].clone();
            for mu in mus.iter_mut().skip(1) {
                let (a, b) =
                    (rng.random::<f64>() * 50.0, if case.is_multiple_of(2) { 0.0 } else { rng.random::<f64>() * 50.0 });
                *mu = (0..k).map(|i| base[i] + a * dirs[0][i] + b * dirs[1][i]).collect();
            }
            mus[n - 1] = mus[1].clone();
        }
        let centre = combination(&mus, &vec![1.0 / n as f64; n]);
        let spread = spreads[case % 3];
        let e = centre.iter().map(|c| c + spread * (rng.random::<f64>() - 0.5)).collect();
        (mus, e)
    }

    #[test]
    fn the_closest_point_meets_its_optimality_condition_on_random_and_degenerate_sets() {
        let mut rng = StdRng::seed_from_u64(5);
        let mut worst: f64 = 0.0;
        for case in 0..300 {
            let (mus, e) = random_set(&mut rng, case, [30.0, 1e-3, 0.0]);
            let cp = closest_point(&mus, &e).unwrap();
            assert!(cp.weights.iter().all(|&w| w >= 0.0) && (cp.weights.iter().sum::<f64>() - 1.0).abs() < 1e-14);
            worst = worst.max(violation(&mus, &e, &cp.weights));
        }
        eprintln!("worst optimality violation {worst:e}");
        assert!(worst <= 1e-12, "{worst:e}");
    }

    #[test]
    fn max_margin_is_the_distance_to_the_hull_and_w_is_the_normal() {
        // Duality (Sec. 3): t* = distance to the hull, w* = unit normal, to round-off.
        let tri = [vec![0.0, 0.0], vec![1.0, 0.0], vec![0.0, 1.0]];
        let m = max_margin(&tri, &[1.0, 1.0], None).unwrap();
        assert!((m.t - 0.5f64.sqrt()).abs() < 1e-15);
        let s = 0.5f64.sqrt();
        assert!((m.w[0] - s).abs() < 1e-15 && (m.w[1] - s).abs() < 1e-15, "w = {:?}", m.w);
        // Inside the hull the margin is 0 (w = 0 is optimal): the cone solver's answer.
        let m = max_margin(&tri, &[0.2, 0.3], None).unwrap();
        assert!(m.t.abs() < SOCP_TOL);
        // A single point: t = ||mu_E - mu_0||, w = (mu_E - mu_0) / t.
        let m = max_margin(&[vec![30.0, 0.0, 40.0]], &[0.0; 3], None).unwrap();
        assert!((m.t - 50.0).abs() < 1e-13);
        assert!((m.w[0] + 0.6).abs() < 1e-15 && (m.w[2] + 0.8).abs() < 1e-15);
    }

    #[test]
    fn max_margin_has_no_duality_gap_on_random_and_degenerate_sets() {
        // Weak duality: for any w in the unit ball and any point p of the hull,
        // min_j w . (mu_E - mu_j) <= t* <= ||mu_E - p||. A w whose margin meets the
        // distance of some hull point is optimal, whoever found the point.
        let mut rng = StdRng::seed_from_u64(8);
        let mut worst: f64 = 0.0;
        for case in 0..300 {
            let (mus, e) = random_set(&mut rng, case, [300.0, 30.0, 1e-2]);
            let m = max_margin(&mus, &e, None).unwrap();
            let margin = mus
                .iter()
                .map(|mu| m.w.iter().zip(&e).zip(mu).map(|((w, a), b)| w * (a - b)).sum::<f64>())
                .fold(f64::INFINITY, f64::min);
            let cp = closest_point(&mus, &e).unwrap();
            if cp.distance > 1e-6 {
                assert!(norm(&m.w) <= 1.0 + 1e-15, "||w|| = {}", norm(&m.w));
                assert!((m.t - margin).abs() <= 1e-12 * 100.0, "t {} but w attains {margin}", m.t);
                // In units of the data's scale c: near the hull w's direction is only
                // as good as x = p - mu_E, whose round-off is absolute (about 1e-16 c).
                let c = mus.iter().flat_map(|mu| mu.iter().zip(&e).map(|(a, b)| (a - b).abs())).fold(0.0, f64::max);
                worst = worst.max((cp.distance - margin) / c);
            } else {
                // mu_E in the hull: t* = 0, the cone solver's answer, to its tolerance.
                assert!(m.t.abs() <= SOCP_TOL * 100.0 && margin.abs() <= SOCP_TOL * 100.0, "{} {margin}", m.t);
            }
        }
        eprintln!("worst duality gap {worst:e} of the data's scale");
        assert!(worst <= 1e-13, "{worst:e}");
    }

    #[test]
    fn solver_failures_are_errors() {
        let tri = [vec![0.0, 0.0], vec![1.0, 0.0], vec![0.0, 1.0]];
        let one = DefaultSettings { verbose: false, max_iter: 1, ..DefaultSettings::default() };
        let err = max_margin_with(&tri, &[1.0, 1.0], Some(3), one.clone()).unwrap_err();
        assert!(
            matches!(&err, IrlError::Solver { problem: "max-margin step", iteration: Some(3), status } if status == "MaxIterations"),
            "{err:?}"
        );
        assert_eq!(err.to_string(), "the max-margin step was not solved (iteration 3): solver status MaxIterations");
        let err = closest_point_with(&tri, &[1.0, 1.0], one).unwrap_err();
        assert!(matches!(err, IrlError::Solver { problem: "closest-point problem", iteration: None, .. }), "{err:?}");
        // Non-finite data never reaches the solver.
        let err = max_margin(&tri, &[f64::NAN, 1.0], None).unwrap_err();
        assert!(matches!(err, IrlError::NonFinite { index: 0, .. }), "{err:?}");
        let err = closest_point(&[vec![0.0, f64::INFINITY]], &[1.0, 1.0]).unwrap_err();
        assert!(matches!(err, IrlError::NonFinite { index: 1, .. }), "{err:?}");
        assert!(matches!(closest_point(&[], &[1.0]), Err(IrlError::Empty(_))));
        assert!(matches!(closest_point(&[vec![1.0]], &[1.0, 2.0]), Err(IrlError::Length { .. })));
        let message = closest_point(&[vec![1.0, 2.0]], &[1.0]).unwrap_err().to_string();
        assert_eq!(message, "feature expectations of a policy, against the expert's, has 2 entries, expected 1");
        // Finite points whose distances overflow: an error, not `distance: inf`.
        let err = closest_point(&[vec![1e300, -1e300], vec![0.0, 0.0]], &[-1e300, 1e300]).unwrap_err();
        assert!(matches!(err, IrlError::TooLarge { index: 0, .. }), "{err:?}");
        let err = max_margin(&[vec![0.0, 0.0], vec![0.0, -1e200]], &[1.0, 1.0], None).unwrap_err();
        assert!(
            matches!(err, IrlError::TooLarge { what: "feature expectations of a policy", index: 1, .. }),
            "{err:?}"
        );
    }

    #[test]
    fn wide_brackets_are_refused_whatever_the_status() {
        // AlmostSolved (or even Solved) with a bracket wider than the tolerance.
        let err = certify((0.5, 0.5 + 1e-3), SolverStatus::AlmostSolved, "max-margin step", Some(2)).unwrap_err();
        assert!(
            matches!(&err, IrlError::Solver { status, iteration: Some(2), .. } if status.starts_with("AlmostSolved with primal-dual bracket")),
            "{err:?}"
        );
        assert!(certify((0.5, 0.5 + 1e-9), SolverStatus::AlmostSolved, "max-margin step", None).is_ok());
        // The bounds themselves: any w and simplex lambda bracket the distance.
        let d = [vec![1.0, 1.0], vec![1.0, -1.0]];
        assert!((upper_bound(&d, &[0.5, 0.5]) - 1.0).abs() < 1e-15);
        assert!((lower_bound(&d, &[-1.0, 0.0]) - 1.0).abs() < 1e-15);
        assert!((lower_bound(&d, &[-2.0, 0.0]) - 1.0).abs() < 1e-15, "w is scaled into the unit ball");
        assert!(lower_bound(&d, &[1.0, 0.0]).abs() < 1e-15, "a bad w gives the trivial bound 0");
    }

    #[test]
    fn caratheodory_keeps_the_point_on_at_most_k_plus_1_points() {
        let mut rng = StdRng::seed_from_u64(11);
        for k in 1..=3 {
            for _ in 0..5 {
                let n = 30;
                let mus: Vec<Vec<f64>> =
                    (0..n).map(|_| (0..k).map(|_| 100.0 * rng.random::<f64>()).collect()).collect();
                let raw: Vec<f64> = (0..n).map(|_| rng.random::<f64>() + 0.01).collect();
                let total: f64 = raw.iter().sum();
                let lambda: Vec<f64> = raw.iter().map(|x| x / total).collect();
                let reduced = caratheodory(&mus, &lambda).unwrap();
                let support = reduced.iter().filter(|&&x| x > 0.0).count();
                assert!(support <= k + 1, "k = {k}: support {support}");
                assert!(reduced.iter().all(|&x| x >= 0.0));
                assert!((reduced.iter().sum::<f64>() - 1.0).abs() < 1e-12);
                let (p, q) = (combination(&mus, &lambda), combination(&mus, &reduced));
                for (a, b) in p.iter().zip(&q) {
                    assert!((a - b).abs() < 1e-9 * 100.0, "k = {k}: {p:?} vs {q:?}");
                }
            }
        }
        // Repeated points (rank-deficient [M; 1']) and an already small support.
        let mus = vec![vec![1.0, 1.0]; 6];
        let reduced = caratheodory(&mus, &[1.0 / 6.0; 6]).unwrap();
        assert!(reduced.iter().filter(|&&x| x > 0.0).count() <= 3);
        let reduced = caratheodory(&mus[..2], &[0.25, 0.75]).unwrap();
        assert!((reduced[1] - 0.75).abs() < 1e-15);
        assert!(matches!(caratheodory(&mus[..2], &[-0.25, 1.25]), Err(IrlError::Negative { index: 0, .. })));
        assert!(matches!(caratheodory(&mus[..2], &[0.0, 0.0]), Err(IrlError::Empty(_))));
    }
}
