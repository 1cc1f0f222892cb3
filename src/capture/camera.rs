//! [`CameraPairSource`]: a [`FrameSource`] over two free-running MJPEG cameras. It takes raw
//! frames from a [`StereoCamera`] (V4L2 on the Pi, a scripted fake in tests), pairs them by
//! capture time ([`Pairer`]), completes and decodes both JPEGs ([`MjpegDecoder`]) and
//! downscales them into the caller's [`StereoFrame`].
//!
//! # Failures and recovery
//!
//! - A frame the driver flagged as damaged is skipped and counted.
//! - A pair whose JPEG does not decode is dropped: `next_into` returns
//!   [`SourceError::Corrupt`] and the next call goes on with the next pair.
//! - An unplugged camera (or any other device error) closes both cameras and returns
//!   [`SourceError::Disconnected`]; each later call first waits out a backoff (doubling from
//!   `reconnect_min_ms` to `reconnect_max_ms`, on the source's [`Clock`]), then tries to
//!   reopen them, returning `Disconnected` again until that works.
//! - No pair within `frame_timeout_ms` returns [`SourceError::Timeout`] and reopens the
//!   cameras on the next call, without waiting. Free-running cameras keep a fixed phase offset that drifts
//!   slowly; when it leaves the skew window no frames pair, and restarting the streams rolls
//!   a new phase.
//!
//! Buffers (per-eye slots for raw bytes, decoders, full-size images) are allocated once and
//! reused; the raw-byte slots grow to the largest frame seen and then stay.

use super::mjpeg::{MjpegDecoder, MjpegError};
use super::pair::{Eye, PairStats, Pairer};
use super::{CaptureConfig, MAX_BUFFERS};
use crate::clock::Clock;
use crate::rig::Rig;
use crate::source::{FrameSource, SourceError, StereoFrame};
use std::sync::Arc;
use std::time::Duration;
use thiserror::Error;

const SLOTS: usize = MAX_BUFFERS as usize;

/// One frame as a camera delivered it.
#[derive(Clone, Copy, Debug)]
pub struct RawFrame<'a> {
    pub eye: Eye,
    /// Kernel capture time, monotonic microseconds.
    pub t_us: u64,
    /// The MJPEG bytes (only the used part of the driver's buffer).
    pub bytes: &'a [u8],
    /// The driver flagged the buffer as damaged (`V4L2_BUF_FLAG_ERROR`).
    pub damaged: bool,
}

/// What went wrong with a camera pair.
#[derive(Debug, Error)]
pub enum CameraError {
    /// Unplugged, or not there at all.
    #[error("{what}: disconnected: {reason}")]
    Disconnected { what: String, reason: String },
    /// No frame from either camera within the timeout.
    #[error("{what}: no frame for {waited_ms} ms")]
    Timeout { what: String, waited_ms: u64 },
    /// The device does not do what the configuration asks (format, size, rate).
    #[error("{what}: {reason}")]
    Unsupported { what: String, reason: String },
    /// Any other device error.
    #[error("{what}: {reason}")]
    Failed { what: String, reason: String },
}

/// Two open cameras streaming MJPEG.
pub trait StereoCamera {
    /// Waits up to `timeout` for the next frame of either camera.
    fn next_frame(&mut self, timeout: Duration) -> Result<RawFrame<'_>, CameraError>;
}

/// Opens a [`StereoCamera`] (again, after an unplug).
pub trait CameraOpener {
    type Camera: StereoCamera;
    fn open(&mut self) -> Result<Self::Camera, CameraError>;
    fn describe(&self) -> String;
}

/// Counters of a [`CameraPairSource`].
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct CaptureStats {
    /// Pairing: frames per eye, pairs, drops, skew.
    pub pair: PairStats,
    /// Pairs delivered to the caller.
    pub delivered: u64,
    /// Pairs dropped because a JPEG did not decode.
    pub corrupt: u64,
    /// Frames the driver flagged as damaged.
    pub damaged: u64,
    /// Frames that lacked Huffman tables and got the standard ones.
    pub tables_inserted: u64,
    /// Successful opens (the first one included).
    pub opens: u64,
    /// Failed opens.
    pub failed_opens: u64,
    /// Times the cameras went away while streaming.
    pub disconnects: u64,
    /// Times no pair came within the frame timeout.
    pub timeouts: u64,
}

/// Exponential backoff on a clock.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Backoff {
    min_us: u64,
    max_us: u64,
    current_us: u64,
    next_attempt_us: u64,
}

impl Backoff {
    pub fn new(min: Duration, max: Duration) -> Self {
        let min_us = (min.as_micros() as u64).max(1);
        Backoff {
            min_us,
            max_us: (max.as_micros() as u64).max(min_us),
            current_us: min_us,
            next_attempt_us: 0,
        }
    }

    /// When the next attempt may be made.
    pub fn next_attempt_us(&self) -> u64 {
        self.next_attempt_us
    }

    /// Something failed at `now_us`: wait the current delay, then double it.
    pub fn fail(&mut self, now_us: u64) {
        self.next_attempt_us = now_us + self.current_us;
        self.current_us = (self.current_us * 2).min(self.max_us);
    }

    /// It worked: the next failure waits the shortest delay again.
    pub fn reset(&mut self) {
        self.current_us = self.min_us;
    }
}

/// The camera pair as a frame source; see the module docs.
pub struct CameraPairSource<O: CameraOpener> {
    opener: O,
    camera: Option<O::Camera>,
    clock: Arc<dyn Clock>,
    rig: Rig,
    out_size: (usize, usize),
    timeout: Duration,
    pairer: Pairer<SLOTS>,
    /// Raw bytes per eye and slot, and the left-frame number each slot holds.
    slots: [Vec<Vec<u8>>; 2],
    slot_seq: [[u64; SLOTS]; 2],
    decoders: [MjpegDecoder; 2],
    backoff: Backoff,
    stats: CaptureStats,
    /// Left frames seen since the source was made (numbers the pairs).
    left_frames: u64,
    describe: String,
}

impl<O: CameraOpener> CameraPairSource<O> {
    /// A source that opens the cameras through `opener` on the first `next_into`.
    pub fn new(opener: O, cfg: &CaptureConfig, clock: Arc<dyn Clock>) -> Self {
        let (w, h) = (cfg.width as usize, cfg.height as usize);
        let describe = opener.describe();
        CameraPairSource {
            opener,
            camera: None,
            clock,
            rig: Rig::default().scaled_to(cfg.out_width, cfg.out_height),
            out_size: (cfg.out_width as usize, cfg.out_height as usize),
            timeout: Duration::from_millis(cfg.frame_timeout_ms),
            pairer: Pairer::new(cfg.max_skew_us()),
            slots: [vec![Vec::new(); SLOTS], vec![Vec::new(); SLOTS]],
            slot_seq: [[0; SLOTS]; 2],
            decoders: [MjpegDecoder::new(w, h), MjpegDecoder::new(w, h)],
            backoff: Backoff::new(
                Duration::from_millis(cfg.reconnect_min_ms),
                Duration::from_millis(cfg.reconnect_max_ms),
            ),
            stats: CaptureStats::default(),
            left_frames: 0,
            describe,
        }
    }

    /// Replaces the rig reported by [`FrameSource::rig`] (a calibrated one); its size must
    /// be the processing size.
    pub fn set_rig(&mut self, rig: Rig) -> Result<(), SourceError> {
        if (rig.width as usize, rig.height as usize) != self.out_size {
            return Err(SourceError::Invalid(format!(
                "rig is {}x{} but the processing size is {}x{}",
                rig.width, rig.height, self.out_size.0, self.out_size.1
            )));
        }
        self.rig = rig;
        Ok(())
    }

    pub fn stats(&self) -> CaptureStats {
        let mut s = self.stats;
        s.pair = *self.pairer.stats();
        s.tables_inserted = self.decoders[0].tables_inserted + self.decoders[1].tables_inserted;
        s
    }

    /// Whether the cameras are open now.
    pub fn is_open(&self) -> bool {
        self.camera.is_some()
    }

    /// The opener (for tests and diagnostics).
    pub fn opener(&self) -> &O {
        &self.opener
    }

    /// The last pair's completed MJPEG bytes at full size, per eye.
    pub fn decoder(&self, eye: Eye) -> &MjpegDecoder {
        &self.decoders[eye.index()]
    }

    /// Closes the cameras; the next `next_into` reopens them after the backoff.
    pub fn close(&mut self, now_us: u64) {
        self.camera = None;
        self.pairer.reset();
        self.backoff.fail(now_us);
    }

    fn connect(&mut self) -> Result<(), SourceError> {
        let now = self.clock.now_us();
        let due = self.backoff.next_attempt_us();
        if due > now {
            self.clock.sleep(Duration::from_micros(due - now));
        }
        match self.opener.open() {
            Ok(c) => {
                if self.stats.opens > 0 {
                    log::info!("{}: cameras reopened", self.describe);
                }
                self.camera = Some(c);
                self.pairer.reset();
                self.stats.opens += 1;
                self.backoff.reset();
                Ok(())
            }
            Err(e) => {
                self.stats.failed_opens += 1;
                self.backoff.fail(self.clock.now_us());
                Err(self.source_error(e))
            }
        }
    }

    fn source_error(&self, e: CameraError) -> SourceError {
        match e {
            CameraError::Disconnected { what, reason } => {
                SourceError::Disconnected { what, reason }
            }
            CameraError::Timeout { what, waited_ms } => SourceError::Timeout { what, waited_ms },
            // A device that cannot be used counts as gone: the caller stops and we retry.
            CameraError::Unsupported { what, reason } | CameraError::Failed { what, reason } => {
                SourceError::Disconnected { what, reason }
            }
        }
    }

    fn corrupt(&mut self, seq: u64, eye: Eye, e: MjpegError) -> SourceError {
        self.stats.corrupt += 1;
        SourceError::Corrupt {
            what: format!("{} ({eye})", self.describe),
            seq,
            reason: e.to_string(),
        }
    }
}

impl<O: CameraOpener> FrameSource for CameraPairSource<O> {
    fn rig(&self) -> &Rig {
        &self.rig
    }

    fn next_into(&mut self, frame: &mut StereoFrame) -> Result<bool, SourceError> {
        if self.camera.is_none() {
            self.connect()?;
        }
        let start = self.clock.now_us();
        let timeout_us = self.timeout.as_micros() as u64;
        loop {
            let now = self.clock.now_us();
            let waited = now.saturating_sub(start);
            let camera = self.camera.as_mut().expect("connected above");
            let result = if waited >= timeout_us {
                Err(CameraError::Timeout {
                    what: self.describe.clone(),
                    waited_ms: waited / 1000,
                })
            } else {
                camera.next_frame(Duration::from_micros(timeout_us - waited))
            };
            let raw = match result {
                Ok(raw) => raw,
                Err(CameraError::Timeout { what, .. }) => {
                    // Report the whole wait of this call, not the camera's last slice of it.
                    let waited_ms = self.clock.now_us().saturating_sub(start) / 1000;
                    self.camera = None;
                    self.pairer.reset();
                    self.stats.timeouts += 1;
                    self.backoff.reset();
                    let e = SourceError::Timeout { what, waited_ms };
                    log::warn!("{e}");
                    return Err(e);
                }
                Err(e) => {
                    // Close on every error; a timeout reopens at once, the rest back off.
                    // Unplugged or failed: close, and back off before reopening.
                    let now = self.clock.now_us();
                    self.camera = None;
                    self.pairer.reset();
                    self.stats.disconnects += 1;
                    self.backoff.fail(now);
                    log::warn!("{e}");
                    return Err(self.source_error(e));
                }
            };
            if raw.damaged {
                self.stats.damaged += 1;
                continue;
            }
            let eye = raw.eye;
            let e = eye.index();
            let slot = self.pairer.free_slot(eye);
            let buf = &mut self.slots[e][slot];
            buf.clear();
            buf.extend_from_slice(raw.bytes);
            let t_us = raw.t_us;
            if eye == Eye::Left {
                self.slot_seq[e][slot] = self.left_frames;
                self.left_frames += 1;
            }
            self.pairer.push(eye, t_us, slot);
            let Some(pair) = self.pairer.pop_pair() else {
                continue;
            };
            let seq = self.slot_seq[0][pair.left.slot];
            let (ow, oh) = self.out_size;
            frame.left.reshape(ow, oh);
            frame.right.reshape(ow, oh);
            if let Err(err) =
                self.decoders[0].decode(&self.slots[0][pair.left.slot], &mut frame.left)
            {
                return Err(self.corrupt(seq, Eye::Left, err));
            }
            if let Err(err) =
                self.decoders[1].decode(&self.slots[1][pair.right.slot], &mut frame.right)
            {
                return Err(self.corrupt(seq, Eye::Right, err));
            }
            frame.left_encoded.clear();
            frame
                .left_encoded
                .extend_from_slice(self.decoders[0].completed());
            frame.right_encoded.clear();
            frame
                .right_encoded
                .extend_from_slice(self.decoders[1].completed());
            frame.seq = seq;
            frame.t_left_us = pair.left.t_us;
            frame.t_right_us = pair.right.t_us;
            frame.label = None;
            self.stats.delivered += 1;
            return Ok(true);
        }
    }

    fn describe(&self) -> String {
        self.describe.clone()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn backoff_doubles_up_to_the_cap_and_resets() {
        let mut b = Backoff::new(Duration::from_millis(250), Duration::from_millis(1000));
        assert_eq!(b.next_attempt_us(), 0);
        b.fail(0);
        assert_eq!(b.next_attempt_us(), 250_000);
        b.fail(250_000);
        assert_eq!(b.next_attempt_us(), 750_000);
        b.fail(750_000);
        assert_eq!(b.next_attempt_us(), 1_750_000);
        b.fail(1_750_000);
        assert_eq!(b.next_attempt_us(), 2_750_000, "capped at 1 s");
        b.reset();
        b.fail(3_000_000);
        assert_eq!(b.next_attempt_us(), 3_250_000);
    }
}
