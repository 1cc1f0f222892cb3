//! The agent's TOML configuration: one section per stage, every field optional with a
//! documented default. `navcam config --print-defaults` prints [`DEFAULTS_TOML`], the commented
//! file that is the single source of the documentation; a test checks that it parses to exactly
//! [`Config::default`] and mentions every field.

use crate::agent::settings::{AgentSection, LinkSection, StereoSection};
use crate::capture::CaptureConfig;
use crate::dashboard::DashboardConfig;
use crate::decide::DecideConfig;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use thiserror::Error;

/// The documented defaults, as printed by `navcam config --print-defaults`.
pub const DEFAULTS_TOML: &str = include_str!("../deploy/navcam.toml");

/// A configuration problem, naming the file and the field.
#[derive(Debug, Error)]
pub enum ConfigError {
    #[error("cannot read config {path}: {source}")]
    Read {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("config {path}: {message}")]
    Parse { path: PathBuf, message: String },
    #[error("config {path}: {message}")]
    Invalid { path: PathBuf, message: String },
}

/// The whole configuration.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Config {
    /// Fusion, safety and smoothing.
    pub decide: DecideConfig,
    /// The cameras, pairing, reconnecting, label buttons (`navcam capture`, `navcam doctor`).
    pub capture: CaptureConfig,
    /// Model files.
    pub models: ModelsConfig,
    /// The agent's run loop (`navcam run`, `navcam demo`).
    pub agent: AgentSection,
    /// The stereo matcher.
    pub stereo: StereoSection,
    /// The command link to the robot.
    pub link: LinkSection,
    /// The web dashboard (`--dashboard ADDR:PORT`).
    pub dashboard: DashboardConfig,
}

/// The `[models]` section: where the model files are.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ModelsConfig {
    pub classifier: PathBuf,
    pub segmenter: PathBuf,
    /// The weights that fuse the classifier's probabilities with the mask's geometry (read
    /// where `agent.fuse_geometry` is on; their `seg` entry).
    pub fusion: PathBuf,
}

impl Default for ModelsConfig {
    fn default() -> Self {
        ModelsConfig {
            classifier: PathBuf::from("models/classifier_int8.onnx"),
            segmenter: PathBuf::from("models/segment_int8.onnx"),
            fusion: PathBuf::from(crate::classify::fusion::DEFAULT_FUSION),
        }
    }
}

impl Config {
    /// Parses TOML text; `origin` names the source in errors.
    pub fn from_toml(text: &str, origin: &Path) -> Result<Config, ConfigError> {
        let cfg: Config = toml::from_str(text).map_err(|e| ConfigError::Parse {
            path: origin.to_owned(),
            message: e.to_string(),
        })?;
        cfg.validate().map_err(|message| ConfigError::Invalid {
            path: origin.to_owned(),
            message,
        })?;
        Ok(cfg)
    }

    /// Reads and validates a config file.
    pub fn load(path: &Path) -> Result<Config, ConfigError> {
        let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Read {
            path: path.to_owned(),
            source,
        })?;
        Self::from_toml(&text, path)
    }

    /// Checks every section's ranges.
    pub fn validate(&self) -> Result<(), String> {
        self.decide.validate()?;
        self.capture.validate()?;
        self.agent.validate()?;
        self.stereo.validate()?;
        self.link.validate()?;
        self.dashboard.validate()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn documented_defaults_are_the_defaults() {
        let cfg = Config::from_toml(DEFAULTS_TOML, Path::new("navcam.toml")).unwrap();
        assert_eq!(cfg, Config::default());
    }

    #[test]
    fn every_field_is_documented() {
        // Every key of the serialised defaults appears, commented, in the defaults file.
        let value = toml::Value::try_from(Config::default()).unwrap();
        let mut missing = Vec::new();
        for (section, table) in value.as_table().unwrap() {
            assert!(
                DEFAULTS_TOML.contains(&format!("[{section}]")),
                "[{section}]"
            );
            for key in table.as_table().unwrap().keys() {
                let documented = DEFAULTS_TOML
                    .lines()
                    .collect::<Vec<_>>()
                    .windows(2)
                    .any(|w| {
                        w[0].trim_start().starts_with('#')
                            && w[1].trim_start().starts_with(&format!("{key} ="))
                    });
                if !documented {
                    missing.push(format!("{section}.{key}"));
                }
            }
        }
        assert!(missing.is_empty(), "undocumented: {missing:?}");
    }

    #[test]
    fn errors_name_the_field() {
        let e = Config::from_toml("[decide]\nstep_mm = 5000\n", Path::new("x.toml"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("x.toml") && e.contains("step_mm"), "{e}");
        let e = Config::from_toml("[decide]\nstepmm = 5\n", Path::new("x.toml"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("stepmm"), "{e}");
        let e = Config::from_toml("[decide\n", Path::new("x.toml")).unwrap_err();
        assert!(matches!(e, ConfigError::Parse { .. }));
    }

    #[test]
    fn any_disparity_range_within_bounds_is_accepted() {
        // The matcher searches exactly the disparities asked for, so no multiple is needed.
        let c = Config::from_toml("[stereo]\nmax_disp = 50\n", Path::new("x.toml")).unwrap();
        assert_eq!(c.stereo.pipeline().matcher.num_disp, 50);
        for bad in [8, 300] {
            let e = Config::from_toml(
                &format!("[stereo]\nmax_disp = {bad}\n"),
                Path::new("x.toml"),
            )
            .unwrap_err()
            .to_string();
            assert!(e.contains("max_disp") && e.contains("16..=256"), "{e}");
        }
    }
}
