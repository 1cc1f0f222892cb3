//! A scripted camera pair for tests and for exercising the capture path without hardware:
//! [`FakeOpener`] opens [`FakeCameras`] that replay a [`FakeScript`] of frames (UVC-style
//! MJPEG without Huffman tables) on a [`ManualClock`], with injected faults: dropped frames,
//! extra skew, damaged buffers, corrupt or truncated JPEGs, and unplug intervals during which
//! the devices are gone (streaming fails, opening fails, frames are lost). Like V4L2, each
//! fake camera holds at most a few frames (4) that were not picked up; later ones are lost.

use super::camera::{CameraError, CameraOpener, RawFrame, StereoCamera};
use super::pair::Eye;
use crate::clock::{Clock, ManualClock};
use crate::image::Rgb;
use std::collections::VecDeque;
use std::sync::{Arc, Mutex};
use std::time::Duration;

/// What is wrong with a scripted frame.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Fault {
    None,
    /// The driver flags the buffer as damaged.
    Damaged,
    /// The JPEG is cut in half (no end-of-image marker).
    Truncated,
    /// The bytes are not a JPEG at all.
    Garbage,
    /// A valid JPEG of half the size (a camera that switched modes).
    WrongSize,
}

/// One scripted frame.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct FakeFrame {
    pub eye: Eye,
    /// Capture timestamp reported, microseconds.
    pub t_us: u64,
    /// When it becomes available (capture time plus transfer), microseconds.
    pub arrive_us: u64,
    /// Frame number within its eye (selects the image, so tests can tell frames apart).
    pub tick: u64,
    pub fault: Fault,
}

/// The frames two cameras will deliver, and when the devices are unplugged.
#[derive(Clone, Debug, Default)]
pub struct FakeScript {
    pub frames: Vec<FakeFrame>,
    /// `[from, to)` intervals of the clock during which both devices are gone.
    pub unplugged: Vec<(u64, u64)>,
}

impl FakeScript {
    /// `ticks` frames per eye every `period_us` starting at `start_us`, the right eye
    /// `right_offset_us` later, each arriving 5 ms after capture.
    pub fn steady(ticks: u64, start_us: u64, period_us: u64, right_offset_us: i64) -> Self {
        let mut frames = Vec::new();
        for k in 0..ticks {
            let tl = start_us + k * period_us;
            let tr = (tl as i64 + right_offset_us).max(0) as u64;
            for (eye, t) in [(Eye::Left, tl), (Eye::Right, tr)] {
                frames.push(FakeFrame {
                    eye,
                    t_us: t,
                    arrive_us: t + 5_000,
                    tick: k,
                    fault: Fault::None,
                });
            }
        }
        let mut s = FakeScript {
            frames,
            unplugged: Vec::new(),
        };
        s.sort();
        s
    }

    fn sort(&mut self) {
        self.frames.sort_by_key(|f| (f.arrive_us, f.eye.index()));
    }

    fn find(&mut self, eye: Eye, tick: u64) -> Option<&mut FakeFrame> {
        self.frames
            .iter_mut()
            .find(|f| f.eye == eye && f.tick == tick)
    }

    /// Removes the frame of `eye` at `tick`.
    pub fn drop_frame(mut self, eye: Eye, tick: u64) -> Self {
        self.frames.retain(|f| !(f.eye == eye && f.tick == tick));
        self
    }

    /// Shifts the capture time of one frame (and its arrival) by `by_us`.
    pub fn shift(mut self, eye: Eye, tick: u64, by_us: i64) -> Self {
        if let Some(f) = self.find(eye, tick) {
            f.t_us = (f.t_us as i64 + by_us).max(0) as u64;
            f.arrive_us = (f.arrive_us as i64 + by_us).max(0) as u64;
        }
        self.sort();
        self
    }

    /// Injects `fault` into one frame.
    pub fn fault(mut self, eye: Eye, tick: u64, fault: Fault) -> Self {
        if let Some(f) = self.find(eye, tick) {
            f.fault = fault;
        }
        self
    }

    /// Unplugs both devices from `from_us` to `to_us`.
    pub fn unplug(mut self, from_us: u64, to_us: u64) -> Self {
        self.unplugged.push((from_us, to_us));
        self
    }
}

/// A small image that identifies an eye and a frame number: left frames are reddish, right
/// ones bluish, and the green channel grows with the tick.
pub fn fake_image(eye: Eye, tick: u64, width: usize, height: usize) -> Rgb {
    let mut img = Rgb::new(width, height);
    let g = (20 + (tick * 37) % 200) as u8;
    for (i, p) in img.data_mut().iter_mut().enumerate() {
        let x = (i % width) as u8;
        *p = match eye {
            Eye::Left => [200, g, x / 4],
            Eye::Right => [x / 4, g, 200],
        };
    }
    img
}

/// A baseline JPEG of `img` with its Huffman tables removed, as UVC cameras send.
pub fn mjpeg_without_tables(img: &Rgb) -> Vec<u8> {
    let mut jpeg = Vec::new();
    crate::imageio::encode_jpeg(img, 85, &mut jpeg).expect("encoding a valid image");
    strip_dht(&jpeg)
}

/// Removes every DHT segment before the first scan.
pub fn strip_dht(jpeg: &[u8]) -> Vec<u8> {
    let mut out = jpeg[..2].to_vec();
    let mut at = 2;
    while at + 4 <= jpeg.len() {
        let marker = jpeg[at + 1];
        if marker == 0xDA {
            break;
        }
        let len = u16::from_be_bytes([jpeg[at + 2], jpeg[at + 3]]) as usize;
        if marker != 0xC4 {
            out.extend_from_slice(&jpeg[at..at + 2 + len]);
        }
        at += 2 + len;
    }
    out.extend_from_slice(&jpeg[at..]);
    out
}

#[derive(Debug)]
struct Shared {
    script: VecDeque<FakeFrame>,
    unplugged: Vec<(u64, u64)>,
    opens: u64,
    /// Images per eye, by tick modulo this many.
    bank: [Vec<Vec<u8>>; 2],
    /// A frame of half the size.
    small: Vec<u8>,
    /// Driver buffers per camera: frames that arrive while this many wait undequeued are
    /// lost, as with V4L2 (the oldest frames stay).
    buffers: usize,
}

impl Shared {
    fn gone_at(&self, t: u64) -> bool {
        self.unplugged.iter().any(|&(a, b)| t >= a && t < b)
    }
}

/// Opens [`FakeCameras`]; clones share one script.
#[derive(Clone, Debug)]
pub struct FakeOpener {
    shared: Arc<Mutex<Shared>>,
    clock: ManualClock,
    width: usize,
    height: usize,
}

/// How many distinct images each fake eye cycles through.
pub const BANK: u64 = 8;

impl FakeOpener {
    /// Cameras of `width x height` playing `script` on `clock`.
    pub fn new(script: FakeScript, width: usize, height: usize, clock: ManualClock) -> Self {
        let bank = [Eye::Left, Eye::Right].map(|eye| {
            (0..BANK)
                .map(|k| mjpeg_without_tables(&fake_image(eye, k, width, height)))
                .collect()
        });
        FakeOpener {
            shared: Arc::new(Mutex::new(Shared {
                script: script.frames.into(),
                unplugged: script.unplugged,
                opens: 0,
                bank,
                small: mjpeg_without_tables(&fake_image(Eye::Left, 0, width / 2, height / 2)),
                buffers: 4,
            })),
            clock,
            width,
            height,
        }
    }

    /// Successful opens so far.
    pub fn opens(&self) -> u64 {
        self.shared.lock().unwrap().opens
    }

    /// Scripted frames not yet delivered or lost.
    pub fn remaining(&self) -> usize {
        self.shared.lock().unwrap().script.len()
    }

    pub fn size(&self) -> (usize, usize) {
        (self.width, self.height)
    }
}

impl CameraOpener for FakeOpener {
    type Camera = FakeCameras;

    fn open(&mut self) -> Result<FakeCameras, CameraError> {
        let mut s = self.shared.lock().unwrap();
        if s.gone_at(self.clock.now_us()) {
            return Err(CameraError::Disconnected {
                what: "fake /dev/navcam-left".into(),
                reason: "No such file or directory (os error 2)".into(),
            });
        }
        s.opens += 1;
        // Frames captured before the stream starts are never delivered.
        let now = self.clock.now_us();
        while s.script.front().is_some_and(|f| f.t_us < now) {
            s.script.pop_front();
        }
        Ok(FakeCameras {
            shared: self.shared.clone(),
            clock: self.clock.clone(),
            buf: Vec::new(),
        })
    }

    fn describe(&self) -> String {
        "fake cameras".into()
    }
}

/// An open fake camera pair.
#[derive(Debug)]
pub struct FakeCameras {
    shared: Arc<Mutex<Shared>>,
    clock: ManualClock,
    buf: Vec<u8>,
}

impl StereoCamera for FakeCameras {
    fn next_frame(&mut self, timeout: Duration) -> Result<RawFrame<'_>, CameraError> {
        let mut s = self.shared.lock().unwrap();
        let now = self.clock.now_us();
        let deadline = now + timeout.as_micros() as u64;
        let gone = |s: &Shared, t: u64| s.gone_at(t);
        // Frames that found every driver buffer full were never captured.
        let mut waiting = [0usize; 2];
        let limit = s.buffers;
        s.script.retain(|f| {
            if f.arrive_us > now {
                return true;
            }
            waiting[f.eye.index()] += 1;
            waiting[f.eye.index()] <= limit
        });
        if gone(&s, now) {
            return Err(CameraError::Disconnected {
                what: "fake /dev/navcam-left".into(),
                reason: "No such device (os error 19)".into(),
            });
        }
        // An unplug before the next frame (or the deadline) ends the stream at that moment.
        let next_arrival = s.script.front().map(|f| f.arrive_us);
        let horizon = next_arrival.unwrap_or(deadline).min(deadline);
        if let Some(&(from, _)) = s
            .unplugged
            .iter()
            .filter(|&&(a, _)| a > now && a <= horizon)
            .min_by_key(|&&(a, _)| a)
        {
            self.clock.set_us(from);
            // Frames captured while unplugged are lost.
            let unplugged = s.unplugged.clone();
            s.script
                .retain(|f| !unplugged.iter().any(|&(a, b)| f.t_us >= a && f.t_us < b));
            return Err(CameraError::Disconnected {
                what: "fake /dev/navcam-left".into(),
                reason: "No such device (os error 19)".into(),
            });
        }
        match s.script.front().copied() {
            Some(f) if f.arrive_us <= deadline => {
                s.script.pop_front();
                self.clock.set_us(f.arrive_us);
                let img = &s.bank[f.eye.index()][(f.tick % BANK) as usize];
                self.buf.clear();
                match f.fault {
                    Fault::None | Fault::Damaged => self.buf.extend_from_slice(img),
                    Fault::Truncated => self.buf.extend_from_slice(&img[..img.len() / 2]),
                    Fault::Garbage => self
                        .buf
                        .extend((0..4000u32).map(|i| (i * 7919 % 251) as u8)),
                    Fault::WrongSize => self.buf.extend_from_slice(&s.small),
                }
                Ok(RawFrame {
                    eye: f.eye,
                    t_us: f.t_us,
                    bytes: &self.buf,
                    damaged: f.fault == Fault::Damaged,
                })
            }
            _ => {
                self.clock.set_us(deadline);
                Err(CameraError::Timeout {
                    what: "fake cameras".into(),
                    waited_ms: timeout.as_millis() as u64,
                })
            }
        }
    }
}
