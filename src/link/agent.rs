//! The agent side of the link: [`AgentCore`], a sans-IO state machine (retransmission with
//! backoff, heartbeats, matching Acks, giving up), and [`AgentLink`], which runs it over a
//! [`Transport`] with a [`Clock`]. `navcam send` uses `send_and_wait`; the continuous agent
//! uses `start` + `poll` (non-blocking) or `wait` (bounded blocking), which also pump the
//! heartbeats while a move runs.

use super::window::ReplayWindow;
use super::{Datagram, RECV_BUF, Transport, bump};
use crate::clock::Clock;
use crate::nav::MoveCmd;
use crate::wire::{
    Body, Direction, FailReason, LinkKeys, MAX_DATAGRAM, MotionState, Outcome, RefuseReason,
    RejectReason, Repr, WireError,
};
use serde_json::json;
use std::io;
use std::time::Duration;

/// A command for the robot.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Command {
    Move(MoveCmd),
    Stop,
}

impl Command {
    fn body(self) -> Body {
        match self {
            Command::Move(m) => Body::Move(m),
            Command::Stop => Body::Stop,
        }
    }
}

/// Agent-side timing.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AgentConfig {
    /// Retransmissions of an unconfirmed command before giving up (`no_ack`).
    pub retries: u32,
    /// First retransmission timeout.
    pub rto_initial: Duration,
    /// The timeout grows by `backoff` per retransmission up to this.
    pub rto_max: Duration,
    pub backoff: f64,
    /// Heartbeat period while a move is pending; capped at 200 ms (5 Hz).
    pub heartbeat_interval: Duration,
    /// Give up on a confirmed move when the robot has said nothing for this long.
    pub silence_timeout: Duration,
    /// Give up on a confirmed move this long after twice its expected duration.
    pub move_margin: Duration,
}

impl Default for AgentConfig {
    fn default() -> Self {
        AgentConfig {
            retries: 16,
            rto_initial: Duration::from_millis(50),
            rto_max: Duration::from_millis(400),
            backoff: 1.5,
            heartbeat_interval: Duration::from_millis(50),
            silence_timeout: Duration::from_secs(1),
            move_margin: Duration::from_secs(2),
        }
    }
}

/// The heartbeat period never exceeds this (the issue asks for at least 5 Hz).
pub const MAX_HEARTBEAT_INTERVAL: Duration = Duration::from_millis(200);

/// How a command ended, as the agent saw it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SendOutcome {
    Done,
    Refused(RefuseReason),
    Failed(FailReason),
    /// No answer after all retries (or the robot went silent during a move).
    NoAck,
}

impl SendOutcome {
    /// `"done"`, `"refused"`, `"failed"` or `"no_ack"`.
    pub fn name(self) -> &'static str {
        match self {
            SendOutcome::Done => "done",
            SendOutcome::Refused(_) => "refused",
            SendOutcome::Failed(_) => "failed",
            SendOutcome::NoAck => "no_ack",
        }
    }

    pub fn reason(self) -> Option<&'static str> {
        match self {
            SendOutcome::Refused(r) => Some(r.name()),
            SendOutcome::Failed(f) => Some(f.name()),
            _ => None,
        }
    }
}

impl From<Outcome> for SendOutcome {
    fn from(o: Outcome) -> Self {
        match o {
            Outcome::Done => SendOutcome::Done,
            Outcome::Refused(r) => SendOutcome::Refused(r),
            Outcome::Failed(f) => SendOutcome::Failed(f),
        }
    }
}

/// The result of one command.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct SendReport {
    pub session: u64,
    pub seq: u64,
    pub outcome: SendOutcome,
    /// Retransmissions of the command datagram.
    pub retries: u32,
    /// First transmission to Ack (None for `no_ack`).
    pub rtt: Option<Duration>,
    /// Heartbeats sent while the command was pending.
    pub heartbeats: u32,
    /// The robot's front range reading that came with the Ack ([`crate::wire::Ack::front_mm`]).
    pub front_mm: Option<[u16; 7]>,
}

impl SendReport {
    /// [`SendReport::front_mm`] in metres.
    pub fn front_m(&self) -> Option<crate::nav::FreeSpace> {
        self.front_mm.map(|f| f.map(|mm| mm as f32 / 1000.0))
    }

    /// The `navcam send` output line.
    pub fn to_json(&self) -> serde_json::Value {
        json!({
            "outcome": self.outcome.name(),
            "reason": self.outcome.reason(),
            "retries": self.retries,
            "rtt_ms": self.rtt.map(|d| (d.as_secs_f64() * 1e6).round() / 1e3),
            "session": format!("{:016x}", self.session),
            "seq": self.seq,
            "heartbeats": self.heartbeats,
            "front_mm": self.front_mm,
        })
    }
}

/// What the agent side counts.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct AgentCounters {
    pub commands: u32,
    pub datagrams_sent: u32,
    pub send_errors: u32,
    pub retransmissions: u32,
    pub heartbeats: u32,
    pub acks: u32,
    pub statuses: u32,
    /// Acks for commands no longer pending (late duplicates, abandoned moves).
    pub stray_acks: u32,
    pub no_acks: u32,
    /// Pending moves replaced by a Stop before their Ack came.
    pub abandoned: u32,
    /// Rejected robot datagrams, indexed by [`RejectReason::as_index`].
    pub rejected: [u32; RejectReason::ALL.len()],
}

/// Errors of the agent-side link.
#[derive(Debug, thiserror::Error)]
pub enum LinkError {
    #[error("a command (seq {seq}) is still pending; wait for it or send Stop")]
    Busy { seq: u64 },
    #[error("cannot encode the command: {0}")]
    Encode(#[from] WireError),
    #[error("socket error: {0}")]
    Io(#[from] io::Error),
}

#[derive(Clone, Copy, Debug)]
struct Pending {
    seq: u64,
    cmd: Command,
    dgram: Datagram,
    first_tx_us: Option<u64>,
    last_tx_us: u64,
    next_tx_us: u64,
    rto_us: u64,
    retries: u32,
    confirmed: bool,
    last_heard_us: u64,
    deadline_us: u64,
    next_hb_us: u64,
    heartbeats: u32,
    /// The outcome and when it was known.
    result: Option<(SendOutcome, u64)>,
    /// The Ack's range reading.
    front_mm: Option<[u16; 7]>,
}

/// A random, non-zero 64-bit session id.
pub fn fresh_session_id() -> u64 {
    loop {
        let id: u64 = rand::random();
        if id != 0 {
            return id;
        }
    }
}

/// The wall-clock time in microseconds since the Unix epoch: where a new session's sequence
/// numbers start (see the module docs of `link`).
pub fn wallclock_seq_base() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_micros() as u64)
        .unwrap_or(1)
        .max(1)
}

fn us(d: Duration) -> u64 {
    d.as_micros() as u64
}

/// The agent's protocol logic without sockets or clocks: feed it the time and received
/// datagrams, ask it what to transmit and whether the command is finished.
#[derive(Debug)]
pub struct AgentCore {
    keys: LinkKeys,
    config: AgentConfig,
    session: u64,
    next_seq: u64,
    robot_window: ReplayWindow,
    pending: Option<Pending>,
    counters: AgentCounters,
}

impl AgentCore {
    /// An agent session `session` whose datagrams are numbered from `first_seq`.
    pub fn new(keys: LinkKeys, config: AgentConfig, session: u64, first_seq: u64) -> AgentCore {
        AgentCore {
            keys,
            config: AgentConfig {
                heartbeat_interval: config.heartbeat_interval.min(MAX_HEARTBEAT_INTERVAL),
                backoff: if config.backoff.is_finite() && config.backoff >= 1.0 {
                    config.backoff
                } else {
                    1.0
                },
                ..config
            },
            session,
            next_seq: first_seq,
            robot_window: ReplayWindow::new(),
            pending: None,
            counters: AgentCounters::default(),
        }
    }

    pub fn session(&self) -> u64 {
        self.session
    }

    pub fn config(&self) -> &AgentConfig {
        &self.config
    }

    pub fn counters(&self) -> &AgentCounters {
        &self.counters
    }

    /// The pending command's sequence number, while it is unfinished.
    pub fn pending(&self) -> Option<u64> {
        self.pending
            .as_ref()
            .filter(|p| p.result.is_none())
            .map(|p| p.seq)
    }

    /// Starts a new session (new id, numbers from `first_seq` or above), dropping any
    /// pending command: use after the robot restarted and refuses the old session.
    pub fn new_session(&mut self, session: u64, first_seq: u64) {
        self.session = session;
        self.next_seq = self.next_seq.max(first_seq);
        self.robot_window = ReplayWindow::new();
        self.pending = None;
    }

    /// Queues `cmd` for transmission at `now_us`; returns its sequence number. A Stop
    /// replaces a pending Move (whose Ack is then ignored); a Move while another command is
    /// pending is refused with [`LinkError::Busy`].
    pub fn start(&mut self, now_us: u64, cmd: Command) -> Result<u64, LinkError> {
        if let Some(p) = self.pending.as_ref().filter(|p| p.result.is_none()) {
            match (cmd, p.cmd) {
                (Command::Stop, Command::Move(_)) => bump(&mut self.counters.abandoned),
                _ => return Err(LinkError::Busy { seq: p.seq }),
            }
        }
        let seq = self.next_seq;
        let dgram = Datagram::encode(&Repr::new(self.session, seq, cmd.body()), &self.keys)?;
        self.next_seq += 1;
        bump(&mut self.counters.commands);
        self.pending = Some(Pending {
            seq,
            cmd,
            dgram,
            first_tx_us: None,
            last_tx_us: now_us,
            next_tx_us: now_us,
            rto_us: us(self.config.rto_initial),
            retries: 0,
            confirmed: false,
            last_heard_us: now_us,
            deadline_us: u64::MAX,
            next_hb_us: u64::MAX,
            heartbeats: 0,
            result: None,
            front_mm: None,
        });
        Ok(seq)
    }

    /// Applies the give-up rules at `now_us`.
    fn update(&mut self, now_us: u64) {
        let silence = us(self.config.silence_timeout);
        let retries = self.config.retries;
        let Some(p) = self.pending.as_mut() else {
            return;
        };
        if p.result.is_some() || p.first_tx_us.is_none() {
            return;
        }
        let give_up = if p.confirmed {
            now_us >= p.last_heard_us.saturating_add(silence) || now_us >= p.deadline_us
        } else {
            p.retries >= retries && now_us >= p.next_tx_us
        };
        if give_up {
            p.result = Some((SendOutcome::NoAck, now_us));
            bump(&mut self.counters.no_acks);
        }
    }

    /// The next datagram to transmit at `now_us`, written into `buf`; call until `None`.
    pub fn poll_transmit(&mut self, now_us: u64, buf: &mut [u8; MAX_DATAGRAM]) -> Option<usize> {
        self.update(now_us);
        let hb_interval = us(self.config.heartbeat_interval);
        let rto_max = us(self.config.rto_max);
        let backoff = self.config.backoff;
        let p = self.pending.as_mut().filter(|p| p.result.is_none())?;
        if now_us >= p.next_tx_us {
            if p.first_tx_us.is_none() {
                p.first_tx_us = Some(now_us);
                p.next_hb_us = now_us + hb_interval;
            } else {
                p.retries += 1;
                bump(&mut self.counters.retransmissions);
            }
            p.last_tx_us = now_us;
            if p.confirmed {
                // Confirmed: retransmit only when a Status says the move is over.
                p.next_tx_us = u64::MAX;
            } else {
                p.next_tx_us = now_us + p.rto_us;
                p.rto_us = ((p.rto_us as f64 * backoff) as u64).min(rto_max);
            }
            bump(&mut self.counters.datagrams_sent);
            let bytes = p.dgram.as_bytes();
            buf[..bytes.len()].copy_from_slice(bytes);
            return Some(bytes.len());
        }
        if matches!(p.cmd, Command::Move(_)) && now_us >= p.next_hb_us {
            p.next_hb_us = now_us + hb_interval;
            p.heartbeats += 1;
            let seq = self.next_seq;
            self.next_seq += 1;
            bump(&mut self.counters.heartbeats);
            bump(&mut self.counters.datagrams_sent);
            return Repr::new(self.session, seq, Body::Heartbeat)
                .encode(&self.keys, buf)
                .ok();
        }
        None
    }

    /// Handles a datagram from the robot.
    pub fn on_datagram(&mut self, now_us: u64, data: &[u8]) -> Result<(), RejectReason> {
        let r = match Repr::decode(&self.keys, Direction::RobotToAgent, data) {
            Ok(r) => r,
            Err(e) => {
                bump(&mut self.counters.rejected[e.reason().as_index()]);
                return Err(e.reason());
            }
        };
        if let Err(reason) = self.robot_window.accept(r.seq) {
            bump(&mut self.counters.rejected[reason.as_index()]);
            return Err(reason);
        }
        let rto_initial = us(self.config.rto_initial);
        let margin = us(self.config.move_margin);
        let pending = self.pending.as_mut().filter(|p| p.result.is_none());
        match r.body {
            Body::Ack(a) => match pending {
                Some(p) if a.session == self.session && a.seq == p.seq => {
                    p.result = Some((a.outcome.into(), now_us));
                    p.front_mm = a.front_mm;
                    bump(&mut self.counters.acks);
                }
                _ => bump(&mut self.counters.stray_acks),
            },
            Body::Status(s) => {
                bump(&mut self.counters.statuses);
                let Some(p) = pending else { return Ok(()) };
                let Command::Move(mv) = p.cmd else {
                    return Ok(());
                };
                p.last_heard_us = now_us;
                let mine = s.session == self.session && s.seq == p.seq;
                if mine && !p.confirmed {
                    p.confirmed = true;
                    p.deadline_us = now_us + 2 * us(mv.pepper_duration()) + margin;
                    p.next_tx_us = u64::MAX;
                }
                if p.confirmed && !(mine && s.state == MotionState::Moving) {
                    // The move is over but its Ack was lost: ask again (the robot re-sends
                    // the cached Ack), at most once per initial timeout.
                    p.next_tx_us = now_us.max(p.last_tx_us + rto_initial);
                }
            }
            // decode() only returns robot->agent bodies here.
            _ => {}
        }
        Ok(())
    }

    /// The finished command's report, once (call after `on_datagram` or when time passed).
    pub fn poll_outcome(&mut self, now_us: u64) -> Option<SendReport> {
        self.update(now_us);
        let p = self.pending.as_ref()?;
        let (outcome, at) = p.result?;
        let report = SendReport {
            session: self.session,
            seq: p.seq,
            outcome,
            retries: p.retries,
            rtt: match outcome {
                SendOutcome::NoAck => None,
                _ => p
                    .first_tx_us
                    .map(|t| Duration::from_micros(at.saturating_sub(t))),
            },
            heartbeats: p.heartbeats,
            front_mm: p.front_mm,
        };
        self.pending = None;
        Some(report)
    }

    /// When `poll_transmit` or `poll_outcome` next has something to do (None: idle).
    pub fn next_wakeup_us(&self) -> Option<u64> {
        let p = self.pending.as_ref()?;
        if p.result.is_some() {
            return Some(0);
        }
        let mut t = p.next_tx_us;
        if p.first_tx_us.is_some() {
            if matches!(p.cmd, Command::Move(_)) {
                t = t.min(p.next_hb_us);
            }
            if p.confirmed {
                t = t
                    .min(
                        p.last_heard_us
                            .saturating_add(us(self.config.silence_timeout)),
                    )
                    .min(p.deadline_us);
            }
        }
        Some(t)
    }
}

/// [`AgentCore`] over a [`Transport`], timed by a [`Clock`].
pub struct AgentLink<T: Transport, C: Clock> {
    core: AgentCore,
    transport: T,
    robot: T::Addr,
    clock: C,
    tx: [u8; MAX_DATAGRAM],
    rx: [u8; RECV_BUF],
}

impl<T: Transport, C: Clock> AgentLink<T, C> {
    /// A link to `robot` with a fresh session (random id, clock-based numbers).
    pub fn new(
        transport: T,
        robot: T::Addr,
        keys: LinkKeys,
        clock: C,
        config: AgentConfig,
    ) -> Self {
        let core = AgentCore::new(keys, config, fresh_session_id(), wallclock_seq_base());
        Self::with_core(core, transport, robot, clock)
    }

    pub fn with_core(core: AgentCore, transport: T, robot: T::Addr, clock: C) -> Self {
        AgentLink {
            core,
            transport,
            robot,
            clock,
            tx: [0; MAX_DATAGRAM],
            rx: [0; RECV_BUF],
        }
    }

    pub fn core(&self) -> &AgentCore {
        &self.core
    }

    pub fn core_mut(&mut self) -> &mut AgentCore {
        &mut self.core
    }

    pub fn counters(&self) -> &AgentCounters {
        self.core.counters()
    }

    pub fn session(&self) -> u64 {
        self.core.session()
    }

    /// Starts a fresh session (see [`AgentCore::new_session`]).
    pub fn new_session(&mut self) {
        self.core
            .new_session(fresh_session_id(), wallclock_seq_base());
    }

    /// Starts `cmd` without waiting; drive it with [`AgentLink::poll`] or [`AgentLink::wait`].
    pub fn start(&mut self, cmd: Command) -> Result<u64, LinkError> {
        let seq = self.core.start(self.clock.now_us(), cmd)?;
        self.transmit();
        Ok(seq)
    }

    fn transmit(&mut self) {
        while let Some(n) = self.core.poll_transmit(self.clock.now_us(), &mut self.tx) {
            if let Err(e) = self.transport.send_to(&self.tx[..n], self.robot) {
                // A lost datagram as far as the protocol is concerned; it will be retried.
                log::debug!("send to {:?} failed: {e}", self.robot);
                bump(&mut self.core.counters.send_errors);
            }
        }
    }

    fn receive(&mut self, timeout: Duration) -> Result<bool, LinkError> {
        match self.transport.recv_from(&mut self.rx, timeout)? {
            Some((n, from)) => {
                if from == self.robot {
                    let now = self.clock.now_us();
                    let _ = self.core.on_datagram(now, &self.rx[..n]);
                }
                Ok(true)
            }
            None => Ok(false),
        }
    }

    /// Non-blocking: sends what is due (retransmissions, heartbeats), reads what arrived,
    /// and returns the report once the pending command is finished.
    pub fn poll(&mut self) -> Result<Option<SendReport>, LinkError> {
        self.transmit();
        while self.receive(Duration::ZERO)? {}
        self.transmit();
        Ok(self.core.poll_outcome(self.clock.now_us()))
    }

    /// Drives the pending command for at most `max`; returns its report if it finished.
    pub fn wait(&mut self, max: Duration) -> Result<Option<SendReport>, LinkError> {
        let end = self.clock.now_us().saturating_add(us(max));
        loop {
            self.transmit();
            let now = self.clock.now_us();
            if let Some(r) = self.core.poll_outcome(now) {
                return Ok(Some(r));
            }
            if now >= end || self.core.pending().is_none() {
                return Ok(None);
            }
            let wake = self.core.next_wakeup_us().unwrap_or(end).min(end);
            self.receive(Duration::from_micros(wake.saturating_sub(now)))?;
        }
    }

    /// Sends `cmd` and blocks until it is acknowledged or given up.
    pub fn send_and_wait(&mut self, cmd: Command) -> Result<SendReport, LinkError> {
        self.start(cmd)?;
        loop {
            if let Some(r) = self.wait(Duration::from_secs(1))? {
                return Ok(r);
            }
        }
    }
}
