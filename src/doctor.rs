//! `navcam doctor`: checks of everything the agent needs on the robot, one [`Check`] each:
//! the cameras (present, MJPEG formats, controls, measured frame rate and left-right skew),
//! the model files (present, and loadable by tract), the robot link (an authenticated
//! Heartbeat answered by a Status) and the GPIO pins of the label buttons.
//!
//! A check that cannot run here (no `--to` for the link, a build without the `rppal` feature
//! for GPIO) is [`Verdict::Skip`]; only [`Verdict::Fail`] makes the command fail.

use crate::config::Config;
use crate::link::{Transport, UdpTransport, fresh_session_id, wallclock_seq_base};
use crate::wire::{Body, Direction, LinkKeys, MAX_DATAGRAM, Repr};
use std::net::SocketAddr;
use std::path::Path;
use std::time::{Duration, Instant};

/// The outcome of one check.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Verdict {
    Ok,
    Fail,
    Skip,
}

/// One line of the doctor's report.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Check {
    pub verdict: Verdict,
    pub name: String,
    pub detail: String,
}

impl Check {
    pub fn ok(name: impl Into<String>, detail: impl Into<String>) -> Check {
        Check {
            verdict: Verdict::Ok,
            name: name.into(),
            detail: detail.into(),
        }
    }
    pub fn fail(name: impl Into<String>, detail: impl Into<String>) -> Check {
        Check {
            verdict: Verdict::Fail,
            name: name.into(),
            detail: detail.into(),
        }
    }
    pub fn skip(name: impl Into<String>, detail: impl Into<String>) -> Check {
        Check {
            verdict: Verdict::Skip,
            name: name.into(),
            detail: detail.into(),
        }
    }
}

impl std::fmt::Display for Check {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let v = match self.verdict {
            Verdict::Ok => "OK  ",
            Verdict::Fail => "FAIL",
            Verdict::Skip => "SKIP",
        };
        write!(f, "{v} {}: {}", self.name, self.detail)
    }
}

/// Checks both cameras: presence, and (with the `v4l` feature) formats, controls and a
/// measured stream of `measure` seconds.
pub fn check_cameras(cfg: &Config, measure: Duration) -> Vec<Check> {
    let c = &cfg.capture;
    let mut out = Vec::new();
    let mut present = true;
    for (eye, path) in [("left", &c.left), ("right", &c.right)] {
        let name = format!("camera {eye}");
        if !Path::new(path).exists() {
            present = false;
            out.push(Check::fail(
                name,
                format!(
                    "{path} not present (plugged in? udev rule deploy/udev/99-navcam.rules installed?)"
                ),
            ));
            continue;
        }
        #[cfg(feature = "v4l")]
        match crate::capture::v4l2::probe(path, c) {
            Ok(info) => {
                let mjpg = info.formats.iter().any(|f| f == "MJPG");
                let size = format!("{}x{}", c.width, c.height);
                let has_size = info.mjpeg_sizes.contains(&size);
                let has_fps = info
                    .mjpeg_fps
                    .iter()
                    .any(|&f| (f - c.fps as f64).abs() < 0.5);
                let detail = format!(
                    "{} -> {}: {} ({}, {}), formats {}, MJPG {size} {}, rates {:?}",
                    path,
                    info.resolved,
                    info.card,
                    info.driver,
                    info.bus,
                    info.formats.join("/"),
                    if has_size { "offered" } else { "NOT offered" },
                    info.mjpeg_fps
                );
                if mjpg && has_size && has_fps {
                    out.push(Check::ok(name, detail));
                } else {
                    present = false;
                    out.push(Check::fail(name, detail));
                }
            }
            Err(e) => {
                present = false;
                out.push(Check::fail(name, e.to_string()));
            }
        }
    }
    if !present {
        out.push(Check::fail(
            "camera stream",
            "not measured: a camera is missing or unusable",
        ));
        return out;
    }
    #[cfg(feature = "v4l")]
    out.extend(measure_stream(c, measure));
    #[cfg(not(feature = "v4l"))]
    {
        let _ = measure;
        out.push(Check::fail(
            "camera stream",
            "this navcam was built without the v4l feature (build with --features pi)",
        ));
    }
    out
}

#[cfg(feature = "v4l")]
fn measure_stream(c: &crate::capture::CaptureConfig, measure: Duration) -> Vec<Check> {
    use crate::capture::{CameraPairSource, v4l2::V4lOpener};
    use crate::clock::MonotonicClock;
    use crate::source::{FrameSource, StereoFrame};
    use std::sync::Arc;
    let mut out = Vec::new();
    let mut src = CameraPairSource::new(
        V4lOpener::new(c.clone()),
        c,
        Arc::new(MonotonicClock::new()),
    );
    let mut frame = StereoFrame::default();
    // The first pair opens the cameras (and sets the controls).
    if let Err(e) = src.next_into(&mut frame) {
        out.push(Check::fail("camera stream", format!("no first pair: {e}")));
        return out;
    }
    if let Some(reports) = src.opener().last_controls() {
        for (eye, r) in ["left", "right"].iter().zip(reports) {
            let name = format!("camera {eye} controls");
            if r.is_clean() {
                out.push(Check::ok(name, r.summary()));
            } else {
                out.push(Check::fail(name, r.summary()));
            }
        }
    }
    let before = src.stats();
    let start = Instant::now();
    let mut errors = Vec::new();
    while start.elapsed() < measure {
        if let Err(e) = src.next_into(&mut frame) {
            errors.push(e.to_string());
        }
    }
    let secs = start.elapsed().as_secs_f64();
    let s = src.stats();
    let fl = (s.pair.frames[0] - before.pair.frames[0]) as f64 / secs;
    let fr = (s.pair.frames[1] - before.pair.frames[1]) as f64 / secs;
    let pairs = (s.pair.pairs - before.pair.pairs) as f64 / secs;
    let n = s.pair.pairs - before.pair.pairs;
    let mean_skew = if n > 0 {
        (s.pair.skew_sum_us - before.pair.skew_sum_us) as f64 / n as f64 / 1000.0
    } else {
        f64::NAN
    };
    let unpaired =
        s.pair.unpaired[0] + s.pair.unpaired[1] - before.pair.unpaired[0] - before.pair.unpaired[1];
    let detail = format!(
        "{fl:.1} / {fr:.1} fps (left/right), {pairs:.1} pairs/s over {secs:.1} s, skew mean {mean_skew:.1} ms max {:.1} ms (limit {} ms), {unpaired} unpaired, {} corrupt, {} Huffman tables inserted{}",
        s.pair.max_skew_us as f64 / 1000.0,
        c.max_skew_ms,
        s.corrupt - before.corrupt,
        s.tables_inserted,
        if errors.is_empty() {
            String::new()
        } else {
            format!(", errors: {}", errors.join("; "))
        }
    );
    if pairs >= 0.8 * c.fps as f64 && errors.is_empty() {
        out.push(Check::ok("camera stream", detail));
    } else {
        out.push(Check::fail("camera stream", detail));
    }
    out
}

/// Checks one model file: present, and parsed, typed and optimised by tract.
pub fn check_model(what: &str, path: &Path) -> Check {
    use tract_onnx::prelude::*;
    let name = format!("model {what}");
    if !path.is_file() {
        return Check::fail(name, format!("{} not found", path.display()));
    }
    let t = Instant::now();
    let loaded = tract_onnx::onnx()
        .model_for_path(path)
        .and_then(|m| m.into_optimized())
        .and_then(|m| m.into_runnable());
    match loaded {
        Ok(plan) => {
            let model = plan.model();
            let inputs: Vec<String> = model
                .input_outlets()
                .unwrap_or_default()
                .iter()
                .filter_map(|o| model.outlet_fact(*o).ok().map(|f| format!("{f:?}")))
                .collect();
            Check::ok(
                name,
                format!(
                    "{} loads ({} nodes, input {}) in {:.2} s",
                    path.display(),
                    model.nodes().len(),
                    inputs.join(", "),
                    t.elapsed().as_secs_f64()
                ),
            )
        }
        Err(e) => Check::fail(name, format!("{}: {e:#}", path.display())),
    }
}

/// Checks the direction classifier with its own loader (shape, optimisation, a warm-up run
/// that must give probabilities) and counts the convolutions that run on int8 kernels.
pub fn check_classifier(path: &Path) -> Check {
    let name = "model classifier";
    if !path.is_file() {
        return Check::fail(name, format!("{} not found", path.display()));
    }
    let t = Instant::now();
    match crate::classify::Classifier::load(path) {
        Ok(c) => {
            let int8 = c.ops().iter().filter(|o| o.is_int8_compute()).count();
            let float = c.ops().iter().filter(|o| o.is_float_compute()).count();
            Check::ok(
                name,
                format!(
                    "{} loads and runs ({} ops; {int8} int8 and {float} float convolutions/matmuls) in {:.2} s",
                    path.display(),
                    c.ops().len(),
                    t.elapsed().as_secs_f64()
                ),
            )
        }
        Err(e) => Check::fail(name, e.to_string()),
    }
}

/// Checks the models named in the config, each with its own loader.
pub fn check_models(cfg: &Config) -> Vec<Check> {
    vec![
        check_classifier(&cfg.models.classifier),
        check_segmenter(&cfg.models.segmenter),
    ]
}

/// Checks the floor segmenter with its own loader (shape, optimisation, a warm-up run that
/// must give probabilities) and counts the convolutions that run on int8 kernels.
pub fn check_segmenter(path: &Path) -> Check {
    let name = "model segmenter";
    if !path.is_file() {
        return Check::fail(name, format!("{} not found", path.display()));
    }
    let t = Instant::now();
    match crate::segment::Segmenter::load(path) {
        Ok(s) => {
            let int8 = s.ops().iter().filter(|o| o.is_int8_compute()).count();
            let float = s.ops().iter().filter(|o| o.is_float_compute()).count();
            Check::ok(
                name,
                format!(
                    "{} loads and runs ({}x{} input; {int8} int8 and {float} float convolutions) in {:.2} s",
                    path.display(),
                    s.input_side(),
                    s.input_side(),
                    t.elapsed().as_secs_f64()
                ),
            )
        }
        Err(e) => Check::fail(name, e.to_string()),
    }
}

/// Sends authenticated Heartbeats to `robot` and waits for a Status (up to `tries` tries of
/// `wait` each).
pub fn check_link(robot: SocketAddr, keys: &LinkKeys, tries: u32, wait: Duration) -> Check {
    let name = "robot link";
    let bind = if robot.is_ipv6() {
        "[::]:0"
    } else {
        "0.0.0.0:0"
    };
    let mut t = match UdpTransport::bind(bind) {
        Ok(t) => t,
        Err(e) => return Check::fail(name, format!("binding {bind}: {e}")),
    };
    let session = fresh_session_id();
    let mut buf = [0u8; crate::link::RECV_BUF];
    let mut rejected = 0u32;
    for seq in (wallclock_seq_base()..).take(tries.max(1) as usize) {
        let mut dg = [0u8; MAX_DATAGRAM];
        let n = match Repr::new(session, seq, Body::Heartbeat).encode(keys, &mut dg) {
            Ok(n) => n,
            Err(e) => return Check::fail(name, format!("encoding a heartbeat: {e}")),
        };
        let sent = Instant::now();
        if let Err(e) = t.send_to(&dg[..n], robot) {
            return Check::fail(name, format!("sending to {robot}: {e}"));
        }
        while sent.elapsed() < wait {
            let left = wait.saturating_sub(sent.elapsed());
            match t.recv_from(&mut buf, left) {
                Ok(Some((len, from))) if from == robot => {
                    match Repr::decode(keys, Direction::RobotToAgent, &buf[..len]) {
                        Ok(Repr {
                            body: Body::Status(s),
                            ..
                        }) => {
                            return Check::ok(
                                name,
                                format!(
                                    "{robot} answered a heartbeat in {:.1} ms: {:?}, {} commands executed, {} datagrams rejected, {} watchdog stops",
                                    sent.elapsed().as_secs_f64() * 1000.0,
                                    s.state,
                                    s.executed,
                                    s.rejected,
                                    s.watchdog_stops
                                ),
                            );
                        }
                        Ok(_) => {}
                        Err(_) => rejected += 1,
                    }
                }
                Ok(_) => {}
                Err(e) => return Check::fail(name, format!("receiving: {e}")),
            }
        }
    }
    Check::fail(
        name,
        if rejected > 0 {
            format!(
                "{robot}: {rejected} replies failed authentication (wrong key file?) and no Status came"
            )
        } else {
            format!(
                "{robot}: no Status after {} heartbeats ({} ms each)",
                tries.max(1),
                wait.as_millis()
            )
        },
    )
}

/// Checks that the GPIO pins of the label buttons and the LED can be claimed.
pub fn check_gpio(cfg: &Config) -> Vec<Check> {
    #[cfg(feature = "rppal")]
    {
        let c = &cfg.capture;
        let gpio = match rppal::gpio::Gpio::new() {
            Ok(g) => g,
            Err(e) => {
                return vec![Check::fail(
                    "gpio",
                    format!("cannot open the GPIO chip: {e}"),
                )];
            }
        };
        let mut out = Vec::new();
        let names = ["Left", "Straight", "Right", "Blocked", "Discard"];
        let mut states = Vec::new();
        let mut bad = Vec::new();
        for (pin, name) in c
            .button_pins
            .iter()
            .zip(names)
            .chain(std::iter::once((&c.pause_pin, "Pause")))
        {
            match gpio.get(*pin) {
                Ok(p) => {
                    let p = p.into_input_pullup();
                    let pressed = p.is_low() == c.buttons_active_low;
                    states.push(format!(
                        "{name}=BCM{pin}{}",
                        if pressed { " (pressed?)" } else { "" }
                    ));
                }
                Err(e) => bad.push(format!("{name}=BCM{pin}: {e}")),
            }
        }
        match gpio.get(c.led_pin) {
            Ok(p) => states.push(format!("LED=BCM{}", p.pin())),
            Err(e) => bad.push(format!("LED=BCM{}: {e}", c.led_pin)),
        }
        if bad.is_empty() {
            out.push(Check::ok("gpio", states.join(", ")));
        } else {
            out.push(Check::fail("gpio", bad.join(", ")));
        }
        out
    }
    #[cfg(not(feature = "rppal"))]
    {
        let _ = cfg;
        vec![Check::skip(
            "gpio",
            "this navcam was built without the rppal feature (label buttons need --features pi)",
        )]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_missing_or_corrupt_model_fails_with_its_path() {
        let dir = tempfile::tempdir().unwrap();
        let c = check_model("classifier", &dir.path().join("nope.onnx"));
        assert_eq!(c.verdict, Verdict::Fail);
        assert!(
            c.detail.contains("nope.onnx") && c.detail.contains("not found"),
            "{c}"
        );
        let bad = dir.path().join("bad.onnx");
        std::fs::write(&bad, b"\x08\x07garbage, not a protobuf model").unwrap();
        let c = check_model("segmenter", &bad);
        assert_eq!(c.verdict, Verdict::Fail);
        assert!(c.to_string().starts_with("FAIL model segmenter: "), "{c}");
        let c = check_classifier(&bad);
        assert_eq!(c.verdict, Verdict::Fail);
        assert!(c.detail.contains("bad.onnx"), "{c}");
    }

    #[test]
    fn the_stand_in_classifier_loads_and_any_onnx_parses() {
        let m = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("tests/data/models/classifier_standin_int8.onnx");
        let c = check_classifier(&m);
        assert_eq!(c.verdict, Verdict::Ok, "{c}");
        assert!(c.detail.contains("int8"), "{c}");
        let c = check_model("segmenter", &m);
        assert_eq!(c.verdict, Verdict::Ok, "{c}");
        // The classifier is not a segmenter: its own loader refuses it, naming the file.
        let c = check_segmenter(&m);
        assert_eq!(c.verdict, Verdict::Fail, "{c}");
        assert!(c.detail.contains("classifier_standin_int8.onnx"), "{c}");
    }

    #[test]
    fn the_committed_segmenter_loads_on_int8_kernels() {
        let m =
            std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join(crate::segment::DEFAULT_MODEL);
        let c = check_segmenter(&m);
        assert_eq!(c.verdict, Verdict::Ok, "{c}");
        assert!(!c.detail.contains(" 0 int8"), "{c}");
    }

    #[test]
    fn missing_cameras_fail_cleanly() {
        let mut cfg = Config::default();
        cfg.capture.left = "/dev/navcam-test-missing-left".into();
        cfg.capture.right = "/dev/navcam-test-missing-right".into();
        let checks = check_cameras(&cfg, Duration::from_millis(10));
        assert_eq!(checks.len(), 3);
        assert!(checks.iter().all(|c| c.verdict == Verdict::Fail));
        assert!(
            checks[0]
                .detail
                .contains("/dev/navcam-test-missing-left not present")
        );
    }

    #[test]
    fn a_silent_robot_fails_the_link_check() {
        // A bound socket that never answers.
        let quiet = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
        let keys = LinkKeys::new(&crate::wire::Key::from_bytes([7; 32]));
        let c = check_link(
            quiet.local_addr().unwrap(),
            &keys,
            2,
            Duration::from_millis(30),
        );
        assert_eq!(c.verdict, Verdict::Fail);
        assert!(c.detail.contains("no Status after 2 heartbeats"), "{c}");
    }
}
