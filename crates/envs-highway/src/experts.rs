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

/// How far ahead, in ticks, the nasty styles look for a car to hit (4 s: with the
/// default view, every car seen; a longer view shows cars they do not reach).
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
    use crate::{DiscreteState, HighwayConfig, StateSpace};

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

    /// The five styles over one drive of 6000 ticks from seed 1. The nice styles' zero
    /// collisions are not luck of the drive: seed 1 starts with no car at distance 0 in
    /// the middle or the right lane, and from such a start neither collides, whatever
    /// the seed ([`nice_styles_collide_only_after_a_start_next_to_a_car`]). The other
    /// shares are of this drive.
    #[test]
    fn each_style_drives_as_described() {
        let config = HighwayConfig::default();
        let start = Highway::new(&config, 1).unwrap();
        for lane in [Lane::Middle, Lane::Right] {
            let distance = start.car_in(lane).map(|c| config.distance_of(c.offset));
            assert_ne!(distance, Some(0), "seed 1 starts next to a car in {lane:?}");
        }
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

    /// Walks every state reachable from `starts` when `style` drives, whatever cars
    /// appear (every successor of [`StateSpace::successors`], which the agreement tests
    /// hold to the simulator), and asserts that none is a collision. The styles look
    /// only at the discrete state (lateral position and car offsets), so the walk covers
    /// every seed. Returns the number of states reached.
    #[track_caller]
    fn check_never_collides(space: &StateSpace, style: Style, starts: &[usize]) -> usize {
        let mut seen = vec![false; space.n_states()];
        let mut stack = starts.to_vec();
        stack.iter().for_each(|&s| seen[s] = true);
        let mut reached = 0;
        while let Some(s) = stack.pop() {
            let state = space.state(s);
            let sim = Highway::at(space.config(), &state, 0).unwrap();
            assert!(!sim.collision(), "{} collides in {state:?}", style.name());
            for (next, _) in space.successors(&state, style.action(&sim)) {
                if !std::mem::replace(&mut seen[next], true) {
                    stack.push(next);
                }
            }
            reached += 1;
        }
        reached
    }

    /// The nice styles never collide, for every seed, unless the drive starts with a
    /// car at distance 0 (cell `view_ahead`) in a lane they cannot avoid, and even then
    /// not after its first car length. A start of [`Highway::new`] is phase 0, our car
    /// at the centre of the middle lane, any cells. `Nice` is caught only by a car in the
    /// middle lane (a collision at tick 0), probability `a` of [`crate::stationary_lane`]
    /// (0.064). `RightLaneNice` also by one in the right lane, `1 - (1 - a)^2` (0.12):
    /// both its lanes lie across the right lane, reached at tick 2. Checked by walking
    /// every reachable state ([`check_never_collides`]) from the other starts, and from
    /// every state one car length after any start (by then every car at distance 0 at
    /// the start has passed). Not from tick 2: with cars at distance 0 in the middle and
    /// the right lane, `Nice` steers into the right one.
    #[test]
    fn nice_styles_collide_only_after_a_start_next_to_a_car() {
        let config = HighwayConfig::default();
        let space = StateSpace::new(&config).unwrap();
        let lateral = config.lane_centre(config.start_lane);
        let cells: Vec<Option<usize>> = std::iter::once(None).chain((0..config.n_distances()).map(Some)).collect();
        let mut starts = Vec::new();
        for &l in &cells {
            for &m in &cells {
                for &r in &cells {
                    starts.push(DiscreteState { phase: 0, lateral, cells: [l, m, r] });
                }
            }
        }
        for s in &starts {
            let collision = Highway::at(&config, s, 0).unwrap().collision();
            assert_eq!(collision, s.cells[1] == Some(config.view_ahead), "{s:?}");
        }
        for (style, risky) in [(Style::Nice, &[Lane::Middle][..]), (Style::RightLaneNice, &[Lane::Middle, Lane::Right])]
        {
            let next_to_a_car =
                |s: &DiscreteState| risky.iter().any(|l| s.cells[l.road_index().unwrap()] == Some(config.view_ahead));
            let safe: Vec<usize> = starts.iter().filter(|s| !next_to_a_car(s)).map(|s| space.index(s)).collect();
            check_never_collides(&space, style, &safe);
            // Every state one car length after a start, whatever cars appeared.
            let mut later: Vec<usize> = starts.iter().map(|s| space.index(s)).collect();
            for _ in 0..config.ticks_per_car_length() {
                later = later
                    .iter()
                    .flat_map(|&s| {
                        let state = space.state(s);
                        let action = style.action(&Highway::at(&config, &state, 0).unwrap());
                        space.successors(&state, action).into_iter().map(|(next, _)| next)
                    })
                    .collect();
                later.sort_unstable();
                later.dedup();
            }
            check_never_collides(&space, style, &later);
        }
    }
}
