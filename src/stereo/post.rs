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
///
/// Labelling works on runs: each row is cut into runs of valid pixels whose horizontal
/// neighbours are within `max_diff`, and runs are merged (union-find, by size with path halving)
/// wherever a pixel and the one above it are within `max_diff`. The regions are exactly those of
/// a flood fill (a test checks it against one).
pub struct SpeckleFilter {
    width: usize,
    height: usize,
    /// Run of each pixel of the previous and the current row (`NO_RUN` where invalid).
    label: [Vec<u32>; 2],
    /// Per pixel of the current row: 1 where valid, where a run starts, where one ends.
    valid: Vec<u8>,
    starts: Vec<u8>,
    ends: Vec<u8>,
    /// Per run: union-find parent, region size (valid at roots), first pixel and length.
    parent: Vec<u32>,
    size: Vec<u32>,
    start: Vec<u32>,
    len: Vec<u32>,
}

/// Label of an invalid pixel.
const NO_RUN: u32 = u32::MAX;

impl SpeckleFilter {
    pub fn new(width: usize, height: usize) -> Self {
        let n = width * height;
        SpeckleFilter {
            width,
            height,
            label: [vec![NO_RUN; width], vec![NO_RUN; width]],
            valid: vec![0; width],
            starts: vec![0; width],
            ends: vec![0; width],
            parent: vec![0; n],
            size: vec![0; n],
            start: vec![0; n],
            len: vec![0; n],
        }
    }

    fn find(parent: &mut [u32], mut a: u32) -> u32 {
        while parent[a as usize] != a {
            let gp = parent[parent[a as usize] as usize];
            parent[a as usize] = gp;
            a = gp;
        }
        a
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
        assert_eq!(kind.len(), self.width * self.height);
        if max_size == 0 {
            return 0;
        }
        let (w, h) = (self.width, self.height);
        if w == 0 || h == 0 {
            return 0;
        }
        let data = disp.data_mut();
        let mut runs = 0u32;
        for y in 0..h {
            let row = &data[y * w..(y + 1) * w];
            let [prev, cur] = &mut self.label;
            // Runs of this row, without a branch per pixel. First which pixels are valid and
            // which start a run (a valid pixel not continuing its left neighbour's), in a loop
            // the compiler vectorises ...
            let (valid, starts) = (&mut self.valid[..w], &mut self.starts[..w]);
            for ((va, st), (&v, &l)) in valid[1..]
                .iter_mut()
                .zip(&mut starts[1..])
                .zip(row[1..].iter().zip(&row[..w - 1]))
            {
                let ok = v.is_finite();
                *va = ok as u8;
                // `&`, not `&&`: no branches.
                *st = (ok & !(l.is_finite() & ((v - l).abs() <= max_diff))) as u8;
            }
            valid[0] = row[0].is_finite() as u8;
            starts[0] = valid[0];
            // ... where runs end (the next pixel starts another run or is invalid) ...
            let ends = &mut self.ends[..w];
            for (e, ((&va, &st_next), &va_next)) in ends
                .iter_mut()
                .zip(valid.iter().zip(&starts[1..]).zip(&valid[1..]))
            {
                *e = va & (st_next | (va_next ^ 1));
            }
            ends[w - 1] = valid[w - 1];
            // ... then the ids, a running count of starts ...
            let first = runs;
            let mut id = runs.wrapping_sub(1);
            for ((c, &va), &st) in cur.iter_mut().zip(valid.iter()).zip(starts.iter()) {
                id = id.wrapping_add(st as u32);
                *c = if va != 0 { id } else { NO_RUN };
            }
            runs = id.wrapping_add(1);
            // ... and each run's first and last pixel: the k-th start and the k-th end of the
            // row belong to run `first + k`.
            let base = (y * w) as u32;
            let mut k = first as usize;
            for_each_one(starts, |x| {
                self.start[k] = base + x as u32;
                k += 1;
            });
            let mut k = first as usize;
            for_each_one(ends, |x| {
                self.len[k] = base + x as u32;
                k += 1;
            });
            for r in first as usize..runs as usize {
                // `len` holds the last pixel so far.
                let l = self.len[r] - self.start[r] + 1;
                (self.parent[r], self.size[r], self.len[r]) = (r as u32, l, l);
            }
            // Merges with the runs above where a pixel and the one above are within
            // `max_diff` (once per pair of runs in a row of such links).
            if y > 0 {
                let above = &data[(y - 1) * w..y * w];
                let mut done = (NO_RUN, NO_RUN);
                for x0 in (0..w).step_by(64) {
                    let x1 = (x0 + 64).min(w);
                    // 0/1 bytes first (a loop the compiler vectorises), then packed into bits
                    // eight at a time by a multiply.
                    let mut lk = [0u8; 64];
                    for (((l, &a), &b), (&c, &p)) in lk
                        .iter_mut()
                        .zip(&row[x0..x1])
                        .zip(&above[x0..x1])
                        .zip(cur[x0..x1].iter().zip(&prev[x0..x1]))
                    {
                        // `&`, not `&&`: no branches.
                        *l = ((c != NO_RUN) & (p != NO_RUN) & ((a - b).abs() <= max_diff)) as u8;
                    }
                    let mut links = 0u64;
                    for (i, b8) in lk.chunks_exact(8).enumerate() {
                        let v = u64::from_le_bytes(b8.try_into().expect("8 bytes"));
                        // Byte i (0 or 1) lands on bit 56 + i; the partial products never carry.
                        let bits = (v.wrapping_mul(0x0102_0408_1020_4080) >> 56) as u8;
                        links |= (bits as u64) << (8 * i);
                    }
                    while links != 0 {
                        let x = x0 + links.trailing_zeros() as usize;
                        links &= links - 1;
                        let (a, b) = (cur[x], prev[x]);
                        if (a, b) == done {
                            continue;
                        }
                        done = (a, b);
                        let (ra, rb) = (
                            Self::find(&mut self.parent, a),
                            Self::find(&mut self.parent, b),
                        );
                        if ra != rb {
                            let (big, small) = if self.size[ra as usize] >= self.size[rb as usize] {
                                (ra, rb)
                            } else {
                                (rb, ra)
                            };
                            self.parent[small as usize] = big;
                            self.size[big as usize] += self.size[small as usize];
                        }
                    }
                }
            }
            self.label.swap(0, 1);
        }
        let mut removed = 0;
        for r in 0..runs {
            let root = Self::find(&mut self.parent, r);
            if self.size[root as usize] as usize <= max_size {
                let (s, l) = (
                    self.start[r as usize] as usize,
                    self.len[r as usize] as usize,
                );
                data[s..s + l].fill(INVALID);
                kind[s..s + l].fill(Invalid::Mismatch as u8);
                removed += l;
            }
        }
        removed
    }
}

/// Calls `f(i)` for every `i` with `flags[i] == 1` (flags are 0 or 1), in order, eight flags
/// at a time: no branch per flag.
#[inline(always)]
fn for_each_one(flags: &[u8], mut f: impl FnMut(usize)) {
    let mut chunks = flags.chunks_exact(8);
    for (c, bytes) in chunks.by_ref().enumerate() {
        let mut m = u64::from_le_bytes(bytes.try_into().expect("8 bytes"));
        while m != 0 {
            f(c * 8 + (m.trailing_zeros() / 8) as usize);
            m &= m - 1;
        }
    }
    let done = flags.len() - chunks.remainder().len();
    for (i, &b) in chunks.remainder().iter().enumerate() {
        if b != 0 {
            f(done + i);
        }
    }
}

/// Edge-aware hole filling; see the module documentation.
///
/// The candidates of a pixel are the nearest valid pixels in 8 directions (disparity and grey
/// level). Two passes find them: a bottom-up pass stores the three from below (straight down,
/// down-right, down-left) for the whole image; a top-down pass carries the three from above in
/// two rolling rows, scans each row both ways for the horizontal ones and then chooses, for
/// the invalid pixels, among the eight: blocks of [`LANES`] pixels at once through a sorting
/// network, written so that the compiler vectorises it. Candidates come from the unfilled map
/// (a row's candidates for the next one are taken before the row itself is filled).
///
/// Disparities are carried as order-preserving `u32` keys ([`key`]), so that minima, maxima
/// and sorting are integer operations; [`NONE`] marks a missing candidate. The result equals
/// the straightforward per-pixel implementation bit for bit (a test checks it).
pub struct HoleFiller {
    width: usize,
    height: usize,
    /// Keys of the unfilled map ([`NONE`] where invalid) ...
    keys: Vec<u32>,
    /// ... and `0xff` where it is valid, 0 where not.
    valid: Vec<u8>,
    /// From below, per direction and pixel (`dir * w * h + p`, directions down, down-right,
    /// down-left): the key of the nearest valid disparity ([`NONE`] if none) ...
    below_k: Vec<u32>,
    /// ... and its grey level.
    below_g: Vec<u8>,
    /// From above, this row's and the next row's (`dir * w + x`, directions up, up-right,
    /// up-left).
    above_k: [Vec<u32>; 2],
    above_g: [Vec<u8>; 2],
    /// This row's horizontal candidates: from the right, from the left.
    horiz_k: [Vec<u32>; 2],
    horiz_g: [Vec<u8>; 2],
    /// Grey-level difference above which a candidate is from another surface. 32 since stop
    /// 22 (was 16): bad-2.0 on the Middlebury motorcycle 9.34 -> 8.88 %, aloe 11.64 -> 11.26 %
    /// (third size, 80 disparities: 11.23 -> 10.76 %); 8 or 12 were worse on all three, 48 or
    /// 64 within 0.1 point of 32 (`cargo bench --bench stereo`). The free space does not
    /// change: it counts only matched pixels (`cargo bench --bench stereo_sim`, identical).
    pub max_grey_diff: u8,
}

/// Pixels chosen for at once by [`HoleFiller`] (one vector of `u32` with AVX2).
pub const LANES: usize = 8;

/// Key of a missing candidate: above every disparity's key.
const NONE: u32 = u32::MAX;

/// An order-preserving map of finite `f32` to `u32` (`a < b` iff `key(a) < key(b)`).
#[inline(always)]
fn key(v: f32) -> u32 {
    let b = v.to_bits();
    b ^ (((b as i32) >> 31) as u32 | 0x8000_0000)
}

/// The inverse of [`key`].
#[inline(always)]
fn unkey(k: u32) -> f32 {
    f32::from_bits(k ^ ((!((k as i32) >> 31)) as u32 | 0x8000_0000))
}

impl HoleFiller {
    pub fn new(width: usize, height: usize) -> Self {
        let n = width * height;
        HoleFiller {
            width,
            height,
            keys: vec![NONE; n],
            valid: vec![0; n],
            below_k: vec![NONE; 3 * n],
            below_g: vec![0; 3 * n],
            above_k: [vec![NONE; 3 * width], vec![NONE; 3 * width]],
            above_g: [vec![0; 3 * width], vec![0; 3 * width]],
            horiz_k: [vec![NONE; width], vec![NONE; width]],
            horiz_g: [vec![0; width], vec![0; width]],
            max_grey_diff: 32,
        }
    }

    /// Fills every invalid pixel of `disp` that has a candidate; `kind` says why each is
    /// invalid ([`Invalid`]); `guide` is the left (reference) image. Returns the number of
    /// pixels filled.
    pub fn apply(&mut self, disp: &mut FloatMap, kind: &[u8], guide: &Gray) -> usize {
        let (w, h) = (self.width, self.height);
        assert_eq!(disp.size(), (w, h));
        assert_eq!(guide.size(), (w, h));
        assert_eq!(kind.len(), w * h);
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("avx2") {
            // SAFETY: AVX2 is present.
            return unsafe { self.apply_avx2(disp, kind, guide) };
        }
        self.apply_generic::<false>(disp, kind, guide)
    }

    /// [`HoleFiller::apply`] without the AVX2 kernel (what other CPUs run).
    #[cfg(test)]
    fn apply_portable(&mut self, disp: &mut FloatMap, kind: &[u8], guide: &Gray) -> usize {
        self.apply_generic::<false>(disp, kind, guide)
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    unsafe fn apply_avx2(&mut self, disp: &mut FloatMap, kind: &[u8], guide: &Gray) -> usize {
        self.apply_generic::<true>(disp, kind, guide)
    }

    /// The filler; `AVX2`: choose with the AVX2 kernel (only called where AVX2 is present).
    #[allow(clippy::needless_range_loop)] // index loops over parallel rows
    #[inline(always)]
    fn apply_generic<const AVX2: bool>(
        &mut self,
        disp: &mut FloatMap,
        kind: &[u8],
        guide: &Gray,
    ) -> usize {
        let (w, h) = (self.width, self.height);
        let n = w * h;
        let g = guide.data();
        let data = disp.data_mut();
        for ((k, m), &v) in self
            .keys
            .iter_mut()
            .zip(self.valid.iter_mut())
            .zip(data.iter())
        {
            *k = if v.is_finite() { key(v) } else { NONE };
            *m = if v.is_finite() { 0xff } else { 0 };
        }
        let (keys, valid) = (&self.keys, &self.valid);
        // Bottom-up: the candidates from below. Direction j's predecessor is x - DX_BELOW[j]
        // in the row below.
        const DX_BELOW: [isize; 3] = [0, -1, 1];
        for j in 0..3 {
            self.below_k[j * n + (h - 1) * w..(j + 1) * n].fill(NONE);
        }
        // Row by row, the three directions together (each row of the map is read once).
        for y in (0..h - 1).rev() {
            let r = (y + 1) * w;
            let (pk, pv, pg) = (&keys[r..r + w], &valid[r..r + w], &g[r..r + w]);
            for (j, &dx) in DX_BELOW.iter().enumerate() {
                let o = j * n + y * w;
                let (ck, nk) = self.below_k[o..o + 2 * w].split_at_mut(w);
                let (cg, ng) = self.below_g[o..o + 2 * w].split_at_mut(w);
                propagate(dx, pk, pv, pg, nk, ng, ck, cg);
            }
        }
        // Top-down: the candidates from above (predecessor x - DX_ABOVE[j] in the row above),
        // the horizontal ones, and the choice.
        const DX_ABOVE: [isize; 3] = [0, -1, 1];
        self.above_k[0].fill(NONE);
        let t = self.max_grey_diff;
        let mut filled = 0;
        for y in 0..h {
            let r = y * w;
            let (dr, gr, kr) = (&mut data[r..r + w], &g[r..r + w], &kind[r..r + w]);
            let (kd, vd) = (&keys[r..r + w], &valid[r..r + w]);
            {
                // Zipped iterators: no bounds checks, and no reload of the output vectors'
                // pointers after each store (indexing here cost half of the filler's own time).
                let [hr, hl] = &mut self.horiz_k;
                let [hrg, hlg] = &mut self.horiz_g;
                let (mut lk, mut lg) = (NONE, 0u8);
                for (((o, og), &k), &g) in hl.iter_mut().zip(hlg.iter_mut()).zip(kd).zip(gr) {
                    (*o, *og) = (lk, lg);
                    if k != NONE {
                        (lk, lg) = (k, g);
                    }
                }
                let (mut lk, mut lg) = (NONE, 0u8);
                for (((o, og), &k), &g) in hr.iter_mut().zip(hrg.iter_mut()).zip(kd).zip(gr).rev() {
                    (*o, *og) = (lk, lg);
                    if k != NONE {
                        (lk, lg) = (k, g);
                    }
                }
            }
            let [ak, nak] = &mut self.above_k;
            let [ag, nag] = &mut self.above_g;
            if y + 1 < h {
                for (j, &dx) in DX_ABOVE.iter().enumerate() {
                    let s = j * w..(j + 1) * w;
                    propagate(
                        dx,
                        kd,
                        vd,
                        gr,
                        &ak[s.clone()],
                        &ag[s.clone()],
                        &mut nak[s.clone()],
                        &mut nag[s],
                    );
                }
            }
            let bel = |j: usize| r + j * n..r + j * n + w;
            // Candidate order as the reference's directions: right, left, down, up, down-right,
            // down-left, up-right, up-left. The three from the right are 0, 4 and 6.
            let ck: [&[u32]; 8] = [
                &self.horiz_k[0],
                &self.horiz_k[1],
                &self.below_k[bel(0)],
                &ak[..w],
                &self.below_k[bel(1)],
                &self.below_k[bel(2)],
                &ak[w..2 * w],
                &ak[2 * w..],
            ];
            let cg: [&[u8]; 8] = [
                &self.horiz_g[0],
                &self.horiz_g[1],
                &self.below_g[bel(0)],
                &ag[..w],
                &self.below_g[bel(1)],
                &self.below_g[bel(2)],
                &ag[w..2 * w],
                &ag[2 * w..],
            ];
            let mut x0 = 0;
            while x0 + LANES <= w {
                let holes = kd[x0..x0 + LANES]
                    .iter()
                    .fold(false, |a, &k| a | (k == NONE));
                if holes {
                    #[cfg(target_arch = "x86_64")]
                    if AVX2 {
                        // SAFETY: AVX2 is present (the caller's contract); x0 + 8 <= w.
                        filled += unsafe { x86::choose8(x0, &ck, &cg, gr, kr, t, dr) };
                        x0 += LANES;
                        continue;
                    }
                    filled += choose::<LANES>(x0, &ck, &cg, gr, kr, t, dr);
                }
                x0 += LANES;
            }
            for x in x0..w {
                if kd[x] == NONE {
                    filled += choose::<1>(x, &ck, &cg, gr, kr, t, dr);
                }
            }
            self.above_k.swap(0, 1);
            self.above_g.swap(0, 1);
        }
        filled
    }
}

/// One row of directional propagation: the candidate of `x` is its predecessor `x - dx` in the
/// previous row (keys `pk`, [`NONE`] where invalid, `pv` 0xff where valid, grey `pg`) if that
/// is valid, else the predecessor's own candidate (`pc`, `pcg`). A pixel whose predecessor is
/// outside the row has none.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn propagate(
    dx: isize,
    pk: &[u32],
    pv: &[u8],
    pg: &[u8],
    pc: &[u32],
    pcg: &[u8],
    ck: &mut [u32],
    cg: &mut [u8],
) {
    let w = ck.len();
    let (x0, x1) = match dx {
        1 => (1, w),
        -1 => (0, w - 1),
        _ => (0, w),
    };
    if dx > 0 {
        ck[0] = NONE;
    } else if dx < 0 {
        ck[w - 1] = NONE;
    }
    let off = (x0 as isize - dx) as usize;
    let len = x1 - x0;
    let (pk, pv, pg, pc, pcg) = (
        &pk[off..off + len],
        &pv[off..off + len],
        &pg[off..off + len],
        &pc[off..off + len],
        &pcg[off..off + len],
    );
    let (ck, cg) = (&mut ck[x0..x1], &mut cg[x0..x1]);
    for i in 0..len {
        let valid = pk[i] != NONE;
        ck[i] = if valid { pk[i] } else { pc[i] };
    }
    for i in 0..len {
        cg[i] = (pv[i] & pg[i]) | (!pv[i] & pcg[i]);
    }
}

/// `N` lanes of `u32`.
type Lane<const N: usize> = [u32; N];

#[inline(always)]
fn lmin<const N: usize>(mut a: Lane<N>, b: Lane<N>) -> Lane<N> {
    for l in 0..N {
        a[l] = a[l].min(b[l]);
    }
    a
}

#[inline(always)]
fn lmax<const N: usize>(mut a: Lane<N>, b: Lane<N>) -> Lane<N> {
    for l in 0..N {
        a[l] = a[l].max(b[l]);
    }
    a
}

/// Compare-exchange of lanes `i` and `j` of `c`: `c[i]` gets the minima, `c[j]` the maxima.
macro_rules! cx {
    ($c:ident, $($i:literal $j:literal),*) => {
        $(
            let (a, b) = ($c[$i], $c[$j]);
            $c[$i] = lmin(a, b);
            $c[$j] = lmax(a, b);
        )*
    };
}

/// Sorts the 8 lane vectors of `c` lane by lane (Knuth's optimal 19-comparator network).
macro_rules! sort8 {
    ($c:ident) => {
        cx!($c, 0 2, 1 3, 4 6, 5 7, 0 4, 1 5, 2 6, 3 7, 0 1, 2 3, 4 5, 6 7, 2 4, 3 5, 1 4, 3 6,
            1 2, 3 4, 5 6);
    };
}

/// The fill of pixels `x0..x0 + N` of a row (`d`, written in place where invalid) from their
/// candidates `ck`/`cg` ([`NONE`] = none): those with a grey level close to the pixel's own, or
/// all of them if none is; a pixel near the left edge whose match would lie beyond the right
/// image takes the median of those from the right, an occluded one the second lowest, any
/// other the median. Returns how many were filled.
#[inline(always)]
fn choose<const N: usize>(
    x0: usize,
    ck: &[&[u32]; 8],
    cg: &[&[u8]; 8],
    g: &[u8],
    kind: &[u8],
    t: u8,
    d: &mut [f32],
) -> usize {
    // Fixed-size views (no bounds checks below).
    let gp: &[u8; N] = g[x0..x0 + N].try_into().expect("N pixels");
    let cand: [&[u32; N]; 8] =
        std::array::from_fn(|k| ck[k][x0..x0 + N].try_into().expect("N candidates"));
    let cgrey: [&[u8; N]; 8] =
        std::array::from_fn(|k| cg[k][x0..x0 + N].try_into().expect("N grey levels"));
    // close[k][l]: candidate k's grey level is close to the pixel's.
    let mut close = [[false; N]; 8];
    let (mut ns, mut na) = ([0u32; N], [0u32; N]);
    for k in 0..8 {
        for l in 0..N {
            let cl = gp[l].abs_diff(cgrey[k][l]) <= t;
            let has = cand[k][l] != NONE;
            close[k][l] = cl;
            na[l] += has as u32;
            ns[l] += (has & cl) as u32;
        }
    }
    // Without a close candidate, all of them.
    let mut all = [false; N];
    let mut nv = [0u32; N];
    for l in 0..N {
        all[l] = ns[l] == 0;
        nv[l] = if all[l] { na[l] } else { ns[l] };
    }
    let mut c = [[NONE; N]; 8];
    for k in 0..8 {
        for l in 0..N {
            c[k][l] = if close[k][l] | all[l] {
                cand[k][l]
            } else {
                NONE
            };
        }
    }
    // The candidates from the right: 0, 4 and 6, sorted.
    let mut r = [c[0], c[4], c[6]];
    cx!(r, 0 1, 1 2, 0 1);
    sort8!(c);
    let kind: &[u8; N] = kind[x0..x0 + N].try_into().expect("N kinds");
    let d: &mut [f32; N] = (&mut d[x0..x0 + N]).try_into().expect("N pixels");
    // Which sorted candidate: the second lowest for occlusions, else the median.
    let mut idx = [0u32; N];
    for l in 0..N {
        let n = nv[l];
        idx[l] = if kind[l] == Invalid::Occluded as u8 {
            n.min(2).saturating_sub(1)
        } else {
            n / 2
        };
    }
    let mut v = c[0];
    for (k, ck) in c.iter().enumerate().skip(1) {
        for l in 0..N {
            v[l] = if idx[l] == k as u32 { ck[l] } else { v[l] };
        }
    }
    let mut filled = 0;
    for l in 0..N {
        let nr = (r[0][l] != NONE) as u32 + (r[1][l] != NONE) as u32 + (r[2][l] != NONE) as u32;
        let rmed = if nr == 1 { r[0][l] } else { r[1][l] };
        let rmax = if nr == 3 {
            r[2][l]
        } else if nr == 2 {
            r[1][l]
        } else {
            r[0][l]
        };
        let from_right = nr > 0 && key((x0 + l) as f32) < rmax;
        let v = if from_right { rmed } else { v[l] };
        let fill = !d[l].is_finite() && nv[l] > 0;
        d[l] = if fill { unkey(v) } else { d[l] };
        filled += fill as usize;
    }
    filled
}

/// The AVX2 version of [`choose`] for 8 pixels (equal to it lane for lane).
#[cfg(target_arch = "x86_64")]
mod x86 {
    use super::Invalid;
    use std::arch::x86_64::*;

    /// Order-preserving keys of `f32` lanes ([`super::key`]).
    #[inline(always)]
    unsafe fn key(b: __m256i) -> __m256i {
        unsafe {
            _mm256_xor_si256(
                b,
                _mm256_or_si256(_mm256_srai_epi32(b, 31), _mm256_set1_epi32(i32::MIN)),
            )
        }
    }

    /// [`super::unkey`] of lanes.
    #[inline(always)]
    unsafe fn unkey(k: __m256i) -> __m256i {
        unsafe {
            let s = _mm256_srai_epi32(k, 31);
            let ones = _mm256_set1_epi32(-1);
            _mm256_xor_si256(
                k,
                _mm256_or_si256(_mm256_xor_si256(s, ones), _mm256_set1_epi32(i32::MIN)),
            )
        }
    }

    /// Unsigned `a < b` as a lane mask.
    #[inline(always)]
    unsafe fn lt_u32(a: __m256i, b: __m256i) -> __m256i {
        unsafe {
            let bias = _mm256_set1_epi32(i32::MIN);
            _mm256_cmpgt_epi32(_mm256_xor_si256(b, bias), _mm256_xor_si256(a, bias))
        }
    }

    #[inline(always)]
    unsafe fn sel(m: __m256i, yes: __m256i, no: __m256i) -> __m256i {
        unsafe { _mm256_blendv_epi8(no, yes, m) }
    }

    /// # Safety
    /// AVX2 must be present; every slice holds at least `x0 + 8` values.
    #[target_feature(enable = "avx2")]
    #[allow(clippy::too_many_arguments)]
    pub(super) unsafe fn choose8(
        x0: usize,
        ck: &[&[u32]; 8],
        cg: &[&[u8]; 8],
        g: &[u8],
        kind: &[u8],
        t: u8,
        d: &mut [f32],
    ) -> usize {
        assert!(x0 + 8 <= g.len() && x0 + 8 <= kind.len() && x0 + 8 <= d.len());
        for k in 0..8 {
            assert!(x0 + 8 <= ck[k].len() && x0 + 8 <= cg[k].len());
        }
        // SAFETY: the lengths were checked above.
        unsafe {
            let none = _mm256_set1_epi32(-1);
            let zero = _mm256_setzero_si256();
            let bytes = |p: *const u8| _mm256_cvtepu8_epi32(_mm_loadl_epi64(p as *const __m128i));
            let gp = bytes(g.as_ptr().add(x0));
            let t1 = _mm256_set1_epi32(t as i32 + 1);
            let (mut ns, mut na) = (zero, zero);
            let mut cand = [zero; 8];
            let mut close = [zero; 8];
            for k in 0..8 {
                let a = _mm256_loadu_si256(ck[k].as_ptr().add(x0) as *const __m256i);
                let gk = bytes(cg[k].as_ptr().add(x0));
                let cl = _mm256_cmpgt_epi32(t1, _mm256_abs_epi32(_mm256_sub_epi32(gp, gk)));
                let missing = _mm256_cmpeq_epi32(a, none);
                // Masks are -1: subtracting one counts it.
                na = _mm256_sub_epi32(na, _mm256_andnot_si256(missing, none));
                ns = _mm256_sub_epi32(ns, _mm256_andnot_si256(missing, cl));
                cand[k] = a;
                close[k] = cl;
            }
            let all = _mm256_cmpeq_epi32(ns, zero);
            let nv = sel(all, na, ns);
            let mut c = [zero; 8];
            for k in 0..8 {
                c[k] = sel(_mm256_or_si256(close[k], all), cand[k], none);
            }
            let cx = |c: &mut [__m256i; 8], i: usize, j: usize| {
                let (a, b) = (c[i], c[j]);
                c[i] = _mm256_min_epu32(a, b);
                c[j] = _mm256_max_epu32(a, b);
            };
            let mut r = [c[0], c[4], c[6], zero, zero, zero, zero, zero];
            cx(&mut r, 0, 1);
            cx(&mut r, 1, 2);
            cx(&mut r, 0, 1);
            for (i, j) in [
                (0, 2),
                (1, 3),
                (4, 6),
                (5, 7),
                (0, 4),
                (1, 5),
                (2, 6),
                (3, 7),
                (0, 1),
                (2, 3),
                (4, 5),
                (6, 7),
                (2, 4),
                (3, 5),
                (1, 4),
                (3, 6),
                (1, 2),
                (3, 4),
                (5, 6),
            ] {
                cx(&mut c, i, j);
            }
            let one = _mm256_set1_epi32(1);
            let occluded = _mm256_cmpeq_epi32(
                bytes(kind.as_ptr().add(x0)),
                _mm256_set1_epi32(Invalid::Occluded as i32),
            );
            let idx_occ = _mm256_sub_epi32(
                _mm256_max_epu32(_mm256_min_epu32(nv, _mm256_set1_epi32(2)), one),
                one,
            );
            let idx = sel(occluded, idx_occ, _mm256_srli_epi32(nv, 1));
            let mut v = c[0];
            for (k, &ck) in c.iter().enumerate().skip(1) {
                v = sel(_mm256_cmpeq_epi32(idx, _mm256_set1_epi32(k as i32)), ck, v);
            }
            let has = |x: __m256i| _mm256_andnot_si256(_mm256_cmpeq_epi32(x, none), one);
            let nr = _mm256_add_epi32(_mm256_add_epi32(has(r[0]), has(r[1])), has(r[2]));
            let rmed = sel(_mm256_cmpeq_epi32(nr, one), r[0], r[1]);
            let rmax = sel(
                _mm256_cmpeq_epi32(nr, _mm256_set1_epi32(3)),
                r[2],
                sel(_mm256_cmpeq_epi32(nr, _mm256_set1_epi32(2)), r[1], r[0]),
            );
            let xs = _mm256_add_epi32(
                _mm256_set1_epi32(x0 as i32),
                _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7),
            );
            let xkey = key(_mm256_castps_si256(_mm256_cvtepi32_ps(xs)));
            let from_right = _mm256_andnot_si256(_mm256_cmpeq_epi32(nr, zero), lt_u32(xkey, rmax));
            let v = sel(from_right, rmed, v);
            let dp = d.as_mut_ptr().add(x0);
            let dv = _mm256_loadu_si256(dp as *const __m256i);
            // Not finite: exponent all ones.
            let expo = _mm256_set1_epi32(0x7f80_0000);
            let invalid = _mm256_cmpeq_epi32(_mm256_and_si256(dv, expo), expo);
            let fill = _mm256_andnot_si256(_mm256_cmpeq_epi32(nv, zero), invalid);
            _mm256_storeu_si256(dp as *mut __m256i, sel(fill, unkey(v), dv));
            _mm256_movemask_ps(_mm256_castsi256_ps(fill)).count_ones() as usize
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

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

    /// The original hole filler (8 full-image candidate planes, then a per-pixel sort): the
    /// reference the two-pass one must equal exactly.
    fn reference_fill(disp: &mut FloatMap, kind: &[u8], guide: &Gray, max_grey_diff: u8) -> usize {
        let (w, h) = (disp.width(), disp.height());
        assert_eq!(disp.size(), (w, h));
        assert_eq!(guide.size(), (w, h));
        let g = guide.data();
        let data = disp.data_mut();
        let n = w * h;
        let mut val = vec![f32::NAN; n * 8];
        let mut grey = vec![0u8; n * 8];
        // Directional propagation of the nearest valid pixel: cand(p) = the pixel before p in
        // the direction if it is valid, else that pixel's own candidate.
        for (dir, &(dx, dy)) in DIRS.iter().enumerate() {
            let cv = &mut val[dir * n..(dir + 1) * n];
            let cg = &mut grey[dir * n..(dir + 1) * n];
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
                    let v = val[dir * n + p];
                    if v.is_nan() || (strict && g[p].abs_diff(grey[dir * n + p]) > max_grey_diff) {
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

    /// The original speckle filter (a flood fill per region): the reference for the run-based
    /// one.
    fn reference_speckle(
        disp: &mut FloatMap,
        kind: &mut [u8],
        max_size: usize,
        max_diff: f32,
    ) -> usize {
        if max_size == 0 {
            return 0;
        }
        let g = 1u32;
        let (w, h) = (disp.width(), disp.height());
        let data = disp.data_mut();
        let mut visited = vec![0u32; w * h];
        let mut region = Vec::new();
        let mut removed = 0;
        for start in 0..w * h {
            if visited[start] == g || !data[start].is_finite() {
                continue;
            }
            visited[start] = g;
            region.clear();
            region.push(start as u32);
            let mut head = 0;
            while head < region.len() {
                let p = region[head] as usize;
                head += 1;
                let v = data[p];
                let (x, y) = (p % w, p / w);
                let mut visit = |q: usize| {
                    if visited[q] != g && data[q].is_finite() && (data[q] - v).abs() <= max_diff {
                        visited[q] = g;
                        region.push(q as u32);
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
            if region.len() <= max_size {
                for &p in &region {
                    data[p as usize] = INVALID;
                    kind[p as usize] = Invalid::Mismatch as u8;
                }
                removed += region.len();
            }
        }
        removed
    }

    /// A deterministic pseudo-random sequence.
    struct Rng(u64);
    impl Rng {
        fn next(&mut self) -> u64 {
            self.0 ^= self.0 << 13;
            self.0 ^= self.0 >> 7;
            self.0 ^= self.0 << 17;
            self.0
        }
        fn below(&mut self, n: u64) -> u64 {
            (self.next() >> 11) % n
        }
    }

    /// A map of constant-disparity rectangles (sub-pixel values, random grey levels per region
    /// with noise) with rectangular and scattered holes, and random hole kinds.
    #[allow(clippy::needless_range_loop)]
    fn holey(w: usize, h: usize, seed: u64, hole_pct: u64) -> (FloatMap, Vec<u8>, Gray) {
        let mut rng = Rng(seed.wrapping_mul(0x9e37_79b9_7f4a_7c15) | 1);
        let mut d = FloatMap::filled(w, h, 3.25);
        let mut guide = Gray::filled(w, h, 100);
        for _ in 0..12 {
            let (x0, y0) = (rng.below(w as u64) as usize, rng.below(h as u64) as usize);
            let (rw, rh) = (
                1 + rng.below(w as u64 / 2 + 1),
                1 + rng.below(h as u64 / 2 + 1),
            );
            // Mostly positive disparities, a few negative ones (the keys keep their order).
            let v = (rng.below(65_000) as f32 - 5000.0) / 1000.0;
            let gl = rng.below(256) as u8;
            for y in y0..(y0 + rh as usize).min(h) {
                for x in x0..(x0 + rw as usize).min(w) {
                    d.set(x, y, v);
                    guide.set(x, y, gl.saturating_add(rng.below(12) as u8));
                }
            }
        }
        let mut kind = vec![0u8; w * h];
        for _ in 0..6 {
            let (x0, y0) = (rng.below(w as u64) as usize, rng.below(h as u64) as usize);
            let (rw, rh) = (
                1 + rng.below(w as u64 / 3 + 1),
                1 + rng.below(h as u64 / 3 + 1),
            );
            for y in y0..(y0 + rh as usize).min(h) {
                for x in x0..(x0 + rw as usize).min(w) {
                    d.set(x, y, INVALID);
                }
            }
        }
        for p in 0..w * h {
            if rng.below(100) < hole_pct {
                d.data_mut()[p] = INVALID;
            }
            if !d.data()[p].is_finite() {
                kind[p] = 1 + rng.below(2) as u8;
            }
        }
        (d, kind, guide)
    }

    #[test]
    fn keys_keep_the_order_of_disparities() {
        let v = [
            -1e9f32, -3.5, -1e-30, -0.0, 0.0, 1e-30, 0.25, 0.5, 63.75, 1e9, INVALID,
        ];
        for p in v.windows(2) {
            assert!(key(p[0]) <= key(p[1]), "{p:?}");
        }
        assert!(key(-1.0) < key(0.0) && key(INVALID) < NONE);
        for &x in &v {
            assert_eq!(unkey(key(x)).to_bits(), x.to_bits());
        }
    }

    #[test]
    fn run_based_speckle_filter_equals_a_flood_fill() {
        let mut removed_total = 0;
        for (i, &(w, h)) in [(40, 30), (1, 17), (17, 1), (64, 64), (33, 9)]
            .iter()
            .enumerate()
        {
            for (seed, max_size, max_diff) in [(1u64, 10, 1.0f32), (2, 100, 1.0), (3, 3, 0.5)] {
                // Smooth areas, steps, noise and holes: regions of every size.
                let mut rng = Rng((seed * 7 + i as u64) | 1);
                let (mut d, _, _) = holey(w, h, seed + 10 * i as u64, 15);
                for v in d.data_mut() {
                    if v.is_finite() && rng.below(4) == 0 {
                        *v += rng.below(300) as f32 / 100.0;
                    }
                }
                let mut kind = vec![0u8; w * h];
                let (mut want, mut want_kind) = (d.clone(), kind.clone());
                let n = reference_speckle(&mut want, &mut want_kind, max_size, max_diff);
                let mut f = SpeckleFilter::new(w, h);
                assert_eq!(
                    f.apply(&mut d, &mut kind, max_size, max_diff),
                    n,
                    "{w}x{h} {seed}"
                );
                assert_eq!(d.data(), want.data());
                assert_eq!(kind, want_kind);
                removed_total += n;
            }
        }
        assert!(removed_total > 1000, "too few speckles: {removed_total}");
    }

    #[test]
    fn sorting_network_sorts() {
        // 0-1 principle: a network that sorts every 0/1 input sorts everything.
        for bits in 0u32..256 {
            let mut c = [[0u32; 1]; 8];
            for (k, ck) in c.iter_mut().enumerate() {
                ck[0] = (bits >> k) & 1;
            }
            sort8!(c);
            assert!(c.windows(2).all(|p| p[0][0] <= p[1][0]), "{bits:08b}");
        }
    }

    #[test]
    fn two_pass_filler_equals_the_reference() {
        let mut total = 0;
        for (i, &(w, h)) in [(37, 23), (64, 48), (1, 9), (9, 1), (8, 8), (101, 57)]
            .iter()
            .enumerate()
        {
            for (seed, pct) in [(1u64, 5u64), (2, 40), (3, 75), (4, 98)] {
                let (d0, kind, guide) = holey(w, h, seed * 31 + i as u64, pct);
                let mut f = HoleFiller::new(w, h);
                let mut want = d0.clone();
                let n_want = reference_fill(&mut want, &kind, &guide, f.max_grey_diff);
                let mut got = d0.clone();
                assert_eq!(f.apply(&mut got, &kind, &guide), n_want, "{w}x{h} {seed}");
                let mut portable = d0.clone();
                assert_eq!(f.apply_portable(&mut portable, &kind, &guide), n_want);
                assert_eq!(
                    portable.data(),
                    want.data(),
                    "{w}x{h} seed {seed}: portable"
                );
                let same = got
                    .data()
                    .iter()
                    .zip(want.data())
                    .all(|(a, b)| a.to_bits() == b.to_bits());
                assert!(same, "{w}x{h} seed {seed}: fills differ");
                // Reusing the filler on another map gives the same as a fresh one.
                let mut again = d0.clone();
                assert_eq!(f.apply(&mut again, &kind, &guide), n_want);
                assert_eq!(again.data(), got.data());
                total += n_want;
            }
        }
        assert!(
            total > 10_000,
            "too few holes filled to mean anything: {total}"
        );
    }

    #[test]
    fn two_pass_filler_equals_the_reference_on_sgm_output() {
        let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("tests/data/middlebury-motorcycle");
        let l = crate::imageio::read_gray(&dir.join("motorcycle_left.png")).unwrap();
        let r = crate::imageio::read_gray(&dir.join("motorcycle_right.png")).unwrap();
        let (w, h) = l.size();
        let mut m = super::super::sgm::SgmMatcher::new(w, h, Default::default()).unwrap();
        let mut d = FloatMap::default();
        m.compute(&l, &r, &mut d).unwrap();
        let mut kind = m.invalid_kinds().to_vec();
        let (mut d_ref, mut kind_ref) = (d.clone(), kind.clone());
        let removed = SpeckleFilter::new(w, h).apply(&mut d, &mut kind, 100, 1.0);
        assert_eq!(
            reference_speckle(&mut d_ref, &mut kind_ref, 100, 1.0),
            removed
        );
        assert!(removed > 1000, "only {removed} speckle pixels");
        assert_eq!(d.data(), d_ref.data());
        assert_eq!(kind, kind_ref);
        let mut filler = HoleFiller::new(w, h);
        let mut want = d.clone();
        let n = reference_fill(&mut want, &kind, &l, filler.max_grey_diff);
        assert!(n > w * h / 20, "only {n} holes");
        let mut got = d.clone();
        assert_eq!(filler.apply(&mut got, &kind, &l), n);
        assert!(
            got.data()
                .iter()
                .zip(want.data())
                .all(|(a, b)| a.to_bits() == b.to_bits())
        );
    }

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
