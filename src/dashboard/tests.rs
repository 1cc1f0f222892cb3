//! Endpoint tests against a real server on 127.0.0.1:0, fed with real perception of the
//! bundled demo walk.

use super::*;
use crate::agent::perceive::{MaskSource, Perceiver};
use crate::clock::ManualClock;
use crate::decide::{DecideConfig, Decider};
use crate::nav::Label;
use crate::session::{Pace, ReplaySource};
use crate::source::{FrameSource, StereoFrame};
use crate::stereo::pipeline::PipelineConfig;
use std::io::{BufRead, BufReader, Read, Write};
use std::net::TcpStream;
use std::path::Path;

const TOKEN: &str = "s3cret-token";

fn cfg(token: &str) -> DashboardConfig {
    DashboardConfig {
        token: token.into(),
        ..DashboardConfig::default()
    }
}

/// Two demo pairs and a perceiver that has seen the first.
struct Scene {
    frames: Vec<StereoFrame>,
    perceiver: Perceiver,
    decider: Decider,
    last: Option<(usize, Decision)>,
}

impl Scene {
    fn new() -> Scene {
        let clock: Arc<dyn crate::clock::Clock> = Arc::new(ManualClock::new());
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("data/demo-walk");
        let mut src = ReplaySource::open(&dir, Pace::Fast, clock).unwrap();
        let (w, h) = (src.rig().width as usize, src.rig().height as usize);
        let frames = (0..2)
            .map(|_| {
                let mut f = StereoFrame::with_size(w, h);
                assert!(src.next_into(&mut f).unwrap());
                f
            })
            .collect();
        let perceiver = Perceiver::new(
            src.rig(),
            PipelineConfig::default(),
            None,
            None,
            None,
            MaskSource::Stereo,
        )
        .unwrap();
        Scene {
            frames,
            perceiver,
            decider: Decider::new(DecideConfig::default()).unwrap(),
            last: None,
        }
    }

    /// Perceives frame `i` and publishes it as frame number `seq`.
    fn publish(&mut self, p: &mut Publisher, i: usize, seq: u64) -> Decision {
        let mut f = self.frames[i].clone();
        f.seq = seq;
        let perception = self.perceiver.perceive(&f).unwrap();
        let decision = self.decider.decide(&perception);
        let ev = FrameEvent {
            frame: &f,
            perceiver: &self.perceiver,
            decision,
            sent: Some(crate::link::Command::Stop),
            timings: self.perceiver.timings(),
            e2e: Duration::from_millis(12),
            robot: RobotState::Idle,
            stats: AgentStats {
                frames: seq + 1,
                ..AgentStats::default()
            },
            link: AgentCounters::default(),
            paused: false,
        };
        p.frame(&ev);
        self.last = Some((i, decision));
        decision
    }

    /// Publishes the last perceived frame again as number `seq` (no new perception).
    fn republish(&mut self, p: &mut Publisher, seq: u64) {
        let (i, decision) = self.last.expect("published before");
        let mut f = self.frames[i].clone();
        f.seq = seq;
        let ev = FrameEvent {
            frame: &f,
            perceiver: &self.perceiver,
            decision,
            sent: None,
            timings: self.perceiver.timings(),
            e2e: Duration::from_millis(12),
            robot: RobotState::Moving,
            stats: AgentStats::default(),
            link: AgentCounters::default(),
            paused: false,
        };
        p.frame(&ev);
    }
}

/// Sends `raw` and reads the whole response: (status, headers, body).
fn exchange(addr: SocketAddr, raw: &[u8]) -> (u16, String, Vec<u8>) {
    let mut s = TcpStream::connect(addr).unwrap();
    s.set_read_timeout(Some(Duration::from_secs(10))).unwrap();
    s.write_all(raw).unwrap();
    let mut all = Vec::new();
    s.read_to_end(&mut all).unwrap();
    let split = all
        .windows(4)
        .position(|w| w == b"\r\n\r\n")
        .expect("a response head");
    let head = String::from_utf8_lossy(&all[..split]).to_string();
    let code = head[9..12].parse().unwrap();
    (code, head, all[split + 4..].to_vec())
}

fn get(addr: SocketAddr, path: &str) -> (u16, String, Vec<u8>) {
    exchange(
        addr,
        format!("GET {path} HTTP/1.1\r\nHost: x\r\n\r\n").as_bytes(),
    )
}

fn post(addr: SocketAddr, path: &str, header_token: Option<&str>, body: &str) -> (u16, Value) {
    let th = header_token.map_or(String::new(), |t| format!("X-Navcam-Token: {t}\r\n"));
    let (code, _, body) = exchange(
        addr,
        format!(
            "POST {path} HTTP/1.1\r\nHost: x\r\n{th}Content-Type: \
             application/x-www-form-urlencoded\r\nContent-Length: {}\r\n\r\n{body}",
            body.len()
        )
        .as_bytes(),
    );
    (code, serde_json::from_slice(&body).unwrap())
}

use serde_json::Value;

fn status(addr: SocketAddr) -> Value {
    let (code, head, body) = get(addr, "/status.json");
    assert_eq!(code, 200);
    assert!(head.contains("application/json"), "{head}");
    serde_json::from_slice(&body).unwrap()
}

/// Reads one multipart part from the stream: (its X-Frame-Seq, the JPEG bytes).
fn read_part(r: &mut BufReader<TcpStream>) -> (u64, Vec<u8>) {
    let mut line = String::new();
    let (mut len, mut seq) = (None, None);
    loop {
        line.clear();
        r.read_line(&mut line).unwrap();
        let l = line.trim();
        if let Some(v) = l.strip_prefix("Content-Length: ") {
            len = Some(v.parse::<usize>().unwrap());
        }
        if let Some(v) = l.strip_prefix("X-Frame-Seq: ") {
            seq = Some(v.parse::<u64>().unwrap());
        }
        if l.is_empty() && len.is_some() {
            break;
        }
    }
    let mut jpeg = vec![0; len.unwrap()];
    r.read_exact(&mut jpeg).unwrap();
    (seq.unwrap(), jpeg)
}

/// Opens the MJPEG stream and checks its head.
fn open_stream(addr: SocketAddr) -> BufReader<TcpStream> {
    let mut s = TcpStream::connect(addr).unwrap();
    s.set_read_timeout(Some(Duration::from_secs(10))).unwrap();
    s.write_all(b"GET /stream.mjpg HTTP/1.1\r\nHost: x\r\n\r\n")
        .unwrap();
    let mut r = BufReader::new(s);
    let mut head = String::new();
    loop {
        let mut line = String::new();
        r.read_line(&mut line).unwrap();
        if line == "\r\n" {
            break;
        }
        head.push_str(&line);
    }
    assert!(head.starts_with("HTTP/1.1 200"), "{head}");
    assert!(
        head.contains("multipart/x-mixed-replace; boundary=navcamframe"),
        "{head}"
    );
    r
}

/// Waits (without a time limit that could fail the test) until the server counts a viewer.
fn wait_viewers(d: &Dashboard, n: usize) {
    while d.shared.viewers.load(Ordering::SeqCst) < n {
        std::thread::sleep(Duration::from_millis(5));
    }
}

#[test]
fn the_page_is_self_contained_and_served_at_the_root() {
    let d = Dashboard::start("127.0.0.1:0", &cfg(""), DashboardMode::Agent).unwrap();
    let (code, head, body) = get(d.addr(), "/");
    assert_eq!(code, 200);
    assert!(head.contains("text/html"), "{head}");
    let page = String::from_utf8(body).unwrap();
    for needed in [
        "/stream.mjpg",
        "/status.json",
        "/stop",
        "/resume",
        "/label/",
        "viewport",
    ] {
        assert!(page.contains(needed), "page lacks {needed}");
    }
    // Nothing is fetched from elsewhere.
    assert!(!page.contains("http://") && !page.contains("https://"));
    assert!(!page.contains("<link") && !page.contains("src=\"//"));
    let (code, _, _) = get(d.addr(), "/nope");
    assert_eq!(code, 404);
}

#[test]
fn status_and_frames_follow_the_pipeline() {
    let d = Dashboard::start("127.0.0.1:0", &cfg(""), DashboardMode::Agent).unwrap();
    let s = status(d.addr());
    assert_eq!(s["mode"], "agent");
    assert_eq!(s["agent"]["decision"], Value::Null);
    assert_eq!(s["control"]["enabled"], false);
    let mut scene = Scene::new();
    let mut p = d.publisher();
    let decision = scene.publish(&mut p, 0, 7);
    let s = status(d.addr());
    assert_eq!(s["agent"]["frame_seq"], 7);
    assert_eq!(
        s["agent"]["decision"],
        crate::agent::report::action_text(&decision.action)
    );
    assert_eq!(s["agent"]["reason"], decision.reason.to_string());
    assert_eq!(s["agent"]["stop"], decision.is_stop());
    assert_eq!(s["agent"]["robot"], "idle");
    assert_eq!(s["agent"]["last_sent"], "Stop");
    assert_eq!(s["agent"]["stats"]["frames"], 8);
    assert!(s["agent"]["timings_ms"]["stereo"].as_f64().unwrap() > 0.0);
    // Nobody watched, so no picture was composed or encoded.
    assert_eq!(s["server"]["jpeg_seq"], Value::Null);

    // A viewer: frames arrive as JPEGs of the composed view, newest first.
    let mut r = open_stream(d.addr());
    wait_viewers(&d, 1);
    scene.publish(&mut p, 0, 8);
    let (seq, jpeg) = read_part(&mut r);
    assert_eq!(seq, 8);
    let img = crate::imageio::decode_bytes(&jpeg).unwrap();
    let (w, h) = scene.frames[0].left.size();
    assert_eq!(img.width() as usize, 2 * w, "left view | disparity");
    assert!(img.height() as usize > h, "with the text strip");
    // The next frame is a different picture.
    let mut next = (seq, jpeg.clone());
    let mut k = 9;
    while next.0 == 8 {
        scene.publish(&mut p, 1, k);
        k += 1;
        next = read_part(&mut r);
    }
    assert!(next.0 > 8);
    assert_ne!(next.1, jpeg);
    // /frame.jpg gives the newest.
    let (code, head, body) = get(d.addr(), "/frame.jpg");
    assert_eq!(code, 200);
    assert!(head.contains("image/jpeg"));
    assert!(crate::imageio::decode_bytes(&body).is_ok());
    assert_eq!(status(d.addr())["server"]["viewers"], 1);
}

#[test]
fn control_needs_the_configured_token() {
    // No token configured: control is disabled, with a message saying why.
    let d = Dashboard::start("127.0.0.1:0", &cfg(""), DashboardMode::Agent).unwrap();
    let p = d.publisher();
    let (code, v) = post(d.addr(), "/stop", Some(""), "token=");
    assert_eq!(code, 403);
    assert!(v["error"].as_str().unwrap().contains("[dashboard]"), "{v}");
    assert_eq!(p.take_control(), None);
    drop(d);

    let d = Dashboard::start("127.0.0.1:0", &cfg(TOKEN), DashboardMode::Agent).unwrap();
    let p = d.publisher();
    assert_eq!(status(d.addr())["control"]["enabled"], true);
    for (header, body) in [
        (None, ""),
        (Some("wrong"), ""),
        (None, "token=wrong"),
        (Some("s3cret-toke"), ""),
        (Some("s3cret-token!"), ""),
    ] {
        let (code, v) = post(d.addr(), "/stop", header, body);
        assert_eq!(code, 401, "{header:?} {body:?}: {v}");
        assert_eq!(p.take_control(), None);
    }
    // Header ...
    let (code, _) = post(d.addr(), "/stop", Some(TOKEN), "");
    assert_eq!(code, 200);
    assert_eq!(status(d.addr())["operator"]["pending"], true);
    assert_eq!(p.take_control(), Some(true));
    assert_eq!(p.take_control(), None, "taken once");
    // Once the agent took it, the page shows the stop even before the next frame.
    let s = status(d.addr());
    assert_eq!(s["agent"]["paused"], true);
    assert_eq!(s["operator"]["taken"], "stop");
    assert_eq!(s["operator"]["pending"], false);
    // ... or form field (URL-encoded).
    let (code, _) = post(d.addr(), "/resume", None, "token=s3cret%2Dtoken");
    assert_eq!(code, 200);
    assert_eq!(p.take_control(), Some(false));
    // The newest command wins.
    post(d.addr(), "/resume", Some(TOKEN), "");
    post(d.addr(), "/stop", Some(TOKEN), "");
    assert_eq!(p.take_control(), Some(true));
    assert_eq!(d.operator_requests(), (2, 2));
    // GET does not control anything.
    let (code, _, _) = get(d.addr(), "/stop");
    assert_eq!(code, 405);
    assert_eq!(p.take_control(), None);
    // Labels are for recordings.
    let (code, _) = post(d.addr(), "/label/left", Some(TOKEN), "");
    assert_eq!(code, 409);
}

#[test]
fn bad_requests_get_clear_errors() {
    let d = Dashboard::start("127.0.0.1:0", &cfg(TOKEN), DashboardMode::Agent).unwrap();
    let (code, _, body) = exchange(d.addr(), b"\x16\x03\x01 garbage\r\n\r\n");
    assert_eq!(code, 400);
    assert!(String::from_utf8_lossy(&body).contains("malformed"));
    let big = format!("GET / HTTP/1.1\r\nX: {}\r\n\r\n", "a".repeat(20_000));
    let mut s = TcpStream::connect(d.addr()).unwrap();
    let _ = s.write_all(big.as_bytes());
    let mut resp = String::new();
    let _ = s.read_to_string(&mut resp);
    assert!(resp.starts_with("HTTP/1.1 431"), "{resp}");
    let (code, _, _) = exchange(
        d.addr(),
        b"POST /stop HTTP/1.1\r\nContent-Length: 100000\r\n\r\n",
    );
    assert_eq!(code, 413);
    let (code, _, _) = exchange(
        d.addr(),
        b"POST /stop HTTP/1.1\r\nContent-Length: x\r\n\r\n",
    );
    assert_eq!(code, 400);
    // The server still answers.
    assert_eq!(status(d.addr())["mode"], "agent");
}

#[test]
fn connections_are_capped_and_idle_ones_dropped() {
    let c = DashboardConfig {
        max_clients: 3,
        idle_timeout_ms: 300,
        ..cfg(TOKEN)
    };
    let d = Dashboard::start("127.0.0.1:0", &c, DashboardMode::Agent).unwrap();
    // Three clients connect and say nothing.
    let mut idle: Vec<TcpStream> = (0..3)
        .map(|_| TcpStream::connect(d.addr()).unwrap())
        .collect();
    while d.shared.clients.load(Ordering::SeqCst) < 3 {
        std::thread::sleep(Duration::from_millis(5));
    }
    // A fourth is turned away at once.
    let (code, _, body) = get(d.addr(), "/status.json");
    assert_eq!(code, 503);
    assert!(String::from_utf8_lossy(&body).contains("at most 3"));
    // The silent ones are closed by the server (EOF), after which clients are served again.
    for s in &mut idle {
        s.set_read_timeout(Some(Duration::from_secs(30))).unwrap();
        let mut b = Vec::new();
        assert_eq!(s.read_to_end(&mut b).unwrap_or(0), 0);
    }
    while d.shared.clients.load(Ordering::SeqCst) > 0 {
        std::thread::sleep(Duration::from_millis(5));
    }
    let s = status(d.addr());
    assert_eq!(s["server"]["rejected"], 1);
}

#[test]
fn a_viewer_that_stops_reading_never_stalls_the_pipeline_or_other_viewers() {
    use std::os::fd::AsRawFd;
    let c = DashboardConfig {
        idle_timeout_ms: 300,
        ..cfg("")
    };
    let d = Dashboard::start("127.0.0.1:0", &c, DashboardMode::Agent).unwrap();
    let mut scene = Scene::new();
    let mut p = d.publisher();
    // A viewer that never reads, with a small receive buffer so the server's writes block.
    let stuck = TcpStream::connect(d.addr()).unwrap();
    let small: libc::c_int = 4096;
    // SAFETY: a valid socket fd and a c_int option value of the right size.
    unsafe {
        libc::setsockopt(
            stuck.as_raw_fd(),
            libc::SOL_SOCKET,
            libc::SO_RCVBUF,
            &small as *const libc::c_int as *const libc::c_void,
            std::mem::size_of::<libc::c_int>() as libc::socklen_t,
        );
    }
    (&stuck)
        .write_all(b"GET /stream.mjpg HTTP/1.1\r\n\r\n")
        .unwrap();
    // A viewer that reads everything, on its own thread.
    let mut good = open_stream(d.addr());
    let newest = Arc::new(AtomicU64::new(0));
    let n2 = newest.clone();
    let reader = std::thread::spawn(move || {
        loop {
            let (seq, _) = read_part(&mut good);
            n2.fetch_max(seq, Ordering::SeqCst);
            if seq == u64::MAX {
                return;
            }
        }
    });
    wait_viewers(&d, 2);
    // Frames keep coming: every publish returns (it never waits on the server) until the stuck
    // viewer's write times out and the server drops it.
    scene.publish(&mut p, 0, 1);
    let mut k = 1;
    while d.shared.viewers.load(Ordering::SeqCst) > 1 {
        k += 1;
        scene.republish(&mut p, k);
    }
    // The reading viewer kept up and still gets the newest picture.
    assert!(newest.load(Ordering::SeqCst) > 1);
    drop(stuck);
    while newest.load(Ordering::SeqCst) != u64::MAX {
        scene.republish(&mut p, u64::MAX);
        std::thread::sleep(Duration::from_millis(10));
    }
    reader.join().unwrap();
}

#[test]
fn capture_mode_labels_from_the_page() {
    let d = Dashboard::start("127.0.0.1:0", &cfg(TOKEN), DashboardMode::Capture).unwrap();
    // Before `--labels web` wires the input, label buttons are refused.
    let (code, v) = post(d.addr(), "/label/left", Some(TOKEN), "");
    assert_eq!(code, 409, "{v}");
    let mut labels = d.labels();
    assert_eq!(labels.poll().unwrap(), None);
    for (name, ev) in [
        ("left", LabelEvent::Label(Label::Left)),
        ("straight", LabelEvent::Label(Label::Straight)),
        ("right", LabelEvent::Label(Label::Right)),
        ("blocked", LabelEvent::Label(Label::Blocked)),
        ("discard", LabelEvent::Discard),
        ("pause", LabelEvent::TogglePause),
    ] {
        let (code, v) = post(d.addr(), &format!("/label/{name}"), Some(TOKEN), "");
        assert_eq!(code, 200, "{name}: {v}");
        assert_eq!(labels.poll().unwrap(), Some(ev));
    }
    let (code, _) = post(d.addr(), "/label/left", Some("bad"), "");
    assert_eq!(code, 401);
    let (code, _) = post(d.addr(), "/label/sideways", Some(TOKEN), "");
    assert_eq!(code, 404);
    let (code, _) = post(d.addr(), "/stop", Some(TOKEN), "");
    assert_eq!(code, 409);
    assert_eq!(labels.poll().unwrap(), None);
    // The recording state and the pairs show on the page.
    labels.indicate(Indicator::Recording).unwrap();
    let mut p = d.publisher();
    let scene = Scene::new();
    p.image(3, &scene.frames[0].left);
    p.image(4, &scene.frames[1].left);
    let s = status(d.addr());
    assert_eq!(s["mode"], "capture");
    assert_eq!(s["capture"]["recording"], true);
    assert_eq!(s["capture"]["pairs"], 2);
    assert_eq!(s["capture"]["frame_seq"], 4);
    assert_eq!(s["capture"]["last_label"], "Discard");
    assert_eq!(s["capture"]["labels_sent"], 6);
    labels.indicate(Indicator::Idle).unwrap();
    assert_eq!(status(d.addr())["capture"]["recording"], false);
    // Pictures in capture mode are the left image itself.
    let mut r = open_stream(d.addr());
    wait_viewers(&d, 1);
    p.image(5, &scene.frames[0].left);
    let (seq, jpeg) = read_part(&mut r);
    assert_eq!(seq, 5);
    let img = crate::imageio::decode_bytes(&jpeg).unwrap();
    assert_eq!(
        (img.width() as usize, img.height() as usize),
        scene.frames[0].left.size()
    );
}

#[test]
fn config_ranges_are_checked() {
    assert!(DashboardConfig::default().validate().is_ok());
    for bad in [
        DashboardConfig {
            max_clients: 0,
            ..Default::default()
        },
        DashboardConfig {
            jpeg_quality: 0,
            ..Default::default()
        },
        DashboardConfig {
            idle_timeout_ms: 5,
            ..Default::default()
        },
        DashboardConfig {
            token: "a\nb".into(),
            ..Default::default()
        },
    ] {
        assert!(
            Dashboard::start("127.0.0.1:0", &bad, DashboardMode::Agent).is_err(),
            "{bad:?}"
        );
    }
    let e = Dashboard::start(
        "256.0.0.1:1",
        &DashboardConfig::default(),
        DashboardMode::Agent,
    )
    .err()
    .unwrap()
    .to_string();
    assert!(e.contains("256.0.0.1:1"), "{e}");
}
