//! The thesis's baseline: block matching by the sum of absolute differences (its eq. 2.26),
//! `SAD(x, y, d) = sum over the window W of |I_l(x+i, y+j) - I_r(x+i-d, y+j)|`, winner takes all.
//!
//! Window sums are updated incrementally (a running column sum per pixel and disparity, then a
//! running sum along the row), so the cost is independent of the window size. Added to the
//! thesis's formula: a uniqueness test and parabolic sub-pixel refinement, both optional.
//! Rows beyond the image are replicated; disparities reaching beyond its left edge get the
//! largest absolute difference.

use super::{INVALID, StereoError};
use crate::image::{FloatMap, Gray};

/// Parameters of the SAD block matcher.
#[derive(Clone, Debug, PartialEq)]
pub struct SadParams {
    /// Disparities searched, `0..num_disp`.
    pub num_disp: usize,
    /// Side of the square window (odd, 3..=15).
    pub window: usize,
    /// Uniqueness margin in percent (as OpenCV's StereoBM); 0 disables.
    pub uniqueness: u32,
    /// Parabolic sub-pixel refinement.
    pub subpixel: bool,
}

impl Default for SadParams {
    fn default() -> Self {
        SadParams {
            num_disp: 64,
            window: 9,
            uniqueness: 15,
            subpixel: true,
        }
    }
}

/// SAD block matcher with its buffers allocated for one size.
pub struct SadMatcher {
    params: SadParams,
    width: usize,
    height: usize,
    colsum: Vec<u16>,
    rowsum: Vec<u16>,
    rev: Vec<u8>,
    ad: Vec<u16>,
}

impl SadMatcher {
    pub fn new(width: usize, height: usize, params: SadParams) -> Result<Self, StereoError> {
        if width < 2
            || height < 2
            || width > crate::image::MAX_SIDE
            || height > crate::image::MAX_SIDE
        {
            return Err(StereoError::BadSize { width, height });
        }
        if params.window % 2 == 0 || !(3..=15).contains(&params.window) {
            return Err(StereoError::BadParam(format!(
                "SAD window {} (odd, 3..=15)",
                params.window
            )));
        }
        if params.num_disp == 0 || params.num_disp > 1024 {
            return Err(StereoError::BadParam(format!(
                "num_disp {} (1..=1024)",
                params.num_disp
            )));
        }
        let d = params.num_disp;
        Ok(SadMatcher {
            params,
            width,
            height,
            colsum: vec![0; width * d],
            rowsum: vec![0; width * d],
            rev: vec![0; width + d],
            ad: vec![0; width * d],
        })
    }

    pub fn params(&self) -> &SadParams {
        &self.params
    }

    /// Absolute differences of row `y` for every pixel and disparity into `ad`.
    #[inline(always)]
    fn abs_diff_row(&mut self, left: &Gray, right: &Gray, y: usize) {
        let (w, d) = (self.width, self.params.num_disp);
        let (l, r) = (left.row(y), right.row(y));
        for (k, v) in self.rev[..w].iter_mut().enumerate() {
            *v = r[w - 1 - k];
        }
        self.rev[w..].fill(0);
        for x in 0..w {
            let lv = l[x];
            let base = w - 1 - x;
            let src = &self.rev[base..base + d];
            let dst = &mut self.ad[x * d..(x + 1) * d];
            for (o, &rv) in dst.iter_mut().zip(src) {
                *o = lv.abs_diff(rv) as u16;
            }
            if x + 1 < d {
                dst[x + 1..].fill(255);
            }
        }
    }

    /// Matches a rectified pair into `out`: disparity in pixels, [`INVALID`] where none.
    pub fn compute(
        &mut self,
        left: &Gray,
        right: &Gray,
        out: &mut FloatMap,
    ) -> Result<(), StereoError> {
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("avx2") {
            // SAFETY: AVX2 is present. The same code, vectorised by the compiler for AVX2.
            return unsafe { self.compute_avx2(left, right, out) };
        }
        self.compute_generic(left, right, out)
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    unsafe fn compute_avx2(
        &mut self,
        left: &Gray,
        right: &Gray,
        out: &mut FloatMap,
    ) -> Result<(), StereoError> {
        self.compute_generic(left, right, out)
    }

    #[inline(always)]
    fn compute_generic(
        &mut self,
        left: &Gray,
        right: &Gray,
        out: &mut FloatMap,
    ) -> Result<(), StereoError> {
        let (w, h, d) = (self.width, self.height, self.params.num_disp);
        for (what, img) in [("left", left), ("right", right)] {
            if img.size() != (w, h) {
                return Err(StereoError::SizeMismatch {
                    what,
                    got: img.size(),
                    want: (w, h),
                });
            }
        }
        out.reshape(w, h);
        let r = self.params.window / 2;
        let clamp_row = |y: isize| y.clamp(0, h as isize - 1) as usize;
        // Column sums of the window around row 0.
        self.colsum.fill(0);
        for j in -(r as isize)..=(r as isize) {
            self.abs_diff_row(left, right, clamp_row(j));
            for (c, &a) in self.colsum.iter_mut().zip(&self.ad) {
                *c += a;
            }
        }
        for y in 0..h {
            if y > 0 {
                self.abs_diff_row(left, right, clamp_row(y as isize + r as isize));
                for (c, &a) in self.colsum.iter_mut().zip(&self.ad) {
                    *c = c.wrapping_add(a);
                }
                self.abs_diff_row(left, right, clamp_row(y as isize - r as isize - 1));
                for (c, &a) in self.colsum.iter_mut().zip(&self.ad) {
                    *c = c.wrapping_sub(a);
                }
            }
            // Row sums: the window along x, borders replicated.
            let cx = |x: isize| x.clamp(0, w as isize - 1) as usize;
            let (rowsum, colsum) = (&mut self.rowsum, &self.colsum);
            rowsum[..d].fill(0);
            for i in -(r as isize)..=(r as isize) {
                let src = &colsum[cx(i) * d..(cx(i) + 1) * d];
                for (o, &c) in rowsum[..d].iter_mut().zip(src) {
                    *o += c;
                }
            }
            for x in 1..w {
                let (done, rest) = rowsum.split_at_mut(x * d);
                let prev = &done[(x - 1) * d..];
                let add = &colsum[cx(x as isize + r as isize) * d..][..d];
                let sub = &colsum[cx(x as isize - r as isize - 1) * d..][..d];
                for i in 0..d {
                    rest[i] = prev[i].wrapping_add(add[i]).wrapping_sub(sub[i]);
                }
            }
            let orow = out.row_mut(y);
            for (x, o) in orow.iter_mut().enumerate() {
                let s = &rowsum[x * d..(x + 1) * d];
                let m = *s.iter().min().expect("num_disp > 0");
                let best = s.iter().position(|&v| v == m).expect("min exists");
                if best > x {
                    *o = INVALID;
                    continue;
                }
                let u = self.params.uniqueness.min(99);
                if u > 0 {
                    // The best cost more than one disparity away must be clearly worse; a tie
                    // is not (a uniform pair costs 0 at every disparity).
                    let before = s[..best.saturating_sub(1)].iter().min().copied();
                    let after = s.get(best + 2..).and_then(|t| t.iter().min().copied());
                    let second = before.into_iter().chain(after).min().unwrap_or(u16::MAX);
                    if (second as u32) * (100 - u) <= m as u32 * 100 {
                        *o = INVALID;
                        continue;
                    }
                }
                let mut disp = best as f32;
                if self.params.subpixel && best > 0 && best + 1 < d {
                    let (a, b, c) = (s[best - 1] as i32, m as i32, s[best + 1] as i32);
                    let denom = (a + c - 2 * b).max(1);
                    disp += ((a - c) as f32 / (2 * denom) as f32).clamp(-0.5, 0.5);
                }
                *o = disp;
            }
        }
        Ok(())
    }
}
