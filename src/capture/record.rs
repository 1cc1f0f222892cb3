//! The recorder behind `navcam capture`: pairs from a [`FrameSource`], labels from a
//! [`LabelInput`] (see [`super::labels`] for what a label applies to), written to a
//! [`PairSink`] (a [`SessionWriter`]), in continuous or step mode.
//!
//! Failures:
//! - A corrupt pair is skipped and counted; a disconnected or frozen camera is logged and
//!   retried (the source reconnects with backoff); in step mode with a robot link, the robot
//!   is told to Stop first.
//! - A write error (full disk, I/O error) ends the recording at once with
//!   [`Stopped::WriteError`]: nothing more is written after the failed pair, and what was
//!   written before stays readable (the session format tolerates the torn tail).
//!
//! The recorder never allocates per pair: the frame buffer is reused and the sink writes the
//! source's encoded bytes unchanged.

use super::labels::{Indicator, LabelError, LabelEvent, LabelInput};
use crate::clock::Clock;
use crate::nav::{Label, MoveCmd};
use crate::session::{SessionError, SessionWriter, TruthData};
use crate::source::{FrameSource, SourceError, StereoFrame};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;
use thiserror::Error;

/// Where recorded pairs go.
pub trait PairSink {
    /// Stores one pair (its encoded bytes and `frame.label`) with optional ground truth.
    fn append(
        &mut self,
        frame: &StereoFrame,
        truth: Option<TruthData<'_>>,
    ) -> Result<(), SessionError>;
    /// Forces what was written to disk.
    fn sync(&mut self) -> Result<(), SessionError>;
}

impl PairSink for SessionWriter {
    fn append(
        &mut self,
        frame: &StereoFrame,
        truth: Option<TruthData<'_>>,
    ) -> Result<(), SessionError> {
        self.append_frame(frame, truth).map(|_| ())
    }
    fn sync(&mut self) -> Result<(), SessionError> {
        SessionWriter::sync(self)
    }
}

/// Ground truth that comes with a source's last pair (the simulator's); none by default.
pub trait TruthSource {
    fn truth(&self) -> Option<TruthData<'_>> {
        None
    }
}

/// The robot in step mode.
pub trait StepRobot {
    /// Executes the move for `label` and waits until it is done; returns the outcome's name
    /// (`"done"`, `"refused"`, ...). Blocked sends no move (returns `None`).
    fn step(&mut self, label: Label) -> Result<Option<String>, String>;
    /// Stops the robot now (the cameras went away).
    fn stop(&mut self) -> Result<(), String>;
}

/// The move for each label in step mode: Left / Right turn by `turn_deg` then walk
/// `step_mm`, Straight walks, Blocked does not move.
pub fn step_move(label: Label, turn_deg: i32, step_mm: u32) -> Option<MoveCmd> {
    let turn = match label {
        Label::Left => turn_deg,
        Label::Straight => 0,
        Label::Right => -turn_deg,
        Label::Blocked => return None,
    };
    MoveCmd::new(turn, step_mm).ok()
}

/// How to record.
#[derive(Clone, Debug)]
pub struct RecordOptions {
    /// One pair per label press (and robot step) instead of every pair.
    pub step: bool,
    /// Stop after this many pairs are written.
    pub max_frames: Option<u64>,
    /// Step mode: wait this long after a move before taking the next pair.
    pub settle: Duration,
    /// Step mode: pairs to throw away before the one recorded, so that frames buffered
    /// while the robot moved are not taken (the camera's buffer count for live cameras).
    pub flush_pairs: u32,
    /// Step mode without an operator: label each pair with the source's own label (the
    /// simulator's ground truth) as if it had been pressed.
    pub auto_step: bool,
    /// How often to look at the label input while waiting for a press.
    pub poll_interval: Duration,
}

impl Default for RecordOptions {
    fn default() -> Self {
        RecordOptions {
            step: false,
            max_frames: None,
            settle: Duration::from_millis(300),
            flush_pairs: 0,
            auto_step: false,
            poll_interval: Duration::from_millis(20),
        }
    }
}

/// Why the recording ended.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Stopped {
    /// The source ended (a replay or a bounded simulation).
    SourceEnded,
    /// The operator quit.
    Quit,
    /// `max_frames` pairs were written.
    FrameLimit,
    /// A signal (SIGINT, SIGTERM) asked to stop.
    Signal,
    /// Writing failed; the message says why.
    WriteError(String),
}

/// What was recorded.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct RecordSummary {
    pub written: u64,
    /// Pairs written per label (Left, Straight, Right, Blocked).
    pub labelled: [u64; 4],
    /// Pairs written without a label (before the first press, or Discard).
    pub unlabelled: u64,
    /// Corrupt pairs skipped.
    pub corrupt: u64,
    /// Disconnects and timeouts reported by the source.
    pub source_errors: u64,
    /// Pairs read and thrown away while paused.
    pub paused: u64,
    /// Step mode: moves sent and how many did not end "done".
    pub moves: u64,
    pub moves_failed: u64,
    pub stopped: Stopped,
}

/// Errors that end a recording abnormally (a write error is not one: it ends the recording
/// cleanly with [`Stopped::WriteError`]).
#[derive(Debug, Error)]
pub enum RecordError {
    #[error("frame source {what}: {source}")]
    Source {
        what: String,
        #[source]
        source: SourceError,
    },
    #[error("label input: {0}")]
    Labels(#[from] LabelError),
}

/// The operator's latched choice in continuous mode.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Mark {
    /// Nothing pressed yet: the source's own label (if any) stands.
    Unset,
    Label(Label),
    Discard,
}

/// Records until the source ends, the operator quits, `max_frames` are written, `stop` is
/// set or a write fails. The sink is synced at the end; closing it is the caller's.
pub fn record<S, L, K>(
    source: &mut S,
    labels: &mut L,
    sink: &mut K,
    mut robot: Option<&mut dyn StepRobot>,
    clock: &dyn Clock,
    opts: &RecordOptions,
    stop: &AtomicBool,
) -> Result<RecordSummary, RecordError>
where
    S: FrameSource + TruthSource + ?Sized,
    L: LabelInput + ?Sized,
    K: PairSink + ?Sized,
{
    let mut rec = Rec {
        summary: RecordSummary {
            written: 0,
            labelled: [0; 4],
            unlabelled: 0,
            corrupt: 0,
            source_errors: 0,
            paused: 0,
            moves: 0,
            moves_failed: 0,
            stopped: Stopped::SourceEnded,
        },
        frame: StereoFrame::default(),
    };
    let stopped = if opts.step {
        rec.run_step(source, labels, sink, &mut robot, clock, opts, stop)?
    } else {
        rec.run_continuous(source, labels, sink, opts, stop)?
    };
    labels.indicate(Indicator::Idle)?;
    let mut summary = rec.summary;
    summary.stopped = stopped;
    if let Err(e) = sink.sync()
        && !matches!(summary.stopped, Stopped::WriteError(_))
    {
        summary.stopped = Stopped::WriteError(e.to_string());
    }
    Ok(summary)
}

struct Rec {
    summary: RecordSummary,
    frame: StereoFrame,
}

/// What reading one pair gave.
enum Got {
    Pair,
    Ended,
    Skipped,
}

impl Rec {
    fn read<S: FrameSource + ?Sized>(
        &mut self,
        source: &mut S,
        robot: Option<&mut &mut dyn StepRobot>,
    ) -> Result<Got, RecordError> {
        match source.next_into(&mut self.frame) {
            Ok(true) => Ok(Got::Pair),
            Ok(false) => Ok(Got::Ended),
            Err(e @ SourceError::Corrupt { .. }) => {
                self.summary.corrupt += 1;
                log::warn!("skipping pair: {e}");
                Ok(Got::Skipped)
            }
            Err(e @ (SourceError::Disconnected { .. } | SourceError::Timeout { .. })) => {
                self.summary.source_errors += 1;
                log::warn!("{e}; retrying");
                if let Some(r) = robot
                    && let Err(why) = r.stop()
                {
                    log::warn!("could not stop the robot: {why}");
                }
                Ok(Got::Skipped)
            }
            Err(e) => Err(RecordError::Source {
                what: source.describe(),
                source: e,
            }),
        }
    }

    /// Writes the current frame; `Some(Stopped)` when the recording must end.
    fn write<S: TruthSource + ?Sized, K: PairSink + ?Sized>(
        &mut self,
        source: &S,
        sink: &mut K,
        opts: &RecordOptions,
    ) -> Option<Stopped> {
        if let Err(e) = sink.append(&self.frame, source.truth()) {
            log::error!("writing pair {}: {e}; recording stopped", self.frame.seq);
            return Some(Stopped::WriteError(format!(
                "writing pair {}: {e}",
                self.frame.seq
            )));
        }
        self.summary.written += 1;
        match self.frame.label {
            Some(l) => self.summary.labelled[l.index()] += 1,
            None => self.summary.unlabelled += 1,
        }
        if opts.max_frames.is_some_and(|m| self.summary.written >= m) {
            return Some(Stopped::FrameLimit);
        }
        None
    }

    fn run_continuous<S, L, K>(
        &mut self,
        source: &mut S,
        labels: &mut L,
        sink: &mut K,
        opts: &RecordOptions,
        stop: &AtomicBool,
    ) -> Result<Stopped, RecordError>
    where
        S: FrameSource + TruthSource + ?Sized,
        L: LabelInput + ?Sized,
        K: PairSink + ?Sized,
    {
        let mut mark = Mark::Unset;
        let mut paused = false;
        if opts.max_frames == Some(0) {
            return Ok(Stopped::FrameLimit);
        }
        loop {
            if stop.load(Ordering::Relaxed) {
                return Ok(Stopped::Signal);
            }
            while let Some(ev) = labels.poll()? {
                match ev {
                    LabelEvent::Label(l) => mark = Mark::Label(l),
                    LabelEvent::Discard => mark = Mark::Discard,
                    LabelEvent::TogglePause => paused = !paused,
                    LabelEvent::Quit => return Ok(Stopped::Quit),
                }
                log::info!("{}", describe_state(mark, paused));
            }
            labels.indicate(if paused {
                Indicator::Idle
            } else {
                Indicator::Recording
            })?;
            // The source keeps running while paused (its pairs are thrown away), so that
            // frames the drivers buffered during the pause are not recorded after it.
            match self.read(source, None)? {
                Got::Ended => return Ok(Stopped::SourceEnded),
                Got::Skipped => continue,
                Got::Pair if paused => {
                    self.summary.paused += 1;
                    continue;
                }
                Got::Pair => {}
            }
            match mark {
                Mark::Unset => {}
                Mark::Label(l) => self.frame.label = Some(l),
                Mark::Discard => self.frame.label = None,
            }
            if let Some(s) = self.write(source, sink, opts) {
                return Ok(s);
            }
        }
    }

    #[allow(clippy::too_many_arguments)]
    fn run_step<S, L, K>(
        &mut self,
        source: &mut S,
        labels: &mut L,
        sink: &mut K,
        robot: &mut Option<&mut dyn StepRobot>,
        clock: &dyn Clock,
        opts: &RecordOptions,
        stop: &AtomicBool,
    ) -> Result<Stopped, RecordError>
    where
        S: FrameSource + TruthSource + ?Sized,
        L: LabelInput + ?Sized,
        K: PairSink + ?Sized,
    {
        if opts.max_frames == Some(0) {
            return Ok(Stopped::FrameLimit);
        }
        let mut paused = false;
        loop {
            // Wait for a press (LED on: ready for a label).
            let event = if opts.auto_step {
                if stop.load(Ordering::Relaxed) {
                    return Ok(Stopped::Signal);
                }
                if let Some(LabelEvent::Quit) = labels.poll()? {
                    return Ok(Stopped::Quit);
                }
                None
            } else {
                labels.indicate(if paused {
                    Indicator::Idle
                } else {
                    Indicator::Recording
                })?;
                loop {
                    if stop.load(Ordering::Relaxed) {
                        return Ok(Stopped::Signal);
                    }
                    match labels.poll()? {
                        Some(LabelEvent::Quit) => return Ok(Stopped::Quit),
                        Some(LabelEvent::TogglePause) => {
                            paused = !paused;
                            log::info!("{}", if paused { "paused" } else { "resumed" });
                            labels.indicate(if paused {
                                Indicator::Idle
                            } else {
                                Indicator::Recording
                            })?;
                        }
                        Some(ev) if !paused => break Some(ev),
                        _ => clock.sleep(opts.poll_interval),
                    }
                }
            };
            labels.indicate(Indicator::Idle)?;
            // Take a fresh pair: throw away what was buffered while the robot moved.
            let mut flushed = 0;
            loop {
                match self.read(source, robot.as_mut())? {
                    Got::Ended => return Ok(Stopped::SourceEnded),
                    Got::Skipped if stop.load(Ordering::Relaxed) => return Ok(Stopped::Signal),
                    Got::Skipped => {}
                    Got::Pair if flushed < opts.flush_pairs => flushed += 1,
                    Got::Pair => break,
                }
            }
            let label = match event {
                None => self.frame.label,
                Some(LabelEvent::Label(l)) => Some(l),
                Some(_) => None, // Discard: stored without a label, no move
            };
            self.frame.label = label;
            if let Some(s) = self.write(source, sink, opts) {
                return Ok(s);
            }
            if let (Some(r), Some(l)) = (robot.as_mut(), label) {
                match r.step(l) {
                    Ok(Some(outcome)) => {
                        self.summary.moves += 1;
                        if outcome != "done" {
                            self.summary.moves_failed += 1;
                            log::warn!("move for {l}: {outcome}");
                        }
                        clock.sleep(opts.settle);
                    }
                    Ok(None) => {}
                    Err(why) => {
                        self.summary.moves += 1;
                        self.summary.moves_failed += 1;
                        log::warn!("move for {l}: {why}");
                    }
                }
            }
        }
    }
}

fn describe_state(mark: Mark, paused: bool) -> String {
    let what = match mark {
        Mark::Unset => "unlabelled".to_string(),
        Mark::Label(l) => format!("label {l}"),
        Mark::Discard => "discard".to_string(),
    };
    if paused {
        format!("paused ({what})")
    } else {
        format!("recording: {what}")
    }
}
