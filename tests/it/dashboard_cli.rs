//! Whole-binary tests of `--dashboard`: a Stop from the dashboard reaches the simulated robot
//! of `navcam demo` (and holds the replay until Resume); `navcam capture --labels web` takes
//! its labels from the page's endpoints.

use crate::common;

use common::navcam;
use serde_json::Value;
use std::io::{BufRead, BufReader, Read, Write};
use std::net::{SocketAddr, TcpStream};
use std::process::{Child, Stdio};
use std::time::Duration;

const TOKEN: &str = "whole-binary-token";

fn config(dir: &std::path::Path) -> std::path::PathBuf {
    let p = dir.join("navcam.toml");
    std::fs::write(&p, format!("[dashboard]\ntoken = \"{TOKEN}\"\n")).unwrap();
    p
}

/// Reads the child's stderr until it names the dashboard's address; keeps draining the rest
/// on a thread (so the child never blocks on a full pipe).
fn dashboard_addr(child: &mut Child) -> SocketAddr {
    let mut err = BufReader::new(child.stderr.take().unwrap());
    let mut line = String::new();
    loop {
        line.clear();
        assert!(err.read_line(&mut line).unwrap() > 0, "no dashboard line");
        if let Some(rest) = line.trim().strip_prefix("navcam: dashboard on http://") {
            let addr = rest.trim_end_matches('/').parse().unwrap();
            std::thread::spawn(move || std::io::copy(&mut err, &mut std::io::sink()));
            return addr;
        }
    }
}

fn http(addr: SocketAddr, method: &str, path: &str, token: Option<&str>) -> (u16, Value) {
    let mut s = TcpStream::connect(addr).unwrap();
    s.set_read_timeout(Some(Duration::from_secs(30))).unwrap();
    let th = token.map_or(String::new(), |t| format!("X-Navcam-Token: {t}\r\n"));
    write!(
        s,
        "{method} {path} HTTP/1.1\r\nHost: x\r\n{th}Content-Length: 0\r\n\r\n"
    )
    .unwrap();
    let mut all = String::new();
    s.read_to_string(&mut all).unwrap();
    let (head, body) = all.split_once("\r\n\r\n").unwrap();
    (
        head[9..12].parse().unwrap(),
        serde_json::from_str(body).unwrap(),
    )
}

fn status(addr: SocketAddr) -> Value {
    http(addr, "GET", "/status.json", None).1
}

fn final_json(child: Child) -> Value {
    let out = child.wait_with_output().unwrap();
    assert!(out.status.success(), "{:?}", out.status);
    let stdout = String::from_utf8(out.stdout).unwrap();
    serde_json::from_str(stdout.lines().last().unwrap()).unwrap()
}

#[test]
fn a_stop_from_the_dashboard_reaches_the_demo_robot_and_holds_until_resume() {
    let tmp = tempfile::tempdir().unwrap();
    let cfg = config(tmp.path());
    let mut child = navcam()
        .args([
            "demo",
            "--quiet",
            "--speed",
            "2",
            "--dashboard",
            "127.0.0.1:0",
        ])
        .arg("--config")
        .arg(&cfg)
        .arg("--out")
        .arg(tmp.path().join("demo"))
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let addr = dashboard_addr(&mut child);
    // Wait for the agent to be under way, then stop it from the dashboard.
    while status(addr)["agent"]["frame_seq"].as_u64().unwrap_or(0) < 2 {
        std::thread::sleep(Duration::from_millis(20));
    }
    let (code, _) = http(addr, "POST", "/stop", Some("not-the-token"));
    assert_eq!(code, 401);
    let (code, v) = http(addr, "POST", "/stop", Some(TOKEN));
    assert_eq!(code, 200, "{v}");
    // The simulated Pepper executes a Stop, and the agent holds.
    let held = loop {
        let s = status(addr);
        if s["agent"]["paused"] == true && s["extra"]["sim_robot"]["last"] == "stopped" {
            break s;
        }
        std::thread::sleep(Duration::from_millis(20));
    };
    std::thread::sleep(Duration::from_millis(600));
    let later = status(addr);
    assert_eq!(
        later["extra"]["sim_robot"]["moves"], held["extra"]["sim_robot"]["moves"],
        "the robot moved while stopped"
    );
    assert_eq!(later["agent"]["frame_seq"], held["agent"]["frame_seq"]);
    assert_eq!(later["extra"]["sim_robot"]["last"], "stopped");
    // Resume: the walk goes on to the end of the recording.
    let (code, _) = http(addr, "POST", "/resume", Some(TOKEN));
    assert_eq!(code, 200);
    let j = final_json(child);
    assert_eq!(j["operator_stops"], 1, "{j}");
    assert_eq!(j["operator_resumes"], 1, "{j}");
    assert_eq!(j["frames"], 40, "{j}");
    assert!(j["robot_stops"].as_u64().unwrap() >= 1, "{j}");
    assert!(
        j["robot_moves"].as_u64().unwrap() > held["extra"]["sim_robot"]["moves"].as_u64().unwrap(),
        "no move after resume: {j}"
    );
}

#[test]
fn capture_takes_labels_from_the_dashboard() {
    let tmp = tempfile::tempdir().unwrap();
    let cfg = config(tmp.path());
    let out = tmp.path().join("session");
    // Without the dashboard, web labels are refused with a clear message.
    let o = navcam()
        .args([
            "capture", "--source", "sim", "--frames", "2", "--labels", "web",
        ])
        .arg("--out")
        .arg(tmp.path().join("x"))
        .output()
        .unwrap();
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("--dashboard"));

    let mut child = navcam()
        .args([
            "capture", "--source", "sim", "--fps", "10", "--frames", "25",
        ])
        .args(["--labels", "web", "--dashboard", "127.0.0.1:0"])
        .arg("--config")
        .arg(&cfg)
        .arg("--out")
        .arg(&out)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let addr = dashboard_addr(&mut child);
    let (code, v) = http(addr, "POST", "/label/left", Some(TOKEN));
    assert_eq!(code, 200, "{v}");
    // The recorder took it: pairs are now recorded with that label.
    loop {
        let s = status(addr);
        assert_eq!(s["mode"], "capture");
        if s["capture"]["last_label"] == "Left" && s["capture"]["recording"] == true {
            break;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    let j = final_json(child);
    assert!(j["labelled"]["Left"].as_u64().unwrap() > 0, "{j}");
    assert_eq!(j["written"], 25, "{j}");
}
