//! Feature maps `phi` and linear rewards `R = w . phi` (Sec. 2, footnote 3).
//!
//! A map is stored densely (row-major, `8 k` bytes per row) or sparsely (compressed
//! sparse rows: a `u32` index and an `f64` value per non-zero, `12 nnz + 8` bytes per
//! row). Consumers read rows through [`FeatureRow`], which works the same for both.

use crate::{MdpError, Result};

/// Whether features depend on the state alone or on the state and the action.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FeatureKind {
    /// `phi: S -> [0, 1]^k` (Sec. 2).
    State,
    /// `phi: S x A -> [0, 1]^k` (footnote 3).
    StateAction {
        /// Number of actions.
        n_actions: usize,
    },
}

impl FeatureKind {
    fn rows_per_state(self) -> usize {
        match self {
            FeatureKind::State => 1,
            FeatureKind::StateAction { n_actions } => n_actions,
        }
    }

    /// `"state 3"` or `"state 3, action 1"` for row `row`.
    fn row_name(self, row: usize) -> String {
        match self {
            FeatureKind::State => format!("state {row}"),
            FeatureKind::StateAction { n_actions } => format!("state {}, action {}", row / n_actions, row % n_actions),
        }
    }
}

/// How the values are stored.
#[derive(Debug, Clone)]
enum Storage {
    /// Row-major: `n_features` values per row.
    Dense(Vec<f64>),
    /// Compressed sparse rows: the non-zeros of row `r` are
    /// `indices[starts[r]..starts[r + 1]]` (strictly increasing) and the same range of
    /// `values` (all in `(0, 1]`).
    Sparse { starts: Vec<usize>, indices: Vec<u32>, values: Vec<f64> },
}

/// A feature map with values in `[0, 1]^k`, checked when built.
///
/// Both kinds answer [`Features::row`] for a `(state, action)` pair, and both storages
/// (dense, or sparse for maps with few non-zeros per row such as one-hot indicators)
/// give the same [`FeatureRow`], so code that consumes features need not care which
/// one it has.
///
/// Memory: dense storage takes `8 k` bytes per row, sparse storage `12 nnz + 8` bytes
/// per row (`nnz` non-zeros), where a row is a state, or a `(state, action)` pair for
/// state-action features.
#[derive(Debug, Clone)]
pub struct Features {
    kind: FeatureKind,
    n_states: usize,
    n_features: usize,
    /// One row per state, or per `(state, action)` with the action varying fastest.
    storage: Storage,
}

/// The same map: the same kind, sizes and values, whichever the storage (a dense map
/// equals its sparse copy).
impl PartialEq for Features {
    fn eq(&self, other: &Self) -> bool {
        if (self.kind, self.n_states, self.n_features) != (other.kind, other.n_states, other.n_features) {
            return false;
        }
        let n_actions = match self.kind {
            FeatureKind::State => 1,
            FeatureKind::StateAction { n_actions } => n_actions,
        };
        match (&self.storage, &other.storage) {
            (Storage::Dense(a), Storage::Dense(b)) => a == b,
            _ => (0..self.n_states)
                .all(|s| (0..n_actions).all(|a| self.row(s, a).to_dense() == other.row(s, a).to_dense())),
        }
    }
}

impl Features {
    /// State features from a row-major `n_states x n_features` array (dense storage).
    pub fn state(n_states: usize, n_features: usize, values: Vec<f64>) -> Result<Self> {
        Self::build(FeatureKind::State, n_states, n_features, values)
    }

    /// State features from one row per state (dense storage).
    pub fn from_rows(rows: &[Vec<f64>]) -> Result<Self> {
        let n_features = rows.first().map_or(0, Vec::len);
        for (state, row) in rows.iter().enumerate() {
            if row.len() != n_features {
                return Err(MdpError::FeatureRowLength { state, got: row.len(), expected: n_features });
            }
        }
        Self::state(rows.len(), n_features, rows.concat())
    }

    /// State-action features from a row-major `(n_states * n_actions) x n_features`
    /// array, row `state * n_actions + action` (dense storage).
    pub fn state_action(n_states: usize, n_actions: usize, n_features: usize, values: Vec<f64>) -> Result<Self> {
        Self::build(FeatureKind::StateAction { n_actions }, n_states, n_features, values)
    }

    /// State features stored sparsely, from one list of `(feature index, value)` pairs
    /// per state (`n_states` lists).
    ///
    /// Each index must be below `n_features` and appear at most once in its list, and
    /// each value must be in `[0, 1]`; a list need not be sorted. Entries not listed
    /// are zero, and listed zeros are accepted and not stored.
    ///
    /// ```
    /// use mdp_core::Features;
    ///
    /// // One-hot: state s has feature s / 2.
    /// let phi = Features::sparse_state(4, 2, (0..4).map(|s| [(s / 2, 1.0)]))?;
    /// assert_eq!(phi.to_dense(3, 0), [0.0, 1.0]);
    /// assert_eq!(phi.row(3, 0).iter().collect::<Vec<_>>(), [(1, 1.0)]);
    /// # Ok::<(), mdp_core::MdpError>(())
    /// ```
    pub fn sparse_state<R>(n_states: usize, n_features: usize, rows: impl IntoIterator<Item = R>) -> Result<Self>
    where
        R: IntoIterator<Item = (usize, f64)>,
    {
        Self::build_sparse(FeatureKind::State, n_states, n_features, rows)
    }

    /// State-action features stored sparsely, from one list of `(feature index, value)`
    /// pairs per `(state, action)`, in the order `state * n_actions + action`. The
    /// checks are those of [`Features::sparse_state`].
    pub fn sparse_state_action<R>(
        n_states: usize,
        n_actions: usize,
        n_features: usize,
        rows: impl IntoIterator<Item = R>,
    ) -> Result<Self>
    where
        R: IntoIterator<Item = (usize, f64)>,
    {
        Self::build_sparse(FeatureKind::StateAction { n_actions }, n_states, n_features, rows)
    }

    /// The number of rows, once the sizes are checked.
    fn check_sizes(kind: FeatureKind, n_states: usize, n_features: usize) -> Result<usize> {
        if n_states == 0 {
            return Err(MdpError::NoData("feature map"));
        }
        if n_features == 0 {
            return Err(MdpError::NoData("feature vector"));
        }
        if kind.rows_per_state() == 0 {
            return Err(MdpError::NoData("action set of the state-action features"));
        }
        Ok(n_states.saturating_mul(kind.rows_per_state()))
    }

    fn build(kind: FeatureKind, n_states: usize, n_features: usize, values: Vec<f64>) -> Result<Self> {
        let n_rows = Self::check_sizes(kind, n_states, n_features)?;
        let expected = n_rows.saturating_mul(n_features);
        if values.len() != expected {
            return Err(MdpError::Length { what: "feature array", got: values.len(), expected });
        }
        if let Some(i) = values.iter().position(|v| !(0.0..=1.0).contains(v)) {
            let row = kind.row_name(i / n_features);
            return Err(MdpError::FeatureValue { row, feature: i % n_features, value: values[i] });
        }
        Ok(Self { kind, n_states, n_features, storage: Storage::Dense(values) })
    }

    fn build_sparse<R>(
        kind: FeatureKind,
        n_states: usize,
        n_features: usize,
        rows: impl IntoIterator<Item = R>,
    ) -> Result<Self>
    where
        R: IntoIterator<Item = (usize, f64)>,
    {
        let n_rows = Self::check_sizes(kind, n_states, n_features)?;
        if n_features > u32::MAX as usize {
            return Err(MdpError::TooManyFeatures { n_features, max: u32::MAX as usize });
        }
        let mut starts = Vec::with_capacity(n_rows.min(1 << 24) + 1);
        starts.push(0);
        let (mut indices, mut values) = (Vec::new(), Vec::new());
        let mut entries: Vec<(usize, f64)> = Vec::new();
        let mut got = 0;
        for (row, list) in rows.into_iter().enumerate() {
            got = row + 1;
            if row >= n_rows {
                continue;
            }
            entries.clear();
            for (feature, value) in list {
                if feature >= n_features {
                    return Err(MdpError::FeatureIndex { row: kind.row_name(row), feature, n_features });
                }
                if !(0.0..=1.0).contains(&value) {
                    return Err(MdpError::FeatureValue { row: kind.row_name(row), feature, value });
                }
                entries.push((feature, value));
            }
            entries.sort_unstable_by_key(|e| e.0);
            if let Some(pair) = entries.windows(2).find(|pair| pair[0].0 == pair[1].0) {
                return Err(MdpError::DuplicateFeature { row: kind.row_name(row), feature: pair[0].0 });
            }
            for &(feature, value) in &entries {
                if value != 0.0 {
                    indices.push(feature as u32);
                    values.push(value);
                }
            }
            starts.push(indices.len());
        }
        if got != n_rows {
            return Err(MdpError::FeatureRows { got, expected: n_rows });
        }
        indices.shrink_to_fit();
        values.shrink_to_fit();
        Ok(Self { kind, n_states, n_features, storage: Storage::Sparse { starts, indices, values } })
    }

    /// Which variant this is.
    pub fn kind(&self) -> FeatureKind {
        self.kind
    }

    /// Number of states.
    pub fn n_states(&self) -> usize {
        self.n_states
    }

    /// Dimension `k`.
    pub fn n_features(&self) -> usize {
        self.n_features
    }

    /// Whether the values are stored sparsely (built by [`Features::sparse_state`] or
    /// [`Features::sparse_state_action`]).
    pub fn is_sparse(&self) -> bool {
        matches!(self.storage, Storage::Sparse { .. })
    }

    /// Number of values stored: `k` per row when dense, the non-zeros when sparse.
    pub fn n_stored(&self) -> usize {
        match &self.storage {
            Storage::Dense(values) | Storage::Sparse { values, .. } => values.len(),
        }
    }

    /// `phi(state, action)`; the action is ignored for state features.
    ///
    /// # Panics
    /// If `state` is not below `n_states`, or (state-action features) `action` is not
    /// below their number of actions: the row would be another pair's.
    #[inline]
    pub fn row(&self, state: usize, action: usize) -> FeatureRow<'_> {
        assert!(state < self.n_states, "phi: state {state} is out of range (there are {} states)", self.n_states);
        let row = match self.kind {
            FeatureKind::State => state,
            FeatureKind::StateAction { n_actions } => {
                assert!(action < n_actions, "phi: action {action} is out of range (there are {n_actions} actions)");
                state * n_actions + action
            }
        };
        self.row_at(row)
    }

    /// Row `row` of the storage (`state * n_actions + action` for state-action features).
    #[inline]
    fn row_at(&self, row: usize) -> FeatureRow<'_> {
        let k = self.n_features;
        match &self.storage {
            Storage::Dense(values) => {
                FeatureRow { n_features: k, repr: RowRepr::Dense(&values[row * k..(row + 1) * k]) }
            }
            Storage::Sparse { starts, indices, values } => {
                let range = starts[row]..starts[row + 1];
                FeatureRow {
                    n_features: k,
                    repr: RowRepr::Sparse { indices: &indices[range.clone()], values: &values[range] },
                }
            }
        }
    }

    fn n_rows(&self) -> usize {
        self.n_states * self.kind.rows_per_state()
    }

    /// `phi(state, action)` as `k` numbers, zeros included.
    pub fn to_dense(&self, state: usize, action: usize) -> Vec<f64> {
        self.row(state, action).to_dense()
    }

    /// The features restricted to the listed columns, in that order (footnote 8 runs
    /// the algorithm on the non-zero-reward macrocells only). The storage is kept.
    pub fn select(&self, columns: &[usize]) -> Result<Self> {
        if let Some(&c) = columns.iter().find(|&&c| c >= self.n_features) {
            return Err(MdpError::FeatureIndex {
                row: "the selection".into(),
                feature: c,
                n_features: self.n_features,
            });
        }
        match &self.storage {
            Storage::Dense(values) => {
                let values =
                    values.chunks_exact(self.n_features).flat_map(|row| columns.iter().map(move |&c| row[c])).collect();
                Self::build(self.kind, self.n_states, columns.len(), values)
            }
            Storage::Sparse { .. } => {
                // Old column -> the new positions that take it (a column may be listed twice).
                let mut targets: Vec<Vec<usize>> = vec![Vec::new(); self.n_features];
                for (new, &old) in columns.iter().enumerate() {
                    targets[old].push(new);
                }
                let rows = (0..self.n_rows()).map(|row| {
                    let row = self.row_at(row);
                    let targets = &targets;
                    row.iter().flat_map(move |(old, v)| targets[old].iter().map(move |&new| (new, v)))
                });
                Self::build_sparse(self.kind, self.n_states, columns.len(), rows)
            }
        }
    }

    /// The reward `R = w . phi`. `w` needs `k` finite entries.
    pub fn reward(&self, w: &[f64]) -> Result<Reward> {
        if w.len() != self.n_features {
            return Err(MdpError::Length { what: "reward weights", got: w.len(), expected: self.n_features });
        }
        if let Some(index) = w.iter().position(|x| !x.is_finite()) {
            return Err(MdpError::Weight { index, value: w[index] });
        }
        let values: Vec<f64> = (0..self.n_rows()).map(|row| self.row_at(row).dot(w)).collect();
        if values.iter().any(|r| !r.is_finite()) {
            // Finite weights whose products overflow (1e308 twice): named here, where the
            // cause is, not by the planner as an infinite reward.
            let index = w.iter().enumerate().fold(0, |m, (i, x)| if x.abs() > w[m].abs() { i } else { m });
            return Err(MdpError::WeightOverflow { index, value: w[index] });
        }
        Ok(match self.kind {
            FeatureKind::State => Reward::State(values),
            FeatureKind::StateAction { n_actions } => Reward::StateAction { n_actions, values },
        })
    }
}

/// One row `phi(s)` or `phi(s, a)` of a [`Features`], borrowed; the same whether the
/// map is stored densely or sparsely.
#[derive(Debug, Clone, Copy)]
pub struct FeatureRow<'a> {
    n_features: usize,
    repr: RowRepr<'a>,
}

#[derive(Debug, Clone, Copy)]
enum RowRepr<'a> {
    Dense(&'a [f64]),
    Sparse { indices: &'a [u32], values: &'a [f64] },
}

impl<'a> FeatureRow<'a> {
    /// Dimension `k`.
    pub fn n_features(&self) -> usize {
        self.n_features
    }

    /// The non-zero entries `(feature index, value)`, by increasing index.
    pub fn iter(&self) -> impl Iterator<Item = (usize, f64)> + use<'a> {
        let (dense, sparse) = match self.repr {
            RowRepr::Dense(values) => (Some(values), None),
            RowRepr::Sparse { indices, values } => (None, Some((indices, values))),
        };
        let dense = dense
            .into_iter()
            .flat_map(|values| values.iter().enumerate().filter(|(_, v)| **v != 0.0).map(|(i, &v)| (i, v)));
        let sparse =
            sparse.into_iter().flat_map(|(indices, values)| indices.iter().zip(values).map(|(&i, &v)| (i as usize, v)));
        dense.chain(sparse)
    }

    /// Entry `feature` (zero when not stored).
    pub fn get(&self, feature: usize) -> f64 {
        assert!(feature < self.n_features, "feature {feature} is out of range (k = {})", self.n_features);
        match self.repr {
            RowRepr::Dense(values) => values[feature],
            RowRepr::Sparse { indices, values } => {
                indices.binary_search(&(feature as u32)).map_or(0.0, |position| values[position])
            }
        }
    }

    /// The `k` entries, zeros included.
    pub fn to_dense(&self) -> Vec<f64> {
        match self.repr {
            RowRepr::Dense(values) => values.to_vec(),
            RowRepr::Sparse { .. } => {
                let mut out = vec![0.0; self.n_features];
                self.add_scaled_to(&mut out, 1.0);
                out
            }
        }
    }

    /// `w . phi`, summed by increasing feature index (so both storages give the same
    /// number). `w` needs `k` entries.
    #[inline]
    pub fn dot(&self, w: &[f64]) -> f64 {
        assert_eq!(w.len(), self.n_features, "weights and features differ in length");
        match self.repr {
            RowRepr::Dense(values) => values.iter().zip(w).fold(0.0, |acc, (f, w)| acc + f * w),
            RowRepr::Sparse { indices, values } => {
                indices.iter().zip(values).fold(0.0, |acc, (&i, f)| acc + f * w[i as usize])
            }
        }
    }

    /// `out += scale * phi`: `O(k)` when dense, `O(nnz)` when sparse. `out` needs `k`
    /// entries.
    #[inline]
    pub fn add_scaled_to(&self, out: &mut [f64], scale: f64) {
        assert_eq!(out.len(), self.n_features, "output and features differ in length");
        match self.repr {
            RowRepr::Dense(values) => out.iter_mut().zip(values).for_each(|(o, f)| *o += scale * f),
            RowRepr::Sparse { indices, values } => {
                indices.iter().zip(values).for_each(|(&i, f)| out[i as usize] += scale * f);
            }
        }
    }
}

/// A reward function on states or on state-action pairs.
#[derive(Debug, Clone, PartialEq)]
pub enum Reward {
    /// `R(s)`, one value per state.
    State(Vec<f64>),
    /// `R(s, a)`, row-major with the action varying fastest.
    StateAction {
        /// Number of actions.
        n_actions: usize,
        /// `n_states * n_actions` values.
        values: Vec<f64>,
    },
}

impl Reward {
    /// `R(state, action)`.
    ///
    /// # Panics
    /// If `state` is not below [`Reward::n_states`], or (state-action rewards) `action`
    /// is not below `n_actions`: the value would be another pair's.
    #[inline]
    pub fn get(&self, state: usize, action: usize) -> f64 {
        match self {
            Reward::State(r) => r[state],
            Reward::StateAction { n_actions, values } => {
                assert!(action < *n_actions, "reward: action {action} is out of range (there are {n_actions} actions)");
                values[state * n_actions + action]
            }
        }
    }

    /// Number of states covered.
    pub fn n_states(&self) -> usize {
        match self {
            Reward::State(r) => r.len(),
            Reward::StateAction { n_actions, values } => values.len() / n_actions.max(&1),
        }
    }

    /// Checks that the reward fits `mdp` (one value per state, or one per state and
    /// action of the MDP, row-major) and is finite.
    pub fn check(&self, mdp: &crate::TabularMdp) -> Result<()> {
        let n = mdp.n_states();
        let values = match self {
            Reward::State(values) => {
                if values.len() != n {
                    return Err(MdpError::Mismatch {
                        what: "reward states against mdp states",
                        got: values.len(),
                        expected: n,
                    });
                }
                values
            }
            Reward::StateAction { n_actions, values } => {
                if *n_actions != mdp.n_actions() {
                    return Err(MdpError::Mismatch {
                        what: "reward actions against mdp actions",
                        got: *n_actions,
                        expected: mdp.n_actions(),
                    });
                }
                if values.len() != n * n_actions {
                    return Err(MdpError::Mismatch {
                        what: "state-action reward values against states x actions",
                        got: values.len(),
                        expected: n * n_actions,
                    });
                }
                values
            }
        };
        check_finite("reward", values)
    }

    /// `max |R|`, the scale that relative tolerances refer to.
    pub fn max_abs(&self) -> f64 {
        let values = match self {
            Reward::State(r) => r,
            Reward::StateAction { values, .. } => values,
        };
        values.iter().fold(0.0, |m, v| m.max(v.abs()))
    }
}

/// An error naming the first entry of `values` that is NaN or infinite.
pub(crate) fn check_finite(what: &'static str, values: &[f64]) -> Result<()> {
    match values.iter().position(|v| !v.is_finite()) {
        Some(index) => Err(MdpError::NonFinite { what, index, value: values[index] }),
        None => Ok(()),
    }
}

/// `x . y`.
#[inline]
pub fn dot(x: &[f64], y: &[f64]) -> f64 {
    x.iter().zip(y).map(|(a, b)| a * b).sum()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rewards_are_linear_in_the_features() {
        let f = Features::from_rows(&[vec![1.0, 0.0], vec![0.0, 1.0], vec![0.5, 0.5]]).unwrap();
        let r = f.reward(&[0.5, -0.5]).unwrap();
        assert_eq!(r, Reward::State(vec![0.5, -0.5, 0.0]));
        let sa = Features::state_action(1, 2, 2, vec![1.0, 0.0, 0.0, 1.0]).unwrap();
        let r = sa.reward(&[2.0, 3.0]).unwrap();
        assert!((r.get(0, 1) - 3.0).abs() < 1e-15 && (r.get(0, 0) - 2.0).abs() < 1e-15);
        assert_eq!(f.select(&[1]).unwrap().to_dense(2, 0), [0.5]);
    }

    #[test]
    fn bad_features_are_named() {
        let err = Features::from_rows(&[vec![1.0, 0.0], vec![0.0]]).unwrap_err();
        assert_eq!(err.to_string(), "features of state 1 have 1 values, expected 2");
        let err = Features::from_rows(&[vec![1.0, 0.0], vec![0.0, 1.5]]).unwrap_err();
        assert_eq!(err.to_string(), "feature 1 of state 1 is 1.5, expected a value in [0, 1]");
        let err = Features::from_rows(&[vec![f64::NAN]]).unwrap_err();
        assert!(matches!(err, MdpError::FeatureValue { .. }));
        let f = Features::from_rows(&[vec![1.0]]).unwrap();
        assert!(matches!(f.reward(&[1.0, 2.0]), Err(MdpError::Length { .. })));
        assert!(matches!(f.reward(&[f64::INFINITY]), Err(MdpError::Weight { index: 0, .. })));
        // Finite weights, an infinite reward: named as an overflow of the weights.
        let two = Features::state(1, 2, vec![1.0, 1.0]).unwrap();
        let err = two.reward(&[1e308, 1e308]).unwrap_err();
        assert_eq!(err, MdpError::WeightOverflow { index: 0, value: 1e308 });
        assert!(err.to_string().contains("overflow"), "{err}");
        // Rows of another pair are not handed out.
        let sa = Features::state_action(2, 2, 1, vec![0.1, 0.2, 0.3, 0.4]).unwrap();
        assert_eq!(sa.row(1, 1).to_dense(), [0.4]);
        let message = |f: &dyn Fn()| {
            let e = std::panic::catch_unwind(std::panic::AssertUnwindSafe(f)).unwrap_err();
            e.downcast_ref::<String>().cloned().unwrap_or_default()
        };
        assert!(message(&|| _ = sa.row(0, 2)).contains("action 2 is out of range"));
        assert!(message(&|| _ = sa.row(2, 0)).contains("state 2 is out of range"));
        let r = Reward::StateAction { n_actions: 2, values: vec![1.0, 2.0, 3.0, 4.0] };
        assert!(message(&|| _ = r.get(0, 2)).contains("action 2 is out of range"));
        // A selection past k names the index.
        let err = sa.select(&[0, 1]).unwrap_err().to_string();
        assert!(err.contains("feature 1 of the selection is out of range (there are 1 features)"), "{err}");
    }

    /// A dense map and the same map stored sparsely (its non-zeros listed in reverse,
    /// with the explicit zeros of every other row).
    fn both(kind: FeatureKind, n_states: usize, k: usize, values: &[f64]) -> (Features, Features) {
        let rows: Vec<Vec<(usize, f64)>> = values
            .chunks_exact(k)
            .enumerate()
            .map(|(r, row)| row.iter().copied().enumerate().filter(|(_, v)| *v != 0.0 || r % 2 == 0).rev().collect())
            .collect();
        match kind {
            FeatureKind::State => (
                Features::state(n_states, k, values.to_vec()).unwrap(),
                Features::sparse_state(n_states, k, rows).unwrap(),
            ),
            FeatureKind::StateAction { n_actions } => (
                Features::state_action(n_states, n_actions, k, values.to_vec()).unwrap(),
                Features::sparse_state_action(n_states, n_actions, k, rows).unwrap(),
            ),
        }
    }

    /// Same rows, rewards and selections, bit for bit.
    #[track_caller]
    fn check_same(dense: &Features, sparse: &Features, w: &[f64], columns: &[usize]) {
        assert!(!dense.is_sparse() && sparse.is_sparse());
        assert_eq!(
            (dense.kind(), dense.n_states(), dense.n_features()),
            (sparse.kind(), sparse.n_states(), sparse.n_features())
        );
        let n_actions = dense.kind().rows_per_state();
        for s in 0..dense.n_states() {
            for a in 0..n_actions {
                let (d, p) = (dense.row(s, a), sparse.row(s, a));
                assert_eq!(d.to_dense(), p.to_dense(), "row ({s}, {a})");
                assert_eq!(d.iter().collect::<Vec<_>>(), p.iter().collect::<Vec<_>>(), "row ({s}, {a})");
                assert!(p.iter().all(|(_, v)| v > 0.0), "zeros are not stored");
                for j in 0..dense.n_features() {
                    assert_eq!(d.get(j).to_bits(), p.get(j).to_bits(), "entry ({s}, {a}, {j})");
                }
                let (mut x, mut y) = (vec![0.5; w.len()], vec![0.5; w.len()]);
                d.add_scaled_to(&mut x, 0.3);
                p.add_scaled_to(&mut y, 0.3);
                assert_eq!(x, y, "row ({s}, {a})");
            }
        }
        assert_eq!(dense.reward(w).unwrap(), sparse.reward(w).unwrap());
        // Equality is of the map, not of its storage.
        assert_eq!(dense, sparse);
        assert_eq!(*dense, dense.clone());
        let (ds, ps) = (dense.select(columns).unwrap(), sparse.select(columns).unwrap());
        assert_eq!(ds, ps);
        if dense.n_features() > 1 {
            assert_ne!(dense.select(&[0]).unwrap(), *sparse, "other sizes");
        }
        assert!(ps.is_sparse());
        let selected: Vec<f64> = columns.iter().map(|&c| w[c]).collect();
        assert_eq!(ds.reward(&selected).unwrap(), ps.reward(&selected).unwrap());
        for s in 0..dense.n_states() {
            for a in 0..n_actions {
                assert_eq!(ds.to_dense(s, a), ps.to_dense(s, a), "selected row ({s}, {a})");
            }
        }
    }

    #[test]
    fn sparse_and_dense_storage_agree() {
        let values = [0.0, 0.25, 0.0, 1.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.3, 0.7, 0.1, 0.9];
        let w = [0.1, -2.0, 1.0 / 3.0, 0.7];
        for columns in [&[3, 1][..], &[0, 1, 2, 3], &[2, 2, 0], &[]] {
            let columns = if columns.is_empty() { &[1][..] } else { columns };
            let (dense, sparse) = both(FeatureKind::State, 4, 4, &values);
            check_same(&dense, &sparse, &w, columns);
            assert_eq!((dense.n_stored(), sparse.n_stored()), (16, 7));
            let (dense, sparse) = both(FeatureKind::StateAction { n_actions: 2 }, 2, 4, &values);
            check_same(&dense, &sparse, &w, columns);
        }
        // A one-hot map of 1024 rows and 64 features: a random reward agrees bit for bit.
        let (n, k) = (1024, 64);
        let values: Vec<f64> = (0..n * k).map(|i| f64::from(u8::from(i % k == (i / k * 7) % k))).collect();
        let w: Vec<f64> = (0..k).map(|j| ((j * 37 % 11) as f64 - 5.0) / 3.0).collect();
        let (dense, sparse) = both(FeatureKind::State, n, k, &values);
        check_same(&dense, &sparse, &w, &[5, 3, 60]);
    }

    #[test]
    fn maps_with_one_value_changed_differ() {
        let (dense, sparse) = both(FeatureKind::State, 2, 2, &[0.0, 0.5, 1.0, 0.0]);
        let (other_dense, other_sparse) = both(FeatureKind::State, 2, 2, &[0.0, 0.5, 1.0, 0.25]);
        assert_ne!(dense, other_dense);
        assert_ne!(sparse, other_sparse);
        assert_ne!(dense, other_sparse);
        assert_ne!(
            Features::state(1, 4, vec![0.0; 4]).unwrap(),
            Features::state_action(1, 1, 4, vec![0.0; 4]).unwrap()
        );
    }

    #[test]
    fn bad_sparse_features_are_named() {
        let check = |rows: Vec<Vec<(usize, f64)>>, message: &str| {
            let err = Features::sparse_state(3, 2, rows).unwrap_err();
            assert_eq!(err.to_string(), message);
        };
        check(
            vec![vec![(0, 1.0)], vec![(2, 1.0)], vec![]],
            "feature 2 of state 1 is out of range (there are 2 features)",
        );
        check(vec![vec![(0, 1.0)], vec![], vec![(1, 0.5), (1, 0.5)]], "feature 1 of state 2 is given twice");
        check(vec![vec![(0, 1.0), (1, 0.0), (0, 0.0)]], "feature 0 of state 0 is given twice");
        check(vec![vec![], vec![(1, 1.5)], vec![]], "feature 1 of state 1 is 1.5, expected a value in [0, 1]");
        check(vec![vec![], vec![(1, -0.5)], vec![]], "feature 1 of state 1 is -0.5, expected a value in [0, 1]");
        check(vec![vec![]; 2], "feature map has 2 rows, expected 3");
        check(vec![vec![]; 4], "feature map has 4 rows, expected 3");
        assert!(matches!(Features::sparse_state(3, 2, [[(0, f64::NAN)]]), Err(MdpError::FeatureValue { .. })));
        let err = Features::sparse_state_action(1, 2, 2, [vec![], vec![(3, 1.0)]]).unwrap_err();
        assert_eq!(err.to_string(), "feature 3 of state 0, action 1 is out of range (there are 2 features)");
        assert!(matches!(Features::sparse_state(0, 2, Vec::<[(usize, f64); 0]>::new()), Err(MdpError::NoData(_))));
        assert!(matches!(Features::sparse_state(1, 0, [[]]), Err(MdpError::NoData(_))));
        let f = Features::sparse_state(2, 3, [vec![(2, 1.0)], vec![]]).unwrap();
        assert!(matches!(f.select(&[3]), Err(MdpError::FeatureIndex { feature: 3, n_features: 3, .. })));
        assert!(matches!(f.reward(&[1.0]), Err(MdpError::Length { .. })));
        assert!(matches!(f.reward(&[0.0, f64::NAN, 1.0]), Err(MdpError::Weight { index: 1, .. })));
        assert_eq!(f.reward(&[1.0, 1.0, -1.0]).unwrap(), Reward::State(vec![-1.0, 0.0]));
        // No actions: refused, dense or sparse (it was accepted, then `to_dense` panicked).
        assert!(matches!(Features::state_action(2, 0, 3, vec![]), Err(MdpError::NoData(_))));
        assert!(matches!(
            Features::sparse_state_action(2, 0, 3, Vec::<Vec<(usize, f64)>>::new()),
            Err(MdpError::NoData(_))
        ));
    }
}
