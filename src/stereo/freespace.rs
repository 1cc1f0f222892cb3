//! Free distance per heading from disparity, with the simulator's definition
//! ([`crate::nav`]): how far a [`CORRIDOR_WIDTH_M`]-wide corridor centred on the robot and pointing
//! along heading `theta` extends before it touches an obstacle, capped at [`FREE_CAP_M`]; and the
//! distance to the nearest obstacle in the robot's path (the `theta = 0` corridor, uncapped).
//!
//! Every pixel with a disparity becomes a robot-frame point through the fitted floor
//! ([`FloorFit::robot_point`]). It is an **obstacle** when it stands above the floor by more
//! than `max(min_height_m, 3 sigma)` (sigma: the height noise implied by the disparity noise at
//! that depth) and below `max_height_m` (what the robot could pass under). Obstacle points are
//! binned along each corridor in `bin_m` steps; the free distance is the near edge of the first
//! bin whose count of obstacle points reaches what a small real obstacle would give there
//! (`min_area_m2` of surface seen at that distance, at least `min_points`): scattered
//! mismatches do not stop the robot; the result is rounded down to the bin, never up. Only
//! really matched pixels count (hole-filled ones do not: filling a blank wall from the floor
//! below it would invent obstacles).
//!
//! **Two distances.** The one up to the first seen obstacle ([`FreeSpaceEstimator::seen_obstacles`],
//! the simulator's f(theta)) and the one that is **known free**, which [`FreeSpaceEstimator::compute`]
//! returns. The second also ends where the floor stops being seen (below), at 0 when an
//! obstacle runs off the bottom of the image, and where obstacle points summed over
//! `obstacle_window_m` (20 cm) would stop the robot: a surface seen at a grazing angle, such as
//! a wall just clipping the corridor's edge, spreads its points thinly along the corridor, and
//! bin by bin it would be found only well behind where it begins.
//!
//! **Floor evidence.** Free space must be seen, not assumed: the corridor is walked in
//! `evidence_window_m` stretches, and the first stretch where, in any of six lateral strips,
//! the camera should see the floor (the nominal rig's floor pixels there that the right camera
//! sees too, counted once at construction) but matched less than `min_floor_seen` of them as
//! floor ends the free distance. A blank wall (no matches at all) or anything else that hides
//! the floor is thus not taken for open space; a floor too plain to match gives short, safe
//! distances. When not even the nearest floor the camera can see (at
//! the blind zone's edge) shows up, an obstacle may stand anywhere in the blind zone in front of
//! it, and the free distance is 0: the robot has to turn or look again.
//!
//! **Floor ends.** The floor evidence judges shares of strips 10 cm wide, so a plain wall at a
//! grazing angle that clips the corridor's edge by a few centimetres, leaving most of the edge
//! strip's floor in view, passes it, and a plain surface gives no obstacle points either. So each
//! image column is also scanned up from the bottom for where its floor ends: the lowest floor
//! pixel with (almost) no floor in the `floor_end_rows` pixels above it, as under a blank face.
//! That pixel may be a baseboard's top edge (floor-like disparity within the noise), so the
//! wall's foot is placed on its ray `floor_end_lift_m` above the floor, nearer than its floor
//! projection; where `floor_end_min_cols` such feet fall within one `obstacle_window_m` of a
//! corridor, what is known free ends at the first ([`FreeSpaceParams::floor_end_rows`]).
//!
//! **What the camera cannot see.** The default rig sees the floor only from about 0.8 m ahead
//! (its lowest ray, 48.8 deg below the horizon from 0.95 m) and 30.5 deg to each side. Nothing is
//! assumed about the unseen floor: no points, no obstacle. This blind zone at the robot's feet is
//! treated as free, because the robot looked at it from farther away before driving into it
//! (moves are at most 1 m); [`FreeSpaceEstimator::visible_from_m`] says where sight begins so
//! the decision stage can limit a step to what was seen. Obstacles in the blind zone that are tall
//! enough to reach into the view are seen at their true distance (their points' x). Where an
//! obstacle's points reach the bottom edge of the image its nearer part may be hidden below it,
//! anywhere in the blind zone: the seen-obstacle distance ([`FreeSpaceEstimator::seen_obstacles`])
//! is then clamped to the blind-zone edge, and the free distance (which must be known free) is 0.
//! On fresh simulator worlds this cut the nearest obstacle's overestimates (> 0.2 m, obstacle
//! within 1.5 m) from 14 of 55 frames to 4 (`cargo bench --bench stereo_sim`). Neighbouring
//! corridors (10 deg apart, 0.6 m wide) overlap throughout the blind zone, so such an obstacle
//! also zeroes its corridor's neighbours' known-free distances (stop 25: a box 0.3 m ahead whose
//! visible corner ran off the bottom in the -10 deg corridor had left the path "known free" to
//! 0.78 m, the one overestimate in 24 fresh worlds, seeds 3000..3024; none in 120 other worlds,
//! before or after, and `navcam sim drive` on seeds 1000 and 7000 unchanged). Headings
//! of +-30 deg lie half outside the view: only their visible half is checked.
//!
//! The best estimate of f(theta) ([`FreeSpaceEstimator::seen_estimate`], what
//! `navcam disparity --free-space` reports as `f_theta_m`) clamps only where the obstacle points
//! on the bottom image row form a run across it, as a surface does: scattered ones are mostly
//! floor matched a pixel too near, and clamping for them put far obstacles at the blind zone's
//! edge. On the `stereo_sim` bench's sets that took the median error over every frame from
//! 0.139 / 0.180 / 0.263 / 0.187 m to 0.107 / 0.168 / 0.223 / 0.145 m (committed sessions;
//! fresh seeds 2000, 2100, 2200, as stop 16 had them; the worlds this build writes for those
//! seeds give 0.106 / 0.214 / 0.131 m, README). The agent keeps the cautious clamp (`seen_obstacles`): given the estimate, `navcam
//! sim drive` collided 4 times in 150 worlds instead of 2.

use super::floor::FloorFit;
use crate::image::FloatMap;
use crate::nav::{CORRIDOR_WIDTH_M, FREE_CAP_M, FreeSpace, HEADINGS_DEG};
use crate::rig::Rig;

/// How obstacles are told from the floor and the corridors are checked.
#[derive(Clone, Debug, PartialEq)]
pub struct FreeSpaceParams {
    /// Least height above the floor of an obstacle point (m).
    pub min_height_m: f64,
    /// Points higher than this are above the robot (m).
    pub max_height_m: f64,
    /// Disparity noise (px, one sigma) for the distance-dependent height threshold.
    pub sigma_d: f64,
    /// Bin length along a corridor (m).
    pub bin_m: f64,
    /// Obstacle points needed in one bin, at least ...
    pub min_points: u32,
    /// ... and at least the pixels that an obstacle surface of this area (m^2) covers at the
    /// bin's distance (`min_area_m2 * (fx / distance)^2`): the support a real object has
    /// grows as it comes closer, scattered mismatches do not.
    pub min_area_m2: f64,
    /// Farthest distance looked at for the nearest obstacle (m).
    pub range_m: f64,
    /// Floor evidence: a stretch of corridor the camera should see is free only if at least
    /// this share of the floor pixels expected there were matched as floor (0 disables). 0.1
    /// since stop 21 (was 0.05): behind a blank or dark obstacle a few mismatched pixels with
    /// floor-like disparities passed 5 %; on the `stereo_sim` bench's fresh worlds (seeds
    /// 2000, 2100, 2200) the nearest obstacle's overestimates (> 0.2 m) fell from 3 / 2 / 0 to
    /// 2 / 1 / 0 frames (worst beyond the blind zone +0.59 -> +0.39 m), f(theta) 0.214 ->
    /// 0.217 m on the second set, `navcam sim drive --policy agent` unchanged ...
    pub min_floor_seen: f64,
    /// ... judged over stretches of this length (m).
    pub evidence_window_m: f64,
    /// For what is known free (not for the seen-obstacle distance): obstacle points are also
    /// summed over stretches of this length (m), so that a surface seen at a grazing angle,
    /// whose points spread along the corridor (a box's side or a wall just clipping the
    /// corridor's edge), stops it where it begins, not where one bin first holds enough.
    pub obstacle_window_m: f64,
    /// Floor ends (for what is known free; 0 disables): an image column's floor ends at its
    /// lowest floor pixel above which at most `floor_end_max_floor` of the next this many
    /// pixels are floor (a blank wall or box face above a matched floor); where
    /// `floor_end_min_cols` columns' ends fall within one `obstacle_window_m` of a corridor,
    /// the known-free distance ends at the first of them. This catches what the floor
    /// evidence cannot: a plain wall at a grazing angle that clips the corridor's edge leaves
    /// most of the edge strip's floor in view, and a plain surface gives no obstacle points.
    /// On the `stereo_sim` bench's six fresh sets (seeds 2000..2512) it removed the last
    /// three overestimates of the nearest obstacle (worst +0.29 m -> +0.17 m), all such walls
    /// with a baseboard, and on two sets first run after it was chosen (2600.., 2700..) one of
    /// +0.50 m; the known-free distance's median error rose by 0.0-0.13 m. The agent's
    /// half-size stereo uses half the rows.
    pub floor_end_rows: usize,
    /// Floor pixels allowed among those `floor_end_rows` (stray matches on a blank face).
    pub floor_end_max_floor: usize,
    /// Column ends within one obstacle window that end a corridor's known-free distance.
    pub floor_end_min_cols: u32,
    /// The most a floor end is assumed to stand above the floor (m): the last pixel that
    /// passed for floor may be a baseboard's top edge (its disparity is the floor's within the
    /// noise), and projected onto the floor it would put the wall's foot ~9 % too far (and
    /// outside the corridor). Placing it on its ray at this height (or the floor test's
    /// threshold there, if lower) is the conservative choice: on the bench, the same rule with
    /// the pixel on the floor left one of the three overestimates (+0.26 m).
    pub floor_end_lift_m: f64,
}

impl Default for FreeSpaceParams {
    fn default() -> Self {
        FreeSpaceParams {
            min_height_m: 0.06,
            max_height_m: 1.4,
            sigma_d: 0.5,
            bin_m: 0.02,
            min_points: 8,
            min_area_m2: 0.004,
            range_m: 4.0,
            min_floor_seen: 0.1,
            evidence_window_m: 0.1,
            obstacle_window_m: 0.2,
            floor_end_rows: 20,
            floor_end_max_floor: 2,
            floor_end_min_cols: 3,
            floor_end_lift_m: 0.10,
        }
    }
}

/// Columns beyond the floor's disparity at the left image's left edge that the matcher cannot
/// match either (the census window's half width).
const UNMATCHABLE_MARGIN_PX: f64 = 4.0;

/// Lateral strips of a corridor for the floor-evidence check.
const STRIPS: usize = 6;

/// Strip index of a lateral offset within the corridor (`|lateral| <= half width`).
#[inline]
fn strip(lateral: f64) -> usize {
    let t = (lateral / CORRIDOR_WIDTH_M + 0.5) * STRIPS as f64;
    (t as usize).min(STRIPS - 1)
}

/// Columns without an obstacle point that a run of them along the bottom image row may skip.
const BOTTOM_GAP: usize = 2;

/// Computes the free distance per heading; histograms allocated once.
pub struct FreeSpaceEstimator {
    params: FreeSpaceParams,
    rig: Rig,
    /// Per heading, obstacle points per bin along the corridor.
    hist: Vec<u32>,
    /// Per heading, lateral strip and bin: matched floor points.
    floor: Vec<u32>,
    /// Per heading, lateral strip and bin: floor pixels the nominal rig sees (fixed at
    /// construction).
    expected: Vec<u32>,
    /// Per heading, obstacle points of the corridor on the bottom image row.
    bottom: [u32; 7],
    /// Per heading, runs of those points across the row: (longest, current, last column).
    bottom_run: [(u32, u32, usize); 7],
    nbins: usize,
    dirs: [(f64, f64); 7],
    visible_from: f64,
    /// Last result without the floor-evidence limit: distance to a seen obstacle only.
    clear: FreeSpace,
    /// The same, clamped for an obstacle running off the image only where its points form a
    /// run across the bottom row: the best estimate of f(theta) ([`FreeSpaceEstimator::seen_estimate`]).
    estimate: FreeSpace,
    nearest_seen: Option<f32>,
    /// Per pixel of the last frame: 1 where matched as floor (for the floor-end scan).
    is_floor: Vec<u8>,
    /// Per heading and bin: image columns whose floor ends there (`floor_end_rows`).
    floor_end: Vec<u32>,
}

impl FreeSpaceEstimator {
    pub fn new(rig: &Rig, params: FreeSpaceParams) -> Self {
        let nbins = (params.range_m / params.bin_m).ceil() as usize + 1;
        let dirs = HEADINGS_DEG.map(|h| {
            let t = (h as f64).to_radians();
            (t.cos(), t.sin())
        });
        let visible_from = rig
            .floor_point(rig.intrinsics.cx, rig.height as f64 - 1.0)
            .map_or(0.0, |(x, _)| x);
        // Where each pixel of the nominal rig sees the floor: the floor the corridors should
        // show when nothing stands on it. Not the left image's first columns, whose floor the
        // right camera does not see (u < the floor's disparity there, plus the census window's
        // half width): no matcher can match them.
        let mut expected = vec![0u32; 7 * STRIPS * nbins];
        let half = CORRIDOR_WIDTH_M / 2.0;
        for v in 0..rig.height {
            let unseen = rig.floor_disparity(v as f64) + UNMATCHABLE_MARGIN_PX;
            for u in 0..rig.width {
                if (u as f64) < unseen {
                    continue;
                }
                let Some((x, y)) = rig.floor_point(u as f64, v as f64) else {
                    continue;
                };
                for (i, &(c, s)) in dirs.iter().enumerate() {
                    let (along, lateral) = (x * c + y * s, -x * s + y * c);
                    if along > 0.0 && lateral.abs() <= half {
                        let bin = (along / params.bin_m) as usize;
                        if bin < nbins {
                            expected[(i * STRIPS + strip(lateral)) * nbins + bin] += 1;
                        }
                    }
                }
            }
        }
        FreeSpaceEstimator {
            nbins,
            hist: vec![0; 7 * nbins],
            floor: vec![0; 7 * STRIPS * nbins],
            expected,
            bottom: [0; 7],
            bottom_run: [(0, 0, usize::MAX); 7],
            dirs,
            visible_from,
            clear: [FREE_CAP_M as f32; 7],
            estimate: [FREE_CAP_M as f32; 7],
            nearest_seen: None,
            is_floor: vec![0; (rig.width * rig.height) as usize],
            floor_end: vec![0; 7 * nbins],
            params,
            rig: rig.clone(),
        }
    }

    pub fn params(&self) -> &FreeSpaceParams {
        &self.params
    }

    /// Distance ahead (m) from which the nominal rig sees the floor on its optical axis.
    pub fn visible_from_m(&self) -> f64 {
        self.visible_from
    }

    /// The last [`FreeSpaceEstimator::compute`]'s free distance per heading counting only
    /// **seen obstacles** (no floor-evidence limit), and the nearest seen obstacle in the path.
    /// A floor too plain to match shortens the evidence-based free space but not this: the
    /// decision stage stops for what stereo sees and leaves unseen floor to the classifier.
    pub fn seen_obstacles(&self) -> (FreeSpace, Option<f32>) {
        (self.clear, self.nearest_seen)
    }

    /// The last [`FreeSpaceEstimator::compute`]'s best estimate of f(theta) by the simulator's
    /// definition (up to the first seen obstacle). It differs from
    /// [`FreeSpaceEstimator::seen_obstacles`] in one way: it clamps an obstacle to the blind
    /// zone's edge only where the obstacle's points form a run across the bottom image row
    /// (`seen_obstacles` clamps wherever enough of them lie on that row). Scattered points there
    /// are mostly floor matched a pixel too near. Counted as an obstacle, they put far
    /// obstacles at the blind zone's edge. The agent keeps the cautious clamp: without it
    /// `navcam sim drive` collided twice as often.
    pub fn seen_estimate(&self) -> FreeSpace {
        self.estimate
    }

    /// Per image column, up from the bottom: the first floor pixel above which at most
    /// `floor_end_max_floor` of the next `floor_end_rows` pixels are floor is where that
    /// column's floor ends. Its foot point (see [`FreeSpaceParams::floor_end_lift_m`]) is
    /// counted, per heading whose corridor holds it, in `floor_end`.
    fn scan_floor_ends(&mut self, disp: &FloatMap, fit: &FloorFit) {
        let p = &self.params;
        let (w, h) = disp.size();
        let (rows, nb) = (p.floor_end_rows, self.nbins);
        let half = CORRIDOR_WIDTH_M / 2.0;
        for u in 0..w {
            for v in (rows..h).rev() {
                if self.is_floor[v * w + u] == 0 {
                    continue;
                }
                let above = (v - rows..v)
                    .filter(|&y| self.is_floor[y * w + u] == 1)
                    .count();
                if above > p.floor_end_max_floor {
                    continue;
                }
                let (uf, vf) = (u as f64, v as f64);
                let (dfl, d) = (fit.disparity_at(uf, vf), disp.get(u, v) as f64);
                if dfl > 0.0 && d > 0.0 {
                    // This pixel passed for floor, so it may stand up to the floor test's
                    // threshold above it (capped at `floor_end_lift_m`): the foot of the
                    // surface above it is then nearer along the pixel's ray, at that height.
                    let lift = p
                        .min_height_m
                        .max(3.0 * fit.height_sigma(dfl, d, p.sigma_d))
                        .min(p.floor_end_lift_m);
                    let k = ((fit.height_m - lift) / fit.height_m).max(0.0);
                    let q = fit.robot_point(&self.rig, uf, vf, dfl);
                    let (x, y) = (q[0] * k, q[1] * k);
                    for (i, &(c, s)) in self.dirs.iter().enumerate() {
                        let (along, lateral) = (x * c + y * s, -x * s + y * c);
                        if along > 0.0 && lateral.abs() <= half {
                            let bin = (along / p.bin_m) as usize;
                            if bin < nb {
                                self.floor_end[i * nb + bin] += 1;
                            }
                        }
                    }
                }
                break;
            }
        }
    }

    /// Free distance per heading and the nearest obstacle in the path (`theta = 0`, `None` when
    /// the corridor is seen free up to `range_m`) from `disp` and the floor `fit`. Both end at
    /// the first obstacle or at the first stretch without floor evidence, whichever is nearer.
    pub fn compute(&mut self, disp: &FloatMap, fit: &FloorFit) -> (FreeSpace, Option<f32>) {
        self.compute_masked(disp, None, fit)
    }

    /// As [`FreeSpaceEstimator::compute`], using only pixels with `matched[i] == 0` (really
    /// matched, not hole-filled) when `matched` is given.
    pub fn compute_masked(
        &mut self,
        disp: &FloatMap,
        matched: Option<&[u8]>,
        fit: &FloorFit,
    ) -> (FreeSpace, Option<f32>) {
        let p = &self.params;
        let half = CORRIDOR_WIDTH_M / 2.0;
        self.hist.fill(0);
        self.floor.fill(0);
        self.bottom = [0; 7];
        self.bottom_run = [(0, 0, usize::MAX); 7];
        let h = disp.height();
        let nb = self.nbins;
        // The floor-end scan needs the per-pixel floor flags of an image of the rig's size.
        let ends = p.floor_end_rows > 0 && self.is_floor.len() == disp.width() * h;
        if ends {
            self.is_floor.fill(0);
            self.floor_end.fill(0);
        }
        for v in 0..h {
            let row = disp.row(v);
            let w = row.len();
            for (u, &d) in row.iter().enumerate() {
                if !(d.is_finite() && d > 0.0) || matched.is_some_and(|m| m[v * w + u] != 0) {
                    continue;
                }
                let (uf, vf, df) = (u as f64, v as f64, d as f64);
                let dfl = fit.disparity_at(uf, vf);
                let hgt = fit.height_above(uf, vf, df);
                let thr = p
                    .min_height_m
                    .max(3.0 * fit.height_sigma(dfl, df, p.sigma_d));
                let is_floor = hgt.abs() <= thr;
                if !is_floor && (hgt <= thr || hgt > p.max_height_m) {
                    continue;
                }
                let q = fit.robot_point(&self.rig, uf, vf, df);
                if is_floor && ends {
                    self.is_floor[v * w + u] = 1;
                }
                if is_floor {
                    for (i, &(c, s)) in self.dirs.iter().enumerate() {
                        let (along, lateral) = (q[0] * c + q[1] * s, -q[0] * s + q[1] * c);
                        if along > 0.0 && lateral.abs() <= half {
                            let bin = (along / p.bin_m) as usize;
                            if bin < nb {
                                self.floor[(i * STRIPS + strip(lateral)) * nb + bin] += 1;
                            }
                        }
                    }
                    continue;
                }
                for (i, &(c, s)) in self.dirs.iter().enumerate() {
                    let along = q[0] * c + q[1] * s;
                    let lateral = -q[0] * s + q[1] * c;
                    if along <= 0.0 || lateral.abs() > half {
                        continue;
                    }
                    let bin = (along / p.bin_m) as usize;
                    if bin < nb {
                        self.hist[i * nb + bin] += 1;
                        if v + 1 == h {
                            self.bottom[i] += 1;
                            // Columns scan left to right; gaps of up to BOTTOM_GAP unmatched
                            // or floor columns do not end a run.
                            let r = &mut self.bottom_run[i];
                            let joined = r.2 != usize::MAX && u <= r.2 + 1 + BOTTOM_GAP;
                            r.1 = if joined { r.1 + 1 } else { 1 };
                            r.2 = u;
                            r.0 = r.0.max(r.1);
                        }
                    }
                }
            }
        }
        if ends {
            self.scan_floor_ends(disp, fit);
        }
        let p = &self.params;
        let mut free = [FREE_CAP_M as f32; 7];
        let mut nearest = None;
        self.nearest_seen = None;
        let fx = self.rig.intrinsics.fx;
        let need = |b: usize| {
            let dist = (b as f64 + 0.5) * p.bin_m;
            (p.min_points as f64).max(p.min_area_m2 * (fx / dist).powi(2))
        };
        let win = ((p.evidence_window_m / p.bin_m).round() as usize).max(1);
        let owin = (p.obstacle_window_m / p.bin_m).round() as usize;
        for i in 0..7 {
            let bins = &self.hist[i * nb..(i + 1) * nb];
            // An obstacle that runs off the bottom of the image (many points on the last row,
            // not a stray one) may reach nearer, unseen. For what is known free and for the
            // seen obstacles the agent stops for, enough such points anywhere on the row
            // count. For the estimate of f(theta) they must also form a run across the row, as
            // a surface does: floor matched a pixel too near gives scattered points there.
            let off_bottom = self.bottom[i] >= p.min_points;
            let off_bottom_run = self.bottom_run[i].0 >= p.min_points;
            // The nearest obstacle bin, up to range_m.
            let mut stop = nb as f64 * p.bin_m;
            let mut estimate = stop;
            if let Some(b) = bins
                .iter()
                .enumerate()
                .position(|(b, &n)| n as f64 >= need(b))
            {
                stop = b as f64 * p.bin_m;
                estimate = stop;
                if off_bottom {
                    stop = stop.min(self.visible_from);
                }
                if off_bottom_run {
                    estimate = estimate.min(self.visible_from);
                }
            }
            self.clear[i] = stop.min(FREE_CAP_M) as f32;
            self.estimate[i] = estimate.min(FREE_CAP_M) as f32;
            if HEADINGS_DEG[i] == 0 && stop < p.range_m {
                self.nearest_seen = Some(stop as f32);
            }
            // What is known free, though, ends at the robot: the hidden part of such an
            // obstacle may reach anywhere into the blind zone.
            // So may the hidden part of one that runs off the bottom in a neighbouring
            // corridor: 10 deg apart, neighbours overlap across the whole blind zone.
            let near = i.saturating_sub(1)..(i + 2).min(7);
            if self.bottom[near].iter().any(|&n| n >= p.min_points) {
                stop = 0.0;
            }
            // Obstacle points summed over `owin` bins from b: where that is enough, the stop is
            // the last bin from which the rest of the window still holds enough (the empty
            // bins before an obstacle do not count against it).
            if owin > 1 {
                let mut acc: u32 = bins[..owin.min(nb)].iter().sum();
                for b in 0..((stop / p.bin_m) as usize).min(nb) {
                    let n = need(b);
                    if acc as f64 >= n {
                        let mut j = b;
                        while j + 1 < (b + owin).min(nb) && (acc - bins[j]) as f64 >= n {
                            acc -= bins[j];
                            j += 1;
                        }
                        // Never beyond the obstacle seen bin by bin.
                        stop = stop.min(j as f64 * p.bin_m);
                        break;
                    }
                    acc -= bins[b];
                    if b + owin < nb {
                        acc += bins[b + owin];
                    }
                }
            }
            // Where enough columns' floor ends within one obstacle window, a surface hides
            // the floor: the window's first such column ends what is known free.
            if ends {
                let fe = &self.floor_end[i * nb..(i + 1) * nb];
                let ow = owin.max(1);
                let mut acc: u32 = 0;
                for b in 0..((stop / p.bin_m) as usize).min(nb) {
                    acc += fe[b];
                    if b >= ow {
                        acc -= fe[b - ow];
                    }
                    if acc >= p.floor_end_min_cols {
                        let from = b + 1 - ow.min(b + 1);
                        let first = (from..=b).find(|&k| fe[k] > 0).unwrap_or(b);
                        stop = stop.min(first as f64 * p.bin_m);
                        break;
                    }
                }
            }
            // Floor evidence: the first stretch before it that should show floor but does not
            // (a blank wall, a drop, a covered lens) ends the known free space.
            if p.min_floor_seen > 0.0 {
                let limit = ((stop / p.bin_m) as usize).min(nb);
                let mut first = true;
                'walk: for b in (0..limit).step_by(win) {
                    // Every lateral strip of the stretch must show its floor: the corridor's
                    // edge meets a wall before its centre line does.
                    let mut checked = false;
                    for k in 0..STRIPS {
                        let o = (i * STRIPS + k) * nb;
                        let e: u32 = self.expected[o + b..o + (b + win).min(nb)].iter().sum();
                        let f: u32 = self.floor[o + b..o + (b + win).min(nb)].iter().sum();
                        // Judged only where the share asks for at least two matched
                        // pixels: a far stretch shows a strip's floor in a handful of pixels.
                        if (e as f64) * p.min_floor_seen < 2.0 {
                            continue;
                        }
                        checked = true;
                        if (f as f64) < p.min_floor_seen * e as f64 {
                            // Not even the nearest visible floor is seen: something may stand
                            // anywhere in the blind zone before it, so nothing is known free.
                            let at = if first { 0.0 } else { b as f64 * p.bin_m };
                            stop = stop.min(at);
                            break 'walk;
                        }
                    }
                    if checked {
                        first = false;
                    }
                }
            }
            free[i] = stop.min(FREE_CAP_M) as f32;
            if HEADINGS_DEG[i] == 0 && stop < p.range_m {
                nearest = Some(stop as f32);
            }
        }
        (free, nearest)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// As [`scene`], with a wall running along the robot's path instead: the plane
    /// `y = lateral`, from `x0` to `x1` ahead, `top` high.
    fn side_wall(rig: &Rig, lateral: f64, x0: f64, x1: f64, top: f64) -> FloatMap {
        cast(rig, |r| {
            let t = lateral / r[1];
            let (x, z) = (r[0] * t, rig.height_m + r[2] * t);
            (r[1].abs() > 1e-9 && t > 0.0 && (x0..=x1).contains(&x) && (0.0..=top).contains(&z))
                .then_some(t)
        })
    }

    #[test]
    fn a_wall_clipping_the_corridor_edge_stops_it_where_it_begins() {
        // A wall 3 cm inside the straight corridor's edge (half width 0.3 m), from 1.2 m to
        // 3 m ahead: seen at a grazing angle, its points spread thinly along the corridor.
        let rig = Rig::default();
        for side in [-1.0, 1.0] {
            let disp = side_wall(&rig, side * 0.27, 1.2, 3.0, 0.5);
            let fit = FloorFit::nominal(&rig);
            let mut fs = FreeSpaceEstimator::new(&rig, FreeSpaceParams::default());
            let (free, nearest) = fs.compute(&disp, &fit);
            assert!((1.14..=1.2).contains(&free[3]), "side {side}: {free:?}");
            assert!(
                nearest.is_some_and(|n| (1.14..=1.2).contains(&n)),
                "{nearest:?}"
            );
            // Bin by bin alone, the first 2 cm holding enough points lies farther on.
            let mut single = FreeSpaceEstimator::new(
                &rig,
                FreeSpaceParams {
                    obstacle_window_m: 0.0,
                    ..FreeSpaceParams::default()
                },
            );
            let (free1, _) = single.compute(&disp, &fit);
            println!(
                "side {side}: window {} m, single bins {} m",
                free[3], free1[3]
            );
            assert!(free1[3] > 1.3, "side {side}: {free1:?}");
        }
    }

    /// Disparity of the default rig seeing the floor and, optionally, a box (front face at
    /// `x0`, lateral extent `y0..y1`, height `top`), computed by ray casting.
    fn scene(rig: &Rig, boxes: &[(f64, f64, f64, f64)]) -> FloatMap {
        cast(rig, |r| {
            // Each box's front face: the plane x = x0.
            boxes
                .iter()
                .filter(|_| r[0] > 1e-9)
                .filter_map(|&(x0, y0, y1, top)| {
                    let t = x0 / r[0];
                    let (y, z) = (r[1] * t, rig.height_m + r[2] * t);
                    ((y0..=y1).contains(&y) && (0.0..=top).contains(&z)).then_some(t)
                })
                .min_by(f64::total_cmp)
        })
    }

    /// The rig's disparity of the floor and of the surface `hit` returns for a pixel's ray
    /// (its depth, if the ray meets it), whichever is nearer.
    fn cast(rig: &Rig, hit: impl Fn([f64; 3]) -> Option<f64>) -> FloatMap {
        let (w, h) = (rig.width as usize, rig.height as usize);
        let mut disp = FloatMap::filled(w, h, f32::INFINITY);
        for v in 0..h {
            for u in 0..w {
                let r = rig.pixel_ray(u as f64, v as f64);
                let floor = rig.floor_depth(v as f64).unwrap_or(f64::INFINITY);
                let z = hit(r).map_or(floor, |t| t.min(floor));
                if z.is_finite() && z < 50.0 {
                    disp.set(u, v, (rig.focal_baseline() / z) as f32);
                }
            }
        }
        disp
    }

    #[test]
    fn empty_floor_is_free_everywhere() {
        let rig = Rig::default();
        let mut fs = FreeSpaceEstimator::new(&rig, FreeSpaceParams::default());
        let (free, nearest) = fs.compute(&scene(&rig, &[]), &FloorFit::nominal(&rig));
        assert_eq!(free, [2.0; 7]);
        assert_eq!(nearest, None);
        assert!(
            (fs.visible_from_m() - 0.83).abs() < 0.02,
            "{}",
            fs.visible_from_m()
        );
    }

    #[test]
    fn the_columns_the_right_camera_cannot_see_are_not_asked_for_floor() {
        // A real matcher leaves the left image's first columns unmatched (their floor is
        // outside the right image): the +30 deg corridor, which lies along that edge, stays
        // free.
        let rig = Rig::default();
        let mut disp = scene(&rig, &[]);
        for v in 0..rig.height as usize {
            let d = rig.floor_disparity(v as f64) + UNMATCHABLE_MARGIN_PX;
            for u in 0..(d.ceil() as usize).min(rig.width as usize) {
                disp.set(u, v, f32::INFINITY);
            }
        }
        let mut fs = FreeSpaceEstimator::new(&rig, FreeSpaceParams::default());
        let (free, nearest) = fs.compute(&disp, &FloorFit::nominal(&rig));
        assert_eq!(free, [2.0; 7]);
        assert_eq!(nearest, None);
        // Twice as many columns missing is a gap in the floor the camera should see.
        for v in 0..rig.height as usize {
            let d = 2.0 * rig.floor_disparity(v as f64) + 2.0 * UNMATCHABLE_MARGIN_PX;
            for u in 0..(d.ceil() as usize).min(rig.width as usize) {
                disp.set(u, v, f32::INFINITY);
            }
        }
        let (free, _) = fs.compute(&disp, &FloorFit::nominal(&rig));
        assert!(free[6] < 2.0, "{free:?}");
        assert_eq!(free[3], 2.0, "{free:?}");
    }

    #[test]
    fn a_box_ahead_blocks_the_straight_headings_at_its_distance() {
        let rig = Rig::default();
        let mut fs = FreeSpaceEstimator::new(&rig, FreeSpaceParams::default());
        // A 0.4 m wide, 0.3 m tall box 1.2 m ahead, centred on the robot.
        let (free, nearest) = fs.compute(
            &scene(&rig, &[(1.2, -0.2, 0.2, 0.3)]),
            &FloorFit::nominal(&rig),
        );
        let near = nearest.unwrap();
        assert!((1.16..=1.2).contains(&near), "{near}");
        assert!((1.16..=1.2).contains(&free[3]), "{free:?}");
        // +-10 deg corridors touch the box's corners a little farther (still <= 1.25 m).
        assert!(
            free[2] <= 1.25 && free[4] <= 1.25 && free[2] >= 1.16,
            "{free:?}"
        );
        // +-30 deg corridors pass beside it.
        assert_eq!(free[0], 2.0);
        assert_eq!(free[6], 2.0);
        // Never more than the truth.
        assert!(free[3] <= 1.2);
    }

    #[test]
    fn a_near_tall_obstacle_in_the_blind_zone_is_seen() {
        let rig = Rig::default();
        let mut fs = FreeSpaceEstimator::new(&rig, FreeSpaceParams::default());
        // 0.6 m ahead, 0.8 m tall: its base is below the view, its upper part is not.
        let (free, nearest) = fs.compute(
            &scene(&rig, &[(0.6, -0.3, 0.3, 0.8)]),
            &FloorFit::nominal(&rig),
        );
        // Seen where it is ...
        let (clear, seen) = fs.seen_obstacles();
        assert!(seen.is_some_and(|n| (0.56..=0.6).contains(&n)), "{seen:?}");
        assert!((0.56..=0.6).contains(&clear[3]), "{clear:?}");
        // ... but it runs off the bottom of the image, and what is hidden below the view could
        // reach the robot (a wall slanting towards it does): nothing ahead is known free.
        assert_eq!(nearest, Some(0.0));
        assert_eq!(free[3], 0.0);
    }

    #[test]
    fn an_obstacle_running_off_the_bottom_beside_the_path_leaves_the_path_unknown() {
        let rig = Rig::default();
        let mut fs = FreeSpaceEstimator::new(&rig, FreeSpaceParams::default());
        // 0.7 m ahead, to the right of the straight corridor (|y| <= 0.3), 0.8 m tall: seen
        // from the view's bottom edge up, in the -10 deg corridor only.
        let disp = scene(&rig, &[(0.7, -0.6, -0.33, 0.8)]);
        let (free, nearest) = fs.compute(&disp, &FloorFit::nominal(&rig));
        let (clear, _) = fs.seen_obstacles();
        assert!(clear[2] < 0.75 && clear[3] == 2.0, "{clear:?}");
        // Below the view it may reach anywhere near the robot, the straight corridor's blind
        // zone too (the corridors overlap there): neither is known free ...
        assert_eq!(free[2], 0.0, "{free:?}");
        assert_eq!(free[3], 0.0, "{free:?}");
        assert_eq!(nearest, Some(0.0));
        // ... but the far side is.
        assert_eq!(free[5], 2.0, "{free:?}");
        assert_eq!(free[6], 2.0, "{free:?}");
    }

    #[test]
    fn only_a_run_across_the_bottom_row_clamps_the_f_theta_estimate() {
        // A box 1.5 m ahead, and on the bottom image row floor pixels matched 2 px too near
        // (they read as points ~0.1 m above the floor, at the blind zone's edge).
        let rig = Rig::default();
        let fit = FloorFit::nominal(&rig);
        let base = scene(&rig, &[(1.5, -0.2, 0.2, 0.3)]);
        let v = rig.height as usize - 1;
        let cx = rig.intrinsics.cx as usize;
        let with_bumps = |cols: &mut dyn Iterator<Item = usize>| {
            let mut d = base.clone();
            for u in cols {
                d.set(u, v, d.get(u, v) + 2.0);
            }
            d
        };
        let mut fs = FreeSpaceEstimator::new(&rig, FreeSpaceParams::default());
        let edge = fs.visible_from_m() as f32;
        let box_seen = 1.44..=1.5;
        // Without the bumps: the box where it is, in both.
        fs.compute(&base, &fit);
        assert!(
            box_seen.contains(&fs.seen_estimate()[3]),
            "{:?}",
            fs.seen_estimate()
        );
        assert!(box_seen.contains(&fs.seen_obstacles().0[3]));
        // Scattered bumps (every 4th column over the corridor's width, 30 points, no run):
        // the estimate keeps the box's distance ...
        let (free, _) = fs.compute(&with_bumps(&mut (cx - 60..cx + 60).step_by(4)), &fit);
        let est = fs.seen_estimate();
        assert!(box_seen.contains(&est[3]), "{est:?}");
        // ... while the agent's seen distance stays cautious (clamped to the blind zone's
        // edge) and nothing ahead is known free.
        let (clear, _) = fs.seen_obstacles();
        assert!((clear[3] - edge).abs() < 0.02, "{clear:?}, edge {edge}");
        assert_eq!(free[3], 0.0, "{free:?}");
        // A run of 12 columns, as a surface crossing the row gives: the estimate is clamped
        // too (the surface may reach nearer, unseen).
        fs.compute(&with_bumps(&mut (cx - 6..cx + 6)), &fit);
        let est = fs.seen_estimate();
        assert!((est[3] - edge).abs() < 0.02, "{est:?}, edge {edge}");
    }

    #[test]
    fn floor_that_is_not_seen_is_not_free() {
        let rig = Rig::default();
        let mut fs = FreeSpaceEstimator::new(&rig, FreeSpaceParams::default());
        // Perfect floor disparity, but nothing at all beyond 1.3 m (rows above that distance
        // unmatched, as in front of a blank wall).
        let mut disp = scene(&rig, &[]);
        for v in 0..rig.height as usize {
            if rig
                .floor_point(rig.intrinsics.cx, v as f64)
                .is_none_or(|(x, _)| x > 1.3)
            {
                disp.row_mut(v).fill(f32::INFINITY);
            }
        }
        let (free, nearest) = fs.compute(&disp, &FloorFit::nominal(&rig));
        assert!(
            free[1..6].iter().all(|&f| (1.1..=1.3).contains(&f)),
            "{free:?}"
        );
        // +-30 deg corridors are half outside the view; their visible half reaches 1.3 m a
        // little farther out.
        assert!(free[0] <= 1.45 && free[6] <= 1.45, "{free:?}");
        assert!(nearest.is_some_and(|n| n <= 1.3));
        // With both checks disabled the missing floor would count as free.
        let mut off = FreeSpaceEstimator::new(
            &rig,
            FreeSpaceParams {
                min_floor_seen: 0.0,
                floor_end_rows: 0,
                ..Default::default()
            },
        );
        assert_eq!(off.compute(&disp, &FloorFit::nominal(&rig)).0, [2.0; 7]);
        // The floor ends alone: every column's floor ends at 1.3 m, placed on its ray at up
        // to 10 cm above the floor (1.3 * 0.85 / 0.95 = 1.16 m on the optical axis).
        let mut ends = FreeSpaceEstimator::new(
            &rig,
            FreeSpaceParams {
                min_floor_seen: 0.0,
                ..Default::default()
            },
        );
        let (free, _) = ends.compute(&disp, &FloorFit::nominal(&rig));
        assert!(
            free[1..6].iter().all(|&f| (1.05..=1.3).contains(&f)),
            "{free:?}"
        );
    }

    #[test]
    fn nothing_seen_means_nothing_is_free() {
        // No disparity at all (a blank wall filling the view, a covered lens): an obstacle
        // could stand anywhere up to the nearest visible floor, so no heading is free.
        let rig = Rig::default();
        let mut fs = FreeSpaceEstimator::new(&rig, FreeSpaceParams::default());
        let disp = FloatMap::filled(rig.width as usize, rig.height as usize, f32::INFINITY);
        let (free, nearest) = fs.compute(&disp, &FloorFit::nominal(&rig));
        assert_eq!(free, [0.0; 7]);
        assert_eq!(nearest, Some(0.0));
    }
}
