//! The two LifeCams through V4L2 (feature `v4l`): [`V4lOpener`] opens both devices, sets
//! MJPEG at the configured size and rate, sets the controls of [`super::controls::plan`],
//! and starts mmap streaming with a fixed buffer count; [`V4lPair`] waits on both file
//! descriptors with `poll(2)` and hands out whichever frame is ready first, stamped with the
//! kernel's monotonic capture time. [`probe`] describes one device for `navcam doctor`.
//!
//! Device errors map to [`CameraError`]: a missing node or `ENODEV` (unplugged) is
//! `Disconnected`; a device that cannot do MJPEG at the asked size is `Unsupported`.

use super::CaptureConfig;
use super::camera::{CameraError, CameraOpener, RawFrame, StereoCamera};
use super::controls::{self, ControlReport, ControlSetting, ControlValue};
use super::pair::Eye;
use std::io;
use std::time::{Duration, Instant};
use v4l::buffer::{Flags as BufFlags, Type};
use v4l::control::{Control, Value};
use v4l::io::mmap::Stream as MmapStream;
use v4l::io::traits::{CaptureStream, Stream as _};
use v4l::video::Capture;
use v4l::{Device, Format, FourCC};

const MJPG: &[u8; 4] = b"MJPG";

fn is_gone(e: &io::Error) -> bool {
    matches!(
        e.raw_os_error(),
        Some(libc::ENOENT | libc::ENODEV | libc::ENXIO | libc::EIO | libc::ESHUTDOWN | libc::EPIPE)
    )
}

fn map_err(path: &str, doing: &str, e: io::Error) -> CameraError {
    if is_gone(&e) {
        CameraError::Disconnected {
            what: path.to_string(),
            reason: format!("{doing}: {e}"),
        }
    } else {
        CameraError::Failed {
            what: path.to_string(),
            reason: format!("{doing}: {e}"),
        }
    }
}

/// One open, streaming camera.
pub struct V4lCamera {
    path: String,
    eye: Eye,
    dev: Device,
    stream: Option<MmapStream<'static>>,
    controls: ControlReport,
    /// The frame interval the driver settled on, as frames per second.
    fps: f64,
}

impl V4lCamera {
    /// Opens `path`, sets MJPEG `width x height` at `fps`, allocates `buffers` mmap buffers,
    /// starts streaming and sets the controls.
    pub fn open(path: &str, eye: Eye, cfg: &CaptureConfig) -> Result<V4lCamera, CameraError> {
        let dev = Device::with_path(path).map_err(|e| map_err(path, "open", e))?;
        let caps = dev
            .query_caps()
            .map_err(|e| map_err(path, "VIDIOC_QUERYCAP", e))?;
        let need = v4l::capability::Flags::VIDEO_CAPTURE | v4l::capability::Flags::STREAMING;
        if !caps.capabilities.contains(need) {
            return Err(CameraError::Unsupported {
                what: path.to_string(),
                reason: format!(
                    "{} ({}) cannot stream video capture (a metadata node? use the camera's first /dev/video node)",
                    caps.card, caps.driver
                ),
            });
        }
        let want = Format::new(cfg.width, cfg.height, FourCC::new(MJPG));
        let got = dev
            .set_format(&want)
            .map_err(|e| map_err(path, "VIDIOC_S_FMT", e))?;
        if got.fourcc != FourCC::new(MJPG) || got.width != cfg.width || got.height != cfg.height {
            return Err(CameraError::Unsupported {
                what: path.to_string(),
                reason: format!(
                    "asked MJPG {}x{}, driver set {} {}x{}",
                    cfg.width, cfg.height, got.fourcc, got.width, got.height
                ),
            });
        }
        let params = dev
            .set_params(&v4l::video::capture::Parameters::with_fps(cfg.fps))
            .map_err(|e| map_err(path, "VIDIOC_S_PARM", e))?;
        let iv = params.interval;
        let fps = if iv.numerator == 0 {
            0.0
        } else {
            iv.denominator as f64 / iv.numerator as f64
        };
        if (fps - cfg.fps as f64).abs() > 0.5 {
            log::warn!("{path}: asked {} fps, driver set {fps:.2}", cfg.fps);
        }
        let mut stream = MmapStream::with_buffers(&dev, Type::VideoCapture, cfg.buffers)
            .map_err(|e| map_err(path, "VIDIOC_REQBUFS/mmap", e))?;
        stream.set_timeout(Duration::from_millis(cfg.frame_timeout_ms.max(1000)));
        let mut cam = V4lCamera {
            path: path.to_string(),
            eye,
            dev,
            stream: None,
            controls: ControlReport::default(),
            fps,
        };
        // The first `next` queues every buffer and starts streaming; its frame (often dark)
        // is thrown away. UVC cameras apply some controls only while streaming, so they are
        // set after that.
        // (The stream is in `cam` first, so that a failure stops it through our Drop.)
        cam.stream = Some(stream);
        if let Some(s) = cam.stream.as_mut() {
            s.next()
                .map_err(|e| map_err(path, "first frame (VIDIOC_STREAMON/DQBUF)", e))?;
        }
        cam.controls = apply_controls(&cam.dev, &controls::plan(cfg));
        if !cam.controls.is_clean() {
            log::warn!("{path} ({eye}): controls: {}", cam.controls.summary());
        }
        Ok(cam)
    }

    /// What the camera made of the control plan.
    pub fn controls(&self) -> &ControlReport {
        &self.controls
    }

    /// The frame rate the driver set.
    pub fn fps(&self) -> f64 {
        self.fps
    }

    fn fd(&self) -> i32 {
        self.stream.as_ref().map_or(-1, |s| s.handle().fd())
    }

    fn dequeue(&mut self) -> Result<RawFrame<'_>, CameraError> {
        let eye = self.eye;
        let stream = self.stream.as_mut().expect("streaming while open");
        match stream.next() {
            Ok((buf, meta)) => {
                let used = (meta.bytesused as usize).min(buf.len());
                let t = meta.timestamp;
                let t_us = (t.sec as i64 * 1_000_000 + t.usec as i64).max(0) as u64;
                Ok(RawFrame {
                    eye,
                    t_us,
                    bytes: &buf[..used],
                    damaged: meta.flags.contains(BufFlags::ERROR) || used == 0,
                })
            }
            Err(e) => Err(map_err(&self.path, "VIDIOC_DQBUF", e)),
        }
    }
}

impl Drop for V4lCamera {
    fn drop(&mut self) {
        if let Some(mut s) = self.stream.take() {
            match s.stop() {
                // The stream's own drop stops it again, which is harmless.
                Ok(()) => drop(s),
                Err(e) if e.raw_os_error() == Some(libc::ENODEV) => drop(s),
                Err(e) => {
                    // v4l's drop would panic on this error; leak the mapping instead.
                    log::error!("{}: VIDIOC_STREAMOFF: {e}", self.path);
                    std::mem::forget(s);
                }
            }
        }
    }
}

fn read_control(dev: &Device, id: u32) -> io::Result<ControlValue> {
    match dev.control(id)?.value {
        Value::Integer(v) => Ok(ControlValue::Int(v)),
        Value::Boolean(b) => Ok(ControlValue::Bool(b)),
        other => Err(io::Error::other(format!("unexpected value {other:?}"))),
    }
}

fn as_int(v: ControlValue) -> i64 {
    match v {
        ControlValue::Bool(b) => b as i64,
        ControlValue::Int(i) => i,
    }
}

/// Sets each control by id and reads it back.
pub fn apply_controls(dev: &Device, plan: &[ControlSetting]) -> ControlReport {
    controls::apply(plan, |c| {
        let value = match c.value {
            ControlValue::Bool(b) => Value::Boolean(b),
            ControlValue::Int(i) => Value::Integer(i),
        };
        dev.set_control(Control { id: c.id, value })
            .map_err(|e| format!("set: {e}"))?;
        let back = read_control(dev, c.id).map_err(|e| format!("read back: {e}"))?;
        // Booleans may come back as integers (and the other way round); compare numerically.
        Ok(if as_int(back) == as_int(c.value) {
            c.value
        } else {
            back
        })
    })
}

/// Opens both cameras of a [`CaptureConfig`].
#[derive(Clone, Debug)]
pub struct V4lOpener {
    cfg: CaptureConfig,
    /// Control reports of the last open, left and right.
    last_controls: Option<[ControlReport; 2]>,
}

impl V4lOpener {
    pub fn new(cfg: CaptureConfig) -> Self {
        V4lOpener {
            cfg,
            last_controls: None,
        }
    }

    /// What each camera made of the control plan at the last open.
    pub fn last_controls(&self) -> Option<&[ControlReport; 2]> {
        self.last_controls.as_ref()
    }
}

impl CameraOpener for V4lOpener {
    type Camera = V4lPair;

    fn open(&mut self) -> Result<V4lPair, CameraError> {
        let left = V4lCamera::open(&self.cfg.left, Eye::Left, &self.cfg)?;
        let right = V4lCamera::open(&self.cfg.right, Eye::Right, &self.cfg)?;
        self.last_controls = Some([left.controls.clone(), right.controls.clone()]);
        Ok(V4lPair {
            cams: [left, right],
            next_first: 0,
        })
    }

    fn describe(&self) -> String {
        format!("v4l {}+{}", self.cfg.left, self.cfg.right)
    }
}

/// Both cameras, streaming.
pub struct V4lPair {
    cams: [V4lCamera; 2],
    /// Which camera to serve first when both are ready (alternates, so neither starves).
    next_first: usize,
}

impl V4lPair {
    pub fn camera(&self, eye: Eye) -> &V4lCamera {
        &self.cams[eye.index()]
    }
}

impl StereoCamera for V4lPair {
    fn next_frame(&mut self, timeout: Duration) -> Result<RawFrame<'_>, CameraError> {
        let start = Instant::now();
        loop {
            let left = timeout.saturating_sub(start.elapsed());
            let mut fds = [
                libc::pollfd {
                    fd: self.cams[0].fd(),
                    events: libc::POLLIN,
                    revents: 0,
                },
                libc::pollfd {
                    fd: self.cams[1].fd(),
                    events: libc::POLLIN,
                    revents: 0,
                },
            ];
            let ms = left.as_millis().min(i32::MAX as u128) as i32;
            // SAFETY: `fds` is a valid array of two pollfd structures.
            let n = unsafe { libc::poll(fds.as_mut_ptr(), 2, ms) };
            if n < 0 {
                let e = io::Error::last_os_error();
                if e.kind() == io::ErrorKind::Interrupted {
                    continue;
                }
                return Err(map_err(&self.cams[0].path, "poll", e));
            }
            if n == 0 {
                return Err(CameraError::Timeout {
                    what: format!("{}+{}", self.cams[0].path, self.cams[1].path),
                    waited_ms: start.elapsed().as_millis() as u64,
                });
            }
            let first = self.next_first;
            let ready = [first, 1 - first]
                .into_iter()
                .find(|&i| fds[i].revents != 0);
            if let Some(i) = ready {
                self.next_first = 1 - i;
                // POLLERR/POLLHUP after an unplug: the dequeue reports ENODEV.
                return self.cams[i].dequeue();
            }
        }
    }
}

/// What `navcam doctor` shows about one device.
#[derive(Clone, Debug)]
pub struct DeviceInfo {
    pub path: String,
    /// Where the path points (`/dev/video2` for `/dev/navcam-left`).
    pub resolved: String,
    pub card: String,
    pub driver: String,
    pub bus: String,
    /// Pixel formats offered (`"MJPG"`, `"YUYV"`).
    pub formats: Vec<String>,
    /// Frame sizes offered in MJPEG, as `WxH`.
    pub mjpeg_sizes: Vec<String>,
    /// Frame rates offered in MJPEG at the configured size.
    pub mjpeg_fps: Vec<f64>,
    /// Current values of the planned controls: `(name, value or error)`.
    pub controls: Vec<(&'static str, String)>,
}

/// Opens `path` without streaming and describes it.
pub fn probe(path: &str, cfg: &CaptureConfig) -> Result<DeviceInfo, CameraError> {
    let resolved = std::fs::canonicalize(path)
        .map(|p| p.display().to_string())
        .unwrap_or_else(|_| path.to_string());
    let dev = Device::with_path(path).map_err(|e| map_err(path, "open", e))?;
    let caps = dev
        .query_caps()
        .map_err(|e| map_err(path, "VIDIOC_QUERYCAP", e))?;
    let formats = dev
        .enum_formats()
        .map_err(|e| map_err(path, "VIDIOC_ENUM_FMT", e))?;
    let mjpg = FourCC::new(MJPG);
    let mut sizes = Vec::new();
    let mut rates = Vec::new();
    if formats.iter().any(|f| f.fourcc == mjpg) {
        if let Ok(fs) = dev.enum_framesizes(mjpg) {
            for s in fs {
                for d in s.size.to_discrete() {
                    sizes.push(format!("{}x{}", d.width, d.height));
                }
            }
        }
        if let Ok(ivs) = dev.enum_frameintervals(mjpg, cfg.width, cfg.height) {
            for iv in ivs {
                if let v4l::frameinterval::FrameIntervalEnum::Discrete(f) = iv.interval
                    && f.numerator > 0
                {
                    rates.push(f.denominator as f64 / f.numerator as f64);
                }
            }
        }
    }
    let controls = controls::plan(cfg)
        .iter()
        .map(|c| {
            let v = match read_control(&dev, c.id) {
                Ok(v) => v.to_string(),
                Err(e) => format!("unavailable ({e})"),
            };
            (c.name, v)
        })
        .collect();
    Ok(DeviceInfo {
        path: path.to_string(),
        resolved,
        card: caps.card,
        driver: caps.driver,
        bus: caps.bus,
        formats: formats
            .iter()
            .map(|f| f.fourcc.str().unwrap_or("????").to_string())
            .collect(),
        mjpeg_sizes: sizes,
        mjpeg_fps: rates,
        controls,
    })
}
