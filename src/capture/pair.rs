//! Pairing left and right frames by their capture timestamps: a pure, allocation-free state
//! machine ([`Pairer`]) with no V4L2 in it, so that the rules are tested on the host.
//!
//! The two cameras run free at the same nominal rate; the kernel stamps every frame with the
//! monotonic time it was captured. Frames arrive per eye in (almost always) increasing time,
//! but the two eyes interleave arbitrarily. The pairer keeps a short, time-sorted queue per eye
//! of *slots* (indices of caller-owned byte buffers) and matches the oldest frames of each eye:
//!
//! 1. If the two oldest frames are within `max_skew_us` of each other they form a pair, unless
//!    the older one's successor is already queued and closer to the other eye's frame (then the
//!    older one is dropped and the closer one pairs instead).
//! 2. Otherwise the older of the two can never be paired (every later frame of the other eye
//!    is later still) and is dropped as *unpaired*.
//! 3. A frame older than the last frame of its eye that was paired arrived too late and is
//!    dropped as *late*. When an eye's queue is full, its oldest frame is dropped as *overflow*
//!    to make room (the other camera has stalled).
//!
//! Every drop is counted in [`PairStats`].

use heapless::Vec as HVec;

/// Which camera a frame came from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Eye {
    Left = 0,
    Right = 1,
}

impl Eye {
    pub const BOTH: [Eye; 2] = [Eye::Left, Eye::Right];

    pub fn index(self) -> usize {
        self as usize
    }

    pub fn other(self) -> Eye {
        match self {
            Eye::Left => Eye::Right,
            Eye::Right => Eye::Left,
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            Eye::Left => "left",
            Eye::Right => "right",
        }
    }
}

impl std::fmt::Display for Eye {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// A queued frame: its capture time and the caller's buffer slot holding its bytes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Pending {
    pub t_us: u64,
    pub slot: usize,
}

/// A matched pair.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Pair {
    pub left: Pending,
    pub right: Pending,
}

impl Pair {
    pub fn skew_us(&self) -> u64 {
        self.left.t_us.abs_diff(self.right.t_us)
    }
}

/// What the pairer did, per eye where it matters (index with [`Eye::index`]).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct PairStats {
    /// Frames offered, per eye.
    pub frames: [u64; 2],
    /// Pairs formed.
    pub pairs: u64,
    /// Frames dropped because no frame of the other eye was close enough in time.
    pub unpaired: [u64; 2],
    /// Frames dropped because they were older than the last paired frame of their eye.
    pub late: [u64; 2],
    /// Frames dropped because their eye's queue was full.
    pub overflow: [u64; 2],
    /// Largest skew of a formed pair, microseconds.
    pub max_skew_us: u64,
    /// Sum of the skews of formed pairs (mean = sum / pairs), microseconds.
    pub skew_sum_us: u64,
}

impl PairStats {
    /// All frames dropped, per eye.
    pub fn dropped(&self, eye: Eye) -> u64 {
        let i = eye.index();
        self.unpaired[i] + self.late[i] + self.overflow[i]
    }

    /// Mean skew of formed pairs in microseconds.
    pub fn mean_skew_us(&self) -> f64 {
        if self.pairs == 0 {
            0.0
        } else {
            self.skew_sum_us as f64 / self.pairs as f64
        }
    }
}

/// Pairs frames of two free-running cameras; `N` slots (buffers) per eye.
#[derive(Clone, Debug)]
pub struct Pairer<const N: usize> {
    max_skew_us: u64,
    /// Per eye, sorted by time, oldest first.
    queues: [HVec<Pending, N>; 2],
    last_paired_us: [Option<u64>; 2],
    stats: PairStats,
}

impl<const N: usize> Pairer<N> {
    /// A pairer that matches frames at most `max_skew_us` apart.
    pub fn new(max_skew_us: u64) -> Self {
        assert!(N >= 2, "a pairer needs at least two slots per eye");
        Pairer {
            max_skew_us,
            queues: [HVec::new(), HVec::new()],
            last_paired_us: [None, None],
            stats: PairStats::default(),
        }
    }

    pub fn max_skew_us(&self) -> u64 {
        self.max_skew_us
    }

    pub fn stats(&self) -> &PairStats {
        &self.stats
    }

    /// Frames waiting for a partner.
    pub fn queued(&self, eye: Eye) -> usize {
        self.queues[eye.index()].len()
    }

    /// Forgets queued frames and timing (after the cameras were reopened); keeps the counters.
    pub fn reset(&mut self) {
        for q in &mut self.queues {
            q.clear();
        }
        self.last_paired_us = [None, None];
    }

    /// A slot of `eye` that no queued frame uses, for the caller to fill before [`Pairer::push`].
    /// When all `N` are queued, the oldest frame of that eye is dropped (counted as overflow)
    /// and its slot is returned. Slots of the pair last returned by [`Pairer::pop_pair`] count
    /// as free: use a pair's bytes before asking for a new slot.
    pub fn free_slot(&mut self, eye: Eye) -> usize {
        let i = eye.index();
        if self.queues[i].len() == N {
            let oldest = self.queues[i].remove(0);
            self.stats.overflow[i] += 1;
            return oldest.slot;
        }
        (0..N)
            .find(|s| !self.queues[i].iter().any(|p| p.slot == *s))
            .expect("fewer than N queued frames leave a free slot")
    }

    /// Offers a frame of `eye` captured at `t_us` whose bytes are in `slot` (from
    /// [`Pairer::free_slot`]). Returns false when it was dropped as late.
    pub fn push(&mut self, eye: Eye, t_us: u64, slot: usize) -> bool {
        let i = eye.index();
        self.stats.frames[i] += 1;
        if self.last_paired_us[i].is_some_and(|last| t_us <= last) {
            self.stats.late[i] += 1;
            return false;
        }
        let q = &mut self.queues[i];
        if q.len() == N {
            // The caller did not take a slot from free_slot; make room the same way.
            q.remove(0);
            self.stats.overflow[i] += 1;
        }
        let at = q.iter().position(|p| p.t_us > t_us).unwrap_or(q.len());
        q.insert(at, Pending { t_us, slot })
            .expect("the queue has room after the check above");
        true
    }

    /// The next pair, if the queued frames make one; drops frames that can never pair.
    pub fn pop_pair(&mut self) -> Option<Pair> {
        loop {
            let l = *self.queues[0].first()?;
            let r = *self.queues[1].first()?;
            let skew = l.t_us.abs_diff(r.t_us);
            // The older head and the other eye's head.
            let (older, other_t) = if l.t_us <= r.t_us {
                (Eye::Left, r.t_us)
            } else {
                (Eye::Right, l.t_us)
            };
            let oi = older.index();
            let successor_closer = self.queues[oi]
                .get(1)
                .is_some_and(|next| next.t_us.abs_diff(other_t) < skew);
            if skew <= self.max_skew_us && !successor_closer {
                self.queues[0].remove(0);
                self.queues[1].remove(0);
                self.last_paired_us = [Some(l.t_us), Some(r.t_us)];
                self.stats.pairs += 1;
                self.stats.max_skew_us = self.stats.max_skew_us.max(skew);
                self.stats.skew_sum_us += skew;
                return Some(Pair { left: l, right: r });
            }
            self.queues[oi].remove(0);
            self.stats.unpaired[oi] += 1;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    const MS: u64 = 1000;
    const PERIOD: u64 = 33_333;

    /// Feeds frames in the given arrival order, filling slots as a real source does, and
    /// collects the pairs.
    fn run<const N: usize>(p: &mut Pairer<N>, arrivals: &[(Eye, u64)]) -> Vec<(u64, u64)> {
        let mut out = Vec::new();
        for &(eye, t) in arrivals {
            let slot = p.free_slot(eye);
            assert!(slot < N);
            p.push(eye, t, slot);
            while let Some(pair) = p.pop_pair() {
                out.push((pair.left.t_us, pair.right.t_us));
            }
        }
        out
    }

    #[test]
    fn pairs_frames_within_the_skew() {
        let mut p = Pairer::<4>::new(10 * MS);
        let mut arrivals = Vec::new();
        for k in 0..10u64 {
            arrivals.push((Eye::Left, 1_000_000 + k * PERIOD));
            arrivals.push((Eye::Right, 1_000_000 + k * PERIOD + 4 * MS));
        }
        let pairs = run(&mut p, &arrivals);
        assert_eq!(pairs.len(), 10);
        for (k, &(l, r)) in pairs.iter().enumerate() {
            assert_eq!(l, 1_000_000 + k as u64 * PERIOD);
            assert_eq!(r, l + 4 * MS);
        }
        let s = p.stats();
        assert_eq!(s.dropped(Eye::Left) + s.dropped(Eye::Right), 0);
        assert_eq!(s.max_skew_us, 4 * MS);
        assert!((s.mean_skew_us() - 4000.0).abs() < 1e-9);
    }

    #[test]
    fn skew_beyond_the_limit_pairs_nothing_and_counts_drops() {
        // A constant 15 ms offset with a 10 ms limit: nothing pairs, every frame but the
        // last ones waiting is dropped as unpaired.
        let mut p = Pairer::<4>::new(10 * MS);
        let mut arrivals = Vec::new();
        for k in 0..10u64 {
            arrivals.push((Eye::Left, k * PERIOD));
            arrivals.push((Eye::Right, k * PERIOD + 15 * MS));
        }
        assert!(run(&mut p, &arrivals).is_empty());
        let s = p.stats();
        assert_eq!(s.pairs, 0);
        assert_eq!(
            s.unpaired[0]
                + s.unpaired[1]
                + p.queued(Eye::Left) as u64
                + p.queued(Eye::Right) as u64,
            20
        );
        // The same stream with a 20 ms limit pairs every tick.
        let mut p = Pairer::<4>::new(20 * MS);
        assert_eq!(run(&mut p, &arrivals).len(), 10);
    }

    #[test]
    fn a_dropped_frame_leaves_its_partner_unpaired() {
        let mut p = Pairer::<4>::new(10 * MS);
        let mut arrivals = Vec::new();
        for k in 0..8u64 {
            if k != 3 {
                arrivals.push((Eye::Left, k * PERIOD + 2 * MS));
            }
            if k != 5 {
                arrivals.push((Eye::Right, k * PERIOD));
            }
        }
        let pairs = run(&mut p, &arrivals);
        let ticks: Vec<u64> = pairs.iter().map(|&(_, r)| r / PERIOD).collect();
        assert_eq!(ticks, vec![0, 1, 2, 4, 6, 7]);
        assert_eq!(p.stats().unpaired, [1, 1]);
    }

    #[test]
    fn bursts_of_one_eye_still_pair_by_time() {
        // Left delivers three frames before right delivers any (a scheduling hiccup).
        let mut p = Pairer::<4>::new(10 * MS);
        let arrivals = [
            (Eye::Left, 0),
            (Eye::Left, PERIOD),
            (Eye::Left, 2 * PERIOD),
            (Eye::Right, MS),
            (Eye::Right, PERIOD + MS),
            (Eye::Right, 2 * PERIOD + MS),
            (Eye::Left, 3 * PERIOD),
            (Eye::Right, 3 * PERIOD - MS),
        ];
        let pairs = run(&mut p, &arrivals);
        assert_eq!(
            pairs,
            vec![
                (0, MS),
                (PERIOD, PERIOD + MS),
                (2 * PERIOD, 2 * PERIOD + MS),
                (3 * PERIOD, 3 * PERIOD - MS)
            ]
        );
        assert_eq!(
            p.stats().dropped(Eye::Left) + p.stats().dropped(Eye::Right),
            0
        );
    }

    #[test]
    fn frames_swapped_within_one_eye_lose_only_their_tick() {
        // V4L2 delivers each eye in time order; should two right frames ever arrive swapped,
        // the pairer (which never waits) loses that tick and nothing else.
        let mut p = Pairer::<4>::new(10 * MS);
        let arrivals = [
            (Eye::Left, 0),
            (Eye::Left, PERIOD),
            (Eye::Left, 2 * PERIOD),
            (Eye::Right, MS),
            (Eye::Right, 2 * PERIOD + MS),
            (Eye::Right, PERIOD + MS),
            (Eye::Left, 3 * PERIOD),
            (Eye::Right, 3 * PERIOD - MS),
        ];
        let pairs = run(&mut p, &arrivals);
        assert_eq!(
            pairs,
            vec![
                (0, MS),
                (2 * PERIOD, 2 * PERIOD + MS),
                (3 * PERIOD, 3 * PERIOD - MS)
            ]
        );
        // Left 1 found no partner in time; right 1 came after tick 2 had paired: late.
        assert_eq!(p.stats().unpaired, [1, 0]);
        assert_eq!(p.stats().late, [0, 1]);
    }

    #[test]
    fn a_frame_older_than_the_last_pair_is_late() {
        let mut p = Pairer::<4>::new(10 * MS);
        run(&mut p, &[(Eye::Left, 100 * MS), (Eye::Right, 101 * MS)]);
        let slot = p.free_slot(Eye::Right);
        assert!(!p.push(Eye::Right, 90 * MS, slot));
        assert_eq!(p.stats().late, [0, 1]);
        assert_eq!(p.queued(Eye::Right), 0);
    }

    #[test]
    fn a_stalled_eye_overflows_the_other_queue_and_slots_stay_distinct() {
        let mut p = Pairer::<3>::new(10 * MS);
        let mut used = Vec::new();
        for k in 0..7u64 {
            let s = p.free_slot(Eye::Left);
            p.push(Eye::Left, k * PERIOD, s);
            used.push(s);
            assert!(p.pop_pair().is_none());
            // Queued slots are always distinct.
            let mut q: Vec<usize> = p.queues[0].iter().map(|x| x.slot).collect();
            q.sort();
            q.dedup();
            assert_eq!(q.len(), p.queued(Eye::Left));
        }
        assert_eq!(p.queued(Eye::Left), 3);
        assert_eq!(p.stats().overflow, [4, 0]);
        // The right camera comes back: its frame pairs with the newest left frame.
        let pairs = run(&mut p, &[(Eye::Right, 6 * PERIOD + MS)]);
        assert_eq!(pairs, vec![(6 * PERIOD, 6 * PERIOD + MS)]);
        assert_eq!(p.stats().unpaired, [2, 0]);
    }

    #[test]
    fn a_closer_successor_wins_over_an_older_frame_within_the_skew() {
        // Left at 0 and 8 ms (a double frame), right at 7 ms: 8 ms is closer.
        let mut p = Pairer::<4>::new(10 * MS);
        let pairs = run(
            &mut p,
            &[(Eye::Left, 0), (Eye::Left, 8 * MS), (Eye::Right, 7 * MS)],
        );
        assert_eq!(pairs, vec![(8 * MS, 7 * MS)]);
        assert_eq!(p.stats().unpaired, [1, 0]);
    }

    #[test]
    fn reset_forgets_queues_and_timing() {
        let mut p = Pairer::<4>::new(10 * MS);
        run(
            &mut p,
            &[
                (Eye::Left, 500 * MS),
                (Eye::Right, 500 * MS),
                (Eye::Left, 600 * MS),
            ],
        );
        p.reset();
        assert_eq!(p.queued(Eye::Left), 0);
        // After a reopen, timestamps may start lower again.
        let pairs = run(&mut p, &[(Eye::Left, 10 * MS), (Eye::Right, 11 * MS)]);
        assert_eq!(pairs.len(), 1);
        assert_eq!(p.stats().pairs, 2);
    }

    proptest! {
        /// Two cameras at ~30 fps with jitter below half the skew limit, random drops and an
        /// arbitrary interleaving of the two eyes' arrivals (each eye in order): every tick
        /// where both frames exist pairs, with the frames of that tick, and nothing else does.
        #[test]
        fn every_common_tick_pairs_under_any_interleaving(
            jitter in proptest::collection::vec((0u64..4000, 0u64..4000), 40),
            drop_l in proptest::collection::vec(proptest::bool::weighted(0.15), 40),
            drop_r in proptest::collection::vec(proptest::bool::weighted(0.15), 40),
            order in proptest::collection::vec(proptest::bool::ANY, 80),
            offset in 0u64..1_000_000,
        ) {
            let mut left = std::collections::VecDeque::new();
            let mut right = std::collections::VecDeque::new();
            let mut common = Vec::new();
            for k in 0..40usize {
                let base = offset + k as u64 * PERIOD;
                if !drop_l[k] { left.push_back((k, base + jitter[k].0)); }
                if !drop_r[k] { right.push_back((k, base + jitter[k].1)); }
                if !drop_l[k] && !drop_r[k] { common.push(k); }
            }
            // Interleave: take from left or right as `order` says, and at most 3 frames ahead
            // of the other eye (the cameras' buffer count bounds how far one can run ahead).
            let mut arrivals = Vec::new();
            let mut i = 0;
            while !left.is_empty() || !right.is_empty() {
                let pick_left = if left.is_empty() { false } else if right.is_empty() { true } else {
                    let ahead = left.front().unwrap().0 as i64 - right.front().unwrap().0 as i64;
                    if ahead >= 3 { false } else if ahead <= -3 { true } else { order[i % order.len()] }
                };
                i += 1;
                let (eye, (_, t)) = if pick_left { (Eye::Left, left.pop_front().unwrap()) } else { (Eye::Right, right.pop_front().unwrap()) };
                arrivals.push((eye, t));
            }
            let mut p = Pairer::<4>::new(10 * MS);
            let pairs = run(&mut p, &arrivals);
            let ticks: Vec<usize> = pairs.iter().map(|&(l, r)| {
                prop_assert!(l.abs_diff(r) <= 4000);
                Ok(((l - offset) / PERIOD) as usize)
            }).collect::<Result<_, _>>()?;
            prop_assert_eq!(ticks, common.clone());
            let s = p.stats();
            prop_assert_eq!(s.pairs as usize, common.len());
            prop_assert_eq!(s.frames[0] as usize, 40 - drop_l.iter().filter(|&&d| d).count());
        }
    }
}
