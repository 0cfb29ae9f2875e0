//! The highway driving simulator of Abbeel & Ng (2004), Sec. 5.2, and its exact
//! discretisation.
//!
//! A three-lane highway with a drivable shoulder on each side. Our car drives at a
//! fixed 25 m/s, every other car at 15 m/s, so we overtake them all; the simulation
//! runs at 10 Hz. The five actions ([`Lane::ALL`]) steer smoothly to the left shoulder,
//! the left, middle or right lane, or the right shoulder: our car moves one of
//! [`HighwayConfig::lane_change_ticks`]` = 3` sideways positions per tick towards that
//! lane's centre (0.3 s per lane). Cars appear ahead at random in the three lanes
//! ([`HighwayConfig::spawn_probability`]), are overtaken and leave behind; a collision
//! does not end the drive. Every constant is a field of [`HighwayConfig`].
//!
//! # Features (footnote 10)
//! `k = 15`: five indicators of the lane we are in (the nearest lane centre:
//! offroad-left, left-lane, middle-lane, right-lane, offroad-right), then ten
//! indicators of the distance to the closest car in our lane, rounded to whole car
//! lengths, `-7, ..., +2`: **negative is ahead**, 0 is a collision, `+1`, `+2` a car
//! just passed. On a shoulder, or with no car seen in our lane, all ten are 0.
//!
//! # Key design decision: a simulator that is exactly an MDP
//! Distances move in whole *steps* (the 1 m we gain on the traffic per tick), a car
//! length is an odd number of steps (5) and new cars appear only at the moments the
//! traffic has fallen back a whole car length, always at the same place ahead, into a
//! lane that holds no car. So all cars sit at the same point of their car length (the
//! *phase*, tick mod 5), a lane is either empty or holds one car in one of 10 cells,
//! and the whole state is (phase, our sideways position, three lane cells):
//! `5 x 13 x 11^3 = 86,515` states ([`StateSpace`]). [`HighwayMdp`] enumerates them
//! with the simulator's transition probabilities, which are exact: everything is
//! deterministic but the appearance of a car, probability 0.15 per empty lane and car
//! length. Planning and apprenticeship learning run on that MDP unchanged; the
//! simulator ([`Highway`]) is separate code with its own representation (cars in
//! metres), and the tests check the two against each other.
//!
//! # Example
//! ```
//! use envs_highway::{Highway, HighwayConfig, Lane, StateSpace, Style};
//!
//! let config = HighwayConfig::default();
//! let space = StateSpace::new(&config)?;
//! let mut sim = Highway::new(&config, 7)?;
//! let mut right = 0;
//! for _ in 0..100 {
//!     let state = space.encode(&sim)?;
//!     assert_eq!(space.features(&space.state(state)), sim.features());
//!     right += usize::from(sim.lane() == Lane::Right);
//!     sim.step(Style::RightLaneNice.action(&sim));
//! }
//! assert!(right > 50);
//! # Ok::<(), envs_highway::HighwayError>(())
//! ```

mod config;
mod error;
mod experts;
mod mdp;
pub mod render;
mod sim;

pub use config::{HighwayConfig, Lane, MAX_STATES};
pub use error::{HighwayError, Result};
pub use experts::{NASTY_LOOKAHEAD, NICE_LOOKAHEAD, Style, demonstrate, first_collision, ticks_to_enter};
pub use mdp::{DiscreteState, HighwayMdp, StateSpace};
pub use sim::{Car, Highway, Tick, stationary_lane};
