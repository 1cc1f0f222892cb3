//! The robot's own front range sensor, as a second sensor beside the cameras.
//!
//! The thesis's real-world test ends with the lesson that a camera-only agent needs a sensor
//! backup for safety. Pepper has one in its base: a horizontal laser fan looking ahead (15
//! segments over about 60 degrees, a few centimetres above the floor), read by the bridge from
//! `ALMemory` (`deploy/pepper/navcam_bridge.py`). The bridge reduces its points to navcam's
//! free space ([`crate::nav::FreeSpace`]) and sends that back with the acknowledgement of
//! every move ([`crate::wire::Ack::front_mm`]): for each of the seven headings, how far its
//! [`crate::nav::CORRIDOR_WIDTH_M`]-wide corridor extends from the robot's centre before the
//! nearest point the fan hit inside it, capped at the fan's reach ([`Fan::max_reading_m`]:
//! nothing hit). The simulator measures the same with [`Fan::reading`] so that
//! `navcam sim drive` drives with it.
//!
//! The decider ([`crate::decide`]) uses a reading for the pose it was taken at (until the
//! next move):
//! - **backup** (`[decide] front_range`, on): the reading caps each heading's free distance,
//!   so an obstacle the cameras cannot see (in the blind zone at the robot's feet, or too plain
//!   for stereo) stops the robot, turns it or shortens its step like one the cameras saw; a
//!   heading the fan covers only in part is never made freer by it;
//! - **memory** (`[decide] front_range_memory`, on): what the reading hits goes into the
//!   obstacle memory ([`crate::memory`]) as points ([`Fan::hit_points`]: the wire has only the
//!   corridor distances, so each hit heading gets the point across its corridor that the other
//!   readings agree with), so that it still stops a step once a turn has taken it out of the
//!   fan. Without it, a box the laser found at the robot's feet was forgotten with the next
//!   reading: `navcam sim drive --intruders 0.05` (boxes put down under the view, stop 36; 3 x
//!   20 worlds) had 38 collisions with the backup alone, 2 with the memory, 126 without the
//!   laser;
//! - **ruling out hidden feet** (`[decide] front_range_clears_hidden`, off): a floor-mask
//!   column covered down to its bottom row stores an obstacle foot 0.45 m nearer than the
//!   nearest floor the camera could show ([`crate::memory`]), which stops the robot for things
//!   that are in fact beside its path. Such a hidden foot inside the fan ([`Fan::covers`]) and,
//!   in some heading's corridor, nearer than that heading's reading (less
//!   [`RULE_OUT_MARGIN_M`]) has nothing at the fan's height: it can be dropped from the
//!   obstacle memory. Feet seen on visible floor and stereo's points never are. It is off
//!   because what covers the bottom of the view is often above the fan: the simulator's seats
//!   and table tops, which the 10 cm-high fan passes under. `navcam sim drive --policy agent
//!   --worlds 50`, seeds 1000 / 7000 / 31337 / 4242 (stop 35): without the fan
//!   (`--no-front-range`) 2,943 m with 5 collisions; the backup alone (the default) 2,938 m
//!   with 6; with the ruling out as well 3,261 m with 9 (measured before the opening Stop's
//!   reading was passed on, which changed the backup's total by 2 m). Seed 4242's world 38,
//!   traced: its two collisions (with and without the ruling out) were straight steps into
//!   something the fan still read nothing of at the contact, so above its 10 cm.
//!
//! In the simulator the backup is level with no fan: every collision left there is where the
//! fan does not look (the corridor's edges next to the robot, or above 10 cm), and the worlds
//! are static, so the obstacle memory already holds every low box the cameras saw on the way
//! in. What it is for is what the memory cannot hold: something that came into the blind zone
//! after the cameras looked (a foot, a bag put down), or that the floor mask missed; the
//! closed-loop test `tests/it/front_range.rs` puts a 15 cm box 0.45 m ahead of the start, where
//! no image row shows it: without the reading the agent walks into it, with it it does not.
//!
//! The fan's geometry ([`Fan::PEPPER`]) is an assumption to check on the robot: the laser's
//! origin 5.6 cm ahead of the base's centre (as ROS's naoqi_driver places it), +-30 degrees,
//! 1.5 m range, 10 cm above the floor. Near the robot the fan does not cover the corridor's
//! edges (it covers the full 0.6 m width only from 0.58 m ahead), so hidden feet there are kept.

use crate::memory::along_corridor;
use crate::nav::{CORRIDOR_WIDTH_M, FreeSpace, HEADINGS_DEG};

/// A hidden foot is ruled out only if it lies at least this much nearer than the reading (m).
pub const RULE_OUT_MARGIN_M: f32 = 0.10;

/// A horizontal range-finder fan looking straight ahead, in the robot frame (x forward).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Fan {
    /// Origin of the rays, metres ahead of the robot's centre.
    pub origin_x_m: f32,
    /// Half the fan's opening, degrees.
    pub half_angle_deg: f32,
    /// Farthest range measured from the origin, metres.
    pub range_m: f32,
    /// Height of the fan above the floor, metres (what it can hit).
    pub height_m: f32,
}

impl Fan {
    /// Pepper's front horizontal laser (see the module doc for where the numbers come from).
    pub const PEPPER: Fan = Fan {
        origin_x_m: 0.056,
        half_angle_deg: 30.0,
        range_m: 1.5,
        height_m: 0.10,
    };

    /// The largest reading: nothing hit in the corridor within the fan's range.
    pub fn max_reading_m(&self) -> f32 {
        self.origin_x_m + self.range_m
    }

    /// Whether the robot-frame floor point `(x, y)` lies inside the fan (1 degree inside its
    /// edge) and within its range.
    pub fn covers(&self, x: f32, y: f32) -> bool {
        self.within(x, y, -1.0, 0.0)
    }

    /// Whether `(x, y)` lies ahead of the fan's origin, within its opening widened by
    /// `slack_deg` and its range lengthened by `slack_m`.
    fn within(&self, x: f32, y: f32, slack_deg: f32, slack_m: f32) -> bool {
        let dx = x - self.origin_x_m;
        dx > 0.0
            && y.atan2(dx).to_degrees().abs() <= self.half_angle_deg + slack_deg
            && dx.hypot(y) <= self.range_m + slack_m
    }

    /// Whether `reading` rules out an obstacle at robot-frame point `(x, y)`: the point lies
    /// inside the fan and, in some heading's corridor, clearly nearer than the nearest hit.
    pub fn rules_out(&self, reading: &FreeSpace, x: f32, y: f32) -> bool {
        // (Inside the fan every point lies ahead in each corridor it falls in.)
        self.covers(x, y)
            && HEADINGS_DEG.iter().zip(reading).any(|(&deg, &f)| {
                along_corridor(deg, x, y).is_some_and(|along| along < f - RULE_OUT_MARGIN_M)
            })
    }

    /// Points the fan could have hit that agree with `reading` (what the obstacle memory
    /// stores of it, [`crate::memory::ObstacleMemory::observe_range`]). The wire carries only
    /// the seven corridor distances, not where across its corridor each hit lay; for each
    /// heading that hit something (below the reach less a centimetre), this tries points
    /// across that corridor at the reading's distance, 5 cm apart, inside the fan (half a
    /// degree of slack at its edge), and keeps the one that agrees with the readings of the
    /// other corridors it falls in (it lies no nearer than their reading: a point that lowered
    /// another heading would be an obstacle the reading says is not there) and explains the
    /// most of them. For a single hit the kept points lie within a few centimetres of it.
    pub fn hit_points(&self, reading: &FreeSpace) -> heapless::Vec<(f32, f32), 7> {
        let half = CORRIDOR_WIDTH_M as f32 / 2.0;
        let mut out = heapless::Vec::new();
        for (&f, &deg) in reading.iter().zip(HEADINGS_DEG.iter()) {
            if !(f.is_finite() && f < self.max_reading_m() - 0.01) {
                continue;
            }
            let (s, c) = (deg as f32).to_radians().sin_cos();
            // (the ranking key below, the point)
            type Ranked = ((bool, u32, f32, f32), (f32, f32));
            let mut best: Option<Ranked> = None;
            for k in -6i32..=6 {
                let l = k as f32 / 6.0 * (half - 0.005);
                let (x, y) = (f * c - l * s, f * s + l * c);
                if !self.within(x, y, 0.5, 0.01) {
                    continue;
                }
                // How much nearer than a corridor's reading the point lies (the worst over the
                // corridors it falls in), and how many readings it explains (within 3 cm).
                let (mut violation, mut explains) = (0.0f32, 0u32);
                for (&d2, &f2) in HEADINGS_DEG.iter().zip(reading) {
                    if let Some(along) = along_corridor(d2, x, y) {
                        violation = violation.max(f2 - along);
                        explains += u32::from((f2 - along).abs() < 0.03);
                    }
                }
                // Best: agrees with every reading (within 2 cm), then explains the most of
                // them (a single obstacle is the nearest hit of every corridor it lies in),
                // then the least disagreement, then nearest the corridor's centre line.
                let key = (violation > 0.02, u32::MAX - explains, violation, l.abs());
                if best.as_ref().is_none_or(|(k, _)| key < *k) {
                    best = Some((key, (x, y)));
                }
            }
            if let Some((_, p)) = best {
                let _ = out.push(p);
            }
        }
        out
    }

    /// The reading from hit points: per heading, the distance along it to the nearest of the
    /// robot-frame points `(x, y)` inside its corridor (as the obstacle memory measures it),
    /// capped at [`Fan::max_reading_m`].
    pub fn reading(&self, hits: impl IntoIterator<Item = (f32, f32)>) -> FreeSpace {
        let mut f = [self.max_reading_m(); 7];
        for (x, y) in hits {
            crate::memory::corridor_min(&mut f, x, y);
        }
        f
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hit_points_put_a_single_hit_back_where_it_was() {
        let fan = Fan::PEPPER;
        for hit in [
            (0.35, 0.0),
            (0.42, 0.1),
            (0.7, -0.25),
            (0.3, 0.12),
            (1.2, 0.4),
        ] {
            let reading = fan.reading([hit]);
            let points = fan.hit_points(&reading);
            let hit_headings = reading.iter().filter(|&&f| f < fan.max_reading_m()).count();
            assert_eq!(points.len(), hit_headings, "{hit:?}: {reading:?}");
            assert!(!points.is_empty(), "{hit:?}");
            for &(x, y) in &points {
                let off = (x - hit.0).hypot(y - hit.1);
                assert!(
                    off < 0.06,
                    "{hit:?}: point ({x:.3}, {y:.3}) is {off:.3} m off"
                );
            }
            // Read back, the points give the reading again, to the lateral step's precision.
            let again = fan.reading(points.iter().copied());
            for (a, b) in again.iter().zip(&reading) {
                assert!(
                    (a - b).abs() < 0.04,
                    "{hit:?}: {again:?} against {reading:?}"
                );
            }
        }
        // Nothing hit: no points, whether the reach is the fan's or the bridge's 1556 mm.
        assert!(fan.hit_points(&fan.reading([])).is_empty());
        assert!(fan.hit_points(&[1.556; 7]).is_empty());
        // A wall 0.8 m ahead, across the fan: no point nearer than the reading of any corridor it lies in.
        let wall: Vec<(f32, f32)> = (-8..=8).map(|k| (0.8, k as f32 * 0.05)).collect();
        let reading = fan.reading(wall.iter().copied());
        let again = fan.reading(fan.hit_points(&reading).iter().copied());
        for (a, b) in again.iter().zip(&reading) {
            assert!(*a > b - 0.04, "{again:?} against {reading:?}");
        }
    }

    #[test]
    fn the_fan_covers_the_corridor_edges_only_away_from_the_robot() {
        let f = Fan::PEPPER;
        assert!(f.covers(0.4, 0.0));
        // The corridor's edge 0.4 m ahead is outside the +-30 deg fan, 1 m ahead inside.
        assert!(!f.covers(0.4, 0.28));
        assert!(f.covers(1.0, 0.28));
        // Beyond the range, and behind the origin.
        assert!(!f.covers(1.7, 0.0));
        assert!(!f.covers(0.03, 0.0));
    }

    #[test]
    fn a_reading_is_the_nearest_hit_in_each_corridor() {
        let f = Fan::PEPPER;
        let max = f.max_reading_m();
        assert_eq!(f.reading([]), [max; 7]);
        // A hit beside the straight corridor, 0.9 m ahead and 0.4 m left, is in the +10..+30
        // deg corridors only.
        let r = f.reading([(0.9, 0.4)]);
        assert_eq!(r[..4], [max; 4]);
        assert!(r[4..].iter().all(|&d| d < 1.0), "{r:?}");
        let r = f.reading([(0.9, 0.1)]);
        assert!((r[3] - 0.9).abs() < 1e-6, "{r:?}");
        assert!(f.rules_out(&r, 0.5, 0.0));
        assert!(
            !f.rules_out(&[0.9; 7], 0.87, 0.0),
            "within the margin of a wall's hits"
        );
        assert!(!f.rules_out(&[max; 7], 0.38, 0.2), "outside the fan");
        assert!(!f.rules_out(&[0.3; 7], 0.5, 0.0), "behind the hits");
    }
}
