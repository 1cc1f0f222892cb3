//! The sources `navcam capture` records from, behind one type: the camera pair (feature
//! `v4l`), the simulator (with its ground truth) and a replayed session (carrying over the
//! ground truth it recorded), plus [`LinkRobot`], the robot link as a [`StepRobot`].

use super::record::{StepRobot, TruthSource, step_move};
use crate::clock::Clock;
use crate::image::{FloatMap, Gray};
use crate::link::{AgentLink, Command, Transport};
use crate::nav::Label;
use crate::rig::Rig;
use crate::session::{ReplaySource, TruthData, TruthRecord};
use crate::sim::source::SimSource;
use crate::source::{FrameSource, SourceError, StereoFrame};

/// A replayed session whose ground truth (floor mask, disparity, free space) is read with
/// each pair, so that re-recording keeps it.
pub struct ReplayWithTruth {
    src: ReplaySource,
    record: Option<TruthRecord>,
    floor: Option<Gray>,
    disparity: Option<FloatMap>,
}

impl ReplayWithTruth {
    pub fn new(src: ReplaySource) -> Self {
        ReplayWithTruth {
            src,
            record: None,
            floor: None,
            disparity: None,
        }
    }
}

impl FrameSource for ReplayWithTruth {
    fn rig(&self) -> &Rig {
        self.src.rig()
    }

    fn next_into(&mut self, frame: &mut StereoFrame) -> Result<bool, SourceError> {
        let at = self.src.position();
        let more = self.src.next_into(frame)?;
        if !more {
            return Ok(false);
        }
        let reader = self.src.reader();
        self.record = reader.frames().get(at).and_then(|f| f.truth.clone());
        let corrupt = |e: crate::session::SessionError| SourceError::Corrupt {
            what: format!("replay {}", reader.dir().display()),
            seq: frame.seq,
            reason: e.to_string(),
        };
        self.floor = reader.floor_mask(at).map_err(corrupt)?;
        self.disparity = reader.disparity(at).map_err(corrupt)?;
        Ok(true)
    }

    fn describe(&self) -> String {
        self.src.describe()
    }
}

impl TruthSource for ReplayWithTruth {
    fn truth(&self) -> Option<TruthData<'_>> {
        let r = self.record.as_ref()?;
        Some(TruthData {
            disparity: self.disparity.as_ref(),
            floor: self.floor.as_ref(),
            free_m: r.free_m,
            pose: r.pose,
            misalign_px: r.misalign_px,
        })
    }
}

/// The simulator with the ground truth it writes: the floor mask and free space always,
/// the disparity map when `disparity` is set.
pub struct SimWithTruth {
    pub src: SimSource,
    pub disparity: bool,
}

impl FrameSource for SimWithTruth {
    fn rig(&self) -> &Rig {
        self.src.rig()
    }
    fn next_into(&mut self, frame: &mut StereoFrame) -> Result<bool, SourceError> {
        self.src.next_into(frame)
    }
    fn describe(&self) -> String {
        self.src.describe()
    }
}

impl TruthSource for SimWithTruth {
    fn truth(&self) -> Option<TruthData<'_>> {
        let t = self.src.truth();
        Some(TruthData {
            disparity: self.disparity.then_some(&t.disparity),
            floor: Some(&t.floor),
            free_m: Some(t.free),
            pose: t.pose,
            misalign_px: Some(t.misalign_px),
        })
    }
}

impl<O: super::CameraOpener> TruthSource for super::CameraPairSource<O> {}

/// The robot link in step mode: Left / Right turn by `turn_deg` then walk `step_mm`,
/// Straight walks, Blocked does not move.
pub struct LinkRobot<T: Transport, C: Clock> {
    pub link: AgentLink<T, C>,
    pub turn_deg: i32,
    pub step_mm: u32,
}

impl<T: Transport, C: Clock> StepRobot for LinkRobot<T, C> {
    fn step(&mut self, label: Label) -> Result<Option<String>, String> {
        let Some(m) = step_move(label, self.turn_deg, self.step_mm) else {
            return Ok(None);
        };
        let r = self
            .link
            .send_and_wait(Command::Move(m))
            .map_err(|e| e.to_string())?;
        Ok(Some(match r.outcome.reason() {
            Some(why) => format!("{} ({why})", r.outcome.name()),
            None => r.outcome.name().to_string(),
        }))
    }

    fn stop(&mut self) -> Result<(), String> {
        self.link
            .send_and_wait(Command::Stop)
            .map(|_| ())
            .map_err(|e| e.to_string())
    }
}
