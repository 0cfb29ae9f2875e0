//! The tabular MDP\R of Sec. 2: states, actions, transitions, discount and start
//! distribution, with no reward.

use rand::{Rng, RngExt};

use crate::multilevel::Hierarchy;
use crate::{MdpError, Result};

/// Tolerance on the sum of a probability row or distribution.
pub const SUM_TOLERANCE: f64 = 1e-9;

/// One entry of the transition model: `P(next_state | state, action) = probability`.
///
/// Entries that repeat a `(state, action, next_state)` triple add up.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Transition {
    /// Source state `s`.
    pub state: usize,
    /// Action `a`.
    pub action: usize,
    /// Destination state `s'`.
    pub next_state: usize,
    /// `P(s' | s, a)`.
    pub probability: f64,
}

/// The transitions out of one state, for every action at once.
///
/// `successors` is the union over actions of the states reachable in one step,
/// sorted; `probabilities` is a row-major `n_actions x successors.len()` block, so
/// `probabilities[a * successors.len() + j] = P(successors[j] | s, a)`.
#[derive(Debug, Clone, Copy)]
pub struct SuccessorBlock<'a> {
    /// Sorted successor states (union over actions).
    pub successors: &'a [u32],
    /// Row-major `n_actions x successors.len()` probabilities.
    pub probabilities: &'a [f64],
}

impl<'a> SuccessorBlock<'a> {
    /// The probability row of one action, aligned with `successors`.
    #[inline]
    pub fn row(&self, action: usize) -> &'a [f64] {
        let n = self.successors.len();
        &self.probabilities[action * n..(action + 1) * n]
    }

    /// `sum_j P(s_j | s, a) values[s_j]`.
    #[inline]
    pub fn expected(&self, action: usize, values: &[f64]) -> f64 {
        self.row(action).iter().zip(self.successors).map(|(p, &next)| p * values[next as usize]).sum()
    }
}

/// A finite MDP without reward, `(S, A, T, gamma, D)` of Sec. 2.
///
/// Built once by [`TabularMdp::new`], which checks every number, and immutable after.
///
/// # Layout
/// Each state owns one block of successors shared by all its actions (the union of
/// the states any action reaches) and a small dense `n_actions x n_successors` block of
/// probabilities. A Bellman backup of a state then reads the successor values once and
/// computes every action's expectation from the same cache lines; in a gridworld, where
/// all four actions reach the same five cells, no zero is stored.
#[derive(Debug, Clone, PartialEq)]
pub struct TabularMdp {
    n_states: usize,
    n_actions: usize,
    gamma: f64,
    initial: Vec<f64>,
    initial_cdf: Vec<f64>,
    offsets: Vec<usize>,
    successors: Vec<u32>,
    probabilities: Vec<f64>,
    /// The multigrid's aggregation hierarchies (plain and smoothed), each built on first
    /// use and shared by every [`crate::IterativeEvaluator`] of this MDP (they do not
    /// depend on the policy).
    hierarchy: HierarchyCache,
}

/// Lazily built [`Hierarchy`]s, plain aggregation first, smoothed second; a clone of the
/// MDP shares them.
#[derive(Clone, Default)]
struct HierarchyCache([std::sync::OnceLock<std::sync::Arc<Hierarchy>>; 2]);

/// A cache is not part of the MDP's value: two MDPs are equal whatever they built.
impl PartialEq for HierarchyCache {
    fn eq(&self, _: &Self) -> bool {
        true
    }
}

impl std::fmt::Debug for HierarchyCache {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let built = |i: usize| if self.0[i].get().is_some() { "built" } else { "empty" };
        write!(f, "HierarchyCache(plain: {}, smoothed: {})", built(0), built(1))
    }
}

impl TabularMdp {
    /// Builds and validates an MDP\R.
    ///
    /// Checks: at least one state and one action, `gamma` in `[0, 1)`, indices in
    /// range, every probability finite and in `[0, 1]`, every `(s, a)` row summing to 1
    /// within [`SUM_TOLERANCE`] (rows with no entry sum to 0 and are rejected), and
    /// `initial` a distribution over the states within the same tolerance.
    pub fn new(
        n_states: usize,
        n_actions: usize,
        gamma: f64,
        initial: Vec<f64>,
        transitions: impl IntoIterator<Item = Transition>,
    ) -> Result<Self> {
        if n_states == 0 || n_actions == 0 {
            return Err(MdpError::Empty { n_states, n_actions });
        }
        if n_states > u32::MAX as usize {
            return Err(MdpError::TooManyStates { n_states, max: u32::MAX as usize });
        }
        if !(0.0..1.0).contains(&gamma) {
            return Err(MdpError::Discount(gamma));
        }
        if initial.len() != n_states {
            return Err(MdpError::InitialLength { got: initial.len(), expected: n_states });
        }
        check_distribution("initial distribution", &initial)?;

        // Validate and bucket the entries by source state. Sized from the iterator's
        // hint: growing by doubling copies the list into fresh pages at each step.
        let transitions = transitions.into_iter();
        let mut entries: Vec<(u32, u32, u32, f64)> = Vec::with_capacity(transitions.size_hint().0);
        for (index, t) in transitions.enumerate() {
            for (what, value, bound) in
                [("state", t.state, n_states), ("action", t.action, n_actions), ("next state", t.next_state, n_states)]
            {
                if value >= bound {
                    return Err(MdpError::TransitionIndex { index, what, value, bound });
                }
            }
            if !(0.0..=1.0).contains(&t.probability) {
                return Err(MdpError::Probability {
                    index,
                    state: t.state,
                    action: t.action,
                    next_state: t.next_state,
                    probability: t.probability,
                });
            }
            entries.push((t.state as u32, t.next_state as u32, t.action as u32, t.probability));
        }
        // Every (state, action) row needs an entry: find a missing one before
        // allocating anything proportional to n_states * n_actions (a file may claim
        // 10^11 actions in a hundred bytes).
        let rows = n_states.checked_mul(n_actions);
        if rows.is_none_or(|rows| rows > entries.len()) {
            let mut present: Vec<(u32, u32)> = entries.iter().map(|e| (e.0, e.2)).collect();
            present.sort_unstable();
            present.dedup();
            let missing = (0..n_states)
                .flat_map(|s| (0..n_actions).map(move |a| (s, a)))
                .zip(present.iter().map(Some).chain(std::iter::repeat(None)))
                .find(|((s, a), p)| p.is_none_or(|&(ps, pa)| (ps as usize, pa as usize) != (*s, *a)))
                .map(|(row, _)| row)
                .expect("fewer entries than rows leaves a row without one");
            return Err(MdpError::MissingRow { state: missing.0, action: missing.1 });
        }
        sort_entries(&mut entries);

        let mut offsets = Vec::with_capacity(n_states + 1);
        // At most one successor per entry; about as many probabilities as entries when
        // the actions of a state share their successors.
        let mut successors: Vec<u32> = Vec::with_capacity(entries.len());
        let mut probabilities: Vec<f64> = Vec::with_capacity(entries.len());
        let mut sums = vec![0.0; n_actions];
        let mut rest = entries.as_slice();
        offsets.push(0);
        for state in 0..n_states as u32 {
            // A linear scan: a binary search over the whole remaining list missed the
            // cache at every step (3.5% of a profiled 1024 x 1024 run, about 0.9 s).
            let split = rest.iter().position(|e| e.0 != state).unwrap_or(rest.len());
            let (here, tail) = rest.split_at(split);
            rest = tail;
            let first = successors.len();
            for e in here {
                if successors.len() == first || *successors.last().expect("non-empty") != e.1 {
                    successors.push(e.1);
                }
            }
            let n = successors.len() - first;
            let base = probabilities.len();
            probabilities.resize(base + n * n_actions, 0.0);
            let block_succ = &successors[first..];
            for &(_, next, action, p) in here {
                let j = block_succ.binary_search(&next).expect("successor in union");
                probabilities[base + action as usize * n + j] += p;
            }
            // Repeated entries that add up to 1 plus rounding are 1.
            for v in &mut probabilities[base..] {
                if *v > 1.0 && *v <= 1.0 + SUM_TOLERANCE {
                    *v = 1.0;
                }
            }
            sums.iter_mut().for_each(|x| *x = 0.0);
            for a in 0..n_actions {
                sums[a] = probabilities[base + a * n..base + (a + 1) * n].iter().sum();
            }
            for (action, &sum) in sums.iter().enumerate() {
                if (sum - 1.0).abs() > SUM_TOLERANCE {
                    let state = state as usize;
                    if here.iter().all(|e| e.2 as usize != action) {
                        return Err(MdpError::MissingRow { state, action });
                    }
                    return Err(MdpError::RowSum { state, action, sum });
                }
            }
            offsets.push(successors.len());
        }

        let initial_cdf = cumulative(&initial);
        Ok(Self {
            n_states,
            n_actions,
            gamma,
            initial,
            initial_cdf,
            offsets,
            successors,
            probabilities,
            hierarchy: HierarchyCache::default(),
        })
    }

    /// Number of states `|S|`.
    #[inline]
    pub fn n_states(&self) -> usize {
        self.n_states
    }

    /// Number of actions `|A|`.
    #[inline]
    pub fn n_actions(&self) -> usize {
        self.n_actions
    }

    /// Discount factor `gamma` in `[0, 1)`.
    #[inline]
    pub fn gamma(&self) -> f64 {
        self.gamma
    }

    /// Initial-state distribution `D`.
    #[inline]
    pub fn initial(&self) -> &[f64] {
        &self.initial
    }

    /// The multigrid hierarchy of this MDP with plain or smoothed aggregation, built on
    /// the first call (by any evaluator).
    pub(crate) fn hierarchy(&self, smoothed: bool) -> &Hierarchy {
        self.hierarchy.0[usize::from(smoothed)].get_or_init(|| std::sync::Arc::new(Hierarchy::new(self, smoothed)))
    }

    /// The successor block of `state` (see [`SuccessorBlock`]).
    #[inline]
    pub fn block(&self, state: usize) -> SuccessorBlock<'_> {
        let (lo, hi) = (self.offsets[state], self.offsets[state + 1]);
        let n = hi - lo;
        SuccessorBlock {
            successors: &self.successors[lo..hi],
            probabilities: &self.probabilities[lo * self.n_actions..lo * self.n_actions + n * self.n_actions],
        }
    }

    /// Total number of stored successor entries (sum over states of the union sizes).
    pub fn n_successor_entries(&self) -> usize {
        self.successors.len()
    }

    /// `P(next_state | state, action)` (zero when not stored, also for a `next_state`
    /// out of range).
    ///
    /// # Panics
    /// If `state` or `action` is out of range.
    pub fn probability(&self, state: usize, action: usize, next_state: usize) -> f64 {
        assert!(
            state < self.n_states() && action < self.n_actions(),
            "P: (state {state}, action {action}) is out of range ({} states, {} actions)",
            self.n_states(),
            self.n_actions()
        );
        let block = self.block(state);
        match block.successors.binary_search(&(next_state as u32)) {
            Ok(j) => block.row(action)[j],
            Err(_) => 0.0,
        }
    }

    /// Draws `s0 ~ D`.
    pub fn sample_initial<R: Rng + ?Sized>(&self, rng: &mut R) -> usize {
        sample_cumulative(&self.initial_cdf, rng.random())
    }

    /// Draws `s' ~ P(. | state, action)`.
    pub fn sample_next<R: Rng + ?Sized>(&self, state: usize, action: usize, rng: &mut R) -> usize {
        let block = self.block(state);
        block.successors[sample_row(block.row(action), rng.random())] as usize
    }
}

/// Checks that `values` is a probability distribution within [`SUM_TOLERANCE`].
pub(crate) fn check_distribution(what: &'static str, values: &[f64]) -> Result<()> {
    if values.is_empty() {
        return Err(MdpError::NoData(what));
    }
    for (index, &value) in values.iter().enumerate() {
        if !(value.is_finite() && value >= 0.0) {
            return Err(MdpError::DistributionEntry { what, index, value });
        }
    }
    // Compensated: a plain running sum of 6.4e7 entries of 1/6.4e7 is already 1.1e-9
    // below 1, and would refuse a valid distribution of that many states.
    let sum = compensated_sum(values);
    if (sum - 1.0).abs() > SUM_TOLERANCE {
        return Err(MdpError::DistributionSum { what, sum });
    }
    Ok(())
}

/// `sum(values)` with Neumaier's compensation: the rounding error of each addition is
/// carried along, so the error is about `eps |sum| + n eps^2 sum |x|` instead of a
/// plain sum's `n eps sum |x|`: within a few ulps of the sum while `n eps` is small.
fn compensated_sum(values: &[f64]) -> f64 {
    let (mut sum, mut carry) = (0.0f64, 0.0f64);
    for &x in values {
        let t = sum + x;
        carry += if sum.abs() >= x.abs() { (sum - t) + x } else { (x - t) + sum };
        sum = t;
    }
    sum + carry
}

/// Orders the entries by `(state, next state, action)`. Files list them state by state
/// (the gridworld's by `(state, action, next state)`): then each state's few entries are
/// ordered where they are, in one pass, instead of by a sort of the whole list, which took
/// about a quarter of loading the 1024 x 1024 gridworld (12.6 million entries). Repeated
/// triples keep their order in the file either way.
fn sort_entries(entries: &mut [(u32, u32, u32, f64)]) {
    let key = |e: &(u32, u32, u32, f64)| (e.0, e.1, e.2);
    if !entries.is_sorted_by_key(|e| e.0) {
        entries.sort_by_key(key);
        return;
    }
    let mut rest = entries;
    while let Some(first) = rest.first() {
        let n = rest.iter().position(|e| e.0 != first.0).unwrap_or(rest.len());
        let (group, tail) = rest.split_at_mut(n);
        group.sort_by_key(key);
        rest = tail;
    }
}

fn cumulative(p: &[f64]) -> Vec<f64> {
    let mut acc = 0.0;
    p.iter()
        .map(|x| {
            acc += x;
            acc
        })
        .collect()
}

/// Index drawn with probability `p[i]` by inverting cumulative sums `cdf` (the last
/// sum may differ from 1 by rounding). A draw past the last sum falls on the last
/// index with positive mass.
pub(crate) fn sample_cumulative(cdf: &[f64], u: f64) -> usize {
    let target = u * cdf[cdf.len() - 1];
    let i = cdf.partition_point(|&c| c <= target);
    if i < cdf.len() { i } else { (1..cdf.len()).rev().find(|&i| cdf[i] > cdf[i - 1]).unwrap_or(0) }
}

/// Index drawn with probability `p[i]` by a linear scan (rows here are short).
pub(crate) fn sample_row(p: &[f64], u: f64) -> usize {
    let mut acc = 0.0;
    for (i, &pi) in p.iter().enumerate() {
        acc += pi;
        if u < acc {
            return i;
        }
    }
    p.iter().rposition(|&pi| pi > 0.0).unwrap_or(0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_distribution_is_summed_with_compensation() {
        // 1 - 1.2e-9, then 2.4e7 entries of 5e-17: each is below half an ulp of the
        // running sum, so a plain sum stays at 1 - 1.2e-9 and would refuse the exact
        // total of 1.
        let mut values = vec![5e-17; 24_000_001];
        values[0] = 1.0 - 1.2e-9;
        assert!((values.iter().sum::<f64>() - 1.0).abs() > SUM_TOLERANCE);
        assert!((compensated_sum(&values) - 1.0).abs() < 1e-15);
        check_distribution("initial distribution", &values).unwrap();
        // It still refuses what is not a distribution.
        values[0] = 1.0 - 3e-9;
        let err = check_distribution("initial distribution", &values).unwrap_err();
        assert!(matches!(err, MdpError::DistributionSum { .. }), "{err}");
        // Large terms first or last, and cancellation.
        assert_eq!(compensated_sum(&[1.0, 1e100, 1.0, -1e100]).to_bits(), 2.0f64.to_bits());
        assert_eq!(compensated_sum(&[]).to_bits(), 0.0f64.to_bits());
    }

    fn t(state: usize, action: usize, next_state: usize, probability: f64) -> Transition {
        Transition { state, action, next_state, probability }
    }

    /// Entries listed state by state are ordered within each state; any other listing by
    /// a sort of the whole list: the same order, repeated triples in file order.
    #[test]
    fn entries_are_ordered_by_state_next_state_and_action() {
        let mut state = 0x2545_f491_4f6c_dd1du64;
        let mut next = |m: u64| {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            (state % m) as u32
        };
        // Few distinct keys, so that triples repeat; the probability records the file order.
        let listed: Vec<(u32, u32, u32, f64)> = (0..400).map(|i| (next(9), next(5), next(3), i as f64)).collect();
        let mut by_state = listed.clone();
        by_state.sort_by_key(|e| e.0);
        for mut entries in [listed, by_state] {
            let mut expected = entries.clone();
            expected.sort_by_key(|e| (e.0, e.1, e.2));
            sort_entries(&mut entries);
            assert_eq!(entries, expected);
        }
    }

    #[test]
    fn equality_is_of_the_mdp_not_of_its_caches() {
        let mdp = TabularMdp::new(2, 1, 0.9, vec![1.0, 0.0], vec![t(0, 0, 1, 1.0), t(1, 0, 0, 1.0)]).unwrap();
        let copy = mdp.clone();
        let _ = mdp.hierarchy(false);
        assert_eq!(mdp, copy);
        let other = TabularMdp::new(2, 1, 0.8, vec![1.0, 0.0], vec![t(0, 0, 1, 1.0), t(1, 0, 0, 1.0)]).unwrap();
        assert_ne!(mdp, other);
        let other = TabularMdp::new(2, 1, 0.9, vec![1.0, 0.0], vec![t(0, 0, 0, 1.0), t(1, 0, 0, 1.0)]).unwrap();
        assert_ne!(mdp, other);
    }

    #[test]
    fn blocks_hold_the_union_of_successors() {
        let mdp = TabularMdp::new(
            3,
            2,
            0.9,
            vec![1.0, 0.0, 0.0],
            [
                t(0, 0, 1, 0.7),
                t(0, 0, 0, 0.3),
                t(0, 1, 2, 1.0),
                t(1, 0, 1, 1.0),
                t(1, 1, 1, 0.5),
                t(1, 1, 1, 0.5),
                t(2, 0, 0, 1.0),
                t(2, 1, 0, 1.0),
            ],
        )
        .unwrap();
        let block = mdp.block(0);
        assert_eq!(block.successors, &[0, 1, 2]);
        assert_eq!(block.row(0), &[0.3, 0.7, 0.0]);
        assert_eq!(block.row(1), &[0.0, 0.0, 1.0]);
        // repeated pairs add up
        assert!((mdp.probability(1, 1, 1) - 1.0).abs() < 1e-15);
        assert_eq!(mdp.n_successor_entries(), 5);
    }

    #[test]
    fn invalid_inputs_are_named() {
        let ok = |s, a| t(s, a, 0, 1.0);
        let err = TabularMdp::new(2, 1, 0.9, vec![0.5, 0.5], [ok(0, 0), t(1, 0, 0, 1.3)]).unwrap_err();
        assert_eq!(err.to_string(), "transition 1 (state 1, action 0, next state 0): probability 1.3 is not in [0, 1]");
        let err = TabularMdp::new(2, 1, 0.9, vec![0.5, 0.5], [ok(0, 0), t(1, 0, 0, 0.6), t(1, 0, 1, 0.7)]).unwrap_err();
        assert_eq!(err, MdpError::RowSum { state: 1, action: 0, sum: 0.6 + 0.7 });
        let err = TabularMdp::new(2, 1, 0.9, vec![0.5, 0.5], [ok(0, 0)]).unwrap_err();
        assert_eq!(err, MdpError::MissingRow { state: 1, action: 0 });
        let err = TabularMdp::new(2, 1, 1.0, vec![0.5, 0.5], [ok(0, 0), ok(1, 0)]).unwrap_err();
        assert_eq!(err, MdpError::Discount(1.0));
        let err = TabularMdp::new(2, 1, 0.5, vec![0.5, 0.6], [ok(0, 0), ok(1, 0)]).unwrap_err();
        assert!(matches!(err, MdpError::DistributionSum { .. }));
        let err = TabularMdp::new(2, 1, 0.5, vec![0.5, 0.5], [ok(0, 0), t(1, 0, 2, 1.0)]).unwrap_err();
        assert!(matches!(err, MdpError::TransitionIndex { what: "next state", value: 2, .. }));
        let err = TabularMdp::new(2, 1, 0.5, vec![0.5, 0.5], [ok(0, 0), t(1, 0, 0, f64::NAN)]).unwrap_err();
        assert!(matches!(err, MdpError::Probability { .. }));
        assert!(matches!(TabularMdp::new(0, 1, 0.5, vec![], []), Err(MdpError::Empty { .. })));
        // A huge action count is a missing row, found without allocating per action.
        let err = TabularMdp::new(2, 100_000_000_000, 0.5, vec![0.5, 0.5], [ok(0, 0), ok(1, 0)]).unwrap_err();
        assert_eq!(err, MdpError::MissingRow { state: 0, action: 1 });
        let err = TabularMdp::new(2, 2, 0.5, vec![0.5, 0.5], [ok(0, 0), ok(0, 1), ok(1, 1)]).unwrap_err();
        assert_eq!(err, MdpError::MissingRow { state: 1, action: 0 });
        // As many entries as rows, one row missing and one given twice: still missing.
        let err = TabularMdp::new(2, 2, 0.5, vec![0.5, 0.5], [ok(0, 0), ok(0, 1), t(1, 1, 0, 0.5), t(1, 1, 1, 0.5)])
            .unwrap_err();
        assert_eq!(err, MdpError::MissingRow { state: 1, action: 0 });
        // A row of zero probabilities is given, and sums to 0.
        let err = TabularMdp::new(1, 1, 0.5, vec![1.0], [t(0, 0, 0, 0.0)]).unwrap_err();
        assert_eq!(err, MdpError::RowSum { state: 0, action: 0, sum: 0.0 });
        // Repeated entries summing to 1 + 2e-16 are stored as 1.
        let mdp = TabularMdp::new(1, 1, 0.5, vec![1.0], [t(0, 0, 0, 0.5), t(0, 0, 0, 0.5000000000000002)]).unwrap();
        assert!(mdp.probability(0, 0, 0) <= 1.0);
    }

    #[test]
    fn sampling_follows_the_probabilities() {
        use rand::SeedableRng;
        let mdp =
            TabularMdp::new(2, 1, 0.5, vec![0.25, 0.75], [t(0, 0, 0, 0.2), t(0, 0, 1, 0.8), t(1, 0, 1, 1.0)]).unwrap();
        let mut rng = rand::rngs::StdRng::seed_from_u64(7);
        let n = 20_000;
        let starts = (0..n).filter(|_| mdp.sample_initial(&mut rng) == 1).count();
        let moves = (0..n).filter(|_| mdp.sample_next(0, 0, &mut rng) == 1).count();
        // Hoeffding, two-sided, delta = 1e-6: |freq - p| <= sqrt(ln(2/delta) / (2n)) ~ 0.019
        let bound = ((2.0f64 / 1e-6).ln() / (2.0 * n as f64)).sqrt();
        assert!((starts as f64 / n as f64 - 0.75).abs() < bound);
        assert!((moves as f64 / n as f64 - 0.8).abs() < bound);
        assert!((0..100).all(|_| mdp.sample_next(1, 0, &mut rng) == 1));
    }
}
