//! Post-processing of disparity maps: speckle removal and edge-aware hole filling.
//!
//! - [`SpeckleFilter`] removes small connected regions of similar disparity (OpenCV's
//!   `filterSpeckles`): isolated blobs are almost always mismatches.
//! - [`HoleFiller`] replaces the thesis's WLS filter. For every invalid pixel it looks for the
//!   nearest valid pixel in 8 directions (Hirschmüller's SGM interpolation) and keeps only the
//!   candidates whose grey level is close to the hole's own (edge-aware: the fill does not leak
//!   across image edges onto another surface). Occluded pixels (failed left-right check) take the
//!   second-lowest kept candidate: an occlusion belongs to the background, the farther surface.
//!   Other holes (ambiguous texture, speckles) take the median of the kept candidates. Near
//!   the left edge, pixels whose disparity would put the match beyond the right image (they have
//!   none) continue the surface from the right: the median of the candidates from that side.
//!
//! Both own their scratch buffers, allocated at construction for one image size.

use super::INVALID;
use super::sgm::Invalid;
use crate::image::{FloatMap, Gray};

/// Removes connected regions of at most `max_size` pixels (4-connected, neighbours within
/// `max_diff` px) by marking them invalid.
pub struct SpeckleFilter {
    width: usize,
    height: usize,
    visited: Vec<u32>,
    generation: u32,
    region: Vec<u32>,
}

impl SpeckleFilter {
    pub fn new(width: usize, height: usize) -> Self {
        SpeckleFilter {
            width,
            height,
            visited: vec![0; width * height],
            generation: 0,
            region: Vec::with_capacity(width * height),
        }
    }

    /// Filters `disp` in place; sets `kind` to [`Invalid::Mismatch`] where it removes pixels.
    /// Returns how many pixels were removed.
    pub fn apply(
        &mut self,
        disp: &mut FloatMap,
        kind: &mut [u8],
        max_size: usize,
        max_diff: f32,
    ) -> usize {
        assert_eq!(disp.size(), (self.width, self.height));
        if max_size == 0 {
            return 0;
        }
        self.generation = self.generation.wrapping_add(1);
        if self.generation == 0 {
            self.visited.fill(0);
            self.generation = 1;
        }
        let g = self.generation;
        let (w, h) = (self.width, self.height);
        let data = disp.data_mut();
        let mut removed = 0;
        for start in 0..w * h {
            if self.visited[start] == g || !data[start].is_finite() {
                continue;
            }
            self.visited[start] = g;
            self.region.clear();
            self.region.push(start as u32);
            let mut head = 0;
            while head < self.region.len() {
                let p = self.region[head] as usize;
                head += 1;
                let v = data[p];
                let (x, y) = (p % w, p / w);
                let mut visit = |q: usize| {
                    if self.visited[q] != g
                        && data[q].is_finite()
                        && (data[q] - v).abs() <= max_diff
                    {
                        self.visited[q] = g;
                        self.region.push(q as u32);
                    }
                };
                if x > 0 {
                    visit(p - 1);
                }
                if x + 1 < w {
                    visit(p + 1);
                }
                if y > 0 {
                    visit(p - w);
                }
                if y + 1 < h {
                    visit(p + w);
                }
            }
            if self.region.len() <= max_size {
                for &p in &self.region {
                    data[p as usize] = INVALID;
                    kind[p as usize] = Invalid::Mismatch as u8;
                }
                removed += self.region.len();
            }
        }
        removed
    }
}

/// The 8 search directions `(dx, dy)`.
const DIRS: [(isize, isize); 8] = [
    (-1, 0),
    (1, 0),
    (0, -1),
    (0, 1),
    (-1, -1),
    (1, -1),
    (-1, 1),
    (1, 1),
];

/// Edge-aware hole filling; see the module documentation.
pub struct HoleFiller {
    width: usize,
    height: usize,
    /// Per direction and pixel (`dir * w * h + p`): the nearest valid disparity (NaN if none) ...
    val: Vec<f32>,
    /// ... and its grey level.
    grey: Vec<u8>,
    /// Grey-level difference above which a candidate is from another surface.
    pub max_grey_diff: u8,
}

impl HoleFiller {
    pub fn new(width: usize, height: usize) -> Self {
        HoleFiller {
            width,
            height,
            val: vec![f32::NAN; width * height * 8],
            grey: vec![0; width * height * 8],
            max_grey_diff: 16,
        }
    }

    /// Fills every invalid pixel of `disp` that has a candidate; `kind` says why each is
    /// invalid ([`Invalid`]); `guide` is the left (reference) image. Returns the number of
    /// pixels filled.
    pub fn apply(&mut self, disp: &mut FloatMap, kind: &[u8], guide: &Gray) -> usize {
        let (w, h) = (self.width, self.height);
        assert_eq!(disp.size(), (w, h));
        assert_eq!(guide.size(), (w, h));
        let g = guide.data();
        let data = disp.data_mut();
        let n = w * h;
        // Directional propagation of the nearest valid pixel: cand(p) = the pixel before p in
        // the direction if it is valid, else that pixel's own candidate.
        for (dir, &(dx, dy)) in DIRS.iter().enumerate() {
            let cv = &mut self.val[dir * n..(dir + 1) * n];
            let cg = &mut self.grey[dir * n..(dir + 1) * n];
            if dy == 0 {
                for y in 0..h {
                    let (mut lv, mut lg) = (f32::NAN, 0u8);
                    for xi in 0..w {
                        let x = if dx > 0 { xi } else { w - 1 - xi };
                        let p = y * w + x;
                        cv[p] = lv;
                        cg[p] = lg;
                        if data[p].is_finite() {
                            (lv, lg) = (data[p], g[p]);
                        }
                    }
                }
                continue;
            }
            for yi in 0..h {
                // Rows in the order that visits the predecessor row first.
                let y = if dy > 0 { yi } else { h - 1 - yi };
                if yi == 0 {
                    cv[y * w..(y + 1) * w].fill(f32::NAN);
                    continue;
                }
                let py = (y as isize - dy) as usize;
                let (prev_v, cur_v, prev_g, cur_g) = if py < y {
                    let (a, b) = cv.split_at_mut(y * w);
                    let (c, e) = cg.split_at_mut(y * w);
                    (
                        &a[py * w..py * w + w],
                        &mut b[..w],
                        &c[py * w..py * w + w],
                        &mut e[..w],
                    )
                } else {
                    let (a, b) = cv.split_at_mut(py * w);
                    let (c, e) = cg.split_at_mut(py * w);
                    (
                        &b[..w],
                        &mut a[y * w..y * w + w],
                        &e[..w],
                        &mut c[y * w..y * w + w],
                    )
                };
                let prev_d = &data[py * w..py * w + w];
                let prev_gr = &g[py * w..py * w + w];
                // x - dx must be inside the row; the other column has no predecessor.
                let (x0, x1) = if dx > 0 {
                    (1, w)
                } else if dx < 0 {
                    (0, w - 1)
                } else {
                    (0, w)
                };
                if dx > 0 {
                    cur_v[0] = f32::NAN;
                } else if dx < 0 {
                    cur_v[w - 1] = f32::NAN;
                }
                let off = (x0 as isize - dx) as usize;
                let len = x1 - x0;
                for (((((cv, cg), &dq), &gq), &pv), &pg) in cur_v[x0..x1]
                    .iter_mut()
                    .zip(cur_g[x0..x1].iter_mut())
                    .zip(&prev_d[off..off + len])
                    .zip(&prev_gr[off..off + len])
                    .zip(&prev_v[off..off + len])
                    .zip(&prev_g[off..off + len])
                {
                    let valid = dq.is_finite();
                    *cv = if valid { dq } else { pv };
                    *cg = if valid { gq } else { pg };
                }
            }
        }
        let mut filled = 0;
        for p in 0..w * h {
            if data[p].is_finite() {
                continue;
            }
            let x = p % w;
            // Candidates with a grey level close to the hole's, or all of them if none is.
            let mut vals = [0f32; 8];
            let mut right = [0f32; 8];
            let (mut nv, mut nr) = (0, 0);
            for strict in [true, false] {
                for (dir, &(dx, _)) in DIRS.iter().enumerate() {
                    let v = self.val[dir * n + p];
                    if v.is_nan()
                        || (strict && g[p].abs_diff(self.grey[dir * n + p]) > self.max_grey_diff)
                    {
                        continue;
                    }
                    vals[nv] = v;
                    nv += 1;
                    if dx < 0 {
                        right[nr] = v;
                        nr += 1;
                    }
                }
                if nv > 0 {
                    break;
                }
            }
            if nv == 0 {
                continue;
            }
            let vals = &mut vals[..nv];
            let right = &mut right[..nr];
            insertion_sort(vals);
            insertion_sort(right);
            // Near the left edge a pixel whose disparity would put its match beyond the right
            // image has no match at all: continue the surface from the right.
            data[p] = if nr > 0 && (x as f32) < right[nr - 1] {
                right[nr / 2]
            } else if kind[p] == Invalid::Occluded as u8 {
                vals[1.min(nv - 1)]
            } else {
                vals[nv / 2]
            };
            filled += 1;
        }
        filled
    }
}

/// Sorts a few finite values in place.
#[inline]
fn insertion_sort(v: &mut [f32]) {
    for i in 1..v.len() {
        let x = v[i];
        let mut j = i;
        while j > 0 && v[j - 1] > x {
            v[j] = v[j - 1];
            j -= 1;
        }
        v[j] = x;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn speckles_go_large_regions_stay() {
        let mut d = FloatMap::filled(20, 10, 5.0);
        // A 2x2 blob of 20 px disparity in a sea of 5.
        for (x, y) in [(3, 3), (4, 3), (3, 4), (4, 4)] {
            d.set(x, y, 20.0);
        }
        let mut kind = vec![0u8; 200];
        let mut f = SpeckleFilter::new(20, 10);
        assert_eq!(f.apply(&mut d, &mut kind, 10, 1.0), 4);
        assert!(d.get(3, 3).is_infinite() && d.get(0, 0) == 5.0);
        assert_eq!(kind[3 * 20 + 3], Invalid::Mismatch as u8);
        // Running again removes nothing more.
        assert_eq!(f.apply(&mut d, &mut kind, 10, 1.0), 0);
    }

    #[test]
    fn occlusions_fill_from_the_background_and_respect_edges() {
        // Background 10 px on the left, foreground 30 px on the right, a hole in between that
        // has the background's grey level.
        let (w, h) = (30, 5);
        let mut d = FloatMap::new(w, h);
        let mut guide = Gray::new(w, h);
        let mut kind = vec![0u8; w * h];
        for y in 0..h {
            for x in 0..w {
                let (v, g) = match x {
                    0..10 => (10.0, 50),
                    10..15 => (INVALID, 50),
                    _ => (30.0, 200),
                };
                d.set(x, y, v);
                guide.set(x, y, g);
                if v.is_infinite() {
                    kind[y * w + x] = Invalid::Occluded as u8;
                }
            }
        }
        let mut f = HoleFiller::new(w, h);
        assert_eq!(f.apply(&mut d, &kind, &guide), 25);
        for y in 0..h {
            for x in 10..15 {
                assert_eq!(d.get(x, y), 10.0, "({x},{y})");
            }
        }
    }
}
