//! Scoring a pipeline on labelled data, the way the thesis's chapter 5 did: accuracy, recall per
//! class and a confusion matrix (its figures 5.4 and 5.6).
//!
//! * [`dataset`] reads class folders (`DIR/{Left,Straight,Right[,Blocked]}/`) into [`Sample`]s.
//! * A [`Pipeline`] turns one sample into class probabilities. [`PipelineKind`] is the registry
//!   of the pipelines `navcam eval --pipeline NAME` can run; each later pipeline (segmentation,
//!   disparity CNN, the whole agent) is one more variant and one more struct.
//! * [`Confusion`] accumulates the results; [`Summary`] is the JSON line `navcam eval` ends with;
//!   [`render`] draws the matrix as an image.

pub mod dataset;
pub mod render;

pub use dataset::{Sample, read_class_folders};

use crate::classify::fusion::{Fusion, FusionError, MaskSource};
use crate::classify::geometry::{GeometryParams, MaskGeometry};
use crate::classify::polarity::MaskPolarity;
pub use crate::classify::prepare::MaskFormat;
use crate::classify::prepare::MaskPrep;
use crate::classify::{Classifier, ClassifyError, NUM_CLASSES, Probabilities, top_label};
use crate::image::Gray;
use crate::imageio::{ImageIoError, read_rgb};
use crate::nav::{FreeSpace, Label, LabelSet};
use crate::segment::{SegmentError, Segmenter};
use serde::Serialize;
use std::collections::BTreeMap;
use std::fmt;
use std::path::{Path, PathBuf};
use std::str::FromStr;
use thiserror::Error;

/// Why an evaluation could not run.
#[derive(Debug, Error)]
pub enum EvalError {
    #[error("{dir}: no class folder (Left, Straight, Right, Blocked) found{hint}")]
    NoClassFolders { dir: PathBuf, hint: String },
    #[error("{dir}: the class folders hold no samples")]
    NoSamples { dir: PathBuf },
    #[error("{dir}: {source}")]
    Io {
        dir: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("sample {id} ({label}) has no {what}, which pipeline {pipeline} needs{hint}")]
    MissingPart {
        id: String,
        label: Label,
        what: &'static str,
        pipeline: &'static str,
        /// What to do instead (empty when nothing better is known).
        hint: &'static str,
    },
    #[error(transparent)]
    Image(#[from] ImageIoError),
    #[error(transparent)]
    Classify(#[from] ClassifyError),
    #[error("building pipeline {pipeline}: {reason}")]
    Build {
        pipeline: &'static str,
        reason: String,
    },
    #[error("sample {id}: {reason}")]
    Sample { id: String, reason: String },
    #[error(transparent)]
    Segment(#[from] SegmentError),
    #[error("unknown pipeline {name:?} (available: {available})")]
    UnknownPipeline { name: String, available: String },
    #[error(transparent)]
    Cnn(#[from] crate::cnn::CnnError),
    #[error(transparent)]
    Fusion(#[from] FusionError),
}

/// Something that turns a labelled sample into class probabilities (order of [`Label::ALL`]).
pub trait Pipeline {
    /// The registry name (`--pipeline NAME`).
    fn name(&self) -> &'static str;
    /// Probabilities of Left, Straight, Right, Blocked for `sample`.
    fn predict(&mut self, sample: &Sample) -> Result<Probabilities, EvalError>;
    /// Why the last prediction was made, where the pipeline can say (`--verbose`).
    fn explain(&self) -> Option<String> {
        None
    }
}

/// The pipelines `navcam eval` can run.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PipelineKind {
    /// The whole agent (stereo + floor mask + classifier + decide) on each sample's stereo pair.
    Agent,
    /// The direction classifier on each sample's ground-truth floor mask (`*.floor.png`).
    MaskGt,
    /// The floor segmenter on the left image, then the classifier on its mask (the thesis's
    /// segmentation -> PanoNavi pipeline, monocular).
    Seg,
    /// The label rule on the free distances the ground-truth floor mask shows, no network
    /// ([`crate::classify::geometry`]).
    MaskGeom,
    /// The floor segmenter on the left image, then the label rule on its mask's geometry.
    SegGeom,
    /// The classifier and the geometry of the ground-truth mask, fused
    /// ([`crate::classify::fusion`]).
    MaskFused,
    /// The segmenter's mask of the left image through the classifier and the geometry, fused.
    SegFused,
    /// navcam's SGM disparity of the pair as a JET colour image -> CNN (thesis: depth maps).
    DispJet,
    /// The same disparity as a grey image -> CNN.
    DispGray,
    /// The left colour image -> the table-4.4-style CNN.
    Rgb,
    /// Left colour image and grey disparity -> a two-branch CNN fused before its FC layers.
    Branched,
    /// The left colour image -> pretrained EfficientNet-Lite0 layers + a small trained head.
    Transfer,
}

impl PipelineKind {
    /// Every pipeline, in the order `--help` lists them.
    pub const ALL: [PipelineKind; 12] = [
        PipelineKind::Agent,
        PipelineKind::MaskGt,
        PipelineKind::Seg,
        PipelineKind::MaskGeom,
        PipelineKind::SegGeom,
        PipelineKind::MaskFused,
        PipelineKind::SegFused,
        PipelineKind::DispJet,
        PipelineKind::DispGray,
        PipelineKind::Rgb,
        PipelineKind::Branched,
        PipelineKind::Transfer,
    ];

    pub fn name(self) -> &'static str {
        match self {
            PipelineKind::Agent => "agent",
            PipelineKind::MaskGt => "mask-gt",
            PipelineKind::Seg => "seg",
            PipelineKind::MaskGeom => "mask-geom",
            PipelineKind::SegGeom => "seg-geom",
            PipelineKind::MaskFused => "mask-fused",
            PipelineKind::SegFused => "seg-fused",
            PipelineKind::DispJet => "disp-jet",
            PipelineKind::DispGray => "disp-gray",
            PipelineKind::Rgb => "rgb",
            PipelineKind::Branched => "branched",
            PipelineKind::Transfer => "transfer",
        }
    }

    /// The input of an image-CNN pipeline ([`crate::cnn`]); `None` for the mask pipelines.
    pub fn cnn_input(self) -> Option<crate::cnn::InputKind> {
        use crate::cnn::InputKind;
        match self {
            PipelineKind::Agent
            | PipelineKind::MaskGt
            | PipelineKind::Seg
            | PipelineKind::MaskGeom
            | PipelineKind::SegGeom
            | PipelineKind::MaskFused
            | PipelineKind::SegFused => None,
            PipelineKind::DispJet => Some(InputKind::DispJet),
            PipelineKind::DispGray => Some(InputKind::DispGray),
            PipelineKind::Rgb | PipelineKind::Transfer => Some(InputKind::Rgb),
            PipelineKind::Branched => Some(InputKind::RgbDisp),
        }
    }

    /// Whether the pipeline reads a floor mask (ground truth or the segmenter's), and so a
    /// [`crate::classify::layout::MaskLayout`].
    pub fn reads_masks(self) -> bool {
        !matches!(self, PipelineKind::Agent) && self.cnn_input().is_none()
    }

    /// Whether the pipeline reads the ground-truth floor masks (`mask-gt`, `mask-geom`,
    /// `mask-fused`), and so a [`MaskPolarity`].
    pub fn reads_gt_masks(self) -> bool {
        matches!(
            self,
            PipelineKind::MaskGt | PipelineKind::MaskGeom | PipelineKind::MaskFused
        )
    }

    /// The committed model an image-CNN pipeline runs by default (`models/cnn_NAME_int8.onnx`).
    pub fn default_cnn_model(self) -> Option<PathBuf> {
        self.cnn_input().map(|_| {
            PathBuf::from(format!(
                "models/cnn_{}_int8.onnx",
                self.name().replace('-', "_")
            ))
        })
    }

    pub fn describe(self) -> &'static str {
        match self {
            PipelineKind::Agent => {
                "the agent's decision on the stereo pair (*.left.png + *.right.png)"
            }
            PipelineKind::MaskGt => "the classifier on the ground-truth floor mask (*.floor.png)",
            PipelineKind::Seg => {
                "the floor segmenter on the left image (*.left.png), then the classifier on its mask"
            }
            PipelineKind::MaskGeom => {
                "the label rule on the free distances the ground-truth floor mask shows (no network)"
            }
            PipelineKind::SegGeom => {
                "the floor segmenter on the left image, then the label rule on its mask's geometry"
            }
            PipelineKind::MaskFused => {
                "the classifier and the geometry of the ground-truth floor mask (*.floor.png), fused"
            }
            PipelineKind::SegFused => {
                "the floor segmenter on the left image, then the classifier and the geometry of its mask, fused"
            }
            PipelineKind::DispJet => {
                "a CNN on navcam's SGM disparity of the pair (*.left.png + *.right.png) as a JET image"
            }
            PipelineKind::DispGray => {
                "a CNN on navcam's SGM disparity of the pair (*.left.png + *.right.png) as grey"
            }
            PipelineKind::Rgb => "a table-4.4-style CNN on the left colour image (*.left.png)",
            PipelineKind::Branched => {
                "a two-branch CNN on the left colour image and the pair's grey SGM disparity"
            }
            PipelineKind::Transfer => {
                "pretrained EfficientNet-Lite0 layers + a trained head on the left colour image"
            }
        }
    }

    fn available() -> String {
        PipelineKind::ALL.map(|k| k.name()).join(", ")
    }
}

impl fmt::Display for PipelineKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for PipelineKind {
    type Err = EvalError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        PipelineKind::ALL
            .into_iter()
            .find(|k| k.name() == s)
            .ok_or_else(|| EvalError::UnknownPipeline {
                name: s.to_owned(),
                available: PipelineKind::available(),
            })
    }
}

/// What the pipelines are built from.
#[derive(Clone, Debug)]
pub struct PipelineConfig {
    /// The direction classifier's ONNX model.
    pub classifier_model: PathBuf,
    /// The agent's configuration (the `agent` pipeline; its classifier is `classifier_model`,
    /// its segmenter `segmenter_model`).
    pub agent: crate::config::Config,
    /// The floor segmenter's ONNX model.
    pub segmenter_model: PathBuf,
    /// The image CNN's model for the CNN pipelines (default
    /// [`PipelineKind::default_cnn_model`]).
    pub cnn_model: Option<PathBuf>,
    /// The fusion weights of `mask-fused` / `seg-fused`.
    pub fusion: PathBuf,
    /// How the mask and segmenter pipelines read their masks.
    pub masks: MaskFormat,
}

impl Default for PipelineConfig {
    fn default() -> Self {
        PipelineConfig {
            classifier_model: PathBuf::from(crate::classify::DEFAULT_MODEL),
            agent: crate::config::Config::default(),
            segmenter_model: PathBuf::from(crate::segment::DEFAULT_MODEL),
            cnn_model: None,
            fusion: PathBuf::from(crate::classify::fusion::DEFAULT_FUSION),
            masks: MaskFormat::default(),
        }
    }
}

/// Builds the pipeline `kind` (loading and optimising its models once).
pub fn build(kind: PipelineKind, config: &PipelineConfig) -> Result<Box<dyn Pipeline>, EvalError> {
    Ok(match kind {
        PipelineKind::Agent => {
            use crate::agent::build::{Models, build};
            let mut cfg = config.agent.clone();
            cfg.models.classifier = config.classifier_model.clone();
            cfg.models.segmenter = config.segmenter_model.clone();
            // The data's camera (`--camera`): the agent's stereo and geometry use it; its
            // classifier reads its masks as they are (redrawing them for the product's camera
            // scored better open loop but collided more in closed loop: models/README.md).
            let rig = config
                .masks
                .camera
                .rig(320, 240)
                .scaled_to(cfg.capture.out_width, cfg.capture.out_height);
            let (perceiver, decider) =
                build(&cfg, &rig, None, Models::IfPresent).map_err(|e| EvalError::Build {
                    pipeline: "agent",
                    reason: e.to_string(),
                })?;
            Box::new(crate::agent::policy::AgentPipeline::new(perceiver, decider))
        }
        PipelineKind::MaskGt => {
            Box::new(Network::new(None, &config.classifier_model, config.masks)?)
        }
        PipelineKind::Seg => Box::new(Network::new(
            Some(Segmenter::load(&config.segmenter_model)?),
            &config.classifier_model,
            config.masks,
        )?),
        PipelineKind::MaskGeom => Box::new(Geom::new(None, config.masks)),
        PipelineKind::SegGeom => Box::new(Geom::new(
            Some(Segmenter::load(&config.segmenter_model)?),
            config.masks,
        )),
        PipelineKind::MaskFused => Box::new(Fused::new(None, config)?),
        PipelineKind::SegFused => Box::new(Fused::new(
            Some(Segmenter::load(&config.segmenter_model)?),
            config,
        )?),
        PipelineKind::DispJet
        | PipelineKind::DispGray
        | PipelineKind::Rgb
        | PipelineKind::Branched
        | PipelineKind::Transfer => {
            let model = config
                .cnn_model
                .clone()
                .or_else(|| kind.default_cnn_model())
                .expect("CNN pipelines have a default model");
            Box::new(ImageCnn::new(kind, &model)?)
        }
    })
}

/// The image-CNN pipelines (`disp-jet`, `disp-gray`, `rgb`, `branched`, `transfer`): the left
/// image, and for the disparity kinds the right one, through [`crate::cnn::CnnPipeline`].
pub struct ImageCnn {
    kind: PipelineKind,
    cnn: crate::cnn::CnnPipeline,
}

impl ImageCnn {
    /// Loads the model for the pipeline `kind` (one with [`PipelineKind::cnn_input`]).
    pub fn new(kind: PipelineKind, model: &Path) -> Result<ImageCnn, EvalError> {
        let input = kind.cnn_input().ok_or_else(|| EvalError::Build {
            pipeline: kind.name(),
            reason: "not an image-CNN pipeline".into(),
        })?;
        Ok(ImageCnn {
            kind,
            cnn: crate::cnn::CnnPipeline::load(model, input)?,
        })
    }

    /// The stereo, input and model stages.
    pub fn cnn(&mut self) -> &mut crate::cnn::CnnPipeline {
        &mut self.cnn
    }
}

impl Pipeline for ImageCnn {
    fn name(&self) -> &'static str {
        self.kind.name()
    }

    fn predict(&mut self, sample: &Sample) -> Result<Probabilities, EvalError> {
        let pipeline = self.kind.name();
        let missing = |what| EvalError::missing(sample, what, pipeline);
        let stereo = self.cnn.kind().needs_disparity();
        // A plain image stands for the left image of the monocular networks; a pair needs both.
        let left = if stereo {
            sample.left.as_ref()
        } else {
            sample.left_image()
        };
        let left = read_rgb(left.ok_or_else(|| missing("left image (*.left.png)"))?)?;
        let right = if stereo {
            Some(read_rgb(
                sample
                    .right
                    .as_ref()
                    .ok_or_else(|| missing("right image (*.right.png)"))?,
            )?)
        } else {
            None
        };
        self.cnn
            .predict(&left, right.as_ref())
            .map_err(|e| match e {
                crate::cnn::CnnError::PairSize { .. }
                | crate::cnn::CnnError::DisparitySize { .. } => EvalError::Sample {
                    id: sample.id.clone(),
                    reason: e.to_string(),
                },
                e => e.into(),
            })
    }
}

impl EvalError {
    /// `sample` lacks `what`, which `pipeline` needs; a sample made of one plain image gets a
    /// hint at the pipelines that read plain images.
    pub fn missing(sample: &Sample, what: &'static str, pipeline: &'static str) -> EvalError {
        EvalError::MissingPart {
            id: sample.id.clone(),
            label: sample.label,
            what,
            pipeline,
            hint: if sample.image.is_some() {
                " (it is a plain image: use --pipeline mask-gt for floor masks, or seg, rgb or \
                 transfer for photographs; leave --pipeline out to choose by the data)"
            } else {
                ""
            },
        }
    }
}

/// `mask-gt` (the ground-truth mask) and `seg` (the segmenter's mask of the left image): the
/// classifier alone on the mask.
pub struct Network {
    masks: MaskReader,
    classifier: Classifier,
}

impl Network {
    /// `mask-gt` without a segmenter, `seg` with one (loaded by the caller first, so a missing
    /// classifier is reported after the segmenter has been checked); masks read as `format`.
    pub fn new(
        segmenter: Option<Segmenter>,
        classifier: &Path,
        format: MaskFormat,
    ) -> Result<Network, EvalError> {
        Ok(Network {
            masks: MaskReader::new(segmenter, format),
            classifier: Classifier::load(classifier)?,
        })
    }
}

impl Pipeline for Network {
    fn name(&self) -> &'static str {
        match self.masks.segmenter {
            Some(_) => PipelineKind::Seg.name(),
            None => PipelineKind::MaskGt.name(),
        }
    }

    fn predict(&mut self, sample: &Sample) -> Result<Probabilities, EvalError> {
        let name = self.name();
        let mask = self.masks.read(sample, name)?;
        Ok(self.classifier.classify(mask)?)
    }
}

/// `mask-geom` (the ground-truth mask) and `seg-geom` (the segmenter's mask of the left image):
/// the label rule on the free distances the mask shows ([`MaskGeometry`], the product's rig
/// scaled to the mask). The probabilities are the rule's label with certainty.
pub struct Geom {
    masks: MaskReader,
    geometry: MaskGeometry,
    free: FreeSpace,
}

impl Geom {
    /// `mask-geom` without a segmenter, `seg-geom` with one; masks read as `format`.
    pub fn new(segmenter: Option<Segmenter>, format: MaskFormat) -> Geom {
        Geom {
            masks: MaskReader::new(segmenter, format),
            geometry: product_geometry(),
            free: [0.0; 7],
        }
    }
}

impl Pipeline for Geom {
    fn name(&self) -> &'static str {
        match self.masks.segmenter {
            Some(_) => PipelineKind::SegGeom.name(),
            None => PipelineKind::MaskGeom.name(),
        }
    }

    fn predict(&mut self, sample: &Sample) -> Result<Probabilities, EvalError> {
        let name = self.name();
        let mask = self.masks.read(sample, name)?;
        let (label, free) = self.geometry.classify(mask);
        self.free = free;
        let mut p = [0.0; NUM_CLASSES];
        p[label.index()] = 1.0;
        Ok(p)
    }

    fn explain(&self) -> Option<String> {
        Some(free_text(&self.free))
    }
}

/// `mask-fused` (the ground-truth mask) and `seg-fused` (the segmenter's mask of the left
/// image): the classifier's probabilities and the mask's geometry ([`MaskGeometry`]) through the
/// fusion weights fitted for that mask source ([`Fusion`]).
pub struct Fused {
    masks: MaskReader,
    classifier: Classifier,
    geometry: MaskGeometry,
    fusion: Fusion,
    /// The last sample's network probabilities, free distances and geometry label.
    last: (Probabilities, FreeSpace, Label),
}

impl Fused {
    /// `mask-fused` without a segmenter, `seg-fused` with one; the classifier and the fusion
    /// weights come from `config`.
    pub fn new(segmenter: Option<Segmenter>, config: &PipelineConfig) -> Result<Fused, EvalError> {
        let source = match segmenter {
            Some(_) => MaskSource::Segmenter,
            None => MaskSource::GroundTruth,
        };
        Ok(Fused {
            masks: MaskReader::new(segmenter, config.masks),
            classifier: Classifier::load(&config.classifier_model)?,
            geometry: product_geometry(),
            fusion: Fusion::load(&crate::nn::locate(&config.fusion), source)?,
            last: ([0.0; NUM_CLASSES], [0.0; 7], Label::Blocked),
        })
    }
}

impl Pipeline for Fused {
    fn name(&self) -> &'static str {
        match self.masks.segmenter {
            Some(_) => PipelineKind::SegFused.name(),
            None => PipelineKind::MaskFused.name(),
        }
    }

    fn predict(&mut self, sample: &Sample) -> Result<Probabilities, EvalError> {
        let name = self.name();
        let mask = self.masks.read(sample, name)?;
        let p = self.classifier.classify(mask)?;
        let (label, free) = self.geometry.classify(mask);
        self.last = (p, free, label);
        Ok(self.fusion.fuse(&p, &free, label))
    }

    fn explain(&self) -> Option<String> {
        let (p, f, label) = &self.last;
        Some(format!(
            "network {p:.3?} ({}), geometry {label}, {}",
            top_label(p),
            free_text(f)
        ))
    }
}

/// The mask geometry of the product's rig, as the geometry pipelines read masks.
fn product_geometry() -> MaskGeometry {
    MaskGeometry::new(&crate::rig::Rig::default(), GeometryParams::default())
}

/// Free distances as `--verbose` prints them: `f(-30..30 deg) = [a, b, ...] m`.
fn free_text(free: &FreeSpace) -> String {
    let f: Vec<String> = free.iter().map(|v| format!("{v:.2}")).collect();
    format!("f(-30..30 deg) = [{}] m", f.join(", "))
}

/// Where the mask and segmenter pipelines get their masks: the ground-truth mask, or with a
/// segmenter its mask of the left image, either brought to the product's frame by
/// [`MaskPrep`].
struct MaskReader {
    segmenter: Option<Segmenter>,
    prep: MaskPrep,
    mask: Gray,
}

impl MaskReader {
    fn new(segmenter: Option<Segmenter>, format: MaskFormat) -> MaskReader {
        MaskReader {
            segmenter,
            prep: MaskPrep::new(format),
            mask: Gray::default(),
        }
    }

    /// `sample`'s mask for `pipeline`, as the whole frame.
    fn read(&mut self, sample: &Sample, pipeline: &'static str) -> Result<&Gray, EvalError> {
        match self.segmenter.as_mut() {
            Some(seg) => {
                let path = sample.left_image().ok_or_else(|| {
                    EvalError::missing(sample, "left image (*.left.png)", pipeline)
                })?;
                let rgb = read_rgb(path)?;
                seg.segment(self.prep.photograph(&rgb), &mut self.mask)?;
                Ok(self.prep.segmented(&self.mask))
            }
            None => {
                self.mask = read_mask(sample, pipeline)?;
                Ok(self.prep.ground_truth(&mut self.mask).0)
            }
        }
    }
}

/// Resolves `floor` once for a data set: `Auto` by the majority of up to `max` ground-truth
/// masks spread evenly over `samples` ([`MaskPolarity::vote`]), so every mask of the set is read
/// the same way. Returns the polarity, the masks that voted for it and the masks read (the
/// explicit polarities read none).
pub fn vote_polarity(
    samples: &[Sample],
    floor: MaskPolarity,
    max: usize,
    pipeline: &'static str,
) -> Result<(MaskPolarity, usize, usize), EvalError> {
    if floor != MaskPolarity::Auto {
        return Ok((floor, 0, 0));
    }
    let n = samples.len().min(max);
    let mut masks = Vec::with_capacity(n);
    for i in 0..n {
        masks.push(read_mask(&samples[i * samples.len() / n], pipeline)?);
    }
    Ok(floor.vote(&masks))
}

/// `sample`'s ground-truth floor mask (`*.floor.png`, or a plain image that is a mask), for
/// `pipeline`.
fn read_mask(sample: &Sample, pipeline: &'static str) -> Result<Gray, EvalError> {
    let path = sample
        .mask_image()
        .ok_or_else(|| EvalError::missing(sample, "floor mask (*.floor.png)", pipeline))?;
    let mask = crate::imageio::read_mask(path)?;
    if sample.floor.is_none() && !dataset::is_mask(&mask) {
        return Err(EvalError::Sample {
            id: sample.id.clone(),
            reason: format!(
                "{} is not a floor mask (under 95 % of its pixels are black or white), \
                 which pipeline {pipeline} needs; for photographs use --pipeline seg",
                path.display()
            ),
        });
    }
    Ok(mask)
}

/// A confusion matrix: `counts[true][predicted]`, classes in the order of [`Label::ALL`].
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct Confusion {
    pub counts: [[u64; NUM_CLASSES]; NUM_CLASSES],
}

impl Confusion {
    pub fn add(&mut self, truth: Label, predicted: Label) {
        self.counts[truth.index()][predicted.index()] += 1;
    }

    /// Number of samples.
    pub fn n(&self) -> u64 {
        self.counts.iter().flatten().sum()
    }

    /// Number of samples of true class `l`.
    pub fn support(&self, l: Label) -> u64 {
        self.counts[l.index()].iter().sum()
    }

    /// Fraction of correct predictions (`None` without samples).
    pub fn accuracy(&self) -> Option<f64> {
        let n = self.n();
        (n > 0).then(|| (0..NUM_CLASSES).map(|i| self.counts[i][i]).sum::<u64>() as f64 / n as f64)
    }

    /// Recall of class `l`: the fraction of its samples predicted as `l` (`None` without any).
    pub fn recall(&self, l: Label) -> Option<f64> {
        let s = self.support(l);
        (s > 0).then(|| self.counts[l.index()][l.index()] as f64 / s as f64)
    }

    /// The classes that occur as truth or as prediction, in [`Label::ALL`] order.
    pub fn classes_present(&self) -> Vec<Label> {
        Label::ALL
            .into_iter()
            .filter(|l| {
                let i = l.index();
                self.support(*l) > 0 || (0..NUM_CLASSES).any(|t| self.counts[t][i] > 0)
            })
            .collect()
    }

    /// The matrix as text, rows = truth, columns = prediction.
    pub fn to_table(&self) -> String {
        let classes = self.classes_present();
        let mut s = format!("{:>10} |", "true\\pred");
        for c in &classes {
            s += &format!(" {:>8}", c.name());
        }
        s += "\n";
        s += &"-".repeat(12 + 9 * classes.len());
        s += "\n";
        for t in &classes {
            s += &format!("{:>10} |", t.name());
            for p in &classes {
                s += &format!(" {:>8}", self.counts[t.index()][p.index()]);
            }
            s += "\n";
        }
        s
    }
}

/// The figures `navcam eval` prints as its last line.
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct Summary {
    pub pipeline: String,
    pub n: u64,
    /// Fraction of correct predictions.
    pub accuracy: Option<f64>,
    /// Recall per class name (`null` for a class without samples).
    pub per_class_recall: BTreeMap<String, Option<f64>>,
    /// `confusion[true][predicted]`, classes in the order of `labels`.
    pub confusion: [[u64; NUM_CLASSES]; NUM_CLASSES],
    pub labels: [&'static str; NUM_CLASSES],
    /// The [`crate::classify::layout::MaskLayout`] asked for, for the pipelines that read masks or photographs.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub layout: Option<&'static str>,
    /// The classes predicted and scored (`all`, or e.g. `Left,Straight,Right`).
    pub classes: String,
    /// The data's camera (`height=M,pitch=DEG,hfov=DEG`) when it is not the product's, for
    /// the pipelines that read masks or photographs.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub camera: Option<String>,
    /// The `--speckle` area the ground-truth masks were despeckled with, for the pipelines
    /// that read them.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub speckle: Option<usize>,
    /// The value the ground-truth masks were read with as floor (`white` / `black`), for the
    /// pipelines that read them.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub floor: Option<&'static str>,
}

impl Summary {
    pub fn new(pipeline: &str, c: &Confusion) -> Summary {
        Summary {
            pipeline: pipeline.to_owned(),
            n: c.n(),
            accuracy: c.accuracy(),
            per_class_recall: Label::ALL
                .into_iter()
                .map(|l| (l.name().to_owned(), c.recall(l)))
                .collect(),
            confusion: c.counts,
            labels: Label::ALL.map(|l| l.name()),
            layout: None,
            floor: None,
            classes: LabelSet::ALL.to_string(),
            camera: None,
            speckle: None,
        }
    }
}

/// The classes a data set is scored on when not told: all four if any sample is Blocked, else
/// Left, Straight and Right (the thesis's data, which has no Blocked).
pub fn classes_of(samples: &[Sample]) -> LabelSet {
    if samples.iter().any(|s| s.label == Label::Blocked) {
        LabelSet::ALL
    } else {
        LabelSet::DIRECTIONS
    }
}

/// Runs `pipeline` on every sample, predicting the most probable of `classes`
/// ([`LabelSet::top`]: a hard decision outside them, the agent's Stop, stays as it is);
/// `on_sample` sees each prediction (for progress or logs). A sample labelled outside `classes`
/// is an error.
pub fn evaluate(
    pipeline: &mut dyn Pipeline,
    samples: &[Sample],
    classes: LabelSet,
    mut on_sample: impl FnMut(&Sample, &Probabilities, Label, Option<String>),
) -> Result<Confusion, EvalError> {
    if let Some(s) = samples.iter().find(|s| !classes.contains(s.label)) {
        return Err(EvalError::Sample {
            id: s.id.clone(),
            reason: format!(
                "it is labelled {}, which is not among the classes scored ({classes})",
                s.label
            ),
        });
    }
    let mut c = Confusion::default();
    for s in samples {
        let p = pipeline.predict(s)?;
        let predicted = classes.top(&p);
        c.add(s.label, predicted);
        on_sample(s, &p, predicted, pipeline.explain());
    }
    Ok(c)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn metrics_follow_the_matrix() {
        let mut c = Confusion::default();
        // 3 Left (2 right), 2 Straight (1 right), 1 Right (wrong as Left).
        c.add(Label::Left, Label::Left);
        c.add(Label::Left, Label::Left);
        c.add(Label::Left, Label::Straight);
        c.add(Label::Straight, Label::Straight);
        c.add(Label::Straight, Label::Right);
        c.add(Label::Right, Label::Left);
        assert_eq!(c.n(), 6);
        assert!((c.accuracy().unwrap() - 3.0 / 6.0).abs() < 1e-12);
        assert!((c.recall(Label::Left).unwrap() - 2.0 / 3.0).abs() < 1e-12);
        assert_eq!(c.recall(Label::Right), Some(0.0));
        assert_eq!(c.recall(Label::Blocked), None);
        assert_eq!(
            c.classes_present(),
            vec![Label::Left, Label::Straight, Label::Right]
        );
        let s = Summary::new("mask-gt", &c);
        let json = serde_json::to_value(&s).unwrap();
        assert_eq!(json["n"], 6);
        assert_eq!(json["confusion"][0][1], 1);
        assert!(json["per_class_recall"]["Blocked"].is_null());
        assert!(c.to_table().contains("Straight"));
    }

    #[test]
    fn pipelines_parse_by_name() {
        assert_eq!(
            "mask-gt".parse::<PipelineKind>().unwrap(),
            PipelineKind::MaskGt
        );
        assert_eq!("seg".parse::<PipelineKind>().unwrap(), PipelineKind::Seg);
        let err = "segnet".parse::<PipelineKind>().unwrap_err().to_string();
        assert!(err.contains("segnet") && err.contains("mask-gt"), "{err}");
    }

    /// A pipeline that answers each sample with the probabilities its id names.
    struct Table(Vec<(&'static str, Probabilities)>);

    impl Pipeline for Table {
        fn name(&self) -> &'static str {
            "table"
        }
        fn predict(&mut self, sample: &Sample) -> Result<Probabilities, EvalError> {
            Ok(self.0.iter().find(|(id, _)| *id == sample.id).unwrap().1)
        }
    }

    #[test]
    fn evaluate_predicts_the_most_probable_of_the_classes_scored() {
        let mut table = Table(vec![
            ("tie", [0.25; 4]),
            ("blocked-first", [0.1, 0.3, 0.2, 0.4]),
            ("stop", [0.0, 0.0, 0.0, 1.0]),
        ]);
        let samples = [
            Sample::new("tie", Label::Straight),
            Sample::new("blocked-first", Label::Straight),
            Sample::new("stop", Label::Right),
        ];
        assert_eq!(classes_of(&samples), LabelSet::DIRECTIONS);
        let mut seen = Vec::new();
        let c = evaluate(&mut table, &samples, LabelSet::ALL, |_, _, l, _| {
            seen.push(l)
        })
        .unwrap();
        // Ties go to the earlier class.
        assert_eq!(seen, [Label::Left, Label::Blocked, Label::Blocked]);
        assert_eq!(c.counts[Label::Straight.index()][Label::Blocked.index()], 1);
        seen.clear();
        let c = evaluate(&mut table, &samples, LabelSet::DIRECTIONS, |_, _, l, _| {
            seen.push(l)
        })
        .unwrap();
        // Blocked is not scored: the next best class; a hard Stop stays a Stop.
        assert_eq!(seen, [Label::Left, Label::Straight, Label::Blocked]);
        assert_eq!(c.accuracy(), Some(1.0 / 3.0));
        // A sample labelled outside the classes is refused by name.
        let blocked = [Sample::new("stop", Label::Blocked)];
        assert_eq!(classes_of(&blocked), LabelSet::ALL);
        let err = evaluate(&mut table, &blocked, LabelSet::DIRECTIONS, |_, _, _, _| {})
            .unwrap_err()
            .to_string();
        assert!(err.contains("stop") && err.contains("Blocked"), "{err}");
    }
}
