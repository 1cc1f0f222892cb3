//! `navcam demo [--session DIR] [--out DIR] [--mode step|continuous]`: the README's main
//! command. The whole agent on a bundled recorded walk (`data/demo-walk`, simulated with
//! ground truth), commanding an in-process simulated Pepper over the real authenticated UDP
//! link on loopback. Prints each decision with its reason and the stage timings, then the
//! per-stage medians, and writes a report (`OUT/index.html`, one picture per frame: left image
//! with the floor mask and heading, disparity in JET, decision and reason).

use super::run::drive;
use anyhow::{Context, bail};
use navcam::agent::build::Models;
use navcam::agent::report::action_text;
use navcam::agent::robot::{InProcessRobot, RobotAction};
use navcam::agent::run::{FrameEvent, Mode};
use navcam::agent::sources::{SourceSpec, open};
use navcam::clock::{Clock, MonotonicClock};
use navcam::config::Config;
use navcam::link::{AgentLink, Command, UdpTransport};
use navcam::wire::LinkKeys;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::Arc;
use std::time::Duration;

/// The bundled walk, relative to the repository.
pub const DEMO_SESSION: &str = "data/demo-walk";

/// Run the whole agent on a bundled recording with a simulated robot, and write a report.
#[derive(clap::Args)]
pub struct Args {
    /// The recorded session to replay.
    #[arg(long, default_value = DEMO_SESSION)]
    session: PathBuf,
    /// Where the report goes.
    #[arg(long, default_value = "navcam-demo")]
    out: PathBuf,
    /// Configuration (defaults otherwise; see `navcam config --print-defaults`).
    #[arg(long)]
    config: Option<PathBuf>,
    /// step (the thesis: move, wait for the Ack, look again) or continuous.
    #[arg(long)]
    mode: Option<Mode>,
    /// The simulated robot moves this many times faster than Pepper.
    #[arg(long, default_value_t = 20.0)]
    speed: f64,
    /// Stop after this many frames.
    #[arg(long)]
    max_frames: Option<u64>,
    /// Print only the summary, not every decision.
    #[arg(long, short)]
    quiet: bool,
    /// Serve the web dashboard on ADDR:PORT while the demo runs (Stop/Resume need
    /// `[dashboard] token` in the config).
    #[arg(long, value_name = "ADDR:PORT")]
    dashboard: Option<String>,
}

/// `p` if it exists, else the same path inside the source tree navcam was built from (so
/// `cargo run -- demo` works from any directory).
pub fn resolve(p: &Path) -> PathBuf {
    if p.exists() || p.is_absolute() {
        return p.to_path_buf();
    }
    let in_tree = Path::new(env!("CARGO_MANIFEST_DIR")).join(p);
    if in_tree.exists() {
        in_tree
    } else {
        p.to_path_buf()
    }
}

/// Median and 99th percentile of `v` (sorted in place); zeros when empty.
pub fn quantiles(v: &mut [f64]) -> (f64, f64) {
    if v.is_empty() {
        return (0.0, 0.0);
    }
    v.sort_by(f64::total_cmp);
    let q = |f: f64| v[((v.len() - 1) as f64 * f).round() as usize];
    (q(0.5), q(0.99))
}

pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    let mut cfg = match &args.config {
        Some(p) => Config::load(p)?,
        None => Config::default(),
    };
    if let Some(m) = args.mode {
        cfg.agent.mode = m;
    }
    // The bundled walk was recorded one pair per move (1.3 s apart): at its own pace that gap
    // is not a lost camera.
    cfg.agent.frame_timeout_ms = cfg.agent.frame_timeout_ms.max(3000);
    cfg.models.classifier = resolve(&cfg.models.classifier);
    cfg.models.segmenter = resolve(&cfg.models.segmenter);
    let session = resolve(&args.session);
    if !session.join("frames.jsonl").exists() {
        bail!(
            "{}: no recorded session here (frames.jsonl missing); pass --session DIR",
            session.display()
        );
    }
    if !(args.speed > 0.0 && args.speed <= 1000.0) {
        bail!("--speed {} is not in (0, 1000]", args.speed);
    }
    let robot = Arc::new(
        InProcessRobot::start(args.speed, Duration::from_millis(500))
            .context("starting the simulated robot")?,
    );
    let dash = super::run::start_dashboard(
        args.dashboard.as_deref(),
        &cfg,
        navcam::dashboard::DashboardMode::Agent,
    )?;
    if let Some(d) = &dash {
        // What the simulated Pepper itself executed, beside the agent's counters.
        let r = robot.clone();
        d.set_extra_status(Box::new(move || {
            let a = r.actions();
            let stops = a
                .iter()
                .filter(|x| {
                    matches!(
                        x,
                        RobotAction::Stopped {
                            watchdog: false,
                            ..
                        }
                    )
                })
                .count();
            let moves = a
                .iter()
                .filter(|x| matches!(x, RobotAction::Moved { .. }))
                .count();
            let last = a.last().map(|x| match x {
                RobotAction::Moved { cmd, .. } => {
                    format!("moved {:+} deg {} mm", cmd.turn_deg, cmd.forward_mm)
                }
                RobotAction::Stopped { watchdog: true, .. } => "stopped (watchdog)".into(),
                RobotAction::Stopped { .. } => "stopped".into(),
            });
            serde_json::json!({ "sim_robot": { "moves": moves, "stops": stops, "last": last } })
        }));
    }
    super::run::announce_dashboard(dash.as_ref());
    let clock: Arc<dyn Clock> = Arc::new(MonotonicClock::new());
    // Step mode replays one pair per move as fast as the moves allow; continuous mode plays
    // the recording at its own pace.
    let fast = cfg.agent.mode == Mode::Step;
    let opened = open(
        &SourceSpec::Replay {
            dir: session.clone(),
        },
        &cfg,
        clock.clone(),
        fast,
        cfg.agent.mode == Mode::Continuous,
    )
    .context("opening the demo session")?;
    let transport = UdpTransport::bind("127.0.0.1:0").context("binding a loopback port")?;
    let link = AgentLink::new(
        transport,
        robot.addr(),
        LinkKeys::new(robot.key()),
        clock.clone(),
        cfg.link.timing(),
    );
    eprintln!(
        "navcam demo: {} -> simulated Pepper on {} ({}x speed), {} mode",
        session.display(),
        robot.addr(),
        args.speed,
        match cfg.agent.mode {
            Mode::Step => "step",
            Mode::Continuous => "continuous",
        }
    );
    let mut t: [Vec<f64>; 5] = Default::default();
    let quiet = args.quiet;
    let mut observe = |ev: &FrameEvent<'_>| {
        let ms = |d: Duration| d.as_secs_f64() * 1e3;
        let tm = &ev.timings;
        for (v, x) in t.iter_mut().zip([
            ms(tm.rectify),
            ms(tm.stereo),
            ms(tm.segment),
            ms(tm.classify),
            ms(ev.e2e),
        ]) {
            v.push(x);
        }
        if !quiet {
            let sent = match ev.sent {
                Some(Command::Move(m)) => format!("sent Move {:+} {}", m.turn_deg, m.forward_mm),
                Some(Command::Stop) => "sent Stop".into(),
                None => "-".into(),
            };
            println!(
                "#{:<3} {:<24} {:<60} | stereo {:5.1} seg {:4.1} cls {:4.1} e2e {:5.1} ms | {}",
                ev.frame.seq,
                action_text(&ev.decision.action),
                ev.decision.reason.to_string(),
                ms(tm.stereo),
                ms(tm.segment),
                ms(tm.classify),
                ms(ev.e2e),
                sent
            );
        }
    };
    let outcome = drive(
        &cfg,
        opened,
        link,
        clock,
        Models::IfPresent,
        args.max_frames,
        Some((
            args.out.clone(),
            format!("navcam demo: {}", session.display()),
        )),
        &mut observe,
        dash.as_ref(),
    )?;
    let operator = dash.as_ref().map(|d| d.operator_requests());
    drop(dash);
    let names = ["rectify", "stereo", "segment", "classify", "end to end"];
    println!("stage         median ms   p99 ms");
    for (n, v) in names.iter().zip(t.iter_mut()) {
        let (m, p) = quantiles(v);
        println!("{n:<12} {m:>10.2} {p:>8.2}");
    }
    let actions = robot.actions();
    let moved = actions
        .iter()
        .filter(|a| matches!(a, RobotAction::Moved { .. }))
        .count();
    let stopped = actions
        .iter()
        .filter(|a| {
            matches!(
                a,
                RobotAction::Stopped {
                    watchdog: false,
                    ..
                }
            )
        })
        .count();
    let mut json = outcome.json;
    json["robot_moves"] = moved.into();
    json["robot_stops"] = stopped.into();
    if let Some((stops, resumes)) = operator {
        json["operator_stops"] = stops.into();
        json["operator_resumes"] = resumes.into();
    }
    if let Some(p) = &outcome.report {
        eprintln!("navcam demo: report written to {}", p.display());
    }
    println!("{json}");
    Ok(ExitCode::SUCCESS)
}
