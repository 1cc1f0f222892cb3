//! Whole-binary tests of the agent's commands on the bundled walk (`data/demo-walk`):
//! `navcam demo` (in-process simulated robot, report), `navcam run` against a separate
//! `navcam robot-sim` process over the authenticated link (with packet loss), `navcam bench`
//! (its JSON line, and no allocation per frame outside the networks), and the errors a
//! misconfigured run gives.

use crate::common;

use common::navcam;
use serde_json::Value;
use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::Stdio;

fn demo_walk() -> PathBuf {
    common::repo("data/demo-walk")
}

fn last_json(stdout: &[u8]) -> Value {
    let text = String::from_utf8_lossy(stdout);
    let line = text
        .lines()
        .rev()
        .find(|l| l.starts_with('{'))
        .unwrap_or_else(|| panic!("no JSON line in:\n{text}"));
    serde_json::from_str(line).unwrap()
}

#[test]
fn demo_drives_the_simulated_robot_and_writes_a_report() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("report");
    let o = navcam()
        .args(["demo", "--max-frames", "8", "--speed", "50", "--out"])
        .arg(&out)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "demo failed:\n{stderr}");
    let stdout = String::from_utf8_lossy(&o.stdout);
    // One line per decision with its reason, then the stage table.
    assert_eq!(
        stdout.lines().filter(|l| l.starts_with('#')).count(),
        8,
        "{stdout}"
    );
    assert!(
        stdout.contains("stereo") && stdout.contains("end to end"),
        "{stdout}"
    );
    let j = last_json(&o.stdout);
    assert_eq!(j["frames"], 8);
    // Every command the agent sent was acknowledged by the simulated robot, and the robot
    // executed the moves it was sent.
    let sent = j["moves_sent"].as_u64().unwrap();
    assert_eq!(j["no_acks"], 0);
    assert_eq!(j["robot_moves"].as_u64().unwrap(), sent);
    // Each move ended acknowledged as done or failed, or was stopped early (the exit).
    assert_eq!(
        j["moves_done"].as_u64().unwrap()
            + j["moves_failed"].as_u64().unwrap()
            + j["moves_abandoned"].as_u64().unwrap(),
        sent
    );
    assert!(
        sent + j["stops_sent"].as_u64().unwrap() >= 1,
        "nothing was sent: {j}"
    );
    // The report: a page listing every frame, one picture per frame.
    let page = std::fs::read_to_string(out.join("index.html")).unwrap();
    assert_eq!(page.matches("<img src=\"frames/").count(), 8);
    let rep: Value =
        serde_json::from_slice(&std::fs::read(out.join("report.json")).unwrap()).unwrap();
    let frames = rep["frames"].as_array().unwrap();
    assert_eq!(frames.len(), 8);
    for f in frames {
        assert!(!f["reason"].as_str().unwrap().is_empty());
        let img = navcam::imageio::read_rgb(&out.join(f["image"].as_str().unwrap())).unwrap();
        // Left view and disparity side by side over a text strip.
        assert_eq!(img.width(), 640);
        assert!(img.height() > 240);
    }
}

#[test]
fn demo_rejects_a_directory_without_a_session() {
    let dir = tempfile::tempdir().unwrap();
    let o = navcam()
        .args(["demo", "--session"])
        .arg(dir.path())
        .arg("--out")
        .arg(dir.path().join("r"))
        .output()
        .unwrap();
    assert!(!o.status.success());
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(e.contains("frames.jsonl"), "{e}");
}

fn keygen(dir: &Path) -> PathBuf {
    let path = dir.join("key");
    let file = std::fs::File::create(&path).unwrap();
    assert!(
        navcam()
            .arg("keygen")
            .stdout(file)
            .status()
            .unwrap()
            .success()
    );
    path
}

#[test]
fn run_replays_a_session_to_a_separate_robot_process_over_a_lossy_link() {
    let dir = tempfile::tempdir().unwrap();
    let key = keygen(dir.path());
    let mut sim = navcam()
        .args([
            "robot-sim",
            "--listen",
            "127.0.0.1:0",
            "--speed-factor",
            "50",
        ])
        .args(["--drop", "0.2", "--seed", "7", "--key"])
        .arg(&key)
        .stdout(Stdio::piped())
        .spawn()
        .unwrap();
    let mut lines = BufReader::new(sim.stdout.take().unwrap()).lines();
    let hello: Value = serde_json::from_str(&lines.next().unwrap().unwrap()).unwrap();
    let addr = hello["addr"].as_str().unwrap().to_string();
    let o = navcam()
        .args(["run", "--fast", "--max-frames", "10", "--source"])
        .arg(format!("replay:{}", demo_walk().display()))
        .args(["--robot", &addr, "--key"])
        .arg(&key)
        .output()
        .unwrap();
    let _ = sim.kill();
    let robot: Vec<Value> = lines
        .map_while(Result::ok)
        .filter_map(|l| serde_json::from_str(&l).ok())
        .collect();
    let _ = sim.wait();
    let stderr = String::from_utf8_lossy(&o.stderr);
    // Without models in the tree, `run` refuses to start (the robot needs its classifier);
    // with them it must have driven the robot.
    let models = common::repo("models/classifier_int8.onnx");
    if !models.exists() {
        assert!(!o.status.success());
        assert!(stderr.contains("classifier_int8.onnx"), "{stderr}");
        return;
    }
    assert!(o.status.success(), "run failed:\n{stderr}");
    let j = last_json(&o.stdout);
    assert_eq!(j["frames"], 10);
    let moves = robot.iter().filter(|v| v["kind"] == "move").count() as u64;
    // At most once per command despite 20 % loss (retransmissions), and everything acked.
    assert_eq!(
        moves,
        j["moves_sent"].as_u64().unwrap(),
        "robot log: {robot:?}"
    );
    assert_eq!(j["no_acks"], 0, "{j}");
    assert!(stderr.contains("agent running"), "{stderr}");
}

#[test]
fn run_names_a_missing_key_file() {
    let o = navcam()
        .args([
            "run",
            "--source",
            "sim",
            "--robot",
            "127.0.0.1:9",
            "--key",
            "/nonexistent/navcam.key",
        ])
        .output()
        .unwrap();
    assert!(!o.status.success());
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(e.contains("/nonexistent/navcam.key"), "{e}");
}

#[test]
fn run_rejects_an_unknown_source() {
    let o = navcam()
        .args(["run", "--source", "webcam"])
        .output()
        .unwrap();
    assert!(!o.status.success());
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(e.contains("unknown source \"webcam\""), "{e}");
}

#[test]
fn bench_ends_with_its_json_line_and_allocates_nothing_per_frame_outside_the_networks() {
    let o = navcam()
        .args(["bench", "--frames", "6", "--warmup", "2"])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let j = last_json(&o.stdout);
    for k in [
        "e2e_median_ms",
        "e2e_p99_ms",
        "fps",
        "allocs_per_frame",
        "peak_rss_mb",
        "stereo_median_ms",
        "classify_median_ms",
        "segment_median_ms",
        "rectify_median_ms",
    ] {
        assert!(j[k].is_number(), "{k} missing in {j}");
    }
    assert!(j["e2e_median_ms"].as_f64().unwrap() > 0.0);
    assert!(j["e2e_p99_ms"].as_f64().unwrap() >= j["e2e_median_ms"].as_f64().unwrap());
    assert_eq!(j["allocs_per_frame_outside_tract"], 0.0, "{j}");
    assert!(j["peak_rss_mb"].as_f64().unwrap() > 1.0);
}
