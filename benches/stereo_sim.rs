//! Free space from stereo against a simulator's ground truth (`cargo bench --bench stereo_sim`).
//!
//! Reads recorded sessions (the session format of issue 3: `session.toml`, `frames.jsonl` with
//! `truth.free_m` per pair, `left/`, `right/`) from `NAVCAM_SIM_SESSIONS` (default
//! `tests/data/sessions`, where the simulator's committed sessions live once it is merged), runs
//! [`StereoPipeline`] on every pair with the default rig, and prints per frame the stereo and true
//! f(theta), then: the share of frames stereo calls usable, the median |f_stereo - f_true| over
//! usable frames and headings, and how often the nearest obstacle in the path (true f(0) below
//! 1.5 m) is overestimated by more than 0.2 m. The targets: median <= 0.15 m, never.
//!
//! Both of the pipeline's free distances are scored: `free_space`, which ends where the floor
//! is not seen (what the decision stage limits a step to), and `clear_space`, which ends only at
//! a seen obstacle (the simulator's definition of f(theta), and what stereo stops for). The first
//! never overestimates but is short wherever the floor is too plain to match; the second is
//! close to the truth but cannot see a blank wall.

use navcam::rig::Rig;
use navcam::stereo::pipeline::{PipelineConfig, StereoPipeline};
use std::path::{Path, PathBuf};

fn main() {
    let root: PathBuf = std::env::var_os("NAVCAM_SIM_SESSIONS")
        .map(PathBuf::from)
        .unwrap_or_else(|| Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/sessions"));
    let Ok(entries) = std::fs::read_dir(&root) else {
        println!(
            "no sessions at {} (set NAVCAM_SIM_SESSIONS): nothing to evaluate",
            root.display()
        );
        return;
    };
    let mut dirs: Vec<PathBuf> = entries
        .flatten()
        .map(|e| e.path())
        .filter(|p| p.join("frames.jsonl").exists())
        .collect();
    dirs.sort();
    let rig = Rig::default();
    let mut pipe = StereoPipeline::new(&rig, PipelineConfig::default()).unwrap();
    let (mut errs, mut frames, mut unusable, mut near, mut over) = (Vec::new(), 0, 0, 0, 0);
    let (mut errs_seen, mut over_seen) = (Vec::new(), 0);
    let mut worst_over = f32::NEG_INFINITY;
    let mut worst_over_seen = f32::NEG_INFINITY;
    for dir in &dirs {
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
            frames += 1;
            let out = pipe.process(&l, &r).unwrap();
            let name = format!(
                "{}#{}",
                dir.file_name().unwrap().to_string_lossy(),
                j["seq"]
            );
            if !out.usable() {
                unusable += 1;
                println!("{name:<32} unusable (matched {:.2})", out.matched_fraction);
                continue;
            }
            let f = out.free_space;
            let seen = out.clear_space;
            errs.extend(f.iter().zip(&truth).map(|(a, b)| (a - b).abs()));
            errs_seen.extend(seen.iter().zip(&truth).map(|(a, b)| (a - b).abs()));
            if truth[3] < 1.5 {
                near += 1;
                let est = f[3].min(out.nearest_obstacle_m.unwrap_or(f32::INFINITY));
                worst_over = worst_over.max(est - truth[3]);
                if est > truth[3] + 0.2 {
                    over += 1;
                }
                let est = seen[3].min(out.nearest_seen_m.unwrap_or(f32::INFINITY));
                worst_over_seen = worst_over_seen.max(est - truth[3]);
                if est > truth[3] + 0.2 {
                    over_seen += 1;
                }
            }
            let r2 = |v: &[f32]| {
                v.iter()
                    .map(|x| format!("{x:.2}"))
                    .collect::<Vec<_>>()
                    .join(" ")
            };
            println!(
                "{name:<32} stereo [{}] seen [{}] truth [{}] matched {:.2}",
                r2(&f),
                r2(&seen),
                r2(&truth),
                out.matched_fraction
            );
        }
    }
    if frames == 0 {
        println!("no frames with ground truth under {}", root.display());
        return;
    }
    errs.sort_by(f32::total_cmp);
    errs_seen.sort_by(f32::total_cmp);
    let median = errs.get(errs.len() / 2).copied().unwrap_or(f32::NAN);
    let median_seen = errs_seen
        .get(errs_seen.len() / 2)
        .copied()
        .unwrap_or(f32::NAN);
    println!(
        "{frames} frames, {unusable} unusable, {} heading values; path obstacle within 1.5 m in {near} frames",
        errs.len()
    );
    println!(
        "  evidence-limited f (free only where floor is seen):  median |f - f_true| {median:.3} m; \
         path obstacle overestimated by > 0.2 m in {over} (worst {worst_over:+.2} m)"
    );
    println!(
        "  seen-obstacle f (the simulator's definition):       median |f - f_true| {median_seen:.3} m; \
         path obstacle overestimated by > 0.2 m in {over_seen} (worst {worst_over_seen:+.2} m)"
    );
    println!(
        "{}",
        serde_json::json!({"frames": frames, "unusable": unusable, "median_abs_err_m": median,
            "near_frames": near, "near_overestimated": over, "worst_overestimate_m": worst_over,
            "seen_median_abs_err_m": median_seen, "seen_near_overestimated": over_seen,
            "seen_worst_overestimate_m": worst_over_seen})
    );
}
