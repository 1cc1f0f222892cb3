//! The direction classifier: a floor mask in, the probabilities of Left / Straight / Right /
//! Blocked out (the order of [`Label::ALL`]).
//!
//! The network is the thesis's PanoNavi-style CNN (its table 4.4) trained by
//! `models/train/classifier.py` and quantised to int8 for tract. Its input is one 101x101 mask
//! scaled to 0..1 (1 = floor), taken from the **centred square crop** of the mask
//! ([`crate::image::centre_square`]) and box-filtered down ([`crate::image::resample_region_gray`])
//! exactly as the training code does (`models/train/preprocess.py`; a test checks that the two
//! agree on a fixture). The thesis (its figure 5.8) lost accuracy by squashing rectangular frames.
//!
//! [`Classifier`] loads and optimises the model once; [`Classifier::classify`] writes the mask into
//! buffers allocated at construction and reuses tract's state.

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
    let (w, h) = mask.size();
    if w == 0 || h == 0 {
        return Err(ClassifyError::EmptyMask {
            width: w,
            height: h,
        });
    }
    let (x0, y0, side) = centre_square(w, h);
    dst.reshape(INPUT_SIDE, INPUT_SIDE);
    resample_region_gray(mask, (x0, y0, side, side), dst);
    Ok(())
}

/// The loaded classifier with its preallocated buffers.
#[derive(Debug)]
pub struct Classifier {
    net: Net,
    square: Gray,
    /// `v / 255` for every byte, exactly as the training code computes it.
    scale: [f32; 256],
}

impl Classifier {
    /// Loads, checks and optimises the model at `path` (input 1x1x101x101 f32, output 1x4
    /// probabilities), and runs it once to check that it outputs probabilities.
    pub fn load(path: &Path) -> Result<Classifier, ClassifyError> {
        let net = Net::load(path, &INPUT_SHAPE, &OUTPUT_SHAPE)?;
        let mut c = Classifier {
            net,
            square: Gray::new(INPUT_SIDE, INPUT_SIDE),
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
        let result = preprocess(mask, &mut square).and_then(|()| self.classify_input(&square));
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

    /// The model file.
    pub fn path(&self) -> &Path {
        self.net.path()
    }
}
