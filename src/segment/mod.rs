//! Floor segmentation: one RGB frame in, a floor mask (255 floor / 0 other) out, at the frame's
//! own size.
//!
//! The network is `FloorSegNet` (`models/train/segnet.py`): a truncated, ImageNet-pretrained
//! EfficientNet-Lite0 encoder with a light decoder, trained on simulator frames by
//! `models/train/segment.py` and quantised to int8 (QOperator) for tract. Geometry, identical to
//! `models/train/letterbox.py`:
//!
//! * **Letterbox**: the whole frame is box-filtered ([`resample_region_rgb`]) into a centred
//!   content rectangle of the `INPUT_SIDE` square (the longer side fills it; 320x240 -> 96x72 with
//!   12 grey rows above and below); the padding is grey 127; every channel is normalised as
//!   `(v - 127) / 128` (padding -> exactly 0), NCHW f32.
//! * **Output**: a `GRID x GRID` floor probability at stride `INPUT_SIDE / GRID`, sampled
//!   bilinearly (half-pixel centres, edge clamping) at every frame pixel's centre mapped into the
//!   content rectangle, thresholded at [`THRESHOLD`].
//!
//! [`Segmenter`] loads and optimises the model once (through [`crate::nn::Net`]), owns the
//! letterbox buffer and the sampling tables, and reuses tract's state; after the first frame of a
//! given size [`Segmenter::segment`] allocates nothing of its own.

use crate::image::{Gray, Rgb, resample_region_rgb};
use crate::nn::{Net, NnError, OpInfo};
use std::path::{Path, PathBuf};
use thiserror::Error;

/// Side of the square network input, in pixels.
pub const INPUT_SIDE: usize = 96;
/// Side of the network's output probability grid (stride 4).
pub const GRID: usize = 24;
/// The segmenter's input tensor shape (NCHW).
pub const INPUT_SHAPE: [usize; 4] = [1, 3, INPUT_SIDE, INPUT_SIDE];
/// The segmenter's output tensor shape.
pub const OUTPUT_SHAPE: [usize; 4] = [1, 1, GRID, GRID];
/// Grey level of the letterbox padding (normalises to exactly 0).
pub const PAD_VALUE: u8 = 127;
/// A pixel is floor when its probability is at least this.
pub const THRESHOLD: f32 = 0.5;
/// Where the product's int8 model lives, relative to the repository (and the install directory).
pub const DEFAULT_MODEL: &str = "models/segment_int8.onnx";

/// Why segmentation failed.
#[derive(Debug, Error)]
pub enum SegmentError {
    /// The model file could not be loaded, has the wrong shapes, or failed to run.
    #[error(transparent)]
    Model(#[from] NnError),
    /// The model runs but does not output probabilities (it must end with a Sigmoid).
    #[error(
        "model {path} does not output probabilities in 0..1 (got {value}); it must end with Sigmoid"
    )]
    NotProbabilities { path: PathBuf, value: f32 },
    /// An empty frame was handed in.
    #[error("cannot segment an empty {width}x{height} frame")]
    EmptyFrame { width: usize, height: usize },
}

/// `(x0, y0, cw, ch)`: where a `width x height` frame lands in the `side x side` square
/// (`letterbox.py`'s `content_rect`).
pub fn content_rect(width: usize, height: usize, side: usize) -> (usize, usize, usize, usize) {
    let (cw, ch) = if width >= height {
        (side, ((height * side + width / 2) / width).max(1))
    } else {
        (((width * side + height / 2) / height).max(1), side)
    };
    ((side - cw) / 2, (side - ch) / 2, cw, ch)
}

/// Fills `lo` / `frac` with, for each of `n_out` frame pixels along one axis, the index of the
/// lower grid neighbour and the weight of the upper one (`letterbox.py`'s `axis_table`).
fn axis_table(
    n_out: usize,
    origin: usize,
    extent: usize,
    side: usize,
    grid: usize,
    lo: &mut Vec<usize>,
    frac: &mut Vec<f32>,
) {
    lo.clear();
    frac.clear();
    for i in 0..n_out {
        let s = origin as f64 + (i as f64 + 0.5) * extent as f64 / n_out as f64;
        let g = (s * grid as f64 / side as f64 - 0.5).clamp(0.0, grid as f64 - 1.0);
        if grid > 1 {
            let l = (g.floor() as usize).min(grid - 2);
            lo.push(l);
            frac.push((g - l as f64) as f32);
        } else {
            lo.push(0);
            frac.push(0.0);
        }
    }
}

/// Writes the letterboxed, normalised network input for `frame` into `input` (NCHW, 3 x side x
/// side), using `content` as the resampling buffer. Identical to `letterbox.py`'s
/// `normalise(letterbox_u8(..))`; `norm` maps each 8-bit value to its network value.
///
/// # Panics
/// If `input` holds fewer than `3 * side * side` values or `frame` is empty (the
/// [`Segmenter`] checks both).
pub fn letterbox_into(
    frame: &Rgb,
    side: usize,
    norm: &[f32; 256],
    content: &mut Rgb,
    input: &mut [f32],
) {
    let (w, h) = frame.size();
    let (x0, y0, cw, ch) = content_rect(w, h, side);
    content.reshape(cw, ch);
    resample_region_rgb(frame, (0, 0, w, h), content);
    let plane = side * side;
    input[..3 * plane].fill(norm[PAD_VALUE as usize]);
    for (y, row) in content.rows().enumerate() {
        let base = (y0 + y) * side + x0;
        for (x, p) in row.iter().enumerate() {
            for c in 0..3 {
                input[c * plane + base + x] = norm[p[c] as usize];
            }
        }
    }
}

/// Floor IoU of two masks of the same size (>= 128 counts as floor); `None` when the sizes
/// differ or neither mask has any floor.
pub fn floor_iou(pred: &Gray, truth: &Gray) -> Option<f64> {
    if pred.size() != truth.size() {
        return None;
    }
    let (mut inter, mut union) = (0u64, 0u64);
    for (&p, &t) in pred.data().iter().zip(truth.data()) {
        let (p, t) = (p >= 128, t >= 128);
        inter += (p && t) as u64;
        union += (p || t) as u64;
    }
    (union > 0).then(|| inter as f64 / union as f64)
}

/// The side S of a model that declares a `1x3xSxS` input with S a positive multiple of 4.
fn declared_side(bytes: &[u8]) -> Option<usize> {
    use tract_onnx::prelude::*;
    let model = tract_onnx::onnx().model_for_read(&mut &bytes[..]).ok()?;
    let fact = model.input_fact(0).ok()?;
    let dims = fact.shape.as_concrete_finite().ok()??;
    match dims.as_slice() {
        &[1, 3, h, w] if h == w && h > 0 && h % 4 == 0 && h <= 1024 => Some(h),
        _ => None,
    }
}

/// Turns the network's `grid x grid` probabilities into a mask at a frame's size: bilinear
/// sampling at each pixel centre mapped into the letterbox's content rectangle, thresholded at
/// [`THRESHOLD`] (`letterbox.py`'s `prob_to_mask`). The sampling tables are rebuilt only when the
/// frame size changes.
#[derive(Clone, Debug)]
pub struct MaskSampler {
    side: usize,
    grid: usize,
    /// The frame size the tables were made for.
    size: (usize, usize),
    xi: Vec<usize>,
    xf: Vec<f32>,
    yi: Vec<usize>,
    yf: Vec<f32>,
}

impl MaskSampler {
    /// A sampler for a `side x side` input whose output grid is `grid x grid`.
    pub fn new(side: usize, grid: usize) -> MaskSampler {
        MaskSampler {
            side,
            grid,
            size: (0, 0),
            xi: Vec::with_capacity(640),
            xf: Vec::with_capacity(640),
            yi: Vec::with_capacity(480),
            yf: Vec::with_capacity(480),
        }
    }

    /// Writes the mask of `prob` (row-major `grid x grid`) into `mask`, at `mask`'s size.
    ///
    /// # Panics
    /// If `prob` does not hold `grid * grid` values (a programming error: the network's output
    /// shape is checked at load).
    pub fn write(&mut self, prob: &[f32], mask: &mut Gray) {
        let (side, grid) = (self.side, self.grid);
        assert_eq!(prob.len(), grid * grid, "probability grid size");
        let (w, h) = mask.size();
        if self.size != (w, h) {
            let (x0, y0, cw, ch) = content_rect(w, h, side);
            axis_table(w, x0, cw, side, grid, &mut self.xi, &mut self.xf);
            axis_table(h, y0, ch, side, grid, &mut self.yi, &mut self.yf);
            self.size = (w, h);
        }
        for (y, row) in mask.rows_mut().enumerate() {
            let (yi, yf) = (self.yi[y], self.yf[y]);
            let yi1 = (yi + 1).min(grid - 1);
            let r0 = &prob[yi * grid..(yi + 1) * grid];
            let r1 = &prob[yi1 * grid..(yi1 + 1) * grid];
            for (x, m) in row.iter_mut().enumerate() {
                let (xi, xf) = (self.xi[x], self.xf[x]);
                let xi1 = (xi + 1).min(grid - 1);
                let top = r0[xi] * (1.0 - xf) + r0[xi1] * xf;
                let bot = r1[xi] * (1.0 - xf) + r1[xi1] * xf;
                let v = top * (1.0 - yf) + bot * yf;
                *m = if v >= THRESHOLD { 255 } else { 0 };
            }
        }
    }
}

/// The loaded segmenter with its preallocated buffers.
#[derive(Debug)]
pub struct Segmenter {
    net: Net,
    side: usize,
    norm: [f32; 256],
    content: Rgb,
    prob: Vec<f32>,
    sampler: MaskSampler,
}

impl Segmenter {
    /// Loads, checks and optimises the model at `path` (input 1x3x96x96 f32, output 1x1x24x24
    /// probabilities), and runs it once on a grey frame to check that it outputs probabilities.
    ///
    /// A model that declares another square input `1x3xSxS` (S a multiple of 4, for instance
    /// a smaller 96x96 variant) is loaded at that side, with output grid `S / 4`.
    pub fn load(path: &Path) -> Result<Segmenter, SegmentError> {
        let path = &crate::nn::locate(path);
        let bytes = std::fs::read(path).map_err(|error| NnError::Io {
            path: path.to_owned(),
            error,
        })?;
        let side = declared_side(&bytes).unwrap_or(INPUT_SIDE);
        Self::from_bytes(path, &bytes, side)
    }

    /// As [`Segmenter::load`], with the input side fixed by the caller.
    pub fn load_sized(path: &Path, side: usize) -> Result<Segmenter, SegmentError> {
        let path = &crate::nn::locate(path);
        let bytes = std::fs::read(path).map_err(|error| NnError::Io {
            path: path.to_owned(),
            error,
        })?;
        Self::from_bytes(path, &bytes, side)
    }

    fn from_bytes(path: &Path, bytes: &[u8], side: usize) -> Result<Segmenter, SegmentError> {
        let grid = side / (INPUT_SIDE / GRID);
        let net = Net::from_bytes(path, bytes, &[1, 3, side, side], &[1, 1, grid, grid])?;
        let (cw, ch) = (side, side * 3 / 4);
        let mut s = Segmenter {
            net,
            side,
            norm: std::array::from_fn(|v| (v as f32 - 127.0) / 128.0),
            content: Rgb::new(cw, ch),
            prob: vec![0.0; grid * grid],
            sampler: MaskSampler::new(side, grid),
        };
        // Warm-up and sanity check.
        let frame = Rgb::filled(320, 240, [120, 110, 100]);
        s.probabilities(&frame)?;
        if let Some(&value) = s.prob.iter().find(|v| !(0.0..=1.0).contains(*v)) {
            return Err(SegmentError::NotProbabilities {
                path: path.to_owned(),
                value,
            });
        }
        Ok(s)
    }

    /// Runs the network on `frame`; returns the `GRID x GRID` floor probabilities (row-major).
    pub fn probabilities(&mut self, frame: &Rgb) -> Result<&[f32], SegmentError> {
        let (w, h) = frame.size();
        if w == 0 || h == 0 {
            return Err(SegmentError::EmptyFrame {
                width: w,
                height: h,
            });
        }
        letterbox_into(
            frame,
            self.side,
            &self.norm,
            &mut self.content,
            self.net.input_mut(),
        );
        let out = self.net.run()?;
        self.prob.copy_from_slice(out);
        Ok(&self.prob)
    }

    /// Segments `left`, writing the floor mask (255 floor / 0 other) into `mask`, which is
    /// resized to the frame's size.
    pub fn segment(&mut self, left: &Rgb, mask: &mut Gray) -> Result<(), SegmentError> {
        self.probabilities(left)?;
        let (w, h) = left.size();
        mask.reshape(w, h);
        self.sampler.write(&self.prob, mask);
        Ok(())
    }

    /// The optimised graph (for checks that an int8 model runs on int8 kernels).
    pub fn ops(&self) -> &[OpInfo] {
        self.net.ops()
    }

    /// The model file.
    pub fn path(&self) -> &Path {
        self.net.path()
    }

    /// Side of the square network input.
    pub fn input_side(&self) -> usize {
        self.side
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn content_rect_letterboxes_landscape_and_portrait() {
        assert_eq!(content_rect(320, 240, 128), (0, 16, 128, 96));
        assert_eq!(content_rect(240, 320, 128), (16, 0, 96, 128));
        assert_eq!(content_rect(100, 100, 128), (0, 0, 128, 128));
        assert_eq!(content_rect(1000, 1, 128), (0, 63, 128, 1));
    }

    #[test]
    fn letterbox_pads_with_zero_and_normalises_content() {
        let norm = std::array::from_fn(|v| (v as f32 - 127.0) / 128.0);
        let frame = Rgb::filled(320, 240, [255, 127, 0]);
        let mut content = Rgb::new(1, 1);
        let mut input = vec![9.0; 3 * 128 * 128];
        letterbox_into(&frame, 128, &norm, &mut content, &mut input);
        let at = |c: usize, x: usize, y: usize| input[c * 128 * 128 + y * 128 + x];
        // Padding rows 0..16 and 112..128 are exactly zero; content is the normalised colour.
        assert_eq!(at(0, 5, 15), 0.0);
        assert_eq!(at(2, 127, 112), 0.0);
        assert_eq!(at(0, 0, 16), 1.0);
        assert_eq!(at(1, 64, 60), 0.0);
        assert_eq!(at(2, 127, 111), -127.0 / 128.0);
    }

    #[test]
    fn axis_table_clamps_at_edges() {
        let (mut lo, mut fr) = (Vec::new(), Vec::new());
        axis_table(320, 0, 128, 128, 32, &mut lo, &mut fr);
        assert_eq!((lo[0], fr[0]), (0, 0.0));
        assert_eq!((lo[319], fr[319]), (30, 1.0));
        // The centre of frame pixel 160 maps to square x = 64.2, grid x = 15.55.
        assert_eq!(lo[160], 15);
        assert!((fr[160] - 0.55).abs() < 1e-5);
    }

    #[test]
    fn segmenter_can_move_to_another_thread() {
        // The agent holds it behind `FloorSegmenter: Send`.
        fn assert_send<T: Send>() {}
        assert_send::<Segmenter>();
    }

    #[test]
    fn floor_iou_counts_overlap() {
        let a = Gray::from_vec(4, 1, vec![255, 255, 0, 0]).unwrap();
        let b = Gray::from_vec(4, 1, vec![255, 0, 255, 0]).unwrap();
        assert_eq!(floor_iou(&a, &b), Some(1.0 / 3.0));
        assert_eq!(floor_iou(&a, &a), Some(1.0));
        assert_eq!(floor_iou(&Gray::new(4, 1), &Gray::new(4, 1)), None);
        assert_eq!(floor_iou(&a, &Gray::new(3, 1)), None);
    }
}
