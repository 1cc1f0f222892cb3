//! A simulated Pepper inside the agent's process, on a loopback UDP port: the same robot-side
//! state machine as `navcam robot-sim` and the bridge (at-most-once execution, replay windows,
//! watchdog), driving a timed [`SimMotor`]. `navcam demo` talks to it through the real link,
//! and tests read what it executed.

use crate::clock::MonotonicClock;
use crate::link::{
    RobotConfig, RobotEvent, RobotLink, SimMotor, StopReason, UdpTransport, fresh_session_id,
    serve, wallclock_seq_base,
};
use crate::nav::MoveCmd;
use crate::wire::{Key, LinkKeys};
use std::net::SocketAddr;
use std::ops::ControlFlow;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

/// What the simulated robot did, in order.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum RobotAction {
    /// A move started (`t_ms` since the robot started).
    Moved { t_ms: f64, seq: u64, cmd: MoveCmd },
    /// The robot stopped: by command (`watchdog = false`) or by its watchdog.
    Stopped { t_ms: f64, seq: u64, watchdog: bool },
}

/// A robot running on its own thread until dropped.
pub struct InProcessRobot {
    addr: SocketAddr,
    key: Key,
    log: Arc<Mutex<Vec<RobotAction>>>,
    quit: Arc<AtomicBool>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl InProcessRobot {
    /// Starts a robot on `127.0.0.1` (a free port) with a fresh random key. Moves take
    /// Pepper's time divided by `speed_factor`.
    pub fn start(speed_factor: f64, watchdog: Duration) -> std::io::Result<InProcessRobot> {
        let key = Key::generate().map_err(|e| std::io::Error::other(e.to_string()))?;
        let mut transport = UdpTransport::bind("127.0.0.1:0")?;
        let addr = transport.local_addr()?;
        let log = Arc::new(Mutex::new(Vec::new()));
        let quit = Arc::new(AtomicBool::new(false));
        let mut link = RobotLink::new(
            LinkKeys::new(&key),
            RobotConfig {
                watchdog,
                ..RobotConfig::default()
            },
            SimMotor::new(speed_factor),
            fresh_session_id(),
            wallclock_seq_base(),
            wallclock_seq_base().saturating_sub(5_000_000),
        );
        let (log2, quit2) = (log.clone(), quit.clone());
        let thread = std::thread::Builder::new()
            .name("navcam-robot".into())
            .spawn(move || {
                let clock = MonotonicClock::new();
                let r = serve(&mut link, &mut transport, &clock, |_, now, ev| {
                    let t_ms = now as f64 / 1e3;
                    let action = match *ev {
                        RobotEvent::Executed { seq, cmd, .. } => {
                            Some(RobotAction::Moved { t_ms, seq, cmd })
                        }
                        RobotEvent::Stopped { seq, reason, .. } => Some(RobotAction::Stopped {
                            t_ms,
                            seq,
                            watchdog: matches!(reason, StopReason::Watchdog),
                        }),
                        _ => None,
                    };
                    if let Some(a) = action {
                        log2.lock().unwrap_or_else(|p| p.into_inner()).push(a);
                    }
                    if quit2.load(Ordering::Relaxed) {
                        ControlFlow::Break(())
                    } else {
                        ControlFlow::Continue(())
                    }
                });
                if let Err(e) = r {
                    log::warn!("simulated robot: {e}");
                }
            })?;
        Ok(InProcessRobot {
            addr,
            key,
            log,
            quit,
            thread: Some(thread),
        })
    }

    pub fn addr(&self) -> SocketAddr {
        self.addr
    }
    pub fn key(&self) -> &Key {
        &self.key
    }
    /// Everything the robot did so far.
    pub fn actions(&self) -> Vec<RobotAction> {
        self.log.lock().unwrap_or_else(|p| p.into_inner()).clone()
    }
}

impl Drop for InProcessRobot {
    fn drop(&mut self) {
        self.quit.store(true, Ordering::Relaxed);
        // The serve loop wakes at least every 100 ms, but only acts on `quit` after an event;
        // poke it with a datagram it will reject.
        if let Ok(s) = std::net::UdpSocket::bind("127.0.0.1:0") {
            let _ = s.send_to(b"bye", self.addr);
        }
        if let Some(t) = self.thread.take() {
            if t.is_finished() {
                let _ = t.join();
            }
        }
    }
}
