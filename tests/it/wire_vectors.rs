//! Golden byte vectors of the wire protocol (`tests/data/wire_vectors.json`), shared with the
//! Pepper bridge's tests (`deploy/pepper/test_bridge.py`). For every message kind the file
//! holds the decoded fields and the exact datagram under a fixed key; this test checks that
//! encoding the fields gives the bytes and decoding the bytes gives the fields, and that each
//! invalid vector is rejected for its stated reason. The file also holds Pepper's front laser
//! readings as `navcam::range` computes them from hit points, which the bridge's own
//! reduction must match.
//!
//! Regenerate (only when the format changes on purpose, with a version bump):
//! `cargo test --test it -- --ignored wire_vectors::regenerate`

use navcam::nav::MoveCmd;
use navcam::wire::{
    Ack, Body, Direction, FailReason, Key, LinkKeys, MAX_DATAGRAM, MotionState, Outcome,
    RefuseReason, Repr, Status, TAG_LEN,
};
use serde_json::{Value, json};
use std::path::PathBuf;

fn path() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/data/wire_vectors.json")
}

/// The fixed test key: bytes 0x00, 0x01, ..., 0x1f.
fn key() -> Key {
    Key::from_bytes(std::array::from_fn(|i| i as u8))
}

fn hex16(v: u64) -> String {
    format!("{v:016x}")
}

fn dir_name(d: Direction) -> &'static str {
    match d {
        Direction::AgentToRobot => "agent_to_robot",
        Direction::RobotToAgent => "robot_to_agent",
    }
}

fn body_to_json(b: &Body) -> Value {
    match b {
        Body::Move(m) => {
            json!({"kind": "move", "turn_deg": m.turn_deg, "forward_mm": m.forward_mm})
        }
        Body::Stop => json!({"kind": "stop"}),
        Body::Heartbeat => json!({"kind": "heartbeat"}),
        Body::Ack(a) => json!({
            "kind": "ack", "session": hex16(a.session), "seq": a.seq,
            "outcome": a.outcome.name(), "reason": a.outcome.reason(),
            "front_mm": a.front_mm,
        }),
        Body::Status(s) => json!({
            "kind": "status", "state": s.state.name(), "session": hex16(s.session), "seq": s.seq,
            "executed": s.executed, "rejected": s.rejected, "watchdog_stops": s.watchdog_stops,
        }),
    }
}

fn hex_u64(v: &Value) -> u64 {
    u64::from_str_radix(v.as_str().expect("hex string"), 16).expect("16 hex digits")
}

fn body_from_json(v: &Value) -> Body {
    let u = |k: &str| v[k].as_u64().unwrap_or_else(|| panic!("{k} in {v}"));
    match v["kind"].as_str().unwrap() {
        "move" => Body::Move(MoveCmd {
            turn_deg: v["turn_deg"].as_i64().unwrap() as i8,
            forward_mm: u("forward_mm") as u16,
        }),
        "stop" => Body::Stop,
        "heartbeat" => Body::Heartbeat,
        "ack" => {
            let reason = v["reason"].as_str();
            let outcome = match v["outcome"].as_str().unwrap() {
                "done" => Outcome::Done,
                "refused" => Outcome::Refused(
                    *RefuseReason::ALL
                        .iter()
                        .find(|r| Some(r.name()) == reason)
                        .unwrap(),
                ),
                "failed" => Outcome::Failed(
                    *FailReason::ALL
                        .iter()
                        .find(|r| Some(r.name()) == reason)
                        .unwrap(),
                ),
                o => panic!("outcome {o}"),
            };
            let front_mm = (!v["front_mm"].is_null()).then(|| {
                let a = v["front_mm"]
                    .as_array()
                    .expect("front_mm: null or 7 numbers");
                assert_eq!(a.len(), 7, "front_mm in {v}");
                std::array::from_fn(|i| a[i].as_u64().expect("mm") as u16)
            });
            Body::Ack(Ack {
                session: hex_u64(&v["session"]),
                seq: u("seq"),
                outcome,
                front_mm,
            })
        }
        "status" => Body::Status(Status {
            state: match v["state"].as_str().unwrap() {
                "idle" => MotionState::Idle,
                "moving" => MotionState::Moving,
                s => panic!("state {s}"),
            },
            session: hex_u64(&v["session"]),
            seq: u("seq"),
            executed: u("executed") as u32,
            rejected: u("rejected") as u32,
            watchdog_stops: u("watchdog_stops") as u32,
        }),
        k => panic!("kind {k}"),
    }
}

fn encode(keys: &LinkKeys, r: &Repr) -> Vec<u8> {
    let mut buf = [0u8; MAX_DATAGRAM];
    let n = r.encode(keys, &mut buf).unwrap();
    buf[..n].to_vec()
}

/// The messages the file holds: every body kind, every outcome and reason, both states, and
/// varints of every length class.
fn messages() -> Vec<(&'static str, Repr)> {
    let s = 0x0123_4567_89ab_cdef;
    let seq = 1_700_000_000_000_000;
    let robot = 0xfedc_ba98_7654_3210;
    let mv = |t, f| {
        Body::Move(MoveCmd {
            turn_deg: t,
            forward_mm: f,
        })
    };
    let ack = |o| {
        Body::Ack(Ack {
            session: s,
            seq,
            outcome: o,
            front_mm: None,
        })
    };
    let mut v = vec![
        ("move_left_30_forward_0", Repr::new(s, seq, mv(30, 0))),
        (
            "move_right_30_forward_1000",
            Repr::new(s, seq + 1, mv(-30, 1000)),
        ),
        ("move_straight_500", Repr::new(s, seq + 2, mv(0, 500))),
        ("move_small_numbers", Repr::new(1, 1, mv(-10, 127))),
        (
            "move_max_numbers",
            Repr::new(u64::MAX, u64::MAX, mv(20, 128)),
        ),
        ("stop", Repr::new(s, seq + 3, Body::Stop)),
        ("heartbeat", Repr::new(s, seq + 4, Body::Heartbeat)),
        ("ack_done", Repr::new(robot, seq + 100, ack(Outcome::Done))),
        (
            "ack_done_front_range",
            Repr::new(
                robot,
                seq + 130,
                Body::Ack(Ack {
                    session: s,
                    seq,
                    outcome: Outcome::Done,
                    front_mm: Some([1556, 1556, 900, 420, 127, 128, 0]),
                }),
            ),
        ),
        (
            "ack_failed_front_range_max",
            Repr::new(
                u64::MAX,
                u64::MAX,
                Body::Ack(Ack {
                    session: u64::MAX,
                    seq: u64::MAX,
                    outcome: Outcome::Failed(FailReason::Internal),
                    front_mm: Some([u16::MAX; 7]),
                }),
            ),
        ),
    ];
    for (i, r) in RefuseReason::ALL.iter().enumerate() {
        v.push((
            [
                "ack_refused_busy",
                "ack_refused_superseded",
                "ack_refused_out_of_range",
                "ack_refused_not_ready",
            ][i],
            Repr::new(robot, seq + 101 + i as u64, ack(Outcome::Refused(*r))),
        ));
    }
    for (i, f) in FailReason::ALL.iter().enumerate() {
        v.push((
            [
                "ack_failed_watchdog",
                "ack_failed_preempted",
                "ack_failed_move_failed",
                "ack_failed_internal",
            ][i],
            Repr::new(robot, seq + 110 + i as u64, ack(Outcome::Failed(*f))),
        ));
    }
    v.push((
        "status_idle_fresh",
        Repr::new(
            robot,
            seq + 120,
            Body::Status(Status {
                state: MotionState::Idle,
                session: 0,
                seq: 0,
                executed: 0,
                rejected: 0,
                watchdog_stops: 0,
            }),
        ),
    ));
    v.push((
        "status_moving",
        Repr::new(
            robot,
            seq + 121,
            Body::Status(Status {
                state: MotionState::Moving,
                session: s,
                seq: seq + 2,
                executed: 42,
                rejected: 300,
                watchdog_stops: 2,
            }),
        ),
    ));
    v
}

/// Datagrams that must be rejected, with the reason's counter name.
fn invalid(keys: &LinkKeys) -> Vec<(&'static str, Direction, Vec<u8>, &'static str)> {
    const V: u8 = navcam::wire::VERSION;
    let a2r = Direction::AgentToRobot;
    let r2a = Direction::RobotToAgent;
    let good = encode(keys, &messages()[2].1);
    let tagged = |frame: &[u8], dir| {
        let mut v = frame.to_vec();
        v.extend_from_slice(&keys.tag(dir, frame));
        v
    };
    // A version-1 peer (before the Ack carried the range reading).
    let mut wrong_version = good.clone();
    wrong_version[0] = 1;
    let mut bad_mac = good.clone();
    bad_mac[good.len() - 1] ^= 0x80;
    let mut trailing = good.clone();
    trailing.push(0);
    let other = LinkKeys::new(&Key::from_bytes([0xee; 32]));
    vec![
        ("wrong_version", a2r, wrong_version, "wrong_version"),
        ("bad_mac_flipped_tag_bit", a2r, bad_mac, "bad_mac"),
        (
            "bad_mac_other_key",
            a2r,
            encode(&other, &messages()[2].1),
            "bad_mac",
        ),
        (
            "truncated_tag",
            a2r,
            good[..good.len() - 1].to_vec(),
            "truncated",
        ),
        ("truncated_tiny", a2r, good[..3].to_vec(), "truncated"),
        ("trailing_byte", a2r, trailing, "trailing_bytes"),
        ("oversized", a2r, vec![1; MAX_DATAGRAM + 1], "oversized"),
        (
            "ack_sent_to_robot",
            a2r,
            encode(keys, &messages()[7].1),
            "wrong_direction",
        ),
        (
            "move_sent_to_agent",
            Direction::RobotToAgent,
            good.clone(),
            "wrong_direction",
        ),
        (
            "unknown_body_tag",
            a2r,
            tagged(&[V, 5, 7, 9], a2r),
            "malformed",
        ),
        (
            "overlong_varint",
            a2r,
            tagged(&[V, 5, 0x87, 0x00, 1], a2r),
            "malformed",
        ),
        (
            "forward_over_u16",
            a2r,
            tagged(&[V, 5, 7, 0, 0, 0xff, 0xff, 0x7f], a2r),
            "malformed",
        ),
        (
            "turn_15_authenticated",
            a2r,
            tagged(&[V, 5, 7, 0, 15, 0], a2r),
            "out_of_range",
        ),
        (
            "forward_1001_authenticated",
            a2r,
            tagged(&[V, 5, 7, 0, 0, 0xe9, 0x07], a2r),
            "out_of_range",
        ),
        // An Ack (session 1, seq 1, done) whose range reading is neither absent (0) nor
        // present (1).
        (
            "ack_front_range_bad_option",
            r2a,
            tagged(&[V, 5, 7, 3, 1, 1, 0, 2], r2a),
            "malformed",
        ),
        // Present, but only two of the seven values before the tag.
        (
            "ack_front_range_short",
            r2a,
            tagged(&[V, 5, 7, 3, 1, 1, 0, 1, 0x80, 0x01, 0x05], r2a),
            "malformed",
        ),
    ]
}

fn generate() -> Value {
    let keys = LinkKeys::new(&key());
    let valid: Vec<Value> = messages()
        .iter()
        .map(|(name, r)| {
            json!({
                "name": name,
                "direction": dir_name(r.body.kind().direction()),
                "session": hex16(r.session),
                "seq": r.seq,
                "body": body_to_json(&r.body),
                "hex": hex::encode(encode(&keys, r)),
            })
        })
        .collect();
    let bad: Vec<Value> = invalid(&keys)
        .into_iter()
        .map(|(name, dir, bytes, reason)| {
            json!({"name": name, "direction": dir_name(dir), "hex": hex::encode(bytes), "reason": reason})
        })
        .collect();
    json!({
        "about": "navcam wire protocol golden vectors; see src/wire/mod.rs for the layout. \
                  Regenerate with: cargo test --test it -- --ignored wire_vectors::regenerate",
        "version": navcam::wire::VERSION,
        "tag_len": TAG_LEN,
        "max_datagram": MAX_DATAGRAM,
        "front_range": front_range_vectors(),
        "key_hex": hex::encode(key().as_bytes()),
        "key_derivation": {
            "agent_to_robot": "HMAC-SHA256(key, 'navcam wire v1 agent->robot')",
            "robot_to_agent": "HMAC-SHA256(key, 'navcam wire v1 robot->agent')",
        },
        "valid": valid,
        "invalid": bad,
    })
}

/// Pepper's front laser as both sides reduce it (`navcam::range`, the bridge's
/// `front_reading_mm`): the fan's reach, and hit points (base frame, metres) with the reading in
/// whole millimetres (rounded down) that they give.
fn front_range_vectors() -> Value {
    let fan = navcam::range::Fan::PEPPER;
    let cases: Vec<Vec<(f32, f32)>> = vec![
        vec![],
        vec![(1.0, 0.0)],
        vec![(0.9, 0.4), (0.45, -0.1)],
        vec![(0.3, 0.28), (1.2, -0.5), (0.7, 0.05), (5.0, 0.0)],
    ];
    let readings: Vec<Value> = cases
        .into_iter()
        .map(|hits| {
            let mm = fan
                .reading(hits.iter().copied())
                .map(|m| (m * 1000.0).floor() as u32);
            json!({"hits": hits, "reading_mm": mm})
        })
        .collect();
    json!({
        "reach_mm": (fan.max_reading_m() * 1000.0).round() as u32,
        "readings": readings,
    })
}

fn load() -> Value {
    let text = std::fs::read_to_string(path()).expect("tests/data/wire_vectors.json exists");
    serde_json::from_str(&text).expect("valid JSON")
}

/// The generator: `cargo test --test it -- --ignored wire_vectors::regenerate`.
#[test]
#[ignore = "writes tests/data/wire_vectors.json; run on purpose"]
fn regenerate() {
    let text = serde_json::to_string_pretty(&generate()).unwrap() + "\n";
    std::fs::write(path(), text).unwrap();
}

#[test]
fn encoding_the_fields_gives_the_golden_bytes() {
    let file = load();
    let keys = LinkKeys::new(&Key::from_hex(file["key_hex"].as_str().unwrap()).unwrap());
    assert_eq!(file["max_datagram"], MAX_DATAGRAM);
    assert_eq!(file["front_range"], front_range_vectors());
    let valid = file["valid"].as_array().unwrap();
    assert_eq!(valid.len(), messages().len());
    for v in valid {
        let r = Repr::new(
            hex_u64(&v["session"]),
            v["seq"].as_u64().unwrap(),
            body_from_json(&v["body"]),
        );
        assert_eq!(hex::encode(encode(&keys, &r)), v["hex"], "{}", v["name"]);
    }
}

#[test]
fn decoding_the_golden_bytes_gives_the_fields() {
    let file = load();
    let keys = LinkKeys::new(&Key::from_hex(file["key_hex"].as_str().unwrap()).unwrap());
    let mut kinds = std::collections::BTreeSet::new();
    for v in file["valid"].as_array().unwrap() {
        let bytes = hex::decode(v["hex"].as_str().unwrap()).unwrap();
        let dir = match v["direction"].as_str().unwrap() {
            "agent_to_robot" => Direction::AgentToRobot,
            _ => Direction::RobotToAgent,
        };
        let r = Repr::decode(&keys, dir, &bytes).unwrap_or_else(|e| panic!("{}: {e}", v["name"]));
        assert_eq!(hex16(r.session), v["session"], "{}", v["name"]);
        assert_eq!(r.seq, v["seq"].as_u64().unwrap(), "{}", v["name"]);
        assert_eq!(body_to_json(&r.body), v["body"], "{}", v["name"]);
        kinds.insert(v["body"]["kind"].as_str().unwrap().to_string());
    }
    assert_eq!(kinds.len(), 5, "every body kind has a vector: {kinds:?}");
}

#[test]
fn invalid_vectors_are_rejected_for_their_reason() {
    let file = load();
    let keys = LinkKeys::new(&Key::from_hex(file["key_hex"].as_str().unwrap()).unwrap());
    for v in file["invalid"].as_array().unwrap() {
        let bytes = hex::decode(v["hex"].as_str().unwrap()).unwrap();
        let dir = match v["direction"].as_str().unwrap() {
            "agent_to_robot" => Direction::AgentToRobot,
            _ => Direction::RobotToAgent,
        };
        let e = Repr::decode(&keys, dir, &bytes).expect_err(v["name"].as_str().unwrap());
        assert_eq!(e.reason().name(), v["reason"], "{}: {e}", v["name"]);
    }
}

#[test]
fn the_file_is_what_the_generator_makes() {
    // Catches hand edits and format drift (regenerate deliberately, see the module docs).
    assert_eq!(load(), generate());
}
