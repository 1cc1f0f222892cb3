//! The perception half of the agent: one stereo pair in, one [`Perception`] out.
//!
//! rectify (calibrated cameras only) -> grey -> stereo (disparity, floor, free space, nearest
//! obstacle) -> floor mask for the classifier (from the segmenter, from stereo, or both) ->
//! direction classifier (optionally fused with the mask's geometry, [`Perceiver::with_fusion`]).
//! Every buffer is allocated in [`Perceiver::new`]; the per-frame path
//! only writes into them (tract's inference is the one measured exception). A failing stage
//! gives a perception without that part (the decision stage then stops or falls back) and
//! the error is kept for the log, so a bad model or a broken frame never leaves the robot
//! moving on stale information.

use crate::calib::Rectifier;
use crate::classify::fusion::Fusion;
use crate::classify::geometry::{GeometryParams, MaskGeometry};
use crate::classify::{Classifier, Probabilities};
use crate::decide::{Perception, StereoView};
use crate::image::{FloatMap, Gray, Rgb, halve, rgb_to_gray};
use crate::memory::{BoundaryFinder, MemoryParams};
use crate::rig::Rig;
use crate::source::StereoFrame;
use crate::stereo::pipeline::{PipelineConfig, StereoPipeline};
use serde::{Deserialize, Serialize};
use std::time::Duration;
use thiserror::Error;

/// Where the classifier's floor mask comes from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum MaskSource {
    /// The monocular floor segmenter on the left image (the thesis's best pipeline).
    Segmenter,
    /// The stereo floor mask (floor plane fitted to disparity).
    Stereo,
    /// Floor where the segmenter says floor and stereo does not see an obstacle there (a
    /// really matched pixel off the floor plane; unmatched pixels keep the segmenter's answer).
    Fused,
}

impl std::str::FromStr for MaskSource {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "segmenter" => Ok(MaskSource::Segmenter),
            "stereo" => Ok(MaskSource::Stereo),
            "fused" => Ok(MaskSource::Fused),
            other => Err(format!(
                "unknown mask source {other:?} (expected segmenter, stereo or fused)"
            )),
        }
    }
}

/// A monocular floor segmenter: left RGB in, floor mask (255 floor / 0 other) out at the
/// image's size. Implemented by the int8 segmentation network; tests use simple stand-ins.
pub trait FloorSegmenter: Send {
    fn segment(&mut self, left: &Rgb, mask: &mut Gray) -> Result<(), String>;
}

/// Why a stage of perception failed for one frame.
#[derive(Debug, Error)]
pub enum PerceiveError {
    #[error("frame is {got_w}x{got_h}, the pipeline was built for {want_w}x{want_h}")]
    FrameSize {
        got_w: usize,
        got_h: usize,
        want_w: usize,
        want_h: usize,
    },
    #[error("rectification: {0}")]
    Rectify(String),
    #[error("stereo: {0}")]
    Stereo(String),
    #[error("segmenter: {0}")]
    Segment(String),
    #[error("classifier: {0}")]
    Classify(String),
}

/// Time spent in each stage of one frame.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct StageTimings {
    pub rectify: Duration,
    pub stereo: Duration,
    pub segment: Duration,
    pub classify: Duration,
    /// Allocations made while the networks ran (segmenter + classifier: tract's share), where
    /// the counting allocator ([`crate::alloc_count`]) is installed.
    pub model_allocs: u64,
}

impl StageTimings {
    pub fn total(&self) -> Duration {
        self.rectify + self.stereo + self.segment + self.classify
    }
}

/// Everything built once for a rig.
pub struct Perceiver {
    rig: Rig,
    rectifier: Option<Rectifier>,
    stereo: StereoPipeline,
    segmenter: Option<Box<dyn FloorSegmenter>>,
    classifier: Option<Classifier>,
    /// The classifier's probabilities fused with the free distances of its mask.
    fusion: Option<(Fusion, MaskGeometry)>,
    mask_source: MaskSource,
    max_disp: usize,
    /// Stereo runs at 1/`stereo_scale` of the frame size (1 or 2).
    stereo_scale: usize,
    // Buffers.
    /// The grey pair at the stereo size (`stereo_scale` 2), and the stereo floor mask and
    /// match kinds brought back to the frame size.
    half: (Gray, Gray),
    stereo_mask_full: Gray,
    kinds_full: Gray,
    gray_raw: (Gray, Gray),
    gray: (Gray, Gray),
    seg_mask: Gray,
    mask: Gray,
    /// Where the floor ends in the mask (for the decider's obstacle memory).
    boundary: BoundaryFinder,
    // Last frame's results.
    probs: Option<Probabilities>,
    /// The classifier's own probabilities (`probs` unless `fusion` replaced them there).
    net_probs: Option<Probabilities>,
    stereo_view: Option<StereoView>,
    matched_fraction: f32,
    timings: StageTimings,
    errors: heapless::Vec<PerceiveError, 4>,
}

/// Stopwatch on the agent's clock-independent monotonic time (stage timings are measurements,
/// not control inputs, so they use `Instant` directly).
fn since(t: std::time::Instant) -> Duration {
    t.elapsed()
}

impl Perceiver {
    /// Builds every stage. `rectifier` is `None` for sources that deliver rectified frames
    /// (the simulator, recordings of rectified frames); `segmenter`/`classifier` may be absent,
    /// in which case the decision rests on what is left.
    pub fn new(
        rig: &Rig,
        stereo: PipelineConfig,
        rectifier: Option<Rectifier>,
        segmenter: Option<Box<dyn FloorSegmenter>>,
        classifier: Option<Classifier>,
        mask_source: MaskSource,
    ) -> Result<Perceiver, PerceiveError> {
        Self::with_stereo_scale(
            rig,
            stereo,
            1,
            rectifier,
            segmenter,
            classifier,
            mask_source,
        )
    }

    /// As [`Perceiver::new`], with stereo at 1/`stereo_scale` of the frame size (1 or 2). At 2
    /// it matches a quarter of the pixels over half the disparities, an eighth of the work,
    /// and sees obstacles as near as at full size (the disparity range halves with the focal
    /// length); the segmenter and the classifier keep the full size.
    pub fn with_stereo_scale(
        rig: &Rig,
        mut stereo: PipelineConfig,
        stereo_scale: usize,
        rectifier: Option<Rectifier>,
        segmenter: Option<Box<dyn FloorSegmenter>>,
        classifier: Option<Classifier>,
        mask_source: MaskSource,
    ) -> Result<Perceiver, PerceiveError> {
        let (w, h) = (rig.width as usize, rig.height as usize);
        if let Some(r) = &rectifier {
            if r.size() != (w, h) {
                return Err(PerceiveError::Rectify(format!(
                    "rectifier built for {}x{}, frames are {w}x{h}",
                    r.size().0,
                    r.size().1
                )));
            }
        }
        let (sw, sh, srig) = match stereo_scale {
            1 => (w, h, rig.clone()),
            2 => {
                stereo.matcher.num_disp = stereo.matcher.num_disp.div_ceil(2).max(16);
                // The floor-end scan's rows are image rows: the same stretch of floor at half
                // the height.
                stereo.free.floor_end_rows = stereo.free.floor_end_rows.div_ceil(2);
                (w / 2, h / 2, rig.scaled_to((w / 2) as u32, (h / 2) as u32))
            }
            s => {
                return Err(PerceiveError::Stereo(format!(
                    "stereo scale {s} must be 1 or 2"
                )));
            }
        };
        if mask_source == MaskSource::Segmenter && segmenter.is_none() {
            return Err(PerceiveError::Segment(
                "the classifier's mask is the segmenter's, but no segmenter is loaded".into(),
            ));
        }
        let max_disp = stereo.matcher.num_disp;
        let stereo =
            StereoPipeline::new(&srig, stereo).map_err(|e| PerceiveError::Stereo(e.to_string()))?;
        // Half-size stereo results are brought back to the frame size only where the
        // classifier's mask uses them.
        let full = stereo_scale == 2 && mask_source != MaskSource::Segmenter;
        let (fw, fh) = if full { (w, h) } else { (0, 0) };
        Ok(Perceiver {
            rig: rig.clone(),
            rectifier,
            stereo,
            segmenter,
            classifier,
            fusion: None,
            mask_source,
            max_disp,
            stereo_scale,
            half: if stereo_scale == 2 {
                (Gray::new(sw, sh), Gray::new(sw, sh))
            } else {
                (Gray::new(0, 0), Gray::new(0, 0))
            },
            stereo_mask_full: Gray::new(fw, fh),
            kinds_full: Gray::new(fw, fh),
            gray_raw: (Gray::new(w, h), Gray::new(w, h)),
            gray: (Gray::new(w, h), Gray::new(w, h)),
            seg_mask: Gray::new(w, h),
            mask: Gray::new(w, h),
            boundary: BoundaryFinder::new(rig, MemoryParams::default()),
            probs: None,
            net_probs: None,
            stereo_view: None,
            matched_fraction: 0.0,
            timings: StageTimings::default(),
            errors: heapless::Vec::new(),
        })
    }

    /// Fuses the classifier's probabilities with the free distances its mask shows (the
    /// geometry of [`MaskGeometry`] on this rig) through `fusion`, as `navcam eval --pipeline
    /// seg-fused` does: the decision stage then reads the fused probabilities. The geometry is
    /// planned here, for the rig's frame size.
    pub fn with_fusion(mut self, fusion: Fusion) -> Perceiver {
        let geometry = MaskGeometry::new(&self.rig, GeometryParams::default());
        self.fusion = Some((fusion, geometry));
        self
    }

    pub fn rig(&self) -> &Rig {
        &self.rig
    }

    /// Whether the classifier's probabilities are fused with the mask's geometry.
    pub fn has_fusion(&self) -> bool {
        self.fusion.is_some()
    }

    /// 1 (stereo at the frame size) or 2 (at half of it).
    pub fn stereo_scale(&self) -> usize {
        self.stereo_scale
    }
    pub fn mask_source(&self) -> MaskSource {
        self.mask_source
    }
    /// Disparities the matcher searches (for colouring disparity maps).
    pub fn max_disp(&self) -> usize {
        self.max_disp
    }
    pub fn has_classifier(&self) -> bool {
        self.classifier.is_some()
    }
    pub fn has_segmenter(&self) -> bool {
        self.segmenter.is_some()
    }

    /// Perceives one pair. Stage failures are recorded in [`Perceiver::errors`] and leave the
    /// corresponding part of the perception empty; only a frame of the wrong size is an error.
    pub fn perceive(&mut self, frame: &StereoFrame) -> Result<Perception, PerceiveError> {
        let (w, h) = (self.rig.width as usize, self.rig.height as usize);
        for img in [&frame.left, &frame.right] {
            if img.size() != (w, h) {
                return Err(PerceiveError::FrameSize {
                    got_w: img.width(),
                    got_h: img.height(),
                    want_w: w,
                    want_h: h,
                });
            }
        }
        self.errors.clear();
        self.timings = StageTimings::default();
        self.probs = None;
        self.net_probs = None;
        self.stereo_view = None;

        // Rectify.
        let t = std::time::Instant::now();
        if let Some(r) = &self.rectifier {
            rgb_to_gray(&frame.left, &mut self.gray_raw.0);
            rgb_to_gray(&frame.right, &mut self.gray_raw.1);
            if let Err(e) = r.rectify(
                &self.gray_raw.0,
                &self.gray_raw.1,
                &mut self.gray.0,
                &mut self.gray.1,
            ) {
                self.note(PerceiveError::Rectify(e.to_string()));
            }
        } else {
            rgb_to_gray(&frame.left, &mut self.gray.0);
            rgb_to_gray(&frame.right, &mut self.gray.1);
        }
        self.timings.rectify = since(t);

        // Stereo.
        let t = std::time::Instant::now();
        let mut stereo_ok = false;
        let (sl, sr) = if self.stereo_scale == 2 {
            halve(&self.gray.0, &mut self.half.0);
            halve(&self.gray.1, &mut self.half.1);
            (&self.half.0, &self.half.1)
        } else {
            (&self.gray.0, &self.gray.1)
        };
        match self.stereo.process(sl, sr) {
            Ok(out) => {
                self.matched_fraction = out.matched_fraction;
                if out.usable() {
                    self.stereo_view = Some(StereoView {
                        free: out.clear_space,
                        nearest_m: out.nearest_seen_m,
                        seen_free: out.free_space,
                    });
                    stereo_ok = true;
                }
            }
            Err(e) => self.note(PerceiveError::Stereo(e.to_string())),
        }
        if !self.stereo_mask_full.data().is_empty() {
            double(self.stereo.floor_mask().data(), &mut self.stereo_mask_full);
            double(self.stereo.match_kinds(), &mut self.kinds_full);
        }
        self.timings.stereo = since(t);

        // Floor mask for the classifier.
        let t = std::time::Instant::now();
        let allocs0 = crate::alloc_count::allocations();
        let mut seg_ok = false;
        if matches!(self.mask_source, MaskSource::Segmenter | MaskSource::Fused) {
            // Without a segmenter (checked at construction: only the fused mask may lack one)
            // the stereo mask stands alone.
            if let Some(seg) = self.segmenter.as_mut() {
                // The segmenter sees the left image as captured (colour, unrectified): the
                // rectification of a well-built mount moves pixels by a few at most, which the
                // 101x101 classifier input does not resolve.
                match seg.segment(&frame.left, &mut self.seg_mask) {
                    Ok(()) => seg_ok = true,
                    Err(e) => self.note(PerceiveError::Segment(e)),
                }
            }
        }
        self.timings.segment = since(t);
        let mut model_allocs = crate::alloc_count::allocations() - allocs0;
        let (stereo_mask, kinds) = if self.stereo_scale == 2 {
            (&self.stereo_mask_full, self.kinds_full.data())
        } else {
            (self.stereo.floor_mask(), self.stereo.match_kinds())
        };
        let have_mask = match self.mask_source {
            MaskSource::Segmenter => {
                if seg_ok {
                    self.mask.copy_from(&self.seg_mask);
                }
                seg_ok
            }
            MaskSource::Stereo => {
                if stereo_ok {
                    self.mask.copy_from(stereo_mask);
                }
                stereo_ok
            }
            MaskSource::Fused => match (seg_ok, stereo_ok) {
                (true, true) => {
                    // Floor where the segmenter sees floor, except where stereo really
                    // matched a point that is not on the floor (something standing on it).
                    // Unmatched pixels (plain floor) keep the segmenter's answer.
                    for (((m, &s), &st), &k) in self
                        .mask
                        .data_mut()
                        .iter_mut()
                        .zip(self.seg_mask.data())
                        .zip(stereo_mask.data())
                        .zip(kinds)
                    {
                        let obstacle = k == 0 && st <= 127;
                        *m = if s > 127 && !obstacle { 255 } else { 0 };
                    }
                    true
                }
                (true, false) => {
                    self.mask.copy_from(&self.seg_mask);
                    true
                }
                (false, true) => {
                    self.mask.copy_from(stereo_mask);
                    true
                }
                (false, false) => false,
            },
        };

        // Classify.
        let t = std::time::Instant::now();
        let allocs0 = crate::alloc_count::allocations();
        if have_mask {
            if let Some(c) = self.classifier.as_mut() {
                match c.classify(&self.mask) {
                    Ok(p) if p.iter().all(|v| v.is_finite()) => {
                        self.net_probs = Some(p);
                        self.probs = Some(match self.fusion.as_mut() {
                            Some((fusion, geometry)) => {
                                let (label, free) = geometry.classify(&self.mask);
                                fusion.fuse(&p, &free, label)
                            }
                            None => p,
                        });
                    }
                    Ok(_) => self.note(PerceiveError::Classify("non-finite output".into())),
                    Err(e) => self.note(PerceiveError::Classify(e.to_string())),
                }
            }
        } else {
            self.mask.fill(0);
        }
        self.timings.classify = since(t);
        model_allocs += crate::alloc_count::allocations() - allocs0;
        self.timings.model_allocs = model_allocs;

        Ok(Perception {
            probs: self.probs,
            stereo: self.stereo_view,
            boundary: if have_mask {
                self.boundary.find(&self.mask)
            } else {
                None
            },
        })
    }

    fn note(&mut self, e: PerceiveError) {
        let _ = self.errors.push(e);
    }

    /// Stage failures of the last frame.
    pub fn errors(&self) -> &[PerceiveError] {
        &self.errors
    }
    /// Stage timings of the last frame.
    pub fn timings(&self) -> StageTimings {
        self.timings
    }
    /// The classifier's input mask of the last frame (255 floor).
    pub fn mask(&self) -> &Gray {
        &self.mask
    }
    /// The hole-filled disparity of the last frame, at the stereo size (see
    /// [`Perceiver::stereo_scale`]; disparities in pixels of that size).
    pub fn disparity(&self) -> &FloatMap {
        self.stereo.disparity()
    }
    /// The rectified left grey image of the last frame.
    pub fn left_gray(&self) -> &Gray {
        &self.gray.0
    }
    /// The probabilities the decision stage read in the last frame: the classifier's, or
    /// with [`Perceiver::with_fusion`] the fused ones.
    pub fn probs(&self) -> Option<Probabilities> {
        self.probs
    }
    /// The classifier's own probabilities of the last frame (before any fusion).
    pub fn network_probs(&self) -> Option<Probabilities> {
        self.net_probs
    }
    /// Stereo summary of the last frame (when usable).
    pub fn stereo_view(&self) -> Option<StereoView> {
        self.stereo_view
    }
    /// Share of pixels stereo matched in the last frame.
    pub fn matched_fraction(&self) -> f32 {
        self.matched_fraction
    }
}

/// Nearest-neighbour 2x enlargement of a half-size map (row-major, `dst.width() / 2` wide).
fn double(src: &[u8], dst: &mut Gray) {
    let (w, h) = dst.size();
    let hw = w / 2;
    let hh = (src.len() / hw.max(1)).max(1);
    for y in 0..h {
        let sy = (y / 2).min(hh - 1);
        let row = &src[sy * hw..sy * hw + hw];
        for (x, d) in dst.row_mut(y).iter_mut().enumerate() {
            *d = row[(x / 2).min(hw - 1)];
        }
    }
}
