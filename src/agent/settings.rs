//! The agent's configuration sections (`[agent]`, `[stereo]`, `[link]` in the TOML config;
//! defaults documented in `deploy/navcam.toml`), and their conversion into the stage
//! configurations.

use super::perceive::MaskSource;
use super::run::{AgentSettings, Mode};
use crate::link::AgentConfig as LinkTiming;
use crate::stereo::{MatcherConfig, Method};
use serde::{Deserialize, Serialize};
use std::path::PathBuf;
use std::time::Duration;

/// `[agent]`: how the agent runs.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct AgentSection {
    /// `step` or `continuous`.
    pub mode: Mode,
    /// Where `navcam run` takes frames from: `v4l` (the cameras), `sim` (a simulated walk) or
    /// `replay:DIR` (a recorded session).
    pub source: String,
    /// Classifier input: `segmenter`, `stereo` or `fused`.
    pub mask: MaskSource,
    /// Fuse the classifier's probabilities with the free distances its mask shows, through
    /// the weights `[models] fusion` (what `navcam eval --pipeline seg-fused` scores).
    pub fuse_geometry: bool,
    /// OpenCV calibration of the camera pair (YAML); absent = frames are already rectified.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub calibration: Option<PathBuf>,
    /// Height of the optical centres above the floor (m), for calibrated rigs.
    pub mount_height_m: f64,
    /// Downward pitch of the cameras (degrees), for calibrated rigs.
    pub mount_pitch_deg: f64,
    /// Step mode: ms after a move ends before a pair counts as taken after it.
    pub settle_ms: u64,
    /// Identical pairs in a row that count as a frozen camera (0 = off).
    pub frozen_frames: u32,
    /// No pair for this long (ms) is a lost camera.
    pub frame_timeout_ms: u64,
    /// Seconds between summary log lines (0 = none).
    pub summary_interval_s: f64,
}

impl Default for AgentSection {
    fn default() -> Self {
        AgentSection {
            mode: Mode::Step,
            source: "v4l".into(),
            mask: MaskSource::Segmenter,
            fuse_geometry: false,
            calibration: None,
            mount_height_m: 0.95,
            mount_pitch_deg: 25.0,
            settle_ms: 200,
            frozen_frames: 15,
            frame_timeout_ms: 1000,
            summary_interval_s: 1.0,
        }
    }
}

impl AgentSection {
    pub fn validate(&self) -> Result<(), String> {
        if !(self.source == "v4l" || self.source == "sim" || self.source.starts_with("replay:")) {
            return Err(format!(
                "agent.source = {:?}: expected \"v4l\", \"sim\" or \"replay:DIR\"",
                self.source
            ));
        }
        if !(0.1..=3.0).contains(&self.mount_height_m) {
            return Err(format!(
                "agent.mount_height_m = {} must be within 0.1..=3",
                self.mount_height_m
            ));
        }
        if !(-10.0..=80.0).contains(&self.mount_pitch_deg) {
            return Err(format!(
                "agent.mount_pitch_deg = {} must be within -10..=80",
                self.mount_pitch_deg
            ));
        }
        if self.frame_timeout_ms == 0 {
            return Err("agent.frame_timeout_ms must be positive".into());
        }
        if !(self.summary_interval_s >= 0.0 && self.summary_interval_s.is_finite()) {
            return Err("agent.summary_interval_s must be >= 0".into());
        }
        Ok(())
    }

    /// The run loop's settings.
    pub fn settings(&self) -> AgentSettings {
        AgentSettings {
            mode: self.mode,
            settle: Duration::from_millis(self.settle_ms),
            frozen_frames: self.frozen_frames,
            frame_timeout: Duration::from_millis(self.frame_timeout_ms),
            summary_every: Duration::from_secs_f64(self.summary_interval_s),
        }
    }
}

/// `[stereo]`: the matcher.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct StereoSection {
    /// `sgm` (semi-global, the default) or `sad` (the thesis's block matcher).
    pub method: String,
    /// Disparities searched, `0..max_disp` (16..=256; at `scale = 2`, half of them at half
    /// size); 64 sees from 0.21 m on the default rig.
    pub max_disp: usize,
    /// Threads for the matcher (the Pi 4 has 4 cores; the classifier runs beside it).
    pub threads: usize,
    /// 2: match at half the frame size (with half the disparities: an eighth of the work, the
    /// same nearest distance); 1: at the frame size.
    pub scale: usize,
}

impl Default for StereoSection {
    fn default() -> Self {
        StereoSection {
            method: "sgm".into(),
            max_disp: 64,
            threads: 2,
            scale: 2,
        }
    }
}

impl StereoSection {
    pub fn validate(&self) -> Result<(), String> {
        self.method()?;
        if !(16..=256).contains(&self.max_disp) {
            return Err(format!(
                "stereo.max_disp = {} must be within 16..=256",
                self.max_disp
            ));
        }
        if !(self.scale == 1 || self.scale == 2) {
            return Err(format!("stereo.scale = {} must be 1 or 2", self.scale));
        }
        if !(1..=16).contains(&self.threads) {
            return Err(format!(
                "stereo.threads = {} must be within 1..=16",
                self.threads
            ));
        }
        Ok(())
    }

    fn method(&self) -> Result<Method, String> {
        match self.method.as_str() {
            "sgm" => Ok(Method::Sgm),
            "sad" => Ok(Method::Sad),
            m => Err(format!(
                "stereo.method = {m:?}: expected \"sgm\" or \"sad\""
            )),
        }
    }

    /// The stereo stage's configuration.
    pub fn pipeline(&self) -> crate::stereo::pipeline::PipelineConfig {
        crate::stereo::pipeline::PipelineConfig {
            matcher: MatcherConfig::new(
                self.method().unwrap_or(Method::Sgm),
                self.max_disp,
                self.threads,
            ),
            ..Default::default()
        }
    }
}

/// `[link]`: the command link to Pepper's bridge.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LinkSection {
    /// The bridge's address (HOST:PORT).
    pub robot: String,
    /// The pre-shared key file (`navcam keygen > key`, mode 600).
    pub key: PathBuf,
    /// Local address to send from.
    pub bind: String,
    /// Retransmissions before a command counts as lost.
    pub retries: u32,
    /// Heartbeat period while a move runs, ms (at most 200: >= 5 Hz).
    pub heartbeat_ms: u64,
}

impl Default for LinkSection {
    fn default() -> Self {
        LinkSection {
            robot: "pepper.local:5605".into(),
            key: PathBuf::from("/etc/navcam/navcam.key"),
            bind: "0.0.0.0:0".into(),
            retries: LinkTiming::default().retries,
            heartbeat_ms: LinkTiming::default().heartbeat_interval.as_millis() as u64,
        }
    }
}

impl LinkSection {
    pub fn validate(&self) -> Result<(), String> {
        if !(1..=200).contains(&self.heartbeat_ms) {
            return Err(format!(
                "link.heartbeat_ms = {} must be within 1..=200 (at least 5 Hz)",
                self.heartbeat_ms
            ));
        }
        if self.retries == 0 || self.retries > 100 {
            return Err(format!(
                "link.retries = {} must be within 1..=100",
                self.retries
            ));
        }
        Ok(())
    }

    /// The link's timing.
    pub fn timing(&self) -> LinkTiming {
        LinkTiming {
            retries: self.retries,
            heartbeat_interval: Duration::from_millis(self.heartbeat_ms),
            ..LinkTiming::default()
        }
    }
}
