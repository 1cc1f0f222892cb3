//! Stereo depth: disparity from a rectified grey pair, then depth, the floor and free space.
//!
//! - [`sgm`]: the semi-global matcher (census cost, 5 or 8 paths, sub-pixel, uniqueness,
//!   left-right check), vectorised through [`simd`] (AVX2 / SSE2 / NEON / scalar).
//! - [`sad`]: the thesis's SAD block matcher (its eq. 2.26), the baseline.
//! - [`post`]: speckle removal and the edge-aware hole filling that replaces the thesis's WLS
//!   filter.
//! - [`StereoMatcher`]: one of the two matchers plus post-processing, built once for an image
//!   size and disparity range, with a second look at a denoised pair where too little matched
//!   ([`MatcherConfig::denoise_below`]); what the CLI and the pipeline call.
//! - [`colormap`]: JET, grey, HSV and BONE renderings as OpenCV draws them.
//! - [`eval`]: Middlebury-style scores (bad-N counting invalid pixels as errors, density).
//! - [`floor`], [`freespace`], [`pipeline`]: the floor plane fitted from disparity, the stereo
//!   floor mask, the free distance per heading and the nearest obstacle, and
//!   [`pipeline::StereoPipeline`] which ties them together for the agent.
//!
//! Disparity convention (as Middlebury and [`crate::rig`]): `x_right = x_left - d`, in pixels,
//! [`INVALID`] (`+inf`) where there is none.

pub mod census;
pub mod colormap;

pub mod eval;
pub mod floor;
pub mod freespace;
pub mod pipeline;
pub mod post;
pub mod sad;
pub mod sgm;
pub mod simd;

use crate::image::{FloatMap, Gray};
use thiserror::Error;

/// Disparity value of pixels without one.
pub const INVALID: f32 = f32::INFINITY;

/// Errors of the stereo stage.
#[derive(Debug, Error, PartialEq)]
pub enum StereoError {
    #[error("invalid image size {width}x{height} for stereo")]
    BadSize { width: usize, height: usize },
    #[error("{what} image is {}x{}, the matcher was built for {}x{}", got.0, got.1, want.0, want.1)]
    SizeMismatch {
        what: &'static str,
        got: (usize, usize),
        want: (usize, usize),
    },
    #[error("bad stereo parameter: {0}")]
    BadParam(String),
}

/// Which matcher.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Method {
    /// SAD block matching (the thesis's baseline).
    Sad,
    /// Semi-global matching.
    Sgm,
}

impl std::str::FromStr for Method {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s.to_ascii_lowercase().as_str() {
            "sad" | "bm" => Ok(Method::Sad),
            "sgm" | "sgbm" => Ok(Method::Sgm),
            _ => Err(format!("unknown stereo method {s:?} (sad or sgm)")),
        }
    }
}

/// Everything that configures a [`StereoMatcher`].
#[derive(Clone, Debug, PartialEq)]
pub struct MatcherConfig {
    pub method: Method,
    /// Disparities searched, `0..num_disp` (SGM works in vectors of 32 disparities and masks the ones beyond).
    pub num_disp: usize,
    pub sgm: sgm::SgmParams,
    pub sad: sad::SadParams,
    /// Speckle removal: largest region removed, in pixels (0 disables) ...
    pub speckle_size: usize,
    /// ... and the disparity step that separates regions, in pixels.
    pub speckle_range: f32,
    /// Edge-aware hole filling (SGM's invalid pixels get an interpolated disparity).
    pub fill: bool,
    /// A second look at a denoised pair: when fewer than this share of the pixels matched,
    /// both images are blurred ([`crate::image::binomial3`]) and matched again, and that
    /// result is kept ([`StereoMatcher::denoised`]); 0 never. The default is the share under
    /// which the agent does not use a frame at all ([`pipeline::MIN_USABLE_MATCHED`]), so the
    /// second look only ever costs time on frames that would otherwise say nothing. Sensor
    /// noise and JPEG blocks swamp a low-contrast floor's texture (a carpet's grey levels vary
    /// by a few units) and census bits flip; the blur halves the noise and keeps texture
    /// coarser than a pixel. It is not the default for every frame: on the clean Middlebury
    /// pairs it costs bad-2.0 (motorcycle 7.48 -> 8.69 %, aloe 7.60 -> 9.51 %), and on the
    /// `stereo_sim` bench's noisy worlds, blurring every frame gave nearest-obstacle
    /// overestimates (up to +1.20 m) that the unblurred frames did not.
    pub denoise_below: f32,
}

impl Default for MatcherConfig {
    fn default() -> Self {
        MatcherConfig {
            method: Method::Sgm,
            num_disp: 64,
            sgm: sgm::SgmParams::default(),
            sad: sad::SadParams::default(),
            speckle_size: 100,
            speckle_range: 1.0,
            fill: true,
            denoise_below: pipeline::MIN_USABLE_MATCHED,
        }
    }
}

impl MatcherConfig {
    /// The default configuration for `method` with `num_disp` disparities and `threads`.
    pub fn new(method: Method, num_disp: usize, threads: usize) -> Self {
        let mut c = MatcherConfig {
            method,
            num_disp,
            ..Default::default()
        };
        c.sgm.threads = threads;
        if method == Method::Sad {
            c.fill = false;
        }
        c
    }
}

enum Inner {
    Sad(sad::SadMatcher),
    Sgm(sgm::SgmMatcher),
}

/// A matcher plus post-processing, allocated once for one image size.
pub struct StereoMatcher {
    config: MatcherConfig,
    inner: Inner,
    speckle: post::SpeckleFilter,
    filler: post::HoleFiller,
    kind: Vec<u8>,
    raw_valid: usize,
    /// The denoised pair of the second look, and the blur's scratch row.
    smooth: (Gray, Gray),
    smooth_row: Vec<u16>,
    denoised: bool,
}

impl StereoMatcher {
    pub fn new(width: usize, height: usize, config: MatcherConfig) -> Result<Self, StereoError> {
        let inner = match config.method {
            Method::Sad => Inner::Sad(sad::SadMatcher::new(
                width,
                height,
                sad::SadParams {
                    num_disp: config.num_disp,
                    ..config.sad.clone()
                },
            )?),
            Method::Sgm => Inner::Sgm(sgm::SgmMatcher::new(
                width,
                height,
                sgm::SgmParams {
                    num_disp: config.num_disp,
                    ..config.sgm.clone()
                },
            )?),
        };
        if !(0.0..=1.0).contains(&config.denoise_below) {
            return Err(StereoError::BadParam(format!(
                "denoise_below {} (a share of the pixels, 0..=1)",
                config.denoise_below
            )));
        }
        if config.speckle_range.is_nan() || config.speckle_range < 0.0 {
            return Err(StereoError::BadParam(format!(
                "speckle range {}",
                config.speckle_range
            )));
        }
        Ok(StereoMatcher {
            config,
            inner,
            speckle: post::SpeckleFilter::new(width, height),
            filler: post::HoleFiller::new(width, height),
            kind: vec![0; width * height],
            raw_valid: 0,
            smooth: (Gray::new(width, height), Gray::new(width, height)),
            smooth_row: vec![0; width],
            denoised: false,
        })
    }

    pub fn config(&self) -> &MatcherConfig {
        &self.config
    }

    /// Disparities actually searched.
    pub fn num_disp(&self) -> usize {
        match &self.inner {
            Inner::Sad(m) => m.params().num_disp,
            Inner::Sgm(m) => m.num_disp(),
        }
    }

    /// The SGM vector backend, if this is an SGM matcher.
    pub fn backend(&self) -> Option<simd::Backend> {
        match &self.inner {
            Inner::Sgm(m) => Some(m.backend()),
            Inner::Sad(_) => None,
        }
    }

    /// Per pixel of the last result: [`sgm::Invalid`] as `u8` (0 = matched; otherwise why it
    /// had no match, even where hole filling then gave it a value).
    pub fn kinds(&self) -> &[u8] {
        &self.kind
    }

    /// Pixels matched before hole filling in the last result.
    pub fn matched_pixels(&self) -> usize {
        self.raw_valid
    }

    /// Whether the last result came from the second look at the denoised pair
    /// ([`MatcherConfig::denoise_below`]).
    pub fn denoised(&self) -> bool {
        self.denoised
    }

    /// Matches a rectified grey pair into `out` (reshaped to the image size); where too little
    /// matched, matches the denoised pair again and keeps that ([`MatcherConfig::denoise_below`]).
    pub fn compute(
        &mut self,
        left: &Gray,
        right: &Gray,
        out: &mut FloatMap,
    ) -> Result<(), StereoError> {
        self.denoised = false;
        self.compute_once(left, right, out)?;
        let n = left.width() * left.height();
        if (self.raw_valid as f64) < self.config.denoise_below as f64 * n as f64 {
            // Moved out and back so that `compute_once` can borrow `self` (no allocation).
            let (mut l, mut r) = std::mem::take(&mut self.smooth);
            crate::image::binomial3(left, &mut l, &mut self.smooth_row);
            crate::image::binomial3(right, &mut r, &mut self.smooth_row);
            let res = self.compute_once(&l, &r, out);
            self.smooth = (l, r);
            res?;
            self.denoised = true;
        }
        Ok(())
    }

    fn compute_once(
        &mut self,
        left: &Gray,
        right: &Gray,
        out: &mut FloatMap,
    ) -> Result<(), StereoError> {
        match &mut self.inner {
            Inner::Sad(m) => {
                m.compute(left, right, out)?;
                for (k, v) in self.kind.iter_mut().zip(out.data()) {
                    *k = if v.is_finite() {
                        0
                    } else {
                        sgm::Invalid::Mismatch as u8
                    };
                }
            }
            Inner::Sgm(m) => {
                m.compute(left, right, out)?;
                self.kind.copy_from_slice(m.invalid_kinds());
            }
        }
        self.speckle.apply(
            out,
            &mut self.kind,
            self.config.speckle_size,
            self.config.speckle_range,
        );
        self.raw_valid = out.data().iter().filter(|v| v.is_finite()).count();
        if self.config.fill {
            self.filler.apply(out, &self.kind, left);
        }
        Ok(())
    }
}
