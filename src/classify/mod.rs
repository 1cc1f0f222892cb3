//! The direction classifier: a floor mask in, the probabilities of Left / Straight / Right /
//! Blocked out (the order of [`Label::ALL`]).
//!
//! The network is the thesis's PanoNavi-style CNN (its table 4.4, or a cheaper variant of it)
//! trained by `models/train/classifier.py` and quantised to int8 for tract. Its input is one
//! 101x101 mask scaled to 0..1 (1 = floor), box-filtered down
//! ([`crate::image::resample_region_gray`]) exactly as the training code does
//! (`models/train/preprocess.py`; a test checks that the two agree on fixtures) from either the
//! **centred square crop** of the mask ([`crate::image::centre_square`], [`Fit::Crop`]) or the
//! **whole frame letterboxed** ([`letterbox`], [`Fit::Letterbox`]: aspect kept, the borders 0).
//! The thesis (its figure 5.8) lost accuracy by squashing rectangular frames; neither fit
//! squashes. The model says which fit it was trained with in its ONNX metadata
//! ([`FIT_METADATA_KEY`]); a model without the entry is a crop model.
//!
//! [`Classifier`] loads and optimises the model once; [`Classifier::classify`] writes the mask into
//! buffers allocated at construction and reuses tract's state.
//!
//! [`geometry`] reads the direction off the mask with no network: the label rule on the free
//! distances the mask shows on a known rig (`navcam eval --pipeline mask-geom`), the yardstick
//! the network is measured against (`models/README.md`); [`fusion`] combines the two.
//! [`layout`] redraws masks of another shape (a square crop, a squashed frame) as the rig's
//! whole frame, which all three read; [`polarity`] makes floor-black masks (the thesis's)
//! floor white; [`reproject`] redraws masks of another camera as the product's camera sees the
//! floor; [`despeckle`] removes specks from masks drawn elsewhere; [`prepare`] chains them.

pub mod despeckle;
pub mod fusion;
pub mod geometry;
pub mod layout;
pub mod polarity;
pub mod prepare;
pub mod reproject;

use crate::image::{Gray, centre_square, resample_region_gray};
use crate::nav::Label;
use crate::nn::{Net, NnError, OpInfo};
use std::path::Path;
use thiserror::Error;

/// Side of the square network input, in pixels (the thesis's 101x101).
pub const INPUT_SIDE: usize = 101;
/// Number of classes (Left, Straight, Right, Blocked).
pub const NUM_CLASSES: usize = 4;
/// The classifier's input tensor shape (NCHW).
pub const INPUT_SHAPE: [usize; 4] = [1, 1, INPUT_SIDE, INPUT_SIDE];
/// The classifier's output tensor shape.
pub const OUTPUT_SHAPE: [usize; 2] = [1, NUM_CLASSES];
/// Where the product's int8 model lives, relative to the repository (and the install directory).
pub const DEFAULT_MODEL: &str = "models/classifier_int8.onnx";

/// The ONNX `metadata_props` key naming the model's [`Fit`] (`crop` or `letterbox`).
pub const FIT_METADATA_KEY: &str = "navcam.fit";

/// How a rectangular mask becomes the square network input.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Fit {
    /// The centred square crop (240x240 of 320x240): the frame's sides are cut off.
    Crop,
    /// The whole frame, aspect kept, centred in the square (320x240 -> 101x76 at row 12); the
    /// borders are 0 (not floor).
    Letterbox,
}

impl Fit {
    /// The metadata value (`crop` / `letterbox`).
    pub fn name(self) -> &'static str {
        match self {
            Fit::Crop => "crop",
            Fit::Letterbox => "letterbox",
        }
    }

    /// Parses a metadata value.
    pub fn from_name(s: &str) -> Option<Fit> {
        [Fit::Crop, Fit::Letterbox]
            .into_iter()
            .find(|f| f.name() == s)
    }
}

/// `(x0, y0, w, h)`: where a `width` x `height` frame goes, aspect kept and centred, in a
/// `side` x `side` square. Identical to `models/train/preprocess.py`'s `letterbox`.
pub fn letterbox(width: usize, height: usize, side: usize) -> (usize, usize, usize, usize) {
    let m = width.max(height).max(1);
    let w = ((width * side + m / 2) / m).max(1);
    let h = ((height * side + m / 2) / m).max(1);
    ((side - w) / 2, (side - h) / 2, w, h)
}

/// Probabilities of Left, Straight, Right and Blocked (the order of [`Label::ALL`]).
pub type Probabilities = [f32; NUM_CLASSES];

/// Why classification failed.
#[derive(Debug, Error)]
pub enum ClassifyError {
    #[error(transparent)]
    Model(#[from] NnError),
    /// The model runs but its output is not a probability distribution (the network must end
    /// with a softmax).
    #[error(
        "model {path} does not output probabilities (got {values:?}); it must end with Softmax"
    )]
    NotProbabilities {
        path: std::path::PathBuf,
        values: Vec<f32>,
    },
    /// A preprocessed input of the wrong size was handed to [`Classifier::classify_input`].
    #[error("classifier input must be {INPUT_SIDE}x{INPUT_SIDE}, not {width}x{height}")]
    InputSize { width: usize, height: usize },
    /// The model's metadata names a fit navcam does not know.
    #[error("model {path} has {FIT_METADATA_KEY} = {value:?}; expected \"crop\" or \"letterbox\"")]
    UnknownFit {
        path: std::path::PathBuf,
        value: String,
    },
    /// An empty mask was handed in.
    #[error("cannot classify an empty {width}x{height} mask")]
    EmptyMask { width: usize, height: usize },
}

/// The most probable label (ties go to the earlier class).
pub fn top_label(p: &Probabilities) -> Label {
    let mut best = 0;
    for i in 1..NUM_CLASSES {
        if p[i] > p[best] {
            best = i;
        }
    }
    Label::ALL[best]
}

/// Writes the network's 8-bit input for `mask` into `dst` (resized to 101x101): the centred
/// square crop, box-filtered. Identical to `models/train/preprocess.py`'s `mask_to_input_u8`.
pub fn preprocess(mask: &Gray, dst: &mut Gray) -> Result<(), ClassifyError> {
    preprocess_fit(mask, Fit::Crop, &mut Gray::default(), dst)
}

/// As [`preprocess`] with the given [`Fit`]; `scratch` holds the letterboxed frame before it is
/// centred (reused between calls, untouched for [`Fit::Crop`]). Identical to
/// `models/train/preprocess.py`'s `mask_to_input_u8(mask, fit=...)`.
pub fn preprocess_fit(
    mask: &Gray,
    fit: Fit,
    scratch: &mut Gray,
    dst: &mut Gray,
) -> Result<(), ClassifyError> {
    let (w, h) = mask.size();
    if w == 0 || h == 0 {
        return Err(ClassifyError::EmptyMask {
            width: w,
            height: h,
        });
    }
    dst.reshape(INPUT_SIDE, INPUT_SIDE);
    match fit {
        Fit::Crop => {
            let (x0, y0, side) = centre_square(w, h);
            resample_region_gray(mask, (x0, y0, side, side), dst);
        }
        Fit::Letterbox => {
            let (x0, y0, lw, lh) = letterbox(w, h, INPUT_SIDE);
            scratch.reshape(lw, lh);
            resample_region_gray(mask, (0, 0, w, h), scratch);
            dst.fill(0);
            for y in 0..lh {
                dst.row_mut(y0 + y)[x0..x0 + lw].copy_from_slice(scratch.row(y));
            }
        }
    }
    Ok(())
}

/// The loaded classifier with its preallocated buffers.
#[derive(Debug)]
pub struct Classifier {
    net: Net,
    fit: Fit,
    square: Gray,
    scratch: Gray,
    /// `v / 255` for every byte, exactly as the training code computes it.
    scale: [f32; 256],
}

impl Classifier {
    /// Loads, checks and optimises the model at `path` (input 1x1x101x101 f32, output 1x4
    /// probabilities), and runs it once to check that it outputs probabilities.
    pub fn load(path: &Path) -> Result<Classifier, ClassifyError> {
        let net = Net::load(path, &INPUT_SHAPE, &OUTPUT_SHAPE)?;
        let fit = match net.metadata(FIT_METADATA_KEY) {
            None => Fit::Crop,
            Some(v) => Fit::from_name(v).ok_or_else(|| ClassifyError::UnknownFit {
                path: path.to_owned(),
                value: v.to_owned(),
            })?,
        };
        let mut c = Classifier {
            net,
            fit,
            square: Gray::new(INPUT_SIDE, INPUT_SIDE),
            // Room for a letterboxed 320x240 frame; other sizes grow it once.
            scratch: Gray::new(INPUT_SIDE, INPUT_SIDE),
            scale: std::array::from_fn(|v| v as f32 / 255.0),
        };
        // Warm-up and sanity check on an all-floor mask.
        let p = c.classify_input(&Gray::filled(INPUT_SIDE, INPUT_SIDE, 255))?;
        let sum: f32 = p.iter().sum();
        if p.iter().any(|v| !v.is_finite() || *v < 0.0) || (sum - 1.0).abs() > 1e-3 {
            return Err(ClassifyError::NotProbabilities {
                path: path.to_owned(),
                values: p.to_vec(),
            });
        }
        Ok(c)
    }

    /// Classifies a floor mask of any size (255 floor, 0 other).
    pub fn classify(&mut self, mask: &Gray) -> Result<Probabilities, ClassifyError> {
        let mut square = std::mem::take(&mut self.square);
        let result = preprocess_fit(mask, self.fit, &mut self.scratch, &mut square)
            .and_then(|()| self.classify_input(&square));
        self.square = square;
        result
    }

    /// Classifies an already preprocessed 101x101 input.
    pub fn classify_input(&mut self, square: &Gray) -> Result<Probabilities, ClassifyError> {
        if square.size() != (INPUT_SIDE, INPUT_SIDE) {
            return Err(ClassifyError::InputSize {
                width: square.width(),
                height: square.height(),
            });
        }
        for (d, &s) in self.net.input_mut().iter_mut().zip(square.data()) {
            *d = self.scale[s as usize];
        }
        let out = self.net.run()?;
        let mut p = [0.0; NUM_CLASSES];
        p.copy_from_slice(out);
        Ok(p)
    }

    /// The optimised graph (for checks that an int8 model runs on int8 kernels).
    pub fn ops(&self) -> &[OpInfo] {
        self.net.ops()
    }

    /// How this model wants its input made (from its metadata).
    pub fn fit(&self) -> Fit {
        self.fit
    }

    /// The model file.
    pub fn path(&self) -> &Path {
        self.net.path()
    }
}
