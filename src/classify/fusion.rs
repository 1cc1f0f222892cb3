//! Network + geometry: one label from the classifier's probabilities and the free distances the
//! same mask shows ([`super::geometry`]).
//!
//! The two fail on different samples (`models/README.md`, "Network + geometry"): the network
//! near the 1.0 / 1.5 m thresholds, the geometry where an obstacle stands in the blind zone or
//! a mask is ragged. A multinomial logistic regression over fifteen features decides between
//! them:
//!
//! * the log of each network probability (clamped at 1e-4), 4;
//! * the seven free distances (m, capped at [`crate::nav::FREE_CAP_M`]), 7;
//! * the geometry's label one-hot, 4.
//!
//! The weights are fitted by `models/train/fusion.py` on labelled simulator data the networks
//! never saw, per mask source (ground-truth masks, the segmenter's masks), and committed as
//! `models/fusion.json`. [`Fusion`] is plain arithmetic on fixed-size arrays: no allocation.

use crate::classify::{NUM_CLASSES, Probabilities};
use crate::nav::{FreeSpace, Label};
use serde::Deserialize;
use std::path::{Path, PathBuf};
use thiserror::Error;

/// Number of features (see the module doc).
pub const NUM_FEATURES: usize = NUM_CLASSES + 7 + NUM_CLASSES;
/// The committed weights, relative to the repository (and the install directory).
pub const DEFAULT_FUSION: &str = "models/fusion.json";
/// Smallest probability whose log is taken.
const MIN_PROB: f32 = 1e-4;

/// Which masks a set of weights was fitted on.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum MaskSource {
    /// Ground-truth floor masks (`navcam eval --pipeline mask-fused`).
    GroundTruth,
    /// The floor segmenter's masks (`seg-fused`).
    Segmenter,
}

impl MaskSource {
    /// The key of the weights in `models/fusion.json`.
    pub fn key(self) -> &'static str {
        match self {
            MaskSource::GroundTruth => "mask",
            MaskSource::Segmenter => "seg",
        }
    }
}

/// Why the fusion weights could not be loaded.
#[derive(Debug, Error)]
pub enum FusionError {
    #[error("cannot read fusion weights {path}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("fusion weights {path}: not valid JSON of the expected form")]
    Parse {
        path: PathBuf,
        #[source]
        source: serde_json::Error,
    },
    #[error("fusion weights {path}: no entry {key:?}")]
    MissingEntry { path: PathBuf, key: &'static str },
    #[error("fusion weights {path}, entry {key:?}: {what}")]
    Shape {
        path: PathBuf,
        key: &'static str,
        what: String,
    },
}

#[derive(Deserialize)]
struct Entry {
    /// `NUM_CLASSES` rows of `NUM_FEATURES` weights (classes in [`Label::ALL`] order).
    weights: Vec<Vec<f32>>,
    bias: Vec<f32>,
}

/// The fitted logistic regression (see the module doc).
#[derive(Clone, Debug, PartialEq)]
pub struct Fusion {
    weights: [[f32; NUM_FEATURES]; NUM_CLASSES],
    bias: [f32; NUM_CLASSES],
}

impl Fusion {
    /// Reads the weights for masks from `source` out of the JSON file `path` (an object keyed by
    /// [`MaskSource::key`]; other keys, such as provenance, are ignored).
    pub fn load(path: &Path, source: MaskSource) -> Result<Fusion, FusionError> {
        let text = std::fs::read_to_string(path).map_err(|e| FusionError::Io {
            path: path.to_owned(),
            source: e,
        })?;
        Fusion::parse(&text, source, path)
    }

    /// Parses the weights from JSON text (errors name the path `<text>`).
    pub fn from_json(text: &str, source: MaskSource) -> Result<Fusion, FusionError> {
        Fusion::parse(text, source, Path::new("<text>"))
    }

    /// Parses the weights from JSON text read from `path` (which errors name).
    fn parse(text: &str, source: MaskSource, path: &Path) -> Result<Fusion, FusionError> {
        let path = path.to_owned();
        let key = source.key();
        let mut all: serde_json::Map<String, serde_json::Value> = serde_json::from_str(text)
            .map_err(|e| FusionError::Parse {
                path: path.clone(),
                source: e,
            })?;
        let value = all.remove(key).ok_or_else(|| FusionError::MissingEntry {
            path: path.clone(),
            key,
        })?;
        let entry: Entry = serde_json::from_value(value).map_err(|e| FusionError::Parse {
            path: path.clone(),
            source: e,
        })?;
        let shape = |what: String| FusionError::Shape {
            path: path.clone(),
            key,
            what,
        };
        if entry.weights.len() != NUM_CLASSES || entry.bias.len() != NUM_CLASSES {
            return Err(shape(format!(
                "expected {NUM_CLASSES} rows of weights and {NUM_CLASSES} biases, got {} and {}",
                entry.weights.len(),
                entry.bias.len()
            )));
        }
        let mut f = Fusion {
            weights: [[0.0; NUM_FEATURES]; NUM_CLASSES],
            bias: [0.0; NUM_CLASSES],
        };
        for (c, row) in entry.weights.iter().enumerate() {
            if row.len() != NUM_FEATURES {
                return Err(shape(format!(
                    "row {c} has {} weights, expected {NUM_FEATURES}",
                    row.len()
                )));
            }
            f.weights[c].copy_from_slice(row);
        }
        f.bias.copy_from_slice(&entry.bias);
        if f.weights
            .iter()
            .flatten()
            .chain(&f.bias)
            .any(|v| !v.is_finite())
        {
            return Err(shape("a weight is not a finite number".into()));
        }
        Ok(f)
    }

    /// The feature vector of one mask (see the module doc).
    pub fn features(p: &Probabilities, free: &FreeSpace, geometry: Label) -> [f32; NUM_FEATURES] {
        let mut x = [0.0; NUM_FEATURES];
        for (xi, &pi) in x.iter_mut().zip(p) {
            *xi = pi.max(MIN_PROB).ln();
        }
        for (i, &fi) in free.iter().enumerate() {
            x[NUM_CLASSES + i] = fi.clamp(0.0, crate::nav::FREE_CAP_M as f32);
        }
        x[NUM_CLASSES + 7 + geometry.index()] = 1.0;
        x
    }

    /// The fused probabilities (softmax of the regression's scores).
    pub fn fuse(&self, p: &Probabilities, free: &FreeSpace, geometry: Label) -> Probabilities {
        let x = Fusion::features(p, free, geometry);
        let mut z = self.bias;
        for (zc, w) in z.iter_mut().zip(&self.weights) {
            *zc += w.iter().zip(&x).map(|(a, b)| a * b).sum::<f32>();
        }
        let top = z.iter().copied().fold(f32::NEG_INFINITY, f32::max);
        let mut out = [0.0; NUM_CLASSES];
        let mut sum = 0.0;
        for (o, &zc) in out.iter_mut().zip(&z) {
            *o = (zc - top).exp();
            sum += *o;
        }
        for o in &mut out {
            *o /= sum;
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::classify::top_label;

    /// Weights that read only the geometry's one-hot (weight 10), or only the network's logs.
    fn json(geometry_weight: f32, network_weight: f32) -> String {
        let rows: Vec<Vec<f32>> = (0..NUM_CLASSES)
            .map(|c| {
                let mut r = vec![0.0; NUM_FEATURES];
                r[c] = network_weight;
                r[NUM_CLASSES + 7 + c] = geometry_weight;
                r
            })
            .collect();
        serde_json::json!({"mask": {"weights": rows, "bias": [0.0, 0.0, 0.0, 0.0]}, "note": "test"})
            .to_string()
    }

    #[test]
    fn features_are_log_probabilities_capped_distances_and_the_geometry_label() {
        let x = Fusion::features(
            &[0.5, 0.0, 0.25, 0.25],
            &[0.5, 1.0, 3.0, -1.0, 2.0, 1.5, 0.83],
            Label::Right,
        );
        assert!((x[0] - 0.5f32.ln()).abs() < 1e-6);
        assert!(
            (x[1] - 1e-4f32.ln()).abs() < 1e-4,
            "zero is clamped: {}",
            x[1]
        );
        assert_eq!(&x[4..11], &[0.5, 1.0, 2.0, 0.0, 2.0, 1.5, 0.83]);
        assert_eq!(&x[11..15], &[0.0, 0.0, 1.0, 0.0]);
    }

    #[test]
    fn the_weights_decide_which_input_wins() {
        let p = [0.7, 0.2, 0.05, 0.05];
        let free = [2.0; 7];
        let geometry = Fusion::from_json(&json(10.0, 0.0), MaskSource::GroundTruth).unwrap();
        let fused = geometry.fuse(&p, &free, Label::Straight);
        assert_eq!(top_label(&fused), Label::Straight);
        assert!((fused.iter().sum::<f32>() - 1.0).abs() < 1e-5);
        let network = Fusion::from_json(&json(0.0, 1.0), MaskSource::GroundTruth).unwrap();
        let fused = network.fuse(&p, &free, Label::Straight);
        // Weight 1 on the log probabilities gives back the network's own distribution.
        for (a, b) in fused.iter().zip(&p) {
            assert!((a - b).abs() < 1e-5, "{fused:?}");
        }
    }

    #[test]
    fn bad_weights_are_refused_by_name() {
        let err = Fusion::from_json(&json(1.0, 1.0), MaskSource::Segmenter).unwrap_err();
        assert!(err.to_string().contains("no entry \"seg\""), "{err}");
        let err = Fusion::from_json("{\"mask\": 3}", MaskSource::GroundTruth).unwrap_err();
        assert!(err.to_string().contains("not valid JSON"), "{err}");
        let rows = [vec![0.0; 15], vec![0.0; 15], vec![0.0; 15], vec![0.0; 14]];
        let short = serde_json::json!({"mask": {"weights": rows, "bias": [0.0, 0.0, 0.0, 0.0]}});
        let err = Fusion::from_json(&short.to_string(), MaskSource::GroundTruth).unwrap_err();
        assert!(err.to_string().contains("row 3 has 14 weights"), "{err}");
        let err = Fusion::from_json(
            "{\"mask\": {\"weights\": [], \"bias\": []}}",
            MaskSource::GroundTruth,
        )
        .unwrap_err();
        assert!(err.to_string().contains("expected 4 rows"), "{err}");
        let dir = std::env::temp_dir().join(format!("navcam-fusion-{}", std::process::id()));
        let err = Fusion::load(&dir.join("none.json"), MaskSource::GroundTruth).unwrap_err();
        assert!(err.to_string().contains("none.json"), "{err}");
    }
}
