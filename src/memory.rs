//! Obstacle memory: where the floor ends in each frame's floor mask, kept in the odometry frame,
//! so that obstacles stay known after they leave the camera's view.
//!
//! The camera sees no floor nearer than about 0.8 m (the blind zone at the robot's feet, see
//! [`crate::stereo::freespace`]) and only 30 degrees to each side. Everything the robot walks into
//! was, however, in view while it approached. This module keeps it:
//!
//! - [`BoundaryFinder`] reads a floor mask (255 floor) in [`BOUNDARY_RAYS`] evenly spaced
//!   columns. Scanning each column up from the bottom row, the floor ends at the first run of at
//!   least `min_run` non-floor pixels: the floor point just below that run is the foot of an
//!   obstacle ([`RayEnd::Obstacle`]). When the bottom row itself is not floor, the obstacle's foot
//!   is somewhere in the blind zone ([`RayEnd::Hidden`]); when the floor reaches `range_m`, the
//!   column is free ([`RayEnd::Open`]). This is the classic free-space boundary of a floor mask;
//!   it needs no texture, unlike stereo.
//! - [`ObstacleMemory`] keeps the obstacle feet of past frames as points in the odometry frame (the
//!   dead-reckoned pose of the moves the robot reported done). Each new frame removes the points
//!   where it sees floor (a moved chair, an earlier mistake of the mask) and adds its own. The free
//!   distance per heading ([`ObstacleMemory::free_space`]) has the simulator's definition
//!   ([`crate::nav`]): how far a [`CORRIDOR_WIDTH_M`]-wide corridor centred on the robot extends
//!   before it meets a remembered point; it covers the blind zone and the sides the camera cannot
//!   see.
//! - Obstacles that **stereo** saw nearer than `stereo_range_m` (1.2 m) are stored too, one point
//!   per heading on the corridor's centre line ([`ObstacleMemory::observe_stereo`]): a table top
//!   or anything else over visible floor leaves no foot in the mask. Such a point is cleared
//!   like the others while the floor under it is in view, and stereo stores it again as long as
//!   it sees the obstacle; what it is for is the moment after a turn away, when the obstacle is
//!   beside the robot and out of view. `navcam sim drive --policy agent --worlds 50`, seeds
//!   1000 / 7000 / 31337, total distance and collisions: without stereo points 2538 m, 6; with
//!   them up to 0.7 m (two seeds) 1613 m, 4 (without, same two: 1659 m, 5); up to 1.2 m (the
//!   default) 1933 m, 2. The robot walks less (it turns away more often) and collides a third
//!   as often. The collision that motivated it (seed 7000, world 24) was a straight step after
//!   a 30 deg turn away from an obstacle stereo had stopped for, 0.44 m ahead.
//!
//! Hidden feet are stored `hidden_margin_m` (0.45 m) nearer than the nearest floor the camera
//! sees (0.83 m on the default rig), since the obstacle may stand anywhere in front of it: at
//! about 0.38 m they are inside the decider's stop distance, so something that fills the bottom
//! of the view stops the robot instead of being approached. (With a 0.3 m margin, steps shortened
//! to end 0.35 m before such a foot still touched the obstacle: `navcam sim drive --policy agent
//! --worlds 50 --seed 1000` had 13 collisions, with 0.45 m it has 2.) Placed so near, a foot
//! seen at a bottom corner of the frame falls inside the straight corridor, so an obstacle beside
//! the path stops the robot: of test-v2's 500 Straight samples, `navcam eval --pipeline agent`
//! reads 66 as an obstacle stop, 58 of them with ground truth covering part of the bottom row.
//! Stop 32 tried placing hidden feet where stereo measured what covers the column (the nearest
//! matched point of its bottom rows, less 0.1-0.15 m, clamped between this foot and the visible
//! floor): 22 such stops were left, agent accuracy on test-v2 rose from 81.80 % to 82.35 /
//! 82.40 % (two variants), but closed loop (seeds 1000 / 7000 / 31337 / 4242, 50 worlds each)
//! gave 9 collisions in 3,096-3,111 m against 5 in 2,943 m, so it was not kept. Stop 34 tried
//! letting the memory explain a hidden foot: where a remembered foot lay on the column's ground
//! line (within 5 cm) nearer than the floor the column could show, (A) no hidden foot was
//! stored, or (B) it was stored 0.25 m nearer than that remembered foot when that was farther
//! than the default placement. The same four closed-loop runs: A 3,065 m with 5 collisions, B
//! 2,944 m with 7. Three of those collisions (A: seed 4242 world 20; B: seed 4242 worlds 38 and
//! 44) came right after a frame whose explained feet let through a step that the default
//! placement would have stopped: the obstacle reached nearer than its foot as seen from
//! farther away (a corner, an overhang), inside the corridor's 6 cm margin beyond Pepper's
//! footprint. Not kept. Hidden feet are marked as such ([`MemPoint::hidden`]), so that
//! the robot's own front range reading can drop the ones it sees through
//! ([`ObstacleMemory::rule_out_hidden`], [`crate::range`]; off by default, `[decide]
//! front_range_clears_hidden`: the low fan passes under seats and table tops that cover the
//! bottom of the view, and in closed loop it gave more distance and more collisions). Points
//! farther than `radius_m` from the robot are forgotten (dead reckoning drifts). Everything is
//! fixed-size: nothing is allocated per frame.

use crate::image::Gray;
use crate::nav::{CORRIDOR_WIDTH_M, FREE_CAP_M, FreeSpace, HEADINGS_DEG};
use crate::range::Fan;
use crate::rig::Rig;

/// Mask columns read per frame.
pub const BOUNDARY_RAYS: usize = 64;
/// Most points the memory holds.
pub const MAX_POINTS: usize = 1024;

/// How a column's floor ends.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum RayEnd {
    /// The floor reaches the range limit (or the horizon).
    #[default]
    Open,
    /// The floor ends at an obstacle's foot.
    Obstacle,
    /// Not even the nearest visible floor is floor: the foot is in the blind zone.
    Hidden,
}

/// One mask column's floor boundary.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Ray {
    /// Image row of the floor's end: rows below it (greater `v`) were seen as floor.
    pub end_v: f32,
    /// Robot-frame floor point where the floor ends (m, x forward, y left); for `Open`, the
    /// farthest floor point checked.
    pub x: f32,
    pub y: f32,
    pub end: RayEnd,
}

/// The floor boundary of one frame's mask.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FloorBoundary {
    pub rays: [Ray; BOUNDARY_RAYS],
}

impl Default for FloorBoundary {
    fn default() -> Self {
        FloorBoundary {
            rays: [Ray::default(); BOUNDARY_RAYS],
        }
    }
}

impl FloorBoundary {
    /// Free distance per heading over this frame's rays alone (the visible part of each
    /// corridor), with [`ObstacleMemory::free_space`]'s definition.
    pub fn free_space(&self) -> FreeSpace {
        let mut f = [FREE_CAP_M as f32; 7];
        for r in self.rays.iter().filter(|r| r.end != RayEnd::Open) {
            corridor_min(&mut f, r.x, r.y);
        }
        f
    }
}

/// Settings of the boundary finder and the memory.
#[derive(Clone, Debug, PartialEq)]
pub struct MemoryParams {
    /// Least run of non-floor pixels (in a column) that ends the floor (px).
    pub min_run: usize,
    /// Farthest floor distance looked at (m).
    pub range_m: f32,
    /// Points farther than this from the robot are forgotten (m).
    pub radius_m: f32,
    /// How much nearer than the nearest visible floor a hidden foot is stored (m).
    pub hidden_margin_m: f32,
    /// A new point this close to a remembered one is not stored again (m).
    pub merge_m: f32,
    /// Stereo-seen obstacles nearer than this are remembered too (m; 0 = none).
    pub stereo_range_m: f32,
}

impl Default for MemoryParams {
    fn default() -> Self {
        MemoryParams {
            min_run: 4,
            range_m: 2.5,
            radius_m: 3.0,
            hidden_margin_m: 0.45,
            merge_m: 0.04,
            stereo_range_m: 1.2,
        }
    }
}

/// Reads the floor boundary of masks of one rig's size.
#[derive(Clone, Debug)]
pub struct BoundaryFinder {
    rig: Rig,
    params: MemoryParams,
    /// Per ray: the column and the topmost row within range.
    cols: [u16; BOUNDARY_RAYS],
    top: [u16; BOUNDARY_RAYS],
}

impl BoundaryFinder {
    pub fn new(rig: &Rig, params: MemoryParams) -> Self {
        let w = rig.width.max(1) as usize;
        let mut cols = [0u16; BOUNDARY_RAYS];
        let mut top = [0u16; BOUNDARY_RAYS];
        for i in 0..BOUNDARY_RAYS {
            let u = ((2 * i + 1) * w / (2 * BOUNDARY_RAYS)).min(w - 1);
            cols[i] = u as u16;
            top[i] = column_top(rig, u, params.range_m);
        }
        BoundaryFinder {
            rig: rig.clone(),
            params,
            cols,
            top,
        }
    }

    pub fn params(&self) -> &MemoryParams {
        &self.params
    }

    /// The floor boundary of `mask` (255 = floor; any non-zero counts as floor). A mask of
    /// another size than the rig's gives `None`.
    pub fn find(&self, mask: &Gray) -> Option<FloorBoundary> {
        let (w, h) = (self.rig.width as usize, self.rig.height as usize);
        if mask.size() != (w, h) || h == 0 {
            return None;
        }
        let data = mask.data();
        let mut b = FloorBoundary::default();
        for (i, ray) in b.rays.iter_mut().enumerate() {
            let u = self.cols[i] as usize;
            let (kind, foot_v) = column_end(data, w, h, u, self.top[i], self.params.min_run);
            let (mut x, mut y) = self
                .rig
                .floor_point(u as f64 + 0.5, foot_v)
                .unwrap_or((self.params.range_m as f64, 0.0));
            if kind == RayEnd::Hidden {
                let r = (x * x + y * y).sqrt().max(1e-6);
                let k = ((r - self.params.hidden_margin_m as f64) / r).max(0.0);
                x *= k;
                y *= k;
            }
            *ray = Ray {
                end_v: match kind {
                    RayEnd::Hidden => h as f32,
                    _ => foot_v as f32,
                },
                x: x as f32,
                y: y as f32,
                end: kind,
            };
        }
        Some(b)
    }
}

/// The topmost row of column `u` whose floor point lies within `range_m` of the robot (rows
/// above it look farther).
pub(crate) fn column_top(rig: &Rig, u: usize, range_m: f32) -> u16 {
    let mut t = rig.height.max(1) as usize - 1;
    while t > 0 {
        match rig.floor_point(u as f64 + 0.5, t as f64 - 0.5) {
            Some((x, y)) if (x * x + y * y).sqrt() <= range_m as f64 => t -= 1,
            _ => break,
        }
    }
    t as u16
}

/// How column `u` of a `w` x `h` mask (`data`, 0 = not floor) ends, scanning up from the bottom
/// row to row `top`: at the first run of `min_run` non-floor pixels. Returns the kind of end
/// and the image row of the obstacle's foot (the floor's far edge): the bottom edge for
/// [`RayEnd::Hidden`], `top` for [`RayEnd::Open`].
pub(crate) fn column_end(
    data: &[u8],
    w: usize,
    h: usize,
    u: usize,
    top: u16,
    min_run: usize,
) -> (RayEnd, f64) {
    let top = top as usize;
    let mut run = 0usize;
    let mut v = h;
    while v > top {
        v -= 1;
        if data[v * w + u] == 0 {
            run += 1;
            if run >= min_run.max(1) {
                let bottom = v + run - 1; // the run's bottom row
                return if bottom + 1 >= h {
                    (RayEnd::Hidden, h as f64 - 0.5)
                } else {
                    (RayEnd::Obstacle, bottom as f64 + 1.0)
                };
            }
        } else {
            run = 0;
        }
    }
    (RayEnd::Open, top as f64)
}

/// Robot pose in the odometry frame: `(x, y, yaw)`, metres and radians.
pub type Pose = (f32, f32, f32);

/// Obstacle feet seen in past frames, in the odometry frame.
#[derive(Clone, Debug)]
pub struct ObstacleMemory {
    rig: Rig,
    params: MemoryParams,
    points: heapless::Vec<MemPoint, MAX_POINTS>,
}

/// A remembered obstacle point in the odometry frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MemPoint {
    pub x: f32,
    pub y: f32,
    /// Only a hidden foot ([`RayEnd::Hidden`]): placed by assumption, never seen.
    pub hidden: bool,
}

impl ObstacleMemory {
    pub fn new(rig: &Rig, params: MemoryParams) -> Self {
        ObstacleMemory {
            rig: rig.clone(),
            params,
            points: heapless::Vec::new(),
        }
    }

    /// Points remembered (odometry frame).
    pub fn points(&self) -> &[MemPoint] {
        &self.points
    }

    /// Forgets everything.
    pub fn clear(&mut self) {
        self.points.clear();
    }

    /// Takes in one frame's boundary, seen from `pose`: forgets far points and points where
    /// the frame sees floor, then stores the frame's obstacle feet.
    pub fn observe(&mut self, pose: Pose, b: &FloorBoundary) {
        let (w, h) = (self.rig.width as f64, self.rig.height as f64);
        let radius2 = self.params.radius_m * self.params.radius_m;
        let rig = &self.rig;
        self.points.retain(|p| {
            let (x, y) = to_robot(pose, (p.x, p.y));
            if x * x + y * y > radius2 {
                return false;
            }
            let Some((u, v, _)) = rig.project([x as f64, y as f64, 0.0]) else {
                return true;
            };
            if !(0.0..w).contains(&u) || !(0.0..h).contains(&v) {
                return true;
            }
            let i = ((u / w * BOUNDARY_RAYS as f64) as usize).min(BOUNDARY_RAYS - 1);
            // Seen as floor: below (nearer than) where this column's floor ends.
            (v as f32) < b.rays[i].end_v + 1.0
        });
        for r in b.rays.iter().filter(|r| r.end != RayEnd::Open) {
            self.remember(pose, r.x, r.y, r.end == RayEnd::Hidden);
        }
    }

    /// Stores the obstacles that stereo saw in the same frame as the last
    /// [`ObstacleMemory::observe`], from `pose`: for each heading whose seen-obstacle free
    /// distance `free` is below `stereo_range_m`, a point on the corridor's centre line at that
    /// distance. Stereo sees what the floor mask cannot (a table top over visible floor, whose
    /// points the mask clears again while it is in view: stereo then stores them anew); once
    /// the obstacle is out of view, the point is what keeps the robot from turning 30 degrees
    /// and walking into its side.
    pub fn observe_stereo(&mut self, pose: Pose, free: &FreeSpace) {
        for (&f, &deg) in free.iter().zip(HEADINGS_DEG.iter()) {
            if f < self.params.stereo_range_m {
                let (s, c) = (deg as f32).to_radians().sin_cos();
                self.remember(pose, f * c, f * s, false);
            }
        }
    }

    /// Stores what the robot's front range reading, taken at `pose`, hit: `points`, the
    /// robot-frame points [`crate::range::Fan::hit_points`] makes of it, as seen points. The
    /// reading itself holds only until the robot moves; the points keep what the laser found
    /// at the robot's feet once a turn has taken it out of the fan (a box the cameras never
    /// saw).
    pub fn observe_range(&mut self, pose: Pose, points: &[(f32, f32)]) {
        for &(x, y) in points {
            self.remember(pose, x, y, false);
        }
    }

    /// Stores the robot-frame point `(x, y)` seen from `pose`, unless a remembered point is
    /// within `merge_m` (which then stays hidden only if both are); when full, the point
    /// farthest from the robot makes room.
    fn remember(&mut self, pose: Pose, x: f32, y: f32, hidden: bool) {
        let (c, s) = (pose.2.cos(), pose.2.sin());
        let p = (pose.0 + c * x - s * y, pose.1 + s * x + c * y);
        let m2 = self.params.merge_m * self.params.merge_m;
        if let Some(q) = self
            .points
            .iter_mut()
            .find(|q| (q.x - p.0).powi(2) + (q.y - p.1).powi(2) <= m2)
        {
            q.hidden &= hidden;
            return;
        }
        if self.points.is_full() {
            let far = self
                .points
                .iter()
                .enumerate()
                .map(|(k, q)| {
                    let (x, y) = to_robot(pose, (q.x, q.y));
                    (k, x * x + y * y)
                })
                .max_by(|a, b| a.1.total_cmp(&b.1))
                .map(|(k, _)| k);
            if let Some(k) = far {
                self.points.swap_remove(k);
            }
        }
        let _ = self.points.push(MemPoint {
            x: p.0,
            y: p.1,
            hidden,
        });
    }

    /// Drops the hidden feet that the robot's front range `reading`, taken at `pose`, rules
    /// out ([`Fan::rules_out`]: inside the fan, clearly nearer than the nearest hit of a
    /// corridor they lie in). Returns how many were dropped.
    pub fn rule_out_hidden(&mut self, pose: Pose, fan: &Fan, reading: &FreeSpace) -> usize {
        let before = self.points.len();
        self.points.retain(|p| {
            let (x, y) = to_robot(pose, (p.x, p.y));
            !(p.hidden && fan.rules_out(reading, x, y))
        });
        before - self.points.len()
    }

    /// Free distance per heading from `pose` up to a remembered point (see the module doc).
    pub fn free_space(&self, pose: Pose) -> FreeSpace {
        let mut f = [FREE_CAP_M as f32; 7];
        for p in &self.points {
            let (x, y) = to_robot(pose, (p.x, p.y));
            corridor_min(&mut f, x, y);
        }
        f
    }
}

/// `p` (odometry frame) in the frame of a robot at `pose`.
fn to_robot(pose: Pose, p: (f32, f32)) -> (f32, f32) {
    let (dx, dy) = (p.0 - pose.0, p.1 - pose.1);
    let (c, s) = (pose.2.cos(), pose.2.sin());
    (c * dx + s * dy, -s * dx + c * dy)
}

/// Lowers each heading's free distance to a robot-frame point `(x, y)` inside its corridor.
pub(crate) fn corridor_min(f: &mut FreeSpace, x: f32, y: f32) {
    for (fi, &deg) in f.iter_mut().zip(HEADINGS_DEG.iter()) {
        if let Some(along) = along_corridor(deg, x, y) {
            *fi = fi.min(along);
        }
    }
}

/// The distance along heading `deg` of robot-frame point `(x, y)`, if the point lies ahead
/// inside that heading's [`CORRIDOR_WIDTH_M`]-wide corridor.
pub(crate) fn along_corridor(deg: i32, x: f32, y: f32) -> Option<f32> {
    let (s, c) = (deg as f32).to_radians().sin_cos();
    let along = x * c + y * s;
    let lateral = -x * s + y * c;
    (along > 0.0 && lateral.abs() <= CORRIDOR_WIDTH_M as f32 / 2.0).then_some(along)
}

/// A floor mask as `rig`'s left camera sees a flat floor: 255 where the pixel's floor point
/// `(x, y)` (robot frame) is free, 0 where `blocked(x, y)` or above the horizon (for tests).
#[cfg(test)]
pub(crate) fn test_mask(rig: &Rig, blocked: impl Fn(f64, f64) -> bool) -> Gray {
    let (w, h) = (rig.width as usize, rig.height as usize);
    let mut m = Gray::new(w, h);
    for v in 0..h {
        for u in 0..w {
            let floor = match rig.floor_point(u as f64 + 0.5, v as f64 + 0.5) {
                Some((x, y)) => !blocked(x, y),
                None => false,
            };
            m.set(u, v, if floor { 255 } else { 0 });
        }
    }
    m
}

#[cfg(test)]
mod tests {
    use super::*;

    fn mask(rig: &Rig, blocked: impl Fn(f64, f64) -> bool) -> Gray {
        test_mask(rig, blocked)
    }

    /// A wall across the floor `d` metres ahead (everything beyond it hidden).
    fn wall(d: f64) -> impl Fn(f64, f64) -> bool {
        move |x, _| x >= d
    }

    #[test]
    fn a_wall_ahead_is_found_at_its_distance() {
        let rig = Rig::default();
        let f = BoundaryFinder::new(&rig, MemoryParams::default());
        let b = f.find(&mask(&rig, wall(1.4))).unwrap();
        let free = b.free_space();
        assert!((free[3] - 1.4).abs() < 0.05, "{free:?}");
        assert!(
            b.rays.iter().all(|r| r.end == RayEnd::Obstacle),
            "{:?}",
            b.rays
        );
        // An empty floor is open up to the range.
        let b = f.find(&mask(&rig, |_, _| false)).unwrap();
        assert!(b.rays.iter().all(|r| r.end == RayEnd::Open));
        assert_eq!(b.free_space(), [FREE_CAP_M as f32; 7]);
        // Wrong size: no boundary.
        assert!(f.find(&Gray::new(10, 10)).is_none());
    }

    #[test]
    fn specks_do_not_end_the_floor_and_a_hidden_foot_is_near() {
        let rig = Rig::default();
        let f = BoundaryFinder::new(&rig, MemoryParams::default());
        let mut m = mask(&rig, |_, _| false);
        // A two-pixel speck in every column.
        for u in 0..m.width() {
            m.set(u, 200, 0);
            m.set(u, 201, 0);
        }
        let b = f.find(&m).unwrap();
        assert!(b.rays.iter().all(|r| r.end == RayEnd::Open));
        // A wall in the blind zone covers the whole view.
        let b = f.find(&mask(&rig, |_, _| true)).unwrap();
        assert!(b.rays.iter().all(|r| r.end == RayEnd::Hidden));
        let free = b.free_space();
        assert!(free[3] < 0.5, "inside the stop distance: {free:?}");
    }

    #[test]
    fn a_range_reading_drops_only_the_hidden_feet_it_sees_through() {
        let rig = Rig::default();
        let f = BoundaryFinder::new(&rig, MemoryParams::default());
        let mut mem = ObstacleMemory::new(&rig, MemoryParams::default());
        let pose = (0.0, 0.0, 0.0);
        // A box seen on visible floor 1.2 m ahead, then (a step later) the bottom of the
        // middle columns covered: hidden feet about 0.38 m ahead.
        mem.observe(
            pose,
            &f.find(&mask(&rig, |x, y| (1.2..1.5).contains(&x) && y.abs() < 0.2))
                .unwrap(),
        );
        let seen = mem.points().len();
        assert!(seen > 0 && mem.points().iter().all(|p| !p.hidden));
        let covered = f
            .find(&mask(&rig, |x, y| x < 0.95 && y.abs() < 0.15))
            .unwrap();
        mem.observe(pose, &covered);
        let hidden = mem.points().iter().filter(|p| p.hidden).count();
        assert!(hidden > 0, "{:?}", mem.points());
        // The box is a wall to the laser 1.2 m ahead: the hidden feet go, the box's feet stay.
        let fan = Fan::PEPPER;
        assert_eq!(
            mem.rule_out_hidden(pose, &fan, &fan.reading([(0.45, 0.0)])),
            0,
            "a near hit rules out nothing"
        );
        assert_eq!(
            mem.rule_out_hidden(pose, &fan, &fan.reading([(1.2, 0.0)])),
            hidden
        );
        assert!(mem.points().iter().all(|p| !p.hidden) && !mem.points().is_empty());
        assert!((mem.free_space(pose)[3] - 1.2).abs() < 0.05);
        // Something beside the path covers a bottom corner: its hidden feet land at the
        // corridor's edge near the robot, where the fan does not look, and stay.
        let corner = f.find(&mask(&rig, |x, y| x < 0.95 && y > 0.3)).unwrap();
        mem.clear();
        mem.observe(pose, &corner);
        let n = mem.points().len();
        let in_corridor = |p: &MemPoint| p.y.abs() <= CORRIDOR_WIDTH_M as f32 / 2.0;
        assert!(mem.points().iter().any(in_corridor), "{:?}", mem.points());
        mem.rule_out_hidden(pose, &fan, &[fan.max_reading_m(); 7]);
        assert!(mem.points().iter().any(in_corridor), "{:?}", mem.points());
        assert!(mem.points().len() <= n);
        assert!(
            mem.points()
                .iter()
                .all(|p| !p.hidden || !fan.rules_out(&[fan.max_reading_m(); 7], p.x, p.y))
        );
    }

    #[test]
    fn memory_keeps_an_obstacle_in_the_blind_zone_and_forgets_what_is_seen_free() {
        let rig = Rig::default();
        let f = BoundaryFinder::new(&rig, MemoryParams::default());
        let mut mem = ObstacleMemory::new(&rig, MemoryParams::default());
        // A low box 1.2 m ahead, 0.4 m wide, seen from the start.
        let boxed = |x: f64, y: f64| (1.2..1.5).contains(&x) && y.abs() < 0.2;
        mem.observe((0.0, 0.0, 0.0), &f.find(&mask(&rig, boxed)).unwrap());
        let f0 = mem.free_space((0.0, 0.0, 0.0));
        assert!((f0[3] - 1.2).abs() < 0.05, "{f0:?}");
        // After walking 0.8 m the box's foot is 0.4 m ahead, inside the blind zone, so the
        // camera shows free floor from 0.8 m on (a low box does not reach into the view).
        let pose = (0.8, 0.0, 0.0);
        let seen = |x: f64, y: f64| boxed(x + 0.8, y);
        mem.observe(pose, &f.find(&mask(&rig, seen)).unwrap());
        let f1 = mem.free_space(pose);
        assert!((f1[3] - 0.4).abs() < 0.05, "{f1:?}");
        // Sideways headings miss it once turned away: 90 degrees left it is behind the side.
        let f2 = mem.free_space((0.8, 0.0, std::f32::consts::FRAC_PI_2));
        assert_eq!(f2[3], FREE_CAP_M as f32, "{f2:?}");
        // Back at the start, facing it, with the box gone: the floor is seen where it was.
        mem.observe((0.0, 0.0, 0.0), &f.find(&mask(&rig, |_, _| false)).unwrap());
        assert_eq!(mem.free_space((0.0, 0.0, 0.0)), [FREE_CAP_M as f32; 7]);
        assert!(mem.points().is_empty(), "{:?}", mem.points());
    }

    #[test]
    fn far_points_are_forgotten_and_the_memory_stays_bounded() {
        let rig = Rig::default();
        let f = BoundaryFinder::new(&rig, MemoryParams::default());
        let mut mem = ObstacleMemory::new(&rig, MemoryParams::default());
        let b = f.find(&mask(&rig, wall(1.0))).unwrap();
        mem.observe((0.0, 0.0, 0.0), &b);
        assert!(!mem.points().is_empty());
        // Walk 5 m away (backwards, looking at nothing new): everything is beyond the radius.
        mem.observe((-5.0, 0.0, 0.0), &FloorBoundary::default());
        assert!(mem.points().is_empty());
        // Many frames from many poses never overflow.
        for k in 0..200 {
            let a = k as f32 * 0.37;
            mem.observe((a.cos() * 0.5, a.sin() * 0.5, a), &b);
        }
        assert!(mem.points().len() <= MAX_POINTS);
    }
}
