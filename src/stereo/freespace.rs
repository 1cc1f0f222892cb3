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
//! bin where the count of obstacle points reaches `min_points` (isolated mismatches do not stop
//! the robot; the result is rounded down, never up).
//!
//! **What the camera cannot see.** The default rig sees the floor only from about 0.8 m ahead
//! (its lowest ray, 48.8 deg below the horizon from 0.95 m) and 30.5 deg to each side. Nothing is
//! assumed about the unseen floor: no points, no obstacle. This blind zone at the robot's feet is
//! treated as free, because the robot looked at it from farther away before driving into it
//! (moves are at most 1 m); [`FreeSpaceEstimator::visible_from_m`] says where sight begins so
//! the decision stage can limit a step to what was seen. Obstacles in the blind zone that are tall
//! enough to reach into the view are seen at their true distance (their points' x). Where an
//! obstacle's points reach the bottom edge of the image its nearer part may be hidden below it;
//! the free distance is then clamped to the blind-zone edge so it is not overestimated. Headings
//! of +-30 deg lie half outside the view: only their visible half is checked.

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
    /// Obstacle points needed in one bin.
    pub min_points: u32,
    /// Farthest distance looked at for the nearest obstacle (m).
    pub range_m: f64,
}

impl Default for FreeSpaceParams {
    fn default() -> Self {
        FreeSpaceParams {
            min_height_m: 0.06,
            max_height_m: 1.4,
            sigma_d: 0.3,
            bin_m: 0.02,
            min_points: 8,
            range_m: 4.0,
        }
    }
}

/// Computes the free distance per heading; histograms allocated once.
pub struct FreeSpaceEstimator {
    params: FreeSpaceParams,
    rig: Rig,
    /// Per heading, obstacle points per bin along the corridor.
    hist: Vec<u32>,
    /// Per heading, whether an obstacle point in the corridor touched the bottom image row.
    bottom: [bool; 7],
    nbins: usize,
    dirs: [(f64, f64); 7],
    visible_from: f64,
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
        FreeSpaceEstimator {
            nbins,
            hist: vec![0; 7 * nbins],
            bottom: [false; 7],
            dirs,
            visible_from,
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

    /// Free distance per heading and the nearest obstacle in the path (`theta = 0`, `None` when
    /// none within `range_m`) from `disp` and the floor `fit`.
    pub fn compute(&mut self, disp: &FloatMap, fit: &FloorFit) -> (FreeSpace, Option<f32>) {
        let p = &self.params;
        let half = CORRIDOR_WIDTH_M / 2.0;
        self.hist.fill(0);
        self.bottom = [false; 7];
        let h = disp.height();
        let nb = self.nbins;
        for v in 0..h {
            let row = disp.row(v);
            for (u, &d) in row.iter().enumerate() {
                if !(d.is_finite() && d > 0.0) {
                    continue;
                }
                let (uf, vf, df) = (u as f64, v as f64, d as f64);
                let dfl = fit.disparity_at(uf, vf);
                // Quick reject: at or below the floor within tolerance.
                if df <= dfl {
                    continue;
                }
                let hgt = fit.height_above(uf, vf, df);
                let thr = p
                    .min_height_m
                    .max(3.0 * fit.height_sigma(dfl, df, p.sigma_d));
                if hgt <= thr || hgt > p.max_height_m {
                    continue;
                }
                let q = fit.robot_point(&self.rig, uf, vf, df);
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
                            self.bottom[i] = true;
                        }
                    }
                }
            }
        }
        let mut free = [FREE_CAP_M as f32; 7];
        let mut nearest = None;
        for i in 0..7 {
            let bins = &self.hist[i * nb..(i + 1) * nb];
            if let Some(b) = bins.iter().position(|&n| n >= p.min_points) {
                let mut dist = b as f64 * p.bin_m;
                if self.bottom[i] {
                    dist = dist.min(self.visible_from);
                }
                free[i] = dist.min(FREE_CAP_M) as f32;
                if HEADINGS_DEG[i] == 0 {
                    nearest = Some(dist as f32);
                }
            }
        }
        (free, nearest)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Disparity of the default rig seeing the floor and, optionally, a box (front face at
    /// `x0`, lateral extent `y0..y1`, height `top`), computed by ray casting.
    fn scene(rig: &Rig, boxes: &[(f64, f64, f64, f64)]) -> FloatMap {
        let (w, h) = (rig.width as usize, rig.height as usize);
        let mut disp = FloatMap::filled(w, h, f32::INFINITY);
        for v in 0..h {
            for u in 0..w {
                let r = rig.pixel_ray(u as f64, v as f64);
                let mut z = rig.floor_depth(v as f64).unwrap_or(f64::INFINITY);
                for &(x0, y0, y1, top) in boxes {
                    // The box's front face: the plane x = x0.
                    if r[0] > 1e-9 {
                        let t = x0 / r[0];
                        let (y, zz) = (r[1] * t, rig.height_m + r[2] * t);
                        if (y0..=y1).contains(&y) && (0.0..=top).contains(&zz) && t < z {
                            z = t;
                        }
                    }
                }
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
        assert!(
            nearest.unwrap() <= 0.6 && nearest.unwrap() >= 0.56,
            "{nearest:?}"
        );
        assert!(free[3] <= 0.6);
    }
}
