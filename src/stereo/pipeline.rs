//! [`StereoPipeline`]: the stereo stage as the agent uses it. Built once for a rig and a
//! disparity range, it takes a rectified grey pair per frame and fills, in buffers it owns:
//! the disparity map, the fitted floor plane, the stereo floor mask, the free distance per
//! heading ([`FreeSpace`]) and the nearest obstacle in the robot's path.
//!
//! ```no_run
//! use navcam::rig::Rig;
//! use navcam::stereo::pipeline::{PipelineConfig, StereoPipeline};
//! # let (left, right) = (navcam::image::Gray::new(320, 240), navcam::image::Gray::new(320, 240));
//! let rig = Rig::default(); // or Rectifier::rig(height, pitch) from a calibration
//! let mut stereo = StereoPipeline::new(&rig, PipelineConfig::default()).unwrap();
//! // per frame (left/right already rectified, grey):
//! let out = stereo.process(&left, &right).unwrap();
//! if out.usable() {
//!     let f = out.free_space;            // [f32; 7] in nav::HEADINGS_DEG order, metres, <= 2.0
//!     let stop = out.nearest_obstacle_m.is_some_and(|d| d < 0.5);
//! }
//! ```
//!
//! For `decide`: `StereoView { free: out.clear_space, nearest_m: out.nearest_seen_m,
//! seen_free: out.free_space }` when
//! `out.usable()`, else no stereo view. Nearer than [`StereoPipeline::visible_from_m`] the floor
//! itself is not seen (see [`super::freespace`]).
//!
//! The disparity used for the floor and free space is the hole-filled one (so textureless
//! surfaces get the disparity of their edges); the floor plane is fitted only to pixels that
//! were really matched.

use super::floor::{FloorFit, FloorFitter, FloorParams};
use super::freespace::{FreeSpaceEstimator, FreeSpaceParams};
use super::{MatcherConfig, Method, StereoError, StereoMatcher};
use crate::image::{FloatMap, Gray};
use crate::nav::FreeSpace;
use crate::rig::Rig;

/// Configuration of the whole stereo stage.
#[derive(Clone, Debug, PartialEq)]
pub struct PipelineConfig {
    pub matcher: MatcherConfig,
    pub floor: FloorParams,
    pub free: FreeSpaceParams,
}

impl Default for PipelineConfig {
    /// SGM with 64 disparities (depth from 0.21 m on the default rig), one thread.
    fn default() -> Self {
        PipelineConfig {
            matcher: MatcherConfig::new(Method::Sgm, 64, 1),
            floor: FloorParams::default(),
            free: FreeSpaceParams::default(),
        }
    }
}

/// What one frame gave (borrowed from the pipeline's buffers).
#[derive(Debug)]
pub struct StereoOutput<'a> {
    /// Disparity of the left image (px, `x_right = x_left - d`), hole-filled; `inf` = none.
    pub disparity: &'a FloatMap,
    /// 255 = floor, 0 = other (from disparity and the fitted plane).
    pub floor_mask: &'a Gray,
    /// The floor plane and the mount geometry it implies.
    pub floor: FloorFit,
    /// Free distance per heading (m), in [`crate::nav::HEADINGS_DEG`] order.
    pub free_space: FreeSpace,
    /// Nearest obstacle in the robot's path (`theta = 0` corridor), if one is seen, or where
    /// the floor evidence ends (conservative, like `free_space`).
    pub nearest_obstacle_m: Option<f32>,
    /// Free distance per heading up to a **seen** obstacle only (no floor-evidence limit; see
    /// [`FreeSpaceEstimator::seen_obstacles`]).
    pub clear_space: FreeSpace,
    /// Nearest seen obstacle in the path.
    pub nearest_seen_m: Option<f32>,
    /// The best estimate of f(theta) where enough was matched
    /// ([`FreeSpaceEstimator::seen_estimate`]; [`StereoOutput::f_theta`] uses it).
    pub seen_estimate: FreeSpace,
    /// Share of pixels matched before hole filling.
    pub matched_fraction: f32,
    /// Whether the matcher took its second look at the denoised pair (too little of the pair
    /// as captured matched: [`super::MatcherConfig::denoise_below`]).
    pub denoised: bool,
}

/// Least share of matched pixels for a frame's stereo result to be trusted.
pub const MIN_USABLE_MATCHED: f32 = 0.25;

/// Whether a frame with this share of matched pixels is worth using ([`MIN_USABLE_MATCHED`]):
/// the one test behind [`StereoOutput::usable`], [`known_free`] and the CLI's `usable`.
pub fn usable(matched_fraction: f32) -> bool {
    matched_fraction >= MIN_USABLE_MATCHED
}

impl StereoOutput<'_> {
    /// Whether the result is worth using: enough pixels were really matched (a lens covered,
    /// a blank wall filling the view or a failed camera give few matches). The decision stage
    /// takes `free_space` and `nearest_obstacle_m` only when this holds.
    pub fn usable(&self) -> bool {
        usable(self.matched_fraction)
    }

    /// The best estimate of f(theta) by the simulator's definition: see [`f_theta`].
    pub fn f_theta(&self) -> FreeSpace {
        f_theta(self.matched_fraction, &self.seen_estimate, &self.free_space)
    }

    /// What is known free and the nearest place in the path that is not, as reported: see
    /// [`known_free`].
    pub fn known_free(&self) -> (FreeSpace, Option<f32>) {
        known_free(
            self.matched_fraction,
            &self.free_space,
            self.nearest_obstacle_m,
        )
    }
}

/// The known-free distances and the nearest place in the path that is not known free, as
/// `navcam disparity --free-space` reports them (`free_m`, `nearest_obstacle_m`): `free` and
/// `nearest` where the frame is [`usable`]; otherwise nothing is known
/// free (0 everywhere, nearest 0), since too little matched for the floor evidence to mean
/// anything: a few mismatched pixels on a plain wall at the robot's feet can pass for floor.
/// (The agent uses no stereo distance from such a frame.) On the `stereo_sim` bench's fresh
/// worlds this removed one of the three remaining overestimates of the nearest obstacle.
pub fn known_free(
    matched_fraction: f32,
    free: &FreeSpace,
    nearest: Option<f32>,
) -> (FreeSpace, Option<f32>) {
    if usable(matched_fraction) {
        (*free, nearest)
    } else {
        ([0.0; 7], Some(0.0))
    }
}

/// Least share of matched pixels for [`f_theta`] to trust that an obstacle not seen is not
/// there. Lower than [`MIN_USABLE_MATCHED`] (the agent's gate): between the two, the seen
/// obstacles still place f(theta) better than the floor evidence does. Chosen on the
/// `stereo_sim` bench's fresh worlds (seeds 2000..2012, checked on 2100..2112): median
/// |f - f_true| over every frame 0.25 / 0.42 m at 0.25, 0.18 / 0.26 m at 0.10.
pub const F_THETA_MIN_MATCHED: f32 = 0.10;

/// f(theta) by the simulator's definition, as `navcam disparity --free-space` reports it
/// (`f_theta_m`): the distance to the first **seen** obstacle (`seen`, from
/// [`FreeSpaceEstimator::seen_estimate`]) where enough of the frame was matched
/// ([`F_THETA_MIN_MATCHED`]); otherwise not seeing an obstacle says nothing, and only the
/// floor seen free counts (`free`, which is never longer).
pub fn f_theta(matched_fraction: f32, seen: &FreeSpace, free: &FreeSpace) -> FreeSpace {
    if matched_fraction >= F_THETA_MIN_MATCHED {
        *seen
    } else {
        std::array::from_fn(|i| seen[i].min(free[i]))
    }
}

/// The stereo stage: matcher, floor fit and free space, with all buffers allocated once.
pub struct StereoPipeline {
    rig: Rig,
    matcher: StereoMatcher,
    fitter: FloorFitter,
    free: FreeSpaceEstimator,
    disparity: FloatMap,
    mask: Gray,
    fit: FloorFit,
    free_space: FreeSpace,
    nearest: Option<f32>,
}

impl StereoPipeline {
    /// A pipeline for rectified pairs of `rig`'s size.
    pub fn new(rig: &Rig, config: PipelineConfig) -> Result<Self, StereoError> {
        let (w, h) = (rig.width as usize, rig.height as usize);
        if !(rig.baseline_m > 0.0 && rig.intrinsics.fx > 0.0 && rig.height_m > 0.0) {
            return Err(StereoError::BadParam(format!(
                "rig needs a positive baseline, focal length and height: {rig:?}"
            )));
        }
        Ok(StereoPipeline {
            matcher: StereoMatcher::new(w, h, config.matcher)?,
            fitter: FloorFitter::new(rig, config.floor),
            free: FreeSpaceEstimator::new(rig, config.free),
            disparity: FloatMap::new(w, h),
            mask: Gray::new(w, h),
            fit: FloorFit::nominal(rig),
            free_space: [0.0; 7],
            nearest: None,
            rig: rig.clone(),
        })
    }

    pub fn rig(&self) -> &Rig {
        &self.rig
    }

    /// The last frame's hole-filled disparity.
    pub fn disparity(&self) -> &FloatMap {
        &self.disparity
    }

    /// The last frame's stereo floor mask (255 floor).
    pub fn floor_mask(&self) -> &Gray {
        &self.mask
    }

    /// Distance (m) from which the camera sees the floor ahead; nearer floor is the blind zone.
    pub fn visible_from_m(&self) -> f64 {
        self.free.visible_from_m()
    }

    /// Processes one rectified grey pair.
    pub fn process(&mut self, left: &Gray, right: &Gray) -> Result<StereoOutput<'_>, StereoError> {
        self.matcher.compute(left, right, &mut self.disparity)?;
        self.fit = self.fitter.fit(&self.disparity, self.matcher.kinds());
        self.fitter.mask(&self.fit, &self.disparity, &mut self.mask);
        (self.free_space, self.nearest) =
            self.free
                .compute_masked(&self.disparity, Some(self.matcher.kinds()), &self.fit);
        let n = (self.rig.width * self.rig.height) as f32;
        let (clear_space, nearest_seen_m) = self.free.seen_obstacles();
        Ok(StereoOutput {
            clear_space,
            nearest_seen_m,
            seen_estimate: self.free.seen_estimate(),
            disparity: &self.disparity,
            floor_mask: &self.mask,
            floor: self.fit,
            free_space: self.free_space,
            nearest_obstacle_m: self.nearest,
            matched_fraction: self.matcher.matched_pixels() as f32 / n,
            denoised: self.matcher.denoised(),
        })
    }

    /// Per pixel of the last frame: 0 where the disparity is a real match, otherwise why there
    /// was none ([`super::sgm::Invalid`]; hole filling may still have given it a value).
    pub fn match_kinds(&self) -> &[u8] {
        self.matcher.kinds()
    }

    /// Depth (m along the optical axis) of the last disparity map into `out` (`inf` = none).
    pub fn depth(&self, out: &mut FloatMap) {
        depth_map(&self.disparity, &self.rig, out);
    }
}

/// Depth `Z = f * B / d` of every pixel of `disp` into `out` (`inf` where there is no
/// positive disparity).
pub fn depth_map(disp: &FloatMap, rig: &Rig, out: &mut FloatMap) {
    out.reshape(disp.width(), disp.height());
    for (o, &d) in out.data_mut().iter_mut().zip(disp.data()) {
        *o = rig.depth_from_disparity(d).unwrap_or(f32::INFINITY);
    }
}
