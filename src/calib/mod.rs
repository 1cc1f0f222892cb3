//! Stereo calibration: load an OpenCV calibration file, rectify the pair, and derive the rig.
//!
//! - [`StereoCalibration::load`] reads an OpenCV FileStorage YAML (`M1 D1 M2 D2 R T`, optionally
//!   `R1 R2 P1 P2 Q`, `image_width`/`image_height`, `units`) as written by
//!   `deploy/calibrate/calibrate.py` or by OpenCV's own samples.
//! - [`Rectifier::new`] uses the file's `R1 R2 P1 P2` when present (and the processing size is
//!   the calibration size); otherwise it computes them with navcam's reimplementation of
//!   OpenCV's `stereoRectify` ([`rectify::stereo_rectify`]; default `alpha = -1`, OpenCV's
//!   default, i.e. no extra zoom; `alpha` in `[0, 1]` works as in OpenCV). When frames are
//!   processed at another resolution than the calibration's (e.g. calibrated at 640x480, run at
//!   320x240) the camera matrices are scaled and the rectification recomputed.
//! - The rectifier builds both eyes' lookup tables once ([`remap::RemapTable`]); per frame,
//!   [`Rectifier::rectify`] writes into caller-owned images without allocating.
//! - [`Rectifier::rig`] gives the [`Rig`] of the rectified pair (intrinsics of P1, baseline from
//!   P2) for the stereo stage; [`Rectifier::rectify_point`] maps an original pixel into the
//!   rectified image (OpenCV's `undistortPoints` with R and P, iterated to convergence).
//!
//! Units: T (and so the baseline) is in the unit of the calibration target's squares. A
//! top-level `units: m|cm|mm` scalar (calibrate.py writes it) says which; without one, metres
//! are assumed. `units: squares` (an uncalibrated square size) has no metric baseline.

pub mod rectify;
pub mod remap;
pub mod yaml;

use crate::image::Gray;
use crate::rig::{Intrinsics, Rig};
use rectify::{Camera, Distortion, Mat3, Rectification};
use remap::{MapFn, RemapTable};
use std::path::{Path, PathBuf};
use thiserror::Error;

/// What was wrong with a calibration file or with its use.
#[derive(Debug, Error)]
pub enum CalibError {
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("{path}: line {line}: {reason}")]
    Syntax {
        path: PathBuf,
        line: usize,
        reason: String,
    },
    #[error("{path}: field `{field}`: {reason}")]
    Field {
        path: PathBuf,
        field: String,
        reason: String,
    },
    #[error("{path}: field `{field}` is missing")]
    Missing { path: PathBuf, field: String },
    #[error("calibration geometry: {reason}")]
    Geometry { reason: String },
    #[error("{what} is {got_w}x{got_h}, expected {want_w}x{want_h}")]
    Size {
        what: &'static str,
        got_w: usize,
        got_h: usize,
        want_w: usize,
        want_h: usize,
    },
}

/// A stereo calibration as stored in the file.
#[derive(Clone, Debug, PartialEq)]
pub struct StereoCalibration {
    /// The file it came from, if any.
    pub path: Option<PathBuf>,
    /// Left camera (M1, D1).
    pub left: Camera,
    /// Right camera (M2, D2).
    pub right: Camera,
    /// Rotation from the left camera's frame to the right camera's (OpenCV's R).
    pub r: Mat3,
    /// Translation from the left camera's frame to the right camera's (OpenCV's T).
    pub t: [f64; 3],
    /// Image size the calibration was made at (`image_width`, `image_height`), if stored.
    pub image_size: Option<(usize, usize)>,
    /// R1 R2 P1 P2 Q from the file, when all of R1 R2 P1 P2 are present.
    pub rectification: Option<Rectification>,
    /// Metres per unit of T (1 for metres); `None` when the file says `units: squares`.
    pub metres_per_unit: Option<f64>,
    /// Stereo RMS reprojection error stored by calibrate.py, if any.
    pub rms: Option<f64>,
}

fn mat3(m: &yaml::Matrix) -> Mat3 {
    let d = &m.data;
    [[d[0], d[1], d[2]], [d[3], d[4], d[5]], [d[6], d[7], d[8]]]
}

fn mat34(m: &yaml::Matrix) -> rectify::Mat34 {
    let d = &m.data;
    [
        [d[0], d[1], d[2], d[3]],
        [d[4], d[5], d[6], d[7]],
        [d[8], d[9], d[10], d[11]],
    ]
}

impl StereoCalibration {
    /// Loads an OpenCV FileStorage YAML calibration file.
    pub fn load(path: &Path) -> Result<Self, CalibError> {
        let fs = yaml::FileStorage::load(path)?;
        let mut c = Self::from_storage(&fs)?;
        c.path = Some(path.to_owned());
        Ok(c)
    }

    /// Parses calibration text (the path only names it in errors).
    pub fn parse(text: &str, path: &Path) -> Result<Self, CalibError> {
        let fs = yaml::parse(text, path)?;
        let mut c = Self::from_storage(&fs)?;
        c.path = Some(path.to_owned());
        Ok(c)
    }

    fn from_storage(fs: &yaml::FileStorage) -> Result<Self, CalibError> {
        let p = &fs.path;
        let bad = |field: &str, reason: String| CalibError::Field {
            path: p.clone(),
            field: field.to_owned(),
            reason,
        };
        let camera = |mk: &str, dk: &str| -> Result<Camera, CalibError> {
            let k = mat3(&fs.matrix(mk, 3, 3)?);
            if !(k[0][0] > 0.0 && k[1][1] > 0.0) || k[2] != [0.0, 0.0, 1.0] || k[1][0] != 0.0 {
                return Err(bad(
                    mk,
                    format!("not a camera matrix [fx 0 cx; 0 fy cy; 0 0 1]: {k:?}"),
                ));
            }
            let d = fs.any_matrix(dk)?;
            if d.rows != 1 && d.cols != 1 {
                return Err(bad(
                    dk,
                    format!("expected a vector, found {}x{}", d.rows, d.cols),
                ));
            }
            let dist = Distortion::from_coeffs(&d.data, dk).map_err(|e| bad(dk, e))?;
            Ok(Camera { k, dist })
        };
        let left = camera("M1", "D1")?;
        let right = camera("M2", "D2")?;
        let r = mat3(&fs.matrix("R", 3, 3)?);
        let rtr = rectify::mat_mul(&rectify::transpose(&r), &r);
        for (i, row) in rtr.iter().enumerate() {
            for (j, &v) in row.iter().enumerate() {
                let want = if i == j { 1.0 } else { 0.0 };
                if (v - want).abs() > 1e-6 {
                    return Err(bad("R", "is not a rotation matrix (R^T R != I)".into()));
                }
            }
        }
        let t = fs.matrix("T", 3, 1)?.data;
        let t = [t[0], t[1], t[2]];
        if t == [0.0; 3] {
            return Err(bad(
                "T",
                "is zero: the cameras are at the same place".into(),
            ));
        }

        let image_size = match (fs.number("image_width")?, fs.number("image_height")?) {
            (Some(w), Some(h)) => {
                if !(w >= 2.0
                    && h >= 2.0
                    && w.fract() == 0.0
                    && h.fract() == 0.0
                    && w <= 16384.0
                    && h <= 16384.0)
                {
                    return Err(bad("image_width", format!("bad image size {w}x{h}")));
                }
                Some((w as usize, h as usize))
            }
            (None, None) => match fs.seq("imageSize")? {
                Some(v) if v.len() == 2 && v[0] >= 2.0 && v[1] >= 2.0 => {
                    Some((v[0] as usize, v[1] as usize))
                }
                Some(v) => return Err(bad("imageSize", format!("bad image size {v:?}"))),
                None => None,
            },
            (Some(_), None) => {
                return Err(bad(
                    "image_height",
                    "missing while image_width is given".into(),
                ));
            }
            (None, Some(_)) => {
                return Err(bad(
                    "image_width",
                    "missing while image_height is given".into(),
                ));
            }
        };

        let rectification = if ["R1", "R2", "P1", "P2"].iter().all(|k| fs.contains(k)) {
            let p1 = mat34(&fs.matrix("P1", 3, 4)?);
            let p2 = mat34(&fs.matrix("P2", 3, 4)?);
            let q = match fs.contains("Q") {
                true => {
                    let m = fs.matrix("Q", 4, 4)?.data;
                    [
                        [m[0], m[1], m[2], m[3]],
                        [m[4], m[5], m[6], m[7]],
                        [m[8], m[9], m[10], m[11]],
                        [m[12], m[13], m[14], m[15]],
                    ]
                }
                false => {
                    let tx = p2[0][3] / p2[0][0];
                    [
                        [1.0, 0.0, 0.0, -p1[0][2]],
                        [0.0, 1.0, 0.0, -p1[1][2]],
                        [0.0, 0.0, 0.0, p1[0][0]],
                        [0.0, 0.0, -1.0 / tx, (p1[0][2] - p2[0][2]) / tx],
                    ]
                }
            };
            Some(Rectification {
                r1: mat3(&fs.matrix("R1", 3, 3)?),
                r2: mat3(&fs.matrix("R2", 3, 3)?),
                p1,
                p2,
                q,
            })
        } else {
            None
        };

        let metres_per_unit = match fs.string("units")?.as_deref() {
            None | Some("m") | Some("metres") | Some("meters") => Some(1.0),
            Some("cm") => Some(0.01),
            Some("mm") => Some(0.001),
            Some("squares") => None,
            Some(other) => {
                return Err(bad(
                    "units",
                    format!("unknown unit {other:?} (m, cm, mm or squares)"),
                ));
            }
        };
        Ok(StereoCalibration {
            path: None,
            left,
            right,
            r,
            t,
            image_size,
            rectification,
            metres_per_unit,
            rms: fs.number("rms")?,
        })
    }

    /// Both cameras scaled to `size` from the calibration size (same factor on both axes up to
    /// rounding); the calibration size itself when the file does not store one.
    fn cameras_at(&self, size: (usize, usize)) -> Result<(Camera, Camera), CalibError> {
        let Some(cal) = self.image_size else {
            return Ok((self.left, self.right));
        };
        if cal == size {
            return Ok((self.left, self.right));
        }
        let sx = size.0 as f64 / cal.0 as f64;
        let sy = size.1 as f64 / cal.1 as f64;
        if (sx / sy - 1.0).abs() > 0.01 {
            return Err(CalibError::Geometry {
                reason: format!(
                    "frames are {}x{} but the calibration is for {}x{} (a different aspect ratio)",
                    size.0, size.1, cal.0, cal.1
                ),
            });
        }
        let scale = |c: &Camera| {
            let mut k = c.k;
            k[0][0] *= sx;
            k[0][1] *= sx;
            k[0][2] = (k[0][2] + 0.5) * sx - 0.5;
            k[1][1] *= sy;
            k[1][2] = (k[1][2] + 0.5) * sy - 0.5;
            Camera { k, dist: c.dist }
        };
        Ok((scale(&self.left), scale(&self.right)))
    }
}

/// How to rectify.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RectifyOptions {
    /// OpenCV's `alpha`: `None` = -1 (default scaling), `Some(0.0)` = only valid pixels, ...
    pub alpha: Option<f64>,
    /// Use R1 R2 P1 P2 from the file when it has them (and the size matches). Otherwise they
    /// are computed from M/D/R/T.
    pub prefer_file: bool,
}

impl Default for RectifyOptions {
    fn default() -> Self {
        RectifyOptions {
            alpha: None,
            prefer_file: true,
        }
    }
}

/// Undistorts and rectifies both eyes with lookup tables built once.
#[derive(Clone, Debug)]
pub struct Rectifier {
    size: (usize, usize),
    rect: Rectification,
    cams: (Camera, Camera),
    maps: (RemapTable, RemapTable),
    metres_per_unit: Option<f64>,
    calibration: Option<String>,
    from_file: bool,
}

impl Rectifier {
    /// Builds the rectification and both lookup tables for frames of `size` (original and
    /// rectified images have the same size).
    pub fn new(
        calib: &StereoCalibration,
        size: (usize, usize),
        opts: RectifyOptions,
    ) -> Result<Self, CalibError> {
        if size.0 < 2
            || size.1 < 2
            || size.0 > crate::image::MAX_SIDE
            || size.1 > crate::image::MAX_SIDE
        {
            return Err(CalibError::Geometry {
                reason: format!("bad frame size {}x{}", size.0, size.1),
            });
        }
        let cams = calib.cameras_at(size)?;
        let same_size = calib.image_size.is_none_or(|s| s == size);
        let (rect, from_file) = match calib.rectification {
            Some(r) if opts.prefer_file && same_size => (r, true),
            _ => (
                rectify::stereo_rectify(&cams.0, &cams.1, size, &calib.r, calib.t, opts.alpha)?,
                false,
            ),
        };
        let (p1, p2) = (&rect.p1, &rect.p2);
        if (p1[1][2] - p2[1][2]).abs() > 1e-6 || (p1[1][1] - p2[1][1]).abs() > 1e-9 * p1[1][1] {
            return Err(CalibError::Geometry {
                reason: "P1 and P2 differ in fy or cy: the pair is not row-aligned".into(),
            });
        }
        if (p1[0][2] - p2[0][2]).abs() > 1e-6 {
            return Err(CalibError::Geometry {
                reason: format!(
                    "P1 and P2 principal points differ in x ({} vs {}): rectify with \
                     CALIB_ZERO_DISPARITY (OpenCV's default)",
                    p1[0][2], p2[0][2]
                ),
            });
        }
        if p2[0][3] >= 0.0 {
            return Err(CalibError::Geometry {
                reason: "P2[0][3] >= 0: the second camera is not to the right of the first \
                         (left and right swapped?)"
                    .into(),
            });
        }
        let geometry = |what: &str| CalibError::Geometry {
            reason: format!("{what}: P*R is singular"),
        };
        let ml = MapFn::new(&cams.0, &rect.r1, p1).ok_or_else(|| geometry("left"))?;
        let mr = MapFn::new(&cams.1, &rect.r2, p2).ok_or_else(|| geometry("right"))?;
        let maps = (
            RemapTable::new(&ml, size.0, size.1, size.0, size.1),
            RemapTable::new(&mr, size.0, size.1, size.0, size.1),
        );
        Ok(Rectifier {
            size,
            rect,
            cams,
            maps,
            metres_per_unit: calib.metres_per_unit,
            calibration: calib.path.as_ref().map(|p| p.display().to_string()),
            from_file,
        })
    }

    /// R1 R2 P1 P2 Q in use.
    pub fn rectification(&self) -> &Rectification {
        &self.rect
    }

    /// Whether R1 R2 P1 P2 came from the file (rather than being computed).
    pub fn uses_file_rectification(&self) -> bool {
        self.from_file
    }

    /// `(width, height)` of original and rectified frames.
    pub fn size(&self) -> (usize, usize) {
        self.size
    }

    /// The left and right lookup tables.
    pub fn tables(&self) -> (&RemapTable, &RemapTable) {
        (&self.maps.0, &self.maps.1)
    }

    /// Rectifies a pair into caller-owned images (reshaped to the frame size; no allocation
    /// once they have it).
    pub fn rectify(
        &self,
        left: &Gray,
        right: &Gray,
        out_left: &mut Gray,
        out_right: &mut Gray,
    ) -> Result<(), CalibError> {
        for (what, img) in [("left image", left), ("right image", right)] {
            if img.size() != self.size {
                return Err(CalibError::Size {
                    what,
                    got_w: img.width(),
                    got_h: img.height(),
                    want_w: self.size.0,
                    want_h: self.size.1,
                });
            }
        }
        self.maps.0.apply(left, out_left);
        self.maps.1.apply(right, out_right);
        Ok(())
    }

    /// Where original pixel `(u, v)` of the left (`right = false`) or right eye lands in its
    /// rectified image (`undistortPoints` with R and P, iterated to convergence).
    pub fn rectify_point(&self, right: bool, u: f64, v: f64) -> (f64, f64) {
        let (cam, r, p) = if right {
            (&self.cams.1, &self.rect.r2, &self.rect.p2)
        } else {
            (&self.cams.0, &self.rect.r1, &self.rect.p1)
        };
        rectify::undistort_point(cam, r, p, u, v, rectify::PRECISE_UNDISTORT_ITERATIONS)
    }

    /// Baseline in calibration units (`-P2[0][3] / P2[0][0]`).
    pub fn baseline_units(&self) -> f64 {
        -self.rect.p2[0][3] / self.rect.p2[0][0]
    }

    /// The rectified rig: intrinsics of P1, baseline from P2 in metres, and the mount's height
    /// and pitch (which calibration does not know).
    pub fn rig(&self, height_m: f64, pitch_deg: f64) -> Result<Rig, CalibError> {
        let mpu = self.metres_per_unit.ok_or_else(|| CalibError::Geometry {
            reason: "the calibration's units are chessboard squares; recalibrate with \
                     calibrate.py --square <metres> to get a metric baseline"
                .into(),
        })?;
        let p1 = &self.rect.p1;
        Ok(Rig {
            width: self.size.0 as u32,
            height: self.size.1 as u32,
            intrinsics: Intrinsics {
                fx: p1[0][0],
                fy: p1[1][1],
                cx: p1[0][2],
                cy: p1[1][2],
            },
            baseline_m: self.baseline_units() * mpu,
            height_m,
            pitch_deg,
            calibration: self.calibration.clone(),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const GOOD: &str = "%YAML:1.0\n---\nimage_width: 64\nimage_height: 48\nunits: mm\n\
M1: !!opencv-matrix\n  rows: 3\n  cols: 3\n  dt: d\n  data: [ 50., 0., 31.5, 0., 50., 23.5, 0., 0., 1. ]\n\
D1: !!opencv-matrix\n  rows: 1\n  cols: 5\n  dt: d\n  data: [ -0.1, 0.01, 0., 0., 0. ]\n\
M2: !!opencv-matrix\n  rows: 3\n  cols: 3\n  dt: d\n  data: [ 51., 0., 32., 0., 51., 24., 0., 0., 1. ]\n\
D2: !!opencv-matrix\n  rows: 1\n  cols: 4\n  dt: d\n  data: [ -0.12, 0.02, 0., 0. ]\n\
R: !!opencv-matrix\n  rows: 3\n  cols: 3\n  dt: d\n  data: [ 1., 0., 0., 0., 1., 0., 0., 0., 1. ]\n\
T: !!opencv-matrix\n  rows: 3\n  cols: 1\n  dt: d\n  data: [ -50., 0.5, 0. ]\n";

    #[test]
    fn loads_and_derives_a_metric_rig() {
        let c = StereoCalibration::parse(GOOD, Path::new("good.yml")).unwrap();
        assert_eq!(c.image_size, Some((64, 48)));
        assert!(c.rectification.is_none());
        let r = Rectifier::new(&c, (64, 48), RectifyOptions::default()).unwrap();
        assert!(!r.uses_file_rectification());
        let rig = r.rig(0.95, 25.0).unwrap();
        assert!((rig.baseline_m - 0.05).abs() < 1e-4, "{}", rig.baseline_m);
        assert!((rig.intrinsics.fx - 50.5).abs() < 1e-9);
        assert_eq!(rig.calibration.as_deref(), Some("good.yml"));
        // Scaled to half the size: focal length halves, the rig is still consistent.
        let r = Rectifier::new(&c, (32, 24), RectifyOptions::default()).unwrap();
        assert!((r.rig(0.95, 25.0).unwrap().intrinsics.fx - 25.25).abs() < 1e-9);
        assert!(Rectifier::new(&c, (64, 64), RectifyOptions::default()).is_err());
    }

    #[test]
    fn bad_fields_are_named() {
        let cases = [
            (
                GOOD.replace("data: [ -0.12, 0.02, 0., 0. ]", "data: [ -0.12, 0.02, 0. ]")
                    .replace("cols: 4", "cols: 3"),
                "D2",
            ),
            (GOOD.replace("units: mm", "units: furlongs"), "units"),
            (
                GOOD.replace(
                    "[ 1., 0., 0., 0., 1., 0., 0., 0., 1. ]",
                    "[ 1., 0., 0., 0., 2., 0., 0., 0., 1. ]",
                ),
                "R",
            ),
            (GOOD.replace("[ -50., 0.5, 0. ]", "[ 0., 0., 0. ]"), "T"),
            (
                GOOD.replace("M2: !!opencv-matrix", "M3: !!opencv-matrix"),
                "M2",
            ),
            (GOOD.replace("image_height: 48\n", ""), "image_height"),
            (GOOD.replace("[ 50., 0., 31.5", "[ -50., 0., 31.5"), "M1"),
        ];
        for (text, field) in cases {
            let e = StereoCalibration::parse(&text, Path::new("bad.yml"))
                .unwrap_err()
                .to_string();
            assert!(
                e.contains(&format!("`{field}`")) && e.contains("bad.yml"),
                "{field}: {e}"
            );
        }
        let e = StereoCalibration::load(Path::new("/nonexistent/c.yml")).unwrap_err();
        assert!(e.to_string().contains("/nonexistent/c.yml"));
    }

    #[test]
    fn wrong_frame_size_is_an_error_not_a_panic() {
        let c = StereoCalibration::parse(GOOD, Path::new("good.yml")).unwrap();
        let r = Rectifier::new(&c, (64, 48), RectifyOptions::default()).unwrap();
        let (mut a, mut b) = (Gray::default(), Gray::default());
        let e = r
            .rectify(&Gray::new(64, 48), &Gray::new(10, 48), &mut a, &mut b)
            .unwrap_err();
        assert!(e.to_string().contains("right image is 10x48"), "{e}");
    }
}
