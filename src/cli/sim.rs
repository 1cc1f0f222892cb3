//! `navcam sim`: the simulator's commands: `dataset` (labelled pairs with ground truth),
//! `session` (a walk in the session format), `drive` (closed-loop runs of a policy) and
//! `bench` (rendering speed).

use anyhow::{Context, bail};
use navcam::clock::{ManualClock, MonotonicClock};
use navcam::rig::Rig;
use navcam::session::{SessionMeta, SessionWriter, SourceKind, TruthData};
use navcam::sim::dataset::{self, DatasetConfig};
use navcam::sim::drive::{
    self, DEFAULT_STEP_M, DriveConfig, DriveStats, OraclePolicy, Policy, RandomPolicy,
};
use navcam::sim::source::{SimSource, SimSourceConfig, WalkMode};
use navcam::sim::{Appearance, GroundTruth, Renderer, World, WorldConfig, mix_seed};
use navcam::source::{FrameSource, StereoFrame};
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;

#[derive(clap::Args)]
pub struct Args {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(clap::Subcommand)]
enum Cmd {
    /// Write a labelled dataset: DIR/{Left,Straight,Right,Blocked}/NNNN.{left,right,floor}.png,
    /// NNNN.disp.pfm and DIR/labels.jsonl.
    Dataset(DatasetArgs),
    /// Write a walk through one world in the session format (with ground truth).
    Session(SessionArgs),
    /// Drive a virtual Pepper with a policy in N worlds and report distance and collisions.
    Drive(DriveArgs),
    /// Measure the time to render one stereo pair with its ground truth.
    Bench(BenchArgs),
}

fn parse_size(s: &str) -> Result<(u32, u32), String> {
    let (w, h) = s
        .split_once(['x', 'X'])
        .ok_or_else(|| format!("size {s:?} is not WIDTHxHEIGHT"))?;
    let w: u32 = w.parse().map_err(|_| format!("bad width in {s:?}"))?;
    let h: u32 = h.parse().map_err(|_| format!("bad height in {s:?}"))?;
    if !(16..=4096).contains(&w) || !(16..=4096).contains(&h) {
        return Err(format!("size {w}x{h} out of range 16..4096"));
    }
    Ok((w, h))
}

fn rig_of(size: (u32, u32)) -> Rig {
    Rig::default().scaled_to(size.0, size.1)
}

#[derive(clap::Args)]
struct DatasetArgs {
    /// Output directory: class folders `Left/ Straight/ Right/ Blocked/` and `labels.jsonl`
    /// (class folders that already hold files are refused).
    #[arg(long)]
    out: PathBuf,
    /// Number of samples.
    #[arg(long)]
    n: u64,
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Equal counts per class (by rejection).
    #[arg(long)]
    balance: bool,
    /// Image size per eye.
    #[arg(long, default_value = "320x240", value_parser = parse_size)]
    size: (u32, u32),
    /// Samples drawn from each generated world.
    #[arg(long, default_value_t = 8)]
    per_world: u64,
    /// Render from another camera than the product's: `height=M,pitch=DEG,hfov=DEG`, any of
    /// the three (the labels are the robot's, so they do not change), for data such as another
    /// robot's; `navcam eval --camera` reads it back.
    #[arg(long, default_value = "height=0.95,pitch=25,hfov=61")]
    camera: navcam::rig::CameraSpec,
    /// Worker threads (default: the machine's cores, at most 4).
    #[arg(long)]
    threads: Option<usize>,
    /// No camera effects (noise, JPEG, exposure, misalignment): ideal images.
    #[arg(long)]
    clean: bool,
    /// Keep only samples whose label the camera can see: drop those where an obstacle wholly
    /// outside the view (low, in the blind zone under it, or beside it) decides the label.
    /// Every sample's labels.jsonl record says `in_view` either way.
    #[arg(long)]
    in_view_only: bool,
}

#[derive(clap::Args)]
struct SessionArgs {
    #[arg(long)]
    out: PathBuf,
    #[arg(long)]
    frames: u64,
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Which walk through the world of `--seed`: another start pose and other camera effects
    /// in the same world (0: the original walk).
    #[arg(long, default_value_t = 0)]
    walk: u64,
    #[arg(long, default_value = "320x240", value_parser = parse_size)]
    size: (u32, u32),
    /// Capture continuously at this rate while moving, instead of once per move.
    #[arg(long)]
    fps: Option<f64>,
    /// Step length of the walk, metres.
    #[arg(long, default_value_t = DEFAULT_STEP_M)]
    step: f64,
    /// JPEG quality of the stored images when camera effects are off.
    #[arg(long, default_value_t = 85)]
    quality: u8,
    /// No camera effects.
    #[arg(long)]
    clean: bool,
    /// Ground truth to store: `full` (disparity PFM, floor mask, free distances, pose),
    /// `masks` (all but the disparity, which is large), or `none`.
    #[arg(long, value_enum, default_value = "full")]
    truth: TruthKind,
}

#[derive(Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
enum TruthKind {
    Full,
    Masks,
    None,
}

#[derive(Clone, Copy, clap::ValueEnum)]
enum PolicyKind {
    /// Decides from the ground-truth free distances.
    Oracle,
    /// Random heading, fixed step.
    Random,
    /// The agent itself: stereo, floor mask, classifier and decide on the rendered pair.
    Agent,
}

#[derive(clap::Args)]
struct DriveArgs {
    #[arg(long, default_value_t = 5)]
    worlds: u64,
    #[arg(long, default_value_t = 0)]
    seed: u64,
    #[arg(long, value_enum, default_value = "oracle")]
    policy: PolicyKind,
    /// Moves per world.
    #[arg(long, default_value_t = 100)]
    moves: u64,
    /// Step length of the built-in policies, metres.
    #[arg(long, default_value_t = DEFAULT_STEP_M)]
    step: f64,
    #[arg(long, default_value = "320x240", value_parser = parse_size)]
    size: (u32, u32),
    /// Render ideal frames (no camera effects).
    #[arg(long)]
    clean: bool,
    /// Drive without Pepper's front range sensor: moves are acknowledged with no range
    /// reading, as from a bridge that has none (by default each acknowledgement carries what
    /// the front laser fan reads: `navcam::range`).
    #[arg(long)]
    no_front_range: bool,
    /// After each move, the chance (0..1) that a low box is put down 0.30-0.60 m ahead of the
    /// robot, under its cameras' view (something dropped or a pet lying down at its feet):
    /// only the front range sensor or a collision can find it. The summary counts them and
    /// the collisions with them.
    #[arg(long, default_value_t = 0.0)]
    intruders: f64,
    /// Only drive world number I of the run (the same world as in a full run).
    #[arg(long)]
    only: Option<u64>,
    /// `--policy agent`: the agent's configuration (models, stereo, decide).
    #[arg(long)]
    config: Option<std::path::PathBuf>,
    /// Drive with another camera than the product's: `height=M,pitch=DEG,hfov=DEG` (see `sim
    /// dataset --help`). The agent's stereo and geometry use that camera; its classifier reads
    /// the masks as they are.
    #[arg(long, default_value = "height=0.95,pitch=25,hfov=61")]
    camera: navcam::rig::CameraSpec,
}

#[derive(clap::Args)]
struct BenchArgs {
    #[arg(long, default_value_t = 40)]
    pairs: u64,
    #[arg(long, default_value_t = 0)]
    seed: u64,
    #[arg(long, default_value = "320x240", value_parser = parse_size)]
    size: (u32, u32),
}

pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    match args.cmd {
        Cmd::Dataset(a) => run_dataset(a),
        Cmd::Session(a) => run_session(a),
        Cmd::Drive(a) => run_drive(a),
        Cmd::Bench(a) => run_bench(a),
    }
}

fn run_dataset(a: DatasetArgs) -> anyhow::Result<ExitCode> {
    let mut cfg = DatasetConfig::new(a.n, a.seed);
    cfg.balance = a.balance;
    cfg.rig = a.camera.rig(320, 240).scaled_to(a.size.0, a.size.1);
    cfg.per_world = a.per_world;
    cfg.camera_effects = !a.clean;
    cfg.in_view_only = a.in_view_only;
    if let Some(t) = a.threads {
        cfg.threads = t.max(1);
    }
    let bar = indicatif::ProgressBar::new(a.n);
    bar.set_style(
        indicatif::ProgressStyle::with_template(
            "{bar:40} {pos}/{len} samples, {per_sec}, eta {eta}",
        )
        .expect("valid template"),
    );
    let t0 = std::time::Instant::now();
    let summary = dataset::generate_dataset(&a.out, &cfg, &|n| bar.set_position(n))
        .with_context(|| format!("writing dataset to {}", a.out.display()))?;
    bar.finish_and_clear();
    eprintln!(
        "wrote {} samples (Left {}, Straight {}, Right {}, Blocked {}) from {} candidates in {} worlds to {} in {:.1} s",
        summary.samples,
        summary.counts[0],
        summary.counts[1],
        summary.counts[2],
        summary.counts[3],
        summary.candidates,
        summary.worlds,
        a.out.display(),
        t0.elapsed().as_secs_f64()
    );
    Ok(ExitCode::SUCCESS)
}

fn run_session(a: SessionArgs) -> anyhow::Result<ExitCode> {
    if a.frames == 0 {
        bail!("--frames must be at least 1");
    }
    let mut cfg = SimSourceConfig::new(a.seed);
    cfg.rig = rig_of(a.size);
    cfg.mode = match a.fps {
        Some(fps) => WalkMode::Continuous { fps },
        None => WalkMode::PerMove,
    };
    cfg.step_m = a.step;
    cfg.camera_effects = !a.clean;
    cfg.max_frames = Some(a.frames);
    cfg.walk = a.walk;
    let clock = Arc::new(ManualClock::new());
    let mut src =
        SimSource::new(cfg.clone(), clock.clone()).context("creating the simulated walk")?;
    let mut meta = SessionMeta::new(SourceKind::Sim, cfg.rig.clone());
    meta.description = format!("simulated walk (oracle policy), {}", src.world().describe());
    if a.walk != 0 {
        meta.description.push_str(&format!(", walk {}", a.walk));
    }
    let mut w = SessionWriter::create(&a.out, &meta, Arc::new(MonotonicClock::new()))
        .with_context(|| format!("creating session {}", a.out.display()))?;
    w.jpeg_quality = a.quality.clamp(1, 100);
    let mut frame = StereoFrame::default();
    let mut n = 0u64;
    while src.next_into(&mut frame)? {
        let t = src.truth();
        let truth = (a.truth != TruthKind::None).then(|| TruthData {
            disparity: (a.truth == TruthKind::Full).then_some(&t.disparity),
            floor: Some(&t.floor),
            free_m: Some(t.free),
            pose: t.pose,
            misalign_px: Some(t.misalign_px),
        });
        w.append_frame(&frame, truth)?;
        n += 1;
    }
    w.close()?;
    eprintln!(
        "wrote {n} pairs to {} ({:.2} m walked)",
        a.out.display(),
        src.distance_m()
    );
    Ok(ExitCode::SUCCESS)
}

fn run_drive(a: DriveArgs) -> anyhow::Result<ExitCode> {
    if a.step <= 0.0 || a.step > 1.0 {
        bail!("--step {} m is outside (0, 1]", a.step);
    }
    if !(0.0..=1.0).contains(&a.intruders) {
        bail!("--intruders {} is not a chance in [0, 1]", a.intruders);
    }
    let rig = a.camera.rig(320, 240).scaled_to(a.size.0, a.size.1);
    let dc = DriveConfig {
        moves: a.moves,
        camera_effects: !a.clean,
        front_range: (!a.no_front_range).then_some(navcam::range::Fan::PEPPER),
        intruders: a.intruders,
    };
    let mut agent_cfg = match &a.config {
        Some(p) => navcam::config::Config::load(p)?,
        None => navcam::config::Config::default(),
    };
    // Worlds run in parallel: one matcher thread each.
    agent_cfg.stereo.threads = 1;
    if matches!(a.policy, PolicyKind::Agent) {
        // Fail early (and once) on a broken model or config.
        navcam::agent::build::build(
            &agent_cfg,
            &rig,
            None,
            navcam::agent::build::Models::IfPresent,
        )?;
    }
    let agent_cfg = &agent_cfg;
    // Worlds run on up to two threads; results are printed in world order.
    let threads = std::thread::available_parallelism()
        .map_or(1, |n| n.get())
        .min(2) as u64;
    let results: Vec<anyhow::Result<(u64, String, DriveStats)>> = std::thread::scope(|s| {
        let handles: Vec<_> = (0..threads)
            .map(|t| {
                let rig = rig.clone();
                let dc = dc.clone();
                s.spawn(move || {
                    let mut renderer = Renderer::new(&rig);
                    renderer.parallel_eyes = threads <= 1;
                    let clock = ManualClock::new();
                    let mut out = Vec::new();
                    for i in (t..a.worlds).step_by(threads as usize) {
                        if a.only.is_some_and(|o| o != i) {
                            continue;
                        }
                        let seed = drive::drive_world_seed(a.seed, i);
                        let world = World::generate_with(seed, &WorldConfig::default());
                        let mut rng = <rand_pcg::Pcg64Mcg as rand::SeedableRng>::seed_from_u64(
                            mix_seed(seed, 1),
                        );
                        let start = dataset::sample_pose(&world, &mut rng).0;
                        let mut policy: Box<dyn Policy> = match a.policy {
                            PolicyKind::Oracle => Box::new(OraclePolicy::new(a.step)),
                            PolicyKind::Random => {
                                Box::new(RandomPolicy::new(mix_seed(seed, 2), a.step))
                            }
                            PolicyKind::Agent => {
                                let built = navcam::agent::build::build(
                                    agent_cfg,
                                    &rig,
                                    None,
                                    navcam::agent::build::Models::IfPresent,
                                );
                                match built {
                                    Ok((p, d)) => {
                                        Box::new(navcam::agent::policy::AgentPolicy::new(p, d))
                                    }
                                    Err(e) => {
                                        out.push(Err(e.into()));
                                        continue;
                                    }
                                }
                            }
                        };
                        let r = drive::drive_world(
                            &world,
                            start,
                            &mut policy,
                            &mut renderer,
                            &dc,
                            &clock,
                            mix_seed(seed, 3),
                        )
                        .map(|st| (i, world.describe(), st))
                        .map_err(anyhow::Error::from);
                        out.push(r);
                    }
                    out
                })
            })
            .collect();
        handles
            .into_iter()
            .flat_map(|h| h.join().expect("drive worker panicked"))
            .collect()
    });
    let mut rows = Vec::new();
    for r in results {
        rows.push(r?);
    }
    rows.sort_by_key(|r| r.0);
    let intruders = |st: &DriveStats| {
        if dc.intruders > 0.0 {
            format!(
                ", intruders {} (collisions with them {})",
                st.intruders, st.intruder_collisions
            )
        } else {
            String::new()
        }
    };
    let mut total = DriveStats::default();
    for (i, desc, st) in &rows {
        println!(
            "world {i}: distance {:.2} m, collisions {}, mean distance between collisions {:.2} m, moves {}{}  ({desc})",
            st.distance_m,
            st.collisions,
            st.mean_distance_between_collisions_m,
            st.moves,
            intruders(st)
        );
        total.add(st);
    }
    println!(
        "total ({} worlds): distance {:.2} m, collisions {}, mean distance between collisions {:.2} m, moves {}{}",
        rows.len(),
        total.distance_m,
        total.collisions,
        total.mean_distance_between_collisions_m,
        total.moves,
        intruders(&total)
    );
    println!("{}", serde_json::to_string(&total)?);
    Ok(ExitCode::SUCCESS)
}

fn run_bench(a: BenchArgs) -> anyhow::Result<ExitCode> {
    let rig = rig_of(a.size);
    let t0 = std::time::Instant::now();
    let world = World::generate(a.seed);
    let gen_ms = t0.elapsed().as_secs_f64() * 1e3;
    let mut renderer = Renderer::new(&rig);
    let mut frame = StereoFrame::default();
    let mut gt = GroundTruth::default();
    let mut rng = <rand_pcg::Pcg64Mcg as rand::SeedableRng>::seed_from_u64(a.seed);
    let poses: Vec<_> = (0..a.pairs.max(1))
        .map(|_| dataset::sample_pose(&world, &mut rng).0)
        .collect();
    let apps: Vec<_> = (0..poses.len())
        .map(|_| Appearance::random(&mut rng))
        .collect();
    use navcam::sim::render::thread_cpu_ns;
    // Warm up.
    renderer.render(&world, &poses[0], &apps[0], &mut frame, &mut gt);
    let before = renderer.timings();
    // Thread CPU time: meaningful on a shared machine; wall time is printed too.
    let mut times = Vec::new();
    let mut wall = Vec::new();
    for (p, app) in poses.iter().zip(&apps) {
        let (t, c) = (std::time::Instant::now(), thread_cpu_ns());
        renderer.render(&world, p, app, &mut frame, &mut gt);
        times.push((thread_cpu_ns() - c) as f64 / 1e6);
        wall.push(t.elapsed().as_secs_f64() * 1e3);
    }
    let after = renderer.timings();
    let mut clean = Vec::new();
    for p in &poses {
        let c = thread_cpu_ns();
        renderer.render(&world, p, &Appearance::clean(), &mut frame, &mut gt);
        clean.push((thread_cpu_ns() - c) as f64 / 1e6);
    }
    let stat = |v: &mut Vec<f64>| {
        v.sort_by(|a, b| a.total_cmp(b));
        (
            v.iter().sum::<f64>() / v.len() as f64,
            v[v.len() / 2],
            v[v.len() * 9 / 10],
        )
    };
    let (m, med, p90) = stat(&mut times);
    let (wm, _, _) = stat(&mut wall);
    let (cm, cmed, _) = stat(&mut clean);
    println!(
        "world generation: {gen_ms:.1} ms wall ({})",
        world.describe()
    );
    let n = (after.pairs - before.pairs).max(1) as f64 * 1e6;
    let total = (after.cast_ns + after.shade_ns + after.truth_ns + after.develop_ns + after.jpeg_ns
        - before.cast_ns
        - before.shade_ns
        - before.truth_ns
        - before.develop_ns
        - before.jpeg_ns) as f64
        / n;
    println!(
        "stereo pair + ground truth at {}x{} over {} pairs (random camera effects incl. JPEG, eyes on {} thread(s)):",
        rig.width,
        rig.height,
        times.len(),
        if renderer.parallel_eyes { 2 } else { 1 }
    );
    println!(
        "  CPU, both eyes: {total:.2} ms per pair; calling thread (left eye + truth, the critical path \
         when a second core is free): mean {m:.2} ms, median {med:.2} ms, p90 {p90:.2} ms; wall mean {wm:.2} ms"
    );
    println!(
        "  per pair: cast {:.2} ms, shade {:.2} ms, truth {:.2} ms, camera {:.2} ms, jpeg {:.2} ms",
        (after.cast_ns - before.cast_ns) as f64 / n,
        (after.shade_ns - before.shade_ns) as f64 / n,
        (after.truth_ns - before.truth_ns) as f64 / n,
        (after.develop_ns - before.develop_ns) as f64 / n,
        (after.jpeg_ns - before.jpeg_ns) as f64 / n
    );
    println!("  without camera effects: calling thread mean {cm:.2} ms, median {cmed:.2} ms CPU");
    Ok(ExitCode::SUCCESS)
}
