//! Aggregation multigrid for the two linear systems of one policy,
//! `A v = r` (values) and `A^T d = D` (discounted visitation), `A = I - gamma P_pi`.
//!
//! The hierarchy's patterns are built once per MDP from the sparsity pattern alone:
//! level 0 has the pattern of `A` (row `s` holds `{s} U succ(s)`, whatever the policy),
//! each coarser level aggregates the nodes of the one below by plain greedy aggregation
//! of its graph. Per policy only numbers are filled in: level 0 from the MDP, the
//! coarser levels from it, the coarsest level factorised densely. Two ways to coarsen:
//!
//! - plain aggregation: the coarse pattern is that of `Q^T A Q` for the
//!   piecewise-constant prolongation `Q`, each coarse entry the sum of its precomputed
//!   fine entries (the Galerkin product of a piecewise-constant `Q` is a sum over
//!   blocks); since `Q^T A^T Q = (Q^T A Q)^T`, one hierarchy serves both systems. A
//!   W-cycle ([`COARSE_CYCLES`] cycles of the level below per coarse problem) with the
//!   finest correction scaled by one of [`OVER_CORRECTIONS`] (the first, unless the
//!   evaluator's first values solve does not converge with it).
//! - smoothed aggregation ([`Smoothed`]: Petrov-Galerkin, with per-policy relaxed
//!   candidates); one hierarchy again serves both systems. A V-cycle.
//!
//! [`smoothed_for`] says which one a solve uses: smoothed aggregation for every
//! visitation, and for the values from [`SMOOTHED_MIN_STATES`] states; below, the
//! values (value iteration's rough Newton steps) are solved on plain aggregation, whose
//! set-up is cheaper. An MDP may so have both hierarchies, each built once.
//!
//! The transposed numbers are copied only when a visitation solve needs them. Small
//! levels of about equally long rows keep a padded copy of their numbers for the kernels
//! that read whole rows ([`Padded`]), with the same sums. The
//! cycle preconditions restarted flexible GMRES: on each level, [`SWEEPS`] Gauss-Seidel
//! sweeps in alternating directions, the coarse correction, [`SWEEPS`] more (exactly, by
//! a dense LU, at the coarsest). A visitation below [`DOWNWIND_MAX_NODES`] nodes sweeps
//! level 0 instead [`DOWNWIND_SWEEPS`] times before and [`DOWNWIND_SWEEPS`] times after
//! the coarse correction, every sweep in the policy's downwind order ([`downwind_order`]:
//! each node before the node its row of `A` leads to most), which carries the
//! probability flow along whole chains of states per sweep. The caller certifies the
//! answer from its true residual.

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
/// Gauss-Seidel sweeps before and after each coarse correction of a visitation solve on
/// level 0 when it sweeps in downwind order ([`downwind_order`]), all in that order (the
/// reverse would be upwind). On the 128 x 128 gridworld the IRL loop's 32 visitations
/// took 404 GMRES iterations with the natural order's two alternating sweeps, 295 with
/// three downwind ones; in a prototype four took 6-12% fewer iterations than three, for
/// about the same time (docs/performance-log.md).
const DOWNWIND_SWEEPS: usize = 3;
/// Level-0 sizes (nodes) below which a visitation solve sweeps level 0 in downwind
/// order. The order scatters the sweeps' reads of the matrix and of the iterate: where
/// they fit in the processor's cache it pays (the visitations of the highway MDP, 86,515
/// states, took 74 GMRES iterations instead of 415 in `highway learn --iterations 8`,
/// and those of the 128 x 128 gridworld 295 instead of 404); in a prototype it was even
/// at 256 x 256 (324 iterations against 456, each 1.3x as long) and a loss at 512 x 512
/// (366 against 496, each 1.6x as long).
const DOWNWIND_MAX_NODES: usize = 1 << 17;
/// Cycles of the level below that solve each coarse problem: 2, a W-cycle. With one (a
/// V-cycle) the iterations grew with the number of levels: the IRL loop's visitations
/// took 24 GMRES iterations at 128 x 128 and about 40 at 1024 x 1024, against 19 and 26
/// with two (over-correcting every level; 18 at 128 x 128 as below), for a cycle that
/// costs about 1.3x as much (the levels shrink about 4.5x each; docs/performance-log.md).
const COARSE_CYCLES: usize = 2;
/// The scalings of the finest level's coarse correction on plain aggregation, the
/// preferred first. Piecewise-constant prolongation undershoots smooth errors: on the
/// 128 x 128 gridworld (diffuse dynamics) 1.5 saved about 15% of the iterations. On the
/// highway MDP (nearly deterministic, cyclic dynamics) it overshoots: every rough
/// Newton step of `highway learn` ran into its cap of 15 iterations short of its
/// tolerance, and some uncapped solves stalled for 600 iterations, where the
/// unscaled correction (1) converges. So the [`crate::IterativeEvaluator`] keeps 1.5
/// unless its first values solve on this hierarchy misses the target with it within 15
/// iterations; then that solve runs again unscaled, and the evaluator keeps whichever
/// met the target or got closer. Only on the finest level: with 1.5 on every level of
/// the W-cycle, Table 1 took 313 s instead of 86 s.
pub(crate) const OVER_CORRECTIONS: [f64; 2] = [1.5, 1.0];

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

    /// The transpose, and for each of its entries the slot of the same entry in `self`.
    fn transpose(&self) -> (Pattern, Vec<u32>) {
        let n = self.n();
        let (ptr, idx, from) = transpose_rows(&self.ptr, &self.idx, n);
        let diag = (0..n).map(|i| ptr[i] + idx[ptr[i]..ptr[i + 1]].partition_point(|&j| (j as usize) < i)).collect();
        (Pattern { ptr, idx, diag }, from)
    }
}

/// What the two halves of a split sweep read of each other: with `mid = n / 2`, the
/// rows `mid..n` read no column below `lo`, and the rows `0..mid` no column from `hi`
/// on (`lo <= mid <= hi`). On a gridworld each band is about one row of the grid; an MDP
/// with long jumps across the middle has wide bands, and its sweeps copy more.
#[derive(Debug, Clone, Copy, Default)]
struct CrossBand {
    lo: usize,
    hi: usize,
}

impl CrossBand {
    fn new(p: &Pattern) -> Self {
        let (n, mid) = (p.n(), p.n() / 2);
        let cols = |rows: std::ops::Range<usize>| p.idx[p.ptr[rows.start]..p.ptr[rows.end]].iter().map(|&j| j as usize);
        let lo = cols(mid..n).fold(mid, usize::min);
        let hi = cols(0..mid).fold(mid, |h, j| h.max(j + 1));
        Self { lo, hi }
    }
}

/// One level's rows padded to one width (ELLPACK), for the kernels that read whole rows
/// (the Gauss-Seidel sweeps, the residuals and the products): no row pointers to load
/// and a fixed, unrolled inner loop. Only levels of fewer than [`PADDED_MAX_NODES`]
/// nodes, whose numbers stay in a core's cache, are padded: there the kernels wait on their
/// instructions, not on memory. On the 128 x 128 gridworld (rows of three to five
/// entries; levels 0 to 2 of the plain hierarchy and level 0 of the smoothed one padded)
/// the command ran about 13% faster; at 512 x 512, padding level 0 as well gave
/// no gain and took more memory (docs/performance-log.md).
///
/// Each row holds its entries in the compressed rows' order, then padding (the row's
/// own column, value 0). Every sum is the same to the last bit: [`fixed_dot`] adds the
/// entries to the same two accumulators in the same order as [`row_dot`], and a padding
/// term adds +0 or -0 to an accumulator that starts at +0 and so is never -0, which
/// leaves it unchanged.
#[derive(Debug, Clone)]
struct Padded {
    width: usize,
    idx: Vec<u32>,
}

/// Levels of at least this many nodes are not padded (at 512 x 512, level 0's 262,144
/// nodes: no gain, more memory).
const PADDED_MAX_NODES: usize = 1 << 17;
/// The widths with a padded kernel ([`with_rows`]).
const PADDED_WIDTHS: std::ops::RangeInclusive<usize> = 2..=8;
/// Most padded entries per entry of the compressed rows: wider padding (rows of very
/// different lengths) reads more than the row pointers cost.
const PADDED_MAX_FILL: f64 = 1.25;

impl Padded {
    /// The padded rows of `p`, if it has fewer than [`PADDED_MAX_NODES`] rows, its widest row
    /// has a padded kernel and the padding adds at most [`PADDED_MAX_FILL`] - 1 of its
    /// entries.
    fn new(p: &Pattern) -> Option<Self> {
        let n = p.n();
        let width = p.ptr.windows(2).map(|w| w[1] - w[0]).max().unwrap_or(0);
        let fill = (width * n) as f64 / p.idx.len().max(1) as f64;
        if n >= PADDED_MAX_NODES || !PADDED_WIDTHS.contains(&width) || fill > PADDED_MAX_FILL {
            return None;
        }
        let mut idx = Vec::with_capacity(width * n);
        for i in 0..n {
            let row = &p.idx[p.ptr[i]..p.ptr[i + 1]];
            idx.extend_from_slice(row);
            idx.extend(std::iter::repeat_n(i as u32, width - row.len()));
        }
        Some(Self { width, idx })
    }

    /// `out` as the padded copy of the numbers `v` of the compressed rows `p`.
    fn fill(&self, p: &Pattern, v: &[f64], out: &mut [f64]) {
        for (i, padded) in out.chunks_exact_mut(self.width).enumerate() {
            let (lo, hi) = (p.ptr[i], p.ptr[i + 1]);
            padded[..hi - lo].copy_from_slice(&v[lo..hi]);
            padded[hi - lo..].fill(0.0);
        }
    }
}

/// The transpose (`n_cols` rows) of the compressed rows `ptr`, `idx`: its `ptr` and `idx`,
/// each row's entries in increasing order, and for each entry the slot of the same entry
/// in the input.
fn transpose_rows(ptr: &[usize], idx: &[u32], n_cols: usize) -> (Vec<usize>, Vec<u32>, Vec<u32>) {
    let mut row_of = vec![0u32; idx.len()];
    for (i, row) in ptr.windows(2).enumerate() {
        row_of[row[0]..row[1]].fill(i as u32);
    }
    let (t_ptr, from) = bucket(idx, n_cols);
    let t_idx = from.iter().map(|&k| row_of[k as usize]).collect();
    (t_ptr, t_idx, from)
}

/// A stable counting sort of the positions `k` of `keys` by `keys[k] < n_buckets`: the
/// start of each bucket (and the end), and the positions in bucket order, increasing
/// within a bucket.
fn bucket(keys: &[u32], n_buckets: usize) -> (Vec<usize>, Vec<u32>) {
    let mut ptr = vec![0usize; n_buckets + 1];
    for &key in keys {
        ptr[key as usize + 1] += 1;
    }
    for b in 0..n_buckets {
        ptr[b + 1] += ptr[b];
    }
    let mut next = ptr.clone();
    let mut positions = vec![0u32; keys.len()];
    for (k, &key) in keys.iter().enumerate() {
        positions[next[key as usize]] = k as u32;
        next[key as usize] += 1;
    }
    (ptr, positions)
}

/// One level of the hierarchy (pattern only).
#[derive(Debug, Clone)]
struct Level {
    a: Pattern,
    at: Pattern,
    /// For a split sweep (from [`SPLIT_MIN`] nodes), the entries of the other half that
    /// each half reads, in `a` and in `at` (see [`CrossBand`]).
    bands: [CrossBand; 2],
    /// Whether the sweeps split this level in two halves: from [`SPLIT_MIN`] nodes, if
    /// at most [`SPLIT_MAX_CROSSING`] of its entries join the two halves.
    split: bool,
    /// `a` and `at` padded to one width, where that pays (see [`Padded`]).
    padded: [Option<Padded>; 2],
    /// Slot in `a` of each entry of `at` (so the transpose is a gather).
    from_t: Vec<u32>,
    /// Aggregate (node of the next level) of each node; empty at the coarsest level.
    agg: Vec<u32>,
    /// The nodes of each aggregate: the restriction of a vector to the next level.
    restrict: Gather,
    /// The entries of `a` that add up to each entry of the next level's `a`.
    coarsen: Gather,
    /// The smoothed transfer operators to the next level, if this hierarchy uses them
    /// (then `restrict` and `coarsen` are empty).
    smoothed: Option<Smoothed>,
}

/// A compressed sparse row pattern of a rectangular matrix (no diagonal).
#[derive(Debug, Clone, Default)]
struct Csr {
    ptr: Vec<usize>,
    idx: Vec<u32>,
}

impl Csr {
    /// The transpose (with `n_cols` rows), and for each of its entries the slot of the
    /// same entry in `self`.
    fn transpose(&self, n_cols: usize) -> (Csr, Vec<u32>) {
        let (ptr, idx, from) = transpose_rows(&self.ptr, &self.idx, n_cols);
        (Csr { ptr, idx }, from)
    }

    fn row(&self, i: usize) -> std::ops::Range<usize> {
        self.ptr[i]..self.ptr[i + 1]
    }
}

/// Smoothed-aggregation transfers of one level (Petrov-Galerkin), patterns only; the
/// numbers are filled in per policy by [`smoothed_coarsen`].
///
/// With tentative prolongations `T` and `T'` on the aggregates (one column per
/// aggregate: candidate vectors for `A` and for `A^T`, normalised on each aggregate),
/// `W_r = diag(omega / rowsum|A|)` and `W_c = diag(omega / colsum|A|)`: the
/// prolongation `P = (I - W_r A) T`, the restriction `R = T'^T (I - A W_c)`, the coarse
/// matrix `R A P`. For the transposed system the roles swap (`R^T` prolongs, `P^T`
/// restricts) and its coarse matrix is `(R A P)^T`, so one hierarchy serves both
/// systems, as with plain aggregation. On level 0 the candidates are the ones vector
/// relaxed by [`CANDIDATE_SWEEPS`] symmetric Gauss-Seidel sweeps on `A x = 0` (and `A^T
/// x = 0`), for each policy; on the levels below, each aggregate's norms of the
/// candidates above (the `R` factor of fitting `T` to them). This is PyAMG's
/// nonsymmetric smoothed aggregation with its default candidate improvement
/// (docs/experiments/smoothed_aggregation.py).
#[derive(Debug, Clone)]
struct Smoothed {
    /// `P` by fine rows: row `i` holds `{agg[j] : j in row i of a}`.
    p: Csr,
    /// For each entry of `a`, its slot in `p`.
    p_slot: Vec<u32>,
    /// `R^T` by fine rows: row `i` holds `{agg[j] : j in row i of at}`.
    rt: Csr,
    /// For each entry of `at`, its slot in `rt`.
    rt_slot: Vec<u32>,
    /// `P^T` by coarse rows, and the slot in `p` of each entry.
    pt: Csr,
    pt_from: Vec<u32>,
    /// `R` by coarse rows, and the slot in `rt` of each entry.
    r: Csr,
    r_from: Vec<u32>,
    /// The pattern of `R A` (coarse rows, fine columns).
    ra: Csr,
    /// The fine nodes of each aggregate.
    members: Gather,
}

/// The damping of the prolongation smoother, `omega` above (each row weighted by its
/// absolute row sum, PyAMG's `weighting='local'`). With 4/3 (PyAMG's default, meant for
/// its spectral-radius scaling) the million-state run reached policy 0 only after 124 s
/// instead of about 14 s; 0.8 was no faster than 1 (docs/performance-log.md).
const SMOOTHING_WEIGHT: f64 = 1.0;

/// From this many states the values' systems are solved on the smoothed-aggregation
/// hierarchy too; below, on plain aggregation (see [`smoothed_for`]). Measured on the
/// IRL loop (docs/performance-log.md): at 1024 x 1024 smoothed aggregation takes the rough
/// Newton steps of value iteration from 6.2 GMRES iterations to 4.2 on average and,
/// with the visitations, ten iterations of the loop from 50.0-50.8 s to 44.1-44.8 s; at
/// 128 x 128 (3.7 Newton steps per plan, 4.1 iterations each on plain aggregation) its
/// per-policy set-up costs more than it saves.
pub(crate) const SMOOTHED_MIN_STATES: usize = 1 << 17;

/// Whether a solve of `side` on an MDP of `n_states` states runs on the smoothed
/// hierarchy. The visitation always does: an IRL iteration solves one visitation per
/// policy, and smoothed aggregation takes the loop's visitations at 128 x 128 from 19.2
/// GMRES iterations to 12.8 on average, at 1024 x 1024 from 26-29 to 17-19, which pays
/// for its set-up at every size measured. The values (value iteration's Newton steps,
/// several rough solves per plan, each on a policy of its own) from
/// [`SMOOTHED_MIN_STATES`] states.
pub(crate) fn smoothed_for(n_states: usize, side: Side) -> bool {
    side == Side::Visitation || n_states >= SMOOTHED_MIN_STATES
}

/// Symmetric Gauss-Seidel sweeps that relax the level-0 candidates (PyAMG's default is
/// four; at 1024 x 1024 two gave 15-17 visitation iterations instead of 17-19, but four
/// loop iterations took 30.6 s against 29.1 s, one run each).
const CANDIDATE_SWEEPS: usize = 1;

/// Cycles of the level below per coarse problem with smoothed aggregation: a V-cycle
/// (without relaxed candidates, the W-cycle saved 3% of the visitations' iterations at
/// 128 x 128, 15.4 -> 14.9, and took longer).
const SMOOTHED_COARSE_CYCLES: usize = 1;

/// Rows `{agg[j] : j in row i of m}`, sorted, and each entry's slot.
fn aggregated_rows(m: &Pattern, agg: &[u32]) -> (Csr, Vec<u32>) {
    let mut ptr = Vec::with_capacity(m.n() + 1);
    let mut idx = Vec::new();
    let mut slot = vec![0u32; m.idx.len()];
    ptr.push(0);
    let mut cols: Vec<u32> = Vec::new();
    for i in 0..m.n() {
        let row = m.ptr[i]..m.ptr[i + 1];
        cols.clear();
        cols.extend(m.idx[row.clone()].iter().map(|&j| agg[j as usize]));
        cols.sort_unstable();
        cols.dedup();
        let base = idx.len();
        idx.extend_from_slice(&cols);
        for k in row {
            slot[k] = (base + cols.binary_search(&agg[m.idx[k] as usize]).expect("column")) as u32;
        }
        ptr.push(idx.len());
    }
    (Csr { ptr, idx }, slot)
}

/// The pattern of a product `X Y` by rows (`n_cols` columns): row `c` is the sorted
/// union of the rows of `Y` at the columns of row `c` of `X`, each given as `(ptr, idx)`.
fn product_pattern(x: (&[usize], &[u32]), y: (&[usize], &[u32]), n_cols: usize) -> Csr {
    let n_rows = x.0.len() - 1;
    let mut mark = vec![u32::MAX; n_cols];
    let mut cols: Vec<u32> = Vec::new();
    let mut out = Csr { ptr: vec![0], idx: Vec::new() };
    for c in 0..n_rows {
        cols.clear();
        for &j in &x.1[x.0[c]..x.0[c + 1]] {
            for &d in &y.1[y.0[j as usize]..y.0[j as usize + 1]] {
                if mark[d as usize] != c as u32 {
                    mark[d as usize] = c as u32;
                    cols.push(d);
                }
            }
        }
        cols.sort_unstable();
        out.idx.extend_from_slice(&cols);
        out.ptr.push(out.idx.len());
    }
    out
}

impl Smoothed {
    /// The transfers of the level with pattern `a` (and its transpose `at`) to the
    /// `n_coarse` aggregates `agg`, and the pattern of the coarse matrix `R A P`.
    fn new(a: &Pattern, at: &Pattern, agg: &[u32], n_coarse: usize) -> (Self, Pattern) {
        let (p, p_slot) = aggregated_rows(a, agg);
        let (rt, rt_slot) = aggregated_rows(at, agg);
        let (pt, pt_from) = p.transpose(n_coarse);
        let (r, r_from) = rt.transpose(n_coarse);
        // R A: row c is the union of the rows of `a` of the fine nodes in row c of R;
        // R A P: row c is the union of the rows of P of the columns of row c of R A.
        let ra = product_pattern((&r.ptr, &r.idx), (&a.ptr, &a.idx), a.n());
        let rap = product_pattern((&ra.ptr, &ra.idx), (&p.ptr, &p.idx), n_coarse);
        let diag = (0..n_coarse)
            .map(|c| rap.ptr[c] + rap.idx[rap.row(c)].binary_search(&(c as u32)).expect("diagonal"))
            .collect();
        let Csr { ptr, idx } = rap;
        let members = Gather::new(agg, n_coarse);
        (Self { p, p_slot, rt, rt_slot, pt, pt_from, r, r_from, ra, members }, Pattern { ptr, idx, diag })
    }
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
        let (ptr, idx) = bucket(to, n_targets);
        Self { ptr, idx }
    }

    /// `out[t] = sum of x[k] over the sources k of t`, in increasing `k` from `0.0`.
    fn sum(&self, x: &[f64], out: &mut [f64]) {
        fill_rows(out, |t| self.idx[self.ptr[t]..self.ptr[t + 1]].iter().fold(0.0, |acc, &k| acc + x[k as usize]));
    }
}

impl Level {
    fn new(a: Pattern) -> Self {
        let (at, from_t) = a.transpose();
        let bands = [CrossBand::new(&a), CrossBand::new(&at)];
        let padded = [Padded::new(&a), Padded::new(&at)];
        let (n, mid) = (a.n(), a.n() / 2);
        let crossing = || {
            (0..n)
                .map(|i| a.idx[a.ptr[i]..a.ptr[i + 1]].iter().filter(|&&j| (i < mid) != ((j as usize) < mid)).count())
                .sum::<usize>()
        };
        let split = n >= SPLIT_MIN && crossing() as f64 <= SPLIT_MAX_CROSSING * a.idx.len() as f64;
        Self {
            a,
            at,
            bands,
            split,
            padded,
            from_t,
            agg: Vec::new(),
            restrict: Gather::default(),
            coarsen: Gather::default(),
            smoothed: None,
        }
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
    /// The hierarchy of `mdp`, by smoothed aggregation if `smoothed`, else by plain
    /// aggregation (see [`smoothed_for`] for which one a solve uses).
    pub(crate) fn new(mdp: &TabularMdp, smoothed: bool) -> Self {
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
            let coarse = if smoothed {
                let (smoothed, coarse) = Smoothed::new(&fine.a, &fine.at, &agg, n_coarse);
                fine.smoothed = Some(smoothed);
                coarse
            } else {
                fine.restrict = Gather::new(&agg, n_coarse);
                let (coarse, to_coarse) = galerkin_pattern(&fine.a, &agg, &fine.restrict);
                fine.coarsen = Gather::new(&to_coarse, coarse.idx.len());
                coarse
            };
            fine.agg = agg;
            levels.push(Level::new(coarse));
        }
        Self { levels, slots, starts, gamma: mdp.gamma() }
    }

    /// Whether the levels are joined by smoothed aggregation (else plain aggregation).
    #[cfg(test)]
    pub(crate) fn smoothed(&self) -> bool {
        self.levels[0].smoothed.is_some()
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
    /// The numbers of each level's padded rows ([`Padded`]) of `a` and of `at`, kept
    /// equal to `a` and `at` (empty where a level has no padded rows).
    padded: Vec<[Vec<f64>; 2]>,
    inv_diag: Vec<Vec<f64>>,
    lu: Option<DenseLu>,
    work: Vec<Work>,
    krylov: Krylov,
    /// The numbers of each level's smoothed transfers (empty for plain aggregation).
    transfer: Vec<TransferValues>,
    /// The scaling of the finest level's coarse correction on plain aggregation, one of
    /// [`OVER_CORRECTIONS`] (the first until set).
    pub(crate) over_correction: f64,
    /// Zeros, as long as level 0 (empty for plain aggregation): the accumulators of the
    /// smoothed transfers' sparse products (the second for a split).
    accs: [Vec<f64>; 2],
    /// Level 0's nodes in the current policy's downwind order for the visitation's
    /// sweeps ([`downwind_order`]), filled in by the first visitation solve of a policy
    /// on a hierarchy of several levels below [`DOWNWIND_MAX_NODES`] nodes; empty
    /// otherwise (the natural order).
    downwind: Vec<u32>,
    /// The start of the second stripe of each half's part of `downwind` (of the whole
    /// order, first, if level 0 is not split), relative to the part.
    downwind_splits: [usize; 2],
}

/// The numbers of [`Smoothed`]'s operators for one policy.
#[derive(Debug, Clone, Default)]
struct TransferValues {
    p: Vec<f64>,
    rt: Vec<f64>,
    pt: Vec<f64>,
    r: Vec<f64>,
    ra: Vec<f64>,
}

impl TransferValues {
    fn new(sm: &Smoothed) -> Self {
        Self {
            p: vec![0.0; sm.p.idx.len()],
            rt: vec![0.0; sm.rt.idx.len()],
            pt: vec![0.0; sm.pt.idx.len()],
            r: vec![0.0; sm.r.idx.len()],
            ra: vec![0.0; sm.ra.idx.len()],
        }
    }
}

/// Fills in the smoothed transfers of `level` (numbers `a`, candidates `bp` for `A` and
/// `br` for `A^T`) and the next level's numbers `coarse` (pattern `coarse_pattern`, with
/// no zero diagonal); returns the next level's candidates. Every number is summed in a
/// fixed order; from [`SPLIT_MIN`] fine nodes the rows go in two halves on two rayon
/// tasks (each with its own accumulator of `accs`: zeros, at least as long as the
/// level, left so).
#[allow(clippy::too_many_arguments)]
fn smoothed_coarsen(
    level: &Level,
    sm: &Smoothed,
    a: &[f64],
    tv: &mut TransferValues,
    coarse_pattern: &Pattern,
    coarse: &mut [f64],
    accs: &mut [Vec<f64>; 2],
    bp: &[f64],
    br: &[f64],
) -> (Vec<f64>, Vec<f64>) {
    let (pa, pat) = (&level.a, &level.at);
    let n = pa.n();
    let split = n >= SPLIT_MIN;
    let n_coarse = coarse_pattern.n();
    // Each aggregate's norm of the candidates, and the candidates normalised on it.
    let norms = |b: &[f64]| {
        let mut squares = vec![0.0; n];
        fill_rows(&mut squares, |j| b[j] * b[j]);
        let mut out = vec![0.0; n_coarse];
        sm.members.sum(&squares, &mut out);
        update_rows(&mut out, |_, v| *v = v.sqrt());
        out
    };
    let (np, nr) = (norms(bp), norms(br));
    let tentative = |b: &[f64], norm: &[f64]| {
        let mut t = vec![0.0; n];
        fill_rows(&mut t, |j| {
            let d = norm[level.agg[j] as usize];
            if d > 0.0 { b[j] / d } else { 0.0 }
        });
        t
    };
    let (tp, tr) = (tentative(bp, &np), tentative(br, &nr));
    // P = (I - W_r A) T, row by row.
    for_row_halves(&sm.p.ptr, &mut tv.p, split, accs, |rows, out, _| {
        let base = sm.p.ptr[rows.start];
        out.fill(0.0);
        for i in rows {
            let row = pa.ptr[i]..pa.ptr[i + 1];
            let sum: f64 = a[row.clone()].iter().map(|v| v.abs()).sum();
            let w = SMOOTHING_WEIGHT / sum;
            for k in row {
                let delta = if k == pa.diag[i] { 1.0 } else { 0.0 };
                out[sm.p_slot[k] as usize - base] += (delta - w * a[k]) * tp[pa.idx[k] as usize];
            }
        }
    });
    // R^T = (I - W_c A^T) T', row by row (the rows of `at` are the columns of `a`).
    for_row_halves(&sm.rt.ptr, &mut tv.rt, split, accs, |rows, out, _| {
        let base = sm.rt.ptr[rows.start];
        out.fill(0.0);
        for i in rows {
            let row = pat.ptr[i]..pat.ptr[i + 1];
            let sum: f64 = row.clone().map(|k| a[level.from_t[k] as usize].abs()).sum();
            let w = SMOOTHING_WEIGHT / sum;
            for k in row {
                let delta = if k == pat.diag[i] { 1.0 } else { 0.0 };
                out[sm.rt_slot[k] as usize - base] +=
                    (delta - w * a[level.from_t[k] as usize]) * tr[pat.idx[k] as usize];
            }
        }
    });
    let (p, rt) = (&tv.p, &tv.rt);
    update_rows(&mut tv.pt, |s, v| *v = p[sm.pt_from[s] as usize]);
    update_rows(&mut tv.r, |s, v| *v = rt[sm.r_from[s] as usize]);
    // R A, then (R A) P, by coarse rows, each row summed in a dense accumulator.
    let r = (&sm.r.ptr[..], &sm.r.idx[..], &tv.r[..]);
    let a_rows = (&pa.ptr[..], &pa.idx[..], a);
    for_row_halves(&sm.ra.ptr, &mut tv.ra, split, accs, |rows, out, acc| {
        product_rows(r, a_rows, (&sm.ra.ptr, &sm.ra.idx), rows, out, acc)
    });
    let (ra, p) = ((&sm.ra.ptr[..], &sm.ra.idx[..], &tv.ra[..]), (&sm.p.ptr[..], &sm.p.idx[..], &tv.p[..]));
    for_row_halves(&coarse_pattern.ptr, coarse, split, accs, |rows, out, acc| {
        product_rows(ra, p, (&coarse_pattern.ptr, &coarse_pattern.idx), rows, out, acc)
    });
    // A coarse node whose smoothed restriction or prolongation vanishes has a zero row
    // or column, and a zero diagonal: an aggregate of states that no other state reaches
    // has a zero relaxed candidate for `A^T` (their rows of `A^T` are the diagonal alone;
    // the highway MDP has hundreds of such aggregates), and an aggregate of absorbing
    // states, whose rows the smoother solves exactly, zero smoothed columns. A diagonal
    // of 1 replaces the division by zero; with a zero row, as in both cases, the node's
    // correction stays zero. (Plain aggregation's coarse diagonals are at least 1 - gamma
    // per member.)
    for &k in &coarse_pattern.diag {
        if coarse[k] == 0.0 {
            coarse[k] = 1.0;
        }
    }
    (np, nr)
}

/// A borrowed compressed-row matrix: `(ptr, idx, numbers)`.
type RowsRef<'a> = (&'a [usize], &'a [u32], &'a [f64]);

/// Rows `rows` of the product `X Y` on its pattern `c` (`(ptr, idx)`), into `out` (the
/// numbers from row `rows.start` on): each row summed in the dense accumulator `acc`
/// (zeros, left so) in the order of the entries of `X` and of `Y`.
fn product_rows(
    x: RowsRef<'_>,
    y: RowsRef<'_>,
    c: (&[usize], &[u32]),
    rows: std::ops::Range<usize>,
    out: &mut [f64],
    acc: &mut [f64],
) {
    let base = c.0[rows.start];
    for i in rows {
        for s in x.0[i]..x.0[i + 1] {
            let (j, xv) = (x.1[s] as usize, x.2[s]);
            for k in y.0[j]..y.0[j + 1] {
                acc[y.1[k] as usize] += xv * y.2[k];
            }
        }
        for t in c.0[i]..c.0[i + 1] {
            let d = c.1[t] as usize;
            out[t - base] = acc[d];
            acc[d] = 0.0;
        }
    }
}

/// `f(rows, numbers of those rows, accumulator)` over the rows of a compressed-row layout
/// `ptr` whose numbers are `out`: all at once, or as two halves of the rows on two rayon
/// tasks (with the two accumulators) when `split`. Each row's numbers depend on that
/// row alone, so the halves give the same bits.
fn for_row_halves(
    ptr: &[usize],
    out: &mut [f64],
    split: bool,
    accs: &mut [Vec<f64>; 2],
    f: impl Fn(std::ops::Range<usize>, &mut [f64], &mut [f64]) + Sync,
) {
    let n = ptr.len() - 1;
    let [first_acc, second_acc] = accs;
    if !split {
        f(0..n, out, first_acc);
        return;
    }
    let mid = n / 2;
    let (first, second) = out.split_at_mut(ptr[mid]);
    rayon::join(|| f(0..mid, first, first_acc), || f(mid..n, second, second_acc));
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
            padded: h
                .levels
                .iter()
                .map(|l| l.padded.each_ref().map(|pd| pd.as_ref().map_or_else(Vec::new, |pd| vec![0.0; pd.idx.len()])))
                .collect(),
            inv_diag: h.levels.iter().map(|l| vec![0.0; l.n()]).collect(),
            lu: None,
            downwind: Vec::new(),
            downwind_splits: [0; 2],
            work: h
                .levels
                .iter()
                .map(|l| Work { x: vec![0.0; l.n()], b: vec![0.0; l.n()], r: vec![0.0; l.n()], shadow: Vec::new() })
                .collect(),
            krylov: Krylov::default(),
            over_correction: OVER_CORRECTIONS[0],
            transfer: h
                .levels
                .iter()
                .map(|l| l.smoothed.as_ref().map(TransferValues::new).unwrap_or_default())
                .collect(),
            accs: if h.levels[0].smoothed.is_some() {
                let n = h.levels[0].n();
                [vec![0.0; n], if n >= SPLIT_MIN { vec![0.0; n] } else { Vec::new() }]
            } else {
                [Vec::new(), Vec::new()]
            },
        }
    }

    /// Fills in `A = I - gamma P_pi` for `policy` on every level (its transposes are
    /// left to [`Numeric::prepare`]).
    pub(crate) fn assemble(&mut self, h: &Hierarchy, mdp: &TabularMdp, policy: &Policy) {
        // The previous policy's order; the relaxed candidates below sweep naturally.
        self.downwind.clear();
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
        let mut cand: Option<(Vec<f64>, Vec<f64>)> = None;
        for l in 0..h.levels.len() {
            let level = &h.levels[l];
            if l == 1 && h.levels[0].smoothed.is_some() {
                cand = Some(self.relaxed_candidates(h));
            }
            if l > 0 {
                let (fine, coarse) = self.a.split_at_mut(l);
                let above = &h.levels[l - 1];
                match &above.smoothed {
                    None => above.coarsen.sum(&fine[l - 1], &mut coarse[0]),
                    Some(sm) => {
                        let (bp, br) = cand.take().expect("candidates");
                        cand = Some(smoothed_coarsen(
                            above,
                            sm,
                            &fine[l - 1],
                            &mut self.transfer[l - 1],
                            &level.a,
                            &mut coarse[0],
                            &mut self.accs,
                            &bp,
                            &br,
                        ));
                    }
                }
            }
            let a = &self.a[l];
            for (d, &k) in self.inv_diag[l].iter_mut().zip(&level.a.diag) {
                *d = 1.0 / a[k];
            }
            self.fill_padded(h, l, Side::Values);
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

    /// Level 0's candidates for `A` and for `A^T`: the ones vector relaxed by
    /// [`CANDIDATE_SWEEPS`] symmetric Gauss-Seidel sweeps on `A x = 0` and on `A^T x = 0`
    /// (before the coarse levels exist, so only level 0's transpose is filled in here).
    fn relaxed_candidates(&mut self, h: &Hierarchy) -> (Vec<f64>, Vec<f64>) {
        let level = &h.levels[0];
        let (a, from) = (&self.a[0], &level.from_t);
        update_rows(&mut self.at[0], |j, v| *v = a[from[j] as usize]);
        self.transposed = true;
        // Level 0's padded `A` was filled with `A` itself, before the candidates.
        self.fill_padded(h, 0, Side::Visitation);
        let zeros = vec![0.0; level.n()];
        let mut shadow = Vec::new();
        let [bp, br] = [Side::Values, Side::Visitation].map(|side| {
            let mut x = vec![1.0; level.n()];
            self.smooth(h, 0, side, &zeros, &mut x, 2 * CANDIDATE_SWEEPS, true, &mut shadow);
            x
        });
        self.transposed = false;
        (bp, br)
    }

    /// Makes the matrices of `side` ready: for the visitation, copies each level's `A`
    /// into its transpose, once per policy. A values solve needs nothing, so the policies
    /// of value iteration's Newton steps (most of those an IRL iteration assembles) skip
    /// the copy: at 1024 x 1024 an assembly took about 36 ms instead of 69 ms with this
    /// and the two-half fill of level 0, and a visitation's copy about 11 ms. Below
    /// [`DOWNWIND_MAX_NODES`] nodes the visitation also finds level 0's downwind order.
    pub(crate) fn prepare(&mut self, h: &Hierarchy, side: Side) {
        if side == Side::Values || self.transposed {
            return;
        }
        for ((level, a), at) in h.levels.iter().zip(&self.a).zip(&mut self.at) {
            let from = &level.from_t;
            update_rows(at, |j, v| *v = a[from[j] as usize]);
        }
        self.transposed = true;
        for l in 0..h.levels.len() {
            self.fill_padded(h, l, Side::Visitation);
        }
        let level0 = &h.levels[0];
        if h.levels.len() > 1 && level0.n() < DOWNWIND_MAX_NODES {
            let (p, a, n) = (&level0.a, &self.a[0][..], level0.n());
            (self.downwind, self.downwind_splits) = if level0.split {
                // The halves are swept apart: each half's order only follows its own entries.
                let ((mut first, s1), (second, s2)) =
                    rayon::join(|| downwind_order(p, a, 0..n / 2), || downwind_order(p, a, n / 2..n));
                first.extend_from_slice(&second);
                (first, [s1, s2])
            } else {
                let (order, split) = downwind_order(p, a, 0..n);
                (order, [split, 0])
            };
        }
    }

    /// The sweeps before and after level `l`'s coarse correction.
    fn sweeps(&self, l: usize, side: Side) -> usize {
        if self.downwinds(l, side) { DOWNWIND_SWEEPS } else { SWEEPS }
    }

    /// Whether level `l`'s sweeps of `side` go in the downwind order.
    fn downwinds(&self, l: usize, side: Side) -> bool {
        l == 0 && side == Side::Visitation && !self.downwind.is_empty()
    }

    /// Copies level `l`'s numbers of `side` into its padded rows, if it has them.
    fn fill_padded(&mut self, h: &Hierarchy, l: usize, side: Side) {
        if let Some(pd) = &h.levels[l].padded[side as usize] {
            let mut out = std::mem::take(&mut self.padded[l][side as usize]);
            let (p, v) = self.matrix(h, l, side);
            pd.fill(p, v, &mut out);
            self.padded[l][side as usize] = out;
        }
    }

    /// `out = b - M x` at level `l`.
    fn residual(&self, h: &Hierarchy, l: usize, side: Side, b: &[f64], x: &[f64], out: &mut [f64]) {
        with_rows!(self.rows(h, l, side), |m| fill_rows(out, |i| b[i] - m.dot(i, x)));
    }

    /// `out = M x` at level `l`.
    fn apply(&self, h: &Hierarchy, l: usize, side: Side, x: &[f64], out: &mut [f64]) {
        with_rows!(self.rows(h, l, side), |m| fill_rows(out, |i| m.dot(i, x)));
    }

    /// The rows of `M` at level `l`: padded where the level has padded rows.
    fn rows<'a>(&'a self, h: &'a Hierarchy, l: usize, side: Side) -> Rows<'a> {
        match &h.levels[l].padded[side as usize] {
            Some(pd) => Rows::Padded(pd.width, &pd.idx, &self.padded[l][side as usize]),
            None => {
                let (p, v) = self.matrix(h, l, side);
                Rows::Compressed(p, v)
            }
        }
    }

    fn matrix<'a>(&'a self, h: &'a Hierarchy, l: usize, side: Side) -> (&'a Pattern, &'a [f64]) {
        debug_assert!(side == Side::Values || self.transposed, "prepare the visitation's matrices first");
        match side {
            Side::Values => (&h.levels[l].a, &self.a[l]),
            Side::Visitation => (&h.levels[l].at, &self.at[l]),
        }
    }

    /// `sweeps` Gauss-Seidel sweeps on `M x = b` at level `l`, alternately forward and
    /// backward, the first forward if `forward`.
    ///
    /// Levels of at least [`SPLIT_MIN`] nodes are swept as two blocks of rows on two
    /// rayon tasks: the first in place in `x`, the second in place in its own copy
    /// `shadow`. A block reads the other's entries as they were before the sweep (block
    /// Jacobi between the two halves, Gauss-Seidel within each), so the numbers do not
    /// depend on how the tasks are scheduled nor on the number of threads. Between two
    /// sweeps only the bands that the halves read of each other ([`CrossBand`]) are
    /// exchanged; the second half goes back into `x` after the last sweep.
    #[allow(clippy::too_many_arguments)]
    fn smooth(
        &self,
        h: &Hierarchy,
        l: usize,
        side: Side,
        b: &[f64],
        x: &mut [f64],
        sweeps: usize,
        forward: bool,
        shadow: &mut Vec<f64>,
    ) {
        let inv = &self.inv_diag[l];
        let n = h.levels[l].n();
        let band = h.levels[l].bands[side as usize];
        if self.downwinds(l, side) {
            // Every sweep downwind; the halves' orders are the two halves of the order.
            let [s1, s2] = self.downwind_splits;
            with_rows!(self.rows(h, l, side), |m| {
                if !h.levels[l].split {
                    let order = Downwind { nodes: &self.downwind, split: s1 };
                    (0..sweeps).for_each(|_| sweep_order(m, inv, b, x, &order));
                } else {
                    let (first, second) = self.downwind.split_at(n / 2);
                    let halves = [Downwind { nodes: first, split: s1 }, Downwind { nodes: second, split: s2 }];
                    sweep_halves(n, x, band, sweeps, shadow, |x, half, _| sweep_order(m, inv, b, x, &halves[half]));
                }
            });
            return;
        }
        with_rows!(self.rows(h, l, side), |m| {
            if !h.levels[l].split {
                for sweep in 0..sweeps {
                    sweep_rows(m, inv, b, x, 0, n, forward == (sweep % 2 == 0));
                }
            } else {
                let mid = n / 2;
                sweep_halves(n, x, band, sweeps, shadow, |x, half, sweep| {
                    let (start, end) = if half == 0 { (0, mid) } else { (mid, n) };
                    sweep_rows(m, inv, b, x, start, end, forward == (sweep % 2 == 0))
                });
            }
        });
    }

    /// `x = K b`, one multigrid cycle from zero, at level 0. Uses the work space of levels >= 1.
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
                    self.smooth(h, l, side, b, x, 8, true, &mut work[0].shadow);
                }
            }
            return;
        }
        let sweeps = self.sweeps(l, side);
        self.smooth(h, l, side, b, x, sweeps, true, &mut work[0].shadow);
        let (here, below) = work.split_at_mut(1);
        let r = &mut here[0].r;
        self.residual(h, l, side, b, x, r);
        let coarse = &mut below[0];
        let smoothed = h.levels[l].smoothed.as_ref().map(|sm| (sm, &self.transfer[l]));
        match smoothed {
            None => h.levels[l].restrict.sum(r, &mut coarse.b),
            Some((sm, tv)) => {
                let (m, v) = match side {
                    Side::Values => (&sm.r, &tv.r),
                    Side::Visitation => (&sm.pt, &tv.pt),
                };
                let r = &*r;
                fill_rows(&mut coarse.b, |c| row_dot(&m.idx[m.row(c)], &v[m.row(c)], r));
            }
        }
        let (mut cx, cb) = (std::mem::take(&mut coarse.x), std::mem::take(&mut coarse.b));
        cx.iter_mut().for_each(|v| *v = 0.0);
        // The coarsest level is solved (or smoothed) by one call.
        let cycles = if l + 1 == last {
            1
        } else if smoothed.is_some() {
            SMOOTHED_COARSE_CYCLES
        } else {
            COARSE_CYCLES
        };
        for _ in 0..cycles {
            self.cycle(h, l + 1, side, &cb, &mut cx, below);
        }
        match smoothed {
            None => {
                let agg = &h.levels[l].agg;
                let scale = if l == 0 { self.over_correction } else { 1.0 };
                update_rows(x, |i, xi| *xi += scale * cx[agg[i] as usize]);
            }
            Some((sm, tv)) => {
                let (m, v) = match side {
                    Side::Values => (&sm.p, &tv.p),
                    Side::Visitation => (&sm.rt, &tv.rt),
                };
                let cx = &cx;
                update_rows(x, |i, xi| *xi += row_dot(&m.idx[m.row(i)], &v[m.row(i)], cx));
            }
        }
        below[0].x = cx;
        below[0].b = cb;
        self.smooth(h, l, side, b, x, sweeps, false, &mut work[0].shadow);
    }

    /// `out = b - M x` at level 0.
    pub(crate) fn residual0(&self, h: &Hierarchy, side: Side, b: &[f64], x: &[f64], out: &mut [f64]) {
        self.residual(h, 0, side, b, x, out);
    }

    /// Restarted GMRES on `M x = b`, right-preconditioned by the multigrid cycle `K`, from `x`;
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
            // Each vector allocated zeroed on its own (`vec![v; m]` would clone `v`,
            // writing every page): a vector that no iteration reaches is never touched.
            let zeros = |count: usize| (0..count).map(|_| vec![0.0; n]).collect();
            self.basis = zeros(m + 1);
            self.preconditioned = zeros(m);
            self.w = vec![0.0; n];
        }
    }
}

/// Vectors of at least this many entries are swept, multiplied and combined as two
/// halves on two rayon tasks (levels only if their halves are weakly coupled, see
/// [`SPLIT_MAX_CROSSING`]). The halves depend only on the length, so the numbers do not
/// depend on the number of threads. With a worker waiting for the halves
/// ([`crate::on_pool_with_helper`]) a task costs little: from 2^13 (with value
/// iteration's sweeps from 2^13 too) the 30 projection iterations of the 128 x 128
/// gridworld took 0.88 s against 1.005 s, those of 512 x 512 18.2 s against 21.6 s;
/// from 2^11, which also splits the first coarse level of the gridworld (2752 nodes)
/// and the vectors of the highway's (6655), 0.87 s against 0.91 s, and `highway learn`
/// 3.24 s against 3.45 s (docs/performance-log.md). Without the helper, a join woke a
/// sleeping worker each time, and 2^17 was best.
pub(crate) const SPLIT_MIN: usize = 1 << 11;

/// Most share of a level's entries that join its two halves for its sweeps to be split:
/// the halves' block Jacobi weakens the smoother where they are strongly coupled (the
/// highway's level 0: a third of its entries; the gridworld's: 0.3%). At 2% rather
/// than 1% the 128 x 128 gridworld's smoothed level 1 (1.4%) splits too: the 30
/// projection iterations took 0.835-0.845 s against 0.86-0.875 s (docs/performance-log.md).
const SPLIT_MAX_CROSSING: f64 = 0.02;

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
fn sweep_rows<M: RowDot>(m: &M, inv: &[f64], b: &[f64], x: &mut [f64], start: usize, end: usize, forward: bool) {
    let half = (end - start) / 2;
    let tail = start + 2 * half;
    if forward {
        for i in start..start + half {
            relax(m, inv, b, x, i);
            relax(m, inv, b, x, i + half);
        }
        for i in tail..end {
            relax(m, inv, b, x, i);
        }
    } else {
        for i in (tail..end).rev() {
            relax(m, inv, b, x, i);
        }
        for i in (start..start + half).rev() {
            relax(m, inv, b, x, i + half);
            relax(m, inv, b, x, i);
        }
    }
}

/// `sweeps` Gauss-Seidel sweeps of [`Numeric::smooth`] as two blocks of rows on two rayon
/// tasks (the first half in place in `x`, the second in `shadow`), exchanging only the
/// `band` that the halves read of each other between two sweeps. `sweep(values, half,
/// k)` is sweep `k` of the rows of half `half` (0 or 1) of a level of `n` nodes, in place
/// in `values`.
fn sweep_halves<F>(n: usize, x: &mut [f64], band: CrossBand, sweeps: usize, shadow: &mut Vec<f64>, sweep: F)
where
    F: Fn(&mut [f64], usize, usize) + Sync,
{
    let CrossBand { lo, hi } = band;
    let mid = n / 2;
    shadow.resize(n, 0.0);
    shadow[lo..].copy_from_slice(&x[lo..]);
    for k in 0..sweeps {
        if k > 0 {
            x[mid..hi].copy_from_slice(&shadow[mid..hi]);
            shadow[lo..mid].copy_from_slice(&x[lo..mid]);
        }
        let other = &mut shadow[..];
        rayon::join(|| sweep(x, 0, k), || sweep(other, 1, k));
    }
    x[mid..].copy_from_slice(&shadow[mid..]);
}

/// One Gauss-Seidel sweep over the nodes of a [`Downwind`] order, as two interleaved
/// chains of updates like [`sweep_rows`]: `order[k]` and `order[split + k]` for `k` up
/// to the shorter stripe's length, then the rest of the longer stripe.
fn sweep_order<M: RowDot>(m: &M, inv: &[f64], b: &[f64], x: &mut [f64], order: &Downwind<'_>) {
    let (first, second) = order.nodes.split_at(order.split);
    for (&i, &j) in first.iter().zip(second) {
        relax(m, inv, b, x, i as usize);
        relax(m, inv, b, x, j as usize);
    }
    let common = first.len().min(second.len());
    for &i in first[common..].iter().chain(&second[common..]) {
        relax(m, inv, b, x, i as usize);
    }
}

/// Some nodes in downwind order ([`downwind_order`]), and where its second stripe of
/// updates starts: a chain's first node near the middle, so that no chain but the
/// longest ones is swept from a stale start.
#[derive(Debug, Clone, Copy)]
struct Downwind<'a> {
    nodes: &'a [u32],
    split: usize,
}

/// The nodes `nodes` of a level in downwind order for its visitation `A^T d = b`: each
/// node before its dominant successor (the column of the largest off-diagonal `|a|` in
/// its row of `A` within `nodes`, the first among ties), except along the cycles of that
/// map, which each break once.
///
/// Row `j` of `A^T d = b` reads `d` at the nodes that lead to `j`, so a Gauss-Seidel
/// sweep in this order meets most of the probability flow after its source is updated,
/// and carries a visitation along a whole chain of states in one sweep, not one state
/// per sweep. The nodes that no node leads to start chains, in their natural order;
/// each chain goes on to the successor as soon as all of its predecessors are placed
/// (so chains stay contiguous, and the order keeps the locality of the numbering as far
/// as the flow allows); the nodes left, on cycles or after one, follow from each in turn.
/// Returns the order and the start of its second stripe of updates ([`Downwind`]): the
/// first position from the middle whose node does not follow the one before it, within
/// an eighth of the length (else the middle).
fn downwind_order(p: &Pattern, a: &[f64], nodes: std::ops::Range<usize>) -> (Vec<u32>, usize) {
    const NONE: usize = usize::MAX;
    let start = nodes.start;
    let len = nodes.len();
    // Successor and number of predecessors of each node, relative to `start`.
    let mut next = vec![NONE; len];
    let mut preds = vec![0u32; len];
    for i in nodes.clone() {
        let mut best = (0.0, NONE);
        let row = p.ptr[i]..p.ptr[i + 1];
        for ((k, &j), &v) in row.clone().zip(&p.idx[row.clone()]).zip(&a[row]) {
            let j = j as usize;
            if k != p.diag[i] && nodes.contains(&j) && v.abs() > best.0 {
                best = (v.abs(), j - start);
            }
        }
        next[i - start] = best.1;
        if best.1 != NONE {
            preds[best.1] += 1;
        }
    }
    let mut order = Vec::with_capacity(len);
    let mut placed = vec![false; len];
    // Chains from the nodes without predecessors.
    for s in 0..len {
        if preds[s] != 0 || placed[s] {
            continue;
        }
        let mut v = s;
        loop {
            placed[v] = true;
            order.push((start + v) as u32);
            let j = next[v];
            if j == NONE {
                break;
            }
            // A node is placed once its last predecessor is: never before.
            preds[j] -= 1;
            if preds[j] != 0 {
                break;
            }
            v = j;
        }
    }
    // The cycles and what they lead to.
    for s in 0..len {
        let mut v = s;
        while v != NONE && !placed[v] {
            placed[v] = true;
            order.push((start + v) as u32);
            v = next[v];
        }
    }
    let follows = |k: usize| next[order[k - 1] as usize - start] == order[k] as usize - start;
    let middle = len / 2;
    let split = (middle..len.min(middle + len / 8 + 1)).find(|&k| k == 0 || !follows(k)).unwrap_or(middle);
    (order, split)
}

/// One Gauss-Seidel update of row `i`.
#[inline(always)]
fn relax<M: RowDot>(m: &M, inv: &[f64], b: &[f64], x: &mut [f64], i: usize) {
    let s = b[i] - m.dot(i, x);
    x[i] += s * inv[i];
}

/// The rows of one level's matrix for one side, compressed or padded ([`Padded`]):
/// `(width, idx, numbers)` for padded rows.
#[derive(Clone, Copy)]
enum Rows<'a> {
    Compressed(&'a Pattern, &'a [f64]),
    Padded(usize, &'a [u32], &'a [f64]),
}

/// `row . x` for the rows of a matrix.
trait RowDot: Sync {
    fn dot(&self, i: usize, x: &[f64]) -> f64;
}

/// Compressed rows and their numbers.
struct Compressed<'a>(&'a Pattern, &'a [f64]);

impl RowDot for Compressed<'_> {
    #[inline(always)]
    fn dot(&self, i: usize, x: &[f64]) -> f64 {
        let (lo, hi) = (self.0.ptr[i], self.0.ptr[i + 1]);
        row_dot(&self.0.idx[lo..hi], &self.1[lo..hi], x)
    }
}

/// Rows padded to the width `K`.
struct Fixed<'a, const K: usize>(&'a [[u32; K]], &'a [[f64; K]]);

impl<'a, const K: usize> Fixed<'a, K> {
    fn new(idx: &'a [u32], v: &'a [f64]) -> Self {
        Self(idx.as_chunks::<K>().0, v.as_chunks::<K>().0)
    }
}

impl<const K: usize> RowDot for Fixed<'_, K> {
    #[inline(always)]
    fn dot(&self, i: usize, x: &[f64]) -> f64 {
        fixed_dot(&self.0[i], &self.1[i], x)
    }
}

/// Runs `$body` with `$m` bound to the [`RowDot`] of `$rows`, each width of
/// [`PADDED_WIDTHS`] with its own kernel.
macro_rules! with_rows {
    ($rows:expr, |$m:ident| $body:expr) => {
        with_rows!(@widths $rows, $m, $body, 2 3 4 5 6 7 8)
    };
    (@widths $rows:expr, $m:ident, $body:expr, $($k:literal)*) => {
        match $rows {
            Rows::Compressed(p, v) => {
                let $m = &Compressed(p, v);
                $body
            }
            Rows::Padded(width, idx, v) => match width {
                $($k => {
                    let $m = &Fixed::<$k>::new(idx, v);
                    $body
                })*
                _ => unreachable!("no padded kernel of width {width}"),
            },
        }
    };
}
use with_rows;

/// [`row_dot`] of a row of `K` entries: the same two accumulators, in the same order.
#[inline(always)]
fn fixed_dot<const K: usize>(idx: &[u32; K], val: &[f64; K], x: &[f64]) -> f64 {
    let (mut a0, mut a1) = (0.0, 0.0);
    let mut k = 0;
    while k + 1 < K {
        a0 += val[k] * x[idx[k] as usize];
        a1 += val[k + 1] * x[idx[k + 1] as usize];
        k += 2;
    }
    if K % 2 == 1 {
        a0 += val[K - 1] * x[idx[K - 1] as usize];
    }
    a0 + a1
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

    /// A random row pattern: row `i` holds its diagonal and, unless `i` is a sink, up to
    /// three distinct other columns, the first of which (`next[i]`) has the largest `|a|`.
    fn dominant_rows(n: usize, seed: u64) -> (Pattern, Vec<f64>, Vec<Option<usize>>) {
        use rand::{RngExt, SeedableRng, rngs::StdRng};
        let mut rng = StdRng::seed_from_u64(seed);
        let mut next = vec![None; n];
        let rows = (0..n).map(|i| {
            let mut row: Vec<(usize, f64)> = vec![(i, 1.0)];
            let sink = rng.random_range(0..10) == 0;
            while !sink && row.len() < 4.min(n) {
                let j = rng.random_range(0..n);
                if row.iter().all(|&(c, _)| c != j) {
                    // The dominant entry first, the others smaller; signs mixed.
                    let magnitude = if row.len() == 1 { 0.6 } else { rng.random_range(0.01..0.1) };
                    row.push((j, if rng.random_range(0..2) == 0 { -magnitude } else { magnitude }));
                    next[i].get_or_insert(j);
                }
            }
            row
        });
        let (p, val) = rows_to_pattern(rows.collect());
        (p, val, next)
    }

    /// The pattern and numbers of square rows given as `(column, value)` lists, each
    /// holding its diagonal.
    fn rows_to_pattern(rows: Vec<Vec<(usize, f64)>>) -> (Pattern, Vec<f64>) {
        let (mut ptr, mut idx, mut val, mut diag) = (vec![0], Vec::new(), Vec::new(), Vec::new());
        for (i, mut row) in rows.into_iter().enumerate() {
            row.sort_by_key(|&(c, _)| c);
            for (c, v) in row {
                if c == i {
                    diag.push(idx.len());
                }
                idx.push(c as u32);
                val.push(v);
            }
            ptr.push(idx.len());
        }
        assert_eq!(diag.len(), ptr.len() - 1, "every row holds its diagonal");
        (Pattern { ptr, idx, diag }, val)
    }

    /// `A = I - gamma P` of a map of single successors: its pattern, numbers, transpose
    /// (pattern and numbers) and the transpose's inverse diagonal.
    fn successor_system(next: &[Option<usize>], gamma: f64) -> (Pattern, Vec<f64>, Pattern, Vec<f64>, Vec<f64>) {
        let rows = next.iter().enumerate().map(|(i, next)| {
            let mut row = vec![(i, 1.0)];
            row.extend(next.map(|j| (j, -gamma)));
            row
        });
        let (a, val) = rows_to_pattern(rows.collect());
        let (at, from) = a.transpose();
        let at_val: Vec<f64> = from.iter().map(|&k| val[k as usize]).collect();
        let inv: Vec<f64> = at.diag.iter().map(|&k| 1.0 / at_val[k]).collect();
        (a, val, at, at_val, inv)
    }

    /// The downwind order of each range of nodes is a permutation of it in which every
    /// node comes before its dominant successor in the range, except for one edge on
    /// each cycle of the successor map (a cycle must break somewhere).
    #[test]
    fn the_downwind_order_breaks_each_cycle_once() {
        for (n, seed) in [(1, 1), (2, 2), (40, 3), (500, 4), (501, 5)] {
            let (p, a, next) = dominant_rows(n, seed);
            for range in [0..n, 0..n / 2, n / 2..n] {
                let (order, split) = downwind_order(&p, &a, range.clone());
                assert!(split <= order.len() && (order.len() < 2 || split >= order.len() / 2), "n {n}");
                let mut position = vec![usize::MAX; n];
                for (k, &v) in order.iter().enumerate() {
                    assert!(range.contains(&(v as usize)) && position[v as usize] == usize::MAX, "n {n}");
                    position[v as usize] = k;
                }
                assert_eq!(order.len(), range.len());
                // The successor map within the range (the whole map's where it stays in
                // the range), its backward edges and its cycles.
                let succ = |i: usize| {
                    let mut best: Option<(f64, usize)> = None;
                    for k in (p.ptr[i]..p.ptr[i + 1]).filter(|&k| k != p.diag[i]) {
                        let (j, v) = (p.idx[k] as usize, a[k].abs());
                        if range.contains(&j) && best.is_none_or(|(m, _)| v > m) {
                            best = Some((v, j));
                        }
                    }
                    let j = best.map(|(_, j)| j);
                    if next[i].is_some_and(|d| range.contains(&d)) {
                        assert_eq!(j, next[i]);
                    }
                    j
                };
                let backward = range.clone().filter(|&i| succ(i).is_some_and(|j| position[j] < position[i])).count();
                let mut cycles = 0;
                let mut seen = vec![0usize; n];
                for start in range.clone() {
                    let mut v = Some(start);
                    while let Some(i) = v.filter(|&i| seen[i] == 0) {
                        seen[i] = start + 1;
                        v = succ(i);
                    }
                    if v.is_some_and(|i| seen[i] == start + 1) {
                        cycles += 1;
                    }
                }
                assert_eq!(backward, cycles, "n {n}, range {range:?}");
            }
        }
    }

    /// On an acyclic chain of states numbered at random (`A = I - gamma P` with one
    /// successor per state), the visitation `A^T d = b` is lower triangular in the
    /// downwind order. A sweep in that order interleaves two stripes, the second of which
    /// starts from a stale value inside this one chain: two sweeps solve it exactly,
    /// where the natural order's two (forward, backward) do not. On two chains, the
    /// second stripe starts with the second chain, and one sweep solves both.
    #[test]
    fn a_downwind_sweep_solves_a_chain_exactly() {
        use rand::{SeedableRng, rngs::StdRng, seq::SliceRandom};
        let (n, gamma) = (200, 0.99);
        let mut chain: Vec<usize> = (0..n).collect();
        chain.shuffle(&mut StdRng::seed_from_u64(9));
        let mut next = vec![None; n];
        for w in chain.windows(2) {
            next[w[0]] = Some(w[1]);
        }
        let (a, val, at, at_val, inv) = successor_system(&next, gamma);
        let b: Vec<f64> = (0..n).map(|i| 1.0 + (i % 3) as f64).collect();
        // The exact visitation, along the chain.
        let mut exact = vec![0.0; n];
        let mut carried = 0.0;
        for &s in &chain {
            exact[s] = b[s] + gamma * carried;
            carried = exact[s];
        }
        let (nodes, split) = downwind_order(&a, &val, 0..n);
        assert_eq!(nodes.iter().map(|&v| v as usize).collect::<Vec<_>>(), chain);
        assert_eq!(split, n / 2, "no chain starts within an eighth of the middle");
        let m = &Compressed(&at, &at_val);
        let solved = |x: &[f64]| x.iter().zip(&exact).all(|(x, e)| (x - e).abs() <= 1e-12 * e.abs());
        let (mut x, mut natural) = (vec![0.0; n], vec![0.0; n]);
        for sweep in 0..2 {
            assert!(!solved(&x), "downwind, sweep {sweep}");
            sweep_order(m, &inv, &b, &mut x, &Downwind { nodes: &nodes, split });
            sweep_rows(m, &inv, &b, &mut natural, 0, n, sweep == 0);
        }
        assert!(solved(&x), "downwind");
        assert!(!solved(&natural), "natural");
    }

    /// Two chains of the same length, the second numbered after the first: the second
    /// stripe of the downwind order starts exactly at the second chain.
    #[test]
    fn the_downwind_stripes_start_a_chain() {
        let (n, gamma) = (100, 0.99);
        let next: Vec<Option<usize>> = (0..n).map(|i| (i + 1 != n / 2 && i + 1 != n).then_some(i + 1)).collect();
        let (a, val, at, at_val, inv) = successor_system(&next, gamma);
        let (nodes, split) = downwind_order(&a, &val, 0..n);
        assert_eq!((nodes, split), ((0..n as u32).collect::<Vec<_>>(), n / 2));
        let b = vec![1.0; n];
        let mut x = vec![0.0; n];
        let nodes: Vec<u32> = (0..n as u32).collect();
        sweep_order(&Compressed(&at, &at_val), &inv, &b, &mut x, &Downwind { nodes: &nodes, split });
        for (i, x) in x.iter().enumerate() {
            let k = i % (n / 2);
            let exact = (1.0 - gamma.powi(k as i32 + 1)) / (1.0 - gamma);
            assert!((x - exact).abs() <= 1e-12 * exact, "node {i}: {x} against {exact}");
        }
    }

    /// The split sweeps exchange only the bands the halves read of each other; they give
    /// the bits of the plain definition (each half reads a copy of the other's entries as
    /// they were before the sweep), on a banded matrix and on one with long jumps.
    #[test]
    fn split_sweeps_exchange_only_what_the_halves_read() {
        let n = 61;
        for (jump, band) in [(3, (27, 33)), (40, (0, 61))] {
            // Row i: 2 on the diagonal, -0.5 and -0.3 at i + jump and i - jump if inside.
            let (mut ptr, mut idx, mut val, mut diag) = (vec![0], Vec::new(), Vec::new(), Vec::new());
            for i in 0..n {
                if i >= jump {
                    idx.push((i - jump) as u32);
                    val.push(-0.3);
                }
                diag.push(idx.len());
                idx.push(i as u32);
                val.push(2.0 + (i % 3) as f64 * 0.25);
                if i + jump < n {
                    idx.push((i + jump) as u32);
                    val.push(-0.5);
                }
                ptr.push(idx.len());
            }
            let p = Pattern { ptr, idx, diag };
            let band_found = CrossBand::new(&p);
            assert_eq!((band_found.lo, band_found.hi), band);
            let inv: Vec<f64> = p.diag.iter().map(|&k| 1.0 / val[k]).collect();
            let b: Vec<f64> = (0..n).map(|i| ((i * 7919) % 13) as f64 / 13.0 - 0.4).collect();
            let start: Vec<f64> = (0..n).map(|i| (i % 5) as f64 * 0.1).collect();
            for (sweeps, forward) in [(1, true), (2, false), (5, true)] {
                let (mut x, mut shadow) = (start.clone(), Vec::new());
                let m = &Compressed(&p, &val);
                let mid = n / 2;
                sweep_halves(n, &mut x, band_found, sweeps, &mut shadow, |x, half, sweep| {
                    let (start, end) = if half == 0 { (0, mid) } else { (mid, n) };
                    sweep_rows(m, &inv, &b, x, start, end, forward == (sweep % 2 == 0))
                });
                let (mut plain, mid) = (start.clone(), n / 2);
                for sweep in 0..sweeps {
                    let forward = forward == (sweep % 2 == 0);
                    let mut other = plain.clone();
                    sweep_rows(m, &inv, &b, &mut plain, 0, mid, forward);
                    sweep_rows(m, &inv, &b, &mut other, mid, n, forward);
                    plain[mid..].copy_from_slice(&other[mid..]);
                }
                assert!(x.iter().zip(&plain).all(|(a, c)| a.to_bits() == c.to_bits()), "jump {jump}, {sweeps} sweeps");
            }
        }
    }
    /// Padded rows give the compressed rows' residuals and sweeps to the bit, with rows
    /// of every length up to the width, zero numbers and negative values (whose
    /// products with the padding are -0); rows too uneven or too wide are not padded.
    #[test]
    fn padded_rows_sum_like_the_compressed_rows() {
        let n = 40;
        // Row i: the diagonal, then up to four neighbours at distances 1 and 7, some
        // missing (rows of 1 to 5 entries), one number an exact zero.
        let (mut ptr, mut idx, mut val, mut diag) = (vec![0], Vec::new(), Vec::new(), Vec::new());
        for i in 0..n {
            let mut row: Vec<(usize, f64)> = vec![(i, 2.5 + (i % 4) as f64 * 0.5)];
            for (k, j) in [i.wrapping_sub(7), i.wrapping_sub(1), i + 1, i + 7].into_iter().enumerate() {
                if j < n && (i + k) % 6 != 0 {
                    row.push((j, if (i * 5 + k) % 11 == 0 { 0.0 } else { -0.1 - 0.13 * k as f64 }));
                }
            }
            row.sort_by_key(|&(j, _)| j);
            diag.push(idx.len() + row.iter().position(|&(j, _)| j == i).unwrap());
            idx.extend(row.iter().map(|&(j, _)| j as u32));
            val.extend(row.iter().map(|&(_, v)| v));
            ptr.push(idx.len());
        }
        let p = Pattern { ptr, idx, diag };
        let pd = Padded::new(&p).expect("rows of at most 5 entries, padding below a quarter");
        assert_eq!(pd.width, 5);
        let mut padded_val = vec![f64::NAN; pd.idx.len()];
        pd.fill(&p, &val, &mut padded_val);
        let inv: Vec<f64> = p.diag.iter().map(|&k| 1.0 / val[k]).collect();
        let b: Vec<f64> = (0..n).map(|i| ((i * 7919) % 13) as f64 / 13.0 - 0.4).collect();
        let start: Vec<f64> = (0..n).map(|i| (i % 5) as f64 * 0.3 - 0.7).collect();
        let (compressed, fixed) = (Compressed(&p, &val), Fixed::<5>::new(&pd.idx, &padded_val));
        for i in 0..n {
            assert_eq!(compressed.dot(i, &start).to_bits(), fixed.dot(i, &start).to_bits(), "row {i}");
        }
        for forward in [true, false] {
            let (mut x, mut y) = (start.clone(), start.clone());
            for sweep in 0..3 {
                sweep_rows(&compressed, &inv, &b, &mut x, 0, n, forward == (sweep % 2 == 0));
                sweep_rows(&fixed, &inv, &b, &mut y, 0, n, forward == (sweep % 2 == 0));
            }
            assert!(x.iter().zip(&y).all(|(a, c)| a.to_bits() == c.to_bits()), "forward {forward}");
        }
        // Every width that `Padded::new` may choose has its kernel: one row of ones.
        for width in PADDED_WIDTHS {
            let (idx, v) = (vec![0u32; width], vec![1.0; width]);
            let dot = with_rows!(Rows::Padded(width, &idx, &v), |m| m.dot(0, &[0.5]));
            assert_eq!(dot.to_bits(), (0.5 * width as f64).to_bits(), "width {width}");
        }
        // One row of nine entries: wider than any padded kernel.
        let wide = Pattern { ptr: vec![0, 9, 10], idx: vec![0, 1, 1, 1, 1, 1, 1, 1, 1, 1], diag: vec![0, 9] };
        assert!(Padded::new(&wide).is_none());
        // Rows of 1 and 4 entries: padding would add 60% to the entries.
        let uneven = Pattern { ptr: vec![0, 1, 5], idx: vec![0, 0, 1, 1, 1], diag: vec![0, 2] };
        assert!(Padded::new(&uneven).is_none());
    }
}
