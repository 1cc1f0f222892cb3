//! `navcam doctor`: checks the cameras, the model files, the robot link and the GPIO pins,
//! printing one `OK`, `FAIL` or `SKIP` line per check (see `navcam::doctor`). Exit status 1
//! when any check fails.

use anyhow::Context;
use navcam::config::Config;
use navcam::doctor::{self, Verdict};
use navcam::wire::{Key, LinkKeys};
use std::net::ToSocketAddrs;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

/// Check cameras, models, robot link and GPIO; one OK/FAIL line each.
#[derive(clap::Args)]
pub struct Args {
    /// Configuration file (defaults: `navcam config --print-defaults`).
    #[arg(long, value_name = "FILE")]
    config: Option<PathBuf>,
    /// The robot's address (HOST:PORT) for the link check; without it the check is skipped.
    #[arg(long, value_name = "ADDR", requires = "key")]
    to: Option<String>,
    /// The link key file.
    #[arg(long, value_name = "FILE")]
    key: Option<PathBuf>,
    /// How long to measure the camera stream, in seconds.
    #[arg(long, default_value_t = 2.0, value_name = "SECS")]
    seconds: f64,
}

pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    let mut checks = Vec::new();
    let cfg = match &args.config {
        Some(p) => match Config::load(p) {
            Ok(c) => {
                checks.push(doctor::Check::ok("config", p.display().to_string()));
                c
            }
            Err(e) => {
                println!("{}", doctor::Check::fail("config", e.to_string()));
                return Ok(ExitCode::FAILURE);
            }
        },
        None => {
            checks.push(doctor::Check::ok("config", "built-in defaults"));
            Config::default()
        }
    };
    let print = |c: &doctor::Check| println!("{c}");
    checks.iter().for_each(print);
    let mut all = checks;
    let measure = Duration::try_from_secs_f64(args.seconds.clamp(0.1, 60.0))
        .unwrap_or(Duration::from_secs(2));
    for c in doctor::check_cameras(&cfg, measure) {
        print(&c);
        all.push(c);
    }
    for c in doctor::check_models(&cfg) {
        print(&c);
        all.push(c);
    }
    let link = match (&args.to, &args.key) {
        (Some(to), Some(key)) => {
            let key = Key::load(key)?;
            let addr = to
                .to_socket_addrs()
                .with_context(|| format!("resolving --to {to}"))?
                .next()
                .with_context(|| format!("--to {to} resolves to no address"))?;
            doctor::check_link(addr, &LinkKeys::new(&key), 5, Duration::from_millis(300))
        }
        _ => doctor::Check::skip("robot link", "no --to/--key given"),
    };
    print(&link);
    all.push(link);
    for c in doctor::check_gpio(&cfg) {
        print(&c);
        all.push(c);
    }
    let failed = all.iter().filter(|c| c.verdict == Verdict::Fail).count();
    println!(
        "{} checks: {} OK, {failed} FAIL, {} SKIP",
        all.len(),
        all.iter().filter(|c| c.verdict == Verdict::Ok).count(),
        all.iter().filter(|c| c.verdict == Verdict::Skip).count()
    );
    Ok(if failed > 0 {
        ExitCode::FAILURE
    } else {
        ExitCode::SUCCESS
    })
}
