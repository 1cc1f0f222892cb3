//! The command link over UDP: the agent side ([`AgentLink`], built on the sans-IO
//! [`AgentCore`]), the robot side ([`RobotLink`], a pure state machine shared by
//! `navcam robot-sim` and mirrored by the Pepper bridge), the [`Transport`] they run on, and a
//! fault-injecting transport wrapper ([`FaultInjector`]) for lossy-network tests.
//!
//! # Protocol
//!
//! * The agent sends a command (Move or Stop) and retransmits the *identical* datagram with
//!   exponential backoff ([`AgentConfig`]) until the robot confirms it, giving up with
//!   `no_ack` after a bounded number of retries.
//! * The robot confirms a Move at once with a `Status { Moving, session, seq }` and sends
//!   `Ack { session, seq, outcome }` when the move ends (Done, or Failed: watchdog, preempted by
//!   Stop, move failed). Stop and refused commands are acked at once.
//! * While a move is pending the agent sends a Heartbeat every 50 ms (20 Hz, configurable,
//!   at least 5 Hz); the robot answers each with a Status. If that Status shows the robot is
//!   no longer running the agent's move (the Ack was lost), the agent retransmits the command
//!   and the robot re-sends the cached, byte-identical Ack.
//! * The robot's watchdog stops a move when nothing fresh and authentic came from the move's
//!   session for [`RobotConfig::watchdog`] (500 ms). Duplicates and replays never feed it.
//!
//! # Sessions, sequence numbers and replay
//!
//! Every agent process picks a random 64-bit **session id**. Its **sequence numbers** start at
//! the wall-clock time in microseconds since the Unix epoch and grow by one per datagram
//! (commands and heartbeats alike); retransmissions reuse the command's number. A session
//! that starts later therefore uses larger numbers than any earlier session ever reached
//! (an agent would need a million datagrams per second to catch up with the clock).
//!
//! The robot keeps a bounded table of recent sessions ([`RobotConfig::max_sessions`], least
//! recently heard evicted first). Each entry has a [`ReplayWindow`] of 256 sequence numbers,
//! the session's last command number and a cache of its last acks. Rules, in order:
//!
//! 1. A command whose (session, seq) is in the ack cache gets the identical cached Ack again;
//!    a duplicate of the running move gets a Status. Neither runs anything twice.
//! 2. A number already seen is a `replay`; one below the window is `stale`.
//! 3. A command older than the session's last command is refused as `superseded` (a delayed
//!    Move must not restart motion after a Stop).
//! 4. A session not in the table is admitted only if its number is above the robot's
//!    **floor**; otherwise it is a `stale_session`. When a session is evicted, the floor rises
//!    to the highest number it used, so a forgotten session can never be replayed, while a
//!    new process (larger, clock-based numbers) always gets in.
//!
//! Across robot restarts the floor is restored from a state file (`robot-sim --state FILE`,
//! the bridge's `--state`), written whenever a command is accepted; without one it starts at
//! the robot's wall clock minus an allowed clock skew. A session begun before the restart may
//! then be refused (`stale_session`, reported `no_ack` by the agent), and the agent starts a
//! new session. The scheme assumes the agent's clock does not run backwards by more than the
//! skew between processes (the Pi keeps time across reboots with `fake-hwclock` or NTP).
//!
//! Agent side, the robot's replies carry the robot's own clock-based numbers; the agent keeps a
//! [`ReplayWindow`] over them and only takes an Ack that names its own session and pending seq.

mod agent;
mod fault;
mod robot;
mod server;
mod sim;
pub mod state;
mod window;

pub use agent::{
    AgentConfig, AgentCore, AgentCounters, AgentLink, Command, LinkError, SendOutcome, SendReport,
    fresh_session_id, wallclock_seq_base,
};
pub use fault::{FaultConfig, FaultInjector, FaultStats};
pub use robot::{
    Motor, MotorPoll, RobotConfig, RobotCounters, RobotEvent, RobotLink, RobotOutput, StopReason,
};
pub use server::serve;
pub use sim::SimMotor;
pub use window::{ReplayWindow, WINDOW};

use crate::wire::{LinkKeys, MAX_DATAGRAM, Repr, WireError};
use std::io;
use std::net::{SocketAddr, ToSocketAddrs, UdpSocket};
use std::time::Duration;

/// Receive buffers hold a full Ethernet payload, so oversized datagrams are seen (and
/// counted) rather than silently cut to [`MAX_DATAGRAM`].
pub const RECV_BUF: usize = 1536;

/// An encoded, tagged datagram in a fixed-size buffer.
#[derive(Clone, Copy)]
pub struct Datagram {
    buf: [u8; MAX_DATAGRAM],
    len: usize,
}

impl Datagram {
    /// Encodes `repr` (see [`Repr::encode`]).
    pub fn encode(repr: &Repr, keys: &LinkKeys) -> Result<Datagram, WireError> {
        let mut buf = [0u8; MAX_DATAGRAM];
        let len = repr.encode(keys, &mut buf)?;
        Ok(Datagram { buf, len })
    }

    pub fn as_bytes(&self) -> &[u8] {
        &self.buf[..self.len]
    }
}

impl std::fmt::Debug for Datagram {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "Datagram({})", hex::encode(self.as_bytes()))
    }
}

/// A datagram socket. [`UdpTransport`] is the real one; [`FaultInjector`] wraps any transport.
pub trait Transport {
    type Addr: Copy + Eq + std::fmt::Debug;

    fn send_to(&mut self, data: &[u8], to: Self::Addr) -> io::Result<()>;

    /// Waits up to `timeout` for one datagram (`Duration::ZERO`: just look). `Ok(None)` when
    /// nothing came.
    fn recv_from(
        &mut self,
        buf: &mut [u8],
        timeout: Duration,
    ) -> io::Result<Option<(usize, Self::Addr)>>;
}

/// A std [`UdpSocket`] as a [`Transport`].
#[derive(Debug)]
pub struct UdpTransport {
    socket: UdpSocket,
    /// The read timeout currently set on the socket (None = non-blocking mode).
    timeout: Option<Duration>,
}

impl UdpTransport {
    pub fn bind(addr: impl ToSocketAddrs) -> io::Result<UdpTransport> {
        Ok(UdpTransport::from_socket(UdpSocket::bind(addr)?))
    }

    pub fn from_socket(socket: UdpSocket) -> UdpTransport {
        UdpTransport {
            socket,
            timeout: Some(Duration::MAX),
        }
    }

    pub fn local_addr(&self) -> io::Result<SocketAddr> {
        self.socket.local_addr()
    }

    fn set_wait(&mut self, timeout: Duration) -> io::Result<()> {
        // Below a millisecond the kernel rounds up anyway; treat it as "just look".
        let want = if timeout < Duration::from_micros(500) {
            None
        } else {
            Some(timeout)
        };
        if want != self.timeout {
            match want {
                None => self.socket.set_nonblocking(true)?,
                Some(t) => {
                    if self.timeout.is_none() {
                        self.socket.set_nonblocking(false)?;
                    }
                    self.socket.set_read_timeout(Some(t))?;
                }
            }
            self.timeout = want;
        }
        Ok(())
    }
}

impl Transport for UdpTransport {
    type Addr = SocketAddr;

    fn send_to(&mut self, data: &[u8], to: SocketAddr) -> io::Result<()> {
        self.socket.send_to(data, to).map(|_| ())
    }

    fn recv_from(
        &mut self,
        buf: &mut [u8],
        timeout: Duration,
    ) -> io::Result<Option<(usize, SocketAddr)>> {
        self.set_wait(timeout)?;
        match self.socket.recv_from(buf) {
            Ok((n, from)) => Ok(Some((n, from))),
            Err(e)
                if matches!(
                    e.kind(),
                    io::ErrorKind::WouldBlock
                        | io::ErrorKind::TimedOut
                        | io::ErrorKind::Interrupted
                        // ICMP "port unreachable" from a peer that went away.
                        | io::ErrorKind::ConnectionRefused
                        | io::ErrorKind::ConnectionReset
                ) =>
            {
                Ok(None)
            }
            Err(e) => Err(e),
        }
    }
}

/// Adds one to a counter, saturating: a flood of bad datagrams must not overflow (and panic
/// in a debug build).
pub(crate) fn bump(c: &mut u32) {
    *c = c.saturating_add(1);
}
