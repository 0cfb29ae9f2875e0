//! Every number of the simulator, with its unit and default.

use crate::{HighwayError, Result};

/// The most states a configuration may make (2^24, about 5 GB of MDP tables; the
/// default has 86,515): [`HighwayConfig::validate`] refuses more.
pub const MAX_STATES: usize = 1 << 24;

/// The five lateral positions, left to right. Action `a` steers to lane `a`
/// ([`Lane::ALL`]`[a]`), and the first five features indicate the current one.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Lane {
    /// The drivable shoulder left of the road.
    OffroadLeft,
    /// The left lane.
    Left,
    /// The middle lane.
    Middle,
    /// The right lane.
    Right,
    /// The drivable shoulder right of the road.
    OffroadRight,
}

impl Lane {
    /// All five, left to right; `ALL[i].index() == i`.
    pub const ALL: [Lane; 5] = [Lane::OffroadLeft, Lane::Left, Lane::Middle, Lane::Right, Lane::OffroadRight];

    /// The three lanes of the road, where the other cars drive.
    pub const ROAD: [Lane; 3] = [Lane::Left, Lane::Middle, Lane::Right];

    /// Position `0..5`, left to right: the action index and the feature index.
    pub fn index(self) -> usize {
        self as usize
    }

    /// The lane of index `i`, if `i < 5`.
    pub fn from_index(i: usize) -> Option<Lane> {
        Self::ALL.get(i).copied()
    }

    /// Whether other cars drive here (not a shoulder).
    pub fn is_road(self) -> bool {
        matches!(self, Lane::Left | Lane::Middle | Lane::Right)
    }

    /// Index among the road's lanes (`Left` 0, `Middle` 1, `Right` 2).
    pub fn road_index(self) -> Option<usize> {
        self.is_road().then(|| self.index() - 1)
    }

    /// The name of the feature indicating this lane: `offroad-left`, `left-lane`,
    /// `middle-lane`, `right-lane`, `offroad-right` (Table 1's column names).
    pub fn feature_name(self) -> &'static str {
        ["offroad-left", "left-lane", "middle-lane", "right-lane", "offroad-right"][self.index()]
    }

    /// The name of the action steering here, as scripts spell it: `offroad-left`,
    /// `left`, `middle`, `right`, `offroad-right`.
    pub fn action_name(self) -> &'static str {
        ["offroad-left", "left", "middle", "right", "offroad-right"][self.index()]
    }

    /// The lane whose [`Lane::action_name`] is `name`.
    pub fn parse_action(name: &str) -> Option<Lane> {
        Self::ALL.into_iter().find(|l| l.action_name() == name)
    }
}

/// The simulator's constants. The defaults are the paper's where Sec. 5.2 gives them
/// (25 m/s, 10 Hz, three lanes and two shoulders, features from -7 to +2 car lengths)
/// and ours otherwise, among them the discount 0.99 (Sec. 5.2 gives none; the
/// gridworld's); `docs/highway.md` says why.
///
/// Distances are exact multiples of the *step*, the distance our car gains on the
/// traffic in one tick, `(speed - traffic_speed) / hz` (1 m by default). A car length
/// must be an odd number of steps, [`HighwayConfig::ticks_per_car_length`] (5), so that
/// a car's distance rounded to car lengths is never a tie.
#[derive(Debug, Clone, PartialEq)]
pub struct HighwayConfig {
    /// Our speed, m/s (25, the paper's 56 mph).
    pub speed: f64,
    /// The speed of every other car, m/s (15); below `speed`, so we overtake them all.
    pub traffic_speed: f64,
    /// A car's length and the unit of the distance features, m (5).
    pub car_length: f64,
    /// Lane and shoulder width, m (3.7); only drawing uses it.
    pub lane_width: f64,
    /// Simulation rate, ticks per second (10, the paper's).
    pub hz: f64,
    /// Ticks to move one lane sideways (3, i.e. 0.3 s); odd, so that "the lane we are
    /// in" (the nearest lane centre) is never a tie.
    pub lane_change_ticks: usize,
    /// How far ahead, in car lengths, a car is seen and its distance is a feature (7).
    /// New cars appear here.
    pub view_ahead: usize,
    /// How far behind, in car lengths, a passed car is still seen (2). Beyond, it leaves.
    pub view_behind: usize,
    /// Probability that a car appears in a lane that holds no car, once per car length
    /// of traffic (every `ticks_per_car_length` ticks, 0.5 s), independently per lane
    /// (0.15).
    pub spawn_probability: f64,
    /// Discount factor of the MDP (0.99).
    pub gamma: f64,
    /// Where our car starts (the middle lane).
    pub start_lane: Lane,
}

impl Default for HighwayConfig {
    fn default() -> Self {
        Self {
            speed: 25.0,
            traffic_speed: 15.0,
            car_length: 5.0,
            lane_width: 3.7,
            hz: 10.0,
            lane_change_ticks: 3,
            view_ahead: 7,
            view_behind: 2,
            spawn_probability: 0.15,
            gamma: 0.99,
            start_lane: Lane::Middle,
        }
    }
}

impl HighwayConfig {
    /// Checks every field; see the field docs for the constraints.
    pub fn validate(&self) -> Result<()> {
        let bad = |name: &'static str, value: f64, why: &'static str| Err(HighwayError::Config { name, value, why });
        for (name, value) in [("speed", self.speed), ("car_length", self.car_length), ("hz", self.hz)] {
            if !(value.is_finite() && value > 0.0) {
                return bad(name, value, "expected a finite positive number");
            }
        }
        if !(self.lane_width.is_finite() && self.lane_width > 0.0) {
            return bad("lane_width", self.lane_width, "expected a finite positive number");
        }
        if !(self.traffic_speed.is_finite() && (0.0..self.speed).contains(&self.traffic_speed)) {
            return bad("traffic_speed", self.traffic_speed, "expected a speed in [0, speed): we overtake every car");
        }
        let k = self.car_length * self.hz / (self.speed - self.traffic_speed);
        if (k - k.round()).abs() > 1e-9 || k.round() < 1.0 || k.round() % 2.0 == 0.0 || k > 1000.0 {
            return bad(
                "car_length * hz / (speed - traffic_speed)",
                k,
                "expected an odd whole number of ticks per car length (at most 999)",
            );
        }
        if self.lane_change_ticks.is_multiple_of(2) || self.lane_change_ticks > 999 {
            return bad("lane_change_ticks", self.lane_change_ticks as f64, "expected an odd number up to 999");
        }
        if self.view_ahead == 0 || self.view_ahead > 50 {
            return bad("view_ahead", self.view_ahead as f64, "expected 1 to 50 car lengths");
        }
        if self.view_behind > 50 {
            return bad("view_behind", self.view_behind as f64, "expected at most 50 car lengths");
        }
        if !(0.0..=1.0).contains(&self.spawn_probability) {
            return bad("spawn_probability", self.spawn_probability, "expected a probability in [0, 1]");
        }
        if !(0.0..1.0).contains(&self.gamma) {
            return bad("gamma", self.gamma, "expected a discount in [0, 1)");
        }
        // Phases x sideways positions x (no car or a cell, per lane)^3, the size of the
        // MDP (`StateSpace::n_states`): views of 50 car lengths each way make 6.9e7
        // states, and the MDP's tables (about 320 bytes a state) would not fit.
        let states = k.round() * self.n_lateral() as f64 * ((self.n_distances() + 1) as f64).powi(3);
        if states > MAX_STATES as f64 {
            return bad(
                "states (ticks per car length x sideways positions x (view_ahead + view_behind + 2)^3)",
                states,
                "expected at most 2^24 states: shorten the view or the ticks",
            );
        }
        Ok(())
    }

    /// Ticks for the traffic to fall back one car length relative to us:
    /// `car_length * hz / (speed - traffic_speed)` (5).
    pub fn ticks_per_car_length(&self) -> usize {
        (self.car_length * self.hz / (self.speed - self.traffic_speed)).round() as usize
    }

    /// Metres our car gains on the traffic per tick (1).
    pub fn step_length(&self) -> f64 {
        (self.speed - self.traffic_speed) / self.hz
    }

    /// Sideways positions of our car: `4 * lane_change_ticks + 1` (13), from the
    /// centre of the left shoulder (0) to the centre of the right one.
    pub fn n_lateral(&self) -> usize {
        4 * self.lane_change_ticks + 1
    }

    /// The sideways position of a lane's centre, in `0..n_lateral()`.
    pub fn lane_centre(&self, lane: Lane) -> usize {
        lane.index() * self.lane_change_ticks
    }

    /// The lane whose centre is nearest to sideways position `lateral`.
    ///
    /// # Panics
    /// If `lateral >= n_lateral()` (beyond the right shoulder's centre).
    pub fn lane_at(&self, lateral: usize) -> Lane {
        assert!(
            lateral < self.n_lateral(),
            "sideways position {lateral} is not below n_lateral() = {}",
            self.n_lateral()
        );
        let m = self.lane_change_ticks;
        Lane::from_index((lateral + m / 2) / m).expect("a position below n_lateral() is nearest to a lane")
    }

    /// Distances seen, in car lengths, `-view_ahead..=view_behind`: one feature each (10).
    pub fn n_distances(&self) -> usize {
        self.view_ahead + self.view_behind + 1
    }

    /// Number of features: 5 lane indicators and [`HighwayConfig::n_distances`] distance
    /// indicators (15).
    pub fn n_features(&self) -> usize {
        5 + self.n_distances()
    }

    /// The index of the collision feature (distance 0): `5 + view_ahead` (12).
    pub fn collision_feature(&self) -> usize {
        5 + self.view_ahead
    }

    /// The feature names: the five [`Lane::feature_name`]s, then `distance-7` ...
    /// `distance+2` (signed car lengths, negative ahead; `distance+0` is a collision).
    pub fn feature_names(&self) -> Vec<String> {
        let lanes = Lane::ALL.iter().map(|l| l.feature_name().to_owned());
        let ahead = self.view_ahead as i64;
        lanes.chain((-ahead..=self.view_behind as i64).map(|d| format!("distance{d:+}"))).collect()
    }

    /// Offset (in steps, negative ahead) at which a new car appears:
    /// `-(view_ahead * k + (k - 1) / 2)` with `k` ticks per car length (-37).
    pub fn spawn_offset(&self) -> i64 {
        let k = self.ticks_per_car_length() as i64;
        -(self.view_ahead as i64 * k + (k - 1) / 2)
    }

    /// The largest offset at which a passed car is still on the road (12); one step
    /// more and it leaves.
    pub fn last_offset(&self) -> i64 {
        let k = self.ticks_per_car_length() as i64;
        self.view_behind as i64 * k + (k - 1) / 2
    }

    /// A car's distance in whole car lengths, `round(offset / k)` (no ties: `k` is odd).
    pub fn distance_of(&self, offset: i64) -> i64 {
        let k = self.ticks_per_car_length() as i64;
        (offset + (k - 1) / 2).div_euclid(k)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_derive_the_documented_numbers() {
        let c = HighwayConfig::default();
        c.validate().unwrap();
        assert_eq!(c.ticks_per_car_length(), 5);
        assert!((c.step_length() - 1.0).abs() < 1e-12);
        assert_eq!((c.n_lateral(), c.n_distances(), c.n_features(), c.collision_feature()), (13, 10, 15, 12));
        assert_eq!((c.spawn_offset(), c.last_offset()), (-37, 12));
        assert_eq!((c.distance_of(-37), c.distance_of(-3), c.distance_of(-2), c.distance_of(2)), (-7, -1, 0, 0));
        assert_eq!((c.distance_of(3), c.distance_of(12)), (1, 2));
        let names = c.feature_names();
        assert_eq!(names[..5], ["offroad-left", "left-lane", "middle-lane", "right-lane", "offroad-right"]);
        assert_eq!(
            (names[5].as_str(), names[12].as_str(), names[14].as_str()),
            ("distance-7", "distance+0", "distance+2")
        );
        let lanes: Vec<Lane> = (0..13).map(|p| c.lane_at(p)).collect();
        assert_eq!(lanes[0..2], [Lane::OffroadLeft; 2]);
        assert_eq!(lanes[2..5], [Lane::Left; 3]);
        assert_eq!(lanes[11..13], [Lane::OffroadRight; 2]);
        assert_eq!(Lane::parse_action("offroad-right"), Some(Lane::OffroadRight));
        assert_eq!(Lane::parse_action("Right"), None);
    }

    #[test]
    fn bad_configs_are_named() {
        let check = |c: HighwayConfig, name: &str| {
            let err = c.validate().unwrap_err().to_string();
            assert!(err.starts_with(name), "{err}");
        };
        check(HighwayConfig { traffic_speed: 25.0, ..Default::default() }, "traffic_speed");
        check(HighwayConfig { traffic_speed: 17.5, ..Default::default() }, "car_length * hz");
        check(HighwayConfig { lane_change_ticks: 2, ..Default::default() }, "lane_change_ticks");
        check(HighwayConfig { spawn_probability: 1.5, ..Default::default() }, "spawn_probability");
        check(HighwayConfig { gamma: 1.0, ..Default::default() }, "gamma");
        check(HighwayConfig { view_ahead: 0, ..Default::default() }, "view_ahead");
        check(HighwayConfig { speed: f64::NAN, ..Default::default() }, "speed");
        // Views that each pass make too many states together: 5 x 13 x 102^3 = 6.9e7.
        let wide = HighwayConfig { view_ahead: 50, view_behind: 50, ..Default::default() };
        check(wide, "states");
        // The largest default-ticks cube below the limit passes, and its count is the
        // state space's: 5 x 13 x 63^3 = 16,253,055 <= 2^24, one cell more 5 x 13 x 64^3 = 17,039,360.
        let fits = HighwayConfig { view_ahead: 40, view_behind: 21, ..Default::default() };
        fits.validate().unwrap();
        assert_eq!(crate::StateSpace::new(&fits).unwrap().n_states(), 5 * 13 * 63usize.pow(3));
        check(HighwayConfig { view_behind: 22, ..fits }, "states");
    }

    #[test]
    fn lane_at_is_nearest_and_refuses_a_position_off_the_road() {
        let c = HighwayConfig::default();
        let lanes: Vec<Lane> = (0..c.n_lateral()).map(|x| c.lane_at(x)).collect();
        // Centres every 3 positions (0, 3, ..., 12); 1 and 2 are nearest to 0 and 3.
        assert_eq!(lanes[..3], [Lane::OffroadLeft, Lane::OffroadLeft, Lane::Left]);
        assert_eq!(lanes[12], Lane::OffroadRight);
        let past = std::panic::catch_unwind(|| c.lane_at(13)).unwrap_err();
        let message = past.downcast_ref::<String>().unwrap();
        assert!(message.contains("13 is not below n_lateral() = 13"), "{message}");
    }
}
