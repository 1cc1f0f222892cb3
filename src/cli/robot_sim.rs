//! `navcam robot-sim`: a simulated Pepper on a UDP port. It runs the robot side of the link
//! (`navcam::link::RobotLink`, the same state machine the bridge mirrors) with a timer as the
//! motor, optional fault injection in both directions, and writes one JSON line per event to
//! standard output.

use anyhow::{Context, bail};
use navcam::clock::MonotonicClock;
use navcam::link::state::{initial_floor, load_floor, store_floor};
use navcam::link::{
    FaultConfig, FaultInjector, RobotConfig, RobotEvent, RobotLink, SimMotor, UdpTransport,
    fresh_session_id, serve, wallclock_seq_base,
};
use navcam::wire::{Key, LinkKeys};
use std::io::Write;
use std::ops::ControlFlow;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

/// Run a simulated Pepper that executes authenticated commands.
#[derive(clap::Args)]
pub struct Args {
    /// Address to listen on (HOST:PORT; port 0 picks a free one, shown in the first line).
    #[arg(long, value_name = "ADDR")]
    listen: String,
    /// The link key file (from `navcam keygen`).
    #[arg(long, value_name = "FILE")]
    key: PathBuf,
    /// Probability of losing a datagram (each direction).
    #[arg(long, default_value_t = 0.0, value_name = "P")]
    drop: f64,
    /// Probability of delivering a datagram twice (each direction).
    #[arg(long, default_value_t = 0.0, value_name = "P")]
    dup: f64,
    /// Probability of holding a datagram back 5-40 ms so later ones overtake it.
    #[arg(long, default_value_t = 0.0, value_name = "P")]
    reorder: f64,
    /// Delay added to every datagram (each direction), in milliseconds.
    #[arg(long, default_value_t = 0, value_name = "D")]
    delay_ms: u64,
    /// Stop a move when its agent has been silent this long, in milliseconds.
    #[arg(long, default_value_t = 500, value_name = "N")]
    watchdog_ms: u64,
    /// Seed for the fault injector (random if not given; printed in the first line).
    #[arg(long, value_name = "S")]
    seed: Option<u64>,
    /// Run moves this many times faster than Pepper would (tests use 10-50).
    #[arg(long, default_value_t = 1.0)]
    speed_factor: f64,
    /// Agent sessions remembered at once.
    #[arg(long, default_value_t = RobotConfig::default().max_sessions)]
    sessions: usize,
    /// Persist the replay floor here so that a restart does not reopen old sessions.
    #[arg(long, value_name = "FILE")]
    state: Option<PathBuf>,
    /// Without --state, refuse sessions whose numbers are older than this robot's start minus
    /// this skew, in milliseconds.
    #[arg(long, default_value_t = 5000)]
    clock_skew_ms: u64,
    /// Do not derive a replay floor from the wall clock (only from --state).
    #[arg(long)]
    no_clock_floor: bool,
}

fn check_p(name: &str, p: f64) -> anyhow::Result<f64> {
    if !(0.0..=1.0).contains(&p) {
        bail!("--{name} must be a probability in 0..=1, got {p}");
    }
    Ok(p)
}

pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    let faults = FaultConfig {
        drop: check_p("drop", args.drop)?,
        dup: check_p("dup", args.dup)?,
        reorder: check_p("reorder", args.reorder)?,
        delay: Duration::from_millis(args.delay_ms),
        ..FaultConfig::default()
    };
    if !(args.speed_factor.is_finite() && args.speed_factor > 0.0) {
        bail!("--speed-factor must be positive, got {}", args.speed_factor);
    }
    if args.watchdog_ms == 0 {
        bail!("--watchdog-ms must be positive");
    }
    let key = Key::load(&args.key)?;
    let persisted = match &args.state {
        Some(p) => load_floor(p)?,
        None => None,
    };
    let clock_floor = (!args.no_clock_floor && args.state.is_none())
        .then(|| wallclock_seq_base().saturating_sub(args.clock_skew_ms * 1000));
    let floor = initial_floor(persisted, clock_floor);

    let socket =
        UdpTransport::bind(&args.listen).with_context(|| format!("binding {}", args.listen))?;
    let addr = socket.local_addr()?;
    let clock = MonotonicClock::new();
    let seed = args.seed.unwrap_or_else(rand::random);
    let mut transport = FaultInjector::new(socket, clock.clone(), seed, faults, faults, addr);
    let config = RobotConfig {
        watchdog: Duration::from_millis(args.watchdog_ms),
        max_sessions: args.sessions.max(1),
    };
    let mut link = RobotLink::new(
        LinkKeys::new(&key),
        config,
        SimMotor::new(args.speed_factor),
        fresh_session_id(),
        wallclock_seq_base(),
        floor,
    );

    let mut out = std::io::stdout().lock();
    let hello = serde_json::json!({
        "kind": "listening", "t_ms": 0.0, "addr": addr.to_string(), "seed": seed,
        "floor": floor, "watchdog_ms": args.watchdog_ms, "speed_factor": args.speed_factor,
        "drop": faults.drop, "dup": faults.dup, "reorder": faults.reorder,
        "delay_ms": args.delay_ms,
    });
    writeln!(out, "{hello}")?;
    out.flush()?;

    let mut stored = floor;
    let mut state_error = None;
    serve(&mut link, &mut transport, &clock, |link, now, event| {
        let mut line = event.to_json();
        line["t_ms"] = ((now as f64) / 1e3).into();
        if let RobotEvent::Executed { cmd, .. } = event {
            // How long this simulation takes for the move (Pepper's time / speed factor).
            line["sim_duration_ms"] = (link.motor().duration_us(*cmd) as f64 / 1e3).into();
        }
        if writeln!(out, "{line}").and_then(|_| out.flush()).is_err() {
            // Nobody reads our log any more.
            return ControlFlow::Break(());
        }
        let is_command = matches!(
            event,
            RobotEvent::Executed { .. } | RobotEvent::Stopped { .. } | RobotEvent::Refused { .. }
        );
        if let Some(path) = &args.state
            && is_command
            && link.high_water() > stored
        {
            if let Err(e) = store_floor(path, link.high_water()) {
                state_error = Some(e);
                return ControlFlow::Break(());
            }
            stored = link.high_water();
        }
        ControlFlow::Continue(())
    })
    .context("robot-sim socket")?;
    if let Some(e) = state_error {
        return Err(e.into());
    }
    Ok(ExitCode::SUCCESS)
}
