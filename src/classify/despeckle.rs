//! Speckle removal for floor masks from outside: masks drawn by another segmenter (the thesis's
//! PSPNet), a label tool or a noisy renderer carry specks, small holes in the floor and small
//! floor islands on the walls, that the mask's geometry ([`super::geometry`]) reads as
//! obstacles' feet: on test-v2's masks with 2 % salt-and-pepper noise its label rule falls from
//! 90 % to 69 % (`models/README.md`, "Noisy masks").
//!
//! [`Despeckle`] labels the 4-connected regions of floor and of non-floor once per mask and
//! flips those under a minimum area: any small floor region, and any small non-floor region that
//! does not touch the frame's edge (a region at the edge may be an obstacle reaching into the
//! view, so it is kept however small). The area is given at 320x240 and scaled with the mask.
//! Buffers are allocated for a mask size once and reused.

use crate::image::Gray;

/// Region labelling and speckle removal for floor masks (`>= 128` floor).
#[derive(Default)]
pub struct Despeckle {
    /// Least area of a region kept, in pixels of a 320x240 mask.
    min_area: usize,
    /// Per pixel: whether it has been assigned to a region.
    seen: Vec<bool>,
    /// The pixels of the region being grown (also its flood-fill queue).
    region: Vec<u32>,
    out: Gray,
}

impl Despeckle {
    /// Removes regions under `min_area` pixels (at 320x240; 0 keeps every region).
    pub fn new(min_area: usize) -> Despeckle {
        Despeckle {
            min_area,
            ..Despeckle::default()
        }
    }

    /// The least area kept, at 320x240.
    pub fn min_area(&self) -> usize {
        self.min_area
    }

    /// `mask` with its specks flipped (floor 255, other 0).
    pub fn clean(&mut self, mask: &Gray) -> &Gray {
        let (w, h) = mask.size();
        self.out.reshape(w, h);
        for (o, &v) in self.out.data_mut().iter_mut().zip(mask.data()) {
            *o = if v >= 128 { 255 } else { 0 };
        }
        let min = (self.min_area * w * h).div_ceil(320 * 240);
        if min <= 1 || w == 0 || h == 0 {
            return &self.out;
        }
        let n = w * h;
        if self.seen.len() != n {
            self.seen = vec![false; n];
            self.region = Vec::with_capacity(n);
        } else {
            self.seen.fill(false);
        }
        for start in 0..n {
            if self.seen[start] {
                continue;
            }
            let value = self.out.data()[start];
            self.region.clear();
            self.region.push(start as u32);
            self.seen[start] = true;
            let mut at_edge = false;
            let mut next = 0;
            while next < self.region.len() {
                let i = self.region[next] as usize;
                next += 1;
                let (x, y) = (i % w, i / w);
                at_edge |= x == 0 || y == 0 || x == w - 1 || y == h - 1;
                let visit = |j: usize, seen: &mut [bool], region: &mut Vec<u32>| {
                    if !seen[j] && self.out.data()[j] == value {
                        seen[j] = true;
                        region.push(j as u32);
                    }
                };
                if x > 0 {
                    visit(i - 1, &mut self.seen, &mut self.region);
                }
                if x + 1 < w {
                    visit(i + 1, &mut self.seen, &mut self.region);
                }
                if y > 0 {
                    visit(i - w, &mut self.seen, &mut self.region);
                }
                if y + 1 < h {
                    visit(i + w, &mut self.seen, &mut self.region);
                }
            }
            let small = self.region.len() < min;
            if small && (value == 255 || !at_edge) {
                let flipped = 255 - value;
                let data = self.out.data_mut();
                for &i in &self.region {
                    data[i as usize] = flipped;
                }
            }
        }
        &self.out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Floor below row 120 with a box on it, 320x240.
    fn room() -> Gray {
        let mut m = Gray::new(320, 240);
        for y in 120..240 {
            m.row_mut(y).fill(255);
        }
        for y in 150..200 {
            m.row_mut(y)[100..160].fill(0);
        }
        m
    }

    #[test]
    fn specks_go_and_real_regions_stay() {
        let clean = room();
        let mut noisy = clean.clone();
        // Holes in the floor, floor islands on the wall, and a 3x3 blob of each.
        for &(x, y) in &[(10, 130), (200, 230), (300, 121), (50, 10), (250, 100)] {
            noisy.set(x, y, 255 - noisy.get(x, y));
        }
        for y in 170..173 {
            noisy.row_mut(y)[250..253].fill(0);
        }
        for y in 40..43 {
            noisy.row_mut(y)[20..23].fill(255);
        }
        let mut d = Despeckle::new(20);
        assert_eq!(d.clean(&noisy), &clean);
        // The box (3,000 px) stays even with a large minimum.
        assert_eq!(Despeckle::new(2000).clean(&clean), &clean);
    }

    #[test]
    fn small_obstacles_at_the_frames_edge_stay() {
        // A 4x4 corner of an obstacle reaching into the view at the bottom edge: kept; the same
        // inside the floor: removed.
        let clean = room();
        let mut edge = clean.clone();
        for y in 236..240 {
            edge.row_mut(y)[0..4].fill(0);
        }
        let mut d = Despeckle::new(50);
        assert_eq!(d.clean(&edge), &edge);
        let mut inside = clean.clone();
        for y in 200..204 {
            inside.row_mut(y)[200..204].fill(0);
        }
        assert_eq!(d.clean(&inside), &clean);
    }

    #[test]
    fn the_area_scales_with_the_mask_and_zero_keeps_everything() {
        let mut m = Gray::filled(160, 120, 255);
        for y in 50..52 {
            m.row_mut(y)[50..52].fill(0); // 4 px at 160x120 = 16 px at 320x240
        }
        assert_eq!(Despeckle::new(20).clean(&m), &Gray::filled(160, 120, 255));
        assert_eq!(Despeckle::new(12).clean(&m), &m);
        assert_eq!(Despeckle::new(0).clean(&m), &m);
        // Class-index or grey masks come out 0 / 255.
        let grey = Gray::filled(8, 8, 200);
        assert_eq!(Despeckle::new(0).clean(&grey), &Gray::filled(8, 8, 255));
    }
}
