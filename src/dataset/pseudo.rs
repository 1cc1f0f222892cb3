//! Stereo pseudo-labels for the floor segmenter: the confident part of the stereo floor mask
//! of recorded sessions, so that field recordings train the segmenter with no hand labelling.
//!
//! [`PseudoLabeler`] (built once per rig; the per-frame [`PseudoLabeler::label`] does not
//! allocate) rectifies a pair when the session holds raw camera frames, runs the stereo stage
//! ([`StereoPipeline`]: SGM with its left-right check, the RANSAC floor plane) and writes a
//! three-level label at the size and in the geometry of the **original** left image (the one
//! the segmenter sees):
//!
//! - [`FLOOR`] (255): confidently floor,
//! - [`OTHER`] (0): confidently not floor,
//! - [`UNKNOWN`] (128): no confident answer; training ignores these pixels.
//!
//! A pixel is labelled only when every signal agrees ([`PseudoParams`] holds the thresholds):
//!
//! 1. **A confident floor plane.** The plane is found photometrically: the right image is
//!    warped onto the left through candidate floor planes (the rig's height, pitch searched
//!    within `max_pitch_change_deg` of the rig's) and the pair's vertical misalignment (up to
//!    `max_misalign_px`), and the plane under which the most windows match (zero-mean
//!    normalised cross-correlation, ZNCC, of horizontal gradients) wins. Height and pitch are
//!    nearly interchangeable over the few rows of visible floor, so only the pitch is searched.
//!    A frame is skipped ([`Skip`]) when too little of it matches through the best plane or the
//!    best pitch is at the edge of the search. The stereo stage's own RANSAC fit is recorded
//!    beside it ([`SgmPlane`]).
//! 2. **Floor votes** need *both* signals: a real SGM match (uniqueness and left-right checks
//!    passed, not hole-filled, textured) whose disparity is within `floor_band_px` of the
//!    plane's and implies a height within `floor_max_height_m`, at a range where the height is
//!    known to `max_height_sigma_m`; *and* the window matching through the plane (ZNCC at least
//!    `zncc_floor_min`, best within `sweep_band_px` of the plane's disparity and clearly better
//!    than 1 px off it). Points *below* the plane (reflections in glossy floors, mismatches)
//!    get no vote.
//! 3. **Not-floor votes**: a real SGM match clearly above the plane (obstacle height, disparity
//!    step and several noise sigmas) or above the horizon, that the window confirms (ZNCC at
//!    the SGM disparity high and well above the ZNCC through the plane).
//! 4. **Footprints**: every match clearly above the plane marks its floor cell on a
//!    robot-frame grid; floor near a marked cell is not labelled floor (the floor under tables
//!    and chairs and at the foot of obstacles is not drivable in the ground truth).
//! 5. **Window consensus** (`vote_radius`): a class wins a pixel when its window holds enough
//!    votes, nearly all of them for that class; with `fill_gaps` unvoted pixels inside such a
//!    window take its class. Texture-less areas have no votes and stay unknown.
//! 6. **Eroded borders**: a label is dropped when the other class won a pixel within
//!    `border_px`.
//!
//! **What it gives on the simulator** (`models/README.md`, "Stereo pseudo-labels"): confident
//! not-floor labels ~99 % precise, but almost no floor labels: the simulator's floors carry
//! little texture under its camera noise, so neither SGM (floor disparity off by > 0.5 px on
//! most floor pixels) nor the plane check confirms them. On a well-textured rendered floor
//! (`tests/it/pseudo_label.rs`) both classes come out >= 99 % precise.
//!
//! [`label_session`] runs it over a whole session directory and writes, per pair that passes,
//! `OUT/SEQ.pseudo.png` with a copy of the left image beside it (`OUT/SEQ.left.jpg|png`, bytes
//! as recorded), and `OUT/manifest.jsonl` with one [`ManifestRecord`] per pair (coverage,
//! plane fit, and, for simulated sessions, precision against the ground-truth floor mask).

use crate::calib::{CalibError, Rectifier};
use crate::image::{FloatMap, Gray, Rgb, halve, rgb_to_gray};
use crate::rig::Rig;
use crate::session::{SessionError, SessionReader, decode_rgb_into};
use crate::stereo::StereoError;
use crate::stereo::floor::FloorFit;
use crate::stereo::pipeline::{PipelineConfig, StereoPipeline};
use serde::Serialize;
use std::io::Write;
use std::path::{Path, PathBuf};
use thiserror::Error;

/// Label value: confidently floor.
pub const FLOOR: u8 = 255;
/// Label value: confidently not floor.
pub const OTHER: u8 = 0;
/// Label value: unknown (ignored in training).
pub const UNKNOWN: u8 = 128;

/// Thresholds of the pseudo-labeller.
#[derive(Clone, Debug, PartialEq)]
pub struct PseudoParams {
    /// The stereo stage (matcher, floor fit, free space).
    pub stereo: PipelineConfig,
    /// 1: stereo at the frame size; 2: at half of it (as the agent runs it: less noise and
    /// half the vertical misalignment of a real pair).
    pub scale: usize,
    /// Floor vote: `|d - d_floor| <=` this (stereo px) ...
    pub floor_band_px: f64,
    /// ... and the implied height `|h| <=` this (m).
    pub floor_max_height_m: f64,
    /// Obstacle vote: height above the plane at least this (m) ...
    pub obstacle_min_height_m: f64,
    /// ... and `d - d_floor` at least this (stereo px) ...
    pub obstacle_min_px: f64,
    /// ... and the height at least this many one-sigma height uncertainties.
    pub obstacle_sigmas: f64,
    /// Disparity noise (px, one sigma) for those uncertainties.
    pub sigma_d: f64,
    /// Floor vote: the one-sigma height uncertainty at that disparity at most this (m): far
    /// floor is not told from what stands on it.
    pub max_height_sigma_m: f64,
    /// Least mean of `|dI/dx| + |dI/dy|` / 2 (grey levels) in the texture window for a vote.
    pub min_texture: f64,
    /// Radius of the texture window (stereo px).
    pub texture_radius: usize,
    /// The plane's photometric check: ZNCC window radius (stereo px), offsets from the
    /// plane's disparity tried (`sweep_step_px` apart, `sweep_steps` each side) ...
    pub sweep_radius: usize,
    /// Least standard deviation of the horizontal gradient in a window for it to be scored.
    pub min_gradient_std: f64,
    /// The plane's pitch is searched in `plane_steps` steps each side of the rig's (then
    /// refined in quarter steps).
    pub plane_steps: usize,
    pub sweep_step_px: f64,
    pub sweep_steps: usize,
    /// ... vertical misalignment searched up to +-`max_misalign_px` in `misalign_step_px`.
    pub max_misalign_px: f64,
    pub misalign_step_px: f64,
    /// Floor vote: ZNCC at the plane at least this, the best offset within `floor_band_px`,
    /// and the score at the plane at least `zncc_margin` above the one `margin_offset_px`
    /// away (the window is textured enough to tell).
    pub zncc_floor_min: f64,
    pub zncc_margin: f64,
    pub margin_offset_px: f64,
    /// Obstacle vote: besides the stereo match above the plane, the window matches at the
    /// stereo disparity (ZNCC at least `zncc_other_min`) and that much better than through the
    /// plane (`zncc_other_margin`).
    pub zncc_other_min: f64,
    pub zncc_other_margin: f64,
    /// Floor vote: the best offset of the plane sweep within this (px).
    pub sweep_band_px: f64,
    /// Floor votes need the SGM disparity on the plane too (otherwise the plane check alone
    /// decides, which labels more of a noisy floor, less precisely).
    pub floor_needs_stereo: bool,
    /// Radius of the voting window (stereo px).
    pub vote_radius: usize,
    /// A class can win a pixel when its window holds at least `min_votes` votes (and that
    /// share `min_support` of its pixels) ...
    pub min_votes: usize,
    pub min_support: f64,
    /// ... at least this share of the votes are for it ...
    pub min_share: f64,
    /// ... and at most this share for the other class.
    pub max_opposite: f64,
    /// Floor also needs the window's mean (clipped) residual within this (px).
    pub mean_band_px: f64,
    /// Obstacle votes up to this height (m) mark their floor cell (a robot-frame grid of
    /// `footprint_cell_m` cells); floor within `footprint_radius_cells` of a marked cell is not
    /// floor (the floor under tables and chairs, and at the foot of obstacles, is not drivable).
    pub footprint_max_height_m: f64,
    pub footprint_cell_m: f64,
    pub footprint_radius_cells: usize,
    /// Extent of that grid: forward (m), and as much to each side.
    pub footprint_range_m: f64,
    /// Whether a pixel without a vote of its own (unmatched, untextured) may take its
    /// window's class; off: only pixels that voted are labelled.
    pub fill_gaps: bool,
    /// The border between classes: a label is dropped when the other class won a pixel
    /// within this radius (stereo px).
    pub border_px: usize,
    /// Frame check: least share of pixels scored by the plane check ...
    pub min_scored: f64,
    /// ... and least share of those that match through the plane.
    pub min_plane_support: f64,
    /// The pitch search: at most this far from the rig's (degrees); a best pitch at the edge
    /// skips the frame.
    pub max_pitch_change_deg: f64,
}

/// The stereo stage with the dense 9x7 census window: labelling runs offline, so it takes the
/// denser (slower, Middlebury bad-2.0 8.55 % against 9.66 %) window over the agent's
/// checkerboard-sampled default. With the sampled one, the committed `sim-walk-furnished`
/// session's labels fell from 94.3 % to 92.7 % precision (both with no floor pixel: see
/// models/README.md, "Stereo pseudo-labels"). It also keeps one P2 everywhere (the matcher's
/// lower P2 across intensity edges, stop 22, thinned the labels of the held-out worlds
/// 4000-4009: floor pixels 307 -> 184 at precision 1.000 -> 0.886, not-floor 92,132 -> 75,630;
/// the thresholds here were tuned with one P2), and never matches a blurred pair again
/// (stop 23's second look for frames under 25 % matched: labels come from the pair as seen).
fn dense_census_stereo() -> PipelineConfig {
    let mut c = PipelineConfig::default();
    c.matcher.sgm.census = crate::stereo::census::CensusWindow::W9X7;
    c.matcher.sgm.p2_edge = c.matcher.sgm.p2;
    c.matcher.denoise_below = 0.0;
    c
}

impl Default for PseudoParams {
    fn default() -> Self {
        PseudoParams {
            stereo: dense_census_stereo(),
            scale: 1,
            floor_band_px: 0.5,
            floor_max_height_m: 0.04,
            obstacle_min_height_m: 0.08,
            obstacle_min_px: 1.0,
            obstacle_sigmas: 3.0,
            sigma_d: 0.3,
            max_height_sigma_m: 0.04,
            min_texture: 1.0,
            texture_radius: 1,
            sweep_radius: 4,
            min_gradient_std: 1.0,
            plane_steps: 4,
            sweep_step_px: 0.25,
            sweep_steps: 6,
            max_misalign_px: 1.0,
            misalign_step_px: 0.25,
            zncc_floor_min: 0.7,
            zncc_margin: 0.1,
            margin_offset_px: 1.0,
            zncc_other_min: 0.8,
            zncc_other_margin: 0.2,
            sweep_band_px: 0.25,
            floor_needs_stereo: true,
            vote_radius: 3,
            min_votes: 5,
            min_support: 0.0,
            min_share: 0.9,
            max_opposite: 0.05,
            mean_band_px: 0.25,
            footprint_max_height_m: 1.2,
            footprint_cell_m: 0.05,
            footprint_radius_cells: 3,
            footprint_range_m: 6.0,
            fill_gaps: true,
            border_px: 2,
            min_scored: 0.1,
            min_plane_support: 0.02,
            max_pitch_change_deg: 4.0,
        }
    }
}

impl PseudoParams {
    /// Sets one threshold by its field name (`min_texture=2.5`, `fill_gaps=false`), for tuning
    /// from the command line.
    pub fn set(&mut self, key: &str, value: &str) -> Result<(), PseudoError> {
        let bad = || PseudoError::BadParam(format!("{key} = {value:?} is not a valid value"));
        let f = |v: &str| v.parse::<f64>().ok().filter(|x| x.is_finite() && *x >= 0.0);
        let n = |v: &str| v.parse::<usize>().ok();
        match key {
            "scale" => self.scale = n(value).filter(|s| *s == 1 || *s == 2).ok_or_else(bad)?,
            "floor_band_px" => self.floor_band_px = f(value).ok_or_else(bad)?,
            "floor_max_height_m" => self.floor_max_height_m = f(value).ok_or_else(bad)?,
            "obstacle_min_height_m" => self.obstacle_min_height_m = f(value).ok_or_else(bad)?,
            "obstacle_min_px" => self.obstacle_min_px = f(value).ok_or_else(bad)?,
            "obstacle_sigmas" => self.obstacle_sigmas = f(value).ok_or_else(bad)?,
            "sigma_d" => self.sigma_d = f(value).ok_or_else(bad)?,
            "max_height_sigma_m" => self.max_height_sigma_m = f(value).ok_or_else(bad)?,
            "min_texture" => self.min_texture = f(value).ok_or_else(bad)?,
            "texture_radius" => self.texture_radius = n(value).ok_or_else(bad)?,
            "sweep_radius" => self.sweep_radius = n(value).ok_or_else(bad)?,
            "min_gradient_std" => self.min_gradient_std = f(value).ok_or_else(bad)?,
            "plane_steps" => self.plane_steps = n(value).ok_or_else(bad)?,
            "sweep_step_px" => {
                self.sweep_step_px = f(value).filter(|x| *x > 0.0).ok_or_else(bad)?
            }
            "sweep_steps" => self.sweep_steps = n(value).filter(|x| *x >= 1).ok_or_else(bad)?,
            "max_misalign_px" => self.max_misalign_px = f(value).ok_or_else(bad)?,
            "misalign_step_px" => {
                self.misalign_step_px = f(value).filter(|x| *x > 0.0).ok_or_else(bad)?
            }
            "zncc_floor_min" => self.zncc_floor_min = f(value).ok_or_else(bad)?,
            "zncc_margin" => self.zncc_margin = f(value).ok_or_else(bad)?,
            "margin_offset_px" => self.margin_offset_px = f(value).ok_or_else(bad)?,
            "zncc_other_min" => self.zncc_other_min = f(value).ok_or_else(bad)?,
            "zncc_other_margin" => self.zncc_other_margin = f(value).ok_or_else(bad)?,
            "vote_radius" => self.vote_radius = n(value).ok_or_else(bad)?,
            "sweep_band_px" => self.sweep_band_px = f(value).ok_or_else(bad)?,
            "min_votes" => self.min_votes = n(value).ok_or_else(bad)?,
            "min_support" => self.min_support = f(value).ok_or_else(bad)?,
            "min_share" => self.min_share = f(value).ok_or_else(bad)?,
            "max_opposite" => self.max_opposite = f(value).ok_or_else(bad)?,
            "mean_band_px" => self.mean_band_px = f(value).ok_or_else(bad)?,
            "footprint_max_height_m" => self.footprint_max_height_m = f(value).ok_or_else(bad)?,
            "footprint_cell_m" => {
                self.footprint_cell_m = f(value).filter(|c| *c > 0.0).ok_or_else(bad)?
            }
            "footprint_radius_cells" => self.footprint_radius_cells = n(value).ok_or_else(bad)?,
            "footprint_range_m" => self.footprint_range_m = f(value).ok_or_else(bad)?,
            "fill_gaps" => self.fill_gaps = value.parse().map_err(|_| bad())?,
            "floor_needs_stereo" => self.floor_needs_stereo = value.parse().map_err(|_| bad())?,
            "border_px" => self.border_px = n(value).ok_or_else(bad)?,
            "min_scored" => self.min_scored = f(value).ok_or_else(bad)?,
            "min_plane_support" => self.min_plane_support = f(value).ok_or_else(bad)?,
            "max_pitch_change_deg" => self.max_pitch_change_deg = f(value).ok_or_else(bad)?,
            _ => {
                return Err(PseudoError::BadParam(format!(
                    "unknown pseudo-label parameter {key:?}"
                )));
            }
        }
        Ok(())
    }
}

/// Why a frame got no pseudo-label.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Skip {
    /// Too little of the image matches through the best plane.
    WeakPlane,
    /// The best plane is at the edge of the search (height or pitch too far from the rig's).
    ImplausiblePlane,
}

/// The floor plane of one frame, as the manifest records it.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct PlaneQuality {
    /// `d_floor(u, v) = a*u + b*v + c` in rectified stereo pixels (the photometric fit).
    pub a: f64,
    pub b: f64,
    pub c: f64,
    pub height_m: f64,
    pub pitch_deg: f64,
    /// Share of the scored windows that match through the plane (ZNCC >= `zncc_floor_min`).
    pub support: f64,
    /// Share of the pixels with a textured window inside both images.
    pub scored_fraction: f64,
    /// Vertical shift of the right image's rows that matched best (px).
    pub misalign_px: f64,
    /// RMS of the floor votes' disparity offset from the plane (px).
    pub floor_rms_px: f64,
    /// The stereo stage's own RANSAC fit, for comparison.
    pub sgm: SgmPlane,
}

/// The RANSAC plane of the stereo stage ([`FloorFit`]).
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct SgmPlane {
    pub height_m: f64,
    pub pitch_deg: f64,
    pub roll_deg: f64,
    pub inliers: usize,
    pub samples: usize,
    pub inlier_share: f64,
    /// True when no plausible plane had support (the rig's nominal plane was used).
    pub fallback: bool,
}

/// What one frame gave.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct FrameLabel {
    pub plane: PlaneQuality,
    /// Share of pixels matched by stereo (before hole filling).
    pub matched_fraction: f64,
    /// Shares of the label's pixels that are floor, other and labelled at all (coverage).
    pub floor_fraction: f64,
    pub other_fraction: f64,
    pub coverage: f64,
    /// `Some` when the frame failed the plane checks (its label is all unknown).
    pub skipped: Option<Skip>,
}

/// Errors of pseudo-labelling; each names the file or value that was wrong.
#[derive(Debug, Error)]
pub enum PseudoError {
    #[error("stereo: {0}")]
    Stereo(#[from] StereoError),
    #[error("rectification: {0}")]
    Rectify(#[from] CalibError),
    #[error("{what} image is {got_w}x{got_h}, the labeller was built for {want_w}x{want_h}")]
    Size {
        what: &'static str,
        got_w: usize,
        got_h: usize,
        want_w: usize,
        want_h: usize,
    },
    #[error("bad pseudo-label parameter: {0}")]
    BadParam(String),
    #[error("session {path}: {source}")]
    Session {
        path: PathBuf,
        #[source]
        source: SessionError,
    },
    #[error("{path}: {reason}")]
    Image { path: PathBuf, reason: String },
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error(
        "session {0} holds raw camera frames (v4l or a calibration in its rig): pass the \
         stereo calibration to rectify them"
    )]
    NeedsCalibration(PathBuf),
}

/// Pseudo-labels stereo pairs of one rig; every buffer is allocated at construction.
pub struct PseudoLabeler {
    params: PseudoParams,
    /// The frames' (rectified) rig, and the one stereo runs at (half of it at scale 2).
    rig: Rig,
    srig: Rig,
    rectifier: Option<Rectifier>,
    stereo: StereoPipeline,
    /// Original-size grey images (input of the rectifier).
    raw: (Gray, Gray),
    /// Rectified grey images at the frame size ...
    gray: (Gray, Gray),
    /// ... and at the stereo size (scale 2 only).
    half: (Gray, Gray),
    /// Summed-area tables, `(sw + 1) * (sh + 1)`: texture, then the votes for each class,
    /// then the classes won.
    tex_sum: Vec<u32>,
    vote_floor: Vec<u32>,
    vote_other: Vec<u32>,
    valid_sum: Vec<u32>,
    resid_sum: Vec<f64>,
    /// Per stereo pixel: clipped residual `d - d_floor` (0 where not valid), validity.
    resid: Vec<f64>,
    valid: Gray,
    /// Obstacle footprints on the floor, `grid_size.0` (forward) x `grid_size.1` (lateral).
    grid: Vec<u8>,
    grid_size: (usize, usize),
    sweep: PlaneSweep,
    won_floor: Vec<u32>,
    won_other: Vec<u32>,
    /// Per stereo pixel: its vote, then the class its window gives it.
    vote: Gray,
    won: Gray,
    /// For each original left pixel, the index of its stereo pixel (`u32::MAX`: outside).
    back_map: Vec<u32>,
}

impl PseudoLabeler {
    /// A labeller for pairs of `rig` (the rectified rig when `rectifier` is given; its size is
    /// the frames' size).
    pub fn new(
        rig: &Rig,
        rectifier: Option<Rectifier>,
        params: PseudoParams,
    ) -> Result<Self, PseudoError> {
        let (w, h) = (rig.width as usize, rig.height as usize);
        if let Some(r) = &rectifier
            && r.size() != (w, h)
        {
            return Err(PseudoError::BadParam(format!(
                "rectifier is for {}x{}, the rig is {w}x{h}",
                r.size().0,
                r.size().1
            )));
        }
        if !(params.scale == 1 || params.scale == 2) {
            return Err(PseudoError::BadParam(format!(
                "scale {} (1 or 2)",
                params.scale
            )));
        }
        if !(0.0..=1.0).contains(&params.min_support) || !(0.0..=1.0).contains(&params.max_opposite)
        {
            return Err(PseudoError::BadParam(format!(
                "min_support {} and max_opposite {} must be in [0, 1]",
                params.min_support, params.max_opposite
            )));
        }
        let sc = params.scale;
        let (sw, sh) = (w / sc, h / sc);
        if sw < 16 || sh < 16 {
            return Err(PseudoError::BadParam(format!(
                "frames of {w}x{h} are too small"
            )));
        }
        let srig = if sc == 1 {
            rig.clone()
        } else {
            rig.scaled_to(sw as u32, sh as u32)
        };
        let mut stereo_cfg = params.stereo.clone();
        if sc == 2 {
            // The same nearest distance with half the disparities.
            stereo_cfg.matcher.num_disp = (stereo_cfg.matcher.num_disp / 2).max(16);
        }
        let stereo = StereoPipeline::new(&srig, stereo_cfg)?;
        let mut back_map = vec![u32::MAX; w * h];
        for v in 0..h {
            for u in 0..w {
                let (ru, rv) = match &rectifier {
                    Some(r) => r.rectify_point(false, u as f64, v as f64),
                    None => (u as f64, v as f64),
                };
                // Stereo pixel (x, y) covers frame pixels [x*sc, (x+1)*sc).
                let (x, y) = (
                    ((ru + 0.5) / sc as f64).floor(),
                    ((rv + 0.5) / sc as f64).floor(),
                );
                if x >= 0.0 && y >= 0.0 && (x as usize) < sw && (y as usize) < sh {
                    back_map[v * w + u] = (y as usize * sw + x as usize) as u32;
                }
            }
        }
        let n1 = (sw + 1) * (sh + 1);
        if !(params.footprint_cell_m > 0.0
            && params.footprint_range_m / params.footprint_cell_m <= 4096.0)
        {
            return Err(PseudoError::BadParam(format!(
                "footprint grid of {} m cells over {} m",
                params.footprint_cell_m, params.footprint_range_m
            )));
        }
        let gn = (params.footprint_range_m / params.footprint_cell_m).ceil() as usize + 1;
        let grid_size = (gn, 2 * gn);
        let half = if sc == 2 {
            (Gray::new(sw, sh), Gray::new(sw, sh))
        } else {
            (Gray::new(0, 0), Gray::new(0, 0))
        };
        let sweep = PlaneSweep::new(
            sw,
            sh,
            params.sweep_radius,
            params.sweep_step_px as f32,
            params.sweep_steps,
            params.min_gradient_std as f32,
        );
        Ok(PseudoLabeler {
            params,
            rig: rig.clone(),
            srig,
            rectifier,
            stereo,
            raw: (Gray::new(w, h), Gray::new(w, h)),
            gray: (Gray::new(w, h), Gray::new(w, h)),
            half,
            tex_sum: vec![0; n1],
            vote_floor: vec![0; n1],
            vote_other: vec![0; n1],
            valid_sum: vec![0; n1],
            resid_sum: vec![0.0; n1],
            resid: vec![0.0; sw * sh],
            valid: Gray::new(sw, sh),
            grid: vec![0; grid_size.0 * grid_size.1],
            grid_size,
            sweep,
            won_floor: vec![0; n1],
            won_other: vec![0; n1],
            vote: Gray::new(sw, sh),
            won: Gray::new(sw, sh),
            back_map,
        })
    }

    pub fn params(&self) -> &PseudoParams {
        &self.params
    }

    /// The frames' rig.
    pub fn rig(&self) -> &Rig {
        &self.rig
    }

    /// The rig stereo runs at (the frames' one, or half of it at scale 2).
    pub fn stereo_rig(&self) -> &Rig {
        &self.srig
    }

    /// The last frame's disparity (rectified, at the stereo size, hole-filled; see
    /// [`StereoPipeline::disparity`]).
    pub fn disparity(&self) -> &FloatMap {
        self.stereo.disparity()
    }

    /// The last frame's per-pixel votes at the stereo size ([`FLOOR`], [`OTHER`] or
    /// [`UNKNOWN`]), before the window consensus and the border.
    pub fn votes(&self) -> &Gray {
        &self.vote
    }

    /// Pseudo-labels one pair (original camera images) into `out` (reshaped to the left
    /// image's size; no allocation once it has it).
    pub fn label(
        &mut self,
        left: &Rgb,
        right: &Rgb,
        out: &mut Gray,
    ) -> Result<FrameLabel, PseudoError> {
        let (w, h) = (self.rig.width as usize, self.rig.height as usize);
        for (what, img) in [("left", left), ("right", right)] {
            if img.size() != (w, h) {
                return Err(PseudoError::Size {
                    what,
                    got_w: img.width(),
                    got_h: img.height(),
                    want_w: w,
                    want_h: h,
                });
            }
        }
        out.reshape(w, h);
        match &self.rectifier {
            Some(r) => {
                rgb_to_gray(left, &mut self.raw.0);
                rgb_to_gray(right, &mut self.raw.1);
                r.rectify(&self.raw.0, &self.raw.1, &mut self.gray.0, &mut self.gray.1)?;
            }
            None => {
                rgb_to_gray(left, &mut self.gray.0);
                rgb_to_gray(right, &mut self.gray.1);
            }
        }
        let (sl, sr) = if self.params.scale == 2 {
            halve(&self.gray.0, &mut self.half.0);
            halve(&self.gray.1, &mut self.half.1);
            (&self.half.0, &self.half.1)
        } else {
            (&self.gray.0, &self.gray.1)
        };
        let so = self.stereo.process(sl, sr)?;
        let fit = so.floor;
        let matched_fraction = so.matched_fraction as f64;
        let p = &self.params;
        let inlier_share = fit.inliers as f64 / fit.samples.max(1) as f64;
        let sgm = SgmPlane {
            height_m: fit.height_m,
            pitch_deg: fit.pitch_deg,
            roll_deg: fit.roll_deg,
            inliers: fit.inliers,
            samples: fit.samples,
            inlier_share,
            fallback: fit.fallback,
        };

        // The floor plane, photometrically: the mount height and pitch (around the rig's) and
        // the pair's vertical misalignment that make the right image, warped through the
        // plane, match the left one best.
        self.sweep.load(sl, sr);
        let srig = &self.srig;
        let plane_of = |h: f64, pitch: f64| {
            let mut f = FloorFit::nominal(&Rig {
                height_m: h,
                pitch_deg: pitch,
                ..srig.clone()
            });
            f.fallback = false;
            f
        };
        // Height and pitch trade off against each other over the few rows of visible floor
        // (the match score is flat along that valley), so the height stays the rig's and only
        // the pitch is searched, then refined.
        let (h0, p0) = (srig.height_m, srig.pitch_deg);
        let n_steps = p.plane_steps.max(1) as i32;
        let pstep = p.max_pitch_change_deg / n_steps as f64;
        let mut best = (h0, p0, 0f32, f64::NEG_INFINITY);
        for j in -n_steps..=n_steps {
            let pitch = p0 + j as f64 * pstep;
            let t = self.sweep.zncc(&plane_of(h0, pitch), 0.0, 0.0, None);
            if t > best.3 {
                best = (h0, pitch, 0.0, t);
            }
        }
        let steps = (p.max_misalign_px / p.misalign_step_px).round() as i32;
        for k in -steps..=steps {
            let dy = k as f32 * p.misalign_step_px as f32;
            let t = self.sweep.zncc(&plane_of(h0, best.1), 0.0, dy, None);
            if t > best.3 {
                best = (h0, best.1, dy, t);
            }
        }
        let cp = best.1;
        for j in -3..=3 {
            let pitch = cp + j as f64 * pstep / 4.0;
            let t = self.sweep.zncc(&plane_of(h0, pitch), 0.0, best.2, None);
            if t > best.3 {
                best = (h0, pitch, best.2, t);
            }
        }
        let fit = plane_of(best.0, best.1);
        let best_dy = best.2;
        let n_pix = sl.width() * sl.height();
        let zero = self.sweep.zero;
        for k in 0..self.sweep.offsets.len() {
            let off = self.sweep.offsets[k];
            self.sweep.zncc(&fit, off, best_dy, Some(k));
        }
        {
            let disp = self.stereo.disparity();
            let kinds = self.stereo.match_kinds();
            let sw = disp.width();
            let slot = self.sweep.offsets.len();
            self.sweep.zncc_with(
                |u, v| {
                    if kinds[v * sw + u] == 0 {
                        disp.get(u, v)
                    } else {
                        f32::NAN
                    }
                },
                best_dy,
                Some(slot),
            );
        }
        let z0 = &self.sweep.score[zero * n_pix..(zero + 1) * n_pix];
        let scored = z0.iter().filter(|z| z.is_finite()).count();
        let support = z0.iter().filter(|&&z| z as f64 >= p.zncc_floor_min).count() as f64
            / scored.max(1) as f64;
        let mut plane = PlaneQuality {
            a: fit.a,
            b: fit.b,
            c: fit.c,
            height_m: fit.height_m,
            pitch_deg: fit.pitch_deg,
            support,
            scored_fraction: scored as f64 / n_pix as f64,
            misalign_px: best_dy as f64,
            floor_rms_px: 0.0,
            sgm,
        };
        let at_edge = (best.1 - p0).abs() >= p.max_pitch_change_deg * 0.99;
        let skipped = if plane.scored_fraction < p.min_scored || support < p.min_plane_support {
            Some(Skip::WeakPlane)
        } else if at_edge {
            Some(Skip::ImplausiblePlane)
        } else {
            None
        };
        if skipped.is_some() {
            out.fill(UNKNOWN);
            return Ok(FrameLabel {
                plane,
                matched_fraction,
                floor_fraction: 0.0,
                other_fraction: 0.0,
                coverage: 0.0,
                skipped,
            });
        }
        let g = sl;
        let (sw, sh) = g.size();
        let w1 = sw + 1;

        // Texture: summed-area table of (|dI/dx| + |dI/dy|) / 2, central differences.
        for v in 0..sh {
            let mut row = 0u32;
            for u in 0..sw {
                let gx = (g.get((u + 1).min(sw - 1), v) as i32
                    - g.get(u.saturating_sub(1), v) as i32)
                    .unsigned_abs();
                let gy = (g.get(u, (v + 1).min(sh - 1)) as i32
                    - g.get(u, v.saturating_sub(1)) as i32)
                    .unsigned_abs();
                row += (gx + gy) / 2;
                self.tex_sum[(v + 1) * w1 + u + 1] = self.tex_sum[v * w1 + u + 1] + row;
            }
        }

        // 2. Votes, and the footprints of what stands on the floor (on a robot-frame grid).
        let disp = self.stereo.disparity();
        let kinds = self.stereo.match_kinds();
        let tr = p.texture_radius;
        let (mut rss, mut nf) = (0f64, 0usize);
        self.grid.fill(0);
        let cell = p.footprint_cell_m;
        let (gx, gy) = (self.grid_size.0, self.grid_size.1);
        let to_cell = |x: f64, y: f64| -> Option<usize> {
            let (i, j) = ((x / cell).floor(), (y / cell + gy as f64 / 2.0).floor());
            (i >= 0.0 && j >= 0.0 && (i as usize) < gx && (j as usize) < gy)
                .then(|| j as usize * gx + i as usize)
        };
        let n_pix = sw * sh;
        let n_off = self.sweep.offsets.len();
        let zero = self.sweep.zero;
        let sep = (p.margin_offset_px / p.sweep_step_px).round().max(1.0) as usize;
        for v in 0..sh {
            for u in 0..sw {
                let i = v * sw + u;
                let (uf, vf) = (u as f64, v as f64);
                let df = fit.disparity_at(uf, vf);
                // The sweep: best offset and the score at the plane.
                let sc = |k: usize| self.sweep.score[k * n_pix + i];
                let z0 = sc(zero);
                let (mut kb, mut zb) = (zero, z0);
                for k in 0..n_off {
                    let z = sc(k);
                    if z > zb {
                        (kb, zb) = (k, z);
                    }
                }
                let sweep_ok = z0.is_finite() && df > 0.0;
                let best_off = self.sweep.offsets[kb] as f64;
                // Stereo: a real, textured match.
                let d = disp.get(u, v) as f64;
                let (x0, y0, x1, y1) = window(u, v, tr, sw, sh);
                let textured = box_sum(&self.tex_sum, w1, x0, y0, x1, y1) as f64
                    >= p.min_texture * ((x1 - x0) * (y1 - y0)) as f64;
                let matched = kinds[i] == 0 && textured && d.is_finite() && d > 0.0;
                let r = d - df;
                let hgt = if matched && df > 0.0 {
                    fit.height_above(uf, vf, d)
                } else {
                    f64::NAN
                };
                // Floor: the stereo disparity is on the plane and the window matches through
                // the plane, best near offset 0 and clearly better than 1 px off it.
                let stereo_agrees =
                    matched && r.abs() <= p.floor_band_px && hgt.abs() <= p.floor_max_height_m;
                let floor_vote = df > 0.0
                    && (stereo_agrees || !p.floor_needs_stereo)
                    && fit.height_sigma(df, df, p.sigma_d) <= p.max_height_sigma_m
                    && sweep_ok
                    && z0 as f64 >= p.zncc_floor_min
                    && best_off.abs() <= p.sweep_band_px
                    && {
                        let lo = if zero >= sep {
                            sc(zero - sep)
                        } else {
                            f32::NAN
                        };
                        let hi = if zero + sep < n_off {
                            sc(zero + sep)
                        } else {
                            f32::NAN
                        };
                        let side = lo.max(hi);
                        side.is_finite() && (z0 - side) as f64 >= p.zncc_margin
                    };
                // Not floor: a match clearly above the plane (or above the horizon) that the
                // window confirms (it matches at the stereo disparity, better than through the
                // plane). Every match clearly above the plane marks its footprint, confirmed
                // or not: a false mark only costs floor labels.
                let zs = self.sweep.score[n_off * n_pix + i] as f64;
                let confirmed = zs >= p.zncc_other_min
                    && (!z0.is_finite() || zs - z0 as f64 >= p.zncc_other_margin);
                let mut other_vote = false;
                if matched && df <= 0.0 {
                    other_vote = confirmed;
                } else if matched
                    && hgt >= p.obstacle_min_height_m
                    && r >= p.obstacle_min_px
                    && hgt >= p.obstacle_sigmas * fit.height_sigma(df, d, p.sigma_d)
                {
                    other_vote = confirmed;
                    if hgt <= p.footprint_max_height_m {
                        let q = fit.robot_point(&self.srig, uf, vf, d);
                        if let Some(k) = to_cell(q[0], q[1]) {
                            self.grid[k] = 1;
                        }
                    }
                }
                // The floor vote's offset from the plane: the stereo one where it agrees,
                // else the plane check's.
                let off = if stereo_agrees { r } else { best_off };
                let c = if floor_vote {
                    rss += off * off;
                    nf += 1;
                    FLOOR
                } else if other_vote {
                    OTHER
                } else {
                    UNKNOWN
                };
                self.vote.data_mut()[i] = c;
                self.valid.data_mut()[i] = (c != UNKNOWN) as u8;
                self.resid[i] = if floor_vote { off } else { 0.0 };
            }
        }
        plane.floor_rms_px = if nf > 0 {
            (rss / nf as f64).sqrt()
        } else {
            0.0
        };
        integrate(&self.vote, FLOOR, &mut self.vote_floor);
        integrate(&self.vote, OTHER, &mut self.vote_other);
        integrate(&self.valid, 1, &mut self.valid_sum);
        for v in 0..sh {
            let mut row = 0f64;
            for u in 0..sw {
                row += self.resid[v * sw + u];
                self.resid_sum[(v + 1) * w1 + u + 1] = self.resid_sum[v * w1 + u + 1] + row;
            }
        }

        // 3. The window's consensus: enough valid pixels, most of them voting for one class,
        // few for the other, and (floor) a mean residual close to the plane and no obstacle
        // footprint at the pixel's floor point.
        let vr = p.vote_radius;
        let fr = p.footprint_radius_cells as isize;
        for v in 0..sh {
            for u in 0..sw {
                let own = self.vote.get(u, v);
                let (x0, y0, x1, y1) = window(u, v, vr, sw, sh);
                let area = ((x1 - x0) * (y1 - y0)) as f64;
                let n = box_sum(&self.valid_sum, w1, x0, y0, x1, y1) as f64;
                let f = box_sum(&self.vote_floor, w1, x0, y0, x1, y1) as f64;
                let o = box_sum(&self.vote_other, w1, x0, y0, x1, y1) as f64;
                let t = &self.resid_sum;
                let rsum = t[y1 * w1 + x1] + t[y0 * w1 + x0] - t[y0 * w1 + x1] - t[y1 * w1 + x0];
                let enough = n >= p.min_votes as f64 && n >= p.min_support * area;
                let may = |mine: u8| own == mine || (own == UNKNOWN && p.fill_gaps);
                let floor = enough
                    && may(FLOOR)
                    && f >= p.min_share * n
                    && o <= p.max_opposite * n
                    && (rsum / n).abs() <= p.mean_band_px
                    && {
                        // The floor point under this pixel, from the plane.
                        let (uf, vf) = (u as f64, v as f64);
                        let df = fit.disparity_at(uf, vf);
                        df > 0.0 && {
                            let q = fit.robot_point(&self.srig, uf, vf, df);
                            let (ci, cj) = (
                                (q[0] / cell).floor(),
                                (q[1] / cell + gy as f64 / 2.0).floor(),
                            );
                            let mut covered = false;
                            for dj in -fr..=fr {
                                for di in -fr..=fr {
                                    let (i, j) = (ci as isize + di, cj as isize + dj);
                                    if i >= 0 && j >= 0 && (i as usize) < gx && (j as usize) < gy {
                                        covered |= self.grid[j as usize * gx + i as usize] != 0;
                                    }
                                }
                            }
                            !covered
                        }
                    };
                let other = !floor
                    && enough
                    && may(OTHER)
                    && o >= p.min_share * n
                    && f <= p.max_opposite * n;
                self.won.set(
                    u,
                    v,
                    if floor {
                        FLOOR
                    } else if other {
                        OTHER
                    } else {
                        UNKNOWN
                    },
                );
            }
        }
        integrate(&self.won, FLOOR, &mut self.won_floor);
        integrate(&self.won, OTHER, &mut self.won_other);

        // 4. The border between classes, then back to the original left image's geometry.
        let br = p.border_px;
        let won = &self.won;
        let (wf, wo) = (&self.won_floor, &self.won_other);
        let (mut n_floor, mut n_other) = (0usize, 0usize);
        for (o, &k) in out.data_mut().iter_mut().zip(&self.back_map) {
            *o = if k == u32::MAX {
                UNKNOWN
            } else {
                let (u, v) = (k as usize % sw, k as usize / sw);
                let c = won.get(u, v);
                let (x0, y0, x1, y1) = window(u, v, br, sw, sh);
                let opposite = match c {
                    FLOOR => box_sum(wo, w1, x0, y0, x1, y1),
                    OTHER => box_sum(wf, w1, x0, y0, x1, y1),
                    _ => 1,
                };
                if opposite == 0 { c } else { UNKNOWN }
            };
            n_floor += (*o == FLOOR) as usize;
            n_other += (*o == OTHER) as usize;
        }
        let n = (w * h) as f64;
        Ok(FrameLabel {
            plane,
            matched_fraction,
            floor_fraction: n_floor as f64 / n,
            other_fraction: n_other as f64 / n,
            coverage: (n_floor + n_other) as f64 / n,
            skipped: None,
        })
    }
}

/// The photometric check of the plane: the right image warped onto the left through the
/// fitted floor plane (plus a small disparity offset), compared window by window with
/// zero-mean normalised cross-correlation (ZNCC). The floor is a strongly slanted plane, which
/// a matcher's square windows do not fit; through the plane's own warp a floor window matches
/// exactly at offset 0, while anything standing on the floor matches best at a positive offset
/// (or not at all). Buffers are allocated once.
struct PlaneSweep {
    w: usize,
    h: usize,
    radius: usize,
    /// Least variance of the gradient in a window for a score (textureless: NaN).
    min_var: f32,
    /// Disparity offsets tried (px), ascending; `offsets[zero]` is 0.
    offsets: Vec<f32>,
    zero: usize,
    l: Vec<f32>,
    r: Vec<f32>,
    ml: Vec<f32>,
    sl: Vec<f32>,
    warp: Vec<f32>,
    prod: Vec<f32>,
    mw: Vec<f32>,
    mww: Vec<f32>,
    mlw: Vec<f32>,
    tmp: Vec<f32>,
    /// ZNCC per offset, `offsets.len() * w * h`.
    score: Vec<f32>,
}

impl PlaneSweep {
    fn new(w: usize, h: usize, radius: usize, step: f32, steps: usize, min_std: f32) -> Self {
        let n = w * h;
        let offsets: Vec<f32> = (0..2 * steps + 1)
            .map(|i| (i as f32 - steps as f32) * step)
            .collect();
        PlaneSweep {
            w,
            h,
            radius,
            min_var: min_std * min_std,
            zero: steps,
            // One slot per offset, and one for the stereo disparity.
            score: vec![0.0; (offsets.len() + 1) * n],
            offsets,
            l: vec![0.0; n],
            r: vec![0.0; n],
            ml: vec![0.0; n],
            sl: vec![0.0; n],
            warp: vec![0.0; n],
            prod: vec![0.0; n],
            mw: vec![0.0; n],
            mww: vec![0.0; n],
            mlw: vec![0.0; n],
            tmp: vec![0.0; n],
        }
    }

    /// Loads a pair (as horizontal gradients: shift-sensitive, free of the exposure
    /// difference between the eyes) and the left image's window statistics.
    fn load(&mut self, left: &Gray, right: &Gray) {
        let w = self.w;
        for (img, dst) in [(left, &mut self.l), (right, &mut self.r)] {
            for (row, out) in img.rows().zip(dst.chunks_exact_mut(w)) {
                for u in 0..w {
                    let (a, b) = (row[u.saturating_sub(1)], row[(u + 1).min(w - 1)]);
                    out[u] = b as f32 - a as f32;
                }
            }
        }
        box_mean(
            &self.l,
            &mut self.ml,
            &mut self.tmp,
            self.w,
            self.h,
            self.radius,
        );
        for (p, &x) in self.prod.iter_mut().zip(&self.l) {
            *p = x * x;
        }
        box_mean(
            &self.prod,
            &mut self.sl,
            &mut self.tmp,
            self.w,
            self.h,
            self.radius,
        );
        for (s, &m) in self.sl.iter_mut().zip(&self.ml) {
            *s = (*s - m * m).max(0.0);
        }
    }

    /// ZNCC of every window with the right image warped by the plane's disparity plus
    /// `offset`, rows shifted by `dy`, into score slot `out_index` (NaN where the warp leaves
    /// the image, the plane is above the horizon or the window is textureless).
    fn zncc(&mut self, fit: &FloorFit, offset: f32, dy: f32, out_index: Option<usize>) -> f64 {
        self.zncc_with(
            |u, v| fit.disparity_at(u as f64, v as f64) as f32 + offset,
            dy,
            out_index,
        )
    }

    /// ZNCC of every window with the right image warped by `disp(u, v)` (px; NaN or <= 0:
    /// no warp), rows shifted by `dy`, into score slot `out_index`; returns the sum of
    /// `max(z - 0.5, 0)` over the windows (a soft count of the windows that match).
    fn zncc_with(
        &mut self,
        disp: impl Fn(usize, usize) -> f32,
        dy: f32,
        out_index: Option<usize>,
    ) -> f64 {
        let (w, h) = (self.w, self.h);
        for v in 0..h {
            let y = v as f32 + dy;
            let y0 = y.floor().clamp(0.0, (h - 1) as f32) as usize;
            let y1 = (y0 + 1).min(h - 1);
            let fy = (y - y0 as f32).clamp(0.0, 1.0);
            for u in 0..w {
                let dd = disp(u, v);
                let x = u as f32 - dd;
                let i = v * w + u;
                self.warp[i] = if dd > 0.0 && x >= 0.0 && x <= (w - 1) as f32 {
                    let x0 = x.floor() as usize;
                    let x1 = (x0 + 1).min(w - 1);
                    let fx = x - x0 as f32;
                    let a = self.r[y0 * w + x0] * (1.0 - fx) + self.r[y0 * w + x1] * fx;
                    let b = self.r[y1 * w + x0] * (1.0 - fx) + self.r[y1 * w + x1] * fx;
                    a * (1.0 - fy) + b * fy
                } else {
                    f32::NAN
                };
            }
        }
        box_mean(&self.warp, &mut self.mw, &mut self.tmp, w, h, self.radius);
        for (p, &x) in self.prod.iter_mut().zip(&self.warp) {
            *p = x * x;
        }
        box_mean(&self.prod, &mut self.mww, &mut self.tmp, w, h, self.radius);
        for ((p, &x), &l) in self.prod.iter_mut().zip(&self.warp).zip(&self.l) {
            *p = x * l;
        }
        box_mean(&self.prod, &mut self.mlw, &mut self.tmp, w, h, self.radius);
        let mut total = 0f64;
        for i in 0..w * h {
            let (ml, mw) = (self.ml[i], self.mw[i]);
            let sw = (self.mww[i] - mw * mw).max(0.0);
            let cov = self.mlw[i] - ml * mw;
            let den = (self.sl[i] * sw).sqrt();
            let z = if self.sl[i] >= self.min_var && sw >= self.min_var {
                cov / den
            } else {
                f32::NAN
            };
            // A soft inlier count: windows that match well, whatever the rest does (walls and
            // obstacles would otherwise pull the plane towards themselves).
            if z.is_finite() && z > 0.5 {
                total += (z - 0.5) as f64;
            }
            if let Some(k) = out_index {
                self.score[k * w * h + i] = z;
            }
        }
        total
    }
}

/// Mean of `src` over the `(2r+1)^2` window clipped to the image, into `dst` (`tmp` is scratch);
/// NaN when any pixel of the window is NaN.
fn box_mean(src: &[f32], dst: &mut [f32], tmp: &mut [f32], w: usize, h: usize, r: usize) {
    for v in 0..h {
        let row = &src[v * w..(v + 1) * w];
        let out = &mut tmp[v * w..(v + 1) * w];
        for (u, o) in out.iter_mut().enumerate() {
            let (a, b) = (u.saturating_sub(r), (u + r + 1).min(w));
            *o = row[a..b].iter().sum();
        }
    }
    for u in 0..w {
        let (ua, ub) = (u.saturating_sub(r), (u + r + 1).min(w));
        for v in 0..h {
            let (a, b) = (v.saturating_sub(r), (v + r + 1).min(h));
            let mut s = 0f32;
            for y in a..b {
                s += tmp[y * w + u];
            }
            dst[v * w + u] = s / ((b - a) * (ub - ua)) as f32;
        }
    }
}

/// `[x0, x1) x [y0, y1)`: the window of radius `r` around `(u, v)`, clipped to `w x h`.
#[inline]
fn window(u: usize, v: usize, r: usize, w: usize, h: usize) -> (usize, usize, usize, usize) {
    (
        u.saturating_sub(r),
        v.saturating_sub(r),
        (u + r + 1).min(w),
        (v + r + 1).min(h),
    )
}

/// Summed-area table (`(w + 1) * (h + 1)`, first row and column zero) of `img == value`.
fn integrate(img: &Gray, value: u8, t: &mut [u32]) {
    let (w, h) = img.size();
    let w1 = w + 1;
    for v in 0..h {
        let mut row = 0u32;
        for (u, &x) in img.row(v).iter().enumerate() {
            row += (x == value) as u32;
            t[(v + 1) * w1 + u + 1] = t[v * w1 + u + 1] + row;
        }
    }
}

/// Sum over `[x0, x1) x [y0, y1)` of a summed-area table with row stride `w1`.
#[inline]
fn box_sum(t: &[u32], w1: usize, x0: usize, y0: usize, x1: usize, y1: usize) -> u32 {
    t[y1 * w1 + x1] + t[y0 * w1 + x0] - t[y0 * w1 + x1] - t[y1 * w1 + x0]
}

/// Pixel counts of a pseudo-label against a ground-truth floor mask (255 floor).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct TruthCounts {
    /// Pixels labelled floor, and of those truly floor.
    pub floor: u64,
    pub floor_correct: u64,
    /// Pixels labelled other, and of those truly not floor.
    pub other: u64,
    pub other_correct: u64,
    /// All pixels, and the truly floor ones.
    pub pixels: u64,
    pub truth_floor: u64,
}

impl TruthCounts {
    /// Counts of `label` against `truth` (same size).
    pub fn of(label: &Gray, truth: &Gray) -> TruthCounts {
        let mut c = TruthCounts::default();
        for (&l, &t) in label.data().iter().zip(truth.data()) {
            let tf = t >= 128;
            c.pixels += 1;
            c.truth_floor += tf as u64;
            if l == FLOOR {
                c.floor += 1;
                c.floor_correct += tf as u64;
            } else if l == OTHER {
                c.other += 1;
                c.other_correct += !tf as u64;
            }
        }
        c
    }

    pub fn add(&mut self, o: &TruthCounts) {
        self.floor += o.floor;
        self.floor_correct += o.floor_correct;
        self.other += o.other;
        self.other_correct += o.other_correct;
        self.pixels += o.pixels;
        self.truth_floor += o.truth_floor;
    }

    /// Share of floor-labelled pixels that are floor (1 when none are).
    pub fn floor_precision(&self) -> f64 {
        ratio(self.floor_correct, self.floor)
    }
    /// Share of other-labelled pixels that are not floor (1 when none are).
    pub fn other_precision(&self) -> f64 {
        ratio(self.other_correct, self.other)
    }
    /// Share of all labelled pixels that are right.
    pub fn precision(&self) -> f64 {
        ratio(
            self.floor_correct + self.other_correct,
            self.floor + self.other,
        )
    }
    /// Share of all pixels that are labelled.
    pub fn coverage(&self) -> f64 {
        (self.floor + self.other) as f64 / self.pixels.max(1) as f64
    }
    /// Share of the true floor that is labelled floor.
    pub fn floor_recall(&self) -> f64 {
        self.floor_correct as f64 / self.truth_floor.max(1) as f64
    }
}

fn ratio(a: u64, b: u64) -> f64 {
    if b == 0 { 1.0 } else { a as f64 / b as f64 }
}

/// One line of `manifest.jsonl`.
#[derive(Clone, Debug, Serialize)]
pub struct ManifestRecord {
    pub seq: u64,
    /// The copied left image and the label, relative to the output directory (absent for a
    /// skipped pair).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub left: Option<String>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub label: Option<String>,
    #[serde(flatten)]
    pub frame: FrameLabel,
    /// Against the session's ground truth, when it has a floor mask.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub truth: Option<TruthScore>,
}

/// A frame's (or a session's) pseudo-label scored against ground truth.
#[derive(Clone, Copy, Debug, Serialize)]
pub struct TruthScore {
    pub floor_precision: f64,
    pub other_precision: f64,
    pub precision: f64,
    pub coverage: f64,
    pub floor_recall: f64,
    #[serde(flatten)]
    pub counts: TruthCounts,
}

impl From<TruthCounts> for TruthScore {
    fn from(c: TruthCounts) -> Self {
        TruthScore {
            floor_precision: c.floor_precision(),
            other_precision: c.other_precision(),
            precision: c.precision(),
            coverage: c.coverage(),
            floor_recall: c.floor_recall(),
            counts: c,
        }
    }
}

/// What [`label_session`] did.
#[derive(Clone, Debug, Serialize)]
pub struct SessionSummary {
    pub session: String,
    pub out: String,
    pub pairs: usize,
    pub labelled: usize,
    pub skipped: usize,
    /// Mean coverage over the labelled pairs.
    pub mean_coverage: f64,
    /// Pooled over the labelled pairs, when the session has ground-truth floor masks (over
    /// all pixels of those pairs; skipped pairs count in `coverage_all_pairs`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub truth: Option<TruthScore>,
    /// Labelled share of the pixels of all pairs, skipped ones included.
    pub coverage_all_pairs: f64,
    /// Problems tolerated while reading the session (torn last line, ...).
    pub read_issues: Vec<String>,
}

/// Pseudo-labels every pair of the session in `dir` into `out` (created; see the module doc
/// for the layout). `rectifier`: the stereo calibration's, for sessions of raw camera frames
/// (its rig replaces the session's, keeping the session's mount height and pitch).
pub fn label_session(
    dir: &Path,
    out: &Path,
    rectifier: Option<Rectifier>,
    params: PseudoParams,
) -> Result<SessionSummary, PseudoError> {
    let reader = SessionReader::open(dir).map_err(|source| PseudoError::Session {
        path: dir.to_owned(),
        source,
    })?;
    let meta = reader.meta();
    let raw = meta.source == crate::session::SourceKind::V4l || meta.rig.calibration.is_some();
    let rig = match &rectifier {
        Some(r) => r.rig(meta.rig.height_m, meta.rig.pitch_deg)?,
        None if raw => return Err(PseudoError::NeedsCalibration(dir.to_owned())),
        None => meta.rig.clone(),
    };
    let mut labeler = PseudoLabeler::new(&rig, rectifier, params)?;
    let io = |path: &Path| {
        let path = path.to_owned();
        move |source| PseudoError::Io { path, source }
    };
    std::fs::create_dir_all(out).map_err(io(out))?;
    let manifest_path = out.join("manifest.jsonl");
    let mut manifest =
        std::io::BufWriter::new(std::fs::File::create(&manifest_path).map_err(io(&manifest_path))?);
    let (mut left, mut right) = (Rgb::default(), Rgb::default());
    let mut label = Gray::default();
    let mut pooled = TruthCounts::default();
    let mut has_truth = false;
    let (mut labelled, mut cov_sum) = (0usize, 0f64);
    for (i, rec) in reader.frames().iter().enumerate() {
        let lp = reader.path(&rec.left);
        let lbytes = std::fs::read(&lp).map_err(io(&lp))?;
        decode_rgb_into(&lbytes, &mut left).map_err(|reason| PseudoError::Image {
            path: lp.clone(),
            reason,
        })?;
        let rp = reader.path(&rec.right);
        let rbytes = std::fs::read(&rp).map_err(io(&rp))?;
        decode_rgb_into(&rbytes, &mut right).map_err(|reason| PseudoError::Image {
            path: rp.clone(),
            reason,
        })?;
        let frame = labeler.label(&left, &right, &mut label)?;
        let mut record = ManifestRecord {
            seq: rec.seq,
            left: None,
            label: None,
            frame,
            truth: None,
        };
        if frame.skipped.is_none() {
            let ext = Path::new(&rec.left)
                .extension()
                .and_then(|e| e.to_str())
                .unwrap_or("jpg");
            let lname = format!("{:06}.left.{ext}", rec.seq);
            let pname = format!("{:06}.pseudo.png", rec.seq);
            std::fs::write(out.join(&lname), &lbytes).map_err(io(&out.join(&lname)))?;
            crate::imageio::write_gray(&out.join(&pname), &label).map_err(|e| {
                PseudoError::Image {
                    path: out.join(&pname),
                    reason: e.to_string(),
                }
            })?;
            record.left = Some(lname);
            record.label = Some(pname);
            labelled += 1;
            cov_sum += frame.coverage;
            let truth = reader
                .floor_mask(i)
                .map_err(|source| PseudoError::Session {
                    path: dir.to_owned(),
                    source,
                })?;
            if let Some(t) = truth {
                if t.size() != label.size() {
                    return Err(PseudoError::Image {
                        path: dir.join(
                            rec.truth
                                .as_ref()
                                .and_then(|t| t.floor.as_deref())
                                .unwrap_or(""),
                        ),
                        reason: format!(
                            "floor mask is {}x{}, the left image {}x{}",
                            t.width(),
                            t.height(),
                            label.width(),
                            label.height()
                        ),
                    });
                }
                let c = TruthCounts::of(&label, &t);
                pooled.add(&c);
                has_truth = true;
                record.truth = Some(c.into());
            }
        }
        let line = serde_json::to_string(&record).expect("manifest records serialise");
        writeln!(manifest, "{line}").map_err(io(&manifest_path))?;
    }
    manifest.flush().map_err(io(&manifest_path))?;
    let pairs = reader.frames().len();
    Ok(SessionSummary {
        session: dir.display().to_string(),
        out: out.display().to_string(),
        pairs,
        labelled,
        skipped: pairs - labelled,
        mean_coverage: if labelled > 0 {
            cov_sum / labelled as f64
        } else {
            0.0
        },
        truth: has_truth.then(|| pooled.into()),
        coverage_all_pairs: cov_sum / pairs.max(1) as f64,
        read_issues: reader.issues().iter().map(|i| i.to_string()).collect(),
    })
}
