//! The robot side of the link as a pure state machine: datagrams and the time go in, replies
//! and events come out, and motion is delegated to a [`Motor`]. No socket, no clock, no
//! allocation after construction, so it is tested with hand-driven time, reused by
//! `navcam robot-sim` (with [`super::SimMotor`]) and mirrored line by line in the Pepper bridge.
//! The rules (at-most-once, ack cache, replay window, session table and floor, watchdog) are
//! described in the parent module.

use super::window::ReplayWindow;
use super::{Datagram, bump};
use crate::nav::MoveCmd;
use crate::wire::{
    Ack, Body, Direction, FailReason, LinkKeys, MotionState, Outcome, RefuseReason, RejectReason,
    Repr, Status, WireError,
};
use serde_json::json;
use std::time::Duration;

/// Acks remembered per session for re-sending to duplicates.
const ACK_CACHE: usize = 4;

/// Drives the robot's motion. Implementations: [`super::SimMotor`] (a timer), the bridge's
/// ALMotion adapter (Python), test doubles.
pub trait Motor {
    /// Starts a move. An error refuses the command without moving.
    fn start(&mut self, now_us: u64, cmd: MoveCmd) -> Result<(), RefuseReason>;
    /// Stops any motion now.
    fn stop(&mut self, now_us: u64);
    /// Whether the move started last is still running; a finished move is reported once.
    fn poll(&mut self, now_us: u64) -> MotorPoll;
    /// When `poll`'s answer will next change, if the motor knows (a simulated one does).
    fn next_change_us(&self) -> Option<u64> {
        None
    }
    /// The robot's front range reading now ([`Ack::front_mm`]), asked when a motion ends or
    /// a Stop is done; `None` (the default) for a robot without a range sensor.
    fn front_range_mm(&mut self) -> Option<[u16; 7]> {
        None
    }
}

/// What [`Motor::poll`] says.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum MotorPoll {
    Idle,
    Running,
    Finished(Result<(), FailReason>),
}

/// Robot-side settings.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct RobotConfig {
    /// Stop a move when its session has sent nothing fresh and authentic for this long.
    pub watchdog: Duration,
    /// Sessions remembered at once (least recently heard is evicted).
    pub max_sessions: usize,
}

impl Default for RobotConfig {
    fn default() -> Self {
        RobotConfig {
            watchdog: Duration::from_millis(500),
            max_sessions: 256,
        }
    }
}

/// Why a motion was stopped.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum StopReason {
    /// A Stop command.
    Command,
    /// Nothing heard from the moving session for the watchdog period.
    Watchdog,
}

impl StopReason {
    pub fn name(self) -> &'static str {
        match self {
            StopReason::Command => "command",
            StopReason::Watchdog => "watchdog",
        }
    }
}

/// Something the robot did or refused, for logs and dashboards.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum RobotEvent {
    /// A new session was admitted (and the least recently heard one evicted to make room).
    NewSession { session: u64, evicted: Option<u64> },
    /// A move started.
    Executed {
        session: u64,
        seq: u64,
        cmd: MoveCmd,
    },
    /// A move ended by itself (Done, or Failed by the motor).
    Completed {
        session: u64,
        seq: u64,
        outcome: Outcome,
    },
    /// A Stop command was executed (`session`/`seq` are the Stop's, `preempted` the move it
    /// ended), or the watchdog stopped a move (`session`/`seq` are the move's).
    Stopped {
        session: u64,
        seq: u64,
        reason: StopReason,
        preempted: Option<(u64, u64)>,
        /// Time since the moving session was last heard (watchdog stops).
        silent_us: u64,
    },
    /// A command was refused without moving.
    Refused {
        session: u64,
        seq: u64,
        reason: RefuseReason,
    },
    /// A command already handled came again; its cached answer was re-sent.
    Duplicate { session: u64, seq: u64 },
    /// A datagram was rejected.
    Rejected {
        reason: RejectReason,
        len: usize,
        session: Option<u64>,
        seq: Option<u64>,
    },
}

fn hex16(v: u64) -> String {
    format!("{v:016x}")
}

impl RobotEvent {
    /// The event as one JSON object (the `robot-sim` log line; the bridge writes the same).
    /// Sessions are 16 hex digits, so that JSON tools that read numbers as doubles keep them.
    pub fn to_json(&self) -> serde_json::Value {
        match *self {
            RobotEvent::NewSession { session, evicted } => json!({
                "kind": "session", "session": hex16(session), "evicted": evicted.map(hex16),
            }),
            RobotEvent::Executed { session, seq, cmd } => json!({
                "kind": "move", "session": hex16(session), "seq": seq,
                "turn_deg": cmd.turn_deg, "forward_mm": cmd.forward_mm,
                "duration_ms": cmd.pepper_duration().as_secs_f64() * 1e3,
            }),
            RobotEvent::Completed {
                session,
                seq,
                outcome,
            } => json!({
                "kind": outcome.name(), "session": hex16(session), "seq": seq,
                "reason": outcome.reason(),
            }),
            RobotEvent::Stopped {
                session,
                seq,
                reason,
                preempted,
                silent_us,
            } => json!({
                "kind": "stop", "reason": reason.name(), "session": hex16(session), "seq": seq,
                "preempted_session": preempted.map(|p| hex16(p.0)),
                "preempted_seq": preempted.map(|p| p.1),
                "silent_ms": (reason == StopReason::Watchdog).then(|| silent_us as f64 / 1e3),
            }),
            RobotEvent::Refused {
                session,
                seq,
                reason,
            } => json!({
                "kind": "refused", "reason": reason.name(), "session": hex16(session), "seq": seq,
            }),
            RobotEvent::Duplicate { session, seq } => json!({
                "kind": "duplicate", "session": hex16(session), "seq": seq,
            }),
            RobotEvent::Rejected {
                reason,
                len,
                session,
                seq,
            } => json!({
                "kind": "reject", "reason": reason.name(), "len": len,
                "session": session.map(hex16), "seq": seq,
            }),
        }
    }
}

/// Everything the robot side counts (the dashboard reads these).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct RobotCounters {
    pub moves_started: u32,
    pub moves_done: u32,
    pub moves_failed: u32,
    pub stops_command: u32,
    pub stops_watchdog: u32,
    pub refused: u32,
    /// Duplicate commands answered from the cache (or with a Status while running).
    pub duplicates: u32,
    pub heartbeats: u32,
    pub sessions_admitted: u32,
    pub sessions_evicted: u32,
    /// Rejections, indexed by [`RejectReason::as_index`].
    pub rejected: [u32; RejectReason::ALL.len()],
}

impl RobotCounters {
    pub fn rejected(&self, reason: RejectReason) -> u32 {
        self.rejected[reason.as_index()]
    }

    pub fn rejected_total(&self) -> u32 {
        self.rejected.iter().fold(0u32, |a, &b| a.saturating_add(b))
    }

    /// Commands executed (moves started plus stops on command).
    pub fn executed(&self) -> u32 {
        self.moves_started.saturating_add(self.stops_command)
    }

    /// The counters as a JSON object (rejections by reason name).
    pub fn to_json(&self) -> serde_json::Value {
        let rejected: serde_json::Map<String, serde_json::Value> = RejectReason::ALL
            .iter()
            .map(|r| (r.name().to_string(), self.rejected(*r).into()))
            .collect();
        json!({
            "moves_started": self.moves_started, "moves_done": self.moves_done,
            "moves_failed": self.moves_failed, "stops_command": self.stops_command,
            "stops_watchdog": self.stops_watchdog, "refused": self.refused,
            "duplicates": self.duplicates, "heartbeats": self.heartbeats,
            "sessions_admitted": self.sessions_admitted, "sessions_evicted": self.sessions_evicted,
            "rejected": rejected,
        })
    }
}

/// Replies and events from one call into [`RobotLink`]; reuse one across calls.
#[derive(Debug)]
pub struct RobotOutput<A> {
    /// Datagrams to send, with their destination.
    pub replies: heapless::Vec<(A, Datagram), 4>,
    pub events: heapless::Vec<RobotEvent, 4>,
}

impl<A> Default for RobotOutput<A> {
    fn default() -> Self {
        RobotOutput {
            replies: heapless::Vec::new(),
            events: heapless::Vec::new(),
        }
    }
}

impl<A> RobotOutput<A> {
    pub fn new() -> Self {
        Self::default()
    }

    pub fn clear(&mut self) {
        self.replies.clear();
        self.events.clear();
    }

    // Capacities cover the most one call produces (two replies, two events).
    fn reply(&mut self, to: A, d: Datagram) {
        let _ = self.replies.push((to, d));
    }

    fn event(&mut self, e: RobotEvent) {
        let _ = self.events.push(e);
    }
}

#[derive(Clone, Copy, Debug)]
struct CachedAck {
    seq: u64,
    dgram: Datagram,
}

#[derive(Clone, Debug)]
struct SessionEntry<A> {
    id: u64,
    addr: A,
    window: ReplayWindow,
    last_heard_us: u64,
    last_cmd_seq: Option<u64>,
    acks: [Option<CachedAck>; ACK_CACHE],
    next_ack: usize,
}

impl<A> SessionEntry<A> {
    fn cached(&self, seq: u64) -> Option<&Datagram> {
        self.acks
            .iter()
            .flatten()
            .find(|a| a.seq == seq)
            .map(|a| &a.dgram)
    }

    fn cache(&mut self, seq: u64, dgram: Datagram) {
        self.acks[self.next_ack] = Some(CachedAck { seq, dgram });
        self.next_ack = (self.next_ack + 1) % ACK_CACHE;
    }
}

#[derive(Clone, Copy, Debug)]
struct Motion<A> {
    session: u64,
    seq: u64,
    addr: A,
    /// Last fresh, authentic datagram from `session`.
    last_heard_us: u64,
}

/// The decoded command of an authenticated datagram.
#[derive(Clone, Copy)]
enum Cmd {
    Move(MoveCmd),
    Stop,
    Heartbeat,
    /// Authenticated but out of range: refused.
    Invalid,
}

/// The robot side of the link. `A` is the peer address type (`SocketAddr` for UDP).
pub struct RobotLink<M, A> {
    keys: LinkKeys,
    config: RobotConfig,
    motor: M,
    /// This robot's session id and next sequence number for its own datagrams.
    id: u64,
    next_seq: u64,
    sessions: Vec<SessionEntry<A>>,
    floor: u64,
    high_water: u64,
    motion: Option<Motion<A>>,
    /// The current or last motion command (for Status).
    last_motion_cmd: (u64, u64),
    counters: RobotCounters,
}

impl<M: Motor, A: Copy + Eq> RobotLink<M, A> {
    /// A robot with session id `id`, whose own datagrams are numbered from `first_seq`, and
    /// which admits new sessions only above `floor` (see the module docs).
    pub fn new(
        keys: LinkKeys,
        config: RobotConfig,
        motor: M,
        id: u64,
        first_seq: u64,
        floor: u64,
    ) -> Self {
        let max_sessions = config.max_sessions.max(1);
        RobotLink {
            keys,
            config: RobotConfig {
                max_sessions,
                ..config
            },
            motor,
            id,
            next_seq: first_seq,
            sessions: Vec::with_capacity(max_sessions),
            floor,
            high_water: floor,
            motion: None,
            last_motion_cmd: (0, 0),
            counters: RobotCounters::default(),
        }
    }

    pub fn counters(&self) -> &RobotCounters {
        &self.counters
    }

    pub fn config(&self) -> &RobotConfig {
        &self.config
    }

    /// New sessions must use sequence numbers above this.
    pub fn floor(&self) -> u64 {
        self.floor
    }

    /// The highest sequence number accepted so far (or the initial floor): persist it and
    /// pass it as `floor` after a restart.
    pub fn high_water(&self) -> u64 {
        self.high_water
    }

    pub fn motor(&self) -> &M {
        &self.motor
    }

    pub fn motor_mut(&mut self) -> &mut M {
        &mut self.motor
    }

    /// Whether a move is running, and whose.
    pub fn moving(&self) -> Option<(u64, u64)> {
        self.motion.map(|m| (m.session, m.seq))
    }

    /// The earliest time at which [`RobotLink::poll`] may have something to do.
    pub fn next_wakeup_us(&self) -> Option<u64> {
        let m = self.motion.as_ref()?;
        let watchdog = m.last_heard_us + self.config.watchdog.as_micros() as u64;
        Some(match self.motor.next_change_us() {
            Some(t) => t.min(watchdog),
            None => watchdog,
        })
    }

    /// Handles one received datagram from `from` at time `now_us`.
    pub fn handle(&mut self, now_us: u64, from: A, data: &[u8], out: &mut RobotOutput<A>) {
        match Repr::decode(&self.keys, Direction::AgentToRobot, data) {
            Ok(r) => {
                let cmd = match r.body {
                    Body::Move(m) => Cmd::Move(m),
                    Body::Stop => Cmd::Stop,
                    Body::Heartbeat => Cmd::Heartbeat,
                    // decode() only returns agent->robot bodies here.
                    Body::Ack(_) | Body::Status(_) => return,
                };
                self.authentic(now_us, from, r.session, r.seq, cmd, data.len(), out);
            }
            Err(WireError::OutOfRange { session, seq, .. }) => {
                self.reject(
                    RejectReason::OutOfRange,
                    data.len(),
                    Some((session, seq)),
                    out,
                );
                self.authentic(now_us, from, session, seq, Cmd::Invalid, data.len(), out);
            }
            Err(e) => self.reject(e.reason(), data.len(), None, out),
        }
    }

    /// Advances time: finishes moves and runs the watchdog.
    pub fn poll(&mut self, now_us: u64, out: &mut RobotOutput<A>) {
        let Some(m) = self.motion else { return };
        match self.motor.poll(now_us) {
            MotorPoll::Running => {
                let silent = now_us.saturating_sub(m.last_heard_us);
                if silent >= self.config.watchdog.as_micros() as u64 {
                    self.motor.stop(now_us);
                    self.motion = None;
                    bump(&mut self.counters.stops_watchdog);
                    bump(&mut self.counters.moves_failed);
                    self.finish(m, Outcome::Failed(FailReason::Watchdog), out);
                    out.event(RobotEvent::Stopped {
                        session: m.session,
                        seq: m.seq,
                        reason: StopReason::Watchdog,
                        preempted: None,
                        silent_us: silent,
                    });
                }
            }
            MotorPoll::Finished(result) => {
                self.motion = None;
                let outcome = match result {
                    Ok(()) => {
                        bump(&mut self.counters.moves_done);
                        Outcome::Done
                    }
                    Err(f) => {
                        bump(&mut self.counters.moves_failed);
                        Outcome::Failed(f)
                    }
                };
                self.finish(m, outcome, out);
                out.event(RobotEvent::Completed {
                    session: m.session,
                    seq: m.seq,
                    outcome,
                });
            }
            MotorPoll::Idle => {
                // The motor lost track of the move (should not happen): report it failed.
                self.motion = None;
                bump(&mut self.counters.moves_failed);
                let outcome = Outcome::Failed(FailReason::Internal);
                self.finish(m, outcome, out);
                out.event(RobotEvent::Completed {
                    session: m.session,
                    seq: m.seq,
                    outcome,
                });
            }
        }
    }

    fn reject(
        &mut self,
        reason: RejectReason,
        len: usize,
        who: Option<(u64, u64)>,
        out: &mut RobotOutput<A>,
    ) {
        bump(&mut self.counters.rejected[reason.as_index()]);
        out.event(RobotEvent::Rejected {
            reason,
            len,
            session: who.map(|w| w.0),
            seq: who.map(|w| w.1),
        });
    }

    fn find(&self, session: u64) -> Option<usize> {
        self.sessions.iter().position(|s| s.id == session)
    }

    /// Admits a new session, evicting the least recently heard one if the table is full.
    fn admit(&mut self, now_us: u64, from: A, session: u64, out: &mut RobotOutput<A>) -> usize {
        let entry = SessionEntry {
            id: session,
            addr: from,
            window: ReplayWindow::new(),
            last_heard_us: now_us,
            last_cmd_seq: None,
            acks: [None; ACK_CACHE],
            next_ack: 0,
        };
        bump(&mut self.counters.sessions_admitted);
        let mut evicted = None;
        let idx = if self.sessions.len() < self.config.max_sessions {
            self.sessions.push(entry);
            self.sessions.len() - 1
        } else {
            let (i, _) = self
                .sessions
                .iter()
                .enumerate()
                .min_by_key(|(_, s)| s.last_heard_us)
                .unwrap_or((0, &self.sessions[0]));
            let old = &self.sessions[i];
            if let Some(h) = old.window.highest() {
                self.floor = self.floor.max(h);
            }
            evicted = Some(old.id);
            bump(&mut self.counters.sessions_evicted);
            self.sessions[i] = entry;
            i
        };
        out.event(RobotEvent::NewSession { session, evicted });
        idx
    }

    fn make(&mut self, body: Body) -> Option<Datagram> {
        let repr = Repr::new(self.id, self.next_seq, body);
        self.next_seq += 1;
        // Acks and Statuses have no range limits, so encoding cannot fail.
        Datagram::encode(&repr, &self.keys).ok()
    }

    fn status(&mut self) -> Option<Datagram> {
        let (state, (session, seq)) = match self.motion {
            Some(m) => (MotionState::Moving, (m.session, m.seq)),
            None => (MotionState::Idle, self.last_motion_cmd),
        };
        let c = &self.counters;
        self.make(Body::Status(Status {
            state,
            session,
            seq,
            executed: c.executed(),
            rejected: c.rejected_total(),
            watchdog_stops: c.stops_watchdog,
        }))
    }

    /// Makes the Ack for (session, seq), caches it in the session's entry (if still known),
    /// and queues it for `to`.
    fn ack(&mut self, to: A, session: u64, seq: u64, outcome: Outcome, out: &mut RobotOutput<A>) {
        // Where the robot now stands still: what its range sensor sees from there.
        let front_mm = match outcome {
            Outcome::Refused(_) => None,
            _ => self.motor.front_range_mm(),
        };
        let Some(d) = self.make(Body::Ack(Ack {
            session,
            seq,
            outcome,
            front_mm,
        })) else {
            return;
        };
        if let Some(i) = self.find(session) {
            self.sessions[i].cache(seq, d);
        }
        out.reply(to, d);
    }

    /// Acks the end of motion `m` to its session's latest address.
    fn finish(&mut self, m: Motion<A>, outcome: Outcome, out: &mut RobotOutput<A>) {
        let to = self
            .find(m.session)
            .map_or(m.addr, |i| self.sessions[i].addr);
        self.ack(to, m.session, m.seq, outcome, out);
    }

    fn refuse(
        &mut self,
        to: A,
        session: u64,
        seq: u64,
        reason: RefuseReason,
        out: &mut RobotOutput<A>,
    ) {
        bump(&mut self.counters.refused);
        self.ack(to, session, seq, Outcome::Refused(reason), out);
        out.event(RobotEvent::Refused {
            session,
            seq,
            reason,
        });
    }

    /// Handles an authenticated datagram (the MAC was good).
    #[allow(clippy::too_many_arguments)]
    fn authentic(
        &mut self,
        now_us: u64,
        from: A,
        session: u64,
        seq: u64,
        cmd: Cmd,
        len: usize,
        out: &mut RobotOutput<A>,
    ) {
        let is_command = !matches!(cmd, Cmd::Heartbeat);
        let idx = match self.find(session) {
            Some(i) => i,
            None if seq <= self.floor => {
                self.reject(RejectReason::StaleSession, len, Some((session, seq)), out);
                return;
            }
            None => self.admit(now_us, from, session, out),
        };

        // 1. Duplicates of handled commands get the same answer again.
        if is_command {
            if let Some(d) = self.sessions[idx].cached(seq) {
                let d = *d;
                bump(&mut self.counters.duplicates);
                out.reply(from, d);
                out.event(RobotEvent::Duplicate { session, seq });
                return;
            }
            if self
                .motion
                .is_some_and(|m| m.session == session && m.seq == seq)
            {
                bump(&mut self.counters.duplicates);
                if let Some(d) = self.status() {
                    out.reply(from, d);
                }
                out.event(RobotEvent::Duplicate { session, seq });
                return;
            }
        }

        // 2. The replay window.
        let e = &mut self.sessions[idx];
        if let Err(reason) = e.window.accept(seq) {
            self.reject(reason, len, Some((session, seq)), out);
            return;
        }
        e.last_heard_us = now_us;
        e.addr = from;
        self.high_water = self.high_water.max(seq);
        if let Some(m) = self.motion.as_mut()
            && m.session == session
        {
            m.last_heard_us = now_us;
            m.addr = from;
        }

        if !is_command {
            bump(&mut self.counters.heartbeats);
            if let Some(d) = self.status() {
                out.reply(from, d);
            }
            return;
        }

        // 3. A command older than the session's last one must not run after it.
        let e = &mut self.sessions[idx];
        if e.last_cmd_seq.is_some_and(|last| seq < last) {
            self.refuse(from, session, seq, RefuseReason::Superseded, out);
            return;
        }
        e.last_cmd_seq = Some(seq);

        match cmd {
            Cmd::Heartbeat => {}
            Cmd::Invalid => self.refuse(from, session, seq, RefuseReason::OutOfRange, out),
            Cmd::Stop => {
                let preempted = self.motion.take();
                self.motor.stop(now_us);
                bump(&mut self.counters.stops_command);
                self.last_motion_cmd = (session, seq);
                if let Some(m) = preempted {
                    bump(&mut self.counters.moves_failed);
                    self.finish(m, Outcome::Failed(FailReason::Preempted), out);
                }
                self.ack(from, session, seq, Outcome::Done, out);
                out.event(RobotEvent::Stopped {
                    session,
                    seq,
                    reason: StopReason::Command,
                    preempted: preempted.map(|m| (m.session, m.seq)),
                    silent_us: 0,
                });
            }
            Cmd::Move(mv) => {
                if self.motion.is_some() {
                    self.refuse(from, session, seq, RefuseReason::Busy, out);
                    return;
                }
                if let Err(reason) = self.motor.start(now_us, mv) {
                    self.refuse(from, session, seq, reason, out);
                    return;
                }
                self.motion = Some(Motion {
                    session,
                    seq,
                    addr: from,
                    last_heard_us: now_us,
                });
                self.last_motion_cmd = (session, seq);
                bump(&mut self.counters.moves_started);
                out.event(RobotEvent::Executed {
                    session,
                    seq,
                    cmd: mv,
                });
                // Confirm at once; the Ack follows when the move ends.
                if let Some(d) = self.status() {
                    out.reply(from, d);
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::super::SimMotor;
    use super::*;
    use crate::wire::{Key, MAX_DATAGRAM};

    const MS: u64 = 1000;
    type Robot = RobotLink<SimMotor, u8>;

    fn keys() -> LinkKeys {
        LinkKeys::new(&Key::from_bytes([3; 32]))
    }

    fn robot() -> Robot {
        RobotLink::new(
            keys(),
            RobotConfig::default(),
            SimMotor::new(1.0),
            0xabc,
            1,
            1000,
        )
    }

    fn dgram(session: u64, seq: u64, body: Body) -> Vec<u8> {
        let mut buf = [0u8; MAX_DATAGRAM];
        let n = Repr::new(session, seq, body)
            .encode(&keys(), &mut buf)
            .unwrap();
        buf[..n].to_vec()
    }

    fn mv(turn: i8, fwd: u16) -> Body {
        Body::Move(MoveCmd {
            turn_deg: turn,
            forward_mm: fwd,
        })
    }

    fn replies(out: &RobotOutput<u8>) -> Vec<Body> {
        out.replies
            .iter()
            .map(|(_, d)| {
                Repr::decode(&keys(), Direction::RobotToAgent, d.as_bytes())
                    .unwrap()
                    .body
            })
            .collect()
    }

    fn feed(r: &mut Robot, now: u64, data: &[u8]) -> RobotOutput<u8> {
        let mut out = RobotOutput::new();
        r.handle(now, 1, data, &mut out);
        out
    }

    fn tick(r: &mut Robot, now: u64) -> RobotOutput<u8> {
        let mut out = RobotOutput::new();
        r.poll(now, &mut out);
        out
    }

    fn acks(out: &RobotOutput<u8>) -> Vec<Ack> {
        replies(out)
            .into_iter()
            .filter_map(|b| match b {
                Body::Ack(a) => Some(a),
                _ => None,
            })
            .collect()
    }

    #[test]
    fn a_move_runs_once_and_duplicates_get_the_identical_ack() {
        let mut r = robot();
        let m = dgram(7, 5000, mv(10, 100));
        let out = feed(&mut r, 0, &m);
        assert!(matches!(
            out.events[1],
            RobotEvent::Executed { seq: 5000, .. }
        ));
        assert!(
            matches!(replies(&out)[0], Body::Status(s) if s.state == MotionState::Moving && s.seq == 5000)
        );
        // A duplicate while running: a Status, no second start.
        let out = feed(&mut r, 10 * MS, &m);
        assert_eq!(
            out.events[0],
            RobotEvent::Duplicate {
                session: 7,
                seq: 5000
            }
        );
        assert_eq!(r.counters().moves_started, 1);

        let d = MoveCmd {
            turn_deg: 10,
            forward_mm: 100,
        }
        .pepper_duration()
        .as_micros() as u64;
        // Keep the watchdog fed until the move ends.
        let mut t = 0;
        let mut seq = 5001;
        while t + 100 * MS < d {
            t += 100 * MS;
            feed(&mut r, t, &dgram(7, seq, Body::Heartbeat));
            seq += 1;
            assert!(tick(&mut r, t).replies.is_empty());
        }
        let out = tick(&mut r, d);
        assert_eq!(
            acks(&out),
            vec![Ack {
                session: 7,
                seq: 5000,
                outcome: Outcome::Done,
                front_mm: None,
            }]
        );
        let first = out.replies[0].1.as_bytes().to_vec();
        // The duplicate after completion gets the byte-identical Ack.
        let out = feed(&mut r, d + MS, &m);
        assert_eq!(out.replies[0].1.as_bytes(), &first[..]);
        assert_eq!(r.counters().moves_started, 1);
        assert_eq!(r.counters().moves_done, 1);
        assert_eq!(r.counters().duplicates, 2);
    }

    #[test]
    fn the_watchdog_stops_a_silent_move_after_exactly_500_ms() {
        let mut r = robot();
        feed(&mut r, 0, &dgram(7, 5000, mv(0, 1000)));
        feed(&mut r, 200 * MS, &dgram(7, 5001, Body::Heartbeat));
        // A replayed heartbeat must not keep the robot moving.
        let out = feed(&mut r, 400 * MS, &dgram(7, 5001, Body::Heartbeat));
        assert!(matches!(
            out.events[0],
            RobotEvent::Rejected {
                reason: RejectReason::Replay,
                ..
            }
        ));
        // Another session's heartbeat does not feed this move's watchdog either.
        feed(&mut r, 500 * MS, &dgram(8, 6000, Body::Heartbeat));
        assert_eq!(r.next_wakeup_us(), Some(700 * MS));
        assert!(tick(&mut r, 699 * MS).events.is_empty());
        let out = tick(&mut r, 700 * MS);
        assert_eq!(
            out.events[0],
            RobotEvent::Stopped {
                session: 7,
                seq: 5000,
                reason: StopReason::Watchdog,
                preempted: None,
                silent_us: 500 * MS
            }
        );
        assert_eq!(
            acks(&out),
            vec![Ack {
                session: 7,
                seq: 5000,
                outcome: Outcome::Failed(FailReason::Watchdog),
                front_mm: None,
            }]
        );
        assert!(r.moving().is_none());
        assert_eq!(r.motor().running(), None);
        assert_eq!(r.counters().stops_watchdog, 1);
    }

    #[test]
    fn stop_preempts_a_running_move_and_old_commands_cannot_restart_it() {
        let mut r = robot();
        feed(&mut r, 0, &dgram(7, 5000, mv(0, 1000)));
        let out = feed(&mut r, 100 * MS, &dgram(7, 5002, Body::Stop));
        assert_eq!(
            acks(&out),
            vec![
                Ack {
                    session: 7,
                    seq: 5000,
                    outcome: Outcome::Failed(FailReason::Preempted),
                    front_mm: None,
                },
                Ack {
                    session: 7,
                    seq: 5002,
                    outcome: Outcome::Done,
                    front_mm: None,
                },
            ]
        );
        assert!(matches!(
            out.events[0],
            RobotEvent::Stopped {
                reason: StopReason::Command,
                preempted: Some((7, 5000)),
                ..
            }
        ));
        assert_eq!(r.motor().running(), None);
        // A delayed Move numbered before the Stop is refused, not run.
        let out = feed(&mut r, 150 * MS, &dgram(7, 5001, mv(10, 0)));
        assert_eq!(
            acks(&out)[0].outcome,
            Outcome::Refused(RefuseReason::Superseded)
        );
        assert_eq!(r.counters().moves_started, 1);
        // A Stop from another session also stops a move.
        feed(&mut r, 200 * MS, &dgram(7, 5003, mv(10, 0)));
        assert!(r.moving().is_some());
        feed(&mut r, 210 * MS, &dgram(9, 9000, Body::Stop));
        assert!(r.moving().is_none());
    }

    #[test]
    fn a_second_move_while_moving_is_refused_busy() {
        let mut r = robot();
        feed(&mut r, 0, &dgram(7, 5000, mv(0, 1000)));
        let out = feed(&mut r, 10 * MS, &dgram(8, 6000, mv(0, 100)));
        assert_eq!(acks(&out)[0].outcome, Outcome::Refused(RefuseReason::Busy));
        assert_eq!(r.counters().refused, 1);
    }

    #[test]
    fn forged_and_malformed_datagrams_are_counted_and_never_move() {
        let mut r = robot();
        let good = dgram(7, 5000, mv(10, 100));
        let other = LinkKeys::new(&Key::from_bytes([4; 32]));
        let mut buf = [0u8; MAX_DATAGRAM];
        let n = Repr::new(7, 5000, mv(10, 100))
            .encode(&other, &mut buf)
            .unwrap();
        feed(&mut r, 0, &buf[..n]);
        feed(&mut r, 0, &good[..good.len() - 3]);
        feed(&mut r, 0, &[0u8; 200]);
        let mut v = good.clone();
        v[0] = 9;
        feed(&mut r, 0, &v);
        // A robot->agent datagram reflected back.
        feed(
            &mut r,
            0,
            &dgram(
                7,
                5000,
                Body::Ack(Ack {
                    session: 7,
                    seq: 1,
                    outcome: Outcome::Done,
                    front_mm: None,
                }),
            ),
        );
        let c = r.counters();
        assert_eq!(c.rejected(RejectReason::BadMac), 1);
        assert_eq!(c.rejected(RejectReason::Truncated), 1);
        assert_eq!(c.rejected(RejectReason::Oversized), 1);
        assert_eq!(c.rejected(RejectReason::WrongVersion), 1);
        assert_eq!(c.rejected(RejectReason::WrongDirection), 1);
        assert_eq!(c.moves_started, 0);
        assert_eq!(r.motor().running(), None);
        assert_eq!(
            c.sessions_admitted, 0,
            "unauthenticated data never creates state"
        );
    }

    #[test]
    fn evicted_and_pre_restart_sessions_cannot_be_replayed() {
        let cfg = RobotConfig {
            max_sessions: 2,
            ..RobotConfig::default()
        };
        let mut r: Robot = RobotLink::new(keys(), cfg, SimMotor::new(1000.0), 1, 1, 0);
        let old = dgram(1, 1000, mv(0, 10));
        feed(&mut r, 0, &old);
        tick(&mut r, 100 * MS);
        // Two newer sessions (later processes: larger clock-based numbers) push session 1 out.
        feed(&mut r, 200 * MS, &dgram(2, 2000, Body::Heartbeat));
        let out = feed(&mut r, 300 * MS, &dgram(3, 3000, Body::Heartbeat));
        assert_eq!(
            out.events[0],
            RobotEvent::NewSession {
                session: 3,
                evicted: Some(1)
            }
        );
        assert_eq!(r.floor(), 1000);
        let out = feed(&mut r, 400 * MS, &old);
        assert!(matches!(
            out.events[0],
            RobotEvent::Rejected {
                reason: RejectReason::StaleSession,
                ..
            }
        ));
        // A fresh process still gets in.
        let out = feed(&mut r, 500 * MS, &dgram(4, 4000, mv(0, 10)));
        assert!(matches!(
            out.events[1],
            RobotEvent::Executed { session: 4, .. }
        ));
        assert_eq!(r.counters().moves_started, 2);

        // After a restart with the persisted high-water mark, nothing old gets in.
        let hw = r.high_water();
        assert_eq!(hw, 4000);
        let mut r2: Robot = RobotLink::new(keys(), cfg, SimMotor::new(1.0), 2, 1, hw);
        for d in [
            old,
            dgram(4, 4000, mv(0, 10)),
            dgram(3, 3000, Body::Heartbeat),
        ] {
            let out = feed(&mut r2, 0, &d);
            assert!(matches!(
                out.events[0],
                RobotEvent::Rejected {
                    reason: RejectReason::StaleSession,
                    ..
                }
            ));
        }
        assert_eq!(r2.counters().moves_started, 0);
    }

    #[test]
    fn authenticated_out_of_range_moves_are_refused_by_seq() {
        let mut r = robot();
        // turn 15: a key holder with a bug.
        let mut frame = vec![crate::wire::VERSION, 7, 0xb8, 0x27, 0, 15, 0];
        let tag = keys().tag(Direction::AgentToRobot, &frame);
        frame.extend_from_slice(&tag);
        let out = feed(&mut r, 0, &frame);
        assert_eq!(
            acks(&out),
            vec![Ack {
                session: 7,
                seq: 5048,
                outcome: Outcome::Refused(RefuseReason::OutOfRange),
                front_mm: None,
            }]
        );
        assert_eq!(r.counters().rejected(RejectReason::OutOfRange), 1);
        assert_eq!(r.counters().moves_started, 0);
    }
}
