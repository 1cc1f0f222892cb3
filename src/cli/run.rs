//! `navcam run [--config F] [--source S] [--mode M] [--robot ADDR --key F] [--report DIR]`:
//! the agent on the robot. Frames from the cameras (or `sim`, `replay:DIR`), perceived,
//! decided and sent to Pepper's bridge over the authenticated UDP link, until SIGINT/SIGTERM
//! or the end of a recording; the robot is stopped before exit. Logs (`RUST_LOG`, default
//! info) carry a summary line every second; the run ends with one JSON line of totals.

use anyhow::{Context, bail};
use navcam::agent::build::{Models, build, calibrated_rig};
use navcam::agent::report::Report;
use navcam::agent::run::{Agent, CommandLink, FrameEvent, Mode, run};
use navcam::agent::sources::{Opened, SourceSpec, open};
use navcam::clock::{Clock, MonotonicClock};
use navcam::config::Config;
use navcam::link::{AgentLink, UdpTransport};
use navcam::wire::{Key, LinkKeys};
use serde_json::json;
use std::net::{SocketAddr, ToSocketAddrs};
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;

/// Run the agent: cameras -> perception -> decision -> Pepper.
#[derive(clap::Args)]
pub struct Args {
    /// Configuration (TOML; every key documented by `navcam config --print-defaults`).
    #[arg(long)]
    config: Option<PathBuf>,
    /// Frame source, overriding `[agent] source`: v4l, sim, sim:SEED or replay:DIR.
    #[arg(long)]
    source: Option<SourceSpec>,
    /// step or continuous, overriding `[agent] mode`.
    #[arg(long)]
    mode: Option<Mode>,
    /// The bridge's address (HOST:PORT), overriding `[link] robot`.
    #[arg(long)]
    robot: Option<String>,
    /// The link key file, overriding `[link] key`.
    #[arg(long)]
    key: Option<PathBuf>,
    /// Recordings and the simulator: as fast as possible instead of the recorded pace.
    #[arg(long)]
    fast: bool,
    /// Stop after this many frames.
    #[arg(long)]
    max_frames: Option<u64>,
    /// Write a report (HTML + one picture per frame) into this directory.
    #[arg(long)]
    report: Option<PathBuf>,
    /// Serve the web dashboard on ADDR:PORT (e.g. 0.0.0.0:8080; Stop/Resume need
    /// `[dashboard] token` in the config).
    #[arg(long, value_name = "ADDR:PORT")]
    dashboard: Option<String>,
}

/// Starts the dashboard for `--dashboard ADDR:PORT`, if given. The caller announces it
/// ([`announce_dashboard`]) once everything it serves is wired.
pub fn start_dashboard(
    addr: Option<&str>,
    cfg: &Config,
    mode: navcam::dashboard::DashboardMode,
) -> anyhow::Result<Option<navcam::dashboard::Dashboard>> {
    let Some(addr) = addr else { return Ok(None) };
    Ok(Some(navcam::dashboard::Dashboard::start(
        addr,
        &cfg.dashboard,
        mode,
    )?))
}

/// Prints the dashboard's address (tests and scripts read this line).
pub fn announce_dashboard(d: Option<&navcam::dashboard::Dashboard>) {
    if let Some(d) = d {
        eprintln!("navcam: dashboard on http://{}/", d.addr());
    }
}

pub fn run_cmd(args: Args) -> anyhow::Result<ExitCode> {
    let mut cfg = match &args.config {
        Some(p) => Config::load(p)?,
        None => Config::default(),
    };
    if let Some(m) = args.mode {
        cfg.agent.mode = m;
    }
    let spec = match &args.source {
        Some(s) => s.clone(),
        None => cfg
            .agent
            .source
            .parse()
            .map_err(|e: String| anyhow::anyhow!("[agent] source: {e}"))?,
    };
    let robot_s = args.robot.clone().unwrap_or_else(|| cfg.link.robot.clone());
    let key_path = args.key.clone().unwrap_or_else(|| cfg.link.key.clone());
    let key = Key::load(&key_path).with_context(|| format!("link key {}", key_path.display()))?;
    let robot: SocketAddr = robot_s
        .to_socket_addrs()
        .with_context(|| format!("resolving the robot address {robot_s}"))?
        .next()
        .with_context(|| format!("{robot_s} resolves to no address"))?;
    let clock: Arc<dyn Clock> = Arc::new(MonotonicClock::new());
    let opened = open(
        &spec,
        &cfg,
        clock.clone(),
        args.fast,
        cfg.agent.mode == Mode::Continuous,
    )
    .context("opening the frame source")?;
    let bind = if robot.is_ipv6() && cfg.link.bind == "0.0.0.0:0" {
        "[::]:0".to_string()
    } else {
        cfg.link.bind.clone()
    };
    let transport = UdpTransport::bind(&bind).with_context(|| format!("binding {bind}"))?;
    let link = AgentLink::new(
        transport,
        robot,
        LinkKeys::new(&key),
        clock.clone(),
        cfg.link.timing(),
    );
    log::info!("link: robot {robot}, key {}", key_path.display());
    let dash = start_dashboard(
        args.dashboard.as_deref(),
        &cfg,
        navcam::dashboard::DashboardMode::Agent,
    )?;
    announce_dashboard(dash.as_ref());
    let outcome = drive(
        &cfg,
        opened,
        link,
        clock,
        Models::Required,
        args.max_frames,
        args.report
            .as_ref()
            .map(|d| (d.clone(), "navcam run".to_string())),
        &mut |_| {},
        dash.as_ref(),
    )?;
    println!("{}", outcome.json);
    Ok(ExitCode::SUCCESS)
}

/// What [`drive`] returns.
pub struct Outcome {
    pub json: serde_json::Value,
    pub report: Option<PathBuf>,
}

/// Builds the agent for `opened` and runs it on `link` until the source ends, `max_frames`
/// frames were processed, or a signal arrives. `observe` sees every frame; with a
/// `dashboard`, every frame is published to it and its Stop/Resume reach the agent.
#[allow(clippy::too_many_arguments)]
pub fn drive<L: CommandLink>(
    cfg: &Config,
    opened: Opened,
    link: L,
    clock: Arc<dyn Clock>,
    models: Models,
    max_frames: Option<u64>,
    report: Option<(PathBuf, String)>,
    observe: &mut dyn FnMut(&FrameEvent<'_>),
    dashboard: Option<&navcam::dashboard::Dashboard>,
) -> anyhow::Result<Outcome> {
    let mut publisher = dashboard.map(|d| d.publisher());
    let operator = dashboard.map(|d| d.control());
    let Opened {
        mut feed,
        rig: src_rig,
        needs_rectification,
    } = opened;
    let size = (src_rig.width as usize, src_rig.height as usize);
    let (rectifier, rig) = if needs_rectification {
        match calibrated_rig(cfg, size)? {
            Some((r, rig)) => (Some(r), rig),
            None => {
                log::warn!(
                    "no [agent] calibration: treating the camera frames as rectified (depth \
                     will be poor on an unaligned pair; see deploy/calibrate)"
                );
                (None, src_rig)
            }
        }
    } else {
        (None, src_rig)
    };
    let (perceiver, decider) = build(cfg, &rig, rectifier, models)?;
    log::info!(
        "perception: {}x{}, mask from {:?}, classifier {}, stereo {} with {} disparities",
        rig.width,
        rig.height,
        perceiver.mask_source(),
        if perceiver.has_classifier() {
            cfg.models.classifier.display().to_string()
        } else {
            "none (stereo decides alone)".into()
        },
        cfg.stereo.method,
        cfg.stereo.max_disp
    );
    let mut agent = Agent::new(perceiver, decider, link, clock, cfg.agent.settings());
    let mut rep = match &report {
        Some((dir, _)) => Some(
            Report::create(dir, rig.width as usize, rig.height as usize)
                .with_context(|| format!("creating the report in {}", dir.display()))?,
        ),
        None => None,
    };
    let quit = super::signals::install();
    let mut report_error = None;
    let mut frames = 0u64;
    // `run` polls this each loop: set by a signal (through `control`) or after `max_frames`.
    let local_quit = std::sync::atomic::AtomicBool::new(false);
    let summary = {
        let mut obs = |ev: &FrameEvent<'_>| {
            frames += 1;
            observe(ev);
            if let Some(p) = publisher.as_mut() {
                p.frame(ev);
            }
            if let Some(r) = rep.as_mut() {
                if let Err(e) = r.add(ev) {
                    if report_error.is_none() {
                        log::warn!("{e}; the report stops here");
                        report_error = Some(e.to_string());
                    }
                }
            }
            if max_frames.is_some_and(|m| frames >= m) {
                local_quit.store(true, std::sync::atomic::Ordering::Relaxed);
            }
        };
        let mut control = || {
            if quit.load(std::sync::atomic::Ordering::Relaxed) {
                local_quit.store(true, std::sync::atomic::Ordering::Relaxed);
            }
            operator.as_ref().and_then(|c| c.take())
        };
        run(
            &mut agent,
            feed.as_mut(),
            &local_quit,
            &mut obs,
            &mut control,
        )
    };
    if let Some(e) = report_error {
        bail!("writing the report failed: {e}");
    }
    let mut notes = Vec::new();
    if !agent.perceiver().has_classifier() {
        notes.push("no classifier model: stereo decided alone".to_string());
    }
    let page = match (&rep, &report) {
        (Some(r), Some((_, title))) => Some(r.finish(title, &summary, &notes)?),
        _ => None,
    };
    let s = summary.stats;
    let json = json!({
        "frames": s.frames,
        "dropped": s.dropped,
        "decisions_move": s.decisions_move,
        "decisions_stop": s.decisions_stop,
        "moves_sent": s.moves_sent,
        "stops_sent": s.stops_sent,
        "moves_done": s.moves_done,
        "moves_failed": s.moves_failed,
        "refused": s.refused,
        "no_acks": s.no_acks,
        "faults": s.faults,
        "source_errors": s.source_errors,
        "retransmissions": summary.link.retransmissions,
        // Moves replaced by a Stop before their Ack (an obstacle, the operator, the exit).
        "moves_abandoned": summary.link.abandoned,
        "elapsed_s": summary.elapsed.as_secs_f64(),
        "report": page.as_ref().map(|p| p.display().to_string()),
    });
    Ok(Outcome { json, report: page })
}
