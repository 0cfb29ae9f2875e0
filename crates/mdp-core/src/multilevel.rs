//! Aggregation multigrid for the two linear systems of one policy,
//! `A v = r` (values) and `A^T d = D` (discounted visitation), `A = I - gamma P_pi`.
//!
//! The hierarchy is built once per MDP from the sparsity pattern alone: level 0 has the
//! pattern of `A` (row `s` holds `{s} U succ(s)`, whatever the policy), each coarser
//! level aggregates the nodes of the one below by plain greedy aggregation of its graph,
//! and its pattern is that of `Q^T A Q` for the piecewise-constant prolongation `Q`. Per
//! policy only numbers are filled in: level 0 from the MDP, each coarse entry as the
//! sum of its precomputed fine entries (the Galerkin product of a piecewise-constant
//! `Q` is a sum over blocks), the coarsest level factorised densely.
//! Since `Q^T A^T Q = (Q^T A Q)^T`, one hierarchy serves both systems; the transposed
//! numbers are copied only when a visitation solve needs them.
//!
//! A W-cycle preconditions restarted flexible GMRES: on each level, [`SWEEPS`]
//! Gauss-Seidel sweeps in alternating directions, the coarse correction, [`SWEEPS`]
//! more; each coarse problem is solved by [`COARSE_CYCLES`] cycles of the level below
//! (exactly, by a dense LU, at the coarsest). The caller certifies the answer from its
//! true residual.

use crate::{Policy, TabularMdp};

/// Which of the two systems of a policy is solved.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Side {
    /// `A v = b`.
    Values,
    /// `A^T d = b`.
    Visitation,
}

/// Nodes at or below which a level is the coarsest (solved by dense LU).
const COARSEST: usize = 160;
/// Largest coarsest level handed to the dense LU; beyond, it is smoothed instead.
const DENSE_MAX: usize = 600;
/// A level coarsening by less than this factor ends the hierarchy.
const MIN_RATIO: f64 = 0.8;
/// Most levels.
const MAX_LEVELS: usize = 16;
/// GMRES restart length.
const RESTART: usize = 16;
/// Gauss-Seidel sweeps before and after each coarse correction (alternating directions).
const SWEEPS: usize = 2;
/// Cycles of the level below that solve each coarse problem: 2, a W-cycle. With one (a
/// V-cycle) the iterations grew with the number of levels: the IRL loop's visitations
/// took 24 GMRES iterations at 128 x 128 and about 40 at 1024 x 1024, against 19 and 26
/// with two (over-correcting every level; 18 at 128 x 128 as below), for a cycle that
/// costs about 1.3x as much (the levels shrink about 4.5x each; docs/performance.md).
const COARSE_CYCLES: usize = 2;
/// Scaling of the finest level's coarse correction. Piecewise-constant prolongation
/// undershoots smooth errors; measured on the 128 x 128 gridworld, 1.5 saved about 15%
/// of the iterations. Only on the finest level: with 1.5 on every level of the W-cycle,
/// some solves on the highway MDP (nearly deterministic, cyclic dynamics) ran into the
/// 600 iterations of the LU fallback, and Table 1 took 313 s instead of 86 s.
const OVER_CORRECTION: f64 = 1.5;

/// A compressed sparse row pattern with the position of each diagonal entry.
#[derive(Debug, Clone)]
struct Pattern {
    ptr: Vec<usize>,
    idx: Vec<u32>,
    diag: Vec<usize>,
}

impl Pattern {
    fn n(&self) -> usize {
        self.ptr.len() - 1
    }

    /// The transpose, and for each entry of `self` its slot in the transpose.
    #[allow(clippy::needless_range_loop)] // rows and their entries by index, as in CSR texts
    fn transpose(&self) -> (Pattern, Vec<u32>) {
        let n = self.n();
        let mut count = vec![0usize; n + 1];
        for &j in &self.idx {
            count[j as usize + 1] += 1;
        }
        for i in 0..n {
            count[i + 1] += count[i];
        }
        let ptr = count.clone();
        let mut next = count;
        let mut idx = vec![0u32; self.idx.len()];
        let mut slot = vec![0u32; self.idx.len()];
        for i in 0..n {
            for k in self.ptr[i]..self.ptr[i + 1] {
                let j = self.idx[k] as usize;
                idx[next[j]] = i as u32;
                slot[k] = next[j] as u32;
                next[j] += 1;
            }
        }
        let diag = (0..n).map(|i| ptr[i] + idx[ptr[i]..ptr[i + 1]].partition_point(|&j| (j as usize) < i)).collect();
        (Pattern { ptr, idx, diag }, slot)
    }
}

/// One level of the hierarchy (pattern only).
#[derive(Debug, Clone)]
struct Level {
    a: Pattern,
    at: Pattern,
    /// Slot in `a` of each entry of `at` (so the transpose is a gather).
    from_t: Vec<u32>,
    /// Aggregate (node of the next level) of each node; empty at the coarsest level.
    agg: Vec<u32>,
    /// The nodes of each aggregate: the restriction of a vector to the next level.
    restrict: Gather,
    /// The entries of `a` that add up to each entry of the next level's `a`.
    coarsen: Gather,
}

/// For each target, its sources in increasing order: a scatter-add `out[to[k]] += x[k]`
/// (in increasing `k`) written as a gather, which gives the same sums, to the bit, and
/// splits into two halves of the targets on two rayon tasks from [`SPLIT_MIN`] targets.
#[derive(Debug, Clone, Default)]
struct Gather {
    ptr: Vec<usize>,
    idx: Vec<u32>,
}

impl Gather {
    /// The gather of the scatter `out[to[k]] += x[k]` into `n_targets` targets.
    fn new(to: &[u32], n_targets: usize) -> Self {
        let mut ptr = vec![0usize; n_targets + 1];
        for &t in to {
            ptr[t as usize + 1] += 1;
        }
        for t in 0..n_targets {
            ptr[t + 1] += ptr[t];
        }
        let mut next = ptr.clone();
        let mut idx = vec![0u32; to.len()];
        for (k, &t) in to.iter().enumerate() {
            idx[next[t as usize]] = k as u32;
            next[t as usize] += 1;
        }
        Self { ptr, idx }
    }

    /// `out[t] = sum of x[k] over the sources k of t`, in increasing `k` from `0.0`.
    fn sum(&self, x: &[f64], out: &mut [f64]) {
        fill_rows(out, |t| self.idx[self.ptr[t]..self.ptr[t + 1]].iter().fold(0.0, |acc, &k| acc + x[k as usize]));
    }
}

impl Level {
    fn new(a: Pattern) -> Self {
        let (at, to_t) = a.transpose();
        let mut from_t = vec![0u32; to_t.len()];
        for (k, &slot) in to_t.iter().enumerate() {
            from_t[slot as usize] = k as u32;
        }
        Self { a, at, from_t, agg: Vec::new(), restrict: Gather::default(), coarsen: Gather::default() }
    }

    fn n(&self) -> usize {
        self.a.n()
    }
}

/// The policy-independent part: patterns, aggregates and slot maps.
#[derive(Debug, Clone)]
pub(crate) struct Hierarchy {
    levels: Vec<Level>,
    /// Level-0 slot of successor `j` of state `s`, at `starts[s] + j`.
    slots: Vec<u32>,
    starts: Vec<usize>,
    gamma: f64,
}

impl Hierarchy {
    pub(crate) fn new(mdp: &TabularMdp) -> Self {
        let n = mdp.n_states();
        let mut ptr = Vec::with_capacity(n + 1);
        let mut idx = Vec::with_capacity(mdp.n_successor_entries() + n);
        let mut diag = Vec::with_capacity(n);
        let mut slots = Vec::with_capacity(mdp.n_successor_entries());
        let mut starts = Vec::with_capacity(n + 1);
        ptr.push(0);
        starts.push(0);
        for s in 0..n {
            let succ = mdp.block(s).successors;
            let split = succ.partition_point(|&x| (x as usize) < s);
            let has_self = succ.get(split).is_some_and(|&x| x as usize == s);
            let base = idx.len();
            idx.extend_from_slice(&succ[..split]);
            diag.push(base + split);
            idx.push(s as u32);
            idx.extend_from_slice(&succ[if has_self { split + 1 } else { split }..]);
            for j in 0..succ.len() {
                slots.push((base + if j < split || has_self { j } else { j + 1 }) as u32);
            }
            ptr.push(idx.len());
            starts.push(slots.len());
        }
        let mut levels = vec![Level::new(Pattern { ptr, idx, diag })];
        loop {
            let depth = levels.len();
            let fine = levels.last_mut().expect("level 0");
            let n = fine.n();
            if n <= COARSEST || depth >= MAX_LEVELS {
                break;
            }
            let (agg, n_coarse) = aggregate(&fine.a, &fine.at);
            if n_coarse as f64 > MIN_RATIO * n as f64 {
                break;
            }
            fine.restrict = Gather::new(&agg, n_coarse);
            let (coarse, to_coarse) = galerkin_pattern(&fine.a, &agg, &fine.restrict);
            fine.coarsen = Gather::new(&to_coarse, coarse.idx.len());
            fine.agg = agg;
            levels.push(Level::new(coarse));
        }
        Self { levels, slots, starts, gamma: mdp.gamma() }
    }

    /// Nodes per level, finest first.
    pub(crate) fn sizes(&self) -> Vec<usize> {
        self.levels.iter().map(Level::n).collect()
    }
}

/// Plain greedy aggregation of the graph of `a` (symmetrised): a node whose neighbours
/// are all free starts an aggregate with them; leftovers join a neighbouring aggregate;
/// what is still free (no aggregated neighbour) forms aggregates with its free neighbours.
#[allow(clippy::needless_range_loop)] // `agg` is read and written at other indices in the loop
fn aggregate(a: &Pattern, at: &Pattern) -> (Vec<u32>, usize) {
    const FREE: u32 = u32::MAX;
    let n = a.n();
    let mut agg = vec![FREE; n];
    let neighbours =
        |i: usize| a.idx[a.ptr[i]..a.ptr[i + 1]].iter().chain(&at.idx[at.ptr[i]..at.ptr[i + 1]]).map(|&j| j as usize);
    let mut count = 0u32;
    for i in 0..n {
        if agg[i] == FREE && neighbours(i).all(|j| agg[j] == FREE) {
            agg[i] = count;
            for j in neighbours(i) {
                agg[j] = count;
            }
            count += 1;
        }
    }
    let first = agg.clone();
    for i in 0..n {
        if agg[i] == FREE
            && let Some(j) = neighbours(i).find(|&j| first[j] != FREE)
        {
            agg[i] = first[j];
        }
    }
    for i in 0..n {
        if agg[i] == FREE {
            agg[i] = count;
            for j in neighbours(i) {
                if agg[j] == FREE {
                    agg[j] = count;
                }
            }
            count += 1;
        }
    }
    (agg, count as usize)
}

/// The pattern of `Q^T A Q` and the slot of each entry of `a` in it, given the fine
/// rows of each aggregate (`groups`, the restriction's gather).
fn galerkin_pattern(a: &Pattern, agg: &[u32], groups: &Gather) -> (Pattern, Vec<u32>) {
    let n_coarse = groups.ptr.len() - 1;
    let (start, rows) = (&groups.ptr, &groups.idx);
    let mut ptr = Vec::with_capacity(n_coarse + 1);
    let mut idx: Vec<u32> = Vec::new();
    let mut diag = Vec::with_capacity(n_coarse);
    let mut to_coarse = vec![0u32; a.idx.len()];
    ptr.push(0);
    let mut columns: Vec<u32> = Vec::new();
    for g in 0..n_coarse {
        columns.clear();
        for &i in &rows[start[g]..start[g + 1]] {
            let i = i as usize;
            columns.extend(a.idx[a.ptr[i]..a.ptr[i + 1]].iter().map(|&j| agg[j as usize]));
        }
        columns.sort_unstable();
        columns.dedup();
        let base = idx.len();
        idx.extend_from_slice(&columns);
        diag.push(base + columns.binary_search(&(g as u32)).expect("diagonal"));
        for &i in &rows[start[g]..start[g + 1]] {
            let i = i as usize;
            for k in a.ptr[i]..a.ptr[i + 1] {
                let c = agg[a.idx[k] as usize];
                to_coarse[k] = (base + columns.binary_search(&c).expect("coarse column")) as u32;
            }
        }
        ptr.push(idx.len());
    }
    (Pattern { ptr, idx, diag }, to_coarse)
}

/// A dense LU with partial pivoting, row-major.
#[derive(Debug, Clone)]
struct DenseLu {
    n: usize,
    lu: Vec<f64>,
    perm: Vec<usize>,
}

impl DenseLu {
    fn new(n: usize, mut lu: Vec<f64>) -> Self {
        let mut perm: Vec<usize> = (0..n).collect();
        for k in 0..n {
            let p = (k..n).max_by(|&i, &j| lu[i * n + k].abs().total_cmp(&lu[j * n + k].abs())).expect("k < n");
            if p != k {
                for c in 0..n {
                    lu.swap(k * n + c, p * n + c);
                }
                perm.swap(k, p);
            }
            let pivot = lu[k * n + k];
            if pivot == 0.0 {
                continue;
            }
            let (top, bottom) = lu.split_at_mut((k + 1) * n);
            let row_k = &top[k * n..];
            for row in bottom.chunks_exact_mut(n) {
                let l = row[k] / pivot;
                row[k] = l;
                if l != 0.0 {
                    for c in k + 1..n {
                        row[c] -= l * row_k[c];
                    }
                }
            }
        }
        Self { n, lu, perm }
    }

    /// `x = A^{-1} b` (or `A^{-T} b`), in place.
    fn solve(&self, x: &mut [f64], transpose: bool) {
        let (n, lu) = (self.n, &self.lu);
        let div = |a: f64, p: f64| if p == 0.0 { 0.0 } else { a / p };
        if !transpose {
            // P A = L U: solve L y = P b, U x = y.
            let mut y: Vec<f64> = self.perm.iter().map(|&p| x[p]).collect();
            for i in 0..n {
                let s: f64 = (0..i).map(|j| lu[i * n + j] * y[j]).sum();
                y[i] -= s;
            }
            for i in (0..n).rev() {
                let s: f64 = (i + 1..n).map(|j| lu[i * n + j] * y[j]).sum();
                y[i] = div(y[i] - s, lu[i * n + i]);
            }
            x.copy_from_slice(&y);
        } else {
            // A^T = U^T L^T P: solve U^T z = b, L^T w = z, x = P^T w.
            let mut z = x.to_vec();
            for i in 0..n {
                z[i] = div(z[i], lu[i * n + i]);
                let zi = z[i];
                for j in i + 1..n {
                    z[j] -= lu[i * n + j] * zi;
                }
            }
            for i in (0..n).rev() {
                let zi = z[i];
                for j in 0..i {
                    z[j] -= lu[i * n + j] * zi;
                }
            }
            for (i, &p) in self.perm.iter().enumerate() {
                x[p] = z[i];
            }
        }
    }
}

/// The numbers of one policy on every level, and scratch space.
#[derive(Debug, Clone)]
pub(crate) struct Numeric {
    a: Vec<Vec<f64>>,
    /// The transposes of `a`, filled in only when a visitation solve needs them (the
    /// values solves of value iteration's Newton steps do not).
    at: Vec<Vec<f64>>,
    /// Whether `at` holds the transposes of the current `a`.
    transposed: bool,
    inv_diag: Vec<Vec<f64>>,
    lu: Option<DenseLu>,
    work: Vec<Work>,
    krylov: Krylov,
}

#[derive(Debug, Clone)]
struct Work {
    x: Vec<f64>,
    b: Vec<f64>,
    r: Vec<f64>,
    /// The second block's copy of `x` in a split sweep (empty below [`SPLIT_MIN`] nodes).
    shadow: Vec<f64>,
}

impl Numeric {
    pub(crate) fn new(h: &Hierarchy) -> Self {
        let nnz = |l: &Level| l.a.idx.len();
        Self {
            a: h.levels.iter().map(|l| vec![0.0; nnz(l)]).collect(),
            at: h.levels.iter().map(|l| vec![0.0; nnz(l)]).collect(),
            transposed: false,
            inv_diag: h.levels.iter().map(|l| vec![0.0; l.n()]).collect(),
            lu: None,
            work: h
                .levels
                .iter()
                .map(|l| Work { x: vec![0.0; l.n()], b: vec![0.0; l.n()], r: vec![0.0; l.n()], shadow: Vec::new() })
                .collect(),
            krylov: Krylov::default(),
        }
    }

    /// Fills in `A = I - gamma P_pi` for `policy` on every level (its transposes are
    /// left to [`Numeric::prepare`]).
    pub(crate) fn assemble(&mut self, h: &Hierarchy, mdp: &TabularMdp, policy: &Policy) {
        let gamma = h.gamma;
        let level0 = &h.levels[0];
        // Row `s` of level 0 from its state's block; rows in two halves on two rayon
        // tasks from SPLIT_MIN states (each entry is computed the same way either way).
        let fill = |rows: std::ops::Range<usize>, out: &mut [f64]| {
            let offset = level0.a.ptr[rows.start];
            out.fill(0.0);
            for s in rows {
                out[level0.a.diag[s] - offset] = 1.0;
                let block = mdp.block(s);
                let slots = &h.slots[h.starts[s]..h.starts[s + 1]];
                policy.for_each_action(s, |action, pa| {
                    let g = gamma * pa;
                    for (&slot, &p) in slots.iter().zip(block.row(action)) {
                        out[slot as usize - offset] -= g * p;
                    }
                });
            }
        };
        let (n0, a0) = (level0.n(), &mut self.a[0]);
        if n0 < SPLIT_MIN {
            fill(0..n0, a0);
        } else {
            let mid = n0 / 2;
            let (first, second) = a0.split_at_mut(level0.a.ptr[mid]);
            rayon::join(|| fill(0..mid, first), || fill(mid..n0, second));
        }
        for l in 0..h.levels.len() {
            let level = &h.levels[l];
            if l > 0 {
                let (fine, coarse) = self.a.split_at_mut(l);
                h.levels[l - 1].coarsen.sum(&fine[l - 1], &mut coarse[0]);
            }
            let a = &self.a[l];
            for (d, &k) in self.inv_diag[l].iter_mut().zip(&level.a.diag) {
                *d = 1.0 / a[k];
            }
        }
        let last = h.levels.len() - 1;
        let coarsest = &h.levels[last];
        let n = coarsest.n();
        self.lu = (n <= DENSE_MAX).then(|| {
            let mut dense = vec![0.0; n * n];
            for i in 0..n {
                for k in coarsest.a.ptr[i]..coarsest.a.ptr[i + 1] {
                    dense[i * n + coarsest.a.idx[k] as usize] = self.a[last][k];
                }
            }
            DenseLu::new(n, dense)
        });
        self.transposed = false;
    }

    /// Makes the matrices of `side` ready: for the visitation, copies each level's `A`
    /// into its transpose, once per policy. A values solve needs nothing, so the policies
    /// of value iteration's Newton steps (most of those an IRL iteration assembles) skip
    /// the copy: at 1024 x 1024 an assembly took about 36 ms instead of 69 ms with this
    /// and the two-half fill of level 0, and a visitation's copy about 11 ms.
    pub(crate) fn prepare(&mut self, h: &Hierarchy, side: Side) {
        if side == Side::Values || self.transposed {
            return;
        }
        for ((level, a), at) in h.levels.iter().zip(&self.a).zip(&mut self.at) {
            let from = &level.from_t;
            update_rows(at, |j, v| *v = a[from[j] as usize]);
        }
        self.transposed = true;
    }

    /// `out = b - M x` at level `l`.
    fn residual(&self, h: &Hierarchy, l: usize, side: Side, b: &[f64], x: &[f64], out: &mut [f64]) {
        let (p, v) = self.matrix(h, l, side);
        fill_rows(out, |i| {
            let (lo, hi) = (p.ptr[i], p.ptr[i + 1]);
            b[i] - row_dot(&p.idx[lo..hi], &v[lo..hi], x)
        });
    }

    /// `out = M x` at level `l`.
    fn apply(&self, h: &Hierarchy, l: usize, side: Side, x: &[f64], out: &mut [f64]) {
        let (p, v) = self.matrix(h, l, side);
        fill_rows(out, |i| {
            let (lo, hi) = (p.ptr[i], p.ptr[i + 1]);
            row_dot(&p.idx[lo..hi], &v[lo..hi], x)
        });
    }

    fn matrix<'a>(&'a self, h: &'a Hierarchy, l: usize, side: Side) -> (&'a Pattern, &'a [f64]) {
        debug_assert!(side == Side::Values || self.transposed, "prepare the visitation's matrices first");
        match side {
            Side::Values => (&h.levels[l].a, &self.a[l]),
            Side::Visitation => (&h.levels[l].at, &self.at[l]),
        }
    }

    /// One Gauss-Seidel sweep on `M x = b` at level `l`.
    ///
    /// Levels of at least [`SPLIT_MIN`] nodes are swept as two blocks of rows on two
    /// rayon tasks, each in place on its own copy of `x` (the second in `shadow`): a block
    /// reads the other's entries as they were before the sweep (block Jacobi between the
    /// two halves, Gauss-Seidel within each), so the numbers do not depend on how the
    /// tasks are scheduled nor on the number of threads.
    #[allow(clippy::too_many_arguments)]
    fn smooth(
        &self,
        h: &Hierarchy,
        l: usize,
        side: Side,
        b: &[f64],
        x: &mut [f64],
        forward: bool,
        shadow: &mut Vec<f64>,
    ) {
        let (p, v) = self.matrix(h, l, side);
        let inv = &self.inv_diag[l];
        let n = p.n();
        if n < SPLIT_MIN {
            sweep_rows(p, v, inv, b, x, 0, n, forward);
            return;
        }
        let mid = n / 2;
        shadow.resize(n, 0.0);
        shadow.copy_from_slice(x);
        let other = &mut shadow[..];
        rayon::join(
            || sweep_rows(p, v, inv, b, x, 0, mid, forward),
            || sweep_rows(p, v, inv, b, other, mid, n, forward),
        );
        x[mid..].copy_from_slice(&shadow[mid..]);
    }

    /// `x = K b`, one W-cycle from zero, at level 0. Uses the work space of levels >= 1.
    fn precondition(&mut self, h: &Hierarchy, level: usize, side: Side, b: &[f64], x: &mut [f64]) {
        let mut work = std::mem::take(&mut self.work);
        x.iter_mut().for_each(|v| *v = 0.0);
        self.cycle(h, level, side, b, x, &mut work[level..]);
        self.work = work;
    }

    fn cycle(&self, h: &Hierarchy, l: usize, side: Side, b: &[f64], x: &mut [f64], work: &mut [Work]) {
        let last = h.levels.len() - 1;
        if l == last {
            match &self.lu {
                Some(lu) => {
                    x.copy_from_slice(b);
                    lu.solve(x, side == Side::Visitation);
                }
                None => {
                    for sweep in 0..8 {
                        self.smooth(h, l, side, b, x, sweep % 2 == 0, &mut work[0].shadow);
                    }
                }
            }
            return;
        }
        for sweep in 0..SWEEPS {
            self.smooth(h, l, side, b, x, sweep % 2 == 0, &mut work[0].shadow);
        }
        let (here, below) = work.split_at_mut(1);
        let r = &mut here[0].r;
        self.residual(h, l, side, b, x, r);
        let coarse = &mut below[0];
        h.levels[l].restrict.sum(r, &mut coarse.b);
        let (mut cx, cb) = (std::mem::take(&mut coarse.x), std::mem::take(&mut coarse.b));
        cx.iter_mut().for_each(|v| *v = 0.0);
        // The coarsest level is solved (or smoothed) by one call.
        let cycles = if l + 1 == last { 1 } else { COARSE_CYCLES };
        for _ in 0..cycles {
            self.cycle(h, l + 1, side, &cb, &mut cx, below);
        }
        let agg = &h.levels[l].agg;
        let scale = if l == 0 { OVER_CORRECTION } else { 1.0 };
        update_rows(x, |i, xi| *xi += scale * cx[agg[i] as usize]);
        below[0].x = cx;
        below[0].b = cb;
        for sweep in 0..SWEEPS {
            self.smooth(h, l, side, b, x, sweep % 2 == 1, &mut work[0].shadow);
        }
    }

    /// `out = b - M x` at level 0.
    pub(crate) fn residual0(&self, h: &Hierarchy, side: Side, b: &[f64], x: &[f64], out: &mut [f64]) {
        self.residual(h, 0, side, b, x, out);
    }

    /// Restarted GMRES on `M x = b`, right-preconditioned by the W-cycle `K`, from `x`;
    /// stops when the (recurrence) 2-norm of the residual is at most `target` or after
    /// `max_iterations` inner iterations. Returns the inner iterations done.
    ///
    /// Flexible GMRES: the preconditioned vectors `K v_j` are kept, so the update `x +=
    /// sum_j y_j K v_j` costs no further cycle. `K` is the same linear map throughout
    /// (the cycle starts from zero and its sweeps are fixed), so these are GMRES's
    /// iterates; keeping them saves one cycle per restart and at the end of each solve.
    ///
    /// The Krylov vectors live in `self.krylov`, allocated on first use and kept: a
    /// fresh allocation per call made the page faults of large MDPs show in profiles.
    #[allow(clippy::too_many_arguments)]
    pub(crate) fn gmres(
        &mut self,
        h: &Hierarchy,
        level: usize,
        side: Side,
        b: &[f64],
        x: &mut [f64],
        target: f64,
        max_iterations: usize,
    ) -> usize {
        let n = b.len();
        let m = RESTART;
        let mut krylov = std::mem::take(&mut self.krylov);
        krylov.ensure(m, n);
        let Krylov { basis, preconditioned, w } = &mut krylov;
        let mut done = 0;
        let mut hess = vec![[0.0; RESTART]; m + 1];
        let (mut cs, mut sn) = ([0.0; RESTART], [0.0; RESTART]);
        let mut g = [0.0; RESTART + 1];
        while done < max_iterations {
            let (r, _) = basis.split_first_mut().expect("basis");
            self.residual(h, level, side, b, x, r);
            let beta = norm2(r);
            if beta <= target || beta == 0.0 {
                break;
            }
            update_rows(r, |_, v| *v /= beta);
            hess.iter_mut().for_each(|row| *row = [0.0; RESTART]);
            g.fill(0.0);
            g[0] = beta;
            let mut k = 0;
            while k < m && done < max_iterations {
                self.precondition(h, level, side, &basis[k], &mut preconditioned[k]);
                self.apply(h, level, side, &preconditioned[k], w);
                for (j, v) in basis[..=k].iter().enumerate() {
                    let hj = dot(w, v);
                    hess[j][k] = hj;
                    update_rows(w, |i, wi| *wi -= hj * v[i]);
                }
                let hk = norm2(w);
                hess[k + 1][k] = hk;
                for j in 0..k {
                    let t = cs[j] * hess[j][k] + sn[j] * hess[j + 1][k];
                    hess[j + 1][k] = -sn[j] * hess[j][k] + cs[j] * hess[j + 1][k];
                    hess[j][k] = t;
                }
                let (a, bb) = (hess[k][k], hess[k + 1][k]);
                let rho = a.hypot(bb);
                (cs[k], sn[k]) = if rho == 0.0 { (1.0, 0.0) } else { (a / rho, bb / rho) };
                hess[k][k] = rho;
                hess[k + 1][k] = 0.0;
                g[k + 1] = -sn[k] * g[k];
                g[k] *= cs[k];
                k += 1;
                done += 1;
                let estimate = g[k].abs();
                if estimate <= target || hk == 0.0 {
                    break;
                }
                let w = &*w;
                update_rows(&mut basis[k], |i, v| *v = w[i] / hk);
            }
            // y = H^{-1} g, x += sum_j y_j K v_j.
            let mut y = g;
            for i in (0..k).rev() {
                let s: f64 = (i + 1..k).map(|j| hess[i][j] * y[j]).sum();
                y[i] = if hess[i][i] == 0.0 { 0.0 } else { (y[i] - s) / hess[i][i] };
            }
            let vectors = &preconditioned[..k];
            update_rows(x, |i, xi| *xi += vectors.iter().zip(&y).map(|(z, yj)| yj * z[i]).sum::<f64>());
            if g[k].abs() <= target {
                break;
            }
        }
        self.krylov = krylov;
        done
    }
}

/// The work space of [`Numeric::gmres`]: `RESTART + 1` basis vectors `v_j`, their
/// `RESTART` preconditioned images `K v_j`, and the multiplied vector.
#[derive(Debug, Clone, Default)]
struct Krylov {
    basis: Vec<Vec<f64>>,
    preconditioned: Vec<Vec<f64>>,
    w: Vec<f64>,
}

impl Krylov {
    /// Makes room for the vectors of a restart length `m` and length `n`.
    fn ensure(&mut self, m: usize, n: usize) {
        if self.w.len() != n || self.basis.len() != m + 1 {
            self.basis = vec![vec![0.0; n]; m + 1];
            self.preconditioned = vec![vec![0.0; n]; m];
            self.w = vec![0.0; n];
        }
    }
}

/// Vectors of at least this many entries are swept, multiplied and combined as two
/// halves on two rayon tasks (below it the tasks cost more than they save). The halves
/// depend only on the length, so the numbers do not depend on the number of threads.
/// 2^17 rather than value iteration's 2^18 states: the W-cycle visits level 1 twice per
/// cycle, and at 1024 x 1024 (level 1 of 175,104 nodes) splitting it took the
/// issue's million-state run from 156 s to 146 s; at 2^15 and 2^16 the 256 x 256 runs
/// were slower.
pub(crate) const SPLIT_MIN: usize = 1 << 17;

/// `out[i] = f(i)` for every `i`, on two halves when `out` is long.
fn fill_rows(out: &mut [f64], f: impl Fn(usize) -> f64 + Sync) {
    update_rows(out, |i, o| *o = f(i));
}

/// `f(i, &mut x[i])` for every `i`, on two halves when `x` is long.
fn update_rows(x: &mut [f64], f: impl Fn(usize, &mut f64) + Sync) {
    let n = x.len();
    if n < SPLIT_MIN {
        x.iter_mut().enumerate().for_each(|(i, xi)| f(i, xi));
        return;
    }
    let (a, b) = x.split_at_mut(n / 2);
    let f = &f;
    rayon::join(
        || a.iter_mut().enumerate().for_each(|(i, xi)| f(i, xi)),
        || b.iter_mut().enumerate().for_each(|(i, xi)| f(i + n / 2, xi)),
    );
}

/// One Gauss-Seidel sweep over rows `start..end` (two interleaved halves: two chains of
/// updates that rarely depend on each other, so that the processor overlaps them; see
/// the sweeps of value iteration), forward or in the exact reverse order.
#[allow(clippy::too_many_arguments)]
fn sweep_rows(p: &Pattern, v: &[f64], inv: &[f64], b: &[f64], x: &mut [f64], start: usize, end: usize, forward: bool) {
    let half = (end - start) / 2;
    let tail = start + 2 * half;
    if forward {
        for i in start..start + half {
            relax(p, v, inv, b, x, i);
            relax(p, v, inv, b, x, i + half);
        }
        for i in tail..end {
            relax(p, v, inv, b, x, i);
        }
    } else {
        for i in (tail..end).rev() {
            relax(p, v, inv, b, x, i);
        }
        for i in (start..start + half).rev() {
            relax(p, v, inv, b, x, i + half);
            relax(p, v, inv, b, x, i);
        }
    }
}

/// One Gauss-Seidel update of row `i`.
#[inline(always)]
fn relax(p: &Pattern, v: &[f64], inv: &[f64], b: &[f64], x: &mut [f64], i: usize) {
    let (lo, hi) = (p.ptr[i], p.ptr[i + 1]);
    let s = b[i] - row_dot(&p.idx[lo..hi], &v[lo..hi], x);
    x[i] += s * inv[i];
}

/// `sum_k val[k] x[idx[k]]` with two accumulators (a shorter chain of dependent adds).
#[inline(always)]
fn row_dot(idx: &[u32], val: &[f64], x: &[f64]) -> f64 {
    let (mut a0, mut a1) = (0.0, 0.0);
    let (pairs, rest) = idx.as_chunks::<2>();
    let (vpairs, vrest) = val.as_chunks::<2>();
    for (i, v) in pairs.iter().zip(vpairs) {
        a0 += v[0] * x[i[0] as usize];
        a1 += v[1] * x[i[1] as usize];
    }
    if let (Some(&i), Some(&v)) = (rest.first(), vrest.first()) {
        a0 += v * x[i as usize];
    }
    a0 + a1
}

/// `a . b`; long vectors as the sum of the dots of their two halves.
fn dot(a: &[f64], b: &[f64]) -> f64 {
    let n = a.len();
    if n < SPLIT_MIN {
        return a.iter().zip(b).map(|(x, y)| x * y).sum();
    }
    let (x, y) = rayon::join(|| dot(&a[..n / 2], &b[..n / 2]), || dot(&a[n / 2..], &b[n / 2..]));
    x + y
}

fn norm2(a: &[f64]) -> f64 {
    dot(a, a).sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The gather gives the scatter-add's sums to the bit, also on two halves of the
    /// targets (from [`SPLIT_MIN`]) and for targets without sources.
    #[test]
    fn a_gather_sums_like_the_scatter() {
        for (n_sources, n_targets) in [(1000, 37), (3 * SPLIT_MIN, SPLIT_MIN + 5)] {
            // A fixed pseudo-random map and values of mixed signs and magnitudes.
            let mut state = 0x9e37_79b9_7f4a_7c15u64;
            let mut next = || {
                state ^= state << 13;
                state ^= state >> 7;
                state ^= state << 17;
                state
            };
            // Target 0 gets no source.
            let to: Vec<u32> = (0..n_sources).map(|_| 1 + (next() % (n_targets as u64 - 1)) as u32).collect();
            let x: Vec<f64> =
                (0..n_sources).map(|_| (next() % 2001) as f64 / 7.0 - 142.0 + (next() % 3) as f64 * 1e-13).collect();
            let mut scattered = vec![0.0; n_targets];
            for (&t, &v) in to.iter().zip(&x) {
                scattered[t as usize] += v;
            }
            let mut gathered = vec![f64::NAN; n_targets];
            Gather::new(&to, n_targets).sum(&x, &mut gathered);
            assert!(scattered.iter().zip(&gathered).all(|(a, b)| a.to_bits() == b.to_bits()));
        }
    }
}
