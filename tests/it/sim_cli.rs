//! Whole-binary tests of `navcam sim`: datasets, sessions, closed-loop driving.

use navcam::nav::{Label, label_from_free};
use navcam::session::{Pace, ReplaySource, SessionReader};
use navcam::sim::dataset::SampleRecord;
use navcam::source::{FrameSource, StereoFrame};
use std::path::Path;

use crate::common;

fn navcam(args: &[&str]) -> std::process::Output {
    common::navcam().args(args).output().expect("run navcam")
}

fn ok(args: &[&str]) -> String {
    let out = navcam(args);
    assert!(
        out.status.success(),
        "navcam {args:?} failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout).unwrap()
}

fn dataset(dir: &Path, seed: &str) -> Vec<SampleRecord> {
    let d = dir.to_str().unwrap();
    ok(&[
        "sim",
        "dataset",
        "--out",
        d,
        "--n",
        "8",
        "--seed",
        seed,
        "--balance",
        "--size",
        "160x120",
        "--per-world",
        "2",
    ]);
    std::fs::read_to_string(dir.join("labels.jsonl"))
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect()
}

#[test]
fn dataset_writes_balanced_labelled_samples() {
    let tmp = tempfile::tempdir().unwrap();
    let recs = dataset(tmp.path(), "3");
    assert_eq!(recs.len(), 8);
    for l in Label::ALL {
        assert_eq!(recs.iter().filter(|r| r.label == l).count(), 2, "{l}");
    }
    for (i, r) in recs.iter().enumerate() {
        assert_eq!(r.id, i as u64);
        assert_eq!(r.label, label_from_free(&r.f));
        assert_eq!(r.left, format!("{}/{:04}.left.png", r.label, r.id));
        assert_eq!((r.camera.width, r.camera.height), (160, 120));
        let left = navcam::imageio::read_rgb(&tmp.path().join(&r.left)).unwrap();
        assert_eq!(left.size(), (160, 120));
        let floor = navcam::imageio::read_gray(&tmp.path().join(&r.floor)).unwrap();
        assert!(floor.data().iter().all(|&v| v == 0 || v == 255));
        let disp = navcam::imageio::read_pfm(&tmp.path().join(&r.disparity)).unwrap();
        assert_eq!(disp.size(), (160, 120));
        // The floor mask's pixels have the floor plane's disparity.
        let rig = navcam::rig::Rig::default().scaled_to(160, 120);
        for v in 0..120 {
            for u in 0..160 {
                if floor.get(u, v) == 255 {
                    let want = rig.floor_disparity(v as f64) as f32;
                    assert!((disp.get(u, v) - want).abs() < 1e-3 * want.max(1.0));
                }
            }
        }
    }
}

#[test]
fn dataset_is_deterministic_by_seed() {
    let (a, b, c) = (
        tempfile::tempdir().unwrap(),
        tempfile::tempdir().unwrap(),
        tempfile::tempdir().unwrap(),
    );
    let ra = dataset(a.path(), "9");
    let rb = dataset(b.path(), "9");
    let rc = dataset(c.path(), "10");
    assert_eq!(ra, rb);
    assert_ne!(ra, rc);
    let bytes = |d: &Path, r: &SampleRecord| std::fs::read(d.join(&r.right)).unwrap();
    assert_eq!(bytes(a.path(), &ra[3]), bytes(b.path(), &rb[3]));
}

#[test]
fn session_walk_replays() {
    let tmp = tempfile::tempdir().unwrap();
    let d = tmp.path().join("walk");
    ok(&[
        "sim",
        "session",
        "--out",
        d.to_str().unwrap(),
        "--frames",
        "5",
        "--seed",
        "4",
        "--size",
        "160x120",
    ]);
    let r = SessionReader::open(&d).unwrap();
    assert!(r.issues().is_empty());
    assert_eq!(r.frames().len(), 5);
    assert_eq!(r.meta().rig.width, 160);
    for (i, rec) in r.frames().iter().enumerate() {
        let t = rec.truth.as_ref().unwrap();
        assert_eq!(rec.label, Some(label_from_free(&t.free_m.unwrap())));
        assert_eq!(r.disparity(i).unwrap().unwrap().size(), (160, 120));
    }
    let clock = std::sync::Arc::new(navcam::clock::ManualClock::new());
    let mut src = ReplaySource::new(r, Pace::Fast, clock);
    let mut f = StereoFrame::default();
    let mut n = 0;
    while src.next_into(&mut f).unwrap() {
        assert_eq!(f.left.size(), (160, 120));
        assert!(!f.left_encoded.is_empty());
        n += 1;
    }
    assert_eq!(n, 5);
    // A second session into the same directory is refused with a clear message.
    let out = navcam(&[
        "sim",
        "session",
        "--out",
        d.to_str().unwrap(),
        "--frames",
        "1",
        "--size",
        "160x120",
    ]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("already exists"));
}

#[test]
fn drive_reports_totals_as_a_json_line() {
    let run = |policy: &str| {
        let out = ok(&[
            "sim", "drive", "--worlds", "2", "--seed", "1", "--policy", policy, "--moves", "25",
            "--size", "80x60",
        ]);
        let lines: Vec<&str> = out.lines().collect();
        assert_eq!(lines.len(), 4, "{out}");
        assert!(lines[0].starts_with("world 0:") && lines[1].starts_with("world 1:"));
        assert!(lines[2].starts_with("total (2 worlds)"));
        let v: serde_json::Value = serde_json::from_str(lines[3]).unwrap();
        (
            v["distance_m"].as_f64().unwrap(),
            v["collisions"].as_u64().unwrap(),
            v["mean_distance_between_collisions_m"].as_f64().unwrap(),
            v["moves"].as_u64().unwrap(),
        )
    };
    let (d, c, m, n) = run("oracle");
    assert_eq!(n, 50);
    assert_eq!(c, 0, "the oracle never collides");
    assert!(d > 3.0 && (m - d).abs() < 1e-9);
    let (d, c, m, _) = run("random");
    assert!(c > 0);
    assert!((m - d / c as f64).abs() < 1e-6);
}

#[test]
fn drive_puts_intruders_under_the_view_and_counts_the_collisions_with_them() {
    let run = |intruders: &str| {
        let out = ok(&[
            "sim",
            "drive",
            "--worlds",
            "2",
            "--seed",
            "1",
            "--policy",
            "random",
            "--moves",
            "25",
            "--size",
            "80x60",
            "--intruders",
            intruders,
        ]);
        let lines: Vec<&str> = out.lines().collect();
        let v: serde_json::Value = serde_json::from_str(lines[3]).unwrap();
        (lines[2].to_string(), v)
    };
    // After every move: a random walk of 0.4 m steps runs into some of them.
    let (total, v) = run("1");
    let placed = v["intruders"].as_u64().unwrap();
    let hit = v["intruder_collisions"].as_u64().unwrap();
    assert!(placed >= 4, "{v}");
    assert!(hit > 0 && hit <= v["collisions"].as_u64().unwrap(), "{v}");
    assert!(total.contains(&format!("intruders {placed} (collisions with them {hit})")));
    // None: the summary says nothing of them and the JSON counts zero.
    let (total, v) = run("0");
    assert!(!total.contains("intruders"), "{total}");
    assert_eq!(v["intruders"], 0);
    let out = navcam(&["sim", "drive", "--intruders", "1.5"]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("not a chance"));
}

#[test]
fn bad_arguments_are_reported() {
    let out = navcam(&[
        "sim", "dataset", "--out", "/tmp/x", "--n", "4", "--size", "10x10",
    ]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("out of range"));
    let tmp = tempfile::tempdir().unwrap();
    let out = navcam(&[
        "sim",
        "dataset",
        "--out",
        tmp.path().to_str().unwrap(),
        "--n",
        "0",
    ]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("at least 1"));
    // A second data set into the same directory is refused (old samples would stay beside
    // the new ones), and the first one's files are left as they were.
    let recs = dataset(tmp.path(), "3");
    let labels = std::fs::read_to_string(tmp.path().join("labels.jsonl")).unwrap();
    let out = navcam(&[
        "sim",
        "dataset",
        "--out",
        tmp.path().to_str().unwrap(),
        "--n",
        "8",
        "--size",
        "160x120",
    ]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("already holds files"), "{err}");
    assert_eq!(
        std::fs::read_to_string(tmp.path().join("labels.jsonl")).unwrap(),
        labels
    );
    assert!(tmp.path().join(&recs[0].left).exists());
}

#[test]
fn session_walks_differ_within_one_world() {
    let tmp = tempfile::tempdir().unwrap();
    let base = tmp.path();
    let mut firsts = Vec::new();
    let mut descriptions = Vec::new();
    for walk in ["0", "1", "2"] {
        let out = base.join(walk);
        let o = out.to_str().unwrap();
        navcam(&[
            "sim", "session", "--out", o, "--frames", "1", "--seed", "7", "--walk", walk,
        ]);
        let r = SessionReader::open(&out).unwrap();
        firsts.push(r.frames()[0].truth.as_ref().unwrap().pose.unwrap());
        descriptions.push(r.meta().description.clone());
    }
    // Same world (its description up to the walk number), different start poses.
    let world = |d: &str| d.split(", walk").next().unwrap().to_string();
    assert_eq!(world(&descriptions[0]), world(&descriptions[1]));
    assert_eq!(world(&descriptions[0]), world(&descriptions[2]));
    assert!(descriptions[1].ends_with(", walk 1"));
    for (i, a) in firsts.iter().enumerate() {
        for b in &firsts[i + 1..] {
            assert!((a.x - b.x).abs() + (a.y - b.y).abs() > 1e-6, "{firsts:?}");
        }
    }
}
