//! `navcam bench [--session DIR] [--frames N] [--threads T]`: the agent's per-frame path on
//! decoded recorded pairs (decoding happens before the clock starts): rectify -> stereo ->
//! segment -> classify -> decide -> encode and send the command datagram (UDP to a local
//! sink). Prints per-stage median and p99, end-to-end frames per second, allocations per
//! frame (all, and outside the networks), peak memory, and ends with one JSON line
//! (`e2e_median_ms`, `e2e_p99_ms`, `fps`, `allocs_per_frame`, `allocs_per_frame_outside_tract`,
//! `peak_rss_mb`, `<stage>_median_ms`).

use super::demo::quantiles;
use anyhow::{Context, bail};
use navcam::agent::build::{Models, build};
use navcam::agent::policy::decision_move;
use navcam::alloc_count::{allocations, installed, peak_rss_mib};
use navcam::clock::ManualClock;
use navcam::config::Config;
use navcam::decide::Action;
use navcam::session::{Pace, ReplaySource};
use navcam::source::{FrameSource, StereoFrame};
use navcam::wire::{Body, Key, LinkKeys, MAX_DATAGRAM, Repr};
use serde_json::json;
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;
use std::time::{Duration, Instant};

/// Measure the agent's per-frame latency, allocations and memory.
#[derive(clap::Args)]
pub struct Args {
    /// Recorded session whose pairs are fed (decoded once, before timing).
    #[arg(long, default_value = super::demo::DEMO_SESSION)]
    session: PathBuf,
    /// Timed frames (the session's pairs are cycled).
    #[arg(long, default_value_t = 200)]
    frames: usize,
    /// Untimed frames first (tract and the caches warm up).
    #[arg(long, default_value_t = 10)]
    warmup: usize,
    /// Stereo matcher threads (the latency target is single-threaded: 1).
    #[arg(long, default_value_t = 1)]
    threads: usize,
    /// Configuration (models, stereo, decide).
    #[arg(long)]
    config: Option<PathBuf>,
}

pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    let mut cfg = match &args.config {
        Some(p) => Config::load(p)?,
        None => Config::default(),
    };
    if args.frames == 0 {
        bail!("--frames must be at least 1");
    }
    cfg.stereo.threads = args.threads;
    cfg.stereo
        .validate()
        .map_err(|e| anyhow::anyhow!("--threads: {e}"))?;
    let session = super::demo::resolve(&args.session);
    cfg.models.classifier = super::demo::resolve(&cfg.models.classifier);
    cfg.models.segmenter = super::demo::resolve(&cfg.models.segmenter);
    let clock = Arc::new(ManualClock::new());
    let mut src = ReplaySource::open(&session, Pace::Fast, clock.clone())
        .with_context(|| format!("opening {}", session.display()))?;
    let rig = src.rig().clone();
    let mut pairs = Vec::new();
    loop {
        let mut f = StereoFrame::with_size(rig.width as usize, rig.height as usize);
        match src.next_into(&mut f) {
            Ok(true) => pairs.push(f),
            Ok(false) => break,
            Err(e) => log::warn!("{}: skipping a pair: {e}", session.display()),
        }
    }
    if pairs.is_empty() {
        bail!("{}: no readable pairs", session.display());
    }
    let (mut perceiver, mut decider) = build(&cfg, &rig, None, Models::IfPresent)?;
    // The command goes out as a real datagram to a local socket nobody answers.
    let sink = std::net::UdpSocket::bind("127.0.0.1:0")?;
    let sock = std::net::UdpSocket::bind("127.0.0.1:0")?;
    let to = sink.local_addr()?;
    let key = Key::generate().map_err(|e| anyhow::anyhow!("{e}"))?;
    let keys = LinkKeys::new(&key);
    let mut buf = [0u8; MAX_DATAGRAM];
    let n = args.warmup + args.frames;
    let mut st: [Vec<f64>; 6] = Default::default();
    let mut allocs_total = 0u64;
    let mut allocs_models = 0u64;
    let mut moves = 0u64;
    let t_all = Instant::now();
    let mut timed_wall = Duration::ZERO;
    for k in 0..n {
        let f = &pairs[k % pairs.len()];
        let a0 = allocations();
        let t0 = Instant::now();
        let p = perceiver
            .perceive(f)
            .with_context(|| format!("frame {}", f.seq))?;
        let t1 = Instant::now();
        let d = decider.decide(&p);
        let body = match d.action {
            Action::Move(_)
            | Action::Stop {
                then_turn_deg: Some(_),
            } => {
                moves += 1;
                Body::Move(decision_move(&d))
            }
            Action::Stop {
                then_turn_deg: None,
            } => Body::Stop,
        };
        let len = Repr::new(1, k as u64 + 1, body)
            .encode(&keys, &mut buf)
            .map_err(|e| anyhow::anyhow!("{e}"))?;
        let _ = sock.send_to(&buf[..len], to);
        let t2 = Instant::now();
        let a1 = allocations();
        clock.advance(Duration::from_millis(33));
        if k < args.warmup {
            continue;
        }
        timed_wall += t2 - t0;
        allocs_total += a1 - a0;
        let tm = perceiver.timings();
        allocs_models += tm.model_allocs;
        let ms = |d: Duration| d.as_secs_f64() * 1e3;
        for (v, x) in st.iter_mut().zip([
            ms(tm.rectify),
            ms(tm.stereo),
            ms(tm.segment),
            ms(tm.classify),
            ms(t2 - t1),
            ms(t2 - t0),
        ]) {
            v.push(x);
        }
    }
    let frames = args.frames as f64;
    let names = [
        "rectify",
        "stereo",
        "segment",
        "classify",
        "decide_send",
        "e2e",
    ];
    println!(
        "navcam bench: {} timed frames ({} warm-up) of {} pairs from {}, {}x{}, stereo {} with {} \
         disparities at 1/{} size on {} thread(s), classifier {}, segmenter {}",
        args.frames,
        args.warmup,
        pairs.len(),
        session.display(),
        rig.width,
        rig.height,
        cfg.stereo.method,
        cfg.stereo.max_disp,
        cfg.stereo.scale,
        args.threads,
        if perceiver.has_classifier() {
            "yes"
        } else {
            "none"
        },
        if perceiver.has_segmenter() {
            "yes"
        } else {
            "none"
        },
    );
    println!("stage          median ms    p99 ms");
    let mut out = json!({});
    for (name, v) in names.iter().zip(st.iter_mut()) {
        let (m, p) = quantiles(v);
        println!("{name:<13} {m:>10.3} {p:>9.3}");
        out[format!("{name}_median_ms")] = json!(m);
        out[format!("{name}_p99_ms")] = json!(p);
    }
    let (e2e_m, e2e_p) = quantiles(&mut st[5]);
    let fps = frames / timed_wall.as_secs_f64().max(1e-9);
    let per = allocs_total as f64 / frames;
    let per_outside = (allocs_total - allocs_models.min(allocs_total)) as f64 / frames;
    let rss = peak_rss_mib();
    println!(
        "end to end: median {e2e_m:.3} ms, p99 {e2e_p:.3} ms, {fps:.1} frames/s; allocations per \
         frame {per:.2} ({per_outside:.2} outside tract){}; peak RSS {}; {} of {} decisions moved; \
         wall {:.1} s",
        if installed() {
            ""
        } else {
            " [counting allocator not installed]"
        },
        rss.map_or("unknown".into(), |r| format!("{r:.1} MiB")),
        moves,
        n,
        t_all.elapsed().as_secs_f64()
    );
    out["e2e_median_ms"] = json!(e2e_m);
    out["e2e_p99_ms"] = json!(e2e_p);
    out["fps"] = json!(fps);
    out["allocs_per_frame"] = json!(per);
    out["allocs_per_frame_outside_tract"] = json!(per_outside);
    out["peak_rss_mb"] = json!(rss);
    out["frames"] = json!(args.frames);
    out["threads"] = json!(args.threads);
    out["stereo_scale"] = json!(cfg.stereo.scale);
    out["classifier"] = json!(perceiver.has_classifier());
    out["segmenter"] = json!(perceiver.has_segmenter());
    out["arch"] = json!(std::env::consts::ARCH);
    println!("{out}");
    Ok(ExitCode::SUCCESS)
}
