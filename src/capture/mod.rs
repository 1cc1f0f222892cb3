//! Field capture: the two LifeCams as a [`crate::source::FrameSource`], and recording
//! labelled sessions from any source.
//!
//! - [`pair`]: pairing left and right frames by kernel capture time (pure).
//! - [`mjpeg`]: completing UVC MJPEG frames with the standard Huffman tables and decoding
//!   them into preallocated buffers.
//! - [`controls`]: the camera controls set at start (fixed focus, manual exposure and white
//!   balance, power-line frequency) and the report of what a camera rejected.
//! - [`camera`]: [`camera::CameraPairSource`], the frame source over any pair of raw MJPEG
//!   cameras ([`camera::StereoCamera`]), with reconnect and backoff; [`fake`] is a scripted
//!   camera pair with injected faults for tests.
//! - `v4l2` (feature `v4l`): the real cameras through V4L2 mmap streaming.
//! - [`labels`]: where labels come from (GPIO buttons with a debouncer, terminal keys, a
//!   channel for the dashboard) and what they mean.
//! - [`record`]: the recorder behind `navcam capture` (continuous or one pair per robot step),
//!   stopping cleanly on write errors.
//!
//! # Building the camera source
//!
//! ```ignore
//! let cfg = navcam::config::Config::load(path)?;
//! let clock = std::sync::Arc::new(navcam::clock::MonotonicClock::new());
//! let source = navcam::capture::open_cameras(&cfg.capture, clock)?; // feature "v4l"
//! ```
//!
//! `open_cameras` opens nothing yet: the first `next_into` opens both devices, and after an
//! unplug every later call retries with backoff, returning `SourceError::Disconnected` until
//! the cameras are back (the agent stops the robot meanwhile).

pub mod camera;
pub mod controls;
pub mod fake;
pub mod labels;
pub mod mjpeg;
pub mod pair;
pub mod record;
pub mod sources;
#[cfg(feature = "v4l")]
pub mod v4l2;

pub use camera::{
    CameraError, CameraOpener, CameraPairSource, CaptureStats, RawFrame, StereoCamera,
};
pub use pair::{Eye, Pairer};

use serde::{Deserialize, Serialize};

/// The `[capture]` section: the cameras, their controls, pairing, reconnecting and the GPIO
/// pins of the label buttons.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CaptureConfig {
    pub left: String,
    pub right: String,
    pub width: u32,
    pub height: u32,
    pub fps: u32,
    pub buffers: u32,
    pub max_skew_ms: f64,
    pub frame_timeout_ms: u64,
    pub out_width: u32,
    pub out_height: u32,
    pub reconnect_min_ms: u64,
    pub reconnect_max_ms: u64,
    pub focus: i64,
    pub exposure: i64,
    pub white_balance_k: i64,
    pub power_line_hz: u32,
    pub brightness: i64,
    pub contrast: i64,
    pub saturation: i64,
    pub sharpness: i64,
    pub backlight_compensation: i64,
    pub button_pins: [u8; 5],
    pub pause_pin: u8,
    pub led_pin: u8,
    pub buttons_active_low: bool,
    pub debounce_ms: u64,
    pub step_turn_deg: i32,
    pub step_settle_ms: u64,
}

impl Default for CaptureConfig {
    fn default() -> Self {
        CaptureConfig {
            left: "/dev/navcam-left".into(),
            right: "/dev/navcam-right".into(),
            width: 640,
            height: 480,
            fps: 30,
            buffers: 4,
            max_skew_ms: 10.0,
            frame_timeout_ms: 1000,
            out_width: 320,
            out_height: 240,
            reconnect_min_ms: 250,
            reconnect_max_ms: 5000,
            focus: 0,
            exposure: 156,
            white_balance_k: 4500,
            power_line_hz: 50,
            brightness: 133,
            contrast: 5,
            saturation: 83,
            sharpness: 25,
            backlight_compensation: 0,
            button_pins: [5, 6, 13, 19, 26],
            pause_pin: 21,
            led_pin: 20,
            buttons_active_low: true,
            debounce_ms: 30,
            step_turn_deg: 30,
            step_settle_ms: 300,
        }
    }
}

/// Largest buffer count per camera (the pairer's slots are sized for it).
pub const MAX_BUFFERS: u32 = 8;

impl CaptureConfig {
    /// Checks ranges; the message names the field.
    pub fn validate(&self) -> Result<(), String> {
        let bad = |field: &str, why: String| Err(format!("capture.{field}: {why}"));
        if self.left.is_empty() || self.right.is_empty() {
            return bad("left/right", "device paths must not be empty".into());
        }
        if self.left == self.right {
            return bad("right", format!("same device as left ({})", self.left));
        }
        for (f, v, max) in [
            ("width", self.width, 4096),
            ("height", self.height, 4096),
            ("out_width", self.out_width, 4096),
            ("out_height", self.out_height, 4096),
        ] {
            if v == 0 || v > max || v % 2 != 0 {
                return bad(f, format!("{v} is not an even number in 2..={max}"));
            }
        }
        if self.out_width > self.width || self.out_height > self.height {
            return bad(
                "out_width",
                format!(
                    "processing size {}x{} exceeds the capture size {}x{}",
                    self.out_width, self.out_height, self.width, self.height
                ),
            );
        }
        if !(1..=120).contains(&self.fps) {
            return bad("fps", format!("{} is not in 1..=120", self.fps));
        }
        if !(2..=MAX_BUFFERS).contains(&self.buffers) {
            return bad(
                "buffers",
                format!("{} is not in 2..={MAX_BUFFERS}", self.buffers),
            );
        }
        if !(self.max_skew_ms > 0.0 && self.max_skew_ms < 1000.0 / self.fps as f64) {
            return bad(
                "max_skew_ms",
                format!(
                    "{} is not above 0 and below one frame period ({:.1} ms)",
                    self.max_skew_ms,
                    1000.0 / self.fps as f64
                ),
            );
        }
        if self.frame_timeout_ms < 50 {
            return bad(
                "frame_timeout_ms",
                format!("{} is below 50", self.frame_timeout_ms),
            );
        }
        if self.reconnect_min_ms == 0 || self.reconnect_max_ms < self.reconnect_min_ms {
            return bad(
                "reconnect_max_ms",
                format!(
                    "need 0 < reconnect_min_ms ({}) <= reconnect_max_ms ({})",
                    self.reconnect_min_ms, self.reconnect_max_ms
                ),
            );
        }
        if ![0, 50, 60].contains(&self.power_line_hz) {
            return bad(
                "power_line_hz",
                format!("{} is not 0, 50 or 60", self.power_line_hz),
            );
        }
        let mut pins: Vec<u8> = self.button_pins.to_vec();
        pins.extend([self.pause_pin, self.led_pin]);
        if pins.iter().any(|&p| p > 27) {
            return bad(
                "button_pins",
                format!("BCM pins must be 0..=27, got {pins:?}"),
            );
        }
        let mut sorted = pins.clone();
        sorted.sort();
        sorted.dedup();
        if sorted.len() != pins.len() {
            return bad(
                "button_pins",
                format!("pins must be distinct, got {pins:?}"),
            );
        }
        if self.debounce_ms == 0 || self.debounce_ms > 500 {
            return bad(
                "debounce_ms",
                format!("{} is not in 1..=500", self.debounce_ms),
            );
        }
        if !(10..=30).contains(&self.step_turn_deg) || self.step_turn_deg % 10 != 0 {
            return bad(
                "step_turn_deg",
                format!("{} is not 10, 20 or 30", self.step_turn_deg),
            );
        }
        Ok(())
    }

    /// The pairing limit in microseconds.
    pub fn max_skew_us(&self) -> u64 {
        (self.max_skew_ms * 1000.0).round() as u64
    }
}

/// The two LifeCams named in `cfg`, as a frame source (nothing is opened until the first
/// frame is asked for).
#[cfg(feature = "v4l")]
pub fn open_cameras(
    cfg: &CaptureConfig,
    clock: std::sync::Arc<dyn crate::clock::Clock>,
) -> Result<CameraPairSource<v4l2::V4lOpener>, crate::source::SourceError> {
    cfg.validate()
        .map_err(crate::source::SourceError::Invalid)?;
    Ok(CameraPairSource::new(
        v4l2::V4lOpener::new(cfg.clone()),
        cfg,
        clock,
    ))
}
