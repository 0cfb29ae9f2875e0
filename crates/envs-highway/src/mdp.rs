//! The discretised problem of Sec. 5.2: the simulator as a tabular MDP with exact
//! transition probabilities, so that any planner and the IRL loop apply unchanged.

use mdp_core::{Features, TabularMdp, Transition};

use crate::{Highway, HighwayConfig, HighwayError, Lane, Result, stationary_lane};

/// A simulator state in the MDP's terms.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct DiscreteState {
    /// Ticks since new cars last could appear, `0..ticks_per_car_length`.
    pub phase: usize,
    /// Our sideways position, `0..n_lateral`.
    pub lateral: usize,
    /// Per road lane (left, middle, right): the car's distance cell
    /// `0..n_distances` (cell `c` is `c - view_ahead` car lengths, 0 where cars appear),
    /// or `None`.
    pub cells: [Option<usize>; 3],
}

/// The numbering of the discrete states:
/// `((phase * n_lateral + lateral) * L + lane_left) * L^2 + lane_middle * L + lane_right`,
/// with `L = n_distances + 1` codes per lane (0 no car, `c + 1` a car in cell `c`).
/// With the defaults `5 * 13 * 11^3 = 86,515` states.
#[derive(Debug, Clone)]
pub struct StateSpace {
    config: HighwayConfig,
}

impl StateSpace {
    /// The state space of a (valid) configuration.
    pub fn new(config: &HighwayConfig) -> Result<Self> {
        config.validate()?;
        Ok(Self { config: config.clone() })
    }

    /// The configuration.
    pub fn config(&self) -> &HighwayConfig {
        &self.config
    }

    fn codes(&self) -> usize {
        self.config.n_distances() + 1
    }

    /// Number of states.
    pub fn n_states(&self) -> usize {
        self.config.ticks_per_car_length() * self.config.n_lateral() * self.codes().pow(3)
    }

    /// Whether `s` is a state of this space: `phase < ticks_per_car_length`, `lateral <
    /// n_lateral` and every cell below `n_distances` (its fields are public, so any
    /// value can be written).
    pub fn contains(&self, s: &DiscreteState) -> bool {
        s.phase < self.config.ticks_per_car_length()
            && s.lateral < self.config.n_lateral()
            && s.cells.iter().flatten().all(|&c| c < self.config.n_distances())
    }

    /// Panics with the state if it is not one of this space.
    #[track_caller]
    fn check(&self, s: &DiscreteState) {
        assert!(self.contains(s), "{s:?} is not a state of this highway's state space");
    }

    /// The index of a discrete state.
    ///
    /// # Panics
    /// If `s` is not a state of this space ([`StateSpace::contains`]), as for the
    /// other methods that take a [`DiscreteState`].
    pub fn index(&self, s: &DiscreteState) -> usize {
        self.check(s);
        let l = self.codes();
        let mut i = s.phase * self.config.n_lateral() + s.lateral;
        for cell in s.cells {
            i = i * l + cell.map_or(0, |c| c + 1);
        }
        i
    }

    /// The discrete state of an index.
    ///
    /// # Panics
    /// If `index >= n_states()`.
    pub fn state(&self, mut index: usize) -> DiscreteState {
        assert!(index < self.n_states(), "state index {index} is out of range (there are {})", self.n_states());
        let l = self.codes();
        let mut cells = [None; 3];
        for slot in (0..3).rev() {
            let code = index % l;
            cells[slot] = code.checked_sub(1);
            index /= l;
        }
        let n = self.config.n_lateral();
        DiscreteState { phase: index / n, lateral: index % n, cells }
    }

    /// The discrete state of the simulator. Errors if the simulator has another
    /// configuration or is not in a state of this space (a bug).
    pub fn encode(&self, sim: &Highway) -> Result<usize> {
        if sim.config() != &self.config {
            return Err(HighwayError::Encode("the simulator has another configuration".into()));
        }
        let k = self.config.ticks_per_car_length() as i64;
        let phase = sim.phase();
        let mut cells = [None; 3];
        for car in sim.cars() {
            let slot =
                car.lane.road_index().ok_or_else(|| HighwayError::Encode(format!("car off the road {car:?}")))?;
            let from_spawn = car.offset - self.config.spawn_offset() - phase as i64;
            if from_spawn.rem_euclid(k) != 0 || !(0..self.config.n_distances() as i64 * k).contains(&from_spawn) {
                return Err(HighwayError::Encode(format!("car {car:?} at phase {phase} is between cells")));
            }
            if cells[slot].replace((from_spawn / k) as usize).is_some() {
                return Err(HighwayError::Encode(format!("two cars in lane {:?}", car.lane)));
            }
        }
        let state = DiscreteState { phase, lateral: sim.lateral(), cells };
        if !self.contains(&state) {
            return Err(HighwayError::Encode(format!("{state:?} is outside the state space")));
        }
        Ok(self.index(&state))
    }

    /// The lane we are in, in state `s`.
    pub fn lane(&self, s: &DiscreteState) -> Lane {
        self.check(s);
        self.config.lane_at(s.lateral)
    }

    /// The features of state `s` (those the simulator reports there).
    pub fn features(&self, s: &DiscreteState) -> Vec<f64> {
        let mut phi = vec![0.0; self.config.n_features()];
        let lane = self.lane(s);
        phi[lane.index()] = 1.0;
        if let Some(cell) = lane.road_index().and_then(|slot| s.cells[slot]) {
            phi[5 + cell] = 1.0;
        }
        phi
    }

    /// `P(s' | s, a)` as a list of `(s', probability)` with positive probabilities.
    pub fn successors(&self, s: &DiscreteState, action: Lane) -> Vec<(usize, f64)> {
        self.check(s);
        let target = self.config.lane_centre(action);
        let lateral = match target.cmp(&s.lateral) {
            std::cmp::Ordering::Greater => s.lateral + 1,
            std::cmp::Ordering::Less => s.lateral - 1,
            std::cmp::Ordering::Equal => s.lateral,
        };
        let k = self.config.ticks_per_car_length();
        if s.phase + 1 < k {
            let next = DiscreteState { phase: s.phase + 1, lateral, ..*s };
            return vec![(self.index(&next), 1.0)];
        }
        // A whole car length: every car moves back a cell, the last one leaves, and
        // each empty lane draws a new car in cell 0.
        let q = self.config.spawn_probability;
        let mut outcomes: Vec<([Option<usize>; 3], f64)> = vec![([None; 3], 1.0)];
        for slot in 0..3 {
            let moved = s.cells[slot].map(|c| c + 1).filter(|&c| c < self.config.n_distances());
            let choices: Vec<(Option<usize>, f64)> = match moved {
                Some(c) => vec![(Some(c), 1.0)],
                None => vec![(Some(0), q), (None, 1.0 - q)],
            };
            outcomes = outcomes
                .into_iter()
                .flat_map(|(cells, p)| {
                    choices.iter().map(move |&(c, pc)| {
                        let mut cells = cells;
                        cells[slot] = c;
                        (cells, p * pc)
                    })
                })
                .filter(|(_, p)| *p > 0.0)
                .collect();
        }
        outcomes.into_iter().map(|(cells, p)| (self.index(&DiscreteState { phase: 0, lateral, cells }), p)).collect()
    }

    /// The start distribution: phase 0, our car at the centre of `start_lane`, each
    /// lane independently drawn from [`stationary_lane`] (what [`Highway::new`] draws).
    pub fn initial(&self) -> Vec<f64> {
        let (a, b) = stationary_lane(&self.config);
        let n = self.config.n_distances();
        let mut d = vec![0.0; self.n_states()];
        let lateral = self.config.lane_centre(self.config.start_lane);
        let p = |c: Option<usize>| if c.is_some() { a } else { b };
        let options: Vec<Option<usize>> = std::iter::once(None).chain((0..n).map(Some)).collect();
        for &l in &options {
            for &m in &options {
                for &r in &options {
                    let s = DiscreteState { phase: 0, lateral, cells: [l, m, r] };
                    d[self.index(&s)] = p(l) * p(m) * p(r);
                }
            }
        }
        d
    }
}

/// The simulator as an MDP\R: states [`StateSpace`], actions [`Lane::ALL`] (steer to
/// lane `a`), the features of footnote 10 and the start distribution of
/// [`Highway::new`]. Transitions are exact: the simulator's dynamics are
/// deterministic except for the appearance of new cars, whose probabilities are
/// [`HighwayConfig::spawn_probability`] per empty lane.
#[derive(Debug, Clone)]
pub struct HighwayMdp {
    space: StateSpace,
    mdp: TabularMdp,
    features: Features,
}

impl HighwayMdp {
    /// Builds the MDP of `config` (about 0.1 s for the defaults).
    pub fn new(config: &HighwayConfig) -> Result<Self> {
        let space = StateSpace::new(config)?;
        let n = space.n_states();
        let mut transitions = Vec::with_capacity(n * 5 * 2);
        let mut phi = Vec::with_capacity(n * config.n_features());
        for state in 0..n {
            let s = space.state(state);
            phi.extend(space.features(&s));
            for action in Lane::ALL {
                for (next_state, probability) in space.successors(&s, action) {
                    transitions.push(Transition { state, action: action.index(), next_state, probability });
                }
            }
        }
        let mdp = TabularMdp::new(n, Lane::ALL.len(), config.gamma, space.initial(), transitions)?;
        let features = Features::state(n, config.n_features(), phi)?;
        Ok(Self { space, mdp, features })
    }

    /// The state numbering, encoding and features.
    pub fn space(&self) -> &StateSpace {
        &self.space
    }

    /// The configuration.
    pub fn config(&self) -> &HighwayConfig {
        self.space.config()
    }

    /// The MDP\R.
    pub fn mdp(&self) -> &TabularMdp {
        &self.mdp
    }

    /// The features, `phi(s)` in `{0, 1}^k` with `k = HighwayConfig::n_features` (15 by
    /// default).
    pub fn features(&self) -> &Features {
        &self.features
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn small() -> HighwayConfig {
        HighwayConfig { view_ahead: 3, view_behind: 1, ..HighwayConfig::default() }
    }

    #[test]
    fn indices_round_trip() {
        let space = StateSpace::new(&HighwayConfig::default()).unwrap();
        assert_eq!(space.n_states(), 86_515);
        for i in (0..space.n_states()).step_by(97) {
            assert_eq!(space.index(&space.state(i)), i);
        }
        let s = DiscreteState { phase: 4, lateral: 12, cells: [Some(9), None, Some(0)] };
        assert_eq!(space.state(space.index(&s)), s);
        // States outside the space (their fields are public) are named, not numbered.
        assert!(space.contains(&s));
        for bad in [
            DiscreteState { lateral: 13, ..s },
            DiscreteState { phase: 5, ..s },
            DiscreteState { cells: [None, Some(10), None], ..s },
        ] {
            assert!(!space.contains(&bad), "{bad:?}");
            let panic = std::panic::catch_unwind(|| space.index(&bad)).unwrap_err();
            assert!(panic.downcast_ref::<String>().unwrap().contains("is not a state of this highway"));
            assert!(std::panic::catch_unwind(|| space.features(&bad)).is_err());
            assert!(std::panic::catch_unwind(|| space.successors(&bad, Lane::Middle)).is_err());
        }
        assert!(std::panic::catch_unwind(|| space.state(space.n_states())).is_err());
    }

    #[test]
    fn the_mdp_is_valid_and_its_features_match_the_simulator() {
        let world = HighwayMdp::new(&small()).unwrap();
        assert_eq!(world.mdp().n_states(), 5 * 13 * 6 * 6 * 6);
        let mut sim = Highway::new(&small(), 11).unwrap();
        for t in 0..300 {
            let s = world.space().encode(&sim).unwrap();
            assert_eq!(world.features().to_dense(s, 0), sim.features(), "tick {t}");
            sim.step(Lane::ALL[(t / 7) % 5]);
        }
    }
}
