//! The simulator itself: our car, the traffic, one tick at a time.

use rand::rngs::StdRng;
use rand::{RngExt, SeedableRng};

use crate::{DiscreteState, HighwayConfig, HighwayError, Lane, Result};

/// Another car: its lane and where it is relative to us.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Car {
    /// Its lane (one of [`Lane::ROAD`]).
    pub lane: Lane,
    /// Its centre's position relative to ours along the road, in steps
    /// ([`HighwayConfig::step_length`], 1 m); negative is ahead. It grows by one per
    /// tick: we overtake it.
    pub offset: i64,
}

/// What one tick did.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Tick {
    /// Cars that appeared ahead.
    pub appeared: usize,
    /// Cars that left behind.
    pub left: usize,
}

/// The highway of Sec. 5.2.
///
/// Each tick: our car moves one sideways position towards the centre of the lane the
/// action names (a lane change takes [`HighwayConfig::lane_change_ticks`] ticks per
/// lane); every other car falls back one step; a car past
/// [`HighwayConfig::last_offset`] leaves; and when the traffic has fallen back a whole
/// car length since the last time (every [`HighwayConfig::ticks_per_car_length`]
/// ticks), each lane that holds no car gets a new one at
/// [`HighwayConfig::spawn_offset`] with probability
/// [`HighwayConfig::spawn_probability`]. Cars never change lanes or speed. A collision
/// (a car in our lane at distance 0) is only counted: cars pass through each other.
///
/// At most one car is in a lane at a time: a lane takes a new car only once its last
/// one has left. That keeps the traffic a small Markov chain (see `HighwayMdp`).
#[derive(Debug)]
pub struct Highway {
    config: HighwayConfig,
    rng: StdRng,
    tick: u64,
    lateral: usize,
    cars: Vec<Car>,
}

impl Highway {
    /// A drive from the stationary traffic (each lane empty or holding a car at each
    /// distance with the long-run probabilities of the traffic process at the moment
    /// new cars appear), our car at the centre of `config.start_lane`, tick 0. `seed`
    /// fixes every random draw.
    pub fn new(config: &HighwayConfig, seed: u64) -> Result<Self> {
        config.validate()?;
        let mut rng = StdRng::seed_from_u64(seed);
        let k = config.ticks_per_car_length() as i64;
        let mut cars = Vec::new();
        let (p_cell, _) = stationary_lane(config);
        for lane in Lane::ROAD {
            let u: f64 = rng.random();
            let cell = (u / p_cell).floor() as i64;
            if cell < config.n_distances() as i64 {
                cars.push(Car { lane, offset: config.spawn_offset() + cell * k });
            }
        }
        let lateral = config.lane_centre(config.start_lane);
        Ok(Self { config: config.clone(), rng, tick: 0, lateral, cars })
    }

    /// A simulator in a given discrete state (tick `state.phase`), with a random
    /// stream from `seed` for the cars to come.
    pub fn at(config: &HighwayConfig, state: &DiscreteState, seed: u64) -> Result<Self> {
        config.validate()?;
        let k = config.ticks_per_car_length() as i64;
        let bad = |what: String| Err(HighwayError::State(what));
        if state.phase >= k as usize || state.lateral >= config.n_lateral() {
            return bad(format!("{state:?} is outside the state space"));
        }
        let mut cars = Vec::new();
        for (lane, cell) in Lane::ROAD.into_iter().zip(state.cells) {
            if let Some(c) = cell {
                if c >= config.n_distances() {
                    return bad(format!("{state:?} is outside the state space"));
                }
                cars.push(Car { lane, offset: config.spawn_offset() + c as i64 * k + state.phase as i64 });
            }
        }
        let rng = StdRng::seed_from_u64(seed);
        Ok(Self { config: config.clone(), rng, tick: state.phase as u64, lateral: state.lateral, cars })
    }

    /// The configuration.
    pub fn config(&self) -> &HighwayConfig {
        &self.config
    }

    /// Ticks since the start.
    pub fn tick(&self) -> u64 {
        self.tick
    }

    /// Ticks since new cars last could appear: `tick mod ticks_per_car_length`.
    pub fn phase(&self) -> usize {
        (self.tick % self.config.ticks_per_car_length() as u64) as usize
    }

    /// Our sideways position, `0..n_lateral()`; lane `l`'s centre is `l * lane_change_ticks`.
    pub fn lateral(&self) -> usize {
        self.lateral
    }

    /// The lane we are in: the one whose centre is nearest.
    pub fn lane(&self) -> Lane {
        self.config.lane_at(self.lateral)
    }

    /// The other cars on the road.
    pub fn cars(&self) -> &[Car] {
        &self.cars
    }

    /// The car in `lane`, if any.
    pub fn car_in(&self, lane: Lane) -> Option<Car> {
        self.cars.iter().copied().find(|c| c.lane == lane)
    }

    /// Distance, in whole car lengths (negative ahead), to the closest car in our lane,
    /// if one is seen. `Some(0)` is a collision.
    pub fn distance(&self) -> Option<i64> {
        let here = self.lane();
        self.cars.iter().filter(|c| c.lane == here).map(|c| self.config.distance_of(c.offset)).min_by_key(|d| d.abs())
    }

    /// Whether we are colliding: a car in our lane at distance 0.
    pub fn collision(&self) -> bool {
        self.distance() == Some(0)
    }

    /// The features of footnote 10 now: five lane indicators, then one indicator per
    /// distance `-view_ahead..=view_behind` of the closest car in our lane.
    pub fn features(&self) -> Vec<f64> {
        let mut phi = vec![0.0; self.config.n_features()];
        phi[self.lane().index()] = 1.0;
        if let Some(d) = self.distance() {
            phi[(5 + self.config.view_ahead as i64 + d) as usize] = 1.0;
        }
        phi
    }

    /// Advances one tick steering towards `action`'s lane.
    pub fn step(&mut self, action: Lane) -> Tick {
        let target = self.config.lane_centre(action);
        if target > self.lateral {
            self.lateral += 1;
        } else if target < self.lateral {
            self.lateral -= 1;
        }
        self.cars.iter_mut().for_each(|c| c.offset += 1);
        let before = self.cars.len();
        let last = self.config.last_offset();
        self.cars.retain(|c| c.offset <= last);
        let left = before - self.cars.len();
        self.tick += 1;
        let mut appeared = 0;
        if self.phase() == 0 {
            for lane in Lane::ROAD {
                if self.car_in(lane).is_none() && self.rng.random_bool(self.config.spawn_probability) {
                    self.cars.push(Car { lane, offset: self.config.spawn_offset() });
                    appeared += 1;
                }
            }
        }
        Tick { appeared, left }
    }
}

/// The long-run distribution of one lane at the moments new cars may appear: the
/// probability `a` of a car at each of the `n = n_distances()` distances (all equal)
/// and the probability `b` of no car. A car stays `n` appearance moments; an empty lane
/// gets one with probability `p`, so `b = (1 - p)(a + b)` and `n a + b = 1`:
/// `a = p / (n p + 1 - p)`, `b = (1 - p) / (n p + 1 - p)`.
pub fn stationary_lane(config: &HighwayConfig) -> (f64, f64) {
    let (n, p) = (config.n_distances() as f64, config.spawn_probability);
    let z = n * p + 1.0 - p;
    (p / z, (1.0 - p) / z)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cars_fall_back_one_step_per_tick_and_collide_for_one_car_length() {
        let config = HighwayConfig { spawn_probability: 0.0, ..Default::default() };
        let mut sim = Highway::new(&config, 0).unwrap();
        sim.cars = vec![Car { lane: Lane::Middle, offset: -10 }];
        let mut collisions = 0;
        let mut seen = 0;
        for _ in 0..60 {
            seen += usize::from(sim.distance().is_some());
            collisions += usize::from(sim.collision());
            sim.step(Lane::Middle);
        }
        // Offsets -10..=12 are seen, -2..=2 (one car length, 0.5 s) are a collision.
        assert_eq!((seen, collisions), (23, 5));
        assert!(sim.cars().is_empty());
    }

    #[test]
    fn lane_changes_are_smooth_and_take_the_documented_ticks() {
        let config = HighwayConfig { spawn_probability: 0.0, ..Default::default() };
        let mut sim = Highway::new(&config, 0).unwrap();
        assert_eq!((sim.lateral(), sim.lane()), (6, Lane::Middle));
        let mut lanes = Vec::new();
        for _ in 0..8 {
            sim.step(Lane::OffroadLeft);
            lanes.push(sim.lane());
        }
        use Lane::*;
        assert_eq!(lanes, [Middle, Left, Left, Left, OffroadLeft, OffroadLeft, OffroadLeft, OffroadLeft]);
        assert_eq!(sim.lateral(), 0);
        let phi = sim.features();
        assert_eq!(phi.len(), 15);
        assert!((phi[0] - 1.0).abs() < 1e-15 && phi[1..].iter().all(|&x| x.abs() < 1e-15));
    }

    #[test]
    fn traffic_starts_stationary_and_new_cars_appear_at_the_horizon() {
        let config = HighwayConfig::default();
        let (a, b) = stationary_lane(&config);
        assert!((10.0 * a + b - 1.0).abs() < 1e-12);
        let mut empty = 0;
        for seed in 0..2000 {
            let sim = Highway::new(&config, seed).unwrap();
            empty += 3 - sim.cars().len();
            assert!(sim.cars().iter().all(|c| (c.offset - config.spawn_offset()) % 5 == 0));
        }
        let frequency = empty as f64 / 6000.0;
        // Hoeffding at 1e-6: |freq - b| <= sqrt(ln(2e6) / (2 * 6000)) = 0.035
        assert!((frequency - b).abs() < 0.035, "{frequency} vs {b}");
        let mut sim = Highway::new(&config, 3).unwrap();
        for _ in 0..500 {
            let tick = sim.step(Lane::Right);
            if tick.appeared > 0 {
                assert_eq!(sim.phase(), 0);
                assert!(sim.cars().iter().any(|c| c.offset == config.spawn_offset()));
            }
            for lane in Lane::ROAD {
                assert!(sim.cars().iter().filter(|c| c.lane == lane).count() <= 1);
            }
        }
    }

    /// One move of a lane's chain at the moments new cars may appear, written from the
    /// dynamics of [`Highway::step`]: a car in cell `c < n - 1` moves to `c + 1`; the car
    /// in cell `n - 1` leaves, and a lane that is then empty gets a car in cell 0 with
    /// probability `p`. `dist[..n]` are the cells, `dist[n]` no car.
    fn lane_move(dist: &[f64], p: f64) -> Vec<f64> {
        let n = dist.len() - 1;
        let deciding = dist[n] + dist[n - 1];
        let mut next = vec![0.0; n + 1];
        next[0] = p * deciding;
        next[1..n].copy_from_slice(&dist[..n - 1]);
        next[n] = (1.0 - p) * deciding;
        next
    }

    /// `stationary_lane` is the stationary distribution of the lane chain: one move of
    /// the chain ([`lane_move`], typed here) leaves `(a, ..., a, b)` unchanged, and it
    /// sums to 1. For `p` in `[0, 1]` the chain has exactly one stationary distribution
    /// (irreducible for `0 < p < 1`; at `p = 0` the cells are transient, at `p = 1` the
    /// empty lane is), so these equations pin `(a, b)` down. The normalisation alone does not:
    /// it holds for any `(a, 1 - n a)`.
    #[test]
    fn the_stationary_lane_is_left_unchanged_by_a_move() {
        for (view_ahead, view_behind) in [(7, 2), (3, 1), (1, 0)] {
            for p in [0.0, 0.05, 0.15, 0.5, 0.9, 1.0] {
                let config = HighwayConfig { view_ahead, view_behind, spawn_probability: p, ..Default::default() };
                let n = config.n_distances();
                let (a, b) = stationary_lane(&config);
                let mut dist = vec![a; n];
                dist.push(b);
                let moved = lane_move(&dist, p);
                let gap = dist.iter().zip(&moved).map(|(x, y)| (x - y).abs()).fold(0.0, f64::max);
                assert!(gap < 1e-12, "n {n}, p {p}: ({a}, {b}) moves to {moved:?}");
                assert!((n as f64 * a + b - 1.0).abs() < 1e-12 && a >= 0.0 && b >= 0.0, "n {n}, p {p}: ({a}, {b})");
            }
        }
    }

    /// The share of empty lanes at the moments new cars may appear, over a long drive
    /// from an empty road (not from [`Highway::new`], which draws from
    /// [`stationary_lane`]), against the closed form `b = (1 - p) / (n p + 1 - p)` typed
    /// here, and against `stationary_lane`'s `b`.
    ///
    /// The moments of one lane are correlated, so Hoeffding does not apply to them; it
    /// applies to the lane's *decisions*: whenever a lane is empty or its car is about
    /// to leave, the next moment draws a car with probability `p`, independently of
    /// everything before (of the other lanes too). A draw without a car makes one empty
    /// moment, one with a car `n` moments with that car. Over the first `d` decisions
    /// of each of the three lanes, with `S` of the `N = 3 d` drawing a car, the share
    /// of empty moments is then `g(S / N)` with `g(q) = (1 - q) / (n q + 1 - q)`,
    /// decreasing, and `|S / N - p| < eps = sqrt(ln(2 / delta) / (2 N))` except with
    /// probability `delta = 1e-9`. So the share lies in `[g(p + eps), g(p - eps)]`, an
    /// interval reaching some 0.0035 either side of `b = g(p)` (for the defaults, `n`
    /// 10 and `p` 0.15): `stationary_lane`'s `b` off by more than 0.007 is caught. The drive
    /// lasts about 2.4 million moments (12 million ticks).
    #[test]
    fn lanes_of_a_long_drive_are_empty_as_often_as_the_closed_form_says() {
        let config = HighwayConfig::default();
        let (k, n, p) = (config.ticks_per_car_length() as i64, config.n_distances(), config.spawn_probability);
        let empty_road = DiscreteState { phase: 0, lateral: config.lane_centre(Lane::Middle), cells: [None; 3] };
        let mut sim = Highway::at(&config, &empty_road, 17).unwrap();
        let d = 1_000_000;
        let (mut decisions, mut spawns, mut empty, mut moments) = ([0usize; 3], 0usize, 0usize, 0usize);
        while decisions.iter().any(|&x| x <= d) {
            (0..k).for_each(|_| _ = sim.step(Lane::Middle));
            assert_eq!(sim.phase(), 0);
            for (slot, lane) in Lane::ROAD.into_iter().enumerate() {
                let cell = sim.car_in(lane).map(|car| {
                    let from_spawn = car.offset - config.spawn_offset();
                    assert_eq!(from_spawn % k, 0, "{car:?} between cells");
                    from_spawn / k
                });
                // Each decision's outcome is seen at its moment: no car, or a new car in cell 0.
                if cell.is_none_or(|c| c == 0) {
                    decisions[slot] += 1;
                }
                if decisions[slot] <= d {
                    moments += 1;
                    empty += usize::from(cell.is_none());
                    spawns += usize::from(cell == Some(0));
                }
            }
        }
        let n_decisions = 3 * d;
        // Every decision is counted once and every car stays n moments.
        assert_eq!((empty + spawns, empty + n * spawns), (n_decisions, moments));
        let share = empty as f64 / moments as f64;
        let g = |q: f64| (1.0 - q) / (n as f64 * q + 1.0 - q);
        let b = (1.0 - p) / (n as f64 * p + 1.0 - p);
        let eps = ((2.0f64 / 1e-9).ln() / (2.0 * n_decisions as f64)).sqrt();
        let (low, high) = (g(p + eps), g(p - eps));
        assert!(low < b && b < high && high - low < 0.007, "[{low}, {high}] around {b}");
        assert!((low..=high).contains(&share), "share of empty lanes {share}, expected {b} in [{low}, {high}]");
        let tolerance = (high - b).max(b - low);
        let (_, b_stationary) = stationary_lane(&config);
        assert!((share - b_stationary).abs() <= tolerance, "share {share} vs stationary_lane's {b_stationary}");
    }
}
