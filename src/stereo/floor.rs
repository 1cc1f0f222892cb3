//! The floor plane, fitted from disparity, and the stereo floor mask.
//!
//! A plane in space is a plane in disparity space too: `d(u, v) = a*u + b*v + c`. The fit is a
//! RANSAC over matched pixels (not hole-filled ones) in `(u, v, d)`, then least squares on the
//! inliers. The nominal rig ([`Rig::floor_disparity`], height and pitch of the mount) is the
//! prior: hypotheses whose implied camera height, pitch or roll are far from it are rejected, and
//! when no plausible plane has enough support the nominal plane is used (`FloorFit::fallback`).
//! A real mount's pitch and height differ from the nominal ones, hence the fit.
//!
//! From the plane, with `n = (a*fx, b*fy, a*cx + b*cy + c)` and `fB = fx * baseline`:
//! the camera's height above the floor is `h = fB / |n|`, the floor's up direction in camera
//! coordinates is `-n / |n|`, and a pixel with disparity `d` lies `h * (1 - d_floor(u, v) / d)`
//! above the floor. [`FloorFit`] also gives the robot frame this implies (x forward along the
//! floor under the optical axis, y left, z up, origin on the floor below the left camera).

use crate::image::{FloatMap, Gray};
use crate::rig::Rig;
use serde::Serialize;

/// How the floor is fitted and classified.
#[derive(Clone, Debug, PartialEq)]
pub struct FloorParams {
    /// RANSAC hypotheses per frame.
    pub iterations: usize,
    /// Sample every `step`-th pixel in x and y.
    pub step: usize,
    /// Inlier tolerance in disparity pixels.
    pub inlier_px: f32,
    /// Accepted deviation of the fitted camera height from the rig's, as a fraction.
    pub max_height_change: f64,
    /// Accepted deviation of the fitted pitch from the rig's, in degrees.
    pub max_pitch_change_deg: f64,
    /// Accepted roll, in degrees.
    pub max_roll_deg: f64,
    /// Least share of the samples below the nominal horizon that must support the plane.
    pub min_support: f64,
    /// Disparity noise (px, one sigma) used to widen height tolerances with distance.
    pub sigma_d: f64,
    /// A pixel is floor when its height is within this (m) or 2.5 sigma of the plane.
    pub floor_tolerance_m: f64,
}

impl Default for FloorParams {
    fn default() -> Self {
        FloorParams {
            iterations: 200,
            step: 4,
            inlier_px: 0.6,
            max_height_change: 0.15,
            max_pitch_change_deg: 5.0,
            max_roll_deg: 8.0,
            min_support: 0.10,
            sigma_d: 0.3,
            floor_tolerance_m: 0.04,
        }
    }
}

/// A floor plane in disparity space with the geometry it implies.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct FloorFit {
    /// `d_floor(u, v) = a*u + b*v + c`.
    pub a: f64,
    pub b: f64,
    pub c: f64,
    /// Camera height above the plane (m).
    pub height_m: f64,
    /// Downward pitch of the optical axis relative to the plane (degrees).
    pub pitch_deg: f64,
    /// Roll (degrees): positive when the floor's up direction leans towards the image's right.
    pub roll_deg: f64,
    /// Inlier samples of the final plane.
    pub inliers: usize,
    /// Samples considered.
    pub samples: usize,
    /// True when the nominal plane of the rig was used instead of a fit.
    pub fallback: bool,
    /// Robot frame axes in camera coordinates (X right, Y down, Z forward).
    #[serde(skip)]
    pub up: [f64; 3],
    #[serde(skip)]
    pub forward: [f64; 3],
    #[serde(skip)]
    pub left: [f64; 3],
}

fn norm3(v: [f64; 3]) -> f64 {
    (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt()
}

impl FloorFit {
    /// The plane `d = a*u + b*v + c` with its geometry for `rig`'s intrinsics; `None` if it
    /// does not describe a floor below the camera.
    pub fn from_plane(rig: &Rig, a: f64, b: f64, c: f64) -> Option<FloorFit> {
        let k = rig.intrinsics;
        let fb = rig.focal_baseline();
        let n = [a * k.fx, b * k.fy, a * k.cx + b * k.cy + c];
        let nn = norm3(n);
        if nn.is_nan() || nn <= 1e-12 || !nn.is_finite() {
            return None;
        }
        let up = [-n[0] / nn, -n[1] / nn, -n[2] / nn];
        // The floor must be below (camera Y points down, so up has a negative Y component).
        if up[1] >= -0.1 {
            return None;
        }
        let dz = up[2];
        let f = [-dz * up[0], -dz * up[1], 1.0 - dz * up[2]];
        let fnorm = norm3(f);
        if fnorm < 1e-9 {
            return None;
        }
        let forward = [f[0] / fnorm, f[1] / fnorm, f[2] / fnorm];
        let left = [
            up[1] * forward[2] - up[2] * forward[1],
            up[2] * forward[0] - up[0] * forward[2],
            up[0] * forward[1] - up[1] * forward[0],
        ];
        Some(FloorFit {
            a,
            b,
            c,
            height_m: fb / nn,
            pitch_deg: (-up[2]).asin().to_degrees(),
            roll_deg: up[0].atan2(-up[1]).to_degrees(),
            inliers: 0,
            samples: 0,
            fallback: false,
            up,
            forward,
            left,
        })
    }

    /// The rig's nominal floor (its height and pitch, no roll).
    pub fn nominal(rig: &Rig) -> FloorFit {
        let k = rig.intrinsics;
        let p = rig.pitch_deg.to_radians();
        let fb = rig.focal_baseline();
        let b = fb * p.cos() / (rig.height_m * k.fy);
        let c = fb * (p.sin() - k.cy * p.cos() / k.fy) / rig.height_m;
        let mut f = FloorFit::from_plane(rig, 0.0, b, c).expect("a rig pitched down sees a floor");
        f.fallback = true;
        f
    }

    /// Floor disparity at pixel `(u, v)` (may be <= 0 above the horizon).
    #[inline]
    pub fn disparity_at(&self, u: f64, v: f64) -> f64 {
        self.a * u + self.b * v + self.c
    }

    /// Height above the floor (m) of left pixel `(u, v)` with disparity `d > 0`.
    #[inline]
    pub fn height_above(&self, u: f64, v: f64, d: f64) -> f64 {
        self.height_m * (1.0 - self.disparity_at(u, v) / d)
    }

    /// Robot-frame point `(x forward, y left, z up)` of left pixel `(u, v)` with disparity
    /// `d > 0`, origin on the floor below the left camera.
    #[inline]
    pub fn robot_point(&self, rig: &Rig, u: f64, v: f64, d: f64) -> [f64; 3] {
        let k = rig.intrinsics;
        let z = rig.focal_baseline() / d;
        let p = [(u - k.cx) / k.fx * z, (v - k.cy) / k.fy * z, z];
        let dot = |a: [f64; 3]| a[0] * p[0] + a[1] * p[1] + a[2] * p[2];
        [
            dot(self.forward),
            dot(self.left),
            dot(self.up) + self.height_m,
        ]
    }

    /// One-sigma height uncertainty (m) of a point at disparity `d` for disparity noise
    /// `sigma_d` (px): `h * d_floor / d^2 * sigma_d`, about `h * sigma_d / d` near the floor.
    #[inline]
    pub fn height_sigma(&self, d_floor: f64, d: f64, sigma_d: f64) -> f64 {
        self.height_m * d_floor.max(0.0) / (d * d) * sigma_d
    }

    /// Whether this plane is plausible for `rig` under `p`'s limits.
    fn plausible(&self, rig: &Rig, p: &FloorParams) -> bool {
        (self.height_m / rig.height_m - 1.0).abs() <= p.max_height_change
            && (self.pitch_deg - rig.pitch_deg).abs() <= p.max_pitch_change_deg
            && self.roll_deg.abs() <= p.max_roll_deg
    }
}

/// Fits the floor and draws the floor mask; buffers allocated once.
pub struct FloorFitter {
    params: FloorParams,
    rig: Rig,
    samples: Vec<[f32; 3]>,
    rng: u64,
}

impl FloorFitter {
    pub fn new(rig: &Rig, params: FloorParams) -> Self {
        let step = params.step.max(1);
        let n = (rig.width as usize).div_ceil(step) * (rig.height as usize).div_ceil(step);
        FloorFitter {
            params: FloorParams { step, ..params },
            rig: rig.clone(),
            samples: Vec::with_capacity(n),
            rng: 0x9e37_79b9_7f4a_7c15,
        }
    }

    pub fn params(&self) -> &FloorParams {
        &self.params
    }

    fn next(&mut self) -> u64 {
        self.rng ^= self.rng << 13;
        self.rng ^= self.rng >> 7;
        self.rng ^= self.rng << 17;
        self.rng
    }

    /// Fits the floor to `disp`; `matched[i] == 0` marks pixels with a real match (others,
    /// e.g. hole-filled ones, are not used). Deterministic (fixed RANSAC seed per call).
    pub fn fit(&mut self, disp: &FloatMap, matched: &[u8]) -> FloorFit {
        let nominal = FloorFit::nominal(&self.rig);
        let p = self.params.clone();
        let (w, h) = disp.size();
        self.rng = 0x9e37_79b9_7f4a_7c15;
        self.samples.clear();
        let mut below_horizon = 0usize;
        for v in (0..h).step_by(p.step) {
            for u in (0..w).step_by(p.step) {
                let dn = nominal.disparity_at(u as f64, v as f64);
                if dn < 1.0 {
                    continue;
                }
                below_horizon += 1;
                let d = disp.get(u, v);
                if matched[v * w + u] == 0 && d.is_finite() && d > 0.0 {
                    self.samples.push([u as f32, v as f32, d]);
                }
            }
        }
        let n = self.samples.len();
        let need = ((below_horizon as f64 * p.min_support).ceil() as usize).max(12);
        if n < need {
            return FloorFit {
                samples: n,
                ..nominal
            };
        }
        let tol = p.inlier_px;
        let count = |s: &[[f32; 3]], a: f64, b: f64, c: f64| {
            s.iter()
                .filter(|q| {
                    ((q[2] as f64) - (a * q[0] as f64 + b * q[1] as f64 + c)).abs() <= tol as f64
                })
                .count()
        };
        let mut best: Option<(usize, f64, f64, f64)> = None;
        // The nominal plane is the first hypothesis.
        let nc = count(&self.samples, nominal.a, nominal.b, nominal.c);
        if nc >= need {
            best = Some((nc, nominal.a, nominal.b, nominal.c));
        }
        for _ in 0..p.iterations {
            let i = (self.next() % n as u64) as usize;
            let j = (self.next() % n as u64) as usize;
            let k = (self.next() % n as u64) as usize;
            let Some((a, b, c)) = plane_through(self.samples[i], self.samples[j], self.samples[k])
            else {
                continue;
            };
            let Some(fit) = FloorFit::from_plane(&self.rig, a, b, c) else {
                continue;
            };
            if !fit.plausible(&self.rig, &p) {
                continue;
            }
            let cnt = count(&self.samples, a, b, c);
            if cnt >= need && best.is_none_or(|b| cnt > b.0) {
                best = Some((cnt, a, b, c));
            }
        }
        let Some((_, mut a, mut b, mut c)) = best else {
            return FloorFit {
                samples: n,
                ..nominal
            };
        };
        // Least squares on the inliers, twice (the inlier set tightens).
        let mut inliers = 0;
        for _ in 0..2 {
            let mut m = [[0f64; 3]; 3];
            let mut r = [0f64; 3];
            inliers = 0;
            for q in &self.samples {
                let (u, v, d) = (q[0] as f64, q[1] as f64, q[2] as f64);
                if (d - (a * u + b * v + c)).abs() > tol as f64 {
                    continue;
                }
                inliers += 1;
                let x = [u, v, 1.0];
                for i in 0..3 {
                    for j in 0..3 {
                        m[i][j] += x[i] * x[j];
                    }
                    r[i] += x[i] * d;
                }
            }
            let Some(inv) = crate::calib::rectify::invert(&m) else {
                break;
            };
            let s = crate::calib::rectify::mat_vec(&inv, r);
            (a, b, c) = (s[0], s[1], s[2]);
        }
        match FloorFit::from_plane(&self.rig, a, b, c) {
            Some(f) if f.plausible(&self.rig, &p) => FloorFit {
                inliers,
                samples: n,
                ..f
            },
            _ => FloorFit {
                samples: n,
                ..nominal
            },
        }
    }

    /// Floor mask of `disp` (255 = floor) into `mask`: pixels with a disparity whose height
    /// above the plane is within the floor tolerance.
    pub fn mask(&self, fit: &FloorFit, disp: &FloatMap, mask: &mut Gray) {
        let (w, h) = disp.size();
        mask.reshape(w, h);
        let p = &self.params;
        for v in 0..h {
            for u in 0..w {
                let d = disp.get(u, v) as f64;
                let df = fit.disparity_at(u as f64, v as f64);
                let floor = d.is_finite() && d > 0.0 && df > 0.0 && {
                    let hgt = fit.height_above(u as f64, v as f64, d);
                    hgt.abs()
                        <= p.floor_tolerance_m
                            .max(2.5 * fit.height_sigma(df, d, p.sigma_d))
                };
                mask.set(u, v, if floor { 255 } else { 0 });
            }
        }
    }
}

/// The plane `d = a*u + b*v + c` through three samples.
fn plane_through(p: [f32; 3], q: [f32; 3], r: [f32; 3]) -> Option<(f64, f64, f64)> {
    let m = [
        [p[0] as f64, p[1] as f64, 1.0],
        [q[0] as f64, q[1] as f64, 1.0],
        [r[0] as f64, r[1] as f64, 1.0],
    ];
    let inv = crate::calib::rectify::invert(&m)?;
    let s = crate::calib::rectify::mat_vec(&inv, [p[2] as f64, q[2] as f64, r[2] as f64]);
    s.iter()
        .all(|v| v.is_finite())
        .then_some((s[0], s[1], s[2]))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nominal_plane_matches_the_rig() {
        let rig = Rig::default();
        let f = FloorFit::nominal(&rig);
        assert!((f.height_m - rig.height_m).abs() < 1e-9);
        assert!((f.pitch_deg - rig.pitch_deg).abs() < 1e-9);
        assert!(f.roll_deg.abs() < 1e-9);
        for v in [130.0, 180.0, 239.0] {
            assert!((f.disparity_at(50.0, v) - rig.floor_disparity(v)).abs() < 1e-9);
            // A floor pixel is at height 0 and at the rig's floor point.
            let d = rig.floor_disparity(v);
            assert!(f.height_above(50.0, v, d).abs() < 1e-9);
            let p = f.robot_point(&rig, 50.0, v, d);
            let (x, y) = rig.floor_point(50.0, v).unwrap();
            assert!((p[0] - x).abs() < 1e-9 && (p[1] - y).abs() < 1e-9 && p[2].abs() < 1e-9);
        }
        // A point 0.3 m up on a vertical surface 1.5 m ahead.
        let (u, v, z) = rig.project([1.5, 0.1, 0.3]).unwrap();
        let d = rig.focal_baseline() / z;
        let p = f.robot_point(&rig, u, v, d);
        assert!(
            (p[0] - 1.5).abs() < 1e-9 && (p[1] - 0.1).abs() < 1e-9 && (p[2] - 0.3).abs() < 1e-9
        );
        assert!((f.height_above(u, v, d) - 0.3).abs() < 1e-9);
    }

    #[test]
    fn recovers_a_different_mount_from_floor_disparity() {
        // The real mount is 0.88 m high and pitched 29 deg with 2 deg roll; the rig says
        // 0.95 m and 25 deg. Render the floor's disparity exactly, with a box in the way.
        let nominal = Rig::default();
        let truth = Rig {
            height_m: 0.88,
            pitch_deg: 29.0,
            ..nominal.clone()
        };
        let t = FloorFit::nominal(&truth);
        let roll = 2f64.to_radians();
        let (w, h) = (320usize, 240usize);
        let mut disp = FloatMap::filled(w, h, f32::INFINITY);
        let k = truth.intrinsics;
        for v in 0..h {
            for u in 0..w {
                // Roll: rotate pixel coordinates about the principal point.
                let (du, dv) = (u as f64 - k.cx, v as f64 - k.cy);
                let (ru, rv) = (
                    du * roll.cos() - dv * roll.sin(),
                    du * roll.sin() + dv * roll.cos(),
                );
                let d = t.disparity_at(ru + k.cx, rv + k.cy);
                if d > 0.5 {
                    disp.set(u, v, d as f32);
                }
                if (120..200).contains(&u) && (100..170).contains(&v) {
                    disp.set(u, v, 9.0); // a box
                }
            }
        }
        let matched = vec![0u8; w * h];
        let mut fitter = FloorFitter::new(&nominal, FloorParams::default());
        let fit = fitter.fit(&disp, &matched);
        assert!(!fit.fallback);
        assert!((fit.height_m - 0.88).abs() < 0.01, "{fit:?}");
        assert!((fit.pitch_deg - 29.0).abs() < 0.3, "{fit:?}");
        // Sampling the plane at pixel coordinates rotated by +2 deg leans "up" to the left.
        assert!((fit.roll_deg + 2.0).abs() < 0.3, "{fit:?}");
        let mut mask = Gray::default();
        fitter.mask(&fit, &disp, &mut mask);
        assert_eq!(mask.get(160, 130), 0, "the box is not floor");
        assert_eq!(mask.get(40, 220), 255);
        // Without any matched pixels the nominal plane is used.
        let none = vec![1u8; w * h];
        assert!(fitter.fit(&disp, &none).fallback);
    }
}
