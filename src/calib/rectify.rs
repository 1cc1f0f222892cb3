//! Camera geometry for calibration: the OpenCV lens model (radial, tangential, rational and
//! thin-prism terms), point undistortion, Rodrigues rotations and OpenCV's `stereoRectify`
//! (Bouguet's algorithm) reimplemented step by step, so that a file holding only M/D/R/T gives
//! the same R1 R2 P1 P2 Q as OpenCV.

use super::CalibError;

/// A 3x3 matrix, row-major.
pub type Mat3 = [[f64; 3]; 3];
/// A 3x4 projection matrix, row-major.
pub type Mat34 = [[f64; 4]; 3];

pub const IDENTITY: Mat3 = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];

pub fn mat_mul(a: &Mat3, b: &Mat3) -> Mat3 {
    let mut r = [[0.0; 3]; 3];
    for i in 0..3 {
        for j in 0..3 {
            r[i][j] = (0..3).map(|k| a[i][k] * b[k][j]).sum();
        }
    }
    r
}

pub fn transpose(a: &Mat3) -> Mat3 {
    let mut r = [[0.0; 3]; 3];
    for i in 0..3 {
        for j in 0..3 {
            r[i][j] = a[j][i];
        }
    }
    r
}

pub fn mat_vec(a: &Mat3, v: [f64; 3]) -> [f64; 3] {
    [
        a[0][0] * v[0] + a[0][1] * v[1] + a[0][2] * v[2],
        a[1][0] * v[0] + a[1][1] * v[1] + a[1][2] * v[2],
        a[2][0] * v[0] + a[2][1] * v[1] + a[2][2] * v[2],
    ]
}

/// Inverse of a 3x3 matrix, `None` when singular.
pub fn invert(a: &Mat3) -> Option<Mat3> {
    let c00 = a[1][1] * a[2][2] - a[1][2] * a[2][1];
    let c01 = a[1][2] * a[2][0] - a[1][0] * a[2][2];
    let c02 = a[1][0] * a[2][1] - a[1][1] * a[2][0];
    let det = a[0][0] * c00 + a[0][1] * c01 + a[0][2] * c02;
    if det.abs() < 1e-300 || !det.is_finite() {
        return None;
    }
    let inv = 1.0 / det;
    Some([
        [
            c00 * inv,
            (a[0][2] * a[2][1] - a[0][1] * a[2][2]) * inv,
            (a[0][1] * a[1][2] - a[0][2] * a[1][1]) * inv,
        ],
        [
            c01 * inv,
            (a[0][0] * a[2][2] - a[0][2] * a[2][0]) * inv,
            (a[0][2] * a[1][0] - a[0][0] * a[1][2]) * inv,
        ],
        [
            c02 * inv,
            (a[0][1] * a[2][0] - a[0][0] * a[2][1]) * inv,
            (a[0][0] * a[1][1] - a[0][1] * a[1][0]) * inv,
        ],
    ])
}

fn norm(v: [f64; 3]) -> f64 {
    (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt()
}

fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

/// Rotation vector (axis times angle) to matrix.
pub fn rodrigues_to_matrix(r: [f64; 3]) -> Mat3 {
    let theta = norm(r);
    if theta < 1e-300 {
        return IDENTITY;
    }
    let k = [r[0] / theta, r[1] / theta, r[2] / theta];
    let (s, c) = theta.sin_cos();
    let c1 = 1.0 - c;
    [
        [
            c + c1 * k[0] * k[0],
            c1 * k[0] * k[1] - s * k[2],
            c1 * k[0] * k[2] + s * k[1],
        ],
        [
            c1 * k[1] * k[0] + s * k[2],
            c + c1 * k[1] * k[1],
            c1 * k[1] * k[2] - s * k[0],
        ],
        [
            c1 * k[2] * k[0] - s * k[1],
            c1 * k[2] * k[1] + s * k[0],
            c + c1 * k[2] * k[2],
        ],
    ]
}

/// Rotation matrix to rotation vector (the inverse of [`rodrigues_to_matrix`]).
pub fn rodrigues_to_vector(m: &Mat3) -> [f64; 3] {
    let rx = m[2][1] - m[1][2];
    let ry = m[0][2] - m[2][0];
    let rz = m[1][0] - m[0][1];
    let s = ((rx * rx + ry * ry + rz * rz) * 0.25).sqrt();
    let c = ((m[0][0] + m[1][1] + m[2][2] - 1.0) * 0.5).clamp(-1.0, 1.0);
    let theta = s.atan2(c);
    if s == 0.0 && c > 0.0 {
        return [0.0; 3];
    }
    if s < 1e-5 && c < 0.0 {
        // Rotation by ~pi: the axis from the diagonal of (R + I) / 2.
        let axis = |i: usize| ((m[i][i] + 1.0) * 0.5).max(0.0).sqrt();
        let mut a = [axis(0), axis(1), axis(2)];
        if m[0][1] < 0.0 {
            a[1] = -a[1];
        }
        if m[0][2] < 0.0 {
            a[2] = -a[2];
        }
        return [a[0] * theta, a[1] * theta, a[2] * theta];
    }
    let f = theta / (2.0 * s);
    [rx * f, ry * f, rz * f]
}

/// OpenCV's lens distortion model: `k1 k2 p1 p2 [k3 [k4 k5 k6 [s1 s2 s3 s4]]]`. The tilted
/// sensor terms (`tauX tauY`, 14 coefficients) are accepted only when zero.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Distortion {
    pub k: [f64; 6],
    pub p: [f64; 2],
    pub s: [f64; 4],
}

impl Distortion {
    /// From an OpenCV coefficient vector of 0, 4, 5, 8, 12 or 14 values; `name` names the field
    /// in errors.
    pub fn from_coeffs(c: &[f64], name: &str) -> Result<Self, String> {
        if !matches!(c.len(), 0 | 4 | 5 | 8 | 12 | 14) {
            return Err(format!(
                "{name} has {} coefficients; OpenCV uses 4, 5, 8, 12 or 14",
                c.len()
            ));
        }
        if c.len() == 14 && (c[12] != 0.0 || c[13] != 0.0) {
            return Err(format!(
                "{name}: the tilted-sensor model (tauX, tauY) is not supported"
            ));
        }
        let g = |i: usize| c.get(i).copied().unwrap_or(0.0);
        Ok(Distortion {
            k: [g(0), g(1), g(4), g(5), g(6), g(7)],
            p: [g(2), g(3)],
            s: [g(8), g(9), g(10), g(11)],
        })
    }

    /// Distorts a normalised point (OpenCV's `projectPoints` model).
    #[inline]
    pub fn distort(&self, x: f64, y: f64) -> (f64, f64) {
        let [k1, k2, k3, k4, k5, k6] = self.k;
        let [p1, p2] = self.p;
        let [s1, s2, s3, s4] = self.s;
        let x2 = x * x;
        let y2 = y * y;
        let r2 = x2 + y2;
        let xy2 = 2.0 * x * y;
        let kr = (1.0 + ((k3 * r2 + k2) * r2 + k1) * r2) / (1.0 + ((k6 * r2 + k5) * r2 + k4) * r2);
        (
            x * kr + p1 * xy2 + p2 * (r2 + 2.0 * x2) + s1 * r2 + s2 * r2 * r2,
            y * kr + p1 * (r2 + 2.0 * y2) + p2 * xy2 + s3 * r2 + s4 * r2 * r2,
        )
    }

    pub fn is_zero(&self) -> bool {
        self.k
            .iter()
            .chain(&self.p)
            .chain(&self.s)
            .all(|&v| v == 0.0)
    }

    /// Inverts [`Distortion::distort`] by OpenCV's fixed-point iteration (`undistortPoints`),
    /// `iterations` rounds from the distorted point.
    pub fn undistort(&self, xd: f64, yd: f64, iterations: usize) -> (f64, f64) {
        let [k1, k2, k3, k4, k5, k6] = self.k;
        let [p1, p2] = self.p;
        let [s1, s2, s3, s4] = self.s;
        let (mut x, mut y) = (xd, yd);
        if self.is_zero() {
            return (x, y);
        }
        for _ in 0..iterations {
            let r2 = x * x + y * y;
            let icdist =
                (1.0 + ((k6 * r2 + k5) * r2 + k4) * r2) / (1.0 + ((k3 * r2 + k2) * r2 + k1) * r2);
            if icdist < 0.0 {
                // Outside the model's invertible range (OpenCV gives up the same way).
                return (xd, yd);
            }
            let dx = 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x) + s1 * r2 + s2 * r2 * r2;
            let dy = p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y + s3 * r2 + s4 * r2 * r2;
            x = (xd - dx) * icdist;
            y = (yd - dy) * icdist;
        }
        (x, y)
    }
}

/// One camera: intrinsics matrix and lens distortion.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Camera {
    pub k: Mat3,
    pub dist: Distortion,
}

impl Camera {
    /// Pixel to normalised undistorted coordinates (`undistortPoints` with no R, no P).
    pub fn normalize(&self, u: f64, v: f64, iterations: usize) -> (f64, f64) {
        let k = &self.k;
        let y = (v - k[1][2]) / k[1][1];
        let x = (u - k[0][2] - k[0][1] * y) / k[0][0];
        self.dist.undistort(x, y, iterations)
    }

    /// Normalised undistorted coordinates to pixel (with distortion).
    pub fn project_normalized(&self, x: f64, y: f64) -> (f64, f64) {
        let (xd, yd) = self.dist.distort(x, y);
        let k = &self.k;
        (
            k[0][0] * xd + k[0][1] * yd + k[0][2],
            k[1][1] * yd + k[1][2],
        )
    }
}

/// Iterations OpenCV's `undistortPoints` runs by default (it is used inside `stereoRectify`).
pub const OPENCV_UNDISTORT_ITERATIONS: usize = 5;
/// Iterations navcam uses when it maps points precisely (converged to ~1e-9 px for real lenses).
pub const PRECISE_UNDISTORT_ITERATIONS: usize = 50;

/// `undistortPoints(src, K, D, R, P)`: an original pixel to the rectified image of `p`.
pub fn undistort_point(
    cam: &Camera,
    r: &Mat3,
    p: &Mat34,
    u: f64,
    v: f64,
    iterations: usize,
) -> (f64, f64) {
    let (x, y) = cam.normalize(u, v, iterations);
    let q = mat_vec(r, [x, y, 1.0]);
    let pr = [
        p[0][0] * q[0] + p[0][1] * q[1] + p[0][2] * q[2],
        p[1][0] * q[0] + p[1][1] * q[1] + p[1][2] * q[2],
        p[2][0] * q[0] + p[2][1] * q[1] + p[2][2] * q[2],
    ];
    (pr[0] / pr[2], pr[1] / pr[2])
}

/// The output of [`stereo_rectify`]: OpenCV's R1 R2 P1 P2 Q.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Rectification {
    pub r1: Mat3,
    pub r2: Mat3,
    pub p1: Mat34,
    pub p2: Mat34,
    pub q: [[f64; 4]; 4],
}

fn inner_outer(cam: &Camera, r: &Mat3, p: &Mat34, size: (usize, usize)) -> ([f64; 4], [f64; 4]) {
    // OpenCV's icvGetRectangles: a 9x9 grid over the image, undistorted into the rectified
    // image; the inscribed (inner) and bounding (outer) rectangles as (x0, y0, x1, y1).
    const N: usize = 9;
    let (w, h) = (size.0 as f64, size.1 as f64);
    let (mut ix0, mut ix1, mut iy0, mut iy1) = (-f64::MAX, f64::MAX, -f64::MAX, f64::MAX);
    let (mut ox0, mut ox1, mut oy0, mut oy1) = (f64::MAX, -f64::MAX, f64::MAX, -f64::MAX);
    for yi in 0..N {
        for xi in 0..N {
            let u = xi as f64 * (w - 1.0) / (N - 1) as f64;
            let v = yi as f64 * (h - 1.0) / (N - 1) as f64;
            let (x, y) = undistort_point(cam, r, p, u, v, OPENCV_UNDISTORT_ITERATIONS);
            ox0 = ox0.min(x);
            ox1 = ox1.max(x);
            oy0 = oy0.min(y);
            oy1 = oy1.max(y);
            if xi == 0 {
                ix0 = ix0.max(x);
            }
            if xi == N - 1 {
                ix1 = ix1.min(x);
            }
            if yi == 0 {
                iy0 = iy0.max(y);
            }
            if yi == N - 1 {
                iy1 = iy1.min(y);
            }
        }
    }
    ([ix0, iy0, ix1, iy1], [ox0, oy0, ox1, oy1])
}

/// OpenCV's `stereoRectify` with `CALIB_ZERO_DISPARITY` (its default flags) for horizontal
/// rigs, output size = input size. `alpha`: `None` is OpenCV's `alpha = -1` (no extra scaling:
/// the rectified focal length is the mean of the two vertical focal lengths); `Some(a)` with
/// `a` in `[0, 1]` scales like OpenCV (0: only valid pixels visible, 1: all source pixels kept).
pub fn stereo_rectify(
    cam1: &Camera,
    cam2: &Camera,
    size: (usize, usize),
    r: &Mat3,
    t: [f64; 3],
    alpha: Option<f64>,
) -> Result<Rectification, CalibError> {
    let geometry = |reason: &str| CalibError::Geometry {
        reason: reason.to_owned(),
    };
    let (nx, ny) = (size.0 as f64, size.1 as f64);
    let mut om = rodrigues_to_vector(r);
    for v in &mut om {
        *v *= -0.5;
    }
    let r_r = rodrigues_to_matrix(om);
    let tt = mat_vec(&r_r, t);
    let idx = if tt[0].abs() > tt[1].abs() { 0 } else { 1 };
    if idx != 0 {
        return Err(geometry(
            "T is mostly vertical: navcam supports side-by-side (horizontal) stereo only",
        ));
    }
    let c = tt[idx];
    let nt = norm(tt);
    if nt <= 0.0 || !nt.is_finite() {
        return Err(geometry("T (translation between the cameras) is zero"));
    }
    let mut uu = [0.0; 3];
    uu[idx] = if c > 0.0 { 1.0 } else { -1.0 };
    let mut ww = cross(tt, uu);
    let nw = norm(ww);
    if nw > 0.0 {
        let s = (c.abs() / nt).acos() / nw;
        for v in &mut ww {
            *v *= s;
        }
    }
    let w_r = rodrigues_to_matrix(ww);
    let r1 = mat_mul(&w_r, &transpose(&r_r));
    let r2 = mat_mul(&w_r, &r_r);
    let t2 = mat_vec(&r2, t);

    // Horizontal stereo: the new focal length is the mean of the vertical focal lengths.
    let mut fc_new = (cam1.k[1][1] + cam2.k[1][1]) * 0.5;
    let mut cc_new = [[0.0f64; 2]; 2];
    for (k, (cam, rk)) in [(cam1, &r1), (cam2, &r2)].into_iter().enumerate() {
        // The image corners, undistorted (OpenCV does this in float32), rotated and projected
        // with focal fc_new and a zero principal point; their mean gives the principal point.
        let mut sum = [0.0f64; 2];
        for i in 0..4 {
            let u = ((i % 2) as f64 * (nx - 1.0)) as f32 as f64;
            let v = ((i / 2) as f64 * (ny - 1.0)) as f32 as f64;
            let (x, y) = cam.normalize(u, v, OPENCV_UNDISTORT_ITERATIONS);
            let (x, y) = (x as f32 as f64, y as f32 as f64);
            let q = mat_vec(rk, [x, y, 1.0]);
            // projectPoints writes float32 points; their mean is taken in double.
            sum[0] += (fc_new * q[0] / q[2]) as f32 as f64;
            sum[1] += (fc_new * q[1] / q[2]) as f32 as f64;
        }
        cc_new[k] = [
            (nx - 1.0) / 2.0 - sum[0] / 4.0,
            (ny - 1.0) / 2.0 - sum[1] / 4.0,
        ];
    }
    // CALIB_ZERO_DISPARITY: both principal points are the mean of the two.
    let cx = (cc_new[0][0] + cc_new[1][0]) * 0.5;
    let cy = (cc_new[0][1] + cc_new[1][1]) * 0.5;
    let mut p1 = [
        [fc_new, 0.0, cx, 0.0],
        [0.0, fc_new, cy, 0.0],
        [0.0, 0.0, 1.0, 0.0],
    ];
    let mut p2 = p1;
    p2[0][3] = t2[0] * fc_new;

    let mut s = 1.0;
    if let Some(alpha) = alpha {
        let alpha = alpha.min(1.0);
        let (i1, o1) = inner_outer(cam1, &r1, &p1, size);
        let (i2, o2) = inner_outer(cam2, &r2, &p2, size);
        let (w, h) = (nx, ny);
        let ratios = |r: [f64; 4], f: fn(f64, f64) -> f64, init: f64| {
            let v = [
                cx / (cx - r[0]),
                cy / (cy - r[1]),
                (w - 1.0 - cx) / (r[2] - cx),
                (h - 1.0 - cy) / (r[3] - cy),
            ];
            v.into_iter().fold(init, f)
        };
        let s0 = ratios(i2, f64::max, ratios(i1, f64::max, -f64::MAX));
        let s1 = ratios(o2, f64::min, ratios(o1, f64::min, f64::MAX));
        s = s0 * (1.0 - alpha) + s1 * alpha;
        if !(s.is_finite() && s > 0.0) {
            return Err(geometry("rectification scale for alpha is not finite"));
        }
    }
    fc_new *= s;
    p1[0][0] = fc_new;
    p1[1][1] = fc_new;
    p2[0][0] = fc_new;
    p2[1][1] = fc_new;
    p2[0][3] *= s;
    let tx = t2[0];
    let q = [
        [1.0, 0.0, 0.0, -cx],
        [0.0, 1.0, 0.0, -cy],
        [0.0, 0.0, 0.0, fc_new],
        [0.0, 0.0, -1.0 / tx, 0.0],
    ];
    Ok(Rectification { r1, r2, p1, p2, q })
}

#[cfg(test)]
#[allow(clippy::needless_range_loop)]
mod tests {
    use super::*;

    #[test]
    fn rodrigues_roundtrip() {
        for r in [
            [0.1, -0.2, 0.05],
            [0.0, 0.0, 1e-9],
            [1.0, 2.0, -0.5],
            [0.0, 3.0, 0.0],
        ] {
            let m = rodrigues_to_matrix(r);
            let back = rodrigues_to_vector(&m);
            let m2 = rodrigues_to_matrix(back);
            for i in 0..3 {
                for j in 0..3 {
                    assert!((m[i][j] - m2[i][j]).abs() < 1e-9, "{r:?}");
                }
            }
        }
        let m = rodrigues_to_matrix([0.0, 0.0, std::f64::consts::FRAC_PI_2]);
        assert!((m[1][0] - 1.0).abs() < 1e-12 && (m[0][1] + 1.0).abs() < 1e-12);
    }

    #[test]
    fn undistort_inverts_distort() {
        let d = Distortion::from_coeffs(&[-0.28, 0.1, 0.001, -0.0005, -0.01], "D").unwrap();
        for &(x, y) in &[(0.3, -0.2), (-0.5, 0.4), (0.0, 0.0), (0.6, 0.45)] {
            let (xd, yd) = d.distort(x, y);
            let (xu, yu) = d.undistort(xd, yd, PRECISE_UNDISTORT_ITERATIONS);
            assert!(
                (xu - x).abs() < 1e-9 && (yu - y).abs() < 1e-9,
                "{x} {y} -> {xu} {yu}"
            );
        }
        assert!(
            Distortion::from_coeffs(&[1.0; 7], "D1")
                .unwrap_err()
                .contains("D1")
        );
        assert!(Distortion::from_coeffs(&[0.1; 14], "D2").is_err());
    }

    #[test]
    fn invert_matrix() {
        let a = [[2.0, 1.0, 0.5], [0.0, 3.0, -1.0], [1.0, 0.0, 4.0]];
        let p = mat_mul(&a, &invert(&a).unwrap());
        for i in 0..3 {
            for j in 0..3 {
                assert!((p[i][j] - IDENTITY[i][j]).abs() < 1e-12);
            }
        }
        assert!(invert(&[[1.0, 2.0, 3.0], [2.0, 4.0, 6.0], [0.0, 0.0, 1.0]]).is_none());
    }

    #[test]
    fn ideal_rig_rectifies_to_itself() {
        let k = [[500.0, 0.0, 319.5], [0.0, 500.0, 239.5], [0.0, 0.0, 1.0]];
        let cam = Camera {
            k,
            dist: Distortion::default(),
        };
        let r = stereo_rectify(&cam, &cam, (640, 480), &IDENTITY, [-0.05, 0.0, 0.0], None).unwrap();
        for i in 0..3 {
            for j in 0..3 {
                assert!((r.r1[i][j] - IDENTITY[i][j]).abs() < 1e-12);
            }
        }
        assert!((r.p1[0][0] - 500.0).abs() < 1e-9);
        assert!((r.p1[0][2] - 319.5).abs() < 1e-4 && (r.p1[1][2] - 239.5).abs() < 1e-4);
        assert!((r.p2[0][3] + 25.0).abs() < 1e-9);
        let e = stereo_rectify(&cam, &cam, (640, 480), &IDENTITY, [0.0, 0.05, 0.0], None);
        assert!(e.is_err());
    }
}
