//! The anti-replay sliding window (as in IPsec, RFC 4303 §3.4.3): remembers the highest
//! sequence number accepted and which of the [`WINDOW`] numbers below it were seen, so
//! duplicates are caught and moderately reordered datagrams still get through.

use crate::wire::RejectReason;

/// How many sequence numbers below the highest one the window remembers.
pub const WINDOW: u64 = 256;
const WORDS: usize = (WINDOW / 64) as usize;

/// A sliding window over one sender's sequence numbers. Allocation-free and `Copy`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct ReplayWindow {
    /// Highest accepted sequence number; meaningful only when `any` is set.
    highest: u64,
    /// Bit `i` (word `i / 64`, bit `i % 64`) set = `highest - i` was accepted.
    bits: [u64; WORDS],
    any: bool,
}

impl ReplayWindow {
    pub const fn new() -> Self {
        ReplayWindow {
            highest: 0,
            bits: [0; WORDS],
            any: false,
        }
    }

    /// The highest accepted sequence number, if any was accepted.
    pub fn highest(&self) -> Option<u64> {
        self.any.then_some(self.highest)
    }

    /// Whether `seq` would be accepted: `Replay` if already seen, `Stale` if below the window.
    pub fn check(&self, seq: u64) -> Result<(), RejectReason> {
        if !self.any || seq > self.highest {
            return Ok(());
        }
        let back = self.highest - seq;
        if back >= WINDOW {
            Err(RejectReason::Stale)
        } else if self.bit(back) {
            Err(RejectReason::Replay)
        } else {
            Ok(())
        }
    }

    /// Checks `seq` and, if acceptable, records it.
    pub fn accept(&mut self, seq: u64) -> Result<(), RejectReason> {
        self.check(seq)?;
        if !self.any {
            self.any = true;
            self.highest = seq;
            self.bits = [0; WORDS];
        } else if seq > self.highest {
            self.shift(seq - self.highest);
            self.highest = seq;
        }
        self.set(self.highest - seq);
        Ok(())
    }

    fn bit(&self, back: u64) -> bool {
        let (w, b) = ((back / 64) as usize, back % 64);
        self.bits[w] >> b & 1 == 1
    }

    fn set(&mut self, back: u64) {
        let (w, b) = ((back / 64) as usize, back % 64);
        self.bits[w] |= 1 << b;
    }

    /// Moves every remembered offset `n` further back.
    fn shift(&mut self, n: u64) {
        if n >= WINDOW {
            self.bits = [0; WORDS];
            return;
        }
        let (ws, bs) = ((n / 64) as usize, (n % 64) as u32);
        let old = self.bits;
        for i in 0..WORDS {
            let src = |j: isize| -> u64 { if j < 0 { 0 } else { old[j as usize] } };
            let j = i as isize - ws as isize;
            self.bits[i] = if bs == 0 {
                src(j)
            } else {
                src(j) << bs | src(j - 1) >> (64 - bs)
            };
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn duplicates_and_old_numbers_are_refused() {
        let mut w = ReplayWindow::new();
        assert_eq!(w.accept(1000), Ok(()));
        assert_eq!(w.accept(1000), Err(RejectReason::Replay));
        assert_eq!(w.accept(999), Ok(()), "reordered but new");
        assert_eq!(w.accept(999), Err(RejectReason::Replay));
        assert_eq!(w.accept(1000 + WINDOW), Ok(()));
        assert_eq!(w.check(1000), Err(RejectReason::Stale));
        assert_eq!(w.check(1001), Ok(()), "inside the window, never seen");
        assert_eq!(w.accept(u64::MAX), Ok(()));
        assert_eq!(w.check(u64::MAX), Err(RejectReason::Replay));
        assert_eq!(w.highest(), Some(u64::MAX));
    }

    proptest! {
        /// The window agrees with a set of every number ever accepted, within its span.
        #[test]
        fn agrees_with_a_reference_set(seqs in proptest::collection::vec(0u64..700, 1..400)) {
            let mut w = ReplayWindow::new();
            let mut seen = std::collections::BTreeSet::new();
            for s in seqs {
                let hi = seen.iter().next_back().copied();
                let expect = match hi {
                    None => Ok(()),
                    Some(h) if s > h => Ok(()),
                    Some(h) if h - s >= WINDOW => Err(RejectReason::Stale),
                    Some(_) if seen.contains(&s) => Err(RejectReason::Replay),
                    Some(_) => Ok(()),
                };
                prop_assert_eq!(w.accept(s), expect);
                if expect.is_ok() {
                    seen.insert(s);
                }
            }
        }
    }
}
