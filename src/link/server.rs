//! The robot side's event loop: receives datagrams from a [`Transport`], feeds them and the
//! clock to a [`RobotLink`], sends its replies and hands its events to the caller. Used by
//! `navcam robot-sim`; it wakes up exactly when the watchdog or a move's end is due.

use super::robot::{Motor, RobotEvent, RobotLink, RobotOutput};
use super::{RECV_BUF, Transport};
use crate::clock::Clock;
use std::io;
use std::ops::ControlFlow;
use std::time::Duration;

/// The longest the loop sleeps when nothing is due (so `on_idle` runs regularly).
const IDLE_WAIT: Duration = Duration::from_millis(100);

/// Runs the robot side until `on_event` returns `Break` (or a socket error that is not a
/// lost datagram). `on_event` gets the time in microseconds and each event.
pub fn serve<T, M, C>(
    link: &mut RobotLink<M, T::Addr>,
    transport: &mut T,
    clock: &C,
    mut on_event: impl FnMut(&RobotLink<M, T::Addr>, u64, &RobotEvent) -> ControlFlow<()>,
) -> io::Result<()>
where
    T: Transport,
    M: Motor,
    C: Clock,
{
    let mut out = RobotOutput::new();
    let mut buf = [0u8; RECV_BUF];
    loop {
        let now = clock.now_us();
        out.clear();
        link.poll(now, &mut out);
        if flush(link, transport, now, &out, &mut on_event).is_break() {
            return Ok(());
        }
        let wait = match link.next_wakeup_us() {
            Some(t) => Duration::from_micros(t.saturating_sub(now)).min(IDLE_WAIT),
            None => IDLE_WAIT,
        };
        if let Some((n, from)) = transport.recv_from(&mut buf, wait)? {
            let now = clock.now_us();
            // Time may have passed the watchdog while we waited: let it act first.
            out.clear();
            link.poll(now, &mut out);
            link.handle(now, from, &buf[..n], &mut out);
            if flush(link, transport, now, &out, &mut on_event).is_break() {
                return Ok(());
            }
        }
    }
}

fn flush<T: Transport, M: Motor>(
    link: &RobotLink<M, T::Addr>,
    transport: &mut T,
    now: u64,
    out: &RobotOutput<T::Addr>,
    on_event: &mut impl FnMut(&RobotLink<M, T::Addr>, u64, &RobotEvent) -> ControlFlow<()>,
) -> ControlFlow<()> {
    for (to, d) in &out.replies {
        if let Err(e) = transport.send_to(d.as_bytes(), *to) {
            log::debug!("reply to {to:?} failed: {e}");
        }
    }
    for e in &out.events {
        on_event(link, now, e)?;
    }
    ControlFlow::Continue(())
}
