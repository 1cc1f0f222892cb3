//! A fault-injecting [`Transport`] wrapper (after smoltcp's `FaultInjector`): drops,
//! duplicates, delays and reorders datagrams in both directions, from a seeded random number
//! generator so runs are reproducible. Held datagrams sit in queues allocated once.

use super::{RECV_BUF, Transport};
use crate::clock::Clock;
use rand::rngs::StdRng;
use rand::{RngExt, SeedableRng};
use std::io;
use std::time::Duration;

/// Fault probabilities and delays for one direction.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FaultConfig {
    /// Probability that a datagram is lost.
    pub drop: f64,
    /// Probability that a datagram is delivered twice.
    pub dup: f64,
    /// Probability that a datagram is held back so that later ones overtake it.
    pub reorder: f64,
    /// Fixed delay added to every datagram.
    pub delay: Duration,
    /// A reordered datagram is held for `delay` plus up to this much more.
    pub reorder_hold: Duration,
}

impl Default for FaultConfig {
    fn default() -> Self {
        FaultConfig {
            drop: 0.0,
            dup: 0.0,
            reorder: 0.0,
            delay: Duration::ZERO,
            reorder_hold: Duration::from_millis(40),
        }
    }
}

/// What the injector did, per direction.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct FaultStats {
    pub passed: u64,
    pub dropped: u64,
    pub duplicated: u64,
    pub reordered: u64,
    /// Datagrams lost because the hold queue was full.
    pub overflowed: u64,
}

struct Held<A> {
    due_us: u64,
    /// Arrival order, to keep equal due times in order.
    order: u64,
    addr: A,
    len: usize,
    buf: [u8; RECV_BUF],
}

/// A fixed-capacity queue of held datagrams.
struct Queue<A> {
    slots: Vec<Held<A>>,
    used: Vec<bool>,
}

impl<A: Copy> Queue<A> {
    fn new(capacity: usize, filler: A) -> Self {
        let slots = (0..capacity)
            .map(|_| Held {
                due_us: 0,
                order: 0,
                addr: filler,
                len: 0,
                buf: [0; RECV_BUF],
            })
            .collect();
        Queue {
            slots,
            used: vec![false; capacity],
        }
    }

    fn push(&mut self, due_us: u64, order: u64, addr: A, data: &[u8]) -> bool {
        let Some(i) = self.used.iter().position(|u| !u) else {
            return false;
        };
        let s = &mut self.slots[i];
        s.due_us = due_us;
        s.order = order;
        s.addr = addr;
        s.len = data.len().min(RECV_BUF);
        s.buf[..s.len].copy_from_slice(&data[..s.len]);
        self.used[i] = true;
        true
    }

    /// The slot of the earliest held datagram.
    fn earliest(&self) -> Option<usize> {
        (0..self.slots.len())
            .filter(|&i| self.used[i])
            .min_by_key(|&i| (self.slots[i].due_us, self.slots[i].order))
    }

    fn next_due(&self) -> Option<u64> {
        self.earliest().map(|i| self.slots[i].due_us)
    }
}

/// Wraps a transport `T`, injecting faults on sends (`tx`) and receives (`rx`).
pub struct FaultInjector<T: Transport, C: Clock> {
    inner: T,
    clock: C,
    rng: StdRng,
    tx: FaultConfig,
    rx: FaultConfig,
    out_q: Queue<T::Addr>,
    in_q: Queue<T::Addr>,
    order: u64,
    scratch: [u8; RECV_BUF],
    tx_stats: FaultStats,
    rx_stats: FaultStats,
}

/// Datagrams held at once per direction; more are dropped (and counted).
const QUEUE_CAPACITY: usize = 128;

impl<T: Transport, C: Clock> FaultInjector<T, C> {
    /// `filler` is any address (it only initialises the queues' slots).
    pub fn new(
        inner: T,
        clock: C,
        seed: u64,
        tx: FaultConfig,
        rx: FaultConfig,
        filler: T::Addr,
    ) -> Self {
        FaultInjector {
            inner,
            clock,
            rng: StdRng::seed_from_u64(seed),
            tx,
            rx,
            out_q: Queue::new(QUEUE_CAPACITY, filler),
            in_q: Queue::new(QUEUE_CAPACITY, filler),
            order: 0,
            scratch: [0; RECV_BUF],
            tx_stats: FaultStats::default(),
            rx_stats: FaultStats::default(),
        }
    }

    pub fn inner(&self) -> &T {
        &self.inner
    }

    /// (sent, received) statistics.
    pub fn stats(&self) -> (FaultStats, FaultStats) {
        (self.tx_stats, self.rx_stats)
    }

    /// Decides the fate of one datagram: queues 0, 1 or 2 copies with their due times.
    #[allow(clippy::too_many_arguments)]
    fn inject(
        rng: &mut StdRng,
        cfg: &FaultConfig,
        stats: &mut FaultStats,
        q: &mut Queue<T::Addr>,
        order: &mut u64,
        now_us: u64,
        addr: T::Addr,
        data: &[u8],
    ) {
        if cfg.drop > 0.0 && rng.random_bool(cfg.drop.min(1.0)) {
            stats.dropped += 1;
            return;
        }
        let copies = if cfg.dup > 0.0 && rng.random_bool(cfg.dup.min(1.0)) {
            stats.duplicated += 1;
            2
        } else {
            1
        };
        for _ in 0..copies {
            let mut due = now_us + cfg.delay.as_micros() as u64;
            if cfg.reorder > 0.0 && rng.random_bool(cfg.reorder.min(1.0)) {
                stats.reordered += 1;
                let hold = cfg.reorder_hold.as_micros() as u64;
                due += rng.random_range(hold / 8..=hold.max(1));
            }
            *order += 1;
            if q.push(due, *order, addr, data) {
                stats.passed += 1;
            } else {
                stats.overflowed += 1;
            }
        }
    }

    /// Sends every held outgoing datagram that is due.
    fn flush_out(&mut self) -> io::Result<()> {
        let now = self.clock.now_us();
        while let Some(i) = self.out_q.earliest() {
            let s = &self.out_q.slots[i];
            if s.due_us > now {
                break;
            }
            self.out_q.used[i] = false;
            // A failed send is a lost datagram; report only programming errors.
            if let Err(e) = self.inner.send_to(&s.buf[..s.len], s.addr)
                && e.kind() == io::ErrorKind::InvalidInput
            {
                return Err(e);
            }
        }
        Ok(())
    }
}

impl<T: Transport, C: Clock> Transport for FaultInjector<T, C> {
    type Addr = T::Addr;

    fn send_to(&mut self, data: &[u8], to: T::Addr) -> io::Result<()> {
        let now = self.clock.now_us();
        Self::inject(
            &mut self.rng,
            &self.tx,
            &mut self.tx_stats,
            &mut self.out_q,
            &mut self.order,
            now,
            to,
            data,
        );
        self.flush_out()
    }

    fn recv_from(
        &mut self,
        buf: &mut [u8],
        timeout: Duration,
    ) -> io::Result<Option<(usize, T::Addr)>> {
        let end = self.clock.now_us() + timeout.as_micros() as u64;
        loop {
            self.flush_out()?;
            if let Some(got) = self.take_due(buf) {
                return Ok(Some(got));
            }
            let now = self.clock.now_us();
            let mut wake = end;
            for t in [self.in_q.next_due(), self.out_q.next_due()]
                .into_iter()
                .flatten()
            {
                wake = wake.min(t);
            }
            let wait = Duration::from_micros(wake.saturating_sub(now));
            if let Some((n, from)) = self.inner.recv_from(&mut self.scratch, wait)? {
                let now = self.clock.now_us();
                Self::inject(
                    &mut self.rng,
                    &self.rx,
                    &mut self.rx_stats,
                    &mut self.in_q,
                    &mut self.order,
                    now,
                    from,
                    &self.scratch[..n],
                );
            }
            if self.clock.now_us() >= end {
                self.flush_out()?;
                return Ok(self.take_due(buf));
            }
        }
    }
}

impl<T: Transport, C: Clock> FaultInjector<T, C> {
    /// Delivers the earliest held incoming datagram if it is due.
    fn take_due(&mut self, buf: &mut [u8]) -> Option<(usize, T::Addr)> {
        let now = self.clock.now_us();
        let i = self.in_q.earliest()?;
        if self.in_q.slots[i].due_us > now {
            return None;
        }
        self.in_q.used[i] = false;
        let s = &self.in_q.slots[i];
        let n = s.len.min(buf.len());
        buf[..n].copy_from_slice(&s.buf[..n]);
        Some((n, s.addr))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::clock::ManualClock;
    use std::collections::VecDeque;

    /// An in-memory transport: sends go to `sent`, receives come from `inbox`; waiting
    /// advances the manual clock.
    struct Mem {
        clock: ManualClock,
        sent: Vec<(u64, Vec<u8>)>,
        inbox: VecDeque<Vec<u8>>,
    }

    impl Transport for Mem {
        type Addr = u8;
        fn send_to(&mut self, data: &[u8], _to: u8) -> io::Result<()> {
            self.sent.push((self.clock.now_us(), data.to_vec()));
            Ok(())
        }
        fn recv_from(&mut self, buf: &mut [u8], t: Duration) -> io::Result<Option<(usize, u8)>> {
            if let Some(d) = self.inbox.pop_front() {
                buf[..d.len()].copy_from_slice(&d);
                return Ok(Some((d.len(), 0)));
            }
            self.clock.advance(t);
            Ok(None)
        }
    }

    fn injector(
        tx: FaultConfig,
        rx: FaultConfig,
    ) -> (FaultInjector<Mem, ManualClock>, ManualClock) {
        let clock = ManualClock::new();
        let mem = Mem {
            clock: clock.clone(),
            sent: vec![],
            inbox: VecDeque::new(),
        };
        (FaultInjector::new(mem, clock.clone(), 42, tx, rx, 0), clock)
    }

    #[test]
    fn drop_rate_is_close_to_the_setting_and_reproducible() {
        let cfg = FaultConfig {
            drop: 0.3,
            ..FaultConfig::default()
        };
        let run = || {
            let (mut f, _) = injector(cfg, FaultConfig::default());
            for i in 0..2000u32 {
                f.send_to(&i.to_le_bytes(), 1).unwrap();
            }
            f.inner()
                .sent
                .iter()
                .map(|s| s.1.clone())
                .collect::<Vec<_>>()
        };
        let a = run();
        assert_eq!(a, run(), "same seed, same losses");
        let lost = 2000 - a.len();
        assert!((500..700).contains(&lost), "lost {lost} of 2000 at p = 0.3");
    }

    #[test]
    fn delay_dup_and_reorder_hold_datagrams_back() {
        let cfg = FaultConfig {
            dup: 1.0,
            delay: Duration::from_millis(10),
            ..FaultConfig::default()
        };
        let (mut f, clock) = injector(cfg, FaultConfig::default());
        f.send_to(b"a", 1).unwrap();
        assert!(f.inner().sent.is_empty(), "held for the delay");
        // Waiting on receive lets the held datagram out on time.
        let mut buf = [0u8; 16];
        assert_eq!(
            f.recv_from(&mut buf, Duration::from_millis(30)).unwrap(),
            None
        );
        let sent = &f.inner().sent;
        assert_eq!(sent.len(), 2, "duplicated");
        assert_eq!(sent[0].0, 10_000);
        assert!(clock.now_us() >= 30_000);

        // Reordering: with every datagram held a random time, order changes.
        let cfg = FaultConfig {
            reorder: 1.0,
            ..FaultConfig::default()
        };
        let (mut f, _) = injector(FaultConfig::default(), cfg);
        for i in 0..20u8 {
            f.inner.inbox.push_back(vec![i]);
        }
        let mut got = vec![];
        while let Some((n, _)) = f.recv_from(&mut buf, Duration::from_millis(100)).unwrap() {
            got.extend_from_slice(&buf[..n]);
        }
        assert_eq!(got.len(), 20);
        let mut sorted = got.clone();
        sorted.sort();
        assert_eq!(sorted, (0..20).collect::<Vec<_>>());
        assert_ne!(got, sorted, "some datagrams were overtaken");
    }
}
