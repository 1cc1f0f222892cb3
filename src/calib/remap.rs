//! Undistort + rectify lookup tables and the fixed-point bilinear remap that applies them.
//!
//! A [`RemapTable`] is built once per eye: for every rectified pixel it stores the index of the
//! top-left source pixel and four bilinear weights in 1/16384 (sub-pixel position quantised to
//! 1/128 px). Applying it ([`RemapTable::apply`]) is a gather and a weighted sum per pixel into
//! a caller-owned image: no allocation, no floating point. Pixels whose source falls outside the
//! original image become 0 (OpenCV's `BORDER_CONSTANT`); partially outside samples weigh only
//! the neighbours inside.

use super::rectify::{Camera, Mat3, Mat34, invert, mat_mul};
use crate::image::Gray;

/// Bits of sub-pixel position per axis.
pub const FRAC_BITS: u32 = 7;
const FRAC: i64 = 1 << FRAC_BITS;
/// Bits of the bilinear weights (their sum is `1 << WEIGHT_BITS` for interior samples).
pub const WEIGHT_BITS: u32 = 2 * FRAC_BITS;

/// One eye's lookup table.
#[derive(Clone, Debug)]
pub struct RemapTable {
    out_w: usize,
    out_h: usize,
    src_w: usize,
    src_h: usize,
    /// Per rectified pixel: index of the top-left source pixel of the 2x2 neighbourhood.
    idx: Vec<u32>,
    /// Per rectified pixel: weights of (x0,y0), (x0+1,y0), (x0,y0+1), (x0+1,y0+1).
    w: Vec<[u16; 4]>,
    /// Per rectified pixel: the quantised source position in 1/128 px (for inspection, tests
    /// and point mapping); `i32::MIN` where it is undefined.
    pos: Vec<(i32, i32)>,
    /// Number of rectified pixels with a source inside the original image.
    valid: usize,
}

/// The source position (in original pixels) of rectified pixel `(u, v)` for a camera, its
/// rectifying rotation `r` and new projection `p`: OpenCV's `initUndistortRectifyMap` formula.
#[derive(Clone, Copy, Debug)]
pub struct MapFn {
    cam: Camera,
    ir: Mat3,
}

impl MapFn {
    /// `None` when `P[:, :3] * R` is singular.
    pub fn new(cam: &Camera, r: &Mat3, p: &Mat34) -> Option<Self> {
        let p3 = [
            [p[0][0], p[0][1], p[0][2]],
            [p[1][0], p[1][1], p[1][2]],
            [p[2][0], p[2][1], p[2][2]],
        ];
        Some(MapFn {
            cam: *cam,
            ir: invert(&mat_mul(&p3, r))?,
        })
    }

    /// Source pixel of rectified pixel `(u, v)`, `None` behind the camera.
    #[inline]
    pub fn source(&self, u: f64, v: f64) -> Option<(f64, f64)> {
        let ir = &self.ir;
        let x = ir[0][0] * u + ir[0][1] * v + ir[0][2];
        let y = ir[1][0] * u + ir[1][1] * v + ir[1][2];
        let w = ir[2][0] * u + ir[2][1] * v + ir[2][2];
        if w.abs() < 1e-12 {
            return None;
        }
        let (x, y) = (x / w, y / w);
        let (xd, yd) = self.cam.dist.distort(x, y);
        let k = &self.cam.k;
        // initUndistortRectifyMap ignores the skew term; so do we (calibrations have none).
        Some((k[0][0] * xd + k[0][2], k[1][1] * yd + k[1][2]))
    }
}

impl RemapTable {
    /// Builds the table for an `out_w x out_h` rectified image from a `src_w x src_h` original
    /// (both at least 2x2; the caller checks).
    pub fn new(map: &MapFn, src_w: usize, src_h: usize, out_w: usize, out_h: usize) -> Self {
        let n = out_w * out_h;
        let mut idx = vec![0u32; n];
        let mut w = vec![[0u16; 4]; n];
        let mut pos = vec![(i32::MIN, i32::MIN); n];
        let mut valid = 0;
        let limit = (src_w.max(src_h) as f64 + 2.0) * FRAC as f64 * 4.0;
        for v in 0..out_h {
            for u in 0..out_w {
                let i = v * out_w + u;
                let Some((sx, sy)) = map.source(u as f64, v as f64) else {
                    continue;
                };
                let (qx, qy) = (sx * FRAC as f64, sy * FRAC as f64);
                if !(qx.is_finite() && qy.is_finite()) || qx.abs() > limit || qy.abs() > limit {
                    continue;
                }
                let (qx, qy) = (qx.round() as i64, qy.round() as i64);
                pos[i] = (qx as i32, qy as i32);
                let (x0, y0) = (qx.div_euclid(FRAC), qy.div_euclid(FRAC));
                let (fx, fy) = (qx.rem_euclid(FRAC), qy.rem_euclid(FRAC));
                // Bilinear weights of the four neighbours; those outside the image weigh 0.
                let mut nb = [
                    (x0, y0, (FRAC - fx) * (FRAC - fy)),
                    (x0 + 1, y0, fx * (FRAC - fy)),
                    (x0, y0 + 1, (FRAC - fx) * fy),
                    (x0 + 1, y0 + 1, fx * fy),
                ];
                let inside = |x: i64, y: i64| {
                    x >= 0 && y >= 0 && (x as usize) < src_w && (y as usize) < src_h
                };
                for e in &mut nb {
                    if !inside(e.0, e.1) {
                        e.2 = 0;
                    }
                }
                if nb.iter().all(|e| e.2 == 0) {
                    continue;
                }
                if sx >= 0.0 && sy >= 0.0 && sx <= (src_w - 1) as f64 && sy <= (src_h - 1) as f64 {
                    valid += 1;
                }
                // Base of the 2x2 block that is read: clamped so every read is in bounds, the
                // weights moved to the neighbours' positions relative to it.
                let bx = x0.clamp(0, src_w as i64 - 2);
                let by = y0.clamp(0, src_h as i64 - 2);
                let mut ww = [0u16; 4];
                for &(x, y, wt) in &nb {
                    if wt == 0 {
                        continue;
                    }
                    let slot = ((y - by) * 2 + (x - bx)) as usize;
                    ww[slot] += wt as u16;
                }
                idx[i] = (by as usize * src_w + bx as usize) as u32;
                w[i] = ww;
            }
        }
        RemapTable {
            out_w,
            out_h,
            src_w,
            src_h,
            idx,
            w,
            pos,
            valid,
        }
    }

    /// `(width, height)` of the rectified image.
    pub fn out_size(&self) -> (usize, usize) {
        (self.out_w, self.out_h)
    }

    /// `(width, height)` of the original image the table reads.
    pub fn src_size(&self) -> (usize, usize) {
        (self.src_w, self.src_h)
    }

    /// Fraction of rectified pixels whose source lies inside the original image.
    pub fn valid_fraction(&self) -> f64 {
        self.valid as f64 / (self.out_w * self.out_h).max(1) as f64
    }

    /// The source position (original pixels, quantised to 1/128 px) that rectified pixel
    /// `(u, v)` samples, or `None` where it has no source.
    pub fn source_of(&self, u: usize, v: usize) -> Option<(f64, f64)> {
        let (x, y) = *self.pos.get(v * self.out_w + u)?;
        (x != i32::MIN).then(|| (x as f64 / FRAC as f64, y as f64 / FRAC as f64))
    }

    /// Remaps `src` (the original image, of [`RemapTable::src_size`]) into `dst`, which is
    /// reshaped to [`RemapTable::out_size`] (no allocation once it has that size). The caller
    /// checks the source size; a wrong size panics in debug builds only through slice bounds.
    pub fn apply(&self, src: &Gray, dst: &mut Gray) {
        debug_assert_eq!(src.size(), (self.src_w, self.src_h));
        dst.reshape(self.out_w, self.out_h);
        let s = src.data();
        let sw = self.src_w;
        let half = 1u32 << (WEIGHT_BITS - 1);
        for ((d, &i), w) in dst.data_mut().iter_mut().zip(&self.idx).zip(&self.w) {
            let i = i as usize;
            let acc = w[0] as u32 * s[i] as u32
                + w[1] as u32 * s[i + 1] as u32
                + w[2] as u32 * s[i + sw] as u32
                + w[3] as u32 * s[i + sw + 1] as u32;
            *d = ((acc + half) >> WEIGHT_BITS) as u8;
        }
    }
}
