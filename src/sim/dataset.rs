//! Labelled datasets from the simulator (`navcam sim dataset`): realistic robot poses, one
//! rendered pair with its ground truth per sample, written as
//! `DIR/{Left,Straight,Right,Blocked}/NNNN.{left,right,floor}.png` + `NNNN.disp.pfm` and one
//! line per sample in `DIR/labels.jsonl`.
//!
//! **Poses.** The robot stands on open floor with its whole footprint clear (0.24 m radius plus
//! 3 cm). Headings mix uniformly random ones, ones along the room's axes (looking down a
//! corridor), ones facing the nearest obstacle or wall, and close-up positions near walls and
//! furniture; that spread gives all four classes naturally. `--balance` then keeps equal
//! counts per class by rejection.
//!
//! **Determinism and threads.** Candidate `c` belongs to world `c / per_world`; its world, pose
//! and appearance come from seeds mixed from the dataset seed and `c`, so the output does not
//! depend on the number of worker threads: workers render whole worlds' candidates, and the
//! writer accepts candidates strictly in order.

use crate::image::{FloatMap, Gray, Rgb};
use crate::nav::{FreeSpace, Label, PEPPER_FOOTPRINT_M, label_from_free};
use crate::rig::Rig;
use crate::sim::geom::Pose;
use crate::sim::render::{Appearance, GroundTruth, Renderer};
use crate::sim::world::{World, WorldConfig};
use crate::sim::{SimError, mix_seed};
use crate::source::StereoFrame;
use rand::{RngExt, SeedableRng};
use rand_pcg::Pcg64Mcg;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};

/// How close to an obstacle the robot's centre may stand: its radius plus 3 cm.
pub const MIN_CLEARANCE_M: f64 = PEPPER_FOOTPRINT_M / 2.0 + 0.03;

/// Draws a realistic robot pose in `world`: `(pose, situation)`.
pub fn sample_pose(world: &World, rng: &mut Pcg64Mcg) -> (Pose, &'static str) {
    let situation = match rng.random_range(0..20) {
        0..=5 => "random",
        6..=9 => "axis",
        10..=14 => "facing",
        _ => "close",
    };
    let total: f64 = world.rooms.iter().map(|r| r.rect.area()).sum();
    for _ in 0..2000 {
        let mut pick = rng.random_range(0.0..total);
        let mut room = &world.rooms[0];
        for r in &world.rooms {
            if pick < r.rect.area() {
                room = r;
                break;
            }
            pick -= r.rect.area();
        }
        let p = [
            rng.random_range(room.rect.x0..room.rect.x1),
            rng.random_range(room.rect.y0..room.rect.y1),
        ];
        if !world.is_free(p, MIN_CLEARANCE_M) {
            continue;
        }
        let clearance = world.clearance(p);
        if situation == "close" && clearance > 0.6 {
            continue;
        }
        let yaw = match situation {
            "random" => rng.random_range(-180.0..180.0),
            "axis" => {
                let base = if room.rect.w() >= room.rect.h() {
                    0.0
                } else {
                    90.0
                };
                let flip = if rng.random_bool(0.5) { 180.0 } else { 0.0 };
                let side = if rng.random_bool(0.25) { 90.0 } else { 0.0 };
                base + flip + side + rng.random_range(-15.0..15.0)
            }
            _ => {
                // Face the nearest thing: the heading of the shortest corridor.
                let mut best = (f64::INFINITY, 0.0);
                for k in 0..36 {
                    let yaw = k as f64 * 10.0;
                    let f = world.free_space(&Pose::new(p[0], p[1], yaw))[3] as f64;
                    if f < best.0 {
                        best = (f, yaw);
                    }
                }
                let jitter = if situation == "close" { 40.0 } else { 30.0 };
                best.1 + rng.random_range(-jitter..jitter)
            }
        };
        return (Pose::new(p[0], p[1], 0.0).turned(yaw), situation);
    }
    // Fall back to any free spot (tiny or crowded worlds).
    for _ in 0..20000 {
        let b = world.bounds();
        let p = [rng.random_range(b.x0..b.x1), rng.random_range(b.y0..b.y1)];
        if world.is_free(p, MIN_CLEARANCE_M) {
            return (
                Pose::new(p[0], p[1], rng.random_range(-180.0..180.0)),
                "random",
            );
        }
    }
    (
        Pose::new(
            world.rooms[0].rect.x0 + 0.5,
            world.rooms[0].rect.y0 + 0.5,
            0.0,
        ),
        "fallback",
    )
}

/// Camera parameters stored with each sample.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CameraRecord {
    pub width: u32,
    pub height: u32,
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
    pub baseline_m: f64,
    pub height_m: f64,
    pub pitch_deg: f64,
    /// Vertical misalignment of the right image, pixels.
    pub misalign_px: f32,
}

impl CameraRecord {
    pub fn new(rig: &Rig, misalign_px: f32) -> Self {
        CameraRecord {
            width: rig.width,
            height: rig.height,
            fx: rig.intrinsics.fx,
            fy: rig.intrinsics.fy,
            cx: rig.intrinsics.cx,
            cy: rig.intrinsics.cy,
            baseline_m: rig.baseline_m,
            height_m: rig.height_m,
            pitch_deg: rig.pitch_deg,
            misalign_px,
        }
    }
}

/// One line of `labels.jsonl`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SampleRecord {
    /// Sample number (the `NNNN` of its files).
    pub id: u64,
    pub label: Label,
    /// Free distance per heading of [`crate::nav::HEADINGS_DEG`], metres.
    pub f: FreeSpace,
    /// The free distances the left camera can show ([`World::free_space_shown`]): obstacles
    /// wholly outside the view left out. Absent in data sets written before stop 20.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub f_shown: Option<FreeSpace>,
    /// Whether `f_shown` gives the same label as `f`: the label is decided by what the camera
    /// can see. Absent in data sets written before stop 20.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub in_view: Option<bool>,
    pub pose: Pose,
    pub world_seed: u64,
    /// How the pose was drawn (random, axis, facing, close).
    pub situation: String,
    pub camera: CameraRecord,
    /// JPEG quality the images went through, if any.
    pub jpeg_quality: Option<u8>,
    /// Files relative to the dataset directory.
    pub left: String,
    pub right: String,
    pub floor: String,
    pub disparity: String,
}

/// Settings of a dataset run.
#[derive(Clone, Debug)]
pub struct DatasetConfig {
    pub n: u64,
    pub seed: u64,
    pub balance: bool,
    pub rig: Rig,
    /// Samples drawn from each world.
    pub per_world: u64,
    pub threads: usize,
    pub world: WorldConfig,
    /// `false`: no camera effects (for exact comparisons).
    pub camera_effects: bool,
    /// Keep only samples whose label the camera can see (`in_view`); the others are drawn and
    /// dropped, like the surplus of a balanced run, so the kept ones are the same renders an
    /// unfiltered run with the same seed makes.
    pub in_view_only: bool,
}

impl DatasetConfig {
    pub fn new(n: u64, seed: u64) -> Self {
        DatasetConfig {
            n,
            seed,
            balance: false,
            rig: Rig::default(),
            per_world: 8,
            threads: std::thread::available_parallelism()
                .map_or(1, |n| n.get())
                .min(4),
            world: WorldConfig::default(),
            camera_effects: true,
            in_view_only: false,
        }
    }
}

/// What a run wrote.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct DatasetSummary {
    pub samples: u64,
    pub counts: [u64; 4],
    pub candidates: u64,
    pub worlds: u64,
}

/// A rendered candidate, encoded and ready to write.
struct Candidate {
    label: Label,
    free: FreeSpace,
    free_shown: FreeSpace,
    pose: Pose,
    world_seed: u64,
    situation: &'static str,
    misalign_px: f32,
    jpeg_quality: Option<u8>,
    left_png: Vec<u8>,
    right_png: Vec<u8>,
    floor_png: Vec<u8>,
    disp_pfm: Vec<u8>,
}

impl Candidate {
    /// Whether the label follows from what the camera can show.
    fn in_view(&self) -> bool {
        label_from_free(&self.free_shown) == self.label
    }
}

/// Renders candidate `k` of world `w` (deterministic in `(seed, w, k)`).
fn render_candidate(
    cfg: &DatasetConfig,
    world: &World,
    c: u64,
    renderer: &mut Renderer,
    frame: &mut StereoFrame,
    gt: &mut GroundTruth,
) -> Result<Candidate, String> {
    let mut rng = Pcg64Mcg::seed_from_u64(mix_seed(cfg.seed ^ 0x5a4d_504c, c));
    let (pose, situation) = sample_pose(world, &mut rng);
    let app = if cfg.camera_effects {
        Appearance::random(&mut rng)
    } else {
        Appearance::clean()
    };
    renderer.render(world, &pose, &app, frame, gt);
    let mut left_png = Vec::new();
    let mut right_png = Vec::new();
    let mut floor_png = Vec::new();
    encode_png_fast(frame.left.as_bytes(), &frame.left, 3, &mut left_png)?;
    encode_png_fast(frame.right.as_bytes(), &frame.right, 3, &mut right_png)?;
    encode_gray_png(&gt.floor, &mut floor_png)?;
    Ok(Candidate {
        label: gt.label.expect("renderer sets the label"),
        free: gt.free,
        free_shown: world.free_space_shown(&pose, &cfg.rig),
        pose,
        world_seed: world.seed,
        situation,
        misalign_px: app.misalign_px,
        jpeg_quality: app.jpeg_quality,
        left_png,
        right_png,
        floor_png,
        disp_pfm: pfm_bytes(&gt.disparity),
    })
}

fn encode_png_fast(bytes: &[u8], img: &Rgb, _ch: usize, out: &mut Vec<u8>) -> Result<(), String> {
    use image::ImageEncoder;
    use image::codecs::png::{CompressionType, FilterType, PngEncoder};
    out.clear();
    PngEncoder::new_with_quality(&mut *out, CompressionType::Fast, FilterType::Sub)
        .write_image(
            bytes,
            img.width() as u32,
            img.height() as u32,
            image::ExtendedColorType::Rgb8,
        )
        .map_err(|e| e.to_string())
}

fn encode_gray_png(img: &Gray, out: &mut Vec<u8>) -> Result<(), String> {
    use image::ImageEncoder;
    use image::codecs::png::{CompressionType, FilterType, PngEncoder};
    out.clear();
    PngEncoder::new_with_quality(&mut *out, CompressionType::Default, FilterType::Sub)
        .write_image(
            img.data(),
            img.width() as u32,
            img.height() as u32,
            image::ExtendedColorType::L8,
        )
        .map_err(|e| e.to_string())
}

/// The bytes [`crate::imageio::write_pfm`] writes.
fn pfm_bytes(map: &FloatMap) -> Vec<u8> {
    let mut buf = Vec::with_capacity(32 + map.data().len() * 4);
    write!(buf, "Pf\n{} {}\n-1.0\n", map.width(), map.height()).expect("write to Vec");
    for y in (0..map.height()).rev() {
        for v in map.row(y) {
            buf.extend_from_slice(&v.to_le_bytes());
        }
    }
    buf
}

/// The world of dataset world index `w`.
pub fn dataset_world(cfg: &DatasetConfig, w: u64) -> World {
    World::generate_with(mix_seed(cfg.seed, w), &cfg.world)
}

/// Writes a dataset to `out`, calling `progress(samples_written)` as it goes.
pub fn generate_dataset(
    out: &Path,
    cfg: &DatasetConfig,
    progress: &(dyn Fn(u64) + Sync),
) -> Result<DatasetSummary, SimError> {
    if cfg.n == 0 {
        return Err(SimError::Config("--n must be at least 1".into()));
    }
    if cfg.per_world == 0 {
        return Err(SimError::Config(
            "samples per world must be at least 1".into(),
        ));
    }
    let io = |p: &Path| {
        let p = p.to_owned();
        move |source| SimError::Io { path: p, source }
    };
    // A class folder must start empty: samples of an earlier run would stay beside the new
    // ones, some under another label (stop 18 trained on such a mix by accident).
    for l in Label::ALL {
        let d = out.join(l.name());
        let occupied = std::fs::read_dir(&d).is_ok_and(|mut e| e.next().is_some());
        if occupied {
            return Err(SimError::Config(format!(
                "{} already holds files: write a data set into a new --out directory (or remove \
                 the old one), or earlier samples stay beside the new ones",
                d.display()
            )));
        }
    }
    for l in Label::ALL {
        let d = out.join(l.name());
        std::fs::create_dir_all(&d).map_err(io(&d))?;
    }
    let labels_path = out.join("labels.jsonl");
    let mut labels =
        std::io::BufWriter::new(std::fs::File::create(&labels_path).map_err(io(&labels_path))?);

    let quota: [u64; 4] = std::array::from_fn(|i| cfg.n / 4 + u64::from((i as u64) < cfg.n % 4));
    // Give up balancing if a class is this rare.
    let max_candidates = cfg.n.saturating_mul(60).max(400);
    let next_world = Arc::new(AtomicU64::new(0));
    let stop = Arc::new(AtomicBool::new(false));
    let (tx, rx) = std::sync::mpsc::sync_channel::<(u64, Result<Candidate, String>)>(
        cfg.per_world as usize * 3,
    );
    let mut summary = DatasetSummary {
        samples: 0,
        counts: [0; 4],
        candidates: 0,
        worlds: 0,
    };
    let result = std::thread::scope(|scope| -> Result<(), SimError> {
        for _ in 0..cfg.threads.max(1) {
            let tx = tx.clone();
            let next_world = next_world.clone();
            let stop = stop.clone();
            scope.spawn(move || {
                let mut renderer = Renderer::new(&cfg.rig);
                // One renderer per worker already keeps the cores busy.
                renderer.parallel_eyes = cfg.threads <= 1;
                let mut frame = StereoFrame::default();
                let mut gt = GroundTruth::default();
                while !stop.load(Ordering::Relaxed) {
                    let w = next_world.fetch_add(1, Ordering::Relaxed);
                    if w.saturating_mul(cfg.per_world) >= max_candidates {
                        break;
                    }
                    let world = dataset_world(cfg, w);
                    for k in 0..cfg.per_world {
                        if stop.load(Ordering::Relaxed) {
                            return;
                        }
                        let c = w * cfg.per_world + k;
                        let cand =
                            render_candidate(cfg, &world, c, &mut renderer, &mut frame, &mut gt);
                        if tx.send((c, cand)).is_err() {
                            return;
                        }
                    }
                }
            });
        }
        drop(tx);
        let mut pending: BTreeMap<u64, Result<Candidate, String>> = BTreeMap::new();
        let mut next_c = 0u64;
        let mut worlds_seen = std::collections::BTreeSet::new();
        let res = (|| {
            for (c, cand) in rx.iter() {
                pending.insert(c, cand);
                while let Some(cand) = pending.remove(&next_c) {
                    next_c += 1;
                    summary.candidates = next_c;
                    let cand = cand.map_err(|reason| SimError::Encode {
                        path: out.to_owned(),
                        reason,
                    })?;
                    let li = cand.label.index();
                    if cfg.balance && summary.counts[li] >= quota[li] {
                        continue;
                    }
                    if cfg.in_view_only && !cand.in_view() {
                        continue;
                    }
                    worlds_seen.insert(cand.world_seed);
                    let rec = write_sample(out, cfg, summary.samples, &cand)?;
                    let mut line = serde_json::to_vec(&rec).expect("records serialise");
                    line.push(b'\n');
                    labels.write_all(&line).map_err(io(&labels_path))?;
                    summary.counts[li] += 1;
                    summary.samples += 1;
                    progress(summary.samples);
                    if summary.samples >= cfg.n {
                        return Ok(());
                    }
                }
            }
            Ok(())
        })();
        stop.store(true, Ordering::Relaxed);
        // Unblock workers waiting to send.
        drop(rx);
        summary.worlds = worlds_seen.len() as u64;
        res
    });
    result?;
    labels.flush().map_err(io(&labels_path))?;
    if summary.samples < cfg.n {
        return Err(SimError::Unbalanced {
            candidates: summary.candidates,
            counts: summary.counts,
            quota: quota[0],
        });
    }
    Ok(summary)
}

fn write_sample(
    out: &Path,
    cfg: &DatasetConfig,
    id: u64,
    c: &Candidate,
) -> Result<SampleRecord, SimError> {
    let dir = c.label.name();
    let stem = format!("{dir}/{id:04}");
    let rec = SampleRecord {
        id,
        label: c.label,
        f: c.free,
        f_shown: Some(c.free_shown),
        in_view: Some(c.in_view()),
        pose: c.pose,
        world_seed: c.world_seed,
        situation: c.situation.to_string(),
        camera: CameraRecord::new(&cfg.rig, c.misalign_px),
        jpeg_quality: c.jpeg_quality,
        left: format!("{stem}.left.png"),
        right: format!("{stem}.right.png"),
        floor: format!("{stem}.floor.png"),
        disparity: format!("{stem}.disp.pfm"),
    };
    for (rel, bytes) in [
        (&rec.left, &c.left_png),
        (&rec.right, &c.right_png),
        (&rec.floor, &c.floor_png),
        (&rec.disparity, &c.disp_pfm),
    ] {
        let p: PathBuf = out.join(rel);
        std::fs::write(&p, bytes).map_err(|source| SimError::Io { path: p, source })?;
    }
    Ok(rec)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn small() -> DatasetConfig {
        let mut cfg = DatasetConfig::new(12, 11);
        cfg.world = WorldConfig {
            floor_res: 128,
            wall_res: 128,
            object_res: 32,
            clutter: 1.0,
        };
        cfg.per_world = 4;
        cfg
    }

    #[test]
    fn poses_stand_on_free_floor_and_cover_all_classes() {
        let cfg = small();
        let mut counts = [0usize; 4];
        for w in 0..12 {
            let world = dataset_world(&cfg, w);
            let mut rng = Pcg64Mcg::seed_from_u64(w);
            for _ in 0..25 {
                let (pose, _) = sample_pose(&world, &mut rng);
                assert!(world.clearance([pose.x, pose.y]) > PEPPER_FOOTPRINT_M / 2.0);
                assert!(world.grid.room_at(pose.x, pose.y).is_some());
                counts[label_from_free(&world.free_space(&pose)).index()] += 1;
            }
        }
        // 300 poses: every class should be well represented (no class under 8 %).
        for (l, &n) in Label::ALL.iter().zip(&counts) {
            assert!(n >= 24, "{l}: {counts:?}");
        }
    }

    #[test]
    fn in_view_only_keeps_the_in_view_samples_of_the_unfiltered_run() {
        let mut cfg = small();
        cfg.n = 40;
        let read = |dir: &Path| -> Vec<SampleRecord> {
            std::fs::read_to_string(dir.join("labels.jsonl"))
                .unwrap()
                .lines()
                .map(|l| serde_json::from_str(l).unwrap())
                .collect()
        };
        let all_dir = tempfile::tempdir().unwrap();
        generate_dataset(all_dir.path(), &cfg, &|_| {}).unwrap();
        let all = read(all_dir.path());
        // Close-up poses beside furniture: some labels are decided out of view.
        assert!(
            all.iter().any(|r| r.in_view == Some(false)),
            "no out-of-view sample in 40"
        );
        let kept: Vec<_> = all.iter().filter(|r| r.in_view == Some(true)).collect();
        cfg.n = kept.len() as u64;
        cfg.in_view_only = true;
        let dir = tempfile::tempdir().unwrap();
        generate_dataset(dir.path(), &cfg, &|_| {}).unwrap();
        let filtered = read(dir.path());
        assert_eq!(filtered.len(), kept.len());
        for (a, b) in filtered.iter().zip(kept) {
            assert_eq!((a.pose, a.f, a.label), (b.pose, b.f, b.label));
            assert_eq!(a.in_view, Some(true));
        }
    }

    #[test]
    fn dataset_is_balanced_labelled_and_thread_independent() {
        let dir = tempfile::tempdir().unwrap();
        let mut cfg = small();
        cfg.balance = true;
        cfg.threads = 2;
        let s = generate_dataset(dir.path(), &cfg, &|_| {}).unwrap();
        assert_eq!(s.counts, [3, 3, 3, 3]);
        let text = std::fs::read_to_string(dir.path().join("labels.jsonl")).unwrap();
        let recs: Vec<SampleRecord> = text
            .lines()
            .map(|l| serde_json::from_str(l).unwrap())
            .collect();
        assert_eq!(recs.len(), 12);
        for r in &recs {
            assert_eq!(r.label, label_from_free(&r.f), "id {}", r.id);
            assert!(r.left.starts_with(r.label.name()));
            for f in [&r.left, &r.right, &r.floor, &r.disparity] {
                assert!(dir.path().join(f).exists(), "{f}");
            }
            // The stored f is the world's free space at the stored pose.
            let w = World::generate_with(r.world_seed, &cfg.world);
            assert_eq!(w.free_space(&r.pose), r.f);
            let shown = w.free_space_shown(&r.pose, &cfg.rig);
            assert_eq!(r.f_shown, Some(shown));
            assert_eq!(r.in_view, Some(label_from_free(&shown) == r.label));
        }
        // One thread gives byte-identical output.
        let dir1 = tempfile::tempdir().unwrap();
        cfg.threads = 1;
        generate_dataset(dir1.path(), &cfg, &|_| {}).unwrap();
        let text1 = std::fs::read_to_string(dir1.path().join("labels.jsonl")).unwrap();
        assert_eq!(text, text1);
        let a = std::fs::read(dir.path().join(&recs[5].left)).unwrap();
        let b = std::fs::read(dir1.path().join(&recs[5].left)).unwrap();
        assert_eq!(a, b);
    }
}
