//! Free space from stereo against a simulator's ground truth (`cargo bench --bench stereo_sim`).
//!
//! Two sets of recorded sessions (the session format of issue 3: `session.toml`, `frames.jsonl`
//! with `truth.free_m` per pair, `left/`, `right/`):
//! - the committed ones in `tests/data/sessions` (or `NAVCAM_SIM_SESSIONS`);
//! - fresh worlds, written by the simulator on the spot into the temporary directory exactly as
//!   `navcam sim session --seed S --frames 20 --truth masks` writes them (camera effects on,
//!   JPEG): seeds 2000..2012 by default, `NAVCAM_SIM_FRESH=FIRST..END` for others (a comma list
//!   of ranges pools them into one set), `0..0` for none. Stop 15 chose `F_THETA_MIN_MATCHED` on seeds 2000..2012 (checked on 2100..2112);
//!   nothing else was tuned on these worlds.
//!
//! [`StereoPipeline`] runs on every pair with the default rig (so frames under 25 % matched
//! get the matcher's second look at a denoised copy, counted per set as "matched again
//! denoised"). Per frame it prints the stereo
//! distances (known free, seen, the reported f(theta)) and the true f(theta); per set, first
//! over every frame as `navcam disparity --free-space` reports it (`f_theta_m`,
//! `nearest_obstacle_m`), then over the frames stereo calls usable: the median
//! |f_stereo - f_true| over frames and headings, and how often the nearest obstacle in the path (true f(0) below 1.5 m) is overestimated by more than 0.2 m, split by whether
//! the true obstacle is where the camera can see the floor (beyond the blind zone, ~0.83 m) or
//! inside the blind zone at the robot's feet. The targets: median <= 0.15 m, never.
//!
//! Both of the pipeline's free distances are scored: `free_space`, which ends where the floor
//! is not seen (what the decision stage limits a step to, and what `nearest_obstacle_m` is
//! measured on), and `clear_space`, which ends only at a seen obstacle (the simulator's
//! definition of f(theta): `seen_free_m` in `navcam disparity --free-space`). The first is
//! short wherever the floor is too plain to match; the second cannot see a blank wall.

use navcam::clock::{ManualClock, MonotonicClock};
use navcam::rig::Rig;
use navcam::session::{SessionMeta, SessionWriter, SourceKind, TruthData};
use navcam::sim::source::{SimSource, SimSourceConfig};
use navcam::source::{FrameSource, StereoFrame};
use navcam::stereo::pipeline::{PipelineConfig, StereoPipeline};
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// Frames per fresh world.
const FRESH_FRAMES: u64 = 20;

fn main() {
    let root: PathBuf = std::env::var_os("NAVCAM_SIM_SESSIONS")
        .map(PathBuf::from)
        .unwrap_or_else(|| Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/sessions"));
    let mut committed: Vec<PathBuf> = match std::fs::read_dir(&root) {
        Ok(entries) => entries
            .flatten()
            .map(|e| e.path())
            .filter(|p| p.join("frames.jsonl").exists())
            .collect(),
        Err(_) => {
            println!(
                "no sessions at {} (set NAVCAM_SIM_SESSIONS)",
                root.display()
            );
            Vec::new()
        }
    };
    committed.sort();
    let fresh = fresh_sessions();
    let rig = Rig::default();
    let mut pipe = StereoPipeline::new(&rig, PipelineConfig::default()).unwrap();
    let mut sets = 0;
    for (name, dirs) in [
        (
            format!("committed sessions ({})", root.display()),
            committed,
        ),
        ("fresh worlds".to_string(), fresh),
    ] {
        if dirs.is_empty() {
            continue;
        }
        println!("== {name}");
        let s = score(&dirs, &rig, &mut pipe);
        s.print(&name);
        sets += 1;
    }
    if sets == 0 {
        println!("nothing to evaluate");
    }
}

/// Writes (or reuses) the fresh worlds' sessions; returns their directories.
fn fresh_sessions() -> Vec<PathBuf> {
    let spec = std::env::var("NAVCAM_SIM_FRESH").unwrap_or_else(|_| "2000..2012".into());
    let ranges: Option<Vec<(u64, u64)>> = spec
        .split(',')
        .map(|r| {
            let (a, b) = r.trim().split_once("..")?;
            Some((a.parse::<u64>().ok()?, b.parse::<u64>().ok()?))
        })
        .collect();
    let Some(ranges) = ranges else {
        panic!("NAVCAM_SIM_FRESH must look like 2000..2012 or 2000..2012,3000..3024, not {spec:?}");
    };
    let base = std::env::temp_dir().join("navcam-stereo-sim");
    let mut dirs = Vec::new();
    for seed in ranges.into_iter().flat_map(|(a, b)| a..b) {
        let dir = base.join(format!("seed{seed}-{FRESH_FRAMES}"));
        if !dir.join("frames.jsonl").exists() {
            let _ = std::fs::remove_dir_all(&dir);
            if let Err(e) = write_session(&dir, seed) {
                println!("fresh world {seed}: {e}");
                continue;
            }
        }
        dirs.push(dir);
    }
    dirs
}

/// What `navcam sim session --seed SEED --frames 20 --truth masks --out DIR` writes.
fn write_session(dir: &Path, seed: u64) -> Result<(), String> {
    let mut cfg = SimSourceConfig::new(seed);
    cfg.max_frames = Some(FRESH_FRAMES);
    let mut src =
        SimSource::new(cfg.clone(), Arc::new(ManualClock::new())).map_err(|e| e.to_string())?;
    let meta = SessionMeta::new(SourceKind::Sim, cfg.rig.clone());
    let mut w = SessionWriter::create(dir, &meta, Arc::new(MonotonicClock::new()))
        .map_err(|e| e.to_string())?;
    let mut frame = StereoFrame::default();
    while src.next_into(&mut frame).map_err(|e| e.to_string())? {
        let t = src.truth();
        let truth = TruthData {
            disparity: None,
            floor: Some(&t.floor),
            free_m: Some(t.free),
            pose: t.pose,
            misalign_px: Some(t.misalign_px),
        };
        w.append_frame(&frame, Some(truth))
            .map_err(|e| e.to_string())?;
    }
    w.close().map_err(|e| e.to_string())
}

/// Nearest-obstacle overestimates, split by where the true obstacle is.
struct Over {
    visible: (u32, u32),
    blind: (u32, u32),
    worst: f32,
    /// Estimate minus truth, per near frame.
    err: Vec<f32>,
}

impl Over {
    fn new() -> Self {
        Over {
            visible: (0, 0),
            blind: (0, 0),
            worst: f32::NEG_INFINITY,
            err: Vec::new(),
        }
    }
    fn add(&mut self, est: f32, truth: f32, visible_from: f32) {
        let over = est > truth + 0.2;
        let slot = if truth >= visible_from {
            &mut self.visible
        } else {
            &mut self.blind
        };
        slot.1 += 1;
        slot.0 += over as u32;
        self.worst = self.worst.max(est - truth);
        self.err.push(est - truth);
    }
    fn count(&self) -> u32 {
        self.visible.0 + self.blind.0
    }
    fn describe(&self) -> String {
        let mut e = self.err.clone();
        e.sort_by(f32::total_cmp);
        format!(
            "overestimated by > 0.2 m in {} of {} (obstacle beyond the blind zone {} of {}, \
             inside it {} of {}; worst {:+.2} m); estimate - truth median {:+.2} m",
            self.count(),
            self.err.len(),
            self.visible.0,
            self.visible.1,
            self.blind.0,
            self.blind.1,
            self.worst,
            e.get(e.len() / 2).copied().unwrap_or(f32::NAN)
        )
    }
}

struct Score {
    frames: u32,
    unusable: u32,
    /// Frames matched a second time from a denoised copy (`MatcherConfig::denoise_below`).
    denoised: u32,
    errs: Vec<f32>,
    errs_seen: Vec<f32>,
    /// `nearest_obstacle_m` (with `free_space`'s straight heading).
    near: Over,
    /// `nearest_seen_m` (with `clear_space`'s straight heading).
    near_seen: Over,
    /// Every frame, usable or not, as `navcam disparity --free-space` reports it: `f_theta_m`
    /// against the truth, and `nearest_obstacle_m`.
    errs_all: Vec<f32>,
    near_all: Over,
}

fn median(v: &mut [f32]) -> f32 {
    v.sort_by(f32::total_cmp);
    v.get(v.len() / 2).copied().unwrap_or(f32::NAN)
}

impl Score {
    fn print(mut self, name: &str) {
        let (m, ms) = (median(&mut self.errs), median(&mut self.errs_seen));
        let ma = median(&mut self.errs_all);
        println!(
            "{name}: {} frames ({} matched again denoised), {} unusable, {} heading values",
            self.frames,
            self.denoised,
            self.unusable,
            self.errs.len()
        );
        println!(
            "  every frame, as `navcam disparity --free-space` reports it: f_theta_m median |f - f_true| {ma:.3} m; \
             nearest_obstacle_m {}",
            self.near_all.describe()
        );
        println!("  usable frames only:");
        println!(
            "  seen-obstacle f (the simulator's definition, seen_free_m): median |f - f_true| {ms:.3} m"
        );
        println!(
            "  evidence-limited f (free only where the floor is seen, free_m): median |f - f_true| {m:.3} m"
        );
        println!(
            "  nearest obstacle in the path, reported (nearest_obstacle_m): {}",
            self.near.describe()
        );
        println!(
            "  nearest seen obstacle (nearest_seen_m):                      {}",
            self.near_seen.describe()
        );
        println!(
            "{}",
            serde_json::json!({"set": name, "frames": self.frames, "denoised": self.denoised, "unusable": self.unusable,
                "reported_median_abs_err_m": ma, "reported_near_frames": self.near_all.err.len(),
                "reported_near_overestimated": self.near_all.count(),
                "reported_worst_overestimate_m": self.near_all.worst,
                "seen_median_abs_err_m": ms, "median_abs_err_m": m,
                "near_frames": self.near.err.len(), "near_overestimated": self.near.count(),
                "near_overestimated_beyond_blind_zone": self.near.visible.0,
                "worst_overestimate_m": self.near.worst,
                "seen_near_overestimated": self.near_seen.count(),
                "seen_worst_overestimate_m": self.near_seen.worst})
        );
    }
}

fn score(dirs: &[PathBuf], rig: &Rig, pipe: &mut StereoPipeline) -> Score {
    let mut s = Score {
        frames: 0,
        unusable: 0,
        denoised: 0,
        errs: Vec::new(),
        errs_seen: Vec::new(),
        near: Over::new(),
        near_seen: Over::new(),
        errs_all: Vec::new(),
        near_all: Over::new(),
    };
    let visible_from = pipe.visible_from_m() as f32;
    for dir in dirs {
        let text = std::fs::read_to_string(dir.join("frames.jsonl")).unwrap();
        for line in text.lines().filter(|l| !l.trim().is_empty()) {
            let Ok(j) = serde_json::from_str::<serde_json::Value>(line) else {
                continue;
            };
            let Some(truth) = j["truth"]["free_m"].as_array() else {
                continue;
            };
            let truth: Vec<f32> = truth
                .iter()
                .filter_map(|v| v.as_f64())
                .map(|v| v as f32)
                .collect();
            if truth.len() != 7 {
                continue;
            }
            let read = |k: &str| navcam::imageio::read_gray(&dir.join(j[k].as_str().unwrap_or("")));
            let (Ok(l), Ok(r)) = (read("left"), read("right")) else {
                continue;
            };
            if l.size() != (rig.width as usize, rig.height as usize) {
                continue;
            }
            s.frames += 1;
            let out = pipe.process(&l, &r).unwrap();
            s.denoised += out.denoised as u32;
            let name = format!(
                "{}#{}",
                dir.file_name().unwrap().to_string_lossy(),
                j["seq"]
            );
            let r2 = |v: &[f32]| {
                v.iter()
                    .map(|x| format!("{x:.2}"))
                    .collect::<Vec<_>>()
                    .join(" ")
            };
            let f_theta = out.f_theta();
            s.errs_all
                .extend(f_theta.iter().zip(&truth).map(|(a, b)| (a - b).abs()));
            if truth[3] < 1.5 {
                let (free, nearest) = out.known_free();
                let est = free[3].min(nearest.unwrap_or(f32::INFINITY));
                s.near_all.add(est, truth[3], visible_from);
            }
            if !out.usable() {
                s.unusable += 1;
                println!(
                    "{name:<32} unusable (matched {:.2}) stereo [{}] seen [{}] f_theta [{}] truth [{}]",
                    out.matched_fraction,
                    r2(&out.free_space),
                    r2(&out.clear_space),
                    r2(&f_theta),
                    r2(&truth)
                );
                continue;
            }
            let (f, seen) = (out.free_space, out.clear_space);
            s.errs
                .extend(f.iter().zip(&truth).map(|(a, b)| (a - b).abs()));
            s.errs_seen
                .extend(seen.iter().zip(&truth).map(|(a, b)| (a - b).abs()));
            if truth[3] < 1.5 {
                let est = f[3].min(out.nearest_obstacle_m.unwrap_or(f32::INFINITY));
                s.near.add(est, truth[3], visible_from);
                let est = seen[3].min(out.nearest_seen_m.unwrap_or(f32::INFINITY));
                s.near_seen.add(est, truth[3], visible_from);
            }
            println!(
                "{name:<32} stereo [{}] seen [{}] f_theta [{}] truth [{}] matched {:.2}",
                r2(&f),
                r2(&seen),
                r2(&f_theta),
                r2(&truth),
                out.matched_fraction
            );
        }
    }
    s
}
