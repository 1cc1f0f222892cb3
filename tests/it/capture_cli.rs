//! Whole-binary tests of `navcam capture`, `navcam dataset export` and `navcam doctor`:
//! a capture killed with SIGKILL mid-write leaves a session that reads and exports; a full
//! disk (`/dev/full`) stops the recording cleanly; exports from several sessions are split by
//! time blocks and balanced; the doctor reports missing cameras and a live robot link.

use crate::common;

use common::navcam;
use navcam::session::SessionReader;
use serde_json::Value;
use std::io::{BufRead, BufReader};
use std::path::Path;
use std::process::Stdio;
use std::time::{Duration, Instant};

fn lines(path: &Path) -> usize {
    std::fs::read(path)
        .map(|b| b.iter().filter(|&&c| c == b'\n').count())
        .unwrap_or(0)
}

fn export_json(dir: &Path) -> Value {
    serde_json::from_str(&std::fs::read_to_string(dir.join("export.json")).unwrap()).unwrap()
}

#[test]
fn a_capture_killed_mid_write_leaves_a_session_that_reads_and_exports() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("killed");
    let mut child = navcam()
        .args([
            "capture", "--source", "sim", "--fast", "--seed", "5", "--out",
        ])
        .arg(&dir)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let end = Instant::now() + Duration::from_secs(120);
    while lines(&dir.join("frames.jsonl")) < 25 {
        assert!(Instant::now() < end, "capture wrote too little");
        assert!(
            child.try_wait().unwrap().is_none(),
            "capture ended by itself"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    child.kill().unwrap(); // SIGKILL: no chance to flush or close
    child.wait().unwrap();
    let r = SessionReader::open(&dir).unwrap();
    assert!(r.frames().len() >= 25, "{}", r.frames().len());
    for f in r.frames() {
        assert!(image::open(r.path(&f.left)).is_ok(), "{}", f.left);
        assert!(image::open(r.path(&f.right)).is_ok(), "{}", f.right);
    }
    let out = tmp.path().join("export");
    let o = navcam()
        .args(["dataset", "export"])
        .arg(&dir)
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let m = export_json(&out);
    let pairs = m["pairs"].as_array().unwrap();
    assert_eq!(
        pairs.len(),
        r.frames().iter().filter(|f| f.label.is_some()).count()
    );
    for p in pairs {
        let d = out
            .join(p["split"].as_str().unwrap())
            .join(p["label"].as_str().unwrap());
        let name = p["name"].as_str().unwrap();
        for part in ["left.jpg", "right.jpg", "floor.png"] {
            assert!(d.join(format!("{name}.{part}")).is_file(), "{name}.{part}");
        }
    }
}

#[test]
fn a_full_disk_stops_the_capture_with_a_message_and_keeps_the_pairs_before() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("full");
    std::fs::create_dir_all(dir.join("left")).unwrap();
    // Writing the sixth left image hits a full device.
    std::os::unix::fs::symlink("/dev/full", dir.join("left/000005.jpg")).unwrap();
    let o = navcam()
        .args([
            "capture", "--source", "sim", "--fast", "--frames", "20", "--out",
        ])
        .arg(&dir)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{stderr}");
    assert!(stderr.contains("No space left on device"), "{stderr}");
    assert!(
        stderr.contains("the 5 pairs written before are kept"),
        "{stderr}"
    );
    let summary: Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(summary["written"], 5);
    let r = SessionReader::open(&dir).unwrap();
    assert_eq!(r.frames().len(), 5);
}

#[test]
fn exports_of_several_sessions_split_by_time_blocks_and_balance_classes() {
    let tmp = tempfile::tempdir().unwrap();
    let mut sessions = Vec::new();
    for seed in [3u64, 13] {
        let dir = tmp.path().join(format!("walk{seed}"));
        // Step mode: one pair per simulated move, labelled by the ground truth.
        let o = navcam()
            .args([
                "capture", "--source", "sim", "--step", "--fast", "--frames", "40",
            ])
            .args(["--seed", &seed.to_string(), "--out"])
            .arg(&dir)
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        sessions.push(dir);
    }
    let out = tmp.path().join("ds");
    let o = navcam()
        .args(["dataset", "export"])
        .args(&sessions)
        .args(["--balance", "--split", "0.75", "--block-s", "8", "--out"])
        .arg(&out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let m = export_json(&out);
    let pairs = m["pairs"].as_array().unwrap();
    assert!(!pairs.is_empty());
    // No time block is on both sides.
    let mut sides = std::collections::HashMap::new();
    for p in pairs {
        let prev = sides.insert(p["block"].as_u64().unwrap(), p["split"].clone());
        assert!(
            prev.is_none_or(|s| s == p["split"]),
            "block split across sides"
        );
    }
    // Each side holds the same number of every class it has.
    for side in ["train", "val"] {
        let counts: Vec<u64> = m[side]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_u64().unwrap())
            .filter(|&n| n > 0)
            .collect();
        assert!(
            counts.windows(2).all(|w| w[0] == w[1]),
            "{side}: {counts:?}"
        );
        // And the folders hold exactly what the manifest says.
        for (i, l) in ["Left", "Straight", "Right", "Blocked"].iter().enumerate() {
            let n = std::fs::read_dir(out.join(side).join(l))
                .unwrap()
                .filter(|e| {
                    e.as_ref()
                        .unwrap()
                        .file_name()
                        .to_string_lossy()
                        .ends_with(".left.jpg")
                })
                .count() as u64;
            assert_eq!(n, m[side][i].as_u64().unwrap(), "{side}/{l}");
        }
    }
    assert!(
        m["found"]
            .as_array()
            .unwrap()
            .iter()
            .filter(|v| v.as_u64() > Some(0))
            .count()
            >= 2
    );
    // Exporting into the same place again is refused rather than mixed.
    let o = navcam()
        .args(["dataset", "export"])
        .args(&sessions)
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("already exists"));
}

#[test]
fn doctor_fails_cleanly_without_cameras_and_models_and_checks_the_link() {
    let tmp = tempfile::tempdir().unwrap();
    let key = tmp.path().join("key");
    let file = std::fs::File::create(&key).unwrap();
    assert!(
        navcam()
            .arg("keygen")
            .stdout(file)
            .status()
            .unwrap()
            .success()
    );
    let cfg = tmp.path().join("navcam.toml");
    std::fs::write(
        &cfg,
        "[capture]\nleft = \"/dev/navcam-test-none-l\"\nright = \"/dev/navcam-test-none-r\"\n\
         [models]\nclassifier = \"/nonexistent/classifier.onnx\"\n",
    )
    .unwrap();
    let mut sim = navcam()
        .args(["robot-sim", "--listen", "127.0.0.1:0", "--key"])
        .arg(&key)
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let mut first = String::new();
    BufReader::new(sim.stdout.take().unwrap())
        .read_line(&mut first)
        .unwrap();
    let hello: Value = serde_json::from_str(&first).unwrap();
    let addr = hello["addr"].as_str().unwrap().to_string();
    let o = navcam()
        .args(["doctor", "--config"])
        .arg(&cfg)
        .args(["--to", &addr, "--key"])
        .arg(&key)
        .output()
        .unwrap();
    sim.kill().unwrap();
    sim.wait().unwrap();
    let out = String::from_utf8_lossy(&o.stdout);
    assert_eq!(
        o.status.code(),
        Some(1),
        "{out}{}",
        String::from_utf8_lossy(&o.stderr)
    );
    let line = |prefix: &str| {
        out.lines()
            .find(|l| l.starts_with(prefix))
            .unwrap_or_else(|| panic!("no line {prefix:?} in\n{out}"))
    };
    assert!(line("FAIL camera left:").contains("/dev/navcam-test-none-l not present"));
    line("FAIL camera right:");
    line("FAIL camera stream:");
    assert!(line("FAIL model classifier:").contains("/nonexistent/classifier.onnx not found"));
    assert!(line("OK   robot link:").contains("answered a heartbeat"));
    line("OK   config:");
    assert!(
        out.lines().all(|l| l.starts_with("OK")
            || l.starts_with("FAIL")
            || l.starts_with("SKIP")
            || l.contains("checks:")),
        "{out}"
    );
}
