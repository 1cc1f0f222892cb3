//! `navcam send`: sends one command to the robot (or `robot-sim`) over the authenticated link,
//! retransmitting until it is acknowledged, and prints one JSON line: `outcome` (done,
//! refused, failed, no_ack), `reason`, `retries`, `rtt_ms`, `session`, `seq`, `heartbeats`,
//! `busy_refusals`. Each process is a new agent session. A move refused as busy (another
//! agent's move is running) is sent again as a new command for up to `--busy-wait-s`. Exit
//! status: 0 done, 2 refused, 3 failed, 4 no_ack, 1 other errors.

use anyhow::{Context, bail};
use navcam::clock::MonotonicClock;
use navcam::link::{AgentConfig, AgentLink, Command, SendOutcome, UdpTransport};
use navcam::nav::MoveCmd;
use navcam::wire::{Key, LinkKeys, RefuseReason};
use std::net::{SocketAddr, ToSocketAddrs};
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::{Duration, Instant};

/// Send one command (turn, forward, move or stop) and wait for its acknowledgement.
#[derive(clap::Args)]
pub struct Args {
    /// The robot's address (HOST:PORT).
    #[arg(long, value_name = "ADDR")]
    to: String,
    /// The link key file (from `navcam keygen`).
    #[arg(long, value_name = "FILE")]
    key: PathBuf,
    /// Retransmissions before giving up with "no_ack".
    #[arg(long, default_value_t = AgentConfig::default().retries)]
    retries: u32,
    /// First retransmission timeout in milliseconds (grows 1.5x per retry).
    #[arg(long, default_value_t = 50)]
    rto_ms: u64,
    /// Largest retransmission timeout in milliseconds.
    #[arg(long, default_value_t = 400)]
    rto_max_ms: u64,
    /// Heartbeat period during a move in milliseconds (at most 200).
    #[arg(long, default_value_t = 50)]
    heartbeat_ms: u64,
    /// When the robot refuses a move as busy (another agent's move is running), send it again
    /// as a new command for up to this many seconds; 0 reports "refused" at once.
    #[arg(long, default_value_t = 30.0, value_name = "SECS")]
    busy_wait_s: f64,
    #[command(subcommand)]
    what: What,
}

#[derive(clap::Subcommand)]
enum What {
    /// Turn in place by DEG degrees (-30..30 in steps of 10; positive = left).
    Turn {
        #[arg(allow_negative_numbers = true)]
        deg: i32,
    },
    /// Walk MM millimetres straight ahead (0..=1000).
    Forward { mm: u32 },
    /// Turn by DEG, then walk MM.
    Move {
        #[arg(allow_negative_numbers = true)]
        deg: i32,
        mm: u32,
    },
    /// Stop now.
    Stop,
}

pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    let cmd = match args.what {
        What::Turn { deg } => Command::Move(MoveCmd::new(deg, 0).map_err(anyhow::Error::msg)?),
        What::Forward { mm } => Command::Move(MoveCmd::new(0, mm).map_err(anyhow::Error::msg)?),
        What::Move { deg, mm } => Command::Move(MoveCmd::new(deg, mm).map_err(anyhow::Error::msg)?),
        What::Stop => Command::Stop,
    };
    if args.heartbeat_ms == 0 || args.heartbeat_ms > 200 {
        bail!(
            "--heartbeat-ms must be 1..=200 (at least 5 Hz), got {}",
            args.heartbeat_ms
        );
    }
    let key = Key::load(&args.key)?;
    let robot: SocketAddr = args
        .to
        .to_socket_addrs()
        .with_context(|| format!("resolving --to {}", args.to))?
        .next()
        .with_context(|| format!("--to {} resolves to no address", args.to))?;
    let bind: SocketAddr = if robot.is_ipv6() {
        "[::]:0".parse()?
    } else {
        "0.0.0.0:0".parse()?
    };
    let transport = UdpTransport::bind(bind).with_context(|| format!("binding {bind}"))?;
    let config = AgentConfig {
        retries: args.retries,
        rto_initial: Duration::from_millis(args.rto_ms.max(1)),
        rto_max: Duration::from_millis(args.rto_max_ms.max(args.rto_ms.max(1))),
        heartbeat_interval: Duration::from_millis(args.heartbeat_ms),
        ..AgentConfig::default()
    };
    let mut link = AgentLink::new(
        transport,
        robot,
        LinkKeys::new(&key),
        MonotonicClock::new(),
        config,
    );
    let started = Instant::now();
    let busy_wait =
        Duration::try_from_secs_f64(args.busy_wait_s.max(0.0)).unwrap_or(Duration::ZERO);
    let mut busy_refusals = 0u32;
    let report = loop {
        let report = link
            .send_and_wait(cmd)
            .with_context(|| format!("sending to {robot}"))?;
        // A busy refusal ran nothing, so a new command (new seq) cannot run twice.
        if report.outcome == SendOutcome::Refused(RefuseReason::Busy)
            && started.elapsed() < busy_wait
        {
            busy_refusals += 1;
            std::thread::sleep(Duration::from_millis(20 + rand::random::<u64>() % 60));
            continue;
        }
        break report;
    };
    let mut line = report.to_json();
    line["busy_refusals"] = busy_refusals.into();
    println!("{line}");
    Ok(ExitCode::from(match report.outcome {
        SendOutcome::Done => 0,
        SendOutcome::Refused(_) => 2,
        SendOutcome::Failed(_) => 3,
        SendOutcome::NoAck => 4,
    }))
}
