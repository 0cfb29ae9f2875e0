//! The five driving styles of Sec. 5.2, as scripted drivers: rules written from the
//! paper's one-line descriptions, looking at the road as a person would (where the
//! cars are, how fast they come), not optimal policies of a reward.
//!
//! All five use one piece of foresight, [`first_collision`]: "if I steer to lane `L`
//! now and keep steering there, when will I first share a lane with a car at distance
//! 0?", for the cars already seen, which keep their lanes and fall back one step a tick.

use crate::{Highway, Lane};

/// A driving style of Sec. 5.2.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Style {
    /// 1. Avoid collisions; prefer the right lane over the middle over the left, over
    ///    driving off-road.
    Nice,
    /// 2. Hit as many other cars as possible.
    Nasty,
    /// 3. Drive in the right lane, go off-road (right) to avoid hitting cars there.
    RightLaneNice,
    /// 4. Drive off-road on the right, get back onto the road to hit cars in the right
    ///    lane.
    RightLaneNasty,
    /// 5. Drive in the middle lane, ignoring all other cars.
    MiddleLane,
}

/// How far ahead, in ticks, the nice styles look for a coming collision (1 s).
pub const NICE_LOOKAHEAD: usize = 10;

/// How far ahead, in ticks, the nasty styles look for a car to hit (4 s: every car
/// seen).
pub const NASTY_LOOKAHEAD: usize = 40;

impl Style {
    /// The five, in the paper's order.
    pub const ALL: [Style; 5] =
        [Style::Nice, Style::Nasty, Style::RightLaneNice, Style::RightLaneNasty, Style::MiddleLane];

    /// `nice`, `nasty`, `right-lane-nice`, `right-lane-nasty`, `middle-lane`.
    pub fn name(self) -> &'static str {
        match self {
            Style::Nice => "nice",
            Style::Nasty => "nasty",
            Style::RightLaneNice => "right-lane-nice",
            Style::RightLaneNasty => "right-lane-nasty",
            Style::MiddleLane => "middle-lane",
        }
    }

    /// The style named `name` (see [`Style::name`]).
    pub fn parse(name: &str) -> Option<Style> {
        Self::ALL.into_iter().find(|s| s.name() == name)
    }

    /// What this style's driver steers to now.
    pub fn action(self, sim: &Highway) -> Lane {
        match self {
            // The most preferred lane we can reach and stay in for a second without a
            // collision; if none, the one whose first collision is latest.
            Style::Nice => safest(sim, &[Lane::Right, Lane::Middle, Lane::Left, Lane::OffroadRight, Lane::OffroadLeft]),
            // The lane of the earliest collision we can still bring about; with no car
            // in reach, the middle lane, from where every lane is nearest.
            Style::Nasty => {
                let mut best: Option<(usize, usize, Lane)> = None;
                for lane in Lane::ROAD {
                    if let Some(t) = first_collision(sim, lane, NASTY_LOOKAHEAD) {
                        let travel = sim.lateral().abs_diff(sim.config().lane_centre(lane));
                        if best.is_none_or(|b| (t, travel) < (b.0, b.1)) {
                            best = Some((t, travel, lane));
                        }
                    }
                }
                best.map_or(Lane::Middle, |b| b.2)
            }
            Style::RightLaneNice => safest(sim, &[Lane::Right, Lane::OffroadRight]),
            // Wait on the shoulder; go onto the right lane just in time to meet the
            // right lane's car, stay while we collide, and go back.
            Style::RightLaneNasty => {
                let meet = sim.car_in(Lane::Right).is_some()
                    && first_collision(sim, Lane::Right, NASTY_LOOKAHEAD)
                        .is_some_and(|t| t <= ticks_to_enter(sim, Lane::Right).max(1));
                if meet { Lane::Right } else { Lane::OffroadRight }
            }
            Style::MiddleLane => Lane::Middle,
        }
    }
}

/// The first tick `1..=horizon` from now at which, steering to `target` all the time,
/// we are in a lane with a car at distance 0, for the cars seen now; `None` if there
/// is none within `horizon`.
pub fn first_collision(sim: &Highway, target: Lane, horizon: usize) -> Option<usize> {
    let config = sim.config();
    let goal = config.lane_centre(target);
    let mut lateral = sim.lateral();
    for t in 1..=horizon {
        lateral = if goal > lateral {
            lateral + 1
        } else if goal < lateral {
            lateral - 1
        } else {
            lateral
        };
        let lane = config.lane_at(lateral);
        let hit = sim.cars().iter().any(|c| c.lane == lane && config.distance_of(c.offset + t as i64) == 0);
        if hit {
            return Some(t);
        }
    }
    None
}

/// Ticks until, steering to `target`, we are in it (0 if we are).
pub fn ticks_to_enter(sim: &Highway, target: Lane) -> usize {
    let config = sim.config();
    let goal = config.lane_centre(target);
    let mut lateral = sim.lateral();
    let mut t = 0;
    while config.lane_at(lateral) != target {
        lateral = if goal > lateral { lateral + 1 } else { lateral - 1 };
        t += 1;
    }
    t
}

/// The first of `preference` with no collision within [`NICE_LOOKAHEAD`] ticks; if
/// every one has one, the one whose first collision is latest (earlier in
/// `preference` on ties).
fn safest(sim: &Highway, preference: &[Lane]) -> Lane {
    let mut best = (0, preference[0]);
    for &lane in preference {
        match first_collision(sim, lane, NICE_LOOKAHEAD) {
            None => return lane,
            Some(t) if t > best.0 => best = (t, lane),
            Some(_) => {}
        }
    }
    best.1
}

/// A style's driver drives `sim` for `ticks` ticks. Returns, per tick, the features
/// of the state it was in and the action it took there.
pub fn demonstrate(sim: &mut Highway, style: Style, ticks: usize) -> Vec<(Vec<f64>, Lane)> {
    (0..ticks)
        .map(|_| {
            let phi = sim.features();
            let action = style.action(sim);
            sim.step(action);
            (phi, action)
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::HighwayConfig;

    /// Time fractions of the five lanes and of collisions over a long drive.
    fn fractions(style: Style, seed: u64) -> ([f64; 5], f64) {
        let config = HighwayConfig::default();
        let mut sim = Highway::new(&config, seed).unwrap();
        let ticks = 6000;
        let mut lanes = [0.0; 5];
        let mut collisions = 0.0;
        for (phi, _) in demonstrate(&mut sim, style, ticks) {
            (0..5).for_each(|l| lanes[l] += phi[l] / ticks as f64);
            collisions += phi[config.collision_feature()] / ticks as f64;
        }
        (lanes, collisions)
    }

    #[test]
    fn each_style_drives_as_described() {
        let (lanes, hit) = fractions(Style::Nice, 1);
        assert!(hit < 1e-12, "nice collides {hit}");
        assert!(lanes[3] > lanes[2] && lanes[2] > lanes[1] && lanes[1] > 0.0, "{lanes:?}");
        let (_, nasty) = fractions(Style::Nasty, 1);
        let (lanes, middle) = fractions(Style::MiddleLane, 1);
        assert!(lanes[2] > 0.99 && middle > 0.03, "{lanes:?} {middle}");
        assert!(nasty > 2.0 * middle, "nasty {nasty} vs middle {middle}");
        let (lanes, hit) = fractions(Style::RightLaneNice, 1);
        assert!(hit < 1e-12 && lanes[3] > 0.5 && lanes[4] > 0.05 && lanes[3] + lanes[4] > 0.99, "{lanes:?}");
        let (lanes, hit) = fractions(Style::RightLaneNasty, 1);
        assert!(hit > 0.02 && lanes[4] > 0.5 && lanes[3] + lanes[4] > 0.99, "{lanes:?} {hit}");
        assert_eq!(Style::parse("right-lane-nasty"), Some(Style::RightLaneNasty));
    }
}
