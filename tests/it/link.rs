//! Whole-binary tests of the command link: `navcam robot-sim` on a loopback port (with fault
//! injection), driven by real `navcam send` processes and by hand-made datagrams. Checks
//! exactly-once execution from the simulator's JSON log, the watchdog stop of a killed sender,
//! and that forged, replayed, reflected, truncated and stale datagrams are rejected by reason.

use crate::common;

use common::navcam;
use navcam::link::wallclock_seq_base;
use navcam::nav::MoveCmd;
use navcam::wire::{Body, Direction, Key, LinkKeys, MAX_DATAGRAM, Repr};
use serde_json::Value;
use std::collections::HashMap;
use std::io::{BufRead, BufReader};
use std::net::{SocketAddr, UdpSocket};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

/// A temporary directory with a key made by `navcam keygen > key`.
fn keyed_dir() -> (tempfile::TempDir, PathBuf, Key) {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("key");
    let file = std::fs::File::create(&path).unwrap();
    let st = navcam().arg("keygen").stdout(file).status().unwrap();
    assert!(st.success());
    let key = Key::load(&path).expect("keygen output loads (mode 600, 64 hex digits)");
    (dir, path, key)
}

/// A running `navcam robot-sim` whose JSON log lines arrive on a channel.
struct Sim {
    child: Child,
    addr: SocketAddr,
    lines: mpsc::Receiver<Value>,
    log: Vec<Value>,
}

impl Sim {
    fn start(key: &Path, extra: &[&str]) -> Sim {
        let mut child = navcam()
            .args(["robot-sim", "--listen", "127.0.0.1:0", "--key"])
            .arg(key)
            .args(extra)
            .stdout(Stdio::piped())
            .spawn()
            .unwrap();
        let stdout = child.stdout.take().unwrap();
        let (tx, rx) = mpsc::channel();
        std::thread::spawn(move || {
            for line in BufReader::new(stdout).lines() {
                let Ok(line) = line else { break };
                let v: Value = serde_json::from_str(&line).expect("every log line is JSON");
                if tx.send(v).is_err() {
                    break;
                }
            }
        });
        let hello = rx
            .recv_timeout(Duration::from_secs(20))
            .expect("robot-sim starts");
        assert_eq!(hello["kind"], "listening");
        let addr = hello["addr"].as_str().unwrap().parse().unwrap();
        Sim {
            child,
            addr,
            lines: rx,
            log: vec![hello],
        }
    }

    /// Collects log lines until `pred` holds for one of them (panics after `secs`, so a
    /// broken simulator fails the test instead of hanging it).
    fn wait_for(&mut self, secs: u64, pred: impl Fn(&Value) -> bool) -> Value {
        if let Some(v) = self.log.iter().find(|v| pred(v)) {
            return v.clone();
        }
        let end = Instant::now() + Duration::from_secs(secs);
        loop {
            let left = end.saturating_duration_since(Instant::now());
            let v = self
                .lines
                .recv_timeout(left)
                .unwrap_or_else(|_| panic!("no such log line; log so far: {:#?}", self.log));
            self.log.push(v.clone());
            if pred(&v) {
                return v;
            }
        }
    }

    /// Collects log lines until `n` of them satisfy `pred` (panics after `secs`).
    fn wait_count(&mut self, secs: u64, n: usize, pred: impl Fn(&Value) -> bool) {
        let end = Instant::now() + Duration::from_secs(secs);
        while self.count(&pred) < n {
            let left = end.saturating_duration_since(Instant::now());
            let v = self.lines.recv_timeout(left).unwrap_or_else(|_| {
                panic!("fewer than {n} such log lines; log so far: {:#?}", self.log)
            });
            self.log.push(v);
        }
    }

    /// Takes whatever lines arrived so far.
    fn drain(&mut self) {
        while let Ok(v) = self.lines.try_recv() {
            self.log.push(v);
        }
    }

    fn count(&self, pred: impl Fn(&Value) -> bool) -> usize {
        self.log.iter().filter(|v| pred(v)).count()
    }
}

impl Drop for Sim {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

fn send_cmd(addr: SocketAddr, key: &Path, what: &[&str]) -> Command {
    let mut c = navcam();
    c.args(["send", "--to", &addr.to_string(), "--key"])
        .arg(key)
        .args(what)
        .stdout(Stdio::piped());
    c
}

fn is_kind(v: &Value, kind: &str) -> bool {
    v["kind"] == kind
}

fn reject_reason(v: &Value) -> Option<&str> {
    (v["kind"] == "reject").then(|| v["reason"].as_str().unwrap())
}

#[test]
fn every_command_runs_exactly_once_on_a_lossy_link() {
    let (_dir, key, _) = keyed_dir();
    let mut sim = Sim::start(
        &key,
        &[
            "--drop",
            "0.3",
            "--dup",
            "0.2",
            "--reorder",
            "0.2",
            "--speed-factor",
            "25",
            "--seed",
            "11",
        ],
    );
    // 40 moves from 4 concurrent senders at a time (a robot runs one move at a time: `send`
    // resends a move refused as busy as a new command, which must not run twice either),
    // then 8 stops one after another.
    let moves: Vec<Vec<String>> = (0..40)
        .map(|i| match i % 3 {
            0 => vec!["forward".into(), format!("{}", 25 * i)],
            1 => vec![
                "turn".into(),
                format!("{}", [-30, -20, -10, 10, 20, 30][i % 6]),
            ],
            _ => vec!["move".into(), "-10".into(), "100".into()],
        })
        .collect();
    let mut batches: Vec<Vec<Vec<String>>> = moves.chunks(4).map(|c| c.to_vec()).collect();
    batches.extend((0..8).map(|_| vec![vec!["stop".to_string()]]));
    let mut reports = vec![];
    for batch in &batches {
        let children: Vec<Child> = batch
            .iter()
            .map(|w| {
                let w: Vec<&str> = w.iter().map(|s| s.as_str()).collect();
                send_cmd(sim.addr, &key, &w).spawn().unwrap()
            })
            .collect();
        for c in children {
            let out = c.wait_with_output().unwrap();
            let line = String::from_utf8(out.stdout).unwrap();
            let v: Value = serde_json::from_str(line.trim()).expect("send prints one JSON line");
            reports.push((out.status.code(), v));
        }
    }
    // Give late duplicates a moment to reach the simulator, then read its log.
    std::thread::sleep(Duration::from_millis(300));
    sim.drain();

    let mut executions: HashMap<(String, u64), usize> = HashMap::new();
    for v in &sim.log {
        if is_kind(v, "move") || (is_kind(v, "stop") && v["reason"] == "command") {
            let k = (
                v["session"].as_str().unwrap().to_string(),
                v["seq"].as_u64().unwrap(),
            );
            *executions.entry(k).or_default() += 1;
        }
    }
    assert!(
        executions.values().all(|&n| n == 1),
        "a command ran twice: {executions:?}"
    );
    let mut outcomes: HashMap<String, usize> = HashMap::new();
    for (code, r) in &reports {
        let outcome = r["outcome"].as_str().unwrap();
        *outcomes.entry(outcome.to_string()).or_default() += 1;
        let k = (
            r["session"].as_str().unwrap().to_string(),
            r["seq"].as_u64().unwrap(),
        );
        let n = executions.get(&k).copied().unwrap_or(0);
        match outcome {
            "done" => {
                assert_eq!(*code, Some(0));
                assert_eq!(n, 1, "reported done but not in the log: {r}");
            }
            "no_ack" | "failed" => assert!(n <= 1),
            other => panic!("unexpected outcome {other}: {r}"),
        }
    }
    let rejected = sim.count(|v| is_kind(v, "reject"));
    let duplicates = sim.count(|v| is_kind(v, "duplicate"));
    println!(
        "48 sends through --drop 0.3 --dup 0.2 --reorder 0.2: {outcomes:?}; simulator log: \
         {} executions, {duplicates} duplicates answered from the cache, {rejected} rejections",
        executions.len()
    );
    assert!(
        outcomes.get("done").copied().unwrap_or(0) >= 46,
        "{outcomes:?}"
    );
    assert!(duplicates > 0, "the fault injector duplicated nothing?");
}

#[test]
fn a_killed_sender_is_stopped_by_the_watchdog() {
    let (_dir, key, _) = keyed_dir();
    let mut sim = Sim::start(&key, &["--watchdog-ms", "500"]);
    // 1000 mm take Pepper 2.86 s; the sender dies well before that.
    let mut sender = send_cmd(sim.addr, &key, &["forward", "1000"])
        .spawn()
        .unwrap();
    let mv = sim.wait_for(20, |v| is_kind(v, "move"));
    std::thread::sleep(Duration::from_millis(300));
    sender.kill().unwrap();
    sender.wait().unwrap();
    let stop = sim.wait_for(20, |v| is_kind(v, "stop"));
    assert_eq!(stop["reason"], "watchdog");
    assert_eq!(stop["session"], mv["session"]);
    assert_eq!(stop["seq"], mv["seq"]);
    let silent = stop["silent_ms"].as_f64().unwrap();
    let ran = stop["t_ms"].as_f64().unwrap() - mv["t_ms"].as_f64().unwrap();
    println!(
        "watchdog stop {silent:.1} ms after the killed sender's last datagram, {ran:.0} ms into \
         a {:.0} ms move (shared machine)",
        mv["duration_ms"].as_f64().unwrap()
    );
    assert!(silent >= 500.0, "the watchdog fired early: {stop}");
    assert!(
        ran < mv["duration_ms"].as_f64().unwrap(),
        "the move was not cut short: {stop}"
    );
    sim.drain();
    assert_eq!(
        sim.count(|v| is_kind(v, "done")),
        0,
        "a stopped move completed"
    );
}

fn encode(keys: &LinkKeys, session: u64, seq: u64, body: Body) -> Vec<u8> {
    let mut buf = [0u8; MAX_DATAGRAM];
    let n = Repr::new(session, seq, body)
        .encode(keys, &mut buf)
        .unwrap();
    buf[..n].to_vec()
}

fn forward(mm: u16) -> Body {
    Body::Move(MoveCmd {
        turn_deg: 0,
        forward_mm: mm,
    })
}

#[test]
fn forged_replayed_reflected_and_broken_datagrams_are_rejected_by_reason() {
    let (_dir, key_path, key) = keyed_dir();
    let mut sim = Sim::start(&key_path, &["--speed-factor", "50", "--sessions", "2"]);
    let keys = LinkKeys::new(&key);
    let sock = UdpSocket::bind("127.0.0.1:0").unwrap();
    sock.set_read_timeout(Some(Duration::from_secs(5))).unwrap();
    let seq0 = wallclock_seq_base();

    // A genuine move, then the same datagram replayed: one execution, the cached Ack again.
    let genuine = encode(&keys, 0xa, seq0, forward(10));
    sock.send_to(&genuine, sim.addr).unwrap();
    sim.wait_for(10, |v| is_kind(v, "done"));
    sock.send_to(&genuine, sim.addr).unwrap();
    sim.wait_for(10, |v| is_kind(v, "duplicate"));

    // Reflect one of the robot's own datagrams back at it.
    let mut buf = [0u8; 2048];
    let (n, _) = sock.recv_from(&mut buf).unwrap();
    let reflected = buf[..n].to_vec();
    assert!(Repr::decode(&keys, Direction::RobotToAgent, &reflected).is_ok());

    let other = LinkKeys::new(&Key::from_bytes([0x55; 32]));
    let mut wrong_version = encode(&keys, 0xb, seq0 + 1, forward(10));
    wrong_version[0] = 1; // a version-1 peer
    let mut flipped = encode(&keys, 0xb, seq0 + 2, forward(10));
    flipped[5] ^= 0x01;
    let mut long = encode(&keys, 0xb, seq0 + 3, forward(10));
    long.extend_from_slice(&[0; 3]);
    let garbage: Vec<u8> = (0..40u32).map(|i| (i * 97 + 13) as u8 | 1).collect();
    let cases: Vec<(&str, Vec<u8>)> = vec![
        ("bad_mac", encode(&other, 0xb, seq0 + 4, forward(10))),
        ("bad_mac", flipped),
        ("truncated", genuine[..genuine.len() - 4].to_vec()),
        ("oversized", vec![1u8; 300]),
        ("wrong_version", wrong_version),
        ("wrong_direction", reflected),
        ("trailing_bytes", long),
        ("wrong_version", garbage),
    ];
    for (_, d) in &cases {
        sock.send_to(d, sim.addr).unwrap();
    }
    sim.wait_count(10, cases.len(), |v| reject_reason(v).is_some());
    let mut got: Vec<&str> = sim.log.iter().filter_map(reject_reason).collect();
    let mut expected: Vec<&str> = cases.iter().map(|c| c.0).collect();
    got.sort();
    expected.sort();
    assert_eq!(got, expected);

    // Two newer sessions push session 0xa out of the two-entry table; its datagrams can then
    // never be replayed (the floor rose past its numbers), while a newer process gets in.
    sock.send_to(&encode(&keys, 0xc, seq0 + 10, Body::Heartbeat), sim.addr)
        .unwrap();
    sock.send_to(&encode(&keys, 0xd, seq0 + 11, Body::Heartbeat), sim.addr)
        .unwrap();
    sim.wait_for(10, |v| {
        is_kind(v, "session") && v["evicted"] == format!("{:016x}", 0xa)
    });
    sock.send_to(&genuine, sim.addr).unwrap();
    sim.wait_for(10, |v| reject_reason(v) == Some("stale_session"));
    sock.send_to(&encode(&keys, 0xe, seq0 + 20, forward(10)), sim.addr)
        .unwrap();
    sim.wait_for(10, |v| {
        is_kind(v, "move") && v["session"] == format!("{:016x}", 0xe)
    });
    assert_eq!(sim.count(|v| is_kind(v, "move")), 2);
}

#[test]
fn a_restarted_robot_does_not_accept_old_datagrams() {
    let (dir, key_path, key) = keyed_dir();
    let keys = LinkKeys::new(&key);
    let sock = UdpSocket::bind("127.0.0.1:0").unwrap();
    let state = dir.path().join("floor");
    let state_arg = state.to_str().unwrap();
    let seq0 = wallclock_seq_base();
    let recorded = encode(&keys, 0x77, seq0, forward(10));
    {
        let mut sim = Sim::start(&key_path, &["--speed-factor", "50", "--state", state_arg]);
        sock.send_to(&recorded, sim.addr).unwrap();
        sim.wait_for(10, |v| is_kind(v, "done"));
    }
    // Restarted with its state file: the recorded datagram is refused, a new session works.
    let mut sim = Sim::start(&key_path, &["--speed-factor", "50", "--state", state_arg]);
    assert_eq!(sim.log[0]["floor"].as_u64(), Some(seq0));
    sock.send_to(&recorded, sim.addr).unwrap();
    sim.wait_for(10, |v| reject_reason(v) == Some("stale_session"));
    let out = send_cmd(sim.addr, &key_path, &["turn", "10"])
        .output()
        .unwrap();
    let r: Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(r["outcome"], "done", "{r}");
    drop(sim);

    // Without a state file the floor comes from the robot's clock at start.
    let mut sim = Sim::start(&key_path, &["--speed-factor", "50", "--clock-skew-ms", "0"]);
    sock.send_to(&recorded, sim.addr).unwrap();
    sim.wait_for(10, |v| reject_reason(v) == Some("stale_session"));
}

#[test]
fn send_reports_no_ack_when_nobody_answers_and_refuses_bad_input() {
    let (_dir, key, _) = keyed_dir();
    // A bound socket that never answers.
    let silent = UdpSocket::bind("127.0.0.1:0").unwrap();
    let out = send_cmd(
        silent.local_addr().unwrap(),
        &key,
        &["--retries", "3", "--rto-ms", "10", "stop"],
    )
    .output()
    .unwrap();
    let r: Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(r["outcome"], "no_ack");
    assert_eq!(r["retries"], 3);
    assert_eq!(out.status.code(), Some(4));
    // Four identical datagrams arrived (one send, three retransmissions).
    silent.set_nonblocking(true).unwrap();
    let mut buf = [0u8; 256];
    let mut got = vec![];
    while let Ok((n, _)) = silent.recv_from(&mut buf) {
        got.push(buf[..n].to_vec());
    }
    assert_eq!(got.len(), 4);
    assert!(got.iter().all(|g| g == &got[0]));

    let bad = send_cmd(silent.local_addr().unwrap(), &key, &["turn", "15"])
        .output()
        .unwrap();
    assert_eq!(bad.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&bad.stderr).contains("turn 15"));

    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        std::fs::set_permissions(&key, std::fs::Permissions::from_mode(0o640)).unwrap();
        let out = send_cmd(silent.local_addr().unwrap(), &key, &["stop"])
            .output()
            .unwrap();
        assert_eq!(out.status.code(), Some(1));
        assert!(String::from_utf8_lossy(&out.stderr).contains("chmod 600"));
    }
}
