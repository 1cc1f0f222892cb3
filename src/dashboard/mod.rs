//! The operator's web dashboard (`--dashboard ADDR:PORT` on `navcam run`, `demo`, `capture`):
//! a small HTTP server inside the agent, for a phone or laptop in the field.
//!
//! - `GET /`: the page (HTML, CSS and JS embedded in the binary, nothing from the internet);
//! - `GET /stream.mjpg`: the live view (the [`ViewComposer`] picture: left image with floor
//!   mask and heading, disparity in JET, decision and reason; in capture mode the left image)
//!   as `multipart/x-mixed-replace` JPEGs; `GET /frame.jpg`: the newest one;
//! - `GET /status.json`: decision and reason, stage timings, robot/link state and counters, or
//!   the recording state in capture mode;
//! - `POST /stop`, `POST /resume` (agent) and `POST /label/{left,straight,right,blocked,discard,
//!   pause}` (capture): control, each needing the `[dashboard] token` from the config in an
//!   `X-Navcam-Token` header or a `token` form field. Without a configured token control is
//!   disabled (403 with a message saying so).
//!
//! # The pipeline never waits for the server
//!
//! The pipeline thread talks to the server only through [`Publisher`], which `try_lock`s the
//! shared slots: a busy slot skips this frame's update instead of blocking. The picture is
//! composed only while someone watches and the encoder has taken the previous one, into
//! buffers allocated once; JPEG encoding happens on the server's encoder thread, once per
//! picture for all viewers. Each viewer thread sends the newest JPEG when it is free, so a slow
//! viewer skips frames and never holds others back. Connections are capped
//! ([`DashboardConfig::max_clients`], 503 beyond), requests are bounded in size, and a client
//! silent for [`DashboardConfig::idle_timeout_ms`] is dropped.
//!
//! Operator stops: [`Publisher::take_control`] is what the run loop's `control` callback
//! returns (`Some(true)` = stop, `Some(false)` = resume).

mod http;
mod server;

use crate::agent::perceive::StageTimings;
use crate::agent::run::{AgentStats, FrameEvent, RobotState};
use crate::agent::view::ViewComposer;
use crate::capture::labels::{ChannelLabels, Indicator, LabelError, LabelEvent, LabelInput};
use crate::capture::record::TruthSource;
use crate::decide::Decision;
use crate::image::Rgb;
use crate::link::AgentCounters;
use crate::source::{FrameSource, SourceError, StereoFrame};
use serde::{Deserialize, Serialize};
use std::net::SocketAddr;
use std::sync::atomic::{AtomicBool, AtomicU8, AtomicU64, AtomicUsize, Ordering};
use std::sync::{Arc, Condvar, Mutex, mpsc};
use std::time::{Duration, Instant};
use thiserror::Error;

/// The `[dashboard]` section.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DashboardConfig {
    /// Secret the page must send with Stop, Resume and labels; empty disables control.
    pub token: String,
    /// Most simultaneous connections; more get 503.
    pub max_clients: usize,
    /// JPEG quality of the live view (1-100).
    pub jpeg_quality: u8,
    /// A connection silent (or not reading) for this long is closed, in ms.
    pub idle_timeout_ms: u64,
}

impl Default for DashboardConfig {
    fn default() -> Self {
        DashboardConfig {
            token: String::new(),
            max_clients: 8,
            jpeg_quality: 75,
            idle_timeout_ms: 5000,
        }
    }
}

impl DashboardConfig {
    pub fn validate(&self) -> Result<(), String> {
        if !(1..=64).contains(&self.max_clients) {
            return Err(format!(
                "[dashboard] max_clients = {} is not in 1..=64",
                self.max_clients
            ));
        }
        if !(1..=100).contains(&self.jpeg_quality) {
            return Err(format!(
                "[dashboard] jpeg_quality = {} is not in 1..=100",
                self.jpeg_quality
            ));
        }
        if !(100..=600_000).contains(&self.idle_timeout_ms) {
            return Err(format!(
                "[dashboard] idle_timeout_ms = {} is not in 100..=600000",
                self.idle_timeout_ms
            ));
        }
        if self.token.chars().any(|c| c.is_control()) {
            return Err("[dashboard] token contains control characters".into());
        }
        Ok(())
    }
}

/// The dashboard could not start.
#[derive(Debug, Error)]
pub enum DashboardError {
    #[error("dashboard: cannot listen on {addr}: {source}")]
    Bind {
        addr: String,
        #[source]
        source: std::io::Error,
    },
    #[error("dashboard: {0}")]
    Invalid(String),
}

/// What the dashboard serves: the agent (Stop/Resume) or a recording (labels).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum DashboardMode {
    Agent,
    Capture,
}

/// The agent's state as of its latest frame (all `Copy`: updating it allocates nothing).
#[derive(Clone, Copy, Debug, Default)]
pub(crate) struct AgentStatus {
    seq: u64,
    decision: Option<Decision>,
    sent: Option<crate::link::Command>,
    timings: StageTimings,
    e2e: Duration,
    robot: Option<RobotState>,
    stats: AgentStats,
    link: AgentCounters,
    paused: bool,
    updated: Option<Instant>,
}

/// The recording's state (capture mode).
#[derive(Clone, Copy, Debug, Default)]
pub(crate) struct CaptureStatus {
    pairs: u64,
    seq: u64,
    recording: bool,
    latched: Option<LabelEvent>,
    labels_sent: u64,
    updated: Option<Instant>,
}

/// The newest picture, handed from the pipeline to the encoder thread.
pub(crate) struct Picture {
    img: Rgb,
    seq: u64,
    fresh: bool,
}

/// The newest JPEG, shared by every viewer.
#[derive(Clone)]
pub(crate) struct Jpeg {
    seq: u64,
    bytes: Arc<Vec<u8>>,
}

/// Extra status (e.g. the demo's simulated robot), computed on a server thread when asked.
pub type ExtraStatus = Box<dyn Fn() -> serde_json::Value + Send + Sync>;

pub(crate) struct Shared {
    cfg: DashboardConfig,
    mode: DashboardMode,
    started: Instant,
    picture: Mutex<Picture>,
    picture_cv: Condvar,
    jpeg: Mutex<Option<Jpeg>>,
    jpeg_cv: Condvar,
    agent: Mutex<AgentStatus>,
    capture: Mutex<CaptureStatus>,
    /// 0 = nothing, 1 = stop, 2 = resume: the newest operator command not yet taken.
    control: AtomicU8,
    /// The last command the agent took (same codes; 0 = none yet).
    operator_state: AtomicU8,
    operator_stops: AtomicU64,
    operator_resumes: AtomicU64,
    labels: Mutex<Option<mpsc::Sender<LabelEvent>>>,
    viewers: AtomicUsize,
    clients: AtomicUsize,
    rejected: AtomicU64,
    skipped_updates: AtomicU64,
    quit: AtomicBool,
    extra: Mutex<Option<ExtraStatus>>,
}

const CONTROL_NONE: u8 = 0;
const CONTROL_STOP: u8 = 1;
const CONTROL_RESUME: u8 = 2;

impl Shared {
    fn request(&self, stop: bool) {
        if stop {
            self.operator_stops.fetch_add(1, Ordering::Relaxed);
            self.control.store(CONTROL_STOP, Ordering::SeqCst);
        } else {
            self.operator_resumes.fetch_add(1, Ordering::Relaxed);
            self.control.store(CONTROL_RESUME, Ordering::SeqCst);
        }
    }
}

/// A running dashboard: the server threads, and the [`Publisher`] the pipeline feeds.
pub struct Dashboard {
    shared: Arc<Shared>,
    addr: SocketAddr,
    threads: Vec<std::thread::JoinHandle<()>>,
}

impl Dashboard {
    /// Listens on `addr` (`127.0.0.1:0` picks a free port) and starts serving.
    pub fn start(
        addr: &str,
        cfg: &DashboardConfig,
        mode: DashboardMode,
    ) -> Result<Dashboard, DashboardError> {
        cfg.validate().map_err(DashboardError::Invalid)?;
        let listener =
            std::net::TcpListener::bind(addr).map_err(|source| DashboardError::Bind {
                addr: addr.to_string(),
                source,
            })?;
        let local = listener
            .local_addr()
            .map_err(|source| DashboardError::Bind {
                addr: addr.to_string(),
                source,
            })?;
        let shared = Arc::new(Shared {
            cfg: cfg.clone(),
            mode,
            started: Instant::now(),
            picture: Mutex::new(Picture {
                img: Rgb::new(1, 1),
                seq: 0,
                fresh: false,
            }),
            picture_cv: Condvar::new(),
            jpeg: Mutex::new(None),
            jpeg_cv: Condvar::new(),
            agent: Mutex::new(AgentStatus::default()),
            capture: Mutex::new(CaptureStatus::default()),
            control: AtomicU8::new(CONTROL_NONE),
            operator_state: AtomicU8::new(CONTROL_NONE),
            operator_stops: AtomicU64::new(0),
            operator_resumes: AtomicU64::new(0),
            labels: Mutex::new(None),
            viewers: AtomicUsize::new(0),
            clients: AtomicUsize::new(0),
            rejected: AtomicU64::new(0),
            skipped_updates: AtomicU64::new(0),
            quit: AtomicBool::new(false),
            extra: Mutex::new(None),
        });
        let threads = server::spawn(listener, shared.clone());
        if cfg.token.is_empty() {
            log::warn!(
                "dashboard on http://{local}/ (view only: no [dashboard] token in the config, \
                 so Stop/Resume/labels are disabled)"
            );
        } else {
            log::info!("dashboard on http://{local}/");
        }
        Ok(Dashboard {
            shared,
            addr: local,
            threads,
        })
    }

    /// The address it listens on.
    pub fn addr(&self) -> SocketAddr {
        self.addr
    }

    /// The operator's commands, for the run loop's `control` callback.
    pub fn control(&self) -> Control {
        Control {
            shared: self.shared.clone(),
        }
    }

    /// A publisher for the pipeline thread.
    pub fn publisher(&self) -> Publisher {
        Publisher {
            shared: self.shared.clone(),
            composer: None,
        }
    }

    /// The label input for `navcam capture --labels web`: events from the page's label
    /// buttons; the recording state it is told is shown on the page.
    pub fn labels(&self) -> WebLabels {
        let (tx, rx) = ChannelLabels::new();
        *self.shared.labels.lock().unwrap_or_else(|e| e.into_inner()) = Some(tx);
        WebLabels {
            rx,
            shared: self.shared.clone(),
        }
    }

    /// Adds `f`'s value to `/status.json` as `extra` (computed on a server thread).
    pub fn set_extra_status(&self, f: ExtraStatus) {
        *self.shared.extra.lock().unwrap_or_else(|e| e.into_inner()) = Some(f);
    }

    /// How many Stop / Resume requests the page made.
    pub fn operator_requests(&self) -> (u64, u64) {
        (
            self.shared.operator_stops.load(Ordering::Relaxed),
            self.shared.operator_resumes.load(Ordering::Relaxed),
        )
    }
}

impl Drop for Dashboard {
    fn drop(&mut self) {
        self.shared.quit.store(true, Ordering::SeqCst);
        self.shared.picture_cv.notify_all();
        self.shared.jpeg_cv.notify_all();
        // Wake the accept loop.
        let _ = std::net::TcpStream::connect_timeout(&self.addr, Duration::from_millis(200));
        for t in self.threads.drain(..) {
            let _ = t.join();
        }
    }
}

/// Takes the operator's newest command (Stop / Resume from the page).
#[derive(Clone)]
pub struct Control {
    shared: Arc<Shared>,
}

impl Control {
    /// `Some(true)` = stop, `Some(false)` = resume, `None` = nothing new. Each command is
    /// returned once; a newer one replaces one not yet taken.
    pub fn take(&self) -> Option<bool> {
        let c = self.shared.control.swap(CONTROL_NONE, Ordering::SeqCst);
        if c != CONTROL_NONE {
            // The caller acts on it now: the page shows the state from here on, also while
            // the agent holds a recording and publishes no frames.
            self.shared.operator_state.store(c, Ordering::SeqCst);
        }
        match c {
            CONTROL_STOP => Some(true),
            CONTROL_RESUME => Some(false),
            _ => None,
        }
    }
}

/// The pipeline's side: swaps the newest state and picture into the shared slots without
/// waiting (a slot the server holds is skipped this frame) and without allocating once the
/// composer exists.
pub struct Publisher {
    shared: Arc<Shared>,
    composer: Option<ViewComposer>,
}

impl Publisher {
    /// The operator's newest command, if any: `Some(true)` = stop, `Some(false)` = resume.
    /// This is the run loop's `control` callback.
    pub fn take_control(&self) -> Option<bool> {
        Control {
            shared: self.shared.clone(),
        }
        .take()
    }

    /// Whether a viewer wants pictures and the encoder has taken the last one.
    fn wants_picture(&self) -> bool {
        self.shared.viewers.load(Ordering::Relaxed) > 0
    }

    /// Publishes one processed frame of the agent.
    pub fn frame(&mut self, ev: &FrameEvent<'_>) {
        match self.shared.agent.try_lock() {
            Ok(mut s) => {
                *s = AgentStatus {
                    seq: ev.frame.seq,
                    decision: Some(ev.decision),
                    sent: ev.sent.or(s.sent),
                    timings: ev.timings,
                    e2e: ev.e2e,
                    robot: Some(ev.robot),
                    stats: ev.stats,
                    link: ev.link,
                    paused: ev.paused,
                    updated: Some(Instant::now()),
                };
            }
            Err(_) => {
                self.shared.skipped_updates.fetch_add(1, Ordering::Relaxed);
            }
        }
        if !self.wants_picture() {
            return;
        }
        let Ok(mut pic) = self.shared.picture.try_lock() else {
            return;
        };
        if pic.fresh {
            // The encoder has not taken the previous picture yet: drop this one.
            return;
        }
        let (w, h) = ev.frame.left.size();
        let composer = match &mut self.composer {
            Some(c) if c.canvas().width() == 2 * w => c,
            slot => slot.insert(ViewComposer::new(w, h)),
        };
        let canvas = composer.compose(
            ev.frame.seq,
            &ev.frame.left,
            ev.perceiver,
            &ev.decision,
            &ev.timings,
            ev.e2e.as_secs_f32() * 1e3,
        );
        pic.img.copy_from(canvas);
        pic.seq = ev.frame.seq;
        pic.fresh = true;
        drop(pic);
        self.shared.picture_cv.notify_one();
    }

    /// Publishes a plain picture (capture mode: the left image) of pair `seq`.
    pub fn image(&mut self, seq: u64, img: &Rgb) {
        if let Ok(mut c) = self.shared.capture.try_lock() {
            c.pairs += 1;
            c.seq = seq;
            c.updated = Some(Instant::now());
        }
        if !self.wants_picture() {
            return;
        }
        let Ok(mut pic) = self.shared.picture.try_lock() else {
            return;
        };
        if pic.fresh {
            return;
        }
        pic.img.copy_from(img);
        pic.seq = seq;
        pic.fresh = true;
        drop(pic);
        self.shared.picture_cv.notify_one();
    }
}

/// `navcam capture --labels web`: the page's label buttons as a [`LabelInput`].
pub struct WebLabels {
    rx: ChannelLabels,
    shared: Arc<Shared>,
}

impl LabelInput for WebLabels {
    fn poll(&mut self) -> Result<Option<LabelEvent>, LabelError> {
        let ev = self.rx.poll()?;
        if let Some(e @ (LabelEvent::Label(_) | LabelEvent::Discard)) = ev {
            if let Ok(mut c) = self.shared.capture.lock() {
                c.latched = Some(e);
            }
        }
        Ok(ev)
    }
    fn indicate(&mut self, state: Indicator) -> Result<(), LabelError> {
        if let Ok(mut c) = self.shared.capture.lock() {
            c.recording = state == Indicator::Recording;
        }
        Ok(())
    }
}

/// A frame source that also shows each pair's left image on the dashboard
/// (`navcam capture --dashboard`).
pub struct TapSource<S> {
    pub inner: S,
    publisher: Publisher,
}

impl<S> TapSource<S> {
    pub fn new(inner: S, publisher: Publisher) -> Self {
        TapSource { inner, publisher }
    }
}

impl<S: FrameSource> FrameSource for TapSource<S> {
    fn rig(&self) -> &crate::rig::Rig {
        self.inner.rig()
    }
    fn next_into(&mut self, frame: &mut StereoFrame) -> Result<bool, SourceError> {
        let got = self.inner.next_into(frame)?;
        if got {
            self.publisher.image(frame.seq, &frame.left);
        }
        Ok(got)
    }
    fn describe(&self) -> String {
        self.inner.describe()
    }
}

impl<S: TruthSource> TruthSource for TapSource<S> {
    fn truth(&self) -> Option<crate::session::TruthData<'_>> {
        self.inner.truth()
    }
}

#[cfg(test)]
mod tests;
