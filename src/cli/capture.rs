//! `navcam capture`: records a labelled session from the cameras, the simulator or a replayed
//! session (see `navcam::capture::record` and, for what a label applies to,
//! `navcam::capture::labels`). Prints a one-line JSON summary at the end. Exit status 0 when
//! the recording ended normally (source end, quit, frame limit, signal), 1 on a write error
//! (what was written before it is kept) or any other error.

use anyhow::{Context, bail};
use navcam::capture::labels::{KeyLabels, LabelInput, NoLabels};
use navcam::capture::record::{self, RecordOptions, StepRobot, Stopped, TruthSource};
use navcam::capture::sources::{LinkRobot, ReplayWithTruth, SimWithTruth};
use navcam::clock::{Clock, MonotonicClock};
use navcam::config::Config;
use navcam::link::{AgentConfig, AgentLink, UdpTransport};
use navcam::session::{Pace, ReplaySource, SessionMeta, SessionWriter, SourceKind};
use navcam::sim::source::{SimSource, SimSourceConfig, WalkMode};
use navcam::source::FrameSource;
use navcam::wire::{Key, LinkKeys};
use serde_json::json;
use std::net::{SocketAddr, ToSocketAddrs};
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;
use std::time::Duration;

#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
enum SourceArg {
    V4l,
    Sim,
    Replay,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
enum LabelsArg {
    Gpio,
    Keys,
    Web,
    None,
}

/// Record a labelled session (stereo pairs, original MJPEG bytes) from the cameras, the
/// simulator or a recorded session.
#[derive(clap::Args)]
pub struct Args {
    /// Session directory to create.
    #[arg(long, value_name = "DIR")]
    out: PathBuf,
    /// Where pairs come from.
    #[arg(long, value_enum)]
    source: SourceArg,
    /// The session to replay (`--source replay`).
    #[arg(long, value_name = "SESSION")]
    from: Option<PathBuf>,
    /// Where labels come from: GPIO buttons, terminal keys (l s r b d, space, q), the
    /// dashboard, or none (the source's own labels, e.g. the simulator's ground truth).
    #[arg(long, value_enum, default_value = "none")]
    labels: LabelsArg,
    /// One pair per label press (and, with --to, one robot step per pair after its Ack).
    #[arg(long)]
    step: bool,
    /// Stop after this many pairs.
    #[arg(long, value_name = "N")]
    frames: Option<u64>,
    /// The robot's address (HOST:PORT), for step mode.
    #[arg(long, value_name = "ADDR", requires = "key")]
    to: Option<String>,
    /// The link key file (from `navcam keygen`).
    #[arg(long, value_name = "FILE")]
    key: Option<PathBuf>,
    /// Configuration file (cameras, pins, step moves).
    #[arg(long, value_name = "FILE")]
    config: Option<PathBuf>,
    /// Simulator: world seed.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Simulator: pairs per second of a continuous walk (step mode takes one per move).
    #[arg(long, default_value_t = 10.0)]
    fps: f64,
    /// Simulator and replay: run as fast as possible instead of in real time.
    #[arg(long)]
    fast: bool,
    /// Simulator: also store the ground-truth disparity (PFM, ~300 KB per pair).
    #[arg(long)]
    disparity: bool,
    /// Free-form description stored in session.toml.
    #[arg(long, default_value = "")]
    description: String,
    /// Serve the web dashboard on ADDR:PORT: the live left image and the recording state,
    /// and with `--labels web` the label buttons (they need `[dashboard] token` in the config).
    #[arg(long, value_name = "ADDR:PORT")]
    dashboard: Option<String>,
}

/// The source, its truth and what the session should say about it.
trait Recordable: FrameSource + TruthSource {}
impl<T: FrameSource + TruthSource> Recordable for T {}
impl TruthSource for Box<dyn Recordable> {
    fn truth(&self) -> Option<navcam::session::TruthData<'_>> {
        (**self).truth()
    }
}

pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    let cfg = match &args.config {
        Some(p) => Config::load(p)?,
        None => Config::default(),
    };
    let clock: Arc<dyn Clock> = Arc::new(MonotonicClock::new());
    let (mut source, kind, rig, flush): (Box<dyn Recordable>, SourceKind, _, u32) =
        match args.source {
            SourceArg::Sim => {
                let mut sc = SimSourceConfig::new(args.seed);
                sc.mode = if args.step {
                    WalkMode::PerMove
                } else {
                    if !(args.fps > 0.0 && args.fps <= 1000.0) {
                        bail!("--fps {} is not in (0, 1000]", args.fps);
                    }
                    WalkMode::Continuous { fps: args.fps }
                };
                sc.paced = !args.fast;
                let rig = sc.rig.clone();
                let src = SimSource::new(sc, clock.clone()).context("creating the simulator")?;
                (
                    Box::new(SimWithTruth {
                        src,
                        disparity: args.disparity,
                    }),
                    SourceKind::Sim,
                    rig,
                    0,
                )
            }
            SourceArg::Replay => {
                let from = args
                    .from
                    .as_ref()
                    .context("--source replay needs --from SESSION")?;
                let pace = if args.fast {
                    Pace::Fast
                } else {
                    Pace::Recorded
                };
                let src = ReplaySource::open(from, pace, clock.clone())
                    .with_context(|| format!("opening {}", from.display()))?;
                for issue in src.reader().issues() {
                    log::warn!("{}: {issue}", from.display());
                }
                let rig = src.rig().clone();
                (
                    Box::new(ReplayWithTruth::new(src)),
                    SourceKind::Replay,
                    rig,
                    0,
                )
            }
            SourceArg::V4l => open_v4l(&cfg, clock.clone())?,
        };
    let dash = super::run::start_dashboard(
        args.dashboard.as_deref(),
        &cfg,
        navcam::dashboard::DashboardMode::Capture,
    )?;
    if let Some(d) = &dash {
        source = Box::new(navcam::dashboard::TapSource::new(source, d.publisher()));
    }
    let mut labels: Box<dyn LabelInput> = match args.labels {
        LabelsArg::None => Box::new(NoLabels),
        LabelsArg::Keys => {
            eprintln!(
                "keys: l Left, s Straight, r Right, b Blocked, d Discard, space pause, q quit"
            );
            Box::new(KeyLabels::stdin()?)
        }
        LabelsArg::Gpio => open_gpio(&cfg, clock.clone())?,
        LabelsArg::Web => match &dash {
            Some(d) => Box::new(d.labels()),
            None => bail!("--labels web needs --dashboard ADDR:PORT (the page has the buttons)"),
        },
    };
    super::run::announce_dashboard(dash.as_ref());
    let mut robot: Option<Box<dyn StepRobot>> = match (&args.to, &args.key) {
        (Some(to), Some(key)) => {
            if !args.step {
                bail!("--to is only used in --step mode (one robot step per pair)");
            }
            let key = Key::load(key)?;
            let addr: SocketAddr = to
                .to_socket_addrs()
                .with_context(|| format!("resolving --to {to}"))?
                .next()
                .with_context(|| format!("--to {to} resolves to no address"))?;
            let bind = if addr.is_ipv6() {
                "[::]:0"
            } else {
                "0.0.0.0:0"
            };
            let t = UdpTransport::bind(bind).with_context(|| format!("binding {bind}"))?;
            Some(Box::new(LinkRobot {
                link: AgentLink::new(
                    t,
                    addr,
                    LinkKeys::new(&key),
                    MonotonicClock::new(),
                    AgentConfig::default(),
                ),
                turn_deg: cfg.capture.step_turn_deg,
                step_mm: cfg.decide.step_mm as u32,
            }))
        }
        _ => None,
    };
    let mut meta = SessionMeta::new(kind, rig);
    meta.description = if args.description.is_empty() {
        format!(
            "navcam capture from {} (labels {:?}{})",
            source.describe(),
            args.labels,
            if args.step { ", step mode" } else { "" }
        )
    } else {
        args.description.clone()
    };
    let mut writer = SessionWriter::create(&args.out, &meta, clock.clone())
        .with_context(|| format!("creating session {}", args.out.display()))?;
    let quit = super::signals::install();
    let opts = RecordOptions {
        step: args.step,
        max_frames: args.frames,
        settle: Duration::from_millis(cfg.capture.step_settle_ms),
        flush_pairs: flush,
        auto_step: args.step && args.labels == LabelsArg::None,
        poll_interval: Duration::from_millis(20),
    };
    eprintln!(
        "recording {} into {}",
        source.describe(),
        args.out.display()
    );
    let summary = record::record(
        source.as_mut(),
        labels.as_mut(),
        &mut writer,
        robot.as_deref_mut().map(|r| r as &mut dyn StepRobot),
        clock.as_ref(),
        &opts,
        quit,
    );
    drop(labels); // restores the terminal before printing
    let summary = summary?;
    let close = writer.close();
    let stopped = match &summary.stopped {
        Stopped::SourceEnded => "source_ended".to_string(),
        Stopped::Quit => "quit".into(),
        Stopped::FrameLimit => "frame_limit".into(),
        Stopped::Signal => "signal".into(),
        Stopped::WriteError(e) => format!("write_error: {e}"),
    };
    let l = summary.labelled;
    println!(
        "{}",
        json!({
            "session": args.out.display().to_string(),
            "written": summary.written,
            "labelled": {"Left": l[0], "Straight": l[1], "Right": l[2], "Blocked": l[3]},
            "unlabelled": summary.unlabelled,
            "corrupt": summary.corrupt,
            "source_errors": summary.source_errors,
            "paused": summary.paused,
            "moves": summary.moves,
            "moves_failed": summary.moves_failed,
            "stopped": stopped,
        })
    );
    if let Stopped::WriteError(e) = &summary.stopped {
        eprintln!(
            "navcam: recording stopped: {e}; the {} pairs written before are kept in {}",
            summary.written,
            args.out.display()
        );
        return Ok(ExitCode::FAILURE);
    }
    close.with_context(|| format!("closing {}", args.out.display()))?;
    Ok(ExitCode::SUCCESS)
}

type Opened = (Box<dyn Recordable>, SourceKind, navcam::rig::Rig, u32);

#[cfg(feature = "v4l")]
fn open_v4l(cfg: &Config, clock: Arc<dyn Clock>) -> anyhow::Result<Opened> {
    let c = &cfg.capture;
    let src = navcam::capture::open_cameras(c, clock)?;
    // The session stores the cameras' own frames, at the capture size.
    let rig = navcam::rig::Rig::default().scaled_to(c.width, c.height);
    Ok((Box::new(src), SourceKind::V4l, rig, c.buffers))
}

#[cfg(not(feature = "v4l"))]
fn open_v4l(_: &Config, _: Arc<dyn Clock>) -> anyhow::Result<Opened> {
    bail!("this navcam was built without the v4l feature (build with --features v4l or pi)")
}

#[cfg(feature = "rppal")]
fn open_gpio(cfg: &Config, clock: Arc<dyn Clock>) -> anyhow::Result<Box<dyn LabelInput>> {
    use navcam::capture::labels::{GpioLabels, LabelEvent};
    let c = &cfg.capture;
    let gpio = rppal::gpio::Gpio::new().context("opening the GPIO chip")?;
    let pin = |n: u8| -> anyhow::Result<rppal::gpio::InputPin> {
        let p = gpio.get(n).with_context(|| format!("GPIO BCM{n}"))?;
        Ok(if c.buttons_active_low {
            p.into_input_pullup()
        } else {
            p.into_input_pulldown()
        })
    };
    let mut buttons = Vec::new();
    for (n, ev) in c.button_pins.iter().zip(LabelEvent::BUTTONS) {
        buttons.push((pin(*n)?, ev));
    }
    buttons.push((pin(c.pause_pin)?, LabelEvent::TogglePause));
    let led = gpio
        .get(c.led_pin)
        .with_context(|| format!("GPIO BCM{} (LED)", c.led_pin))?
        .into_output_low();
    Ok(Box::new(GpioLabels::new(
        buttons,
        Some(led),
        c.buttons_active_low,
        Duration::from_millis(c.debounce_ms),
        clock,
    )))
}

#[cfg(not(feature = "rppal"))]
fn open_gpio(_: &Config, _: Arc<dyn Clock>) -> anyhow::Result<Box<dyn LabelInput>> {
    bail!("this navcam was built without the rppal feature (build with --features pi)")
}
