//! The census transform: each pixel becomes a bit string saying which neighbours in a window
//! are darker than it. Matching costs are then Hamming distances, which are robust to gain,
//! offset and vignetting differences between the two webcams (their auto-exposure differs).
//!
//! Windows up to 64 bits (e.g. 9x7 = 62 bits, 7x7, 5x5, or the 9x7 checkerboard of 32 bits
//! the matcher uses) are stored as byte planes: per row, plane `g` holds bits `8g..8g + 8` of
//! every pixel, so that the matcher's Hamming distances are byte-wise XOR and bit counts over
//! contiguous runs of pixels. Borders replicate the edge pixels. The comparisons run in `u8`
//! lanes (written so the compiler vectorises them over `x`; on x86_64 with AVX2 a copy
//! compiled for AVX2 runs).

use crate::image::Gray;

/// A census window of `width x height` (both odd, at most 64 pixels in all).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct CensusWindow {
    pub width: usize,
    pub height: usize,
    /// Checkerboard sampling: only the neighbours at an odd city-block distance from the
    /// centre (`|dx| + |dy|` odd, the four nearest included), about half the bits for the
    /// same support.
    pub sparse: bool,
}

impl CensusWindow {
    /// The classic 9x7 window (62 bits).
    pub const W9X7: CensusWindow = CensusWindow {
        width: 9,
        height: 7,
        sparse: false,
    };

    /// The 9x7 window sampled as a checkerboard (32 bits).
    pub const W9X7_SPARSE: CensusWindow = CensusWindow {
        width: 9,
        height: 7,
        sparse: true,
    };

    /// Whether the neighbour at column `i`, row `j` of the window is compared (the centre is
    /// not).
    pub fn uses(&self, i: usize, j: usize) -> bool {
        let (rx, ry) = (self.width / 2, self.height / 2);
        let dist = i.abs_diff(rx) + j.abs_diff(ry);
        dist > 0 && (!self.sparse || dist % 2 == 1)
    }

    /// Number of bits per pixel (the neighbours compared).
    pub fn bits(&self) -> usize {
        (0..self.height)
            .map(|j| (0..self.width).filter(|&i| self.uses(i, j)).count())
            .sum()
    }

    /// Byte planes per row (`bits / 8` rounded up).
    pub fn planes(&self) -> usize {
        self.bits().div_ceil(8)
    }

    /// Whether the window fits the representation (at most 64 bits, 8 planes).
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

    /// Census of rows `rows` of `img` into `out` as byte planes: bits `8g..8g + 8` of pixel
    /// `x` of row `y` at `out[((y - rows.start) * planes + g) * width + x]`, or at `width - 1 - x`
    /// when `reverse` (rows mirrored, as the matcher wants the right view).
    pub fn transform(
        &mut self,
        img: &Gray,
        rows: std::ops::Range<usize>,
        out: &mut [u8],
        reverse: bool,
    ) {
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("avx2") {
            // SAFETY: AVX2 is present.
            unsafe { self.transform_avx2(img, rows, out, reverse) };
            return;
        }
        self.transform_generic(img, rows, out, reverse);
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    unsafe fn transform_avx2(
        &mut self,
        img: &Gray,
        rows: std::ops::Range<usize>,
        out: &mut [u8],
        reverse: bool,
    ) {
        self.transform_generic(img, rows, out, reverse);
    }

    #[inline(always)]
    fn transform_generic(
        &mut self,
        img: &Gray,
        rows: std::ops::Range<usize>,
        out: &mut [u8],
        reverse: bool,
    ) {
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
            // Eight neighbours per pass, so that each plane byte is stored once; missing
            // neighbours of the last plane point at the centre (never darker than itself).
            let (padded, planes) = (&self.padded, &mut self.planes);
            let cofs = ry * pw + rx;
            let centre = &padded[cofs..cofs + w];
            let mut offs = [cofs; 64];
            let mut bits = 0usize;
            for j in 0..self.window.height {
                for i in 0..self.window.width {
                    if self.window.uses(i, j) {
                        offs[bits] = j * pw + i;
                        bits += 1;
                    }
                }
            }
            for (g, plane) in planes
                .chunks_exact_mut(w)
                .take(bits.div_ceil(8))
                .enumerate()
            {
                let nb: [&[u8]; 8] = std::array::from_fn(|k| {
                    let o = offs[8 * g + k];
                    &padded[o..o + w]
                });
                for (x, (o, &c)) in plane.iter_mut().zip(centre).enumerate() {
                    let mut b = 0u8;
                    for (k, n) in nb.iter().enumerate() {
                        b |= ((n[x] < c) as u8) << k;
                    }
                    *o = b;
                }
            }
            let np = self.window.planes();
            let o = &mut out[(y - start) * np * w..(y - start + 1) * np * w];
            if reverse {
                for (og, pg) in o.chunks_exact_mut(w).zip(planes.chunks_exact(w)) {
                    for (a, &b) in og.iter_mut().zip(pg.iter().rev()) {
                        *a = b;
                    }
                }
            } else {
                o.copy_from_slice(&planes[..np * w]);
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
                sparse: false,
            },
            4,
        );
        // One plane per row (8 bits).
        let mut out = vec![0u8; 12];
        c.transform(&img, 0..3, &mut out, false);
        // Bit k is neighbour k in row-major window order without the centre. For (1,1):
        // neighbours (0,0) (1,0) (2,0) (0,1) (2,1) (0,2) (1,2) (2,2) -> 1 0 0 1 0 1 0 0.
        assert_eq!(out[4 + 1], 0b0010_1001);
        // At the left border the replicated column equals the centre: not darker.
        assert_eq!(out[4], 0);
        let mut rev = vec![0u8; 12];
        c.transform(&img, 0..3, &mut rev, true);
        assert!((0..3).all(|y| (0..4).all(|x| rev[y * 4 + 3 - x] == out[y * 4 + x])));
        // The checkerboard keeps the four nearest neighbours: (1,0) (0,1) (2,1) (1,2).
        let sparse = CensusWindow {
            width: 3,
            height: 3,
            sparse: true,
        };
        assert_eq!(sparse.bits(), 4);
        let mut c = Census::new(sparse, 4);
        c.transform(&img, 0..3, &mut out, false);
        assert_eq!(out[4 + 1], 0b0010);
        assert_eq!(CensusWindow::W9X7_SPARSE.bits(), 32);
        assert_eq!(CensusWindow::W9X7_SPARSE.planes(), 4);
        assert_eq!(CensusWindow::W9X7.planes(), 8);
        assert!(CensusWindow::W9X7.is_valid() && CensusWindow::W9X7.bits() == 62);
        assert!(
            !CensusWindow {
                width: 9,
                height: 9,
                sparse: false,
            }
            .is_valid()
        );
    }
}
