//! The direction from a floor mask's geometry, with no network: the label rule
//! ([`crate::nav::label_from_free`]) applied to the free distances the mask shows.
//!
//! On a known rig every floor pixel is a point of the floor plane. Scanning **every column** of
//! the mask up from the bottom row, the floor ends at the first run of `min_run` non-floor
//! pixels; the floor point just below that run is an obstacle's foot, and each foot lowers the
//! free distance of the headings whose corridor ([`crate::nav::CORRIDOR_WIDTH_M`] wide) holds it (the
//! simulator's definition of `f(theta)`, [`crate::nav`]). A column whose bottom row is not
//! floor has its foot somewhere in the blind zone under the view; it is put at the nearest
//! floor the column could show (0.83 m ahead on the default rig, under the 1 m Blocked bound, so
//! it blocks its corridors). A column whose floor reaches `range_m` stops nothing. This is the
//! boundary scan of [`crate::memory::BoundaryFinder`] (the agent's obstacle memory, 64 columns)
//! at full width.
//!
//! What the mask cannot show stays unknown and is taken as free: obstacles in the blind zone too
//! low to reach into the view, and the outer half of the +-30 deg corridors, which lies outside
//! the 61 deg field of view. On 2,000 ground-truth masks of fresh simulator worlds this rule
//! scores about 90 % against the network's 87 % (`models/README.md`, "Geometry"); the two fail
//! on different samples: the rule on what is out of view, the network near the thresholds.
//!
//! [`MaskGeometry`] plans its per-column row limits once per mask size (the rig scaled to the
//! mask); a mask of the planned size is read with no allocation.

use crate::image::Gray;
use crate::memory::{RayEnd, column_end, column_top, corridor_min};
use crate::nav::{FREE_CAP_M, FreeSpace, Label, label_from_free};
use crate::rig::Rig;

/// Settings of [`MaskGeometry`].
#[derive(Clone, Debug, PartialEq)]
pub struct GeometryParams {
    /// Least run of non-floor pixels (in a column) that ends the floor (px at 240 rows; scaled
    /// with the mask's height).
    pub min_run: usize,
    /// Farthest floor distance looked at (m); beyond [`FREE_CAP_M`] it changes nothing.
    pub range_m: f32,
}

impl Default for GeometryParams {
    /// `min_run` 2: ground-truth masks are clean (2,000 masks of fresh worlds: 90.05 % with 1 or
    /// 2, 89.65 % with 6); `range_m` 2.5.
    fn default() -> Self {
        GeometryParams {
            min_run: 2,
            range_m: 2.5,
        }
    }
}

/// Free distances and the label read from a floor mask's geometry (see the module doc).
#[derive(Clone, Debug)]
pub struct MaskGeometry {
    /// The rig as configured.
    base: Rig,
    params: GeometryParams,
    /// `base` scaled to the last mask's size.
    rig: Rig,
    /// Per column of `rig`: the topmost row within `range_m`.
    top: Vec<u16>,
    /// `min_run` at `rig`'s height.
    min_run: usize,
}

impl MaskGeometry {
    /// Plans for masks of `rig`'s size (other sizes are planned when they come).
    pub fn new(rig: &Rig, params: GeometryParams) -> MaskGeometry {
        let mut g = MaskGeometry {
            base: rig.clone(),
            params,
            rig: rig.clone(),
            top: Vec::new(),
            min_run: 1,
        };
        g.plan(rig.width as usize, rig.height as usize);
        g
    }

    fn plan(&mut self, w: usize, h: usize) {
        self.rig = self.base.scaled_to(w as u32, h as u32);
        self.top = (0..w)
            .map(|u| column_top(&self.rig, u, self.params.range_m))
            .collect();
        self.min_run = (self.params.min_run * h).div_ceil(240).max(1);
    }

    /// The free distance per heading that `mask` (non-zero = floor) shows, capped at
    /// [`FREE_CAP_M`]. An empty mask shows nothing: every heading is 0.
    pub fn free_space(&mut self, mask: &Gray) -> FreeSpace {
        let (w, h) = mask.size();
        if w == 0 || h == 0 {
            return [0.0; 7];
        }
        if (w, h) != (self.rig.width as usize, self.rig.height as usize) {
            self.plan(w, h);
        }
        let data = mask.data();
        let mut f = [FREE_CAP_M as f32; 7];
        for u in 0..w {
            let (end, foot_v) = column_end(data, w, h, u, self.top[u], self.min_run);
            if end == RayEnd::Open {
                continue;
            }
            if let Some((x, y)) = self.rig.floor_point(u as f64 + 0.5, foot_v) {
                corridor_min(&mut f, x as f32, y as f32);
            }
        }
        f
    }

    /// The label of `mask` by the label rule, and the free distances it was decided from.
    pub fn classify(&mut self, mask: &Gray) -> (Label, FreeSpace) {
        let f = self.free_space(mask);
        (label_from_free(&f), f)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::memory::test_mask;
    use crate::nav::CORRIDOR_WIDTH_M;

    fn geometry(rig: &Rig) -> MaskGeometry {
        MaskGeometry::new(rig, GeometryParams::default())
    }

    #[test]
    fn open_floor_is_straight_at_the_cap() {
        let rig = Rig::default();
        let (label, f) = geometry(&rig).classify(&test_mask(&rig, |_, _| false));
        assert_eq!(label, Label::Straight);
        assert!(f.iter().all(|&v| v == FREE_CAP_M as f32), "{f:?}");
    }

    #[test]
    fn a_wall_ahead_is_measured_where_it_stands() {
        // A wall across the room 1.2 m ahead: every heading ends on it, at 1.2 / cos(theta)
        // along the corridor's centre line, less where the corridor's near edge meets it first.
        let rig = Rig::default();
        let (label, f) = geometry(&rig).classify(&test_mask(&rig, |x, _| x >= 1.2));
        let h = CORRIDOR_WIDTH_M as f32 / 2.0;
        for (i, &deg) in crate::nav::HEADINGS_DEG.iter().enumerate() {
            let t = (deg as f32).to_radians();
            let want = (1.2 - h * t.sin().abs()) / t.cos();
            assert!(
                (f[i] - want).abs() < 0.04,
                "heading {deg}: {} vs {want}",
                f[i]
            );
        }
        // f(0) = 1.2 < 1.5, the sides are longer: a turn; a tie of the two sides goes left.
        assert_eq!(label, Label::Left);
    }

    #[test]
    fn an_obstacle_on_one_side_turns_away_from_it() {
        // A box 1.0..1.4 m ahead, 0.1..0.6 m to the right: the straight corridor and the
        // right-hand ones end on it, the left ones stay open.
        let rig = Rig::default();
        let mask = test_mask(&rig, |x, y| {
            (1.0..1.4).contains(&x) && (-0.6..-0.1).contains(&y)
        });
        let (label, f) = geometry(&rig).classify(&mask);
        assert!((f[3] - 1.0).abs() < 0.04, "{f:?}");
        assert_eq!(label, Label::Left, "{f:?}");
        let mirrored = test_mask(&rig, |x, y| {
            (1.0..1.4).contains(&x) && (0.1..0.6).contains(&y)
        });
        assert_eq!(geometry(&rig).classify(&mirrored).0, Label::Right);
    }

    #[test]
    fn no_floor_in_view_is_blocked() {
        let rig = Rig::default();
        let (label, f) = geometry(&rig).classify(&test_mask(&rig, |_, _| true));
        assert_eq!(label, Label::Blocked);
        assert!(f.iter().all(|&v| v < 1.0), "{f:?}");
        // An empty mask says nothing either.
        assert_eq!(geometry(&rig).free_space(&Gray::new(0, 0)), [0.0; 7]);
    }

    #[test]
    fn masks_of_another_size_are_read_with_the_rig_scaled() {
        // The same scene at 640x480 gives the same distances (within a pixel's worth).
        let rig = Rig::default();
        let big = rig.scaled_to(640, 480);
        let blocked = |x: f64, y: f64| (1.0..1.4).contains(&x) && (-0.6..-0.1).contains(&y);
        let mut g = geometry(&rig);
        let small = g.free_space(&test_mask(&rig, blocked));
        let large = g.free_space(&test_mask(&big, blocked));
        for i in 0..7 {
            assert!((small[i] - large[i]).abs() < 0.03, "{small:?} vs {large:?}");
        }
    }
}
