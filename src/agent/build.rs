//! Building the agent's stages from the configuration: the rig (from the calibration, the
//! recorded session or the defaults), the rectifier, the models and the perceiver, and the
//! decider. Every load happens here, once, before the first frame; a missing or broken file
//! is a [`BuildError`] naming it.

use super::perceive::{FloorSegmenter, MaskSource, PerceiveError, Perceiver};
use crate::calib::{CalibError, Rectifier, RectifyOptions, StereoCalibration};
use crate::classify::fusion::{Fusion, FusionError, MaskSource as FusionMasks};
use crate::classify::{Classifier, ClassifyError};
use crate::config::Config;
use crate::decide::Decider;
use crate::rig::Rig;
use std::path::{Path, PathBuf};
use thiserror::Error;

/// Why the agent could not be built.
#[derive(Debug, Error)]
pub enum BuildError {
    #[error("calibration {path}: {source}")]
    Calibration { path: PathBuf, source: CalibError },
    #[error("classifier model {path}: {source}")]
    Classifier {
        path: PathBuf,
        source: ClassifyError,
    },
    #[error(
        "classifier model {0} does not exist (set [models] classifier in the config, or train \
         one: see models/README.md)"
    )]
    ClassifierMissing(PathBuf),
    #[error("segmenter model {path}: {reason}")]
    Segmenter { path: PathBuf, reason: String },
    #[error("agent.mask = \"segmenter\" but the segmenter model {0} does not exist")]
    SegmenterMissing(PathBuf),
    /// `agent.fuse_geometry`'s weights (the error names the file).
    #[error(transparent)]
    Fusion(#[from] FusionError),
    #[error("{0}")]
    Perceiver(#[from] PerceiveError),
    #[error("decide: {0}")]
    Decide(String),
}

/// Whether missing model files are an error (the robot) or tolerated (tools that can fall back
/// on stereo alone, such as `navcam eval` on a machine without models).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Models {
    Required,
    IfPresent,
}

/// Loads the classifier named by the config (`None` if absent and tolerated).
pub fn load_classifier(path: &Path, models: Models) -> Result<Option<Classifier>, BuildError> {
    let path = &crate::nn::locate(path);
    if !path.exists() {
        return match models {
            Models::Required => Err(BuildError::ClassifierMissing(path.to_path_buf())),
            Models::IfPresent => {
                log::warn!(
                    "classifier model {} not found: deciding on stereo alone",
                    path.display()
                );
                Ok(None)
            }
        };
    }
    Classifier::load(path)
        .map(Some)
        .map_err(|source| BuildError::Classifier {
            path: path.to_path_buf(),
            source,
        })
}

/// Loads the fusion weights for the segmenter's masks (`None` if the file is absent and that
/// is tolerated: the classifier's probabilities are then read as they are).
pub fn load_fusion(path: &Path, models: Models) -> Result<Option<Fusion>, BuildError> {
    let path = &crate::nn::locate(path);
    if !path.exists() && models == Models::IfPresent {
        log::warn!(
            "fusion weights {} not found: the classifier is read without the mask's geometry",
            path.display()
        );
        return Ok(None);
    }
    Ok(Some(Fusion::load(path, FusionMasks::Segmenter)?))
}

/// Loads the floor segmenter named by the config, if its file exists.
pub fn load_segmenter(path: &Path) -> Result<Option<Box<dyn FloorSegmenter>>, BuildError> {
    let path = &crate::nn::locate(path);
    if !path.exists() {
        return Ok(None);
    }
    crate::segment::Segmenter::load(path)
        .map(|s| Some(Box::new(s) as Box<dyn FloorSegmenter>))
        .map_err(|e| BuildError::Segmenter {
            path: path.to_path_buf(),
            reason: e.to_string(),
        })
}

impl FloorSegmenter for crate::segment::Segmenter {
    fn segment(
        &mut self,
        left: &crate::image::Rgb,
        mask: &mut crate::image::Gray,
    ) -> Result<(), String> {
        crate::segment::Segmenter::segment(self, left, mask).map_err(|e| e.to_string())
    }
}

/// The rectifier and rig of a calibrated camera pair delivering `size` frames.
pub fn calibrated_rig(
    cfg: &Config,
    size: (usize, usize),
) -> Result<Option<(Rectifier, Rig)>, BuildError> {
    let Some(path) = &cfg.agent.calibration else {
        return Ok(None);
    };
    let err = |source| BuildError::Calibration {
        path: path.clone(),
        source,
    };
    let calib = StereoCalibration::load(path).map_err(err)?;
    let rect = Rectifier::new(&calib, size, RectifyOptions::default()).map_err(err)?;
    let rig = rect
        .rig(cfg.agent.mount_height_m, cfg.agent.mount_pitch_deg)
        .map_err(err)?;
    Ok(Some((rect, rig)))
}

/// The perceiver and decider for frames of `rig`.
pub fn build(
    cfg: &Config,
    rig: &Rig,
    rectifier: Option<Rectifier>,
    models: Models,
) -> Result<(Perceiver, Decider), BuildError> {
    let classifier = load_classifier(&cfg.models.classifier, models)?;
    let segmenter = match cfg.agent.mask {
        MaskSource::Stereo => None,
        MaskSource::Segmenter | MaskSource::Fused => load_segmenter(&cfg.models.segmenter)?,
    };
    let mask = match (cfg.agent.mask, segmenter.is_some()) {
        (MaskSource::Segmenter, false) if models == Models::Required => {
            return Err(BuildError::SegmenterMissing(cfg.models.segmenter.clone()));
        }
        (MaskSource::Segmenter | MaskSource::Fused, false) => {
            log::warn!(
                "segmenter model {} not found: the classifier sees the stereo floor mask",
                cfg.models.segmenter.display()
            );
            MaskSource::Stereo
        }
        (m, _) => m,
    };
    let perceiver = Perceiver::with_stereo_scale(
        rig,
        cfg.stereo.pipeline(),
        cfg.stereo.scale,
        rectifier,
        segmenter,
        classifier,
        mask,
    )?;
    let mut perceiver = perceiver;
    if cfg.agent.fuse_geometry && perceiver.has_classifier() {
        if let Some(f) = load_fusion(&cfg.models.fusion, models)? {
            perceiver = perceiver.with_fusion(f);
        }
    }
    let decider = Decider::new(cfg.decide.clone())
        .map_err(BuildError::Decide)?
        .with_rig(perceiver.rig());
    Ok((perceiver, decider))
}
