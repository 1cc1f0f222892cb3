//! Getting the newest stereo pair to the agent. A live camera keeps producing frames while the
//! agent thinks; processing them in order would let latency pile up, so [`LatestFeed`] runs
//! the source on its own thread and keeps only the newest pair (older ones are dropped and
//! counted). Recorded and simulated sources are deterministic and run inline
//! ([`InlineFeed`]): every frame is processed, in order.
//!
//! The slot swaps whole [`StereoFrame`]s between three owners (capture thread, slot, agent),
//! so after the first frames no image buffer is allocated again.

use crate::clock::Clock;
use crate::source::{FrameSource, SourceError, StereoFrame};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Condvar, Mutex};
use std::time::Duration;

/// What a feed gave.
#[derive(Debug)]
pub enum Feed {
    /// A new pair is in the caller's frame; `dropped` older pairs were skipped since the last;
    /// `received_us` is when it arrived, on the feed's clock (the agent's clock).
    Frame { dropped: u64, received_us: u64 },
    /// No new pair within the timeout.
    Idle,
    /// The source failed (the feed keeps trying; the agent must stop the robot meanwhile).
    Error(SourceError),
    /// The source has ended (end of a recording).
    Ended,
}

/// A source of newest pairs.
pub trait FrameFeed {
    /// Waits up to `timeout` for a pair newer than the last one returned, swapping it into
    /// `frame`.
    fn next(&mut self, frame: &mut StereoFrame, timeout: Duration) -> Feed;
    /// Human-readable description of the source.
    fn describe(&self) -> String;
    /// Whether frames keep coming while the agent waits (cameras), as opposed to a recording
    /// or simulation that only advances when asked.
    fn live(&self) -> bool;
}

/// Runs the source in the caller's thread: every frame, in order.
pub struct InlineFeed<S: FrameSource> {
    source: S,
    clock: Arc<dyn Clock>,
    ended: bool,
}

impl<S: FrameSource> InlineFeed<S> {
    pub fn new(source: S, clock: Arc<dyn Clock>) -> Self {
        InlineFeed {
            source,
            clock,
            ended: false,
        }
    }
    pub fn source(&self) -> &S {
        &self.source
    }
}

impl<S: FrameSource> FrameFeed for InlineFeed<S> {
    fn next(&mut self, frame: &mut StereoFrame, _timeout: Duration) -> Feed {
        if self.ended {
            return Feed::Ended;
        }
        match self.source.next_into(frame) {
            Ok(true) => Feed::Frame {
                dropped: 0,
                received_us: self.clock.now_us(),
            },
            Ok(false) => {
                self.ended = true;
                Feed::Ended
            }
            Err(e) => Feed::Error(e),
        }
    }
    fn describe(&self) -> String {
        self.source.describe()
    }
    fn live(&self) -> bool {
        false
    }
}

struct Slot {
    frame: StereoFrame,
    received_us: u64,
    fresh: bool,
    dropped: u64,
    error: Option<SourceError>,
    ended: bool,
}

struct Shared {
    slot: Mutex<Slot>,
    cond: Condvar,
    quit: AtomicBool,
}

/// Runs the source on a capture thread and hands out only the newest pair.
pub struct LatestFeed {
    shared: Arc<Shared>,
    thread: Option<std::thread::JoinHandle<()>>,
    describe: String,
}

impl LatestFeed {
    /// Starts the capture thread. Frames are allocated at `width x height`.
    pub fn spawn<S: FrameSource + Send + 'static>(
        mut source: S,
        width: usize,
        height: usize,
        clock: Arc<dyn Clock>,
    ) -> LatestFeed {
        let describe = source.describe();
        let shared = Arc::new(Shared {
            slot: Mutex::new(Slot {
                frame: StereoFrame::with_size(width, height),
                received_us: 0,
                fresh: false,
                dropped: 0,
                error: None,
                ended: false,
            }),
            cond: Condvar::new(),
            quit: AtomicBool::new(false),
        });
        let sh = shared.clone();
        let thread = std::thread::Builder::new()
            .name("navcam-capture".into())
            .spawn(move || {
                let mut back = StereoFrame::with_size(width, height);
                while !sh.quit.load(Ordering::Relaxed) {
                    let r = source.next_into(&mut back);
                    let now = clock.now_us();
                    let mut slot = sh.slot.lock().unwrap_or_else(|p| p.into_inner());
                    match r {
                        Ok(true) => {
                            if slot.fresh {
                                slot.dropped += 1;
                            }
                            std::mem::swap(&mut slot.frame, &mut back);
                            slot.received_us = now;
                            slot.fresh = true;
                        }
                        Ok(false) => {
                            slot.ended = true;
                            sh.cond.notify_all();
                            return;
                        }
                        Err(e) => slot.error = Some(e),
                    }
                    drop(slot);
                    sh.cond.notify_all();
                }
            })
            .expect("spawn the capture thread");
        LatestFeed {
            shared,
            thread: Some(thread),
            describe,
        }
    }
}

impl FrameFeed for LatestFeed {
    fn next(&mut self, frame: &mut StereoFrame, timeout: Duration) -> Feed {
        let slot = self.shared.slot.lock().unwrap_or_else(|p| p.into_inner());
        let (mut slot, _) = self
            .shared
            .cond
            .wait_timeout_while(slot, timeout, |s| !s.fresh && s.error.is_none() && !s.ended)
            .unwrap_or_else(|p| p.into_inner());
        if let Some(e) = slot.error.take() {
            return Feed::Error(e);
        }
        if slot.fresh {
            std::mem::swap(&mut slot.frame, frame);
            slot.fresh = false;
            let dropped = std::mem::take(&mut slot.dropped);
            return Feed::Frame {
                dropped,
                received_us: slot.received_us,
            };
        }
        if slot.ended {
            return Feed::Ended;
        }
        Feed::Idle
    }
    fn describe(&self) -> String {
        self.describe.clone()
    }
    fn live(&self) -> bool {
        true
    }
}

impl Drop for LatestFeed {
    fn drop(&mut self) {
        self.shared.quit.store(true, Ordering::Relaxed);
        // The thread may be blocked in the source; it notices `quit` after its next frame.
        if let Some(t) = self.thread.take() {
            if t.is_finished() {
                let _ = t.join();
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::clock::MonotonicClock;
    use crate::rig::Rig;

    /// A source producing numbered frames, optionally slowly.
    struct Counter {
        rig: Rig,
        n: u64,
        limit: u64,
        delay: Duration,
        fail_at: Option<u64>,
    }
    impl FrameSource for Counter {
        fn rig(&self) -> &Rig {
            &self.rig
        }
        fn next_into(&mut self, f: &mut StereoFrame) -> Result<bool, SourceError> {
            std::thread::sleep(self.delay);
            if self.n >= self.limit {
                return Ok(false);
            }
            self.n += 1;
            if Some(self.n) == self.fail_at {
                return Err(SourceError::Disconnected {
                    what: "counter".into(),
                    reason: "unplugged".into(),
                });
            }
            f.seq = self.n;
            Ok(true)
        }
        fn describe(&self) -> String {
            "counter".into()
        }
    }

    #[test]
    fn inline_feed_gives_every_frame_then_ends() {
        let mut feed = InlineFeed::new(
            Counter {
                rig: Rig::default(),
                n: 0,
                limit: 3,
                delay: Duration::ZERO,
                fail_at: None,
            },
            Arc::new(MonotonicClock::new()),
        );
        let mut f = StereoFrame::default();
        for want in 1..=3 {
            assert!(matches!(
                feed.next(&mut f, Duration::ZERO),
                Feed::Frame { dropped: 0, .. }
            ));
            assert_eq!(f.seq, want);
        }
        assert!(matches!(feed.next(&mut f, Duration::ZERO), Feed::Ended));
    }

    #[test]
    fn latest_feed_drops_stale_frames_and_reports_errors() {
        let mut feed = LatestFeed::spawn(
            Counter {
                rig: Rig::default(),
                n: 0,
                limit: 1000,
                delay: Duration::from_millis(1),
                fail_at: Some(40),
            },
            4,
            4,
            Arc::new(MonotonicClock::new()),
        );
        let mut f = StereoFrame::default();
        // A slow consumer: wait long enough for several frames, then take the newest.
        std::thread::sleep(Duration::from_millis(30));
        let Feed::Frame { dropped, .. } = feed.next(&mut f, Duration::from_secs(1)) else {
            panic!("expected a frame");
        };
        assert!(dropped > 0, "older frames were dropped");
        let first = f.seq;
        assert!(first > 1);
        let mut saw_error = false;
        let mut last = first;
        for _ in 0..200 {
            match feed.next(&mut f, Duration::from_secs(1)) {
                Feed::Frame { .. } => {
                    assert!(f.seq > last, "frames only move forward");
                    last = f.seq;
                }
                Feed::Error(SourceError::Disconnected { .. }) => saw_error = true,
                other => panic!("unexpected {other:?}"),
            }
            if saw_error && last > 45 {
                break;
            }
        }
        assert!(saw_error, "the unplug reached the consumer");
    }
}
