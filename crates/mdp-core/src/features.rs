//! Feature maps `phi` and linear rewards `R = w . phi` (Sec. 2, footnote 3).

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

/// A dense feature map with values in `[0, 1]^k`, checked when built.
///
/// Both variants answer [`Features::phi`] for a `(state, action)` pair, so code that
/// consumes features need not care which one it has.
#[derive(Debug, Clone)]
pub struct Features {
    kind: FeatureKind,
    n_states: usize,
    n_features: usize,
    /// Row-major: one row of `n_features` values per state, or per `(state, action)`
    /// with the action varying fastest.
    values: Vec<f64>,
}

impl Features {
    /// State features from a row-major `n_states x n_features` array.
    pub fn state(n_states: usize, n_features: usize, values: Vec<f64>) -> Result<Self> {
        Self::build(FeatureKind::State, n_states, n_features, values)
    }

    /// State features from one row per state.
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
    /// array, row `state * n_actions + action`.
    pub fn state_action(n_states: usize, n_actions: usize, n_features: usize, values: Vec<f64>) -> Result<Self> {
        Self::build(FeatureKind::StateAction { n_actions }, n_states, n_features, values)
    }

    fn build(kind: FeatureKind, n_states: usize, n_features: usize, values: Vec<f64>) -> Result<Self> {
        if n_states == 0 {
            return Err(MdpError::NoData("feature map"));
        }
        if n_features == 0 {
            return Err(MdpError::NoData("feature vector"));
        }
        let per_state = match kind {
            FeatureKind::State => 1,
            FeatureKind::StateAction { n_actions } => n_actions,
        };
        let expected = n_states * per_state * n_features;
        if values.len() != expected {
            return Err(MdpError::Length { what: "feature array", got: values.len(), expected });
        }
        if let Some(i) = values.iter().position(|v| !(0.0..=1.0).contains(v)) {
            let row = i / n_features;
            let row = match kind {
                FeatureKind::State => format!("state {row}"),
                FeatureKind::StateAction { n_actions } => {
                    format!("state {}, action {}", row / n_actions, row % n_actions)
                }
            };
            return Err(MdpError::FeatureValue { row, feature: i % n_features, value: values[i] });
        }
        Ok(Self { kind, n_states, n_features, values })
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

    /// `phi(state, action)`; the action is ignored for state features.
    #[inline]
    pub fn phi(&self, state: usize, action: usize) -> &[f64] {
        let row = match self.kind {
            FeatureKind::State => state,
            FeatureKind::StateAction { n_actions } => state * n_actions + action,
        };
        &self.values[row * self.n_features..(row + 1) * self.n_features]
    }

    /// The features restricted to the listed columns, in that order (footnote 8 runs
    /// the algorithm on the non-zero-reward macrocells only).
    pub fn select(&self, columns: &[usize]) -> Result<Self> {
        if let Some(&c) = columns.iter().find(|&&c| c >= self.n_features) {
            return Err(MdpError::Mismatch { what: "selected feature index", got: c, expected: self.n_features });
        }
        let values =
            self.values.chunks_exact(self.n_features).flat_map(|row| columns.iter().map(move |&c| row[c])).collect();
        Self::build(self.kind, self.n_states, columns.len(), values)
    }

    /// The reward `R = w . phi`. `w` needs `k` finite entries.
    pub fn reward(&self, w: &[f64]) -> Result<Reward> {
        if w.len() != self.n_features {
            return Err(MdpError::Length { what: "reward weights", got: w.len(), expected: self.n_features });
        }
        if let Some(index) = w.iter().position(|x| !x.is_finite()) {
            return Err(MdpError::Weight { index, value: w[index] });
        }
        let values = self.values.chunks_exact(self.n_features).map(|row| dot(row, w)).collect();
        Ok(match self.kind {
            FeatureKind::State => Reward::State(values),
            FeatureKind::StateAction { n_actions } => Reward::StateAction { n_actions, values },
        })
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
    #[inline]
    pub fn get(&self, state: usize, action: usize) -> f64 {
        match self {
            Reward::State(r) => r[state],
            Reward::StateAction { n_actions, values } => values[state * n_actions + action],
        }
    }

    /// Number of states covered.
    pub fn n_states(&self) -> usize {
        match self {
            Reward::State(r) => r.len(),
            Reward::StateAction { n_actions, values } => values.len() / n_actions.max(&1),
        }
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
        assert_eq!(f.select(&[1]).unwrap().phi(2, 0), &[0.5]);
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
    }
}
