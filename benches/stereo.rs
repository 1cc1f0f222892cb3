//! Stereo benchmark (`cargo bench --bench stereo`): the matchers at 320x240 with 64
//! disparities and 640x480 with 128 (rendered floor-and-boxes scenes of the default rig, as
//! the robot sees them), and on the real Middlebury motorcycle and aloe pairs (bad-2.0
//! counting invalid pixels as errors, density), single-threaded and threaded; OpenCV's StereoSGBM runs on the
//! same images in the same run through `deploy/stereo/opencv_sgbm.py` when Python with OpenCV
//! is available (`NAVCAM_PYTHON`, default `/root/venv/bin/python`, else `python3`).
//!
//! Times: median wall-clock milliseconds over `NAVCAM_BENCH_REPEAT` runs (default 15, after at
//! least 0.3 s of warm-up runs) and the
//! thread CPU time per run (robust to a shared machine; equal to wall time when it is quiet).
//! Prints a table and one JSON line per measurement. The load average is printed first.

#[path = "../tests/stereo_common/mod.rs"]
mod common;

use navcam::image::{FloatMap, Gray};
use navcam::rig::Rig;
use navcam::stereo::eval::score;
use navcam::stereo::sgm::Paths;
use navcam::stereo::{MatcherConfig, Method, StereoMatcher};
use std::path::{Path, PathBuf};
use std::time::Instant;

fn thread_cpu_ms() -> f64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: a valid timespec out-pointer.
    unsafe { libc::clock_gettime(libc::CLOCK_THREAD_CPUTIME_ID, &mut ts) };
    ts.tv_sec as f64 * 1e3 + ts.tv_nsec as f64 / 1e6
}

fn process_cpu_ms() -> f64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: a valid timespec out-pointer.
    unsafe { libc::clock_gettime(libc::CLOCK_PROCESS_CPUTIME_ID, &mut ts) };
    ts.tv_sec as f64 * 1e3 + ts.tv_nsec as f64 / 1e6
}

struct Case {
    name: &'static str,
    left: Gray,
    right: Gray,
    gt: Option<FloatMap>,
    num_disp: usize,
    files: (PathBuf, PathBuf, Option<PathBuf>),
}

fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn bench(case: &Case, label: &str, config: MatcherConfig, repeat: usize) -> serde_json::Value {
    let (w, h) = case.left.size();
    let threads = config.sgm.threads;
    let mut m = StereoMatcher::new(w, h, config).unwrap();
    let mut out = FloatMap::new(w, h);
    // Warm-up: at least 3 runs and 0.3 s, so that the clock and the caches have settled (with
    // one warm-up run, the first case's 15-run median measured 7.5 ms where 200 runs gave 4.8).
    let warm = Instant::now();
    let mut n = 0;
    while n < 3 || warm.elapsed().as_secs_f64() < 0.3 {
        m.compute(&case.left, &case.right, &mut out).unwrap();
        n += 1;
    }
    let (mut wall, mut cpu) = (Vec::new(), Vec::new());
    for _ in 0..repeat {
        let (t, c) = (
            Instant::now(),
            if threads > 1 {
                process_cpu_ms()
            } else {
                thread_cpu_ms()
            },
        );
        m.compute(&case.left, &case.right, &mut out).unwrap();
        wall.push(t.elapsed().as_secs_f64() * 1e3);
        cpu.push(
            (if threads > 1 {
                process_cpu_ms()
            } else {
                thread_cpu_ms()
            }) - c,
        );
    }
    let mut j = serde_json::json!({
        "case": case.name, "matcher": label, "width": w, "height": h,
        "num_disp": m.num_disp(), "threads": threads,
        "backend": m.backend().map(|b| b.name()),
        "median_ms": median(&mut wall), "cpu_ms": median(&mut cpu),
        "matched": m.matched_pixels() as f64 / (w * h) as f64,
    });
    if let Some(gt) = &case.gt {
        let s = score(&out, gt, 2.0);
        j["bad2"] = s.bad.into();
        j["density"] = s.density.into();
    }
    j
}

fn python() -> Option<String> {
    let candidates = [
        std::env::var("NAVCAM_PYTHON").ok(),
        Some("/root/venv/bin/python".to_string()),
        Some("python3".to_string()),
    ];
    candidates.into_iter().flatten().find(|p| {
        std::process::Command::new(p)
            .args(["-c", "import cv2"])
            .output()
            .is_ok_and(|o| o.status.success())
    })
}

fn opencv(py: &str, case: &Case, repeat: usize) -> Option<serde_json::Value> {
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("deploy/stereo/opencv_sgbm.py");
    let mut cmd = std::process::Command::new(py);
    cmd.arg(script)
        .arg("--left")
        .arg(&case.files.0)
        .arg("--right")
        .arg(&case.files.1)
        .args([
            "--num-disp",
            &case.num_disp.to_string(),
            "--repeat",
            &repeat.to_string(),
        ]);
    if let Some(gt) = &case.files.2 {
        cmd.arg("--gt").arg(gt);
    }
    let out = cmd.output().ok()?;
    if !out.status.success() {
        eprintln!(
            "opencv_sgbm.py failed: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        return None;
    }
    let mut j: serde_json::Value =
        serde_json::from_str(String::from_utf8_lossy(&out.stdout).trim()).ok()?;
    j["case"] = case.name.into();
    j["cpu_ms"] = j["cpu_median_ms"].clone();
    j["bad2"] = j.get("bad").cloned().unwrap_or(serde_json::Value::Null);
    Some(j)
}

fn rendered(name: &'static str, rig: &Rig, num_disp: usize, dir: &Path) -> Case {
    let boxes = [
        common::SceneBox {
            x: (1.2, 1.6),
            y: (-0.25, 0.15),
            top: 0.35,
            plain: false,
        },
        common::SceneBox {
            x: (0.9, 1.3),
            y: (0.35, 0.7),
            top: 0.7,
            plain: false,
        },
    ];
    let (left, _, _) = common::render(rig, &boxes, 4.0, false);
    let (right, _, _) = common::render(rig, &boxes, 4.0, true);
    let (lp, rp) = (
        dir.join(format!("{name}_l.png")),
        dir.join(format!("{name}_r.png")),
    );
    navcam::imageio::write_gray(&lp, &left).unwrap();
    navcam::imageio::write_gray(&rp, &right).unwrap();
    Case {
        name,
        left,
        right,
        gt: None,
        num_disp,
        files: (lp, rp, None),
    }
}

/// A committed Middlebury pair at 64 disparities.
fn middlebury(name: &'static str, scene: &str) -> Case {
    let (left, right, gt) = common::middlebury(scene);
    let [l, r, g] = common::middlebury_files(scene);
    Case {
        name,
        left,
        right,
        gt: Some(gt),
        num_disp: 64,
        files: (l, r, Some(g)),
    }
}

fn main() {
    // `cargo bench` passes --bench; a filter word selects cases by name.
    let filter: Option<String> = std::env::args().skip(1).find(|a| !a.starts_with('-'));
    let repeat: usize = std::env::var("NAVCAM_BENCH_REPEAT")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(15);
    let load = std::fs::read_to_string("/proc/loadavg").unwrap_or_default();
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    println!(
        "load average: {} ({} cores); {} runs per measurement",
        load.trim(),
        cores,
        repeat
    );

    let tmp = tempfile::tempdir().unwrap();
    let cases = vec![
        rendered("rig320x240", &Rig::default(), 64, tmp.path()),
        rendered(
            "rig640x480",
            &Rig::default().scaled_to(640, 480),
            128,
            tmp.path(),
        ),
        middlebury("middlebury-motorcycle", "motorcycle"),
        middlebury("middlebury-aloe", "aloe"),
    ];
    let py = python();
    if py.is_none() {
        println!("OpenCV comparison skipped: no Python with cv2 (set NAVCAM_PYTHON)");
    }
    let threads = cores.clamp(2, 4);
    println!(
        "{:<22} {:<18} {:>4} {:>8} {:>10} {:>8} {:>8} {:>8}",
        "case", "matcher", "thr", "disp", "median ms", "cpu ms", "bad2 %", "dense %"
    );
    let mut lines = Vec::new();
    for case in &cases {
        if filter
            .as_ref()
            .is_some_and(|f| !case.name.contains(f.as_str()))
        {
            continue;
        }
        let sgm = |t: usize, paths: Paths| {
            let mut c = MatcherConfig::new(Method::Sgm, case.num_disp, t);
            c.sgm.paths = paths;
            c
        };
        let mut rows = vec![
            bench(case, "sgm5", sgm(1, Paths::Five), repeat),
            bench(case, "sgm5", sgm(threads, Paths::Five), repeat),
            bench(case, "sgm8", sgm(1, Paths::Eight), repeat),
            bench(
                case,
                "sad",
                MatcherConfig::new(Method::Sad, case.num_disp, 1),
                repeat,
            ),
        ];
        if let Some(py) = &py
            && let Some(j) = opencv(py, case, repeat)
        {
            rows.push(j);
        }
        for j in rows {
            let pct = |k: &str| {
                j.get(k)
                    .and_then(|v| v.as_f64())
                    .map_or("-".to_string(), |v| format!("{:.2}", v * 100.0))
            };
            println!(
                "{:<22} {:<18} {:>4} {:>8} {:>10.2} {:>8.2} {:>8} {:>8}",
                case.name,
                j["matcher"].as_str().unwrap_or("?"),
                j["threads"],
                j["num_disp"],
                j["median_ms"].as_f64().unwrap_or(f64::NAN),
                j["cpu_ms"].as_f64().unwrap_or(f64::NAN),
                pct("bad2"),
                pct("density"),
            );
            lines.push(j);
        }
    }
    for j in lines {
        println!("{j}");
    }
}
