//! `navcam disparity`: disparity of one stereo pair, written as Middlebury PFM (and optionally
//! as a colour PNG), with the matcher's timing over repeated runs printed as one JSON line; with
//! `--free-space`, also the floor fit, the free distance per heading f(theta) and the nearest
//! obstacle in the path (the rig from `--rig`, else the default rig at the image size).

use anyhow::{Context, bail};
use navcam::calib::{Rectifier, RectifyOptions, StereoCalibration};
use navcam::clock::{Clock, MonotonicClock};
use navcam::image::{FloatMap, Gray, Rgb};
use navcam::imageio::{read_gray, write_pfm, write_rgb};
use navcam::nav::HEADINGS_DEG;
use navcam::rig::Rig;
use navcam::sim::render::thread_cpu_ns;
use navcam::stereo::colormap::{ColorMap, render_disparity};
use navcam::stereo::floor::{FloorFitter, FloorParams};
use navcam::stereo::freespace::{FreeSpaceEstimator, FreeSpaceParams};
use navcam::stereo::pipeline::{f_theta, known_free, usable};
use navcam::stereo::sgm::Paths;
use navcam::stereo::{MatcherConfig, Method, StereoMatcher};
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(clap::Args)]
pub struct Args {
    /// Left image (PNG or JPEG; colour is converted to grey).
    #[arg(long)]
    left: PathBuf,
    /// Right image.
    #[arg(long)]
    right: PathBuf,
    /// OpenCV calibration YAML: rectify the pair first (otherwise it must be rectified).
    #[arg(long)]
    calib: Option<PathBuf>,
    /// Matcher: sgm (semi-global, default) or sad (the thesis's block matcher).
    #[arg(long, default_value = "sgm")]
    method: Method,
    /// Number of disparities searched (0..N-1).
    #[arg(long, default_value_t = 64)]
    max_disp: usize,
    /// Output disparity map (Middlebury PFM; inf = no disparity).
    #[arg(long)]
    out: PathBuf,
    /// Colour map for --png: jet, gray, hsv or bone.
    #[arg(long, default_value = "jet")]
    color: ColorMap,
    /// Also write the disparity as a colour PNG.
    #[arg(long)]
    png: Option<PathBuf>,
    /// Run the matcher K times and report the median time.
    #[arg(long, default_value_t = 1)]
    repeat: usize,
    /// Worker threads for the matcher.
    #[arg(long, default_value_t = 1)]
    threads: usize,
    /// SGM aggregation paths: 5 (one pass) or 8 (two passes: about 40 % slower, fewer streaks;
    /// Middlebury bad-2.0 motorcycle 7.5 -> 7.2 %, aloe 7.6 -> 7.2 %).
    #[arg(long, default_value_t = 5)]
    paths: u8,
    /// Leave invalid pixels as inf instead of filling holes.
    #[arg(long)]
    no_fill: bool,
    /// Never match a denoised (3x3-blurred) copy of the pair again when under 25 % of its
    /// pixels matched (the JSON line's `denoised` says whether that second look was taken).
    #[arg(long)]
    no_denoise: bool,
    /// Also fit the floor and report, as `free_space` in the JSON line, the free distance per
    /// heading (-30..30 deg): `f_theta_m` (the simulator's definition of f(theta): up to the
    /// first seen obstacle), `free_m` (only as far as the floor is seen free), and
    /// `nearest_obstacle_m`, the nearest place in the path that is not known free.
    #[arg(long)]
    free_space: bool,
    /// For --free-space: a TOML file with the rig's `[rig]` table (a recorded session's
    /// session.toml has one); default: the product's rig scaled to the image size.
    #[arg(long)]
    rig: Option<PathBuf>,
}

/// A file holding a `[rig]` table.
#[derive(serde::Deserialize)]
struct RigFile {
    rig: Rig,
}

/// The free-space part of the report: floor fit, f(theta) and the nearest obstacle, computed
/// from `disp` (really matched pixels: `kinds[i] == 0`) as the agent's stereo stage does.
fn free_space_report(
    rig_file: Option<&PathBuf>,
    disp: &FloatMap,
    kinds: &[u8],
    matched_fraction: f32,
) -> anyhow::Result<serde_json::Value> {
    let (w, h) = disp.size();
    let rig = match rig_file {
        Some(p) => {
            let text =
                std::fs::read_to_string(p).with_context(|| format!("reading {}", p.display()))?;
            toml::from_str::<RigFile>(&text)
                .with_context(|| format!("{}: no valid [rig] table", p.display()))?
                .rig
        }
        None => Rig::default().scaled_to(w as u32, h as u32),
    };
    if (rig.width as usize, rig.height as usize) != (w, h) {
        bail!(
            "the rig is {}x{} but the images are {w}x{h}",
            rig.width,
            rig.height
        );
    }
    let fit = FloorFitter::new(&rig, FloorParams::default()).fit(disp, kinds);
    let mut est = FreeSpaceEstimator::new(&rig, FreeSpaceParams::default());
    let (free, nearest) = est.compute_masked(disp, Some(kinds), &fit);
    let (seen, nearest_seen) = est.seen_obstacles();
    // Centimetres are what the estimate resolves (2 cm bins).
    let cm = |v: f32| (v as f64 * 1000.0).round() / 1000.0;
    let f = f_theta(matched_fraction, &est.seen_estimate(), &free).map(cm);
    let (free, nearest) = known_free(matched_fraction, &free, nearest);
    let (free, seen) = (free.map(cm), seen.map(cm));
    let (nearest, nearest_seen) = (nearest.map(cm), nearest_seen.map(cm));
    Ok(serde_json::json!({
        "headings_deg": HEADINGS_DEG,
        "usable": usable(matched_fraction),
        "f_theta_m": f,
        "free_m": free,
        "nearest_obstacle_m": nearest,
        "seen_free_m": seen,
        "nearest_seen_m": nearest_seen,
        "visible_from_m": est.visible_from_m(),
        "floor": {
            "height_m": fit.height_m,
            "pitch_deg": fit.pitch_deg,
            "roll_deg": fit.roll_deg,
            "fallback": fit.fallback,
        },
    }))
}

pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    let mut left = read_gray(&args.left).context("reading the left image")?;
    let mut right = read_gray(&args.right).context("reading the right image")?;
    if left.size() != right.size() {
        bail!(
            "left image is {}x{} but right image is {}x{}",
            left.width(),
            left.height(),
            right.width(),
            right.height()
        );
    }
    if let Some(path) = &args.calib {
        let calib = StereoCalibration::load(path).context("loading the calibration")?;
        let rect = Rectifier::new(&calib, left.size(), RectifyOptions::default())
            .context("building the rectification")?;
        let (mut rl, mut rr) = (Gray::default(), Gray::default());
        rect.rectify(&left, &right, &mut rl, &mut rr)?;
        (left, right) = (rl, rr);
    }
    if args.repeat == 0 {
        bail!("--repeat must be at least 1");
    }
    let mut config = MatcherConfig::new(args.method, args.max_disp, args.threads);
    config.sgm.paths = match args.paths {
        5 => Paths::Five,
        8 => Paths::Eight,
        n => bail!("--paths must be 5 or 8, not {n}"),
    };
    if args.no_fill {
        config.fill = false;
    }
    if args.no_denoise {
        config.denoise_below = 0.0;
    }
    let (w, h) = left.size();
    let mut matcher = StereoMatcher::new(w, h, config).context("building the matcher")?;
    let mut disp = FloatMap::new(w, h);
    let clock = MonotonicClock::new();
    let mut times = Vec::with_capacity(args.repeat);
    // Thread CPU time too: robust to a loaded machine (meaningful for one thread).
    let mut cpu = Vec::with_capacity(args.repeat);
    for _ in 0..args.repeat {
        let (t0, c0) = (clock.now_us(), thread_cpu_ns());
        matcher.compute(&left, &right, &mut disp)?;
        cpu.push((thread_cpu_ns() - c0) as f64 / 1e6);
        times.push((clock.now_us() - t0) as f64 / 1000.0);
    }
    times.sort_by(f64::total_cmp);
    cpu.sort_by(f64::total_cmp);
    write_pfm(&args.out, &disp)?;
    if let Some(png) = &args.png {
        let mut rgb = Rgb::default();
        render_disparity(&disp, matcher.num_disp() as f32, args.color, &mut rgb);
        write_rgb(png, &rgb)?;
    }
    let valid = disp.data().iter().filter(|v| v.is_finite()).count();
    let n = (w * h) as f64;
    let matched_fraction = matcher.matched_pixels() as f64 / n;
    let free = if args.free_space {
        Some(free_space_report(
            args.rig.as_ref(),
            &disp,
            matcher.kinds(),
            matched_fraction as f32,
        )?)
    } else {
        None
    };
    let mut report = serde_json::json!({
        "method": match args.method { Method::Sgm => "sgm", Method::Sad => "sad" },
        "width": w,
        "height": h,
        "num_disp": matcher.num_disp(),
        "threads": matcher.config().sgm.threads,
        "backend": matcher.backend().map(|b| b.name()),
        "repeat": args.repeat,
        "median_ms": times[times.len() / 2],
        "min_ms": times[0],
        "cpu_ms": cpu[cpu.len() / 2],
        "matched_fraction": matched_fraction,
        "denoised": matcher.denoised(),
        "density": valid as f64 / n,
        "out": args.out.display().to_string(),
        "png": args.png.as_ref().map(|p| p.display().to_string()),
    });
    if let Some(f) = free {
        report["free_space"] = f;
    }
    println!("{report}");
    Ok(ExitCode::SUCCESS)
}
