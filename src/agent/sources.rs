//! Where `navcam run` and `navcam demo` get their pairs: the cameras (`v4l`, behind the `v4l`
//! feature), a simulated walk (`sim[:SEED]`) or a recorded session (`replay:DIR`), each as a
//! [`FrameFeed`]: live sources run on a capture thread that keeps only the newest pair;
//! recordings run inline, every pair in order, at the recorded pace or as fast as possible.

use super::feed::{FrameFeed, InlineFeed, LatestFeed};
use crate::clock::Clock;
use crate::config::Config;
use crate::rig::Rig;
use crate::session::{Pace, ReplaySource};
use crate::sim::source::{SimSource, SimSourceConfig, WalkMode};
use crate::source::{FrameSource, SourceError};
use std::path::PathBuf;
use std::sync::Arc;

/// A frame source named on the command line or in `[agent] source`.
#[derive(Clone, Debug, PartialEq)]
pub enum SourceSpec {
    V4l,
    /// A simulated walk: one pair per move (step) or continuous at 15 fps, in real time.
    Sim {
        seed: u64,
    },
    Replay {
        dir: PathBuf,
    },
}

impl std::str::FromStr for SourceSpec {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        if s == "v4l" {
            return Ok(SourceSpec::V4l);
        }
        if s == "sim" {
            return Ok(SourceSpec::Sim { seed: 0 });
        }
        if let Some(seed) = s.strip_prefix("sim:") {
            return seed
                .parse()
                .map(|seed| SourceSpec::Sim { seed })
                .map_err(|_| format!("source {s:?}: the seed after sim: must be a number"));
        }
        if let Some(dir) = s.strip_prefix("replay:") {
            if dir.is_empty() {
                return Err("source replay: needs a session directory (replay:DIR)".into());
            }
            return Ok(SourceSpec::Replay { dir: dir.into() });
        }
        Err(format!(
            "unknown source {s:?} (expected v4l, sim, sim:SEED or replay:DIR)"
        ))
    }
}

/// Live sources (and recordings played at their own pace in continuous mode) run on a
/// capture thread that keeps the newest pair; the rest run inline, every pair in order.
fn feed<S: FrameSource + Send + 'static>(
    src: S,
    rig: &Rig,
    clock: Arc<dyn Clock>,
    newest: bool,
) -> Box<dyn FrameFeed> {
    if newest {
        Box::new(LatestFeed::spawn(
            src,
            rig.width as usize,
            rig.height as usize,
            clock,
        ))
    } else {
        Box::new(InlineFeed::new(src, clock))
    }
}

/// An opened source.
pub struct Opened {
    pub feed: Box<dyn FrameFeed>,
    /// The rig of the frames the feed delivers.
    pub rig: Rig,
    /// The frames are raw camera frames that still need the calibration's rectification.
    pub needs_rectification: bool,
}

/// Opens `spec`. `fast`: recordings play as fast as the agent takes them (otherwise at the
/// recorded pace); `continuous`: the simulated walk captures while moving.
pub fn open(
    spec: &SourceSpec,
    cfg: &Config,
    clock: Arc<dyn Clock>,
    fast: bool,
    continuous: bool,
) -> Result<Opened, SourceError> {
    match spec {
        SourceSpec::Replay { dir } => {
            let pace = if fast { Pace::Fast } else { Pace::Recorded };
            let src = ReplaySource::open(dir, pace, clock.clone()).map_err(|e| {
                SourceError::Invalid(format!("opening session {}: {e}", dir.display()))
            })?;
            for issue in src.reader().issues() {
                log::warn!("{}: {issue}", dir.display());
            }
            let rig = src.rig().clone();
            let meta = src.reader().meta();
            // Camera recordings hold raw frames; simulated ones are rectified by construction.
            let raw =
                meta.source == crate::session::SourceKind::V4l || meta.rig.calibration.is_some();
            // Played at its own pace in continuous mode, a recording behaves like a camera:
            // frames keep coming while the agent thinks (only the newest is used) and the
            // loop never sleeps inside the source, so operator commands are seen at once.
            let feed = feed(src, &rig, clock, continuous && !fast);
            Ok(Opened {
                feed,
                rig,
                needs_rectification: raw,
            })
        }
        SourceSpec::Sim { seed } => {
            let mut sc = SimSourceConfig::new(*seed);
            sc.rig = Rig::default().scaled_to(cfg.capture.out_width, cfg.capture.out_height);
            sc.mode = if continuous {
                WalkMode::Continuous { fps: 15.0 }
            } else {
                WalkMode::PerMove
            };
            sc.paced = !fast;
            let rig = sc.rig.clone();
            let src = SimSource::new(sc, clock.clone())
                .map_err(|e| SourceError::Invalid(format!("simulator: {e}")))?;
            let feed = feed(src, &rig, clock, continuous && !fast);
            Ok(Opened {
                feed,
                rig,
                needs_rectification: false,
            })
        }
        SourceSpec::V4l => open_v4l(cfg, clock),
    }
}

#[cfg(feature = "v4l")]
fn open_v4l(cfg: &Config, clock: Arc<dyn Clock>) -> Result<Opened, SourceError> {
    let c = &cfg.capture;
    let src = crate::capture::open_cameras(c, clock.clone())?;
    let rig = Rig::default().scaled_to(c.out_width, c.out_height);
    Ok(Opened {
        feed: feed(src, &rig, clock, true),
        rig,
        needs_rectification: true,
    })
}

#[cfg(not(feature = "v4l"))]
fn open_v4l(_: &Config, _: Arc<dyn Clock>) -> Result<Opened, SourceError> {
    Err(SourceError::Invalid(
        "this navcam was built without V4L2 support (build with --features v4l, or pi)".into(),
    ))
}
