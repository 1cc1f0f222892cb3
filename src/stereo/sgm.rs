//! Semi-global matching (Hirschmüller 2008) on census costs.
//!
//! Per row: census Hamming costs `C(x, d)` for all disparities, then path costs
//! `L_r(p, d) = C(p, d) + min(L_r(p-r, d), L_r(p-r, d±1) + P1, min_k L_r(p-r, k) + P2) - min_k L_r(p-r, k)`
//! along 5 or 8 directions, summed into `S(p, d)`; winner-takes-all with a uniqueness test,
//! equiangular sub-pixel refinement and a left-right consistency check against the right view's
//! winners computed from the same sums (`argmin_d S(x_r + d, d)`, Hirschmüller's shortcut).
//!
//! - **5 paths** (default, one pass, no cost volume): left-to-right, right-to-left, and the three
//!   from the row above (top-left, top, top-right). Memory is a few rows.
//! - **8 paths**: a second, bottom-up pass adds bottom-left, bottom and bottom-right; pass one's
//!   sums are kept in a `u16` volume (`rows x width x disparities`).
//!
//! Layout: disparities are contiguous per pixel (`x * D + d`), `D` a multiple of 32, so every
//! inner loop is a run of vector operations ([`super::simd`]). Costs and path costs are `u8`
//! (32 lanes per AVX2 register): a path cost never exceeds `max cost + P2`, which the parameters
//! keep below 256, and saturating arithmetic then gives exactly the unbounded result. The sums
//! `S` are `u16`. Census strings are byte planes ([`super::census`]); the right view's rows are
//! stored mirrored so that `census_r[x - d]` for consecutive `d` is a contiguous load, and a
//! cost vector is the sum over planes of byte-wise XOR bit counts.
//!
//! The default census is the 9x7 window sampled as a checkerboard (32 bits, 4 planes): half
//! the cost of the dense 62-bit window for the same support. On the Middlebury motorcycle pair
//! (64 disparities, 5 paths, P1 7, P2 80) it scores bad-2.0 9.7 % against the dense window's
//! 8.6 %, and on the simulator sessions (`cargo bench --bench stereo_sim`) it gives the better
//! free space (median error 0.57 m against 0.75 m).
//!
//! Speed (320x240, 64 disparities, 5 paths, one thread, `taskset -c 1`, quiet; stop 18's
//! machine, an AMD EPYC of CPU family 25 with AVX2): `navcam disparity --repeat 300` takes
//! 5.6-5.7 ms per frame on the committed session frame `sim-walk-doorway/000000` (4.7 ms with
//! `--no-fill`) and 4.8-4.9 ms on `cargo bench --bench stereo`'s rendered scene; the build
//! before stop 18's two changes (the register-resident horizontal paths of `pass_row`, and
//! the hole filler's scans) took 6.9 and 6.0 ms on the same frames in the same minutes, with
//! identical output (36 PFMs compared byte for byte: three sessions, 5 and 8 paths, 64 and 128
//! disparities, Middlebury with 1 and 2 threads). `perf record` over 1,000 runs of the session
//! frame now splits it: the matcher's bands (costs, aggregation, winners) 68 %, speckle
//! removal 12 % and hole filling 14 % ([`super::post`]), the census 2.6 %. Before, the
//! right-to-left loop alone was about a quarter of the bands' time, stalled on reloading the
//! vector it had just stored at offsets -1 and +1. (Stops 12-17 measured 9.2-9.9 ms on their
//! machines.) Dropping a path (4 paths) was
//! tried and gave obstacle overestimates beyond 0.2 m on the simulator sessions.
//!
//! **P2 at intensity edges** (stop 22). The penalty for a disparity jump along a path is P2 = 80
//! (with costs of at most 32, strong smoothing) except where the left image's grey level
//! steps by more than 16 between a pixel and its predecessor on that path, where it is 20: depth
//! edges mostly lie on intensity edges, and plain or noisy surfaces keep the full smoothing
//! (one P2 everywhere trades the two: P2 20 alone scored the Middlebury pairs as well, but left
//! 173 of the 240 noisy simulator frames of seeds 2100..2112 under 25 % matched, against 97).
//! bad-2.0, 64 disparities, 5 paths: Middlebury motorcycle 8.88 -> 7.51 %, aloe 11.26 ->
//! 7.63 % (third size, 80 disparities: 10.76 -> 7.42 %); on 200 noisy simulator frames
//! (`navcam sim dataset`, seed 910000) 51.9 -> 51.6 % against their true disparity. On
//! `cargo bench --bench stereo_sim` (the reported f(theta) median; committed sessions, then
//! fresh seeds 2000, 2100, 2200, 2300): 0.107 / 0.106 / 0.217 / 0.131 / 0.150 m ->
//! 0.114 / 0.105 / 0.223 / 0.138 / 0.134 m, and the nearest obstacle overestimated by more
//! than 0.2 m in 4 frames of the fresh sets -> 2 (worst +1.06 m -> +0.29 m). The per-pixel
//! penalties of a row are computed once before its paths ([`EdgeRows::penalties`]).
//!
//! **Flat costs.** Where every right pixel a left pixel could match has the same census string
//! (a uniform right view: a covered lens, a saturated or black image), its costs are equal at
//! every disparity and the winner would come from where the paths start at the image border
//! (which favours `d = 0`), not from the images. Such pixels, and column 0, are mismatches.
//! Before this check a pair with the right lens covered counted 50 % of its pixels as matched,
//! and a flat grey pair all of them. The check is a few vector passes over each right census
//! row (~0.1 ms per 320x240 frame); on the Middlebury motorcycle pair it moved bad-2.0 from
//! 9.63 % to 9.34 % (the left edge's column-0 matches were wrong).
//!
//! Threads: rows are split into bands processed in parallel (a rayon pool made once). A band also
//! runs `BAND_MARGIN` rows above (and, for 8 paths, below) its own, so the vertical paths enter it
//! warmed up; results near band seams can differ slightly from a single-thread run. Every buffer
//! is allocated in [`SgmMatcher::new`]; per frame nothing is allocated.

use super::census::{Census, CensusWindow};
use super::simd::{Backend, ByteLanes, Lanes, Scalar};
use super::{INVALID, StereoError};
use crate::image::{FloatMap, Gray};

/// Rows each band computes beyond its own at a seam (threads > 1).
pub const BAND_MARGIN: usize = 24;
/// Offset of `d = 0` inside a pixel's path-cost vector (room for the `d - 1` sentinel).
const PAD: usize = 16;
/// Value of the sentinels at `d = -1` and `d = D`.
const BIG: u8 = 0xff;

/// Aggregation directions.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Paths {
    /// Left, right, top-left, top, top-right: one pass, no cost volume.
    Five,
    /// All eight: two passes and a cost volume.
    Eight,
}

/// Parameters of the semi-global matcher.
#[derive(Clone, Debug, PartialEq)]
pub struct SgmParams {
    /// Number of disparities searched, `0..num_disp`; rounded up to a multiple of 32.
    pub num_disp: usize,
    /// Census window.
    pub census: CensusWindow,
    /// Penalty for a disparity change of one pixel between neighbours.
    pub p1: u8,
    /// Penalty for larger disparity changes ...
    pub p2: u8,
    /// ... and, where the left image's grey level steps by more than `edge_grey` between a
    /// pixel and its predecessor on the path, this one (`p1..=p2`; `p2` disables). Depth
    /// edges mostly lie on intensity edges, while a plain or noisy surface keeps the full
    /// smoothing (Hirschmüller 2008 adapts P2 to the intensity step in the same spirit).
    /// 20 since stop 22 (before: 80 everywhere); see the module documentation.
    pub p2_edge: u8,
    /// Grey-level step (0..255) above which `p2_edge` applies.
    pub edge_grey: u8,
    /// Aggregation directions.
    pub paths: Paths,
    /// Uniqueness margin in percent: the best cost must beat every other disparity (beyond
    /// +-1) by this much, else the pixel is invalid. 0 disables.
    pub uniqueness: u32,
    /// Left-right check tolerance in pixels; `None` disables the check.
    pub lr_max_diff: Option<u16>,
    /// Parabolic sub-pixel refinement.
    pub subpixel: bool,
    /// Worker threads (1 = single thread; rows are split into this many bands).
    pub threads: usize,
    /// Vector backend; `None` = the fastest this CPU has.
    pub backend: Option<Backend>,
}

impl Default for SgmParams {
    fn default() -> Self {
        SgmParams {
            num_disp: 64,
            census: CensusWindow::W9X7_SPARSE,
            p1: 7,
            p2: 80,
            p2_edge: 20,
            edge_grey: 16,
            paths: Paths::Five,
            uniqueness: 5,
            lr_max_diff: Some(1),
            subpixel: true,
            threads: 1,
            backend: None,
        }
    }
}

/// Why a pixel has no disparity (for hole filling).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(u8)]
pub enum Invalid {
    /// Has a disparity.
    Valid = 0,
    /// Failed the left-right check: most likely occluded in the right view (background).
    Occluded = 1,
    /// Ambiguous (uniqueness), outside the search range, or removed as a speckle.
    Mismatch = 2,
}

/// Winner-takes-all results of one row, one array per field (so that the per-pixel checks
/// vectorise).
struct Winners {
    best: Vec<u16>,
    min: Vec<u16>,
    /// 1 where the pixel passed the uniqueness test.
    unique: Vec<u8>,
    /// Sums at `best - 1` and `best + 1` (`min` at the ends of the range).
    minus: Vec<u16>,
    plus: Vec<u16>,
    /// The right view's winner at `x - best`.
    dr: Vec<i32>,
}

impl Winners {
    fn new(w: usize) -> Self {
        Winners {
            best: vec![0; w],
            min: vec![0; w],
            unique: vec![0; w],
            minus: vec![0; w],
            plus: vec![0; w],
            dr: vec![0; w],
        }
    }

    #[inline(always)]
    fn set(&mut self, x: usize, best: usize, min: u16, unique: bool, minus: u16, plus: u16) {
        self.best[x] = best as u16;
        self.min[x] = min;
        self.unique[x] = unique as u8;
        self.minus[x] = minus;
        self.plus[x] = plus;
    }
}

/// Per-band scratch buffers.
struct Band {
    /// Rows computed (with margins) and rows output.
    rows: std::ops::Range<usize>,
    core: std::ops::Range<usize>,
    cost: Vec<u8>,
    sum: Vec<u16>,
    volume: Vec<u16>,
    /// The right view's census planes of the current row, each padded by `d` zeros.
    rr: Vec<u8>,
    /// Per left pixel of the current row, 1 where its costs are the same at every disparity
    /// ([`flat_costs`]).
    flat: Vec<u8>,
    /// Scratch of [`flat_costs`].
    diff: [Vec<u8>; 2],
    /// Path costs of the previous and current row for the three vertical directions.
    prev: [Vec<u8>; 3],
    cur: [Vec<u8>; 3],
    minprev: [Vec<u8>; 3],
    mincur: [Vec<u8>; 3],
    /// Horizontal path costs of the previous and current pixel.
    h: [Vec<u8>; 2],
    /// P2 per pixel of the current row and path ([`EdgeRows::penalties`]).
    p2s: [Vec<u8>; 5],
    wta: Winners,
    disp_r: Vec<i32>,
    right_min: Vec<u16>,
    window: Vec<u16>,
    iota: Vec<u16>,
}

/// The semi-global matcher, with every buffer allocated for one image size.
pub struct SgmMatcher {
    params: SgmParams,
    width: usize,
    height: usize,
    d: usize,
    backend: Backend,
    census: Vec<Census>,
    /// Census byte planes of both views (the right one mirrored), `planes` per row.
    census_l: Vec<u8>,
    census_r: Vec<u8>,
    bands: Vec<Band>,
    kind: Vec<u8>,
    /// Uniqueness thresholds by minimum sum ([`is_unique`]).
    unique_thr: Vec<u16>,
    /// Worker threads, made once (`threads > 1`).
    pool: Option<rayon::ThreadPool>,
}

impl SgmMatcher {
    /// A matcher for `width x height` images.
    pub fn new(width: usize, height: usize, params: SgmParams) -> Result<Self, StereoError> {
        if width < 2
            || height < 2
            || width > crate::image::MAX_SIDE
            || height > crate::image::MAX_SIDE
        {
            return Err(StereoError::BadSize { width, height });
        }
        if params.num_disp == 0 || params.num_disp > 1024 {
            return Err(StereoError::BadParam(format!(
                "num_disp {} (1..=1024)",
                params.num_disp
            )));
        }
        if !params.census.is_valid() {
            return Err(StereoError::BadParam(format!(
                "census window {}x{} (odd sides, at most 64 bits)",
                params.census.width, params.census.height
            )));
        }
        let d = params.num_disp.div_ceil(32) * 32;
        // Path costs are bounded by max cost + P2 and live in u8 lanes.
        let pmax = 255 - params.census.bits();
        if params.p1 == 0 || params.p1 >= params.p2 || params.p2 as usize > pmax {
            return Err(StereoError::BadParam(format!(
                "P1 {} / P2 {} (need 0 < P1 < P2 <= {pmax} for a {}-bit census)",
                params.p1,
                params.p2,
                params.census.bits()
            )));
        }
        if params.p2_edge < params.p1 || params.p2_edge > params.p2 {
            return Err(StereoError::BadParam(format!(
                "P2 at edges {} (need P1 {} <= it <= P2 {})",
                params.p2_edge, params.p1, params.p2
            )));
        }
        let threads = params.threads.clamp(1, MAX_BANDS).min(height.div_ceil(8));
        let backend = match params.backend {
            Some(b) if !b.is_available() => {
                return Err(StereoError::BadParam(format!(
                    "backend {} is not available on this CPU",
                    b.name()
                )));
            }
            Some(b) => b,
            None => Backend::best(),
        };
        let ds = d + 2 * PAD;
        let mut bands = Vec::with_capacity(threads);
        for t in 0..threads {
            let core = (height * t / threads)..(height * (t + 1) / threads);
            let top = if t == 0 {
                0
            } else {
                core.start.saturating_sub(BAND_MARGIN)
            };
            let bottom = if t + 1 == threads || params.paths == Paths::Five {
                core.end
            } else {
                (core.end + BAND_MARGIN).min(height)
            };
            let rows = top..bottom;
            let n = rows.len();
            let path_vec = || {
                let mut v = vec![0u8; (width + 2) * ds];
                set_sentinels(&mut v, width, d, ds);
                v
            };
            let hvec = || {
                let mut v = vec![0u8; ds];
                v[PAD - 1] = BIG;
                v[PAD + d] = BIG;
                v
            };
            bands.push(Band {
                rows,
                core,
                cost: vec![0; width * d],
                sum: vec![0; width * d],
                volume: if params.paths == Paths::Eight {
                    vec![0; n * width * d]
                } else {
                    Vec::new()
                },
                rr: vec![0; params.census.planes() * (width + d)],
                prev: [path_vec(), path_vec(), path_vec()],
                cur: [path_vec(), path_vec(), path_vec()],
                minprev: [vec![0; width + 2], vec![0; width + 2], vec![0; width + 2]],
                mincur: [vec![0; width + 2], vec![0; width + 2], vec![0; width + 2]],
                h: [hvec(), hvec()],
                p2s: std::array::from_fn(|_| vec![params.p2; width]),
                wta: Winners::new(width),
                disp_r: vec![0; width],
                right_min: vec![0x7fff; width + d + 16],
                flat: vec![0; width],
                diff: [vec![0; width + d], vec![0; width + d]],
                window: vec![0; d],
                iota: (0..d as u16).collect(),
            });
        }
        Ok(SgmMatcher {
            census: (0..threads)
                .map(|_| Census::new(params.census, width))
                .collect(),
            params: SgmParams { threads, ..params },
            width,
            height,
            d,
            backend,
            census_l: vec![0; params.census.planes() * width * height],
            census_r: vec![0; params.census.planes() * width * height],
            bands,
            kind: vec![0; width * height],
            unique_thr: {
                // Sums are at most paths * (max cost + P2); S * u < min * 100 <=> S < thr.
                let paths = match params.paths {
                    Paths::Five => 5,
                    Paths::Eight => 8,
                };
                let smax = paths * (params.census.bits() as u32 + params.p2 as u32);
                let u = 100 - params.uniqueness.min(99);
                (0..=smax)
                    .map(|m| (m * 100).div_ceil(u).min(0x7fff) as u16)
                    .collect()
            },
            pool: if threads > 1 {
                Some(
                    rayon::ThreadPoolBuilder::new()
                        .num_threads(threads)
                        .thread_name(|i| format!("navcam-sgm-{i}"))
                        .build()
                        .map_err(|e| StereoError::BadParam(format!("matcher threads: {e}")))?,
                )
            } else {
                None
            },
        })
    }

    /// The parameters in use (`threads` clamped to what the image allows).
    pub fn params(&self) -> &SgmParams {
        &self.params
    }

    /// Disparities searched (`num_disp` rounded up to a multiple of 32).
    pub fn num_disp(&self) -> usize {
        self.params.num_disp
    }

    /// The vector backend in use.
    pub fn backend(&self) -> Backend {
        self.backend
    }

    /// Why each pixel of the last result is invalid ([`Invalid`] as `u8`, row-major).
    pub fn invalid_kinds(&self) -> &[u8] {
        &self.kind
    }

    /// Matches a rectified pair into `out` (reshaped to the image size): disparity in pixels
    /// (`x_right = x_left - d`), [`INVALID`] where there is none.
    pub fn compute(
        &mut self,
        left: &Gray,
        right: &Gray,
        out: &mut FloatMap,
    ) -> Result<(), StereoError> {
        for (what, img) in [("left", left), ("right", right)] {
            if img.size() != (self.width, self.height) {
                return Err(StereoError::SizeMismatch {
                    what,
                    got: img.size(),
                    want: (self.width, self.height),
                });
            }
        }
        out.reshape(self.width, self.height);
        let (w, h) = (self.width, self.height);
        let threads = self.bands.len();

        // Census of both images, in parallel row chunks.
        {
            let chunk_rows = h.div_ceil(threads);
            let np = self.params.census.planes();
            let census = &mut self.census;
            let cl = self.census_l.chunks_mut(chunk_rows * np * w);
            let cr = self.census_r.chunks_mut(chunk_rows * np * w);
            let jobs = census
                .iter_mut()
                .zip(cl)
                .zip(cr)
                .enumerate()
                .map(|(i, ((c, ol), or))| {
                    let r0 = i * chunk_rows;
                    let rows = r0..(r0 + chunk_rows).min(h);
                    move || {
                        c.transform(left, rows.clone(), ol, false);
                        c.transform(right, rows, or, true);
                    }
                });
            run_jobs(self.pool.as_ref(), jobs);
        }

        // Matching, one band per thread; each writes its own rows of `out` and `kind`.
        let ctx = Ctx {
            w,
            d: self.d,
            nd: self.params.num_disp,
            params: &self.params,
            planes: self.params.census.planes(),
            unique_thr: &self.unique_thr,
            census_l: &self.census_l,
            census_r: &self.census_r,
            guide: left.data(),
        };
        let backend = self.backend;
        let mut out_rows: &mut [f32] = out.data_mut();
        let mut kind_rows: &mut [u8] = &mut self.kind;
        let ctx = &ctx;
        let jobs = self.bands.iter_mut().map(|band| {
            let n = band.core.len() * w;
            let (o, rest) = std::mem::take(&mut out_rows).split_at_mut(n);
            out_rows = rest;
            let (k, krest) = std::mem::take(&mut kind_rows).split_at_mut(n);
            kind_rows = krest;
            move || run_band(backend, ctx, band, o, k)
        });
        run_jobs(self.pool.as_ref(), jobs);
        Ok(())
    }
}

/// Most bands a matcher splits the rows into.
const MAX_BANDS: usize = 64;

/// Runs the jobs on the matcher's own thread pool, or in this thread without one. The jobs
/// are held in a fixed-capacity vector and handed out by nested `rayon::join`s, whose jobs
/// live on the stack: nothing is allocated per frame.
fn run_jobs<F: FnOnce() + Send>(pool: Option<&rayon::ThreadPool>, jobs: impl Iterator<Item = F>) {
    let Some(pool) = pool else {
        jobs.for_each(|job| job());
        return;
    };
    let mut all: heapless::Vec<Option<F>, MAX_BANDS> = heapless::Vec::new();
    for job in jobs {
        // More bands than the fixed capacity (never with the clamped thread count) run here.
        if let Err(Some(j)) = all.push(Some(job)) {
            j()
        }
    }
    fn split<F: FnOnce() + Send>(jobs: &mut [Option<F>]) {
        match jobs.len() {
            0 => {}
            1 => {
                if let Some(j) = jobs[0].take() {
                    j()
                }
            }
            n => {
                let (a, b) = jobs.split_at_mut(n / 2);
                rayon::join(|| split(a), || split(b));
            }
        }
    }
    pool.install(|| split(&mut all));
}

fn set_sentinels(v: &mut [u8], width: usize, d: usize, ds: usize) {
    for x in 1..=width {
        v[x * ds + PAD - 1] = BIG;
        v[x * ds + PAD + d] = BIG;
    }
}

struct Ctx<'a> {
    w: usize,
    /// Disparities per pixel vector (a multiple of 32) and, of those, the ones searched.
    d: usize,
    nd: usize,
    params: &'a SgmParams,
    /// Census byte planes per pixel.
    planes: usize,
    /// Uniqueness threshold by minimum sum.
    unique_thr: &'a [u16],
    census_l: &'a [u8],
    census_r: &'a [u8],
    /// The left image (grey levels, row-major), for P2 at intensity edges.
    guide: &'a [u8],
}

fn run_band(backend: Backend, ctx: &Ctx, band: &mut Band, out: &mut [f32], kind: &mut [u8]) {
    match backend {
        Backend::Scalar => band_generic::<Scalar>(ctx, band, out, kind),
        #[cfg(target_arch = "x86_64")]
        Backend::Sse2 => band_generic::<super::simd::Sse2>(ctx, band, out, kind),
        #[cfg(target_arch = "x86_64")]
        // SAFETY: the backend was checked to be available when the matcher was built.
        Backend::Avx2 => unsafe { band_avx2(ctx, band, out, kind) },
        #[cfg(target_arch = "aarch64")]
        Backend::Neon => band_generic::<super::simd::Neon>(ctx, band, out, kind),
        #[allow(unreachable_patterns)]
        _ => band_generic::<Scalar>(ctx, band, out, kind),
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,popcnt")]
unsafe fn band_avx2(ctx: &Ctx, band: &mut Band, out: &mut [f32], kind: &mut [u8]) {
    band_generic::<super::simd::Avx2>(ctx, band, out, kind)
}

/// One band: both passes, winner-takes-all and the per-row checks.
#[inline(always)]
fn band_generic<V: Lanes>(ctx: &Ctx, band: &mut Band, out: &mut [f32], kind: &mut [u8]) {
    let (w, d) = (ctx.w, ctx.d);
    let ds = d + 2 * PAD;
    let p = ctx.params;
    let eight = p.paths == Paths::Eight;
    let rows = band.rows.clone();
    let core = band.core.clone();
    let cmax = p.census.bits() as u8;
    // Two path costs (each at most max cost + P2) add up in u8 lanes without overflow: pairs
    // are summed before widening to u16.
    let narrow = 2 * (p.census.bits() + p.p2 as usize) <= 255;

    let edges = Edges {
        guide: ctx.guide,
        w,
        p2: p.p2,
        p2_edge: p.p2_edge,
        grey: p.edge_grey,
    };
    reset_paths(band, w, d, ds);
    for y in rows.clone() {
        cost_row::<V>(ctx, y, band, cmax);
        let sum: &mut [u16] = if eight {
            let i = (y - rows.start) * w * d;
            &mut band.volume[i..i + w * d]
        } else {
            &mut band.sum
        };
        // SAFETY: every buffer has the sizes `pass_row` indexes (set up in `new`).
        unsafe {
            pass_row_any::<V>(
                w,
                d,
                &band.cost,
                &band.prev,
                &mut band.cur,
                &band.minprev,
                &mut band.mincur,
                Some(&mut band.h),
                p.p1,
                &mut band.p2s,
                edges.rows(y, (y > rows.start).then(|| y - 1)),
                narrow,
                sum,
                None,
            );
        }
        std::mem::swap(&mut band.prev, &mut band.cur);
        std::mem::swap(&mut band.minprev, &mut band.mincur);
        if !eight && core.contains(&y) {
            let o = (y - core.start) * w;
            let sc = RowScratch {
                wta: &mut band.wta,
                disp_r: &mut band.disp_r,
                right_min: &mut band.right_min,
                flat: &band.flat,
                window: &mut band.window,
                iota: &band.iota,
            };
            finish_row::<V>(
                ctx,
                &mut band.sum,
                sc,
                &mut out[o..o + w],
                &mut kind[o..o + w],
            );
        }
    }
    if !eight {
        return;
    }
    reset_paths(band, w, d, ds);
    for y in rows.clone().rev() {
        cost_row::<V>(ctx, y, band, cmax);
        let i = (y - rows.start) * w * d;
        // SAFETY: as above.
        unsafe {
            pass_row_any::<V>(
                w,
                d,
                &band.cost,
                &band.prev,
                &mut band.cur,
                &band.minprev,
                &mut band.mincur,
                None,
                p.p1,
                &mut band.p2s,
                edges.rows(y, Some(y + 1).filter(|&b| b < rows.end)),
                narrow,
                &mut band.sum,
                Some(&band.volume[i..i + w * d]),
            );
        }
        std::mem::swap(&mut band.prev, &mut band.cur);
        std::mem::swap(&mut band.minprev, &mut band.mincur);
        if core.contains(&y) {
            let o = (y - core.start) * w;
            let sc = RowScratch {
                wta: &mut band.wta,
                disp_r: &mut band.disp_r,
                right_min: &mut band.right_min,
                flat: &band.flat,
                window: &mut band.window,
                iota: &band.iota,
            };
            finish_row::<V>(
                ctx,
                &mut band.sum,
                sc,
                &mut out[o..o + w],
                &mut kind[o..o + w],
            );
        }
    }
}

/// P2 per pixel from the left image's intensity steps ([`SgmParams::p2_edge`]).
#[derive(Clone, Copy)]
struct Edges<'a> {
    guide: &'a [u8],
    w: usize,
    p2: u8,
    p2_edge: u8,
    grey: u8,
}

impl<'a> Edges<'a> {
    /// Row `y` and the row its vertical paths come from (`None` at the band's first row).
    fn rows(self, y: usize, from: Option<usize>) -> EdgeRows<'a> {
        let row = |r: usize| &self.guide[r * self.w..(r + 1) * self.w];
        EdgeRows {
            edges: self,
            cur: row(y),
            prev: from.map(row),
        }
    }
}

/// One row's grey levels and its predecessor row's, for [`EdgeRows::penalties`].
struct EdgeRows<'a> {
    edges: Edges<'a>,
    cur: &'a [u8],
    prev: Option<&'a [u8]>,
}

impl EdgeRows<'_> {
    /// P2 of every pixel of the row per path: `p2s[dir][x]` for the paths from the previous
    /// row (dir 0..3: from `x - 1`, `x`, `x + 1` there), `p2s[3]` from the left neighbour,
    /// `p2s[4]` from the right one. Where a predecessor is outside the image, `p2`.
    fn penalties(&self, p2s: &mut [Vec<u8>; 5]) {
        let e = self.edges;
        let w = e.w;
        if e.p2_edge == e.p2 {
            for v in p2s.iter_mut() {
                v[..w].fill(e.p2);
            }
            return;
        }
        let (p2, p2e, t) = (e.p2, e.p2_edge, e.grey);
        // out[i] = P2 for the step from b[i] to a[i] (zipped slices: no bounds checks, so the
        // loops vectorise).
        let pick = |out: &mut [u8], a: &[u8], b: &[u8]| {
            for ((o, &a), &b) in out.iter_mut().zip(a).zip(b) {
                *o = if a.abs_diff(b) > t { p2e } else { p2 };
            }
        };
        let g = &self.cur[..w];
        let [up_left, up, up_right, from_left, from_right] = p2s;
        match self.prev {
            Some(gp) => {
                let gp = &gp[..w];
                pick(&mut up[..w], g, gp);
                up_left[0] = p2;
                pick(&mut up_left[1..w], &g[1..], gp);
                pick(&mut up_right[..w - 1], g, &gp[1..]);
                up_right[w - 1] = p2;
            }
            None => {
                for v in [up_left, up, up_right] {
                    v[..w].fill(p2);
                }
            }
        }
        from_left[0] = p2;
        pick(&mut from_left[1..w], &g[1..], g);
        pick(&mut from_right[..w - 1], g, &g[1..]);
        from_right[w - 1] = p2;
    }
}

struct RowScratch<'a> {
    wta: &'a mut Winners,
    disp_r: &'a mut [i32],
    right_min: &'a mut [u16],
    flat: &'a [u8],
    window: &'a mut [u16],
    /// `0, 1, ..., d - 1`.
    iota: &'a [u16],
}

fn reset_paths(band: &mut Band, w: usize, d: usize, ds: usize) {
    for v in band.prev.iter_mut().chain(band.cur.iter_mut()) {
        v.fill(0);
        set_sentinels(v, w, d, ds);
    }
    for v in band.minprev.iter_mut().chain(band.mincur.iter_mut()) {
        v.fill(0);
    }
}

/// Census Hamming costs of row `y` for every pixel and disparity: per byte plane, the XOR of
/// the left pixel's byte with a contiguous run of the mirrored right row, bit-counted per byte.
/// (The default census's 4 planes get a copy with the plane count fixed, fully unrolled.)
/// Also marks the row's pixels whose costs are flat ([`flat_costs`]), from the same census row.
#[inline(always)]
fn cost_row<V: Lanes>(ctx: &Ctx, y: usize, band: &mut Band, cmax: u8) {
    match ctx.planes {
        4 => cost_row_np::<V, 4>(ctx, y, &mut band.rr, &mut band.cost, cmax),
        _ => cost_row_np::<V, 0>(ctx, y, &mut band.rr, &mut band.cost, cmax),
    }
    flat_costs(ctx, y, &mut band.diff, &mut band.flat);
}

/// Marks (1) the left pixels of row `y` whose costs are the same at every disparity they can
/// have (`0..lim`, `lim = min(x + 1, disparities)`): every right pixel they could match
/// carries the same census string, as where the right image is uniform (a covered lens, a
/// saturated or black view). Such a pixel's winner would be decided by where the paths start
/// at the image border, not by the images: it is a mismatch. So is column 0, whose only
/// candidate is `d = 0`.
fn flat_costs(ctx: &Ctx, y: usize, diff: &mut [Vec<u8>; 2], flat: &mut [u8]) {
    let (w, np) = (ctx.w, ctx.planes);
    let cr = &ctx.census_r[y * np * w..(y + 1) * np * w];
    flat_row(cr, w, np, ctx.nd, diff, flat);
}

/// [`flat_costs`] of one mirrored right row `cr` (`np` planes of `w` bytes) for `nd`
/// disparities; `diff` holds two buffers of at least `w + nd` zeros beyond `w`.
fn flat_row(cr: &[u8], w: usize, np: usize, nd: usize, diff: &mut [Vec<u8>; 2], flat: &mut [u8]) {
    // Right rows are stored mirrored: right pixel x is at w - 1 - x.
    // Left pixel x can match the mirrored right pixels m0..m0 + lim (m0 = w - 1 - x); its
    // costs are flat iff none of diff[m0..m0 + lim - 1] is set, where diff[m] != 0 iff m and
    // m + 1 differ in some plane (0 beyond w - 2: that is the image's left edge, where lim
    // shrinks). All loops below are plain vector loops: no branch depends on the images.
    // Both buffers hold w + nd bytes; beyond w - 1 they stay 0.
    let [a, b] = diff;
    let (mut src, mut dst) = (&mut a[..], &mut b[..]);
    src[..w].fill(0);
    for g in 0..np {
        let p = &cr[g * w..(g + 1) * w];
        for (d, (a, b)) in src[..w - 1].iter_mut().zip(p.iter().zip(&p[1..])) {
            *d |= a ^ b;
        }
    }
    // A sliding OR over len = nd - 1 diffs by doubling: where src[m] covers m..m + cover,
    // src[m] | src[m + cover] covers m..m + 2 cover.
    let len = nd - 1;
    let mut cover = 1;
    while 2 * cover <= len {
        for (d, (a, b)) in dst[..w]
            .iter_mut()
            .zip(src[..w].iter().zip(&src[cover..cover + w]))
        {
            *d = a | b;
        }
        std::mem::swap(&mut src, &mut dst);
        cover *= 2;
    }
    // Two overlapping windows of `cover` make one of `len`.
    let (near, far) = (&src[..w], &src[len.saturating_sub(cover)..][..w]);
    for (f, (&a, &b)) in flat[..w].iter_mut().zip(near.iter().zip(far).rev()) {
        *f = ((a | b) == 0 || len == 0) as u8;
    }
}

/// [`cost_row`] for `NP` planes (`NP = 0`: `ctx.planes`).
#[inline(always)]
fn cost_row_np<V: Lanes, const NP: usize>(
    ctx: &Ctx,
    y: usize,
    rr: &mut [u8],
    cost: &mut [u8],
    cmax: u8,
) {
    type B<V> = <V as Lanes>::Bytes;
    let (w, d) = (ctx.w, ctx.d);
    let np = if NP == 0 { ctx.planes } else { NP };
    let rs = w + d;
    let cl = &ctx.census_l[y * np * w..(y + 1) * np * w];
    let cr = &ctx.census_r[y * np * w..(y + 1) * np * w];
    // Each plane's padding (`d` zeros) is never written.
    for g in 0..np {
        rr[g * rs..g * rs + w].copy_from_slice(&cr[g * w..(g + 1) * w]);
    }
    let bl = <B<V> as ByteLanes>::LANES;
    let nk = d / bl;
    let r = rr.as_ptr();
    for x in 0..w {
        let base = w - 1 - x;
        let mut a = [B::<V>::splat(0); 8];
        for (g, ag) in a.iter_mut().enumerate().take(np) {
            *ag = B::<V>::splat(cl[g * w + x]);
        }
        for k in 0..nk {
            // SAFETY: g * rs + base + k * bl + bl <= np * rs = rr.len(); cost has w * d entries.
            unsafe {
                let off = base + k * bl;
                let mut acc = B::<V>::xor_popcnt(a[0], r.add(off));
                for (g, &ag) in a.iter().enumerate().take(np).skip(1) {
                    acc = acc.add(B::<V>::xor_popcnt(ag, r.add(g * rs + off)));
                }
                acc.store(cost.as_mut_ptr().add(x * d + k * bl));
            }
        }
        // Disparities beyond the image's left edge, and the vector's padding beyond the
        // disparities searched, get the largest cost.
        let lim = (x + 1).min(ctx.nd);
        if lim < d {
            cost[x * d + lim..(x + 1) * d].fill(cmax);
        }
    }
}

/// [`pass_row`] with the horizontal paths in registers where `d` is 1, 2, 4 or 8 byte vectors
/// (32..256 disparities with AVX2, 16..128 with 16-byte vectors), else in memory.
///
/// # Safety
/// As [`pass_row`].
#[allow(clippy::too_many_arguments)]
#[inline(always)]
unsafe fn pass_row_any<V: Lanes>(
    w: usize,
    d: usize,
    cost: &[u8],
    prev: &[Vec<u8>; 3],
    cur: &mut [Vec<u8>; 3],
    minprev: &[Vec<u8>; 3],
    mincur: &mut [Vec<u8>; 3],
    h: Option<&mut [Vec<u8>; 2]>,
    p1: u8,
    p2s: &mut [Vec<u8>; 5],
    rows: EdgeRows,
    narrow: bool,
    sum: &mut [u16],
    init: Option<&[u16]>,
) {
    rows.penalties(p2s);
    let p2s = &*p2s;
    // One arm runs, so each may move `h`.
    macro_rules! go {
        ($nk:literal) => {
            unsafe {
                pass_row::<V, $nk>(
                    w, d, cost, prev, cur, minprev, mincur, h, p1, p2s, narrow, sum, init,
                )
            }
        };
    }
    match d / <V::Bytes as ByteLanes>::LANES {
        1 => go!(1),
        2 => go!(2),
        4 => go!(4),
        8 => go!(8),
        _ => go!(0),
    }
}

/// A horizontal path's previous pixel: its vector in registers (`NK > 0` chunks) or in two
/// `d + 2 * PAD` buffers (`NK = 0`, previous and current, swapped per pixel), and its minimum.
struct HPath<Bv: ByteLanes, const NK: usize> {
    regs: [Bv; NK],
    next: [Bv; NK],
    min: Bv,
    prev: *mut u8,
    cur: *mut u8,
    min_u8: u8,
}

impl<Bv: ByteLanes, const NK: usize> HPath<Bv, NK> {
    /// A path entering the row: every cost 0 (the buffers' sentinels are already set). Null
    /// buffers: no horizontal path (nothing is written).
    ///
    /// # Safety
    /// Where `NK = 0`, non-null `prev` and `cur` hold `d + 2 * PAD` bytes.
    #[inline(always)]
    unsafe fn new(prev: *mut u8, cur: *mut u8, d: usize) -> Self {
        if NK == 0 && !prev.is_null() {
            // SAFETY: as the caller says.
            unsafe { std::slice::from_raw_parts_mut(prev.add(PAD), d).fill(0) };
        }
        HPath {
            regs: [Bv::splat(0); NK],
            next: [Bv::splat(0); NK],
            min: Bv::splat(0),
            prev,
            cur,
            min_u8: 0,
        }
    }

    /// The previous pixel's minimum and minimum + P2, splatted.
    #[inline(always)]
    fn mins(&self, vp2: Bv, p2: u8) -> (Bv, Bv) {
        if NK > 0 {
            (self.min, self.min.adds(vp2))
        } else {
            (
                Bv::splat(self.min_u8),
                Bv::splat(self.min_u8.saturating_add(p2)),
            )
        }
    }

    /// Chunk `k` (at byte offset `off` of a buffer) of this pixel's path costs from its costs
    /// `cv` and the previous pixel's (`mins` its minimum).
    ///
    /// # Safety
    /// `off` is `PAD + k * LANES` inside the buffers (`NK = 0`).
    #[inline(always)]
    unsafe fn step(&mut self, k: usize, off: usize, cv: Bv, (mp, mp2): (Bv, Bv), vp1: Bv) -> Bv {
        if NK > 0 {
            let big = Bv::splat(BIG);
            let a = self.regs[k];
            let below = if k > 0 { self.regs[k - 1] } else { big };
            let above = if k + 1 < NK { self.regs[k + 1] } else { big };
            let b = a.shift_up(below).min(a.shift_down(above)).adds(vp1);
            let lv = cv.adds(a.min(b).min(mp2).subs(mp));
            self.next[k] = lv;
            lv
        } else {
            // SAFETY: as the caller says.
            unsafe {
                let lv = step(cv, self.prev.add(off), mp, mp2, vp1);
                lv.store(self.cur.add(off));
                lv
            }
        }
    }

    /// Moves on to the next pixel, `mn` being this one's minimum over its chunks.
    #[inline(always)]
    fn advance(&mut self, mn: Bv) {
        if NK > 0 {
            self.regs = self.next;
            self.min = mn.hmin_splat();
        } else {
            self.min_u8 = mn.hmin();
            std::mem::swap(&mut self.prev, &mut self.cur);
        }
    }
}

/// One path step: new path costs of a pixel from its predecessor's vector `pb` (pointing at the
/// chunk's first disparity) and the predecessor's minimum `mp` (`mp2` = mp + P2).
///
/// # Safety
/// `pb - 1 .. pb + LANES + 1` readable.
#[inline(always)]
unsafe fn step<Bv: ByteLanes>(cv: Bv, pb: *const u8, mp: Bv, mp2: Bv, vp1: Bv) -> Bv {
    unsafe {
        let a = Bv::load(pb);
        let b = Bv::load(pb.sub(1)).min(Bv::load(pb.add(1))).adds(vp1);
        cv.adds(a.min(b).min(mp2).subs(mp))
    }
}

/// One row of path aggregation: the three directions from the previous row (`prev`, by
/// predecessor offsets -1, 0, +1 in x) and, when `h` is given, left-to-right and right-to-left.
/// `sum = init + sum of the path costs` (`init` = 0 when `None`). `narrow`: two path costs
/// add up in `u8` without saturating (2 * (max cost + P2) <= 255), so pairs are summed before
/// they are widened to `u16` (half the widening).
///
/// # Safety
/// `cost`, `sum` and `init` hold `w * d` values; `prev`/`cur` hold `(w + 2) * (d + 2 * PAD)`;
/// `minprev`/`mincur` hold `w + 2`; `h` holds two vectors of `d + 2 * PAD`; `d` is a multiple of
/// the byte vector width, and `d` = `NK` byte vectors where `NK > 0`.
///
/// `NK > 0` keeps the horizontal paths' previous vector in registers (`NK` chunks), its `d - 1`
/// and `d + 1` neighbours made by lane shifts and its minimum splatted in the vector unit.
/// `NK = 0` keeps it in `h` and reloads it at offsets -1 and +1: a load that straddles the
/// store just made cannot be forwarded from it, and that stall sat on the horizontal paths'
/// pixel-to-pixel dependency chain (the right-to-left loop was ~a quarter of the matcher's time
/// before, at 320x240 with 64 disparities). Both give identical results.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
unsafe fn pass_row<V: Lanes, const NK: usize>(
    w: usize,
    d: usize,
    cost: &[u8],
    prev: &[Vec<u8>; 3],
    cur: &mut [Vec<u8>; 3],
    minprev: &[Vec<u8>; 3],
    mincur: &mut [Vec<u8>; 3],
    h: Option<&mut [Vec<u8>; 2]>,
    p1: u8,
    p2s: &[Vec<u8>; 5],
    narrow: bool,
    sum: &mut [u16],
    init: Option<&[u16]>,
) {
    type B<V> = <V as Lanes>::Bytes;
    let ds = d + 2 * PAD;
    let bl = <B<V> as ByteLanes>::LANES;
    let l = V::LANES;
    let nk = if NK > 0 { NK } else { d / bl };
    debug_assert_eq!(nk * bl, d);
    let vp1 = B::<V>::splat(p1);
    let c = cost.as_ptr();
    let s = sum.as_mut_ptr();
    let pp = [prev[0].as_ptr(), prev[1].as_ptr(), prev[2].as_ptr()];
    let [c0, c1, c2] = cur;
    let cp = [c0.as_mut_ptr(), c1.as_mut_ptr(), c2.as_mut_ptr()];
    let has_h = h.is_some();
    let (hp, hc) = match h {
        Some([a, b]) => (a.as_mut_ptr(), b.as_mut_ptr()),
        None => (std::ptr::null_mut(), std::ptr::null_mut()),
    };
    // SAFETY: where there is a horizontal path, both buffers hold d + 2 * PAD bytes.
    let mut hz = unsafe { HPath::<B<V>, NK>::new(hp, hc, d) };
    let pv: [&[u8]; 5] = std::array::from_fn(|k| &p2s[k][..w]);

    unsafe {
        for x in 0..w {
            let mut mn = [B::<V>::splat(0xff); 4];
            let mut mp = [B::<V>::splat(0); 3];
            let mut mp2 = [B::<V>::splat(0); 3];
            for dir in 0..3 {
                let m = minprev[dir][x + dir]; // predecessor x - 1 + dir, stored at +1
                mp[dir] = B::<V>::splat(m);
                // SAFETY (here and below): x < w, the slices' length.
                mp2[dir] = B::<V>::splat(m.saturating_add(*pv[dir].get_unchecked(x)));
            }
            let p2 = *pv[3].get_unchecked(x);
            let hm = hz.mins(B::<V>::splat(p2), p2);
            for k in 0..nk {
                let off = PAD + k * bl;
                let cv = B::<V>::load(c.add(x * d + k * bl));
                let sp = s.add(x * d + k * bl);
                let (mut lo, mut hi) = match init {
                    Some(i) => {
                        let ip = i.as_ptr().add(x * d + k * bl);
                        (V::load(ip), V::load(ip.add(l)))
                    }
                    None => (V::splat(0), V::splat(0)),
                };
                let mut lvs = [B::<V>::splat(0); 4];
                for dir in 0..3 {
                    let pb = pp[dir].add((x + dir) * ds + off);
                    let lv = step(cv, pb, mp[dir], mp2[dir], vp1);
                    lv.store(cp[dir].add((x + 1) * ds + off));
                    mn[dir] = mn[dir].min(lv);
                    lvs[dir] = lv;
                }
                if has_h {
                    let lv = hz.step(k, off, cv, hm, vp1);
                    mn[3] = mn[3].min(lv);
                    lvs[3] = lv;
                }
                if narrow {
                    for pair in [lvs[0].adds(lvs[1]), lvs[2].adds(lvs[3])] {
                        let (a, b) = V::widen(pair);
                        lo = lo.add(a);
                        hi = hi.add(b);
                    }
                } else {
                    for &lv in &lvs[..3 + has_h as usize] {
                        let (a, b) = V::widen(lv);
                        lo = lo.add(a);
                        hi = hi.add(b);
                    }
                }
                lo.store(sp);
                hi.store(sp.add(l));
            }
            for dir in 0..3 {
                mincur[dir][x + 1] = mn[dir].hmin();
            }
            if has_h {
                hz.advance(mn[3]);
            }
        }
        if !has_h {
            return;
        }
        // Right to left.
        let mut hz = HPath::<B<V>, NK>::new(hz.prev, hz.cur, d);
        for x in (0..w).rev() {
            let p2 = *pv[4].get_unchecked(x);
            let hm = hz.mins(B::<V>::splat(p2), p2);
            let mut mn = B::<V>::splat(0xff);
            for k in 0..nk {
                let off = PAD + k * bl;
                let cv = B::<V>::load(c.add(x * d + k * bl));
                let lv = hz.step(k, off, cv, hm, vp1);
                mn = mn.min(lv);
                let sp = s.add(x * d + k * bl);
                let (a, b) = V::widen(lv);
                V::load(sp).add(a).store(sp);
                V::load(sp.add(l)).add(b).store(sp.add(l));
            }
            hz.advance(mn);
        }
    }
}

/// Winner-takes-all over `sum`, then uniqueness, the left-right check against the right view's
/// winners (`argmin_d S(xr + d, d)`, the smallest such `d` on ties) and sub-pixel refinement.
#[inline(always)]
fn finish_row<V: Lanes>(
    ctx: &Ctx,
    sum: &mut [u16],
    mut sc: RowScratch,
    out: &mut [f32],
    kind: &mut [u8],
) {
    let d = ctx.d;
    let p = ctx.params;
    // Packed sums `S << bits | d` order by sum, then by disparity: one minimum gives the
    // winner and its (smallest) disparity, for the left view and, through a sliding window,
    // for the right one. Where they do not fit the lanes, the sums are searched as they are.
    let bits = usize::BITS - (d - 1).leading_zeros();
    let paths = match p.paths {
        Paths::Five => 5,
        Paths::Eight => 8,
    };
    let smax = paths * (p.census.bits() as u32 + p.p2 as u32);
    if (smax << bits) | ((1 << bits) - 1) <= V::MAX as u32 {
        finish_packed::<V>(ctx, sum, &mut sc, bits);
    } else {
        finish_plain::<V>(ctx, sum, &mut sc);
    }
    finish_pixels(ctx, &mut sc, out, kind);
}

/// The uniqueness test of one pixel's sums `sp[..d]` with winner `best` and minimum `min`:
/// every sum beyond `best +- 1` exceeds the minimum by `uniqueness` percent
/// (`S * (100 - u) >= min * 100`). Counted as the sums below the threshold, which must be
/// only the winner's and its neighbours'.
///
/// # Safety
/// `sp` valid for `d` reads, `d` a multiple of `V::LANES`, `best < d`.
#[inline(always)]
unsafe fn is_unique<V: Lanes>(
    sp: *const u16,
    d: usize,
    best: usize,
    min: u16,
    uniqueness: u32,
    thr_table: &[u16],
) -> bool {
    if uniqueness == 0 {
        return true;
    }
    // S * u < min * 100  <=>  S < ceil(min * 100 / u), tabulated (sums stay below 0x7fff).
    let thr = thr_table[min as usize];
    let tv = V::splat(thr);
    let mut below = 0;
    for k in 0..d / V::LANES {
        // SAFETY: within `d` values.
        below += unsafe { V::load(sp.add(k * V::LANES)) }
            .lt_lanes(tv)
            .count_ones();
    }
    // SAFETY: best - 1 and best + 1 are read only inside 0..d.
    let near = unsafe {
        (min < thr) as u32
            + (best > 0 && *sp.add(best - 1) < thr) as u32
            + (best + 1 < d && *sp.add(best + 1) < thr) as u32
    };
    below / V::LANE_BITS == near
}

/// [`finish_row`]'s winners with packed sums (`bits` bits of disparity).
#[inline(always)]
fn finish_packed<V: Lanes>(ctx: &Ctx, sum: &[u16], sc: &mut RowScratch, bits: u32) {
    let (w, d) = (ctx.w, ctx.d);
    let p = ctx.params;
    let nk = d / V::LANES;
    let l = V::LANES;
    let mask = (1u16 << bits) - 1;
    let lr = p.lr_max_diff.is_some();
    let win = &mut *sc.window;
    win.fill(V::MAX);
    let wp = win.as_mut_ptr();
    let iota = sc.iota.as_ptr();
    let disp_r = &mut *sc.disp_r;
    // SAFETY: sum holds w * d values, win and iota d.
    unsafe {
        for x in 0..w {
            let sp = sum.as_ptr().add(x * d);
            // A sliding window of running minima, `win[j]` for right pixel `x - j`: each left
            // pixel shifts it one lane up and takes the minimum with its packed sums; what
            // leaves at `j = d - 1` is final.
            if lr && x >= d {
                disp_r[x - d] = (V::load(wp.add(d - l)).last() & mask) as i32;
            }
            let mut mv = V::splat(V::MAX);
            let mut prev = V::splat(V::MAX);
            for k in 0..nk {
                let pk = V::load(sp.add(k * l))
                    .shl(bits)
                    .or(V::load(iota.add(k * l)));
                mv = mv.min(pk);
                if lr {
                    let old = V::load(wp.add(k * l));
                    old.shift_in(prev).min(pk).store(wp.add(k * l));
                    prev = old;
                }
            }
            let m = mv.hmin();
            let best = (m & mask) as usize;
            let min = m >> bits;
            let unique = is_unique::<V>(sp, d, best, min, p.uniqueness, ctx.unique_thr);
            sc.wta.set(
                x,
                best,
                min,
                unique,
                if best > 0 { *sp.add(best - 1) } else { min },
                if best + 1 < d { *sp.add(best + 1) } else { min },
            );
        }
    }
    if lr {
        for xr in w.saturating_sub(d)..w {
            // Right pixel xr was last updated by x = w - 1 at j = w - 1 - xr.
            disp_r[xr] = (win[w - 1 - xr] & mask) as i32;
        }
    }
}

/// [`finish_row`]'s winners from the sums as they are.
#[inline(always)]
fn finish_plain<V: Lanes>(ctx: &Ctx, sum: &[u16], sc: &mut RowScratch) {
    let (w, d) = (ctx.w, ctx.d);
    let p = ctx.params;
    let nk = d / V::LANES;
    let l = V::LANES;
    for x in 0..w {
        let row = &sum[x * d..(x + 1) * d];
        let sp = row.as_ptr();
        // SAFETY: `row` has d = nk * LANES values.
        unsafe {
            let mut mv = V::load(sp);
            for k in 1..nk {
                mv = mv.min(V::load(sp.add(k * l)));
            }
            let m = mv.hmin();
            let mut best = 0;
            for k in 0..nk {
                if let Some(i) = V::load(sp.add(k * l)).first_eq(m) {
                    best = k * l + i;
                    break;
                }
            }
            let unique = is_unique::<V>(sp, d, best, m, p.uniqueness, ctx.unique_thr);
            let saved = [row[best.saturating_sub(1)], m, row[(best + 1).min(d - 1)]];
            sc.wta.set(
                x,
                best,
                m,
                unique,
                if best > 0 { saved[0] } else { m },
                if best + 1 < d { saved[2] } else { m },
            );
        }
    }
    // The right view's winners from the same sums: right pixel xr sees S(xr + d, d). A
    // reversed array (t = w - 1 - x + d) makes each pixel's chunk a contiguous run of t.
    if p.lr_max_diff.is_some() {
        // A sliding window of running minima, `win[j]` for right pixel `x - j`: each left
        // pixel shifts it one lane up and takes the minimum with its sums. What leaves the
        // window at `j = d - 1` is final. (Working in registers avoids reloading memory that was
        // just stored at an overlapping offset, which stalls store forwarding.)
        let rm = &mut *sc.right_min;
        let win = &mut *sc.window;
        win.fill(0x7fff);
        let wp = win.as_mut_ptr();
        // SAFETY: win holds d values, sum w * d, rm w + d + 16.
        unsafe {
            for x in 0..w {
                if x >= d {
                    rm[w - 1 - (x - d)] = V::load(wp.add(d - l)).last();
                }
                for k in (0..nk).rev() {
                    let cur = V::load(wp.add(k * l));
                    let prev = if k > 0 {
                        V::load(wp.add((k - 1) * l))
                    } else {
                        V::splat(0x7fff)
                    };
                    cur.shift_in(prev)
                        .min(V::load(sum.as_ptr().add(x * d + k * l)))
                        .store(wp.add(k * l));
                }
            }
        }
        for xr in w.saturating_sub(d)..w {
            // Right pixel xr was last updated by x = w - 1 at j = w - 1 - xr.
            rm[w - 1 - xr] = win[w - 1 - xr];
        }
        sc.disp_r.fill(-1);
        for x in 0..w {
            let base = w - 1 - x;
            for k in 0..nk {
                // SAFETY: as above.
                let mut m = unsafe {
                    V::load(rm.as_ptr().add(base + k * l))
                        .eq_lanes(V::load(sum.as_ptr().add(x * d + k * l)))
                };
                while m != 0 {
                    let lane = (m.trailing_zeros() / V::LANE_BITS) as usize;
                    m &= !(((1u64 << V::LANE_BITS) - 1) << (lane as u32 * V::LANE_BITS));
                    let dd = k * l + lane;
                    // Increasing x finds the smallest disparity of each right pixel first.
                    if dd <= x && sc.disp_r[x - dd] < 0 {
                        sc.disp_r[x - dd] = dd as i32;
                    }
                }
            }
        }
    }
}

/// [`finish_row`]'s checks and sub-pixel refinement per pixel, from the winners.
#[inline(always)]
fn finish_pixels(ctx: &Ctx, sc: &mut RowScratch, out: &mut [f32], kind: &mut [u8]) {
    let (w, d) = (ctx.w, ctx.d);
    let nd = ctx.nd as i32;
    let p = ctx.params;
    let wt = &mut *sc.wta;
    // The right view's winner at each pixel's match (a gather), then branch-free checks over
    // the arrays, which the compiler vectorises: which check fails depends on the image, not
    // on anything predictable.
    let lr = p.lr_max_diff.is_some();
    let maxdiff = p.lr_max_diff.unwrap_or(0) as i32;
    if lr {
        for (x, (dr, &b)) in wt.dr[..w].iter_mut().zip(&wt.best[..w]).enumerate() {
            *dr = sc.disp_r[x.saturating_sub(b as usize)];
        }
    }
    let (out, kind) = (&mut out[..w], &mut kind[..w]);
    let (best, min, unique) = (&wt.best[..w], &wt.min[..w], &wt.unique[..w]);
    let (minus, plus, drs) = (&wt.minus[..w], &wt.plus[..w], &wt.dr[..w]);
    let flat = &sc.flat[..w];
    for x in 0..w {
        let b = best[x] as i32;
        let mismatch = (b > x as i32) | (b >= nd) | (unique[x] == 0) | (flat[x] != 0);
        let dr = drs[x];
        let occluded = lr & ((dr < 0) | ((dr - b).abs() > maxdiff));
        // Equiangular (V-shaped) fit: census costs are L1-like, for which a parabola pulls
        // sub-pixel positions towards integers.
        let (m, a, c) = (min[x] as i32, minus[x] as i32, plus[x] as i32);
        let denom = 2 * (a - m).max(c - m).max(1);
        let frac = ((a - c) as f32 / denom as f32).clamp(-0.5, 0.5);
        let sub = p.subpixel & (b > 0) & (b + 1 < d as i32);
        let disp = b as f32 + if sub { frac } else { 0.0 };
        out[x] = if mismatch | occluded { INVALID } else { disp };
        kind[x] = if mismatch {
            Invalid::Mismatch as u8
        } else if occluded {
            Invalid::Occluded as u8
        } else {
            Invalid::Valid as u8
        };
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// One row of aggregation by `pass_row::<V, NK>`: the sums, the three vertical paths'
    /// vectors and minima, from random costs and a random previous row.
    fn aggregate_row<V: Lanes, const NK: usize>(
        w: usize,
        d: usize,
        seed: u32,
        init: bool,
    ) -> (Vec<u16>, [Vec<u8>; 3], [Vec<u8>; 3]) {
        let ds = d + 2 * PAD;
        let mut s = seed;
        let mut rnd = move || {
            s = s.wrapping_mul(1_103_515_245).wrapping_add(12345);
            (s >> 16) as u8
        };
        // Costs up to a 32-bit census's 32; previous path costs up to 32 + P2.
        let cost: Vec<u8> = (0..w * d).map(|_| rnd() % 33).collect();
        let mut prev: [Vec<u8>; 3] = std::array::from_fn(|_| vec![0u8; (w + 2) * ds]);
        let mut minprev: [Vec<u8>; 3] = std::array::from_fn(|_| vec![0u8; w + 2]);
        for (p, m) in prev.iter_mut().zip(minprev.iter_mut()) {
            for x in 1..=w {
                let v = &mut p[x * ds + PAD..x * ds + PAD + d];
                for e in v.iter_mut() {
                    *e = rnd() % 113;
                }
                m[x] = *v.iter().min().unwrap();
            }
            set_sentinels(p, w, d, ds);
        }
        let mut cur: [Vec<u8>; 3] = std::array::from_fn(|_| vec![0u8; (w + 2) * ds]);
        for c in cur.iter_mut() {
            set_sentinels(c, w, d, ds);
        }
        let mut mincur: [Vec<u8>; 3] = std::array::from_fn(|_| vec![0u8; w + 2]);
        let mut h: [Vec<u8>; 2] = std::array::from_fn(|_| {
            let mut v = vec![0u8; ds];
            v[PAD - 1] = BIG;
            v[PAD + d] = BIG;
            v
        });
        let start: Vec<u16> = (0..w * d).map(|i| (i % 500) as u16).collect();
        let mut sum = vec![0u16; w * d];
        // P2 per pixel and path as at intensity edges: 20 at some pixels, 80 elsewhere.
        let p2s: [Vec<u8>; 5] = std::array::from_fn(|k| {
            (0..w)
                .map(|x| if (x * 7 + k * 3) % 5 == 0 { 20 } else { 80 })
                .collect()
        });
        // SAFETY: every buffer has the sizes pass_row requires.
        unsafe {
            pass_row::<V, NK>(
                w,
                d,
                &cost,
                &prev,
                &mut cur,
                &minprev,
                &mut mincur,
                Some(&mut h),
                7,
                &p2s,
                true,
                &mut sum,
                init.then_some(&start[..]),
            );
        }
        (sum, cur, mincur)
    }

    /// The horizontal paths in registers (`NK > 0`) give exactly what the in-memory version
    /// gives, for every backend this CPU has.
    #[test]
    fn register_and_memory_horizontal_paths_agree() {
        fn check<V: Lanes, const NK: usize>() {
            let d = NK * <V::Bytes as ByteLanes>::LANES;
            for (seed, init) in [(1, false), (2, true), (3, false)] {
                let a = aggregate_row::<V, NK>(37, d, seed, init);
                let b = aggregate_row::<V, 0>(37, d, seed, init);
                assert!(a == b, "NK {NK}, d {d}, seed {seed}");
            }
        }
        check::<Scalar, 2>();
        check::<Scalar, 4>();
        #[cfg(target_arch = "x86_64")]
        {
            check::<crate::stereo::simd::Sse2, 4>();
            if Backend::Avx2.is_available() {
                #[target_feature(enable = "avx2,popcnt")]
                unsafe fn avx2() {
                    check::<crate::stereo::simd::Avx2, 1>();
                    check::<crate::stereo::simd::Avx2, 2>();
                    check::<crate::stereo::simd::Avx2, 4>();
                }
                // SAFETY: AVX2 is present.
                unsafe { avx2() };
            }
        }
        #[cfg(target_arch = "aarch64")]
        {
            check::<crate::stereo::simd::Neon, 4>();
            check::<crate::stereo::simd::Neon, 8>();
        }
    }

    #[test]
    fn p2_is_lowered_only_across_intensity_steps() {
        // Two rows of 5 pixels: the current row steps from 10 to 60 between x = 1 and 2; the
        // row above is 10 except a 30 at x = 3 (a step of 20 from 10, of 30 from 60).
        let guide = [10u8, 10, 10, 30, 10, 10, 10, 60, 60, 60];
        let e = Edges {
            guide: &guide,
            w: 5,
            p2: 80,
            p2_edge: 20,
            grey: 16,
        };
        let mut p2s: [Vec<u8>; 5] = std::array::from_fn(|_| vec![0; 5]);
        e.rows(1, Some(0)).penalties(&mut p2s);
        let [up_left, up, up_right, from_left, from_right] = &p2s;
        // Predecessors outside the row keep P2.
        assert_eq!(from_left, &[80, 80, 20, 80, 80]);
        assert_eq!(from_right, &[80, 20, 80, 80, 80]);
        assert_eq!(up, &[80, 80, 20, 20, 20]);
        assert_eq!(up_left, &[80, 80, 20, 20, 20]);
        assert_eq!(up_right, &[80, 80, 20, 20, 80]);
        // A band's first row has no row above: P2 for its vertical paths.
        e.rows(1, None).penalties(&mut p2s);
        assert!(p2s[..3].iter().all(|v| v.iter().all(|&p| p == 80)));
        assert_eq!(p2s[3], [80, 80, 20, 80, 80]);
        // p2_edge = p2 disables it.
        let off = Edges { p2_edge: 80, ..e };
        off.rows(1, Some(0)).penalties(&mut p2s);
        assert!(p2s.iter().all(|v| v.iter().all(|&p| p == 80)));
    }

    #[test]
    fn flat_rows_match_a_direct_check() {
        // Rows with runs of equal census strings of many lengths, against the definition:
        // left pixel x is flat iff the right pixels x - lim + 1 ..= x (lim = min(x + 1, nd))
        // all have the same strings.
        let (w, np) = (150, 4);
        let mut seed = 7u32;
        let mut rnd = move || {
            seed = seed.wrapping_mul(1_103_515_245).wrapping_add(12345);
            seed >> 16
        };
        for trial in 0..40 {
            // The real right row: runs of one string, up to 80 (even trials) or 6 long.
            let mut real = vec![[0u8; 4]; w];
            let mut x = 0;
            while x < w {
                let run = 1 + rnd() as usize % if trial % 2 == 0 { 80 } else { 6 };
                let v = [rnd() as u8 & 3, rnd() as u8 & 1, 0, rnd() as u8 & 1];
                for p in real.iter_mut().skip(x).take(run) {
                    *p = v;
                }
                x += run;
            }
            // Stored as the matcher stores it: mirrored, one plane after the other.
            let mut cr = vec![0u8; np * w];
            for (x, v) in real.iter().enumerate() {
                for g in 0..np {
                    cr[g * w + (w - 1 - x)] = v[g];
                }
            }
            for nd in [1, 2, 5, 32, 63, 64, 100, 200] {
                let mut diff = [vec![0u8; w + nd], vec![0u8; w + nd]];
                let mut flat = vec![9u8; w];
                super::flat_row(&cr, w, np, nd, &mut diff, &mut flat);
                for x in 0..w {
                    let lim = (x + 1).min(nd);
                    let want = (x + 1 - lim..=x).all(|k| real[k] == real[x]);
                    assert_eq!(flat[x], want as u8, "trial {trial} nd {nd} x {x}");
                }
            }
        }
    }
}
