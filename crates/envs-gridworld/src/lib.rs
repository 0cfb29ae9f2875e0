//! The gridworld of Abbeel & Ng (2004), Sec. 5.1 and footnote 7.
//!
//! An `n x n` grid (128 in the paper) cut into non-overlapping `m x m` macrocells (16
//! in the paper, so 64 of them). Four actions try to move north, east, south or west.
//! With probability `slip` (0.3) the action fails and a move in a compass direction
//! drawn uniformly from all four happens instead; a move that would leave the grid
//! leaves the agent where it is. Feature `i` indicates macrocell `i` (one-hot), the
//! discount is 0.99 and the start state is uniform over all cells.
//!
//! The features are stored sparsely (one non-zero per state), so an instance takes
//! `O(S)` memory whatever the number of macrocells: a 1024 x 1024 grid with 4096
//! macrocells holds about 20 MB of features next to its transition table.
//!
//! # Reading of "results in a random move"
//! The random move is uniform over the four compass directions and may coincide with
//! the intended one, so the intended move happens with probability
//! `1 - slip + slip / 4 = 0.775` and each other direction with `slip / 4 = 0.075`.
//! There is no "stay" action; the agent stays only when pushed against a wall.
//!
//! # True weights (footnote 7)
//! Each macrocell has, independently, probability 0.9 of weight 0 and 0.1 of a weight
//! drawn from `U[0, 1]`; the vector is then scaled to `||w*||_1 = 1`, and a draw with
//! fewer than two non-zero weights is discarded and drawn again. Draws come from a
//! `StdRng` seeded with the caller's seed, so a seed fixes the instance.
//!
//! # Indexing
//! State `row * size + col`, row 0 at the north edge. Actions `0..4` are
//! [`NORTH`], [`EAST`], [`SOUTH`], [`WEST`]. Macrocell `(row / m) * ceil(n / m) + col / m`.
//!
//! # Example
//! ```
//! use envs_gridworld::{Gridworld, GridworldConfig};
//!
//! let world = Gridworld::new(&GridworldConfig { size: 32, ..GridworldConfig::default() }, 7)?;
//! assert_eq!(world.mdp().n_states(), 32 * 32);
//! assert_eq!(world.features().n_features(), 4); // 2 x 2 macrocells of 16 x 16
//! let l1: f64 = world.true_weights().iter().map(|w| w.abs()).sum();
//! assert!((l1 - 1.0).abs() < 1e-12);
//! # Ok::<(), envs_gridworld::GridworldError>(())
//! ```

use mdp_core::{Features, MdpError, TabularMdp, Transition};
use rand::{RngExt, SeedableRng, rngs::StdRng};

/// The `rand` whose [`rand::Rng`] [`sample_true_weights`] takes (0.10).
pub use rand;

/// Action moving to the row above.
pub const NORTH: usize = 0;
/// Action moving to the column on the right.
pub const EAST: usize = 1;
/// Action moving to the row below.
pub const SOUTH: usize = 2;
/// Action moving to the column on the left.
pub const WEST: usize = 3;

/// Errors of the gridworld builder.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum GridworldError {
    /// A parameter is out of its domain.
    #[error("{name} = {} is invalid: {why}", mdp_core::shown(*value))]
    Config {
        /// Parameter name.
        name: &'static str,
        /// The offending value.
        value: f64,
        /// What is expected.
        why: &'static str,
    },
    /// The MDP could not be built (a bug if the configuration validated).
    #[error(transparent)]
    Mdp(#[from] MdpError),
}

/// Every number of the gridworld, with the paper's values as defaults.
#[derive(Debug, Clone, PartialEq)]
pub struct GridworldConfig {
    /// Cells per side (128).
    pub size: usize,
    /// Cells per macrocell side (16). If it does not divide `size`, the last row and
    /// column of macrocells are narrower (`size mod macrocell` cells):
    /// [`GridworldConfig::macrocells_per_side`] is `ceil(size / macrocell)`.
    pub macrocell: usize,
    /// Probability that the action fails and a uniformly random compass move happens (0.3).
    pub slip: f64,
    /// Discount factor (0.99).
    pub gamma: f64,
    /// Probability that a macrocell gets a non-zero weight (0.1).
    pub nonzero_probability: f64,
}

impl Default for GridworldConfig {
    fn default() -> Self {
        Self { size: 128, macrocell: 16, slip: 0.3, gamma: 0.99, nonzero_probability: 0.1 }
    }
}

impl GridworldConfig {
    /// Checks every field.
    pub fn validate(&self) -> Result<(), GridworldError> {
        let bad = |name, value: f64, why| Err(GridworldError::Config { name, value, why });
        if self.size == 0 {
            return bad("size", 0.0, "expected at least 1 cell per side");
        }
        // Before anything squares the size (`n_macrocells` would wrap from 2^32).
        if (self.size as u64).saturating_mul(self.size as u64) > u64::from(u32::MAX) {
            return bad("size", self.size as f64, "expected at most 65535 cells per side");
        }
        if self.macrocell == 0 || self.macrocell > self.size {
            return bad("macrocell", self.macrocell as f64, "expected between 1 and the grid size");
        }
        if self.n_macrocells() < 2 {
            return bad(
                "macrocell",
                self.macrocell as f64,
                "expected at least 2 macrocells (footnote 7 keeps instances with two non-zero weights)",
            );
        }
        if !(0.0..=1.0).contains(&self.slip) {
            return bad("slip", self.slip, "expected a probability in [0, 1]");
        }
        if !(0.0..1.0).contains(&self.gamma) {
            return bad("gamma", self.gamma, "expected a discount in [0, 1)");
        }
        check_nonzero_probability(self.n_macrocells(), self.nonzero_probability)
    }

    /// Macrocells per side, `ceil(size / macrocell)`.
    pub fn macrocells_per_side(&self) -> usize {
        self.size.div_ceil(self.macrocell)
    }

    /// Number of macrocells, hence of features.
    pub fn n_macrocells(&self) -> usize {
        self.macrocells_per_side().pow(2)
    }
}

/// One gridworld instance: the MDP\R, the macrocell features and the true weights.
#[derive(Debug, Clone)]
pub struct Gridworld {
    config: GridworldConfig,
    mdp: TabularMdp,
    features: Features,
    true_weights: Vec<f64>,
}

impl Gridworld {
    /// Builds the instance of `config` whose true weights are drawn from `seed`.
    pub fn new(config: &GridworldConfig, seed: u64) -> Result<Self, GridworldError> {
        config.validate()?;
        let mut rng = StdRng::seed_from_u64(seed);
        let true_weights = sample_true_weights(config.n_macrocells(), config.nonzero_probability, &mut rng)?;
        Self::with_weights(config, true_weights)
    }

    /// Builds the instance of `config` with given true weights (one finite weight per
    /// macrocell, taken as given: not normalised, of any sign).
    pub fn with_weights(config: &GridworldConfig, true_weights: Vec<f64>) -> Result<Self, GridworldError> {
        config.validate()?;
        if true_weights.len() != config.n_macrocells() {
            return Err(MdpError::Length {
                what: "true weights",
                got: true_weights.len(),
                expected: config.n_macrocells(),
            }
            .into());
        }
        if let Some(index) = true_weights.iter().position(|w| !w.is_finite()) {
            return Err(MdpError::Weight { index, value: true_weights[index] }.into());
        }
        let mdp = build_mdp(config)?;
        let features = build_features(config)?;
        Ok(Self { config: config.clone(), mdp, features, true_weights })
    }

    /// The configuration.
    pub fn config(&self) -> &GridworldConfig {
        &self.config
    }

    /// The MDP\R.
    pub fn mdp(&self) -> &TabularMdp {
        &self.mdp
    }

    /// One-hot macrocell features, stored sparsely.
    pub fn features(&self) -> &Features {
        &self.features
    }

    /// The true weights `w*`: drawn as in footnote 7 by [`Gridworld::new`] (non-negative,
    /// `||w*||_1 = 1`), or as given to [`Gridworld::with_weights`].
    pub fn true_weights(&self) -> &[f64] {
        &self.true_weights
    }

    /// The macrocell of every state: the regions of the parameterized baselines (Sec. 5.1).
    pub fn regions(&self) -> Vec<usize> {
        (0..self.mdp.n_states()).map(|s| macrocell_of(&self.config, s)).collect()
    }

    /// Indices of the macrocells with non-zero true weight (footnote 8).
    pub fn nonzero_features(&self) -> Vec<usize> {
        self.true_weights.iter().enumerate().filter(|(_, w)| **w != 0.0).map(|(i, _)| i).collect()
    }
}

/// Draws true weights as in footnote 7 (see the crate documentation): each of the `n`
/// weights is non-zero with probability `nonzero_probability`, and a draw with fewer
/// than two non-zero weights is drawn again.
///
/// An error if `n < 2`, if `nonzero_probability` is not in `(0, 1]`, or if fewer than
/// one draw in a million would be kept (the redraws would not end in practice).
pub fn sample_true_weights<R: rand::Rng + ?Sized>(
    n: usize,
    nonzero_probability: f64,
    rng: &mut R,
) -> Result<Vec<f64>, GridworldError> {
    if n < 2 {
        return Err(GridworldError::Config {
            name: "macrocells",
            value: n as f64,
            why: "footnote 7 needs at least two macrocells",
        });
    }
    check_nonzero_probability(n, nonzero_probability)?;
    loop {
        let mut w: Vec<f64> =
            (0..n).map(|_| if rng.random_bool(nonzero_probability) { rng.random::<f64>() } else { 0.0 }).collect();
        if w.iter().filter(|&&x| x > 0.0).count() < 2 {
            continue;
        }
        let l1: f64 = w.iter().sum();
        w.iter_mut().for_each(|x| *x /= l1);
        return Ok(w);
    }
}

/// `nonzero_probability` is in `(0, 1]` and keeps at least [`MIN_ACCEPTANCE`] of the
/// draws of `n` weights (the check of [`GridworldConfig::validate`] and
/// [`sample_true_weights`]).
fn check_nonzero_probability(n: usize, p: f64) -> Result<(), GridworldError> {
    let bad = |why| Err(GridworldError::Config { name: "nonzero_probability", value: p, why });
    if !(p > 0.0 && p <= 1.0) {
        return bad("expected a probability in (0, 1]");
    }
    if acceptance(n, p) < MIN_ACCEPTANCE {
        return bad("too small: fewer than one draw in a million would have two non-zero weights");
    }
    Ok(())
}

/// Smallest probability that a draw of [`sample_true_weights`] is kept.
const MIN_ACCEPTANCE: f64 = 1e-6;

/// The probability that at least two of `n` weights are non-zero, each with
/// probability `p` (a draw's probability of being kept, up to the measure-zero event
/// of a non-zero weight drawn as exactly 0).
fn acceptance(n: usize, p: f64) -> f64 {
    let q = 1.0 - p;
    let (none, one) = (q.powf(n as f64), n as f64 * p * q.powf(n as f64 - 1.0));
    // For tiny p, 1 - none - one cancels; the leading term C(n, 2) p^2 is then exact enough.
    let pairs = n as f64 * (n as f64 - 1.0) / 2.0 * p * p;
    if pairs < 1e-3 { pairs } else { 1.0 - none - one }
}

fn macrocell_of(config: &GridworldConfig, state: usize) -> usize {
    let (row, col) = (state / config.size, state % config.size);
    (row / config.macrocell) * config.macrocells_per_side() + col / config.macrocell
}

/// The cell reached by moving in `direction` from `(row, col)`, or the same cell at a wall.
fn step(size: usize, row: usize, col: usize, direction: usize) -> usize {
    let (r, c) = match direction {
        NORTH if row > 0 => (row - 1, col),
        SOUTH if row + 1 < size => (row + 1, col),
        WEST if col > 0 => (row, col - 1),
        EAST if col + 1 < size => (row, col + 1),
        _ => (row, col),
    };
    r * size + c
}

fn build_mdp(config: &GridworldConfig) -> Result<TabularMdp, MdpError> {
    let n = config.size;
    let n_states = n * n;
    let slip_each = config.slip / 4.0;
    let transitions = (0..n_states).flat_map(move |s| {
        let (row, col) = (s / n, s % n);
        (0..4).flat_map(move |action| {
            (0..4).map(move |direction| Transition {
                state: s,
                action,
                next_state: step(n, row, col, direction),
                probability: if direction == action { 1.0 - config.slip + slip_each } else { slip_each },
            })
        })
    });
    TabularMdp::new(n_states, 4, config.gamma, vec![1.0 / n_states as f64; n_states], transitions)
}

/// One-hot macrocell indicators, stored sparsely: `O(S)` memory whatever the number of
/// macrocells.
fn build_features(config: &GridworldConfig) -> Result<Features, MdpError> {
    let n_states = config.size * config.size;
    Features::sparse_state(n_states, config.n_macrocells(), (0..n_states).map(|s| [(macrocell_of(config, s), 1.0)]))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[track_caller]
    fn check_instance(config: &GridworldConfig, seed: u64) {
        let world = Gridworld::new(config, seed).unwrap();
        let mdp = world.mdp();
        let n = config.size;
        assert_eq!(mdp.n_states(), n * n);
        assert_eq!(mdp.n_actions(), 4);
        assert!(world.features().is_sparse());
        assert_eq!(world.features().n_stored(), mdp.n_states());
        let regions = world.regions();
        for (s, &region) in regions.iter().enumerate() {
            assert_eq!(world.features().row(s, 0).iter().collect::<Vec<_>>(), [(region, 1.0)]);
            for a in 0..4 {
                let sum: f64 = mdp.block(s).row(a).iter().sum();
                assert!((sum - 1.0).abs() < 1e-12, "row ({s}, {a}) sums to {sum}");
            }
            let phi = world.features().to_dense(s, 0);
            assert_eq!(phi.iter().filter(|&&x| x > 0.5).count(), 1);
            assert!(phi.iter().all(|&x| x.abs() < 1e-15 || (x - 1.0).abs() < 1e-15));
        }
        let w = world.true_weights();
        assert!(w.iter().all(|&x| (0.0..=1.0).contains(&x)));
        assert!(w.iter().filter(|&&x| x > 0.0).count() >= 2);
        assert!((w.iter().sum::<f64>() - 1.0).abs() < 1e-12);
    }

    #[test]
    fn instances_satisfy_the_paper_invariants() {
        for seed in 0..20 {
            check_instance(&GridworldConfig { size: 32, macrocell: 8, ..GridworldConfig::default() }, seed);
        }
        check_instance(&GridworldConfig { size: 10, macrocell: 4, slip: 0.0, ..GridworldConfig::default() }, 1);
    }

    #[test]
    fn moves_follow_the_documented_reading() {
        let world = Gridworld::with_weights(
            &GridworldConfig { size: 4, macrocell: 2, ..GridworldConfig::default() },
            vec![0.25; 4],
        )
        .unwrap();
        let mdp = world.mdp();
        // Interior cell (1, 1) = state 5: intended move 0.775, each other 0.075.
        assert!((mdp.probability(5, NORTH, 1) - 0.775).abs() < 1e-12);
        assert!((mdp.probability(5, NORTH, 6) - 0.075).abs() < 1e-12);
        assert!((mdp.probability(5, NORTH, 9) - 0.075).abs() < 1e-12);
        assert!(mdp.probability(5, NORTH, 5).abs() < 1e-15);
        // Corner (0, 0): north and west bump into walls and stay.
        assert!((mdp.probability(0, NORTH, 0) - (0.775 + 0.075)).abs() < 1e-12);
        assert!((mdp.probability(0, EAST, 0) - 0.15).abs() < 1e-12);
        assert_eq!(world.regions(), vec![0, 0, 1, 1, 0, 0, 1, 1, 2, 2, 3, 3, 2, 2, 3, 3]);
    }

    /// The macrocells of a grid the macrocell side does not divide, against a map typed
    /// here: `size` 10 with `macrocell` 4 has `ceil(10 / 4) = 3` macrocells per side,
    /// numbered row-major from the north-west (the crate docs' `(row / m) * ceil(n / m)
    /// + col / m`), the last row and column of them 2 cells wide (the docs of
    /// [`GridworldConfig::macrocell`]). Both [`Gridworld::regions`] and the feature rows
    /// are checked against the map, not against each other (they share `macrocell_of`);
    /// an even split (size 4, macrocell 2) cannot tell `ceil(n / m)` from `n / m`.
    #[test]
    fn macrocells_of_an_uneven_split_are_numbered_row_major() {
        let config = GridworldConfig { size: 10, macrocell: 4, ..GridworldConfig::default() };
        let world = Gridworld::with_weights(&config, vec![1.0 / 9.0; 9]).unwrap();
        #[rustfmt::skip]
        let map: [[usize; 10]; 10] = [
            [0, 0, 0, 0, 1, 1, 1, 1, 2, 2],
            [0, 0, 0, 0, 1, 1, 1, 1, 2, 2],
            [0, 0, 0, 0, 1, 1, 1, 1, 2, 2],
            [0, 0, 0, 0, 1, 1, 1, 1, 2, 2],
            [3, 3, 3, 3, 4, 4, 4, 4, 5, 5],
            [3, 3, 3, 3, 4, 4, 4, 4, 5, 5],
            [3, 3, 3, 3, 4, 4, 4, 4, 5, 5],
            [3, 3, 3, 3, 4, 4, 4, 4, 5, 5],
            [6, 6, 6, 6, 7, 7, 7, 7, 8, 8],
            [6, 6, 6, 6, 7, 7, 7, 7, 8, 8],
        ];
        assert_eq!(world.features().n_features(), 9);
        let regions = world.regions();
        for (row, cells) in map.iter().enumerate() {
            for (col, &expected) in cells.iter().enumerate() {
                let s = row * 10 + col;
                assert_eq!(regions[s], expected, "region of (row {row}, col {col})");
                let phi: Vec<(usize, f64)> = world.features().row(s, 0).iter().collect();
                assert_eq!(phi, [(expected, 1.0)], "feature of (row {row}, col {col})");
            }
        }
        // Cells chosen by hand: inside the narrow column, the narrow row, and the corner.
        for ((row, col), expected) in [((0, 0), 0), ((3, 4), 1), ((4, 8), 5), ((8, 0), 6), ((9, 9), 8), ((7, 9), 5)] {
            assert_eq!(regions[row * 10 + col], expected, "(row {row}, col {col})");
        }
        // Each feature is hit by exactly its block: 4 x 4, 4 x 2 (east column), 2 x 4
        // (south row), 2 x 2 (south-east corner).
        let mut hits = [0usize; 9];
        for s in 0..100 {
            for (i, _) in world.features().row(s, 0).iter() {
                hits[i] += 1;
            }
        }
        assert_eq!(hits, [16, 16, 8, 16, 16, 8, 8, 8, 4]);
    }

    #[test]
    fn weights_follow_footnote_7_over_many_seeds() {
        // Over many draws, the share of non-zero weights conditioned on >= 2 non-zeros
        // is above 0.1; the mean non-zero raw weight is 1/2 before normalisation, so
        // check the observable invariants and determinism.
        let mut rng = StdRng::seed_from_u64(3);
        let draws: Vec<Vec<f64>> = (0..2000).map(|_| sample_true_weights(64, 0.1, &mut rng).unwrap()).collect();
        assert!(draws.iter().all(|w| w.iter().filter(|&&x| x > 0.0).count() >= 2));
        assert!(draws.iter().all(|w| (w.iter().sum::<f64>() - 1.0).abs() < 1e-12));
        let nonzero: usize = draws.iter().map(|w| w.iter().filter(|&&x| x > 0.0).count()).sum();
        let mean = nonzero as f64 / draws.len() as f64;
        // E[#nonzero | #nonzero >= 2] for Binomial(64, 0.1) is about 6.5.
        assert!((6.0..7.0).contains(&mean), "mean non-zero count {mean}");
        let a = Gridworld::new(&GridworldConfig { size: 16, macrocell: 4, ..GridworldConfig::default() }, 11).unwrap();
        let b = Gridworld::new(&GridworldConfig { size: 16, macrocell: 4, ..GridworldConfig::default() }, 11).unwrap();
        assert_eq!(a.true_weights(), b.true_weights());
    }

    #[test]
    fn bad_configs_are_named() {
        let err = Gridworld::new(&GridworldConfig { slip: 1.5, ..GridworldConfig::default() }, 0).unwrap_err();
        assert_eq!(err.to_string(), "slip = 1.5 is invalid: expected a probability in [0, 1]");
        assert!(Gridworld::new(&GridworldConfig { size: 4, macrocell: 4, ..GridworldConfig::default() }, 0).is_err());
        assert!(Gridworld::new(&GridworldConfig { gamma: 1.0, ..GridworldConfig::default() }, 0).is_err());
        // A size whose square overflows is named as the size, not as too few
        // macrocells (from a wrapped count), and without an overflow.
        for size in [65_536, 1 << 32, usize::MAX] {
            let err = GridworldConfig { size, macrocell: 1, ..GridworldConfig::default() }.validate().unwrap_err();
            assert!(matches!(err, GridworldError::Config { name: "size", .. }), "{size}: {err}");
        }
    }

    /// Found by a review: a tiny `nonzero_probability` passed `validate` and made
    /// `Gridworld::new` redraw forever; `sample_true_weights` hung at 0, panicked at NaN
    /// and at one macrocell; `with_weights` took NaN weights.
    #[test]
    fn weights_that_cannot_be_drawn_or_used_are_errors() {
        let tiny = GridworldConfig { size: 8, macrocell: 4, nonzero_probability: 1e-12, ..GridworldConfig::default() };
        assert!(matches!(tiny.validate(), Err(GridworldError::Config { name: "nonzero_probability", .. })));
        assert!(Gridworld::new(&tiny, 0).is_err());
        let mut rng = StdRng::seed_from_u64(0);
        for (n, p) in [(4, 0.0), (4, f64::NAN), (4, -0.5), (4, 1.5), (1, 0.5), (0, 0.5), (64, 1e-9)] {
            assert!(sample_true_weights(n, p, &mut rng).is_err(), "n {n}, p {p}");
        }
        // The smallest probabilities still accepted are drawn (4 macrocells: about
        // 6 p^2 of the draws are kept).
        let w = sample_true_weights(4, 1e-3, &mut rng).unwrap();
        assert!(w.iter().filter(|&&x| x > 0.0).count() >= 2 && (w.iter().sum::<f64>() - 1.0).abs() < 1e-12);
        let config = GridworldConfig { size: 8, macrocell: 4, ..GridworldConfig::default() };
        assert!(Gridworld::with_weights(&config, vec![f64::NAN; 4]).is_err());
        assert!(Gridworld::with_weights(&config, vec![1.0; 3]).is_err());
        let given = Gridworld::with_weights(&config, vec![5.0, -3.0, 0.0, 0.0]).unwrap();
        assert_eq!(given.true_weights(), [5.0, -3.0, 0.0, 0.0]);
    }
}
