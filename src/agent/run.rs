//! The agent proper: per frame, perceive -> decide -> act on the command link, in **step**
//! mode (the thesis: decide, move, wait for the Ack, look again) or **continuous** mode
//! (decide every frame; send a new move when the decision changes or the last one finished).
//!
//! Safety is the same in both modes: every frame, even during a move, is perceived, and a
//! Stop decision (near obstacle, blocked, low confidence) or a fault (camera lost or frozen,
//! corrupt frame, model error, unacknowledged command, operator) sends Stop at once, which the
//! robot executes even while a move runs. When the agent dies the robot's link watchdog stops
//! Pepper within 0.5 s.
//!
//! The [`CommandLink`] trait is the seam to the robot: [`crate::link::AgentLink`] over UDP on
//! the Pi and in the demo, scripted links in tests.

use super::feed::{Feed, FrameFeed};
use super::health::{FreezeDetector, SystemdNotify};
use super::perceive::{PerceiveError, Perceiver, StageTimings};
use crate::clock::Clock;
use crate::decide::{Action, Decider, Decision, Fault, Reason};
use crate::link::{
    AgentCounters, AgentLink, Command, LinkError, SendOutcome, SendReport, Transport,
};
use crate::nav::MoveCmd;
use crate::source::{SourceError, StereoFrame};
use serde::{Deserialize, Serialize};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

/// How moves are issued.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Mode {
    /// Decide, move, wait for the Ack, then decide on a pair captured after the move.
    Step,
    /// Decide every frame; a new move when the last finished or the heading changed.
    Continuous,
}

impl std::str::FromStr for Mode {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "step" => Ok(Mode::Step),
            "continuous" => Ok(Mode::Continuous),
            other => Err(format!(
                "unknown mode {other:?} (expected step or continuous)"
            )),
        }
    }
}

/// The robot link as the agent uses it.
pub trait CommandLink {
    /// Starts a command without waiting (a Stop replaces a pending Move).
    fn start(&mut self, cmd: Command) -> Result<u64, LinkError>;
    /// Drives retransmissions and heartbeats; the report of the pending command once it ended.
    fn poll(&mut self) -> Result<Option<SendReport>, LinkError>;
    /// Like `poll`, but waits up to `max` for the pending command to end.
    fn wait(&mut self, max: Duration) -> Result<Option<SendReport>, LinkError>;
    /// Whether a command is pending.
    fn busy(&self) -> bool;
    /// Link counters.
    fn counters(&self) -> AgentCounters;
}

impl<T: Transport, C: Clock> CommandLink for AgentLink<T, C> {
    fn start(&mut self, cmd: Command) -> Result<u64, LinkError> {
        AgentLink::start(self, cmd)
    }
    fn poll(&mut self) -> Result<Option<SendReport>, LinkError> {
        AgentLink::poll(self)
    }
    fn wait(&mut self, max: Duration) -> Result<Option<SendReport>, LinkError> {
        AgentLink::wait(self, max)
    }
    fn busy(&self) -> bool {
        self.core().pending().is_some()
    }
    fn counters(&self) -> AgentCounters {
        *AgentLink::counters(self)
    }
}

/// The `[agent]` settings the loop needs.
#[derive(Clone, Debug, PartialEq)]
pub struct AgentSettings {
    pub mode: Mode,
    /// Step mode: a pair must arrive this long after the last move ended to be used.
    pub settle: Duration,
    /// Identical pairs in a row that count as a frozen camera (0 = off).
    pub frozen_frames: u32,
    /// No pair for this long is a lost camera.
    pub frame_timeout: Duration,
    /// Period of the summary log line (zero = none).
    pub summary_every: Duration,
}

impl Default for AgentSettings {
    fn default() -> Self {
        AgentSettings {
            mode: Mode::Step,
            settle: Duration::from_millis(200),
            frozen_frames: 15,
            frame_timeout: Duration::from_secs(1),
            summary_every: Duration::from_secs(1),
        }
    }
}

/// What the robot is doing, as far as the agent knows.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum RobotState {
    Idle,
    Moving,
    /// A command went unacknowledged: the robot may be moving.
    Unknown,
}

/// Counters of the run.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct AgentStats {
    pub frames: u64,
    pub dropped: u64,
    pub source_errors: u64,
    pub moves_sent: u64,
    pub stops_sent: u64,
    pub decisions_stop: u64,
    pub decisions_move: u64,
    pub faults: u64,
    pub moves_done: u64,
    pub moves_failed: u64,
    pub refused: u64,
    pub no_acks: u64,
    pub perception_errors: u64,
}

/// One processed frame, for observers (log, dashboard, demo report).
pub struct FrameEvent<'a> {
    pub frame: &'a StereoFrame,
    pub perceiver: &'a Perceiver,
    pub decision: Decision,
    /// The command started because of this frame, if any.
    pub sent: Option<Command>,
    pub timings: StageTimings,
    /// Perceive + decide + act.
    pub e2e: Duration,
    pub robot: RobotState,
    /// The run's counters after this frame.
    pub stats: AgentStats,
    /// The link's counters after this frame.
    pub link: AgentCounters,
    /// Whether an operator stop holds the robot.
    pub paused: bool,
}

/// The agent: perceiver, decider and link, with the state that ties them together.
pub struct Agent<L: CommandLink> {
    perceiver: Perceiver,
    decider: Decider,
    link: L,
    clock: Arc<dyn Clock>,
    settings: AgentSettings,
    robot: RobotState,
    in_flight: Option<Command>,
    last_move_end_us: u64,
    freeze: FreezeDetector,
    stats: AgentStats,
    paused: bool,
    last_decision: Option<Decision>,
    last_report: Option<SendReport>,
    /// Frames come from a recording that advances only when asked (see [`run`]).
    recorded: bool,
}

impl<L: CommandLink> Agent<L> {
    pub fn new(
        perceiver: Perceiver,
        decider: Decider,
        link: L,
        clock: Arc<dyn Clock>,
        settings: AgentSettings,
    ) -> Self {
        Agent {
            perceiver,
            decider,
            link,
            freeze: FreezeDetector::new(settings.frozen_frames),
            clock,
            settings,
            robot: RobotState::Unknown,
            in_flight: None,
            last_move_end_us: 0,
            stats: AgentStats::default(),
            paused: false,
            last_decision: None,
            last_report: None,
            recorded: false,
        }
    }

    pub fn stats(&self) -> &AgentStats {
        &self.stats
    }
    pub fn link(&self) -> &L {
        &self.link
    }
    pub fn link_mut(&mut self) -> &mut L {
        &mut self.link
    }
    pub fn perceiver(&self) -> &Perceiver {
        &self.perceiver
    }
    pub fn robot_state(&self) -> RobotState {
        self.robot
    }
    pub fn settings(&self) -> &AgentSettings {
        &self.settings
    }
    pub fn last_decision(&self) -> Option<Decision> {
        self.last_decision
    }
    pub fn last_report(&self) -> Option<SendReport> {
        self.last_report
    }
    pub fn paused(&self) -> bool {
        self.paused
    }

    /// Operator stop: stop now and stay stopped until [`Agent::resume`].
    pub fn pause(&mut self) {
        if !self.paused {
            log::warn!("operator stop");
        }
        self.paused = true;
        self.decider.reset();
        // The operator's Stop always goes out, even to a robot believed idle.
        if !matches!(self.in_flight, Some(Command::Stop)) {
            self.start(Command::Stop);
        }
    }

    /// Operator resume after [`Agent::pause`].
    pub fn resume(&mut self) {
        if self.paused {
            log::info!("operator resume");
        }
        self.paused = false;
    }

    /// Services the link: retransmissions, heartbeats, and the report of a finished command.
    pub fn service_link(&mut self) {
        match self.link.poll() {
            Ok(Some(r)) => self.on_report(r),
            Ok(None) => {}
            Err(e) => log::warn!("link: {e}"),
        }
    }

    fn on_report(&mut self, r: SendReport) {
        let cmd = self.in_flight.take();
        self.last_report = Some(r);
        let now = self.clock.now_us();
        match (cmd, r.outcome) {
            (Some(Command::Move(m)), SendOutcome::Done) => {
                self.stats.moves_done += 1;
                self.decider.note_move_done(m, m.forward_mm as f32 / 1000.0);
                self.decider.note_front_range(r.front_m());
                self.robot = RobotState::Idle;
                self.last_move_end_us = now;
            }
            (Some(Command::Stop), SendOutcome::Done) => {
                self.decider.note_front_range(r.front_m());
                self.robot = RobotState::Idle;
                self.last_move_end_us = now;
            }
            (c, SendOutcome::Failed(f)) => {
                self.stats.moves_failed += 1;
                log::warn!("robot: move {} failed: {}; turning away", r.seq, f.name());
                // Where it stopped is unknown: assume at the start (the obstacle is then
                // remembered nearer than it may be, which errs on the safe side).
                if let Some(Command::Move(m)) = c {
                    self.decider.note_move_failed(m, 0.0);
                    self.decider.note_front_range(r.front_m());
                }
                self.robot = RobotState::Idle;
                self.last_move_end_us = now;
            }
            (_, SendOutcome::Refused(why)) => {
                self.stats.refused += 1;
                log::warn!("robot refused command {}: {}", r.seq, why.name());
                // A busy robot runs something we do not know about: stop it.
                self.robot = if why.name() == "busy" {
                    RobotState::Unknown
                } else {
                    RobotState::Idle
                };
            }
            (_, SendOutcome::NoAck) => {
                self.stats.no_acks += 1;
                log::warn!(
                    "link lost: the robot did not acknowledge command {} after {} retries; \
                     stopping",
                    r.seq,
                    r.retries
                );
                self.robot = RobotState::Unknown;
                self.fault(Fault::LinkLost);
            }
            (None, _) => {}
        }
    }

    fn start(&mut self, cmd: Command) -> bool {
        match self.link.start(cmd) {
            Ok(_) => {
                self.in_flight = Some(cmd);
                match cmd {
                    Command::Move(_) => {
                        self.stats.moves_sent += 1;
                        self.robot = RobotState::Moving;
                    }
                    Command::Stop => self.stats.stops_sent += 1,
                }
                true
            }
            Err(e) => {
                log::warn!("link: cannot send {cmd:?}: {e}");
                false
            }
        }
    }

    /// Makes sure a Stop is on its way unless the robot is known to be idle.
    fn request_stop(&mut self) -> Option<Command> {
        if matches!(self.in_flight, Some(Command::Stop)) {
            return None;
        }
        if self.robot == RobotState::Idle && self.in_flight.is_none() {
            return None;
        }
        self.start(Command::Stop).then_some(Command::Stop)
    }

    /// Reacts to a source failure: stop the robot and log.
    pub fn on_source_error(&mut self, e: &SourceError) -> Decision {
        self.stats.source_errors += 1;
        let fault = match e {
            SourceError::Corrupt { .. } => Fault::CorruptFrame,
            _ => Fault::CameraLost,
        };
        log::warn!("camera: {e}; stopping");
        self.fault(fault)
    }

    /// Stops for `fault`.
    pub fn fault(&mut self, fault: Fault) -> Decision {
        self.stats.faults += 1;
        self.decider.reset();
        self.request_stop();
        let d = Decision::fault(fault);
        self.last_decision = Some(d);
        d
    }

    /// Processes one pair that arrived at `received_us` (agent clock).
    pub fn on_frame<'a>(&'a mut self, frame: &'a StereoFrame, received_us: u64) -> FrameEvent<'a> {
        let t0 = std::time::Instant::now();
        self.service_link();
        self.stats.frames += 1;
        let mut sent = None;
        let decision = if self.freeze.check(frame) {
            log::warn!(
                "camera frozen: the last {} pairs are identical; stopping",
                self.settings.frozen_frames
            );
            self.fault(Fault::CameraFrozen)
        } else {
            match self.perceiver.perceive(frame) {
                Err(e) => {
                    log::warn!("frame {}: {e}; stopping", frame.seq);
                    self.fault(Fault::CorruptFrame)
                }
                Ok(p) => {
                    let model_failed = self.perceiver.errors().iter().any(|e| {
                        matches!(e, PerceiveError::Classify(_))
                            || (matches!(e, PerceiveError::Segment(_))
                                && self.perceiver.has_segmenter())
                    });
                    if !self.perceiver.errors().is_empty() {
                        self.stats.perception_errors += 1;
                        for e in self.perceiver.errors() {
                            log::debug!("frame {}: {e}", frame.seq);
                        }
                    }
                    if model_failed {
                        if let Some(e) = self.perceiver.errors().first() {
                            log::warn!("frame {}: {e}; stopping", frame.seq);
                        }
                        self.fault(Fault::ModelError)
                    } else if self.paused {
                        self.request_stop();
                        Decision::fault(Fault::Operator)
                    } else {
                        // A frame taken while the robot walks has no known pose: it does not
                        // go into the obstacle memory.
                        let mut p = p;
                        if matches!(self.in_flight, Some(Command::Move(_))) {
                            p.boundary = None;
                        }
                        let d = self.decider.decide(&p);
                        sent = self.act(&d, received_us);
                        d
                    }
                }
            }
        };
        if decision.is_stop() {
            self.stats.decisions_stop += 1;
        } else {
            self.stats.decisions_move += 1;
        }
        self.last_decision = Some(decision);
        log::debug!(
            "frame {}: {:?} ({})",
            frame.seq,
            decision.action,
            decision.reason
        );
        FrameEvent {
            frame,
            timings: self.perceiver.timings(),
            perceiver: &self.perceiver,
            decision,
            sent,
            e2e: t0.elapsed(),
            robot: self.robot,
            stats: self.stats,
            link: self.link.counters(),
            paused: self.paused,
        }
    }

    /// Acts on a decision; returns the command started, if any.
    fn act(&mut self, d: &Decision, received_us: u64) -> Option<Command> {
        // A recording in step mode only advances after the move ended: its next pair is the
        // one taken after the move, however soon it is read.
        let fresh = self.recorded
            || received_us >= self.last_move_end_us + self.settings.settle.as_micros() as u64;
        match d.action {
            Action::Stop { then_turn_deg } => {
                if let Some(c) = self.request_stop() {
                    return Some(c);
                }
                // The robot is idle: turn in place if asked (on a fresh pair in step mode).
                let turn = then_turn_deg?;
                if self.in_flight.is_some() || (self.settings.mode == Mode::Step && !fresh) {
                    return None;
                }
                let cmd = Command::Move(MoveCmd {
                    turn_deg: turn,
                    forward_mm: 0,
                });
                self.start(cmd).then_some(cmd)
            }
            Action::Move(m) => {
                if self.robot == RobotState::Unknown && self.in_flight.is_none() {
                    // After a lost command, make sure the robot is stopped before moving on.
                    return self.request_stop();
                }
                match self.in_flight {
                    Some(Command::Move(cur)) => {
                        // Continuous mode: a change of heading replaces the running move.
                        if self.settings.mode == Mode::Continuous && cur.turn_deg != m.turn_deg {
                            return self.request_stop();
                        }
                        None
                    }
                    Some(Command::Stop) => None,
                    None => {
                        if self.settings.mode == Mode::Step && !fresh {
                            return None;
                        }
                        let cmd = Command::Move(m);
                        self.start(cmd).then_some(cmd)
                    }
                }
            }
        }
    }

    /// Step mode with a source that only advances when asked: waits (servicing the link) for
    /// the command in flight to end, at most `max`.
    pub fn wait_idle(&mut self, max: Duration) {
        if self.in_flight.is_none() {
            return;
        }
        match self.link.wait(max) {
            Ok(Some(r)) => self.on_report(r),
            Ok(None) => {}
            Err(e) => log::warn!("link: {e}"),
        }
    }

    /// Stops the robot before exiting, waiting up to `max` for the Ack.
    pub fn shutdown(&mut self, max: Duration) {
        if matches!(self.in_flight, Some(Command::Move(_))) || self.robot != RobotState::Idle {
            self.request_stop();
        }
        let end = std::time::Instant::now() + max;
        while self.in_flight.is_some() && std::time::Instant::now() < end {
            self.wait_idle(Duration::from_millis(100));
        }
    }
}

/// Totals of a run.
#[derive(Clone, Copy, Debug, Default)]
pub struct RunSummary {
    pub stats: AgentStats,
    pub link: AgentCounters,
    pub elapsed: Duration,
}

/// Fixed-size window of recent end-to-end times for the summary line (no allocation).
struct Window {
    v: [f32; 64],
    n: usize,
    i: usize,
}

impl Window {
    fn new() -> Self {
        Window {
            v: [0.0; 64],
            n: 0,
            i: 0,
        }
    }
    fn push(&mut self, x: f32) {
        self.v[self.i] = x;
        self.i = (self.i + 1) % self.v.len();
        self.n = (self.n + 1).min(self.v.len());
    }
    fn median(&self) -> f32 {
        if self.n == 0 {
            return 0.0;
        }
        let mut a = self.v;
        let s = &mut a[..self.n];
        s.sort_unstable_by(f32::total_cmp);
        s[self.n / 2]
    }
}

/// Runs the agent on a feed until the feed ends or `quit` is set. `observe` sees every
/// processed frame (dashboard, demo report); `control` is polled once per loop for operator
/// commands (`Some(true)` = stop, `Some(false)` = resume).
pub fn run<L: CommandLink>(
    agent: &mut Agent<L>,
    feed: &mut dyn FrameFeed,
    quit: &AtomicBool,
    observe: &mut dyn FnMut(&FrameEvent<'_>),
    control: &mut dyn FnMut() -> Option<bool>,
) -> RunSummary {
    let (w, h) = (
        agent.perceiver.rig().width as usize,
        agent.perceiver.rig().height as usize,
    );
    let mut frame = StereoFrame::with_size(w, h);
    let sd = SystemdNotify::from_env();
    sd.ready();
    let start = std::time::Instant::now();
    let mut last_frame = std::time::Instant::now();
    let mut last_summary = std::time::Instant::now();
    let mut window = Window::new();
    let mut frames_at_summary = 0u64;
    let live = feed.live();
    agent.recorded = !live;
    log::info!(
        "agent running: {} ({} mode)",
        feed.describe(),
        match agent.settings.mode {
            Mode::Step => "step",
            Mode::Continuous => "continuous",
        }
    );
    while !quit.load(Ordering::Relaxed) {
        match control() {
            Some(true) => agent.pause(),
            Some(false) => agent.resume(),
            None => {}
        }
        if !live && agent.settings.mode == Mode::Step {
            // A recording only advances when asked: let the move finish first (at most 30 s),
            // and hold the recording while an operator stop lasts, in short waits that keep
            // answering the operator, so a Stop from the dashboard is sent at once.
            let end = std::time::Instant::now() + Duration::from_secs(30);
            while !quit.load(Ordering::Relaxed) {
                if agent.in_flight.is_some() && std::time::Instant::now() < end {
                    agent.wait_idle(Duration::from_millis(20));
                } else if agent.paused && agent.in_flight.is_none() {
                    std::thread::sleep(Duration::from_millis(20));
                    agent.service_link();
                    sd.watchdog();
                } else {
                    break;
                }
                match control() {
                    Some(true) => agent.pause(),
                    Some(false) => agent.resume(),
                    None => {}
                }
            }
        }
        agent.service_link();
        match feed.next(&mut frame, Duration::from_millis(100)) {
            Feed::Frame {
                dropped,
                received_us,
            } => {
                last_frame = std::time::Instant::now();
                agent.stats.dropped += dropped;
                let ev = agent.on_frame(&frame, received_us);
                window.push(ev.e2e.as_secs_f32() * 1e3);
                observe(&ev);
            }
            Feed::Idle => {
                if last_frame.elapsed() > agent.settings.frame_timeout {
                    let d = agent.fault(Fault::CameraLost);
                    if agent.stats.faults == 1 || agent.stats.faults % 10 == 0 {
                        log::warn!(
                            "camera: no pair for {} ms; {}",
                            last_frame.elapsed().as_millis(),
                            d.reason
                        );
                    }
                }
            }
            Feed::Error(e) => {
                agent.on_source_error(&e);
            }
            Feed::Ended => break,
        }
        sd.watchdog();
        if !agent.settings.summary_every.is_zero()
            && last_summary.elapsed() >= agent.settings.summary_every
        {
            let secs = last_summary.elapsed().as_secs_f32();
            let s = agent.stats;
            let c = agent.link.counters();
            log::info!(
                "{:.1} fps | frames {} dropped {} | decisions {} move / {} stop, faults {} | \
                 sent {} moves {} stops, done {}, failed {}, refused {}, no-ack {} | \
                 link retx {} hb {} | e2e median {:.1} ms | last: {}",
                (s.frames - frames_at_summary) as f32 / secs,
                s.frames,
                s.dropped,
                s.decisions_move,
                s.decisions_stop,
                s.faults,
                s.moves_sent,
                s.stops_sent,
                s.moves_done,
                s.moves_failed,
                s.refused,
                s.no_acks,
                c.retransmissions,
                c.heartbeats,
                window.median(),
                agent
                    .last_decision
                    .map_or(Reason::NoPerception, |d| d.reason)
            );
            frames_at_summary = s.frames;
            last_summary = std::time::Instant::now();
        }
    }
    sd.stopping();
    agent.shutdown(Duration::from_secs(2));
    RunSummary {
        stats: agent.stats,
        link: agent.link.counters(),
        elapsed: start.elapsed(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::agent::perceive::MaskSource;
    use crate::clock::ManualClock;
    use crate::decide::{DecideConfig, Decider};
    use crate::link::{AgentCounters, SendOutcome};
    use crate::session::{Pace, ReplaySource};
    use crate::source::FrameSource;
    use crate::stereo::pipeline::PipelineConfig;
    use std::path::Path;

    /// A link whose robot answers as scripted: every command is acknowledged with `outcome`
    /// after `latency_polls` polls.
    struct Scripted {
        outcome: SendOutcome,
        latency_polls: u32,
        pending: Option<(u64, Command, u32)>,
        started: Vec<Command>,
        seq: u64,
        /// The range reading every Ack carries.
        front_mm: Option<[u16; 7]>,
    }

    impl Scripted {
        fn new(outcome: SendOutcome, latency_polls: u32) -> Self {
            Scripted {
                outcome,
                latency_polls,
                pending: None,
                started: Vec::new(),
                seq: 0,
                front_mm: None,
            }
        }
    }

    impl CommandLink for Scripted {
        fn start(&mut self, cmd: Command) -> Result<u64, LinkError> {
            if let Some((seq, Command::Stop, _)) = self.pending {
                return Err(LinkError::Busy { seq });
            }
            if let (Some((seq, _, _)), Command::Move(_)) = (self.pending, cmd) {
                return Err(LinkError::Busy { seq });
            }
            self.seq += 1;
            self.pending = Some((self.seq, cmd, 0));
            self.started.push(cmd);
            Ok(self.seq)
        }
        fn poll(&mut self) -> Result<Option<SendReport>, LinkError> {
            let Some((seq, cmd, polls)) = self.pending else {
                return Ok(None);
            };
            if polls < self.latency_polls {
                self.pending = Some((seq, cmd, polls + 1));
                return Ok(None);
            }
            self.pending = None;
            Ok(Some(SendReport {
                session: 1,
                seq,
                outcome: self.outcome,
                retries: 0,
                rtt: None,
                heartbeats: 0,
                front_mm: self.front_mm,
            }))
        }
        fn wait(&mut self, _max: Duration) -> Result<Option<SendReport>, LinkError> {
            loop {
                if self.pending.is_none() {
                    return Ok(None);
                }
                if let Some(r) = self.poll()? {
                    return Ok(Some(r));
                }
            }
        }
        fn busy(&self) -> bool {
            self.pending.is_some()
        }
        fn counters(&self) -> AgentCounters {
            AgentCounters::default()
        }
    }

    fn frames(n: usize) -> Vec<StereoFrame> {
        let clock: Arc<dyn Clock> = Arc::new(ManualClock::new());
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("data/demo-walk");
        let mut src = ReplaySource::open(&dir, Pace::Fast, clock).unwrap();
        let (w, h) = (src.rig().width as usize, src.rig().height as usize);
        (0..n)
            .map(|_| {
                let mut f = StereoFrame::with_size(w, h);
                assert!(src.next_into(&mut f).unwrap());
                f
            })
            .collect()
    }

    /// An agent on the stereo mask alone; repeated pairs count as frozen after 4 in the
    /// continuous tests, never in step mode (where the tests reuse one pair on purpose).
    fn agent(link: Scripted, mode: Mode, clock: Arc<ManualClock>) -> Agent<Scripted> {
        let rig = crate::rig::Rig::default();
        let p = Perceiver::new(
            &rig,
            PipelineConfig::default(),
            None,
            None,
            None,
            MaskSource::Stereo,
        )
        .unwrap();
        let d = Decider::new(DecideConfig::default()).unwrap();
        let settings = AgentSettings {
            mode,
            frozen_frames: if mode == Mode::Step { 0 } else { 4 },
            ..AgentSettings::default()
        };
        Agent::new(p, d, link, clock, settings)
    }

    /// The index of a demo frame on which the stereo-only agent decides to move.
    fn moving_frame(fs: &[StereoFrame]) -> usize {
        let clock = Arc::new(ManualClock::new());
        let mut a = agent(Scripted::new(SendOutcome::Done, 0), Mode::Continuous, clock);
        (0..fs.len())
            .find(|&i| matches!(a.on_frame(&fs[i], 0).decision.action, Action::Move(_)))
            .expect("some demo frame gives a move")
    }

    #[test]
    fn step_mode_moves_then_waits_for_the_ack_and_a_fresh_pair() {
        let fs = frames(10);
        let k = moving_frame(&fs);
        let clock = Arc::new(ManualClock::new());
        clock.advance(Duration::from_secs(1));
        // The robot takes 3 polls to finish a move.
        let mut a = agent(
            Scripted::new(SendOutcome::Done, 3),
            Mode::Step,
            clock.clone(),
        );
        // First frame: the robot's state is unknown, so a Stop goes first (and is acked).
        a.on_frame(&fs[k], clock.now_us());
        a.wait_idle(Duration::from_secs(1));
        assert_eq!(a.link().started, vec![Command::Stop]);
        assert_eq!(a.robot_state(), RobotState::Idle);
        // A pair captured after the settle time: the move starts.
        clock.advance(Duration::from_millis(300));
        let ev = a.on_frame(&fs[k], clock.now_us());
        let Some(Command::Move(m)) = ev.sent else {
            panic!("no move sent: {:?}", ev.decision);
        };
        assert!(m.forward_mm > 0 || m.turn_deg != 0);
        assert_eq!(a.robot_state(), RobotState::Moving);
        // While it runs, more frames are perceived but no second move is started.
        for _ in 0..2 {
            clock.advance(Duration::from_millis(30));
            let ev = a.on_frame(&fs[k], clock.now_us());
            assert!(ev.sent.is_none() || ev.sent == Some(Command::Stop));
        }
        assert_eq!(a.link().started.len(), 2);
        // The Ack arrives; a pair from before the move ended is not used ...
        a.wait_idle(Duration::from_secs(1));
        assert_eq!(a.stats().moves_done, 1);
        assert_eq!(a.robot_state(), RobotState::Idle);
        let ev = a.on_frame(&fs[k], clock.now_us().saturating_sub(1));
        assert!(ev.sent.is_none());
        // ... one captured after it is.
        clock.advance(Duration::from_millis(300));
        let ev = a.on_frame(&fs[k], clock.now_us());
        assert!(matches!(ev.sent, Some(Command::Move(_))));
    }

    #[test]
    fn an_obstacle_the_robots_range_sensor_reports_stops_the_next_step() {
        let fs = frames(10);
        let k = moving_frame(&fs);
        // The same pair after every Ack; the robot reports (or not) a hit 0.3 m ahead in
        // every corridor.
        for front_mm in [None, Some([300u16; 7])] {
            let clock = Arc::new(ManualClock::new());
            clock.advance(Duration::from_secs(1));
            let mut link = Scripted::new(SendOutcome::Done, 0);
            link.front_mm = front_mm;
            let mut a = agent(link, Mode::Step, clock.clone());
            let mut reasons = Vec::new();
            for _ in 0..6 {
                clock.advance(Duration::from_millis(300));
                let ev = a.on_frame(&fs[k], clock.now_us());
                reasons.push(ev.decision.reason);
                a.wait_idle(Duration::from_secs(1));
            }
            // After the first Ack (the opening Stop's) every decision has the reading.
            let near = |r: &Reason| matches!(r, Reason::ObstacleAhead { distance_m } if (distance_m - 0.3).abs() < 1e-6);
            match front_mm {
                None => assert!(!reasons.iter().any(near), "{reasons:?}"),
                Some(_) => assert!(reasons[1..].iter().all(near), "{reasons:?}"),
            }
        }
    }

    #[test]
    fn a_broken_frame_stops_the_robot() {
        let fs = frames(2);
        let clock = Arc::new(ManualClock::new());
        let mut a = agent(
            Scripted::new(SendOutcome::Done, 0),
            Mode::Continuous,
            clock.clone(),
        );
        let small = StereoFrame::with_size(64, 48);
        let ev = a.on_frame(&small, clock.now_us());
        assert_eq!(ev.decision.reason, Reason::Fault(Fault::CorruptFrame));
        assert!(ev.decision.is_stop());
        assert_eq!(a.link().started, vec![Command::Stop]);
        // A camera error does the same.
        let d = a.on_source_error(&SourceError::Timeout {
            what: "left".into(),
            waited_ms: 1000,
        });
        assert_eq!(d.reason, Reason::Fault(Fault::CameraLost));
        assert_eq!(a.stats().faults, 2);
        let _ = fs;
    }

    #[test]
    fn a_frozen_camera_stops_the_robot() {
        let fs = frames(6);
        let clock = Arc::new(ManualClock::new());
        let mut a = agent(
            Scripted::new(SendOutcome::Done, 0),
            Mode::Continuous,
            clock.clone(),
        );
        // Changing pairs are fine ...
        for f in &fs[..4] {
            clock.advance(Duration::from_millis(66));
            let d = a.on_frame(f, clock.now_us()).decision;
            assert_ne!(d.reason, Reason::Fault(Fault::CameraFrozen));
        }
        // ... the same pair again and again is a frozen camera.
        let reasons: Vec<Reason> = (0..5)
            .map(|_| {
                clock.advance(Duration::from_millis(66));
                a.on_frame(&fs[4], clock.now_us()).decision.reason
            })
            .collect();
        assert!(
            reasons.contains(&Reason::Fault(Fault::CameraFrozen)),
            "{reasons:?}"
        );
    }

    #[test]
    fn an_unacknowledged_command_is_a_link_fault_and_stops_before_moving_on() {
        let fs = frames(10);
        let k = moving_frame(&fs);
        let clock = Arc::new(ManualClock::new());
        let mut a = agent(
            Scripted::new(SendOutcome::NoAck, 0),
            Mode::Continuous,
            clock.clone(),
        );
        a.on_frame(&fs[k], clock.now_us());
        a.service_link();
        assert_eq!(a.stats().no_acks, 1);
        assert_eq!(
            a.last_decision().unwrap().reason,
            Reason::Fault(Fault::LinkLost)
        );
        assert_eq!(a.robot_state(), RobotState::Unknown);
        // Every command keeps getting lost: the agent keeps sending Stop, never a Move.
        for _ in 0..4 {
            a.on_frame(&fs[k], clock.now_us());
            a.service_link();
        }
        assert!(
            a.link().started.iter().all(|c| *c == Command::Stop),
            "{:?}",
            a.link().started
        );
    }

    #[test]
    fn operator_stop_holds_until_resume() {
        let fs = frames(10);
        let k = moving_frame(&fs);
        let clock = Arc::new(ManualClock::new());
        let mut a = agent(
            Scripted::new(SendOutcome::Done, 0),
            Mode::Continuous,
            clock.clone(),
        );
        a.pause();
        for _ in 0..3 {
            let ev = a.on_frame(&fs[k], clock.now_us());
            assert_eq!(ev.decision.reason, Reason::Fault(Fault::Operator));
        }
        assert!(a.link().started.iter().all(|c| *c == Command::Stop));
        a.resume();
        a.service_link();
        let ev = a.on_frame(&fs[k], clock.now_us());
        assert!(
            matches!(ev.sent, Some(Command::Move(_))),
            "{:?}",
            ev.decision
        );
    }
}
