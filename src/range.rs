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
        let dx = x - self.origin_x_m;
        if dx <= 0.0 {
            return false;
        }
        let angle = y.atan2(dx).to_degrees().abs();
        angle <= self.half_angle_deg - 1.0 && dx.hypot(y) <= self.range_m
    }

    /// Whether `reading` rules out an obstacle at robot-frame point `(x, y)`: the point lies
    /// inside the fan and, in some heading's corridor, clearly nearer than the nearest hit.
    pub fn rules_out(&self, reading: &FreeSpace, x: f32, y: f32) -> bool {
        let half = CORRIDOR_WIDTH_M as f32 / 2.0;
        self.covers(x, y)
            && HEADINGS_DEG.iter().zip(reading).any(|(&deg, &f)| {
                let (s, c) = (deg as f32).to_radians().sin_cos();
                let (along, lateral) = (x * c + y * s, -x * s + y * c);
                lateral.abs() <= half && along < f - RULE_OUT_MARGIN_M
            })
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
