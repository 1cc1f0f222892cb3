//! The stereo rig: image size, pinhole intrinsics, baseline and how the cameras sit on the robot,
//! plus the geometry every stage shares (pixel rays, the floor plane, projection).
//!
//! Frames and conventions used throughout navcam:
//! - **Robot frame**: x forward, y left, z up, origin on the floor below the left camera's
//!   optical centre. Yaw is positive counter-clockwise (to the left).
//! - **Camera frame** (OpenCV): X right, Y down, Z along the optical axis. Pixel `(u, v)` has its
//!   centre at integer coordinates; the principal point of an ideal rig is `((w-1)/2, (h-1)/2)`.
//! - The **left camera** is the reference: its optical centre is at `(0, 0, height_m)`, pitched
//!   down by `pitch_deg`; the right camera sits `baseline_m` to its right (`y = -baseline_m`).
//! - **Disparity** of a left pixel: `d = fx * B / Z`, and the matching right pixel is at
//!   `x_right = x_left - d` on the same row (rectified, parallel cameras).

use serde::{Deserialize, Serialize};

/// Pinhole intrinsics in pixels.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Intrinsics {
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
}

/// A calibrated, rectified stereo rig mounted on the robot.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Rig {
    /// Width of one eye's image in pixels.
    pub width: u32,
    /// Height of one eye's image in pixels.
    pub height: u32,
    /// Rectified intrinsics (shared by both eyes).
    pub intrinsics: Intrinsics,
    /// Distance between the optical centres in metres.
    pub baseline_m: f64,
    /// Height of the optical centres above the floor in metres.
    pub height_m: f64,
    /// Downward pitch of the optical axes in degrees.
    pub pitch_deg: f64,
    /// Calibration file (OpenCV YAML) the intrinsics came from, if any.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub calibration: Option<String>,
}

/// Horizontal field of view of the default rig (the LifeCam Studio at 4:3), in degrees.
pub const DEFAULT_HFOV_DEG: f64 = 61.0;

impl Default for Rig {
    /// The product's rig: 320x240, 61 deg horizontal field of view, 50 mm baseline, optical
    /// centres 0.95 m above the floor, pitched 25 deg down.
    fn default() -> Self {
        Rig::ideal(320, 240, DEFAULT_HFOV_DEG, 0.05, 0.95, 25.0)
    }
}

impl Rig {
    /// An ideal rig with square pixels and a centred principal point.
    pub fn ideal(
        width: u32,
        height: u32,
        hfov_deg: f64,
        baseline_m: f64,
        height_m: f64,
        pitch_deg: f64,
    ) -> Self {
        let fx = (width as f64 / 2.0) / (hfov_deg.to_radians() / 2.0).tan();
        Rig {
            width,
            height,
            intrinsics: Intrinsics {
                fx,
                fy: fx,
                cx: (width as f64 - 1.0) / 2.0,
                cy: (height as f64 - 1.0) / 2.0,
            },
            baseline_m,
            height_m,
            pitch_deg,
            calibration: None,
        }
    }

    /// The same rig at another resolution (intrinsics scaled).
    pub fn scaled_to(&self, width: u32, height: u32) -> Self {
        let sx = width as f64 / self.width as f64;
        let sy = height as f64 / self.height as f64;
        let k = self.intrinsics;
        Rig {
            width,
            height,
            intrinsics: Intrinsics {
                fx: k.fx * sx,
                fy: k.fy * sy,
                cx: (k.cx + 0.5) * sx - 0.5,
                cy: (k.cy + 0.5) * sy - 0.5,
            },
            ..self.clone()
        }
    }

    /// Horizontal field of view in degrees.
    pub fn hfov_deg(&self) -> f64 {
        2.0 * ((self.width as f64 / 2.0) / self.intrinsics.fx)
            .atan()
            .to_degrees()
    }

    /// `fx * B`: disparity (px) times depth (m).
    pub fn focal_baseline(&self) -> f64 {
        self.intrinsics.fx * self.baseline_m
    }

    /// Depth along the optical axis (m) for a disparity (px); `None` for non-positive disparity.
    pub fn depth_from_disparity(&self, d: f32) -> Option<f32> {
        (d > 0.0 && d.is_finite()).then(|| (self.focal_baseline() / d as f64) as f32)
    }

    /// Unit vectors of the camera axes (X right, Y down, Z forward) in the robot frame.
    pub fn camera_axes(&self) -> [[f64; 3]; 3] {
        let p = self.pitch_deg.to_radians();
        let (s, c) = p.sin_cos();
        [[0.0, -1.0, 0.0], [-s, 0.0, -c], [c, 0.0, -s]]
    }

    /// Direction (not normalised) in the robot frame of the ray through left pixel `(u, v)`,
    /// scaled so that its component along the optical axis is 1 (multiply by depth Z).
    pub fn pixel_ray(&self, u: f64, v: f64) -> [f64; 3] {
        let k = self.intrinsics;
        let (xn, yn) = ((u - k.cx) / k.fx, (v - k.cy) / k.fy);
        let [ax, ay, az] = self.camera_axes();
        [
            az[0] + xn * ax[0] + yn * ay[0],
            az[1] + xn * ax[1] + yn * ay[1],
            az[2] + xn * ax[2] + yn * ay[2],
        ]
    }

    /// Robot-frame point of left pixel `(u, v)` at depth `z` (m along the optical axis).
    pub fn point_at_depth(&self, u: f64, v: f64, z: f64) -> [f64; 3] {
        let r = self.pixel_ray(u, v);
        [r[0] * z, r[1] * z, self.height_m + r[2] * z]
    }

    /// Depth Z at which the ray of row `v` meets the floor, or `None` above the horizon.
    /// (It does not depend on `u`: the floor is parallel to the camera's X axis.)
    pub fn floor_depth(&self, v: f64) -> Option<f64> {
        let k = self.intrinsics;
        let yn = (v - k.cy) / k.fy;
        let p = self.pitch_deg.to_radians();
        let denom = p.sin() + yn * p.cos();
        (denom > 1e-9).then(|| self.height_m / denom)
    }

    /// Disparity of the floor on row `v` (0 at and above the horizon). Linear in `v`: this is
    /// the line a v-disparity floor fit recovers.
    pub fn floor_disparity(&self, v: f64) -> f64 {
        self.floor_depth(v)
            .map_or(0.0, |z| self.focal_baseline() / z)
    }

    /// The floor point `(x, y)` seen by left pixel `(u, v)`, if the ray meets the floor.
    pub fn floor_point(&self, u: f64, v: f64) -> Option<(f64, f64)> {
        let z = self.floor_depth(v)?;
        let p = self.point_at_depth(u, v, z);
        Some((p[0], p[1]))
    }

    /// Projects a robot-frame point into the left image: `(u, v, depth)`, or `None` when it is
    /// behind the camera.
    pub fn project(&self, p: [f64; 3]) -> Option<(f64, f64, f64)> {
        let rel = [p[0], p[1], p[2] - self.height_m];
        let [ax, ay, az] = self.camera_axes();
        let dot = |a: [f64; 3]| a[0] * rel[0] + a[1] * rel[1] + a[2] * rel[2];
        let z = dot(az);
        if z <= 1e-6 {
            return None;
        }
        let k = self.intrinsics;
        Some((k.cx + k.fx * dot(ax) / z, k.cy + k.fy * dot(ay) / z, z))
    }
}

/// Where a camera other than the product's sits, for data it recorded (`--camera` of `navcam
/// eval`, `classify` and `sim dataset`): its height, downward pitch and horizontal field of view
/// at 4:3, the rest as the product's rig. Written `height=M,pitch=DEG,hfov=DEG`, any of the three
/// (the others the product's: 0.95 m, 25 deg, 61 deg).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CameraSpec {
    pub height_m: f64,
    pub pitch_deg: f64,
    pub hfov_deg: f64,
}

impl Default for CameraSpec {
    /// The product's camera ([`Rig::default`]).
    fn default() -> Self {
        let r = Rig::default();
        CameraSpec {
            height_m: r.height_m,
            pitch_deg: r.pitch_deg,
            hfov_deg: DEFAULT_HFOV_DEG,
        }
    }
}

impl CameraSpec {
    /// The rig of this camera at `width` x `height` (an ideal pinhole, the product's baseline).
    pub fn rig(&self, width: u32, height: u32) -> Rig {
        let product = Rig::default();
        Rig::ideal(
            width,
            height,
            self.hfov_deg,
            product.baseline_m,
            self.height_m,
            self.pitch_deg,
        )
    }

    /// Whether this is the product's camera.
    pub fn is_product(&self) -> bool {
        *self == CameraSpec::default()
    }
}

impl std::str::FromStr for CameraSpec {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let mut c = CameraSpec::default();
        for part in s.split(',').map(str::trim).filter(|p| !p.is_empty()) {
            let (key, value) = part.split_once('=').ok_or_else(|| {
                format!("{part:?} is not KEY=VALUE (height=M, pitch=DEG, hfov=DEG)")
            })?;
            let v: f64 = value
                .trim()
                .parse()
                .map_err(|_| format!("{key}: {value:?} is not a number"))?;
            let (slot, range) = match key.trim().to_ascii_lowercase().as_str() {
                "height" => (&mut c.height_m, 0.05..=5.0),
                "pitch" => (&mut c.pitch_deg, -30.0..=89.0),
                "hfov" => (&mut c.hfov_deg, 10.0..=170.0),
                _ => return Err(format!("unknown camera key {key:?} (height, pitch, hfov)")),
            };
            if !range.contains(&v) {
                return Err(format!(
                    "{key}={v} is out of range {}..{}",
                    range.start(),
                    range.end()
                ));
            }
            *slot = v;
        }
        // The bottom row must look down at the floor, or the camera shows none of it.
        let r = c.rig(320, 240);
        if r.floor_depth(r.height as f64 - 1.0).is_none() {
            return Err(format!(
                "a camera pitched {} deg with a {} deg field of view sees no floor",
                c.pitch_deg, c.hfov_deg
            ));
        }
        Ok(c)
    }
}

impl std::fmt::Display for CameraSpec {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "height={},pitch={},hfov={}",
            self.height_m, self.pitch_deg, self.hfov_deg
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_rig_matches_the_product() {
        let r = Rig::default();
        assert_eq!((r.width, r.height), (320, 240));
        assert!((r.hfov_deg() - 61.0).abs() < 1e-9);
        assert!(
            (r.intrinsics.fx - 271.63).abs() < 0.01,
            "{}",
            r.intrinsics.fx
        );
    }

    #[test]
    fn camera_specs_parse_with_the_products_values_for_the_rest() {
        let c: CameraSpec = "height=1.2, PITCH=35".parse().unwrap();
        assert_eq!((c.height_m, c.pitch_deg, c.hfov_deg), (1.2, 35.0, 61.0));
        assert_eq!(c.to_string(), "height=1.2,pitch=35,hfov=61");
        assert_eq!(c.to_string().parse::<CameraSpec>(), Ok(c));
        assert!("".parse::<CameraSpec>().unwrap().is_product());
        assert_eq!(CameraSpec::default().rig(320, 240), Rig::default());
        for (bad, says) in [
            ("height", "KEY=VALUE"),
            ("tilt=3", "unknown camera key"),
            ("hfov=wide", "not a number"),
            ("height=9", "out of range"),
            ("pitch=-30,hfov=20", "sees no floor"),
        ] {
            let err = bad.parse::<CameraSpec>().unwrap_err();
            assert!(err.contains(says), "{bad}: {err}");
        }
    }

    #[test]
    fn project_inverts_pixel_ray() {
        let r = Rig::default();
        for &(u, v, z) in &[(10.0, 200.0, 1.2), (300.0, 30.0, 3.0), (159.5, 119.5, 2.0)] {
            let p = r.point_at_depth(u, v, z);
            let (u2, v2, z2) = r.project(p).unwrap();
            assert!((u - u2).abs() < 1e-9 && (v - v2).abs() < 1e-9 && (z - z2).abs() < 1e-9);
        }
    }

    #[test]
    fn floor_rows_meet_the_floor() {
        let r = Rig::default();
        let (x, y) = r.floor_point(r.intrinsics.cx, r.intrinsics.cy).unwrap();
        // The optical axis meets the floor at h / tan(pitch) ahead.
        assert!((x - 0.95 / 25f64.to_radians().tan()).abs() < 1e-9);
        assert!(y.abs() < 1e-12);
        let z = r.floor_depth(200.0).unwrap();
        assert!(r.point_at_depth(37.0, 200.0, z)[2].abs() < 1e-9);
        // Far above the horizon nothing is floor.
        assert!(r.floor_depth(-500.0).is_none());
        assert_eq!(r.floor_disparity(-500.0), 0.0);
        // Floor disparity grows towards the bottom of the image and is linear in v.
        let (a, b, c) = (
            r.floor_disparity(100.0),
            r.floor_disparity(150.0),
            r.floor_disparity(200.0),
        );
        assert!(a < b && b < c);
        assert!(((b - a) - (c - b)).abs() < 1e-9);
    }

    #[test]
    fn left_points_project_left_of_centre() {
        let r = Rig::default();
        let (u, _, _) = r.project([2.0, 0.5, 0.5]).unwrap();
        assert!(u < r.intrinsics.cx);
        assert!(r.project([-1.0, 0.0, 0.5]).is_none());
    }

    #[test]
    fn scaling_keeps_field_of_view() {
        let r = Rig::default().scaled_to(640, 480);
        assert!((r.hfov_deg() - 61.0).abs() < 1e-9);
        assert!((r.intrinsics.cx - 319.5).abs() < 1e-9);
    }
}
