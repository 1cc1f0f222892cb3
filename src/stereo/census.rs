//! The census transform: each pixel becomes a bit string saying which neighbours in a window
//! are darker than it. Matching costs are then Hamming distances, which are robust to gain,
//! offset and vignetting differences between the two webcams (their auto-exposure differs).
//!
//! Windows up to 64 bits (e.g. 9x7 = 62 bits, 7x7, 5x5) are stored as one `u64` per pixel.
//! Borders replicate the edge pixels. The comparisons run in `u8` lanes into eight byte planes
//! per row (written so the compiler vectorises them over `x`; on x86_64 with AVX2 a copy
//! compiled for AVX2 runs), which are then interleaved into the `u64`s.

use crate::image::Gray;

/// A census window of `width x height` (both odd, at most 64 pixels in all).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct CensusWindow {
    pub width: usize,
    pub height: usize,
}

impl CensusWindow {
    /// The classic 9x7 window (62 bits).
    pub const W9X7: CensusWindow = CensusWindow {
        width: 9,
        height: 7,
    };

    /// Number of bits per pixel (the window minus its centre).
    pub fn bits(&self) -> usize {
        self.width * self.height - 1
    }

    /// Whether the window fits the `u64` representation.
    pub fn is_valid(&self) -> bool {
        self.width % 2 == 1 && self.height % 2 == 1 && self.bits() >= 1 && self.bits() <= 64
    }
}

/// Computes census bit strings into a preallocated buffer.
#[derive(Clone, Debug)]
pub struct Census {
    window: CensusWindow,
    width: usize,
    /// Rows padded by `window.width / 2` replicated pixels on each side.
    padded: Vec<u8>,
    /// Eight byte planes of one row's bits.
    planes: Vec<u8>,
}

impl Census {
    pub fn new(window: CensusWindow, width: usize) -> Self {
        let r = window.width / 2;
        Census {
            window,
            width,
            padded: vec![0; window.height * (width + 2 * r)],
            planes: vec![0; 8 * width],
        }
    }

    /// Census of rows `rows` of `img` into `out` (`out[(y - rows.start) * width + x]`).
    pub fn transform(&mut self, img: &Gray, rows: std::ops::Range<usize>, out: &mut [u64]) {
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("avx2") {
            // SAFETY: AVX2 is present.
            unsafe { self.transform_avx2(img, rows, out) };
            return;
        }
        self.transform_generic(img, rows, out);
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    unsafe fn transform_avx2(&mut self, img: &Gray, rows: std::ops::Range<usize>, out: &mut [u64]) {
        self.transform_generic(img, rows, out);
    }

    #[inline(always)]
    fn transform_generic(&mut self, img: &Gray, rows: std::ops::Range<usize>, out: &mut [u64]) {
        let (w, h) = img.size();
        assert_eq!(w, self.width);
        let rx = self.window.width / 2;
        let ry = self.window.height / 2;
        let pw = w + 2 * rx;
        let start = rows.start;
        for y in rows {
            // Replicate-padded copies of the window's rows.
            for j in 0..self.window.height {
                let sy = (y + j).saturating_sub(ry).min(h - 1);
                let src = img.row(sy);
                let dst = &mut self.padded[j * pw..(j + 1) * pw];
                dst[rx..rx + w].copy_from_slice(src);
                let (first, last) = (src[0], src[w - 1]);
                dst[..rx].fill(first);
                dst[rx + w..].fill(last);
            }
            // Comparisons in u8 lanes, eight neighbours per byte plane: bit k of plane g is
            // neighbour 8g + k in row-major window order (the centre skipped).
            let (padded, planes) = (&self.padded, &mut self.planes);
            planes.fill(0);
            let centre = &padded[ry * pw + rx..ry * pw + rx + w];
            let mut bit = 0usize;
            for j in 0..self.window.height {
                for i in 0..self.window.width {
                    if i == rx && j == ry {
                        continue;
                    }
                    let nb = &padded[j * pw + i..j * pw + i + w];
                    let plane = &mut planes[(bit / 8) * w..(bit / 8 + 1) * w];
                    let k = (bit % 8) as u32;
                    for ((o, &c), &n) in plane.iter_mut().zip(centre).zip(nb) {
                        *o |= ((n < c) as u8) << k;
                    }
                    bit += 1;
                }
            }
            let o = &mut out[(y - start) * w..(y - start + 1) * w];
            let pl = |g: usize| &planes[g * w..(g + 1) * w];
            let (p0, p1, p2, p3, p4, p5, p6, p7) =
                (pl(0), pl(1), pl(2), pl(3), pl(4), pl(5), pl(6), pl(7));
            for x in 0..w {
                o[x] = u64::from_le_bytes([p0[x], p1[x], p2[x], p3[x], p4[x], p5[x], p6[x], p7[x]]);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bits_say_which_neighbours_are_darker() {
        // 3x3 window on a ramp increasing to the right: the left column is darker.
        let img =
            Gray::from_vec(4, 3, vec![10, 20, 30, 40, 10, 20, 30, 40, 10, 20, 30, 40]).unwrap();
        let mut c = Census::new(
            CensusWindow {
                width: 3,
                height: 3,
            },
            4,
        );
        let mut out = vec![0u64; 12];
        c.transform(&img, 0..3, &mut out);
        // Bit k is neighbour k in row-major window order without the centre. For (1,1):
        // neighbours (0,0) (1,0) (2,0) (0,1) (2,1) (0,2) (1,2) (2,2) -> 1 0 0 1 0 1 0 0.
        assert_eq!(out[4 + 1], 0b0010_1001);
        // At the left border the replicated column equals the centre: not darker.
        assert_eq!(out[4], 0);
        assert!(CensusWindow::W9X7.is_valid() && CensusWindow::W9X7.bits() == 62);
        assert!(
            !CensusWindow {
                width: 9,
                height: 9
            }
            .is_valid()
        );
    }
}
