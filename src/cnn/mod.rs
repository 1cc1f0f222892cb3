//! The thesis's other direction classifiers (its chapter 4): CNNs that read an **image** rather
//! than a floor mask — the left colour image (`rgb`, and the pretrained-backbone `transfer`
//! model), navcam's own SGM disparity of the pair rendered as a JET colour image or as grey
//! (`disp-jet`, `disp-gray`), or both at once (`branched`: RGB + grey disparity as four channels,
//! split inside the network into two branches fused before the fully connected layers).
//!
//! All of them take the thesis's square 101x101 input, made as the product classifier makes its
//! mask input ([`crate::classify::letterbox`]): the whole frame box-filtered to 101x76 with its
//! aspect kept, centred, the border rows 0. Each channel is the 8-bit value divided by 255,
//! channel-major (NCHW, `1 x C x 101 x 101`).
//!
//! * [`DisparityStage`]: the stereo the CNNs see — the pair converted to grey, halved (2x2 box,
//!   as the agent's default `[stereo] scale = 2`) and matched by [`StereoMatcher`] (SGM,
//!   [`DISPARITIES`] disparities at that size, speckle removal and hole filling); buffers and
//!   matcher built once for a frame size.
//! * [`InputMaker`]: the 101x101 input of an [`InputKind`] from the left image and / or the
//!   disparity, into planes it allocated once. The disparity becomes an index
//!   `round(255 * d / DISPARITIES)` (clamped; 0 where there is none, like "infinitely far") as in
//!   [`crate::stereo::colormap`], is box-filtered into the letterbox, and for `disp-jet` then
//!   coloured with OpenCV's JET table (the padding becomes JET's index 0, dark blue).
//!   `navcam cnn-inputs` writes these inputs as PNGs: the training code
//!   (`models/train/pipelines.py`) learns from exactly what navcam computes.
//! * [`CnnClassifier`]: the ONNX model (tract, via [`crate::nn::Net`]) whose metadata entry
//!   [`INPUT_METADATA_KEY`] names the [`InputKind`] it was trained on; a model of another kind, of
//!   the wrong shape, or without probabilities out is refused at load with a typed error.

use crate::classify::{INPUT_SIDE, NUM_CLASSES, Probabilities, letterbox};
use crate::image::{FloatMap, Gray, Rgb, resample_region_gray, resample_region_rgb, rgb_to_gray};
use crate::nn::{Net, NnError, OpInfo};
use crate::stereo::colormap::ColorMap;
use crate::stereo::{MatcherConfig, Method, StereoError, StereoMatcher};
use std::path::{Path, PathBuf};
use thiserror::Error;

/// The ONNX `metadata_props` key naming the [`InputKind`] a model was trained on.
pub const INPUT_METADATA_KEY: &str = "navcam.input";
/// The stereo pair is matched at 1/`STEREO_SCALE` of the frame size.
pub const STEREO_SCALE: usize = 2;
/// Disparities searched at the stereo size (64 at full size, the agent's default, halved).
pub const DISPARITIES: usize = 32;
/// Plane size of one input channel.
const PLANE: usize = INPUT_SIDE * INPUT_SIDE;

/// What a CNN reads.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum InputKind {
    /// The left colour image (3 channels, R G B).
    Rgb,
    /// The disparity as a JET colour image (3 channels).
    DispJet,
    /// The disparity as grey (1 channel, bright = near).
    DispGray,
    /// The left colour image and the grey disparity (4 channels: R G B D).
    RgbDisp,
}

impl InputKind {
    pub const ALL: [InputKind; 4] = [
        InputKind::Rgb,
        InputKind::DispJet,
        InputKind::DispGray,
        InputKind::RgbDisp,
    ];

    /// The metadata value and file-name tag (`rgb`, `disp-jet`, `disp-gray`, `rgb-disp`).
    pub fn name(self) -> &'static str {
        match self {
            InputKind::Rgb => "rgb",
            InputKind::DispJet => "disp-jet",
            InputKind::DispGray => "disp-gray",
            InputKind::RgbDisp => "rgb-disp",
        }
    }

    pub fn from_name(s: &str) -> Option<InputKind> {
        InputKind::ALL.into_iter().find(|k| k.name() == s)
    }

    /// Number of input channels.
    pub fn channels(self) -> usize {
        match self {
            InputKind::Rgb | InputKind::DispJet => 3,
            InputKind::DispGray => 1,
            InputKind::RgbDisp => 4,
        }
    }

    /// Whether the input needs the stereo disparity (and so the right image).
    pub fn needs_disparity(self) -> bool {
        !matches!(self, InputKind::Rgb)
    }

    /// Whether the input holds the left colour image.
    pub fn needs_rgb(self) -> bool {
        matches!(self, InputKind::Rgb | InputKind::RgbDisp)
    }

    /// The model's input shape (NCHW).
    pub fn input_shape(self) -> [usize; 4] {
        [1, self.channels(), INPUT_SIDE, INPUT_SIDE]
    }
}

impl std::fmt::Display for InputKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// Why an image CNN could not be loaded or run.
#[derive(Debug, Error)]
pub enum CnnError {
    #[error(transparent)]
    Model(#[from] NnError),
    /// The model was not trained on this input (or does not say what it was trained on).
    #[error(
        "model {path} has {INPUT_METADATA_KEY} = {found:?}, but this pipeline feeds it {expected} \
         input (train it with models/train/pipelines.py, which writes the entry)"
    )]
    WrongInput {
        path: PathBuf,
        expected: InputKind,
        found: Option<String>,
    },
    /// The model runs but does not output a probability distribution.
    #[error(
        "model {path} does not output probabilities (got {values:?}); it must end with Softmax"
    )]
    NotProbabilities { path: PathBuf, values: Vec<f32> },
    #[error("left image is {}x{} but right image is {}x{}", left.0, left.1, right.0, right.1)]
    PairSize {
        left: (usize, usize),
        right: (usize, usize),
    },
    #[error("cannot make a CNN input from an empty {width}x{height} image")]
    Empty { width: usize, height: usize },
    /// An input the kind needs was not handed in.
    #[error("{kind} input needs {what}")]
    Missing { kind: InputKind, what: &'static str },
    #[error("the disparity map is {}x{}, the left image {}x{}", disp.0, disp.1, left.0, left.1)]
    DisparitySize {
        disp: (usize, usize),
        left: (usize, usize),
    },
    #[error("stereo: {0}")]
    Stereo(#[from] StereoError),
}

/// navcam's SGM on a colour pair at 1/[`STEREO_SCALE`] size, with its buffers.
pub struct DisparityStage {
    size: (usize, usize),
    matcher: StereoMatcher,
    gray: (Gray, Gray),
    small: (Gray, Gray),
    disp: FloatMap,
}

impl DisparityStage {
    /// A stage for `width` x `height` pairs (matched at half size, one thread).
    pub fn new(width: usize, height: usize) -> Result<DisparityStage, CnnError> {
        let (sw, sh) = (width / STEREO_SCALE, height / STEREO_SCALE);
        if sw == 0 || sh == 0 {
            return Err(CnnError::Empty { width, height });
        }
        Ok(DisparityStage {
            size: (width, height),
            matcher: StereoMatcher::new(sw, sh, MatcherConfig::new(Method::Sgm, DISPARITIES, 1))?,
            gray: (Gray::new(width, height), Gray::new(width, height)),
            small: (Gray::new(sw, sh), Gray::new(sw, sh)),
            disp: FloatMap::new(sw, sh),
        })
    }

    /// The frame size this stage was built for.
    pub fn size(&self) -> (usize, usize) {
        self.size
    }

    /// Disparities searched (the scale of [`InputMaker`]'s index).
    pub fn num_disp(&self) -> usize {
        self.matcher.num_disp()
    }

    /// The disparity of the pair (at the stereo size, in its pixels; `inf` = none).
    pub fn compute(&mut self, left: &Rgb, right: &Rgb) -> Result<&FloatMap, CnnError> {
        if left.size() != right.size() {
            return Err(CnnError::PairSize {
                left: left.size(),
                right: right.size(),
            });
        }
        if left.size() != self.size {
            return Err(StereoError::SizeMismatch {
                what: "left",
                got: left.size(),
                want: self.size,
            }
            .into());
        }
        rgb_to_gray(left, &mut self.gray.0);
        rgb_to_gray(right, &mut self.gray.1);
        let (w, h) = self.small.0.size();
        let region = (0, 0, w * STEREO_SCALE, h * STEREO_SCALE);
        resample_region_gray(&self.gray.0, region, &mut self.small.0);
        resample_region_gray(&self.gray.1, region, &mut self.small.1);
        self.matcher
            .compute(&self.small.0, &self.small.1, &mut self.disp)?;
        Ok(&self.disp)
    }
}

/// The 8-bit network input of one [`InputKind`], channel-major, with its buffers.
#[derive(Debug)]
pub struct InputMaker {
    kind: InputKind,
    /// `channels x 101 x 101`, channel-major.
    planes: Vec<u8>,
    rgb_box: Rgb,
    index: Gray,
    index_box: Gray,
}

impl InputMaker {
    pub fn new(kind: InputKind) -> InputMaker {
        InputMaker {
            kind,
            planes: vec![0; kind.channels() * PLANE],
            rgb_box: Rgb::new(INPUT_SIDE, INPUT_SIDE),
            index: Gray::new(INPUT_SIDE, INPUT_SIDE),
            index_box: Gray::new(INPUT_SIDE, INPUT_SIDE),
        }
    }

    pub fn kind(&self) -> InputKind {
        self.kind
    }

    /// The last input made (`channels x 101 x 101`, channel-major).
    pub fn planes(&self) -> &[u8] {
        &self.planes
    }

    /// Makes the input from the left image and / or the disparity (`disp` at any size with the
    /// left image's aspect, `num_disp` its range); those the kind does not use may be `None`.
    pub fn make(
        &mut self,
        left: Option<&Rgb>,
        disp: Option<(&FloatMap, usize)>,
    ) -> Result<&[u8], CnnError> {
        let kind = self.kind;
        let frame = match (left, disp) {
            (Some(l), _) => l.size(),
            (None, Some((d, _))) => (d.width() * STEREO_SCALE, d.height() * STEREO_SCALE),
            (None, None) => {
                return Err(CnnError::Missing {
                    kind,
                    what: "an image",
                });
            }
        };
        let (x0, y0, lw, lh) = letterbox(frame.0, frame.1, INPUT_SIDE);
        let mut next = 0;
        if kind.needs_rgb() {
            let left = left.ok_or(CnnError::Missing {
                kind,
                what: "the left image",
            })?;
            let (w, h) = left.size();
            if w == 0 || h == 0 {
                return Err(CnnError::Empty {
                    width: w,
                    height: h,
                });
            }
            self.rgb_box.reshape(lw, lh);
            resample_region_rgb(left, (0, 0, w, h), &mut self.rgb_box);
            for c in 0..3 {
                let plane = &mut self.planes[c * PLANE..(c + 1) * PLANE];
                plane.fill(0);
                for y in 0..lh {
                    let row = &mut plane[(y0 + y) * INPUT_SIDE + x0..][..lw];
                    for (d, s) in row.iter_mut().zip(self.rgb_box.row(y)) {
                        *d = s[c];
                    }
                }
            }
            next = 3;
        }
        if kind.needs_disparity() {
            let (d, num_disp) = disp.ok_or(CnnError::Missing {
                kind,
                what: "the disparity (a stereo pair)",
            })?;
            let (dw, dh) = d.size();
            if dw == 0 || dh == 0 {
                return Err(CnnError::Empty {
                    width: dw,
                    height: dh,
                });
            }
            if let Some(l) = left
                && (dw * STEREO_SCALE, dh * STEREO_SCALE) != l.size()
                && (dw, dh) != l.size()
            {
                return Err(CnnError::DisparitySize {
                    disp: (dw, dh),
                    left: l.size(),
                });
            }
            disparity_index(d, num_disp, &mut self.index);
            self.index_box.reshape(lw, lh);
            resample_region_gray(&self.index, (0, 0, dw, dh), &mut self.index_box);
            let jet = kind == InputKind::DispJet;
            for c in 0..if jet { 3 } else { 1 } {
                let plane = &mut self.planes[(next + c) * PLANE..(next + c + 1) * PLANE];
                plane.fill(if jet { ColorMap::Jet.color(0)[c] } else { 0 });
                for y in 0..lh {
                    let row = &mut plane[(y0 + y) * INPUT_SIDE + x0..][..lw];
                    for (o, &i) in row.iter_mut().zip(self.index_box.row(y)) {
                        *o = if jet { ColorMap::Jet.color(i)[c] } else { i };
                    }
                }
            }
        }
        Ok(&self.planes)
    }

    /// The last input as an image: the three colour planes as RGB (`rgb`, `disp-jet`), or the
    /// one grey plane (`disp-gray`); for `rgb-disp`, the colour part (its disparity plane is
    /// `disp-gray`'s).
    pub fn to_image(&self) -> InputImage {
        let p = &self.planes;
        match self.kind {
            InputKind::DispGray => InputImage::Gray(
                Gray::from_vec(INPUT_SIDE, INPUT_SIDE, p[..PLANE].to_vec())
                    .expect("plane has the input size"),
            ),
            _ => InputImage::Rgb(
                Rgb::from_vec(
                    INPUT_SIDE,
                    INPUT_SIDE,
                    (0..PLANE)
                        .map(|i| [p[i], p[PLANE + i], p[2 * PLANE + i]])
                        .collect(),
                )
                .expect("planes have the input size"),
            ),
        }
    }
}

/// An [`InputMaker`]'s input as a picture (`navcam cnn-inputs`).
pub enum InputImage {
    Rgb(Rgb),
    Gray(Gray),
}

/// `round(255 * d / num_disp)` per pixel, clamped to 0..=255; 0 where there is no disparity.
/// The index [`crate::stereo::colormap::render_disparity`] colours.
pub fn disparity_index(disp: &FloatMap, num_disp: usize, out: &mut Gray) {
    out.reshape(disp.width(), disp.height());
    let scale = 255.0 / (num_disp.max(1) as f32);
    for (o, &d) in out.data_mut().iter_mut().zip(disp.data()) {
        *o = if d.is_finite() && d >= 0.0 {
            (d * scale).round().clamp(0.0, 255.0) as u8
        } else {
            0
        };
    }
}

/// A direction CNN on an image input, loaded and optimised once.
#[derive(Debug)]
pub struct CnnClassifier {
    net: Net,
    kind: InputKind,
    scale: [f32; 256],
}

impl CnnClassifier {
    /// Loads the model at `path`: input `1 x C x 101 x 101` f32 for `kind`, output 1x4
    /// probabilities, metadata [`INPUT_METADATA_KEY`] = `kind`'s name; runs it once to check
    /// that it outputs probabilities.
    pub fn load(path: &Path, kind: InputKind) -> Result<CnnClassifier, CnnError> {
        let net = Net::load(path, &kind.input_shape(), &[1, NUM_CLASSES])?;
        let found = net.metadata(INPUT_METADATA_KEY);
        if found != Some(kind.name()) {
            return Err(CnnError::WrongInput {
                path: path.to_owned(),
                expected: kind,
                found: found.map(str::to_owned),
            });
        }
        let mut c = CnnClassifier {
            net,
            kind,
            scale: std::array::from_fn(|v| v as f32 / 255.0),
        };
        let p = c.classify_planes(&vec![128; kind.channels() * PLANE])?;
        let sum: f32 = p.iter().sum();
        if p.iter().any(|v| !v.is_finite() || *v < 0.0) || (sum - 1.0).abs() > 1e-3 {
            return Err(CnnError::NotProbabilities {
                path: path.to_owned(),
                values: p.to_vec(),
            });
        }
        Ok(c)
    }

    /// Classifies an input made by an [`InputMaker`] of this model's kind.
    pub fn classify_planes(&mut self, planes: &[u8]) -> Result<Probabilities, CnnError> {
        let input = self.net.input_mut();
        if planes.len() != input.len() {
            return Err(CnnError::Missing {
                kind: self.kind,
                what: "an input of its own channel count",
            });
        }
        for (d, &s) in input.iter_mut().zip(planes) {
            *d = self.scale[s as usize];
        }
        let out = self.net.run()?;
        let mut p = [0.0; NUM_CLASSES];
        p.copy_from_slice(out);
        Ok(p)
    }

    pub fn kind(&self) -> InputKind {
        self.kind
    }

    /// The optimised graph (for checks that an int8 model runs on int8 kernels).
    pub fn ops(&self) -> &[OpInfo] {
        self.net.ops()
    }

    pub fn path(&self) -> &Path {
        self.net.path()
    }
}

/// Stereo (when needed), input and CNN: a whole image pipeline on one pair.
pub struct CnnPipeline {
    classifier: CnnClassifier,
    maker: InputMaker,
    stereo: Option<DisparityStage>,
}

impl CnnPipeline {
    /// Loads the model for `kind`; the stereo stage is built for the first pair's size.
    pub fn load(path: &Path, kind: InputKind) -> Result<CnnPipeline, CnnError> {
        Ok(CnnPipeline {
            classifier: CnnClassifier::load(path, kind)?,
            maker: InputMaker::new(kind),
            stereo: None,
        })
    }

    pub fn kind(&self) -> InputKind {
        self.maker.kind()
    }

    /// Builds (or rebuilds, for another frame size) the stereo stage ahead of the first pair.
    pub fn prepare(&mut self, width: usize, height: usize) -> Result<(), CnnError> {
        if self.kind().needs_disparity()
            && self.stereo.as_ref().map(|s| s.size()) != Some((width, height))
        {
            self.stereo = Some(DisparityStage::new(width, height)?);
        }
        Ok(())
    }

    /// Makes the input for the pair (`right` only for the disparity kinds) into the maker's
    /// planes; no allocation once the stereo stage has been built for this size.
    pub fn make_input(&mut self, left: &Rgb, right: Option<&Rgb>) -> Result<&[u8], CnnError> {
        let kind = self.kind();
        if kind.needs_disparity() {
            let right = right.ok_or(CnnError::Missing {
                kind,
                what: "the right image",
            })?;
            self.prepare(left.width(), left.height())?;
            let stereo = self.stereo.as_mut().expect("prepared above");
            let n = stereo.num_disp();
            let disp = stereo.compute(left, right)?;
            self.maker.make(Some(left), Some((disp, n)))
        } else {
            self.maker.make(Some(left), None)
        }
    }

    /// Probabilities of Left, Straight, Right, Blocked for the pair.
    pub fn predict(&mut self, left: &Rgb, right: Option<&Rgb>) -> Result<Probabilities, CnnError> {
        self.make_input(left, right)?;
        self.classifier.classify_planes(self.maker.planes())
    }

    /// The last input made.
    pub fn maker(&self) -> &InputMaker {
        &self.maker
    }

    pub fn classifier(&mut self) -> &mut CnnClassifier {
        &mut self.classifier
    }

    /// The stereo stage (once a pair of the disparity kinds has been seen or prepared).
    pub fn stereo(&mut self) -> Option<&mut DisparityStage> {
        self.stereo.as_mut()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn kinds_round_trip_and_count_channels() {
        for k in InputKind::ALL {
            assert_eq!(InputKind::from_name(k.name()), Some(k));
            assert_eq!(k.input_shape()[1], k.channels());
        }
        assert_eq!(InputKind::RgbDisp.channels(), 4);
        assert!(InputKind::from_name("jet").is_none());
    }

    #[test]
    fn rgb_input_is_letterboxed_channel_major() {
        // 320x240: content 101x76 at row 12; a red left half, blue right half.
        let mut img = Rgb::new(320, 240);
        for y in 0..240 {
            for x in 0..320 {
                img.set(x, y, if x < 160 { [200, 0, 0] } else { [0, 0, 100] });
            }
        }
        let mut m = InputMaker::new(InputKind::Rgb);
        let p = m.make(Some(&img), None).unwrap().to_vec();
        let at = |c: usize, x: usize, y: usize| p[c * PLANE + y * INPUT_SIDE + x];
        assert_eq!(at(0, 10, 50), 200);
        assert_eq!(at(2, 10, 50), 0);
        assert_eq!(at(2, 90, 50), 100);
        assert_eq!(at(0, 90, 50), 0);
        // The first content row is the image; padding rows are 0 in every channel.
        assert_eq!(at(0, 10, 12), 200);
        for c in 0..3 {
            assert_eq!(at(c, 50, 5), 0);
            assert_eq!(at(c, 50, 95), 0);
        }
        assert!(matches!(m.make(None, None), Err(CnnError::Missing { .. })));
    }

    #[test]
    fn disparity_inputs_scale_and_colour() {
        // Half-size disparity of a 320x240 pair: 16 px everywhere except an invalid column.
        let mut d = FloatMap::filled(160, 120, 16.0);
        for y in 0..120 {
            d.set(0, y, f32::INFINITY);
        }
        let mut g = InputMaker::new(InputKind::DispGray);
        let p = g.make(None, Some((&d, 32))).unwrap().to_vec();
        assert_eq!(p.len(), PLANE);
        // round(255 * 16 / 32) = 128 inside, 0 on the padding.
        assert_eq!(p[50 * INPUT_SIDE + 50], 128);
        assert_eq!(p[3 * INPUT_SIDE + 50], 0);
        let mut j = InputMaker::new(InputKind::DispJet);
        let p = j.make(None, Some((&d, 32))).unwrap().to_vec();
        let jet = ColorMap::Jet.color(128);
        for c in 0..3 {
            assert_eq!(p[c * PLANE + 50 * INPUT_SIDE + 50], jet[c]);
            assert_eq!(
                p[c * PLANE + 3 * INPUT_SIDE + 50],
                ColorMap::Jet.color(0)[c]
            );
        }
        // RGB + disparity: colour planes then the grey plane.
        let img = Rgb::filled(320, 240, [10, 20, 30]);
        let mut b = InputMaker::new(InputKind::RgbDisp);
        let p = b.make(Some(&img), Some((&d, 32))).unwrap().to_vec();
        assert_eq!(p.len(), 4 * PLANE);
        let i = 50 * INPUT_SIDE + 50;
        assert_eq!(
            [p[i], p[PLANE + i], p[2 * PLANE + i], p[3 * PLANE + i]],
            [10, 20, 30, 128]
        );
        // A disparity map that does not belong to the image is refused.
        let wrong = FloatMap::filled(100, 100, 1.0);
        assert!(matches!(
            b.make(Some(&img), Some((&wrong, 32))),
            Err(CnnError::DisparitySize { .. })
        ));
        assert!(matches!(
            b.make(Some(&img), None),
            Err(CnnError::Missing { .. })
        ));
    }

    #[test]
    fn stereo_stage_checks_sizes() {
        let mut s = DisparityStage::new(256, 192).unwrap();
        let a = Rgb::new(256, 192);
        let b = Rgb::new(128, 192);
        assert!(matches!(s.compute(&a, &b), Err(CnnError::PairSize { .. })));
        let c = Rgb::new(128, 192);
        assert!(matches!(s.compute(&b, &c), Err(CnnError::Stereo(_))));
        assert_eq!(s.compute(&a, &a).unwrap().size(), (128, 96));
        assert!(matches!(
            DisparityStage::new(1, 1),
            Err(CnnError::Empty { .. })
        ));
    }
}
