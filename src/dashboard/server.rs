//! The dashboard's threads: the accept loop (connection cap), one short-lived thread per
//! connection (request routing, the token check, the MJPEG stream), and the encoder thread
//! that turns the newest picture into the one JPEG all viewers share.

use super::http::{ReadError, Request, read_request, respond, respond_error, respond_json};
use super::{CONTROL_NONE, CONTROL_RESUME, CONTROL_STOP, DashboardMode, Jpeg, Shared};
use crate::agent::report::action_text;
use crate::agent::run::RobotState;
use crate::capture::labels::LabelEvent;
use crate::image::Rgb;
use crate::link::Command;
use crate::nav::Label;
use serde_json::{Value, json};
use std::io::Write;
use std::net::{TcpListener, TcpStream};
use std::sync::Arc;
use std::sync::atomic::Ordering;
use std::time::Duration;

const PAGE: &str = include_str!("page.html");
const BOUNDARY: &str = "navcamframe";
/// A viewer gets the newest picture again after this long without a new one (keep-alive).
const RESEND: Duration = Duration::from_secs(2);

/// Starts the accept loop and the encoder thread.
pub(super) fn spawn(
    listener: TcpListener,
    shared: Arc<Shared>,
) -> Vec<std::thread::JoinHandle<()>> {
    let s1 = shared.clone();
    let accept = std::thread::Builder::new()
        .name("navcam-dash".into())
        .spawn(move || accept_loop(listener, s1))
        .expect("spawning the dashboard thread");
    let encoder = std::thread::Builder::new()
        .name("navcam-dash-jpeg".into())
        .spawn(move || encode_loop(shared))
        .expect("spawning the dashboard encoder");
    vec![accept, encoder]
}

/// Counts a connection for as long as it lives.
struct Counted<'a>(&'a std::sync::atomic::AtomicUsize);
impl Drop for Counted<'_> {
    fn drop(&mut self) {
        self.0.fetch_sub(1, Ordering::SeqCst);
    }
}

fn accept_loop(listener: TcpListener, shared: Arc<Shared>) {
    for conn in listener.incoming() {
        if shared.quit.load(Ordering::SeqCst) {
            break;
        }
        let Ok(mut stream) = conn else { continue };
        let timeout = Duration::from_millis(shared.cfg.idle_timeout_ms);
        let _ = stream.set_read_timeout(Some(timeout));
        let _ = stream.set_write_timeout(Some(timeout));
        let _ = stream.set_nodelay(true);
        let n = shared.clients.fetch_add(1, Ordering::SeqCst) + 1;
        if n > shared.cfg.max_clients {
            shared.clients.fetch_sub(1, Ordering::SeqCst);
            shared.rejected.fetch_add(1, Ordering::Relaxed);
            // Read what the client sent (closing on unread data would reset the connection
            // before it sees the answer); a fresh socket's send buffer takes the answer at
            // once. Neither waits long.
            let _ = stream.set_read_timeout(Some(Duration::from_millis(50)));
            let _ = stream.set_write_timeout(Some(Duration::from_millis(100)));
            let mut scratch = [0u8; 2048];
            let _ = std::io::Read::read(&mut stream, &mut scratch);
            let _ = respond_error(
                &mut stream,
                503,
                &format!("too many connections (at most {})", shared.cfg.max_clients),
            );
            let _ = stream.shutdown(std::net::Shutdown::Write);
            continue;
        }
        let s = shared.clone();
        let spawned = std::thread::Builder::new()
            .name("navcam-dash-conn".into())
            .spawn(move || {
                let _count = Counted(&s.clients);
                serve(&mut stream, &s);
            });
        if spawned.is_err() {
            shared.clients.fetch_sub(1, Ordering::SeqCst);
        }
    }
}

fn encode_loop(shared: Arc<Shared>) {
    let mut local = Rgb::new(1, 1);
    let mut buf = Vec::new();
    loop {
        let seq = {
            let mut pic = shared.picture.lock().unwrap_or_else(|e| e.into_inner());
            while !pic.fresh && !shared.quit.load(Ordering::SeqCst) {
                pic = shared
                    .picture_cv
                    .wait_timeout(pic, Duration::from_millis(500))
                    .unwrap_or_else(|e| e.into_inner())
                    .0;
            }
            if shared.quit.load(Ordering::SeqCst) {
                return;
            }
            local.copy_from(&pic.img);
            pic.fresh = false;
            pic.seq
        };
        match crate::imageio::encode_jpeg(&local, shared.cfg.jpeg_quality, &mut buf) {
            Ok(()) => {
                let mut j = shared.jpeg.lock().unwrap_or_else(|e| e.into_inner());
                *j = Some(Jpeg {
                    seq,
                    bytes: Arc::new(buf.clone()),
                });
                drop(j);
                shared.jpeg_cv.notify_all();
            }
            Err(e) => log::warn!("dashboard: JPEG encoding of frame {seq} failed: {e}"),
        }
    }
}

fn serve(stream: &mut TcpStream, shared: &Shared) {
    let deadline = Duration::from_millis(shared.cfg.idle_timeout_ms);
    let req = match read_request(stream, deadline) {
        Ok(r) => r,
        Err(ReadError::Gone) => return,
        Err(ReadError::Bad(m)) => {
            let _ = respond_error(stream, 400, &m);
            return;
        }
        Err(ReadError::TooLarge(code)) => {
            let _ = respond_error(stream, code, "request too large");
            return;
        }
    };
    let _ = route(stream, shared, &req);
}

fn route(stream: &mut TcpStream, shared: &Shared, req: &Request) -> std::io::Result<()> {
    let get = req.method == "GET";
    let post = req.method == "POST";
    match req.path.as_str() {
        "/" | "/index.html" if get => {
            respond(stream, 200, "text/html; charset=utf-8", PAGE.as_bytes())
        }
        "/status.json" if get => respond_json(stream, 200, &status(shared)),
        "/frame.jpg" if get => {
            let j = shared
                .jpeg
                .lock()
                .unwrap_or_else(|e| e.into_inner())
                .clone();
            match j {
                Some(j) => respond(stream, 200, "image/jpeg", &j.bytes),
                None => {
                    // Nobody was watching: ask for a picture and wait briefly for it.
                    shared.viewers.fetch_add(1, Ordering::SeqCst);
                    let j = wait_jpeg(shared, None, Duration::from_secs(2));
                    shared.viewers.fetch_sub(1, Ordering::SeqCst);
                    match j {
                        Some(j) => respond(stream, 200, "image/jpeg", &j.bytes),
                        None => respond_error(stream, 503, "no frame yet"),
                    }
                }
            }
        }
        "/stream.mjpg" if get => stream_mjpeg(stream, shared),
        "/stop" | "/resume" if post => {
            if let Err((code, m)) = authorise(shared, req) {
                return respond_error(stream, code, &m);
            }
            if shared.mode != DashboardMode::Agent {
                return respond_error(
                    stream,
                    409,
                    "this is a recording: use the label and pause buttons",
                );
            }
            let stop = req.path == "/stop";
            shared.request(stop);
            log::warn!(
                "dashboard: operator {} from {}",
                if stop { "STOP" } else { "resume" },
                stream
                    .peer_addr()
                    .map_or("?".to_string(), |a| a.to_string())
            );
            respond_json(stream, 200, &json!({ "ok": true, "stop": stop }))
        }
        p if post && p.starts_with("/label/") => {
            if let Err((code, m)) = authorise(shared, req) {
                return respond_error(stream, code, &m);
            }
            let name = &p["/label/".len()..];
            let Some(ev) = label_event(name) else {
                return respond_error(
                    stream,
                    404,
                    &format!(
                        "unknown label {name:?} (left, straight, right, blocked, discard, pause)"
                    ),
                );
            };
            let tx = shared
                .labels
                .lock()
                .unwrap_or_else(|e| e.into_inner())
                .clone();
            let Some(tx) = tx else {
                return respond_error(
                    stream,
                    409,
                    "labels do not come from the dashboard here (navcam capture --labels web)",
                );
            };
            if tx.send(ev).is_err() {
                return respond_error(stream, 409, "the recording has ended");
            }
            if let Ok(mut c) = shared.capture.lock() {
                c.labels_sent += 1;
            }
            respond_json(stream, 200, &json!({ "ok": true, "label": name }))
        }
        "/" | "/index.html" | "/status.json" | "/frame.jpg" | "/stream.mjpg" | "/stop"
        | "/resume" => respond_error(stream, 405, &format!("{} not allowed here", req.method)),
        p if p.starts_with("/label/") => respond_error(stream, 405, "labels are POSTed"),
        p => respond_error(stream, 404, &format!("no page {p:?}")),
    }
}

fn label_event(name: &str) -> Option<LabelEvent> {
    Some(match name {
        "left" => LabelEvent::Label(Label::Left),
        "straight" => LabelEvent::Label(Label::Straight),
        "right" => LabelEvent::Label(Label::Right),
        "blocked" => LabelEvent::Label(Label::Blocked),
        "discard" => LabelEvent::Discard,
        "pause" => LabelEvent::TogglePause,
        _ => return None,
    })
}

/// The token check: `X-Navcam-Token` header or `token` form field, compared in constant time.
fn authorise(shared: &Shared, req: &Request) -> Result<(), (u16, String)> {
    let want = shared.cfg.token.as_bytes();
    if want.is_empty() {
        return Err((
            403,
            "control is disabled: no token in the [dashboard] section of the config".into(),
        ));
    }
    let form_token = form_urlencoded::parse(&req.body)
        .find(|(k, _)| k == "token")
        .map(|(_, v)| v.into_owned());
    let given = req
        .header("x-navcam-token")
        .map(str::to_string)
        .or(form_token);
    let ok = given.is_some_and(|g| {
        let g = g.as_bytes();
        g.len() == want.len() && g.iter().zip(want).fold(0u8, |acc, (a, b)| acc | (a ^ b)) == 0
    });
    if ok {
        Ok(())
    } else {
        Err((401, "wrong or missing token".into()))
    }
}

/// Waits up to `max` for a JPEG newer than `after`.
fn wait_jpeg(shared: &Shared, after: Option<u64>, max: Duration) -> Option<Jpeg> {
    let mut j = shared.jpeg.lock().unwrap_or_else(|e| e.into_inner());
    let end = std::time::Instant::now() + max;
    loop {
        if let Some(cur) = j.as_ref() {
            if after.is_none_or(|a| cur.seq != a) {
                return Some(cur.clone());
            }
        }
        let now = std::time::Instant::now();
        if now >= end || shared.quit.load(Ordering::SeqCst) {
            return None;
        }
        j = shared
            .jpeg_cv
            .wait_timeout(j, end - now)
            .unwrap_or_else(|e| e.into_inner())
            .0;
    }
}

/// `multipart/x-mixed-replace`: the newest JPEG whenever there is a new one (frames that
/// arrive while this viewer is still writing are skipped), the last one again every
/// [`RESEND`]. Ends when a write fails or times out (a viewer that stopped reading).
fn stream_mjpeg(stream: &mut TcpStream, shared: &Shared) -> std::io::Result<()> {
    shared.viewers.fetch_add(1, Ordering::SeqCst);
    let _viewer = Counted(&shared.viewers);
    write!(
        stream,
        "HTTP/1.1 200 OK\r\nContent-Type: multipart/x-mixed-replace; boundary={BOUNDARY}\r\n\
         Cache-Control: no-store\r\nConnection: close\r\n\r\n"
    )?;
    let mut last: Option<u64> = None;
    loop {
        let j = match wait_jpeg(shared, last, RESEND) {
            Some(j) => j,
            None if shared.quit.load(Ordering::SeqCst) => return Ok(()),
            None => match shared
                .jpeg
                .lock()
                .unwrap_or_else(|e| e.into_inner())
                .clone()
            {
                Some(j) => j,
                None => continue,
            },
        };
        last = Some(j.seq);
        write!(
            stream,
            "--{BOUNDARY}\r\nContent-Type: image/jpeg\r\nContent-Length: {}\r\nX-Frame-Seq: {}\r\n\r\n",
            j.bytes.len(),
            j.seq
        )?;
        stream.write_all(&j.bytes)?;
        stream.write_all(b"\r\n")?;
        stream.flush()?;
    }
}

fn robot_text(r: Option<RobotState>) -> &'static str {
    match r {
        None => "no frame yet",
        Some(RobotState::Idle) => "idle",
        Some(RobotState::Moving) => "moving",
        Some(RobotState::Unknown) => "unknown (no ack)",
    }
}

fn command_text(c: &Command) -> String {
    match c {
        Command::Move(m) => format!("Move {:+} deg {} mm", m.turn_deg, m.forward_mm),
        Command::Stop => "Stop".into(),
    }
}

/// The `/status.json` document.
fn status(shared: &Shared) -> Value {
    let token_set = !shared.cfg.token.is_empty();
    let mut v = json!({
        "mode": match shared.mode { DashboardMode::Agent => "agent", DashboardMode::Capture => "capture" },
        "uptime_s": shared.started.elapsed().as_secs_f64(),
        "control": {
            "enabled": token_set,
            "message": if token_set {
                "control needs the token from the config's [dashboard] section"
            } else {
                "control disabled: set token in the config's [dashboard] section"
            },
        },
        "server": {
            "clients": shared.clients.load(Ordering::SeqCst),
            "viewers": shared.viewers.load(Ordering::SeqCst),
            "max_clients": shared.cfg.max_clients,
            "rejected": shared.rejected.load(Ordering::Relaxed),
            "skipped_updates": shared.skipped_updates.load(Ordering::Relaxed),
            "jpeg_seq": shared.jpeg.lock().unwrap_or_else(|e| e.into_inner()).as_ref().map(|j| j.seq),
        },
        "operator": {
            "stops": shared.operator_stops.load(Ordering::Relaxed),
            "resumes": shared.operator_resumes.load(Ordering::Relaxed),
            "pending": shared.control.load(Ordering::SeqCst) != CONTROL_NONE,
            "taken": match shared.operator_state.load(Ordering::SeqCst) {
                CONTROL_STOP => "stop",
                CONTROL_RESUME => "resume",
                _ => "none",
            },
        },
    });
    match shared.mode {
        DashboardMode::Agent => {
            let a = *shared.agent.lock().unwrap_or_else(|e| e.into_inner());
            let ms = |d: Duration| (d.as_secs_f64() * 1e4).round() / 10.0;
            let s = a.stats;
            let l = a.link;
            v["agent"] = json!({
                "frame_seq": a.seq,
                "age_ms": a.updated.map(|t| t.elapsed().as_millis() as u64),
                "decision": a.decision.map(|d| action_text(&d.action)),
                "stop": a.decision.map(|d| d.is_stop()),
                "reason": a.decision.map(|d| d.reason.to_string()),
                "last_sent": a.sent.as_ref().map(command_text),
                "paused": match shared.operator_state.load(Ordering::SeqCst) {
                    CONTROL_STOP => true,
                    CONTROL_RESUME => false,
                    _ => a.paused,
                },
                "robot": robot_text(a.robot),
                "timings_ms": {
                    "rectify": ms(a.timings.rectify),
                    "stereo": ms(a.timings.stereo),
                    "segment": ms(a.timings.segment),
                    "classify": ms(a.timings.classify),
                    "e2e": ms(a.e2e),
                },
                "stats": {
                    "frames": s.frames, "dropped": s.dropped, "source_errors": s.source_errors,
                    "moves_sent": s.moves_sent, "stops_sent": s.stops_sent,
                    "decisions_move": s.decisions_move, "decisions_stop": s.decisions_stop,
                    "faults": s.faults, "moves_done": s.moves_done, "moves_failed": s.moves_failed,
                    "refused": s.refused, "no_acks": s.no_acks,
                },
                "link": {
                    "commands": l.commands, "datagrams_sent": l.datagrams_sent,
                    "send_errors": l.send_errors, "retransmissions": l.retransmissions,
                    "heartbeats": l.heartbeats, "acks": l.acks, "statuses": l.statuses,
                    "stray_acks": l.stray_acks, "no_acks": l.no_acks, "abandoned": l.abandoned,
                    "rejected": l.rejected.iter().sum::<u32>(),
                },
            });
        }
        DashboardMode::Capture => {
            let c = *shared.capture.lock().unwrap_or_else(|e| e.into_inner());
            let web = shared
                .labels
                .lock()
                .unwrap_or_else(|e| e.into_inner())
                .is_some();
            v["capture"] = json!({
                "frame_seq": c.seq,
                "pairs": c.pairs,
                "age_ms": c.updated.map(|t| t.elapsed().as_millis() as u64),
                "recording": if web { json!(c.recording) } else { Value::Null },
                "labels_from_page": web,
                "last_label": c.latched.map(|e| match e {
                    LabelEvent::Label(l) => format!("{l:?}"),
                    LabelEvent::Discard => "Discard".into(),
                    LabelEvent::TogglePause => "Pause".into(),
                    LabelEvent::Quit => "Quit".into(),
                }),
                "labels_sent": c.labels_sent,
            });
        }
    }
    if let Some(f) = shared
        .extra
        .lock()
        .unwrap_or_else(|e| e.into_inner())
        .as_ref()
    {
        v["extra"] = f();
    }
    v
}
