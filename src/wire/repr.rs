//! Typed messages ([`Repr`], [`Body`]) and their encoding into and decoding from caller-owned
//! fixed-size buffers, with the truncated HMAC tag. The byte layout is documented in the
//! parent module.

use super::key::LinkKeys;
use crate::nav::{HEADINGS_DEG, MAX_FORWARD_MM, MoveCmd};
use postcard::experimental::max_size::MaxSize;
use serde::{Deserialize, Serialize};
use std::fmt;

/// Protocol version, the first byte of every datagram (2: the Ack carries the robot's front
/// range reading).
pub const VERSION: u8 = 2;
/// Length of the truncated HMAC-SHA256 tag at the end of every datagram.
pub const TAG_LEN: usize = 16;
/// The shortest possible datagram: version, one-byte session, one-byte seq, one-byte body tag
/// and the tag.
pub const HEADER_MIN_LEN: usize = 4 + TAG_LEN;
/// The longest datagram navcam ever sends or accepts, in bytes.
pub const MAX_DATAGRAM: usize = Frame::POSTCARD_MAX_SIZE + TAG_LEN;

// `MoveCmd` lives in `nav` (the shared vocabulary); its postcard size bound is stated here so
// the shared file stays free of wire concerns.
impl MaxSize for MoveCmd {
    const POSTCARD_MAX_SIZE: usize = i8::POSTCARD_MAX_SIZE + u16::POSTCARD_MAX_SIZE;
}

/// Which way a datagram travels. Each direction has its own MAC key and its own body kinds.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Direction {
    /// Commands: Move, Stop, Heartbeat.
    AgentToRobot,
    /// Reports: Ack, Status.
    RobotToAgent,
}

impl fmt::Display for Direction {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Direction::AgentToRobot => "agent->robot",
            Direction::RobotToAgent => "robot->agent",
        })
    }
}

/// Why the robot refused a command without starting it.
#[derive(
    Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize, MaxSize, PartialOrd, Ord,
)]
pub enum RefuseReason {
    /// Another move is running; send Stop first or wait for its Ack.
    Busy,
    /// A newer command from the same session was already handled.
    Superseded,
    /// A field was out of range (authenticated, so the sender has a bug).
    OutOfRange,
    /// The robot cannot move now (not awake, collision protection could not be enabled).
    NotReady,
}

/// Why a started move did not finish.
#[derive(
    Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize, MaxSize, PartialOrd, Ord,
)]
pub enum FailReason {
    /// The robot stopped because it heard nothing valid from the agent for too long.
    Watchdog,
    /// A Stop command ended the move.
    Preempted,
    /// The motion controller gave up (`ALMotion/MoveFailed`: obstacle, collision protection).
    MoveFailed,
    /// Any other failure on the robot side.
    Internal,
}

/// The result of a command, as reported in an [`Ack`].
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize, MaxSize)]
pub enum Outcome {
    Done,
    Refused(RefuseReason),
    Failed(FailReason),
}

/// Robot → agent: the final answer to one command.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize, MaxSize)]
pub struct Ack {
    /// The agent session whose command this answers.
    pub session: u64,
    /// The command's sequence number.
    pub seq: u64,
    pub outcome: Outcome,
    /// The robot's own front range reading where the command left it ([`crate::range`]): per
    /// heading of [`HEADINGS_DEG`], millimetres from the robot's centre to the nearest point
    /// its range sensor hit in that heading's corridor, the sensor's reach where it hit
    /// nothing. `None` from a robot without one (and in Acks that are not for a motion).
    pub front_mm: Option<[u16; 7]>,
}

/// Whether the robot is executing a motion.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize, MaxSize)]
pub enum MotionState {
    Idle,
    Moving,
}

impl RefuseReason {
    pub const ALL: [RefuseReason; 4] = [
        RefuseReason::Busy,
        RefuseReason::Superseded,
        RefuseReason::OutOfRange,
        RefuseReason::NotReady,
    ];

    /// snake_case name used in logs and JSON.
    pub fn name(self) -> &'static str {
        match self {
            RefuseReason::Busy => "busy",
            RefuseReason::Superseded => "superseded",
            RefuseReason::OutOfRange => "out_of_range",
            RefuseReason::NotReady => "not_ready",
        }
    }
}

impl FailReason {
    pub const ALL: [FailReason; 4] = [
        FailReason::Watchdog,
        FailReason::Preempted,
        FailReason::MoveFailed,
        FailReason::Internal,
    ];

    /// snake_case name used in logs and JSON.
    pub fn name(self) -> &'static str {
        match self {
            FailReason::Watchdog => "watchdog",
            FailReason::Preempted => "preempted",
            FailReason::MoveFailed => "move_failed",
            FailReason::Internal => "internal",
        }
    }
}

impl Outcome {
    /// `"done"`, `"refused"` or `"failed"`.
    pub fn name(self) -> &'static str {
        match self {
            Outcome::Done => "done",
            Outcome::Refused(_) => "refused",
            Outcome::Failed(_) => "failed",
        }
    }

    /// The reason's name for Refused and Failed.
    pub fn reason(self) -> Option<&'static str> {
        match self {
            Outcome::Done => None,
            Outcome::Refused(r) => Some(r.name()),
            Outcome::Failed(f) => Some(f.name()),
        }
    }
}

impl MotionState {
    pub fn name(self) -> &'static str {
        match self {
            MotionState::Idle => "idle",
            MotionState::Moving => "moving",
        }
    }
}

/// Robot → agent: the robot's state, sent in answer to heartbeats, to duplicates of a running
/// command, and when a move starts.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize, MaxSize)]
pub struct Status {
    pub state: MotionState,
    /// Session of the running motion (Moving) or of the last motion command (Idle); 0 if none.
    pub session: u64,
    /// Sequence number of that command; 0 if none.
    pub seq: u64,
    /// Commands executed (moves started and stops) since the robot started.
    pub executed: u32,
    /// Datagrams rejected, all reasons together.
    pub rejected: u32,
    /// Moves stopped by the watchdog.
    pub watchdog_stops: u32,
}

/// A message body. The variant order is the wire's body tag (0..=4): never reorder.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize, MaxSize)]
pub enum Body {
    /// Turn in place, then walk straight ahead.
    Move(MoveCmd),
    /// Stop now (preempts a running move).
    Stop,
    /// "I am still here": keeps the robot's watchdog from stopping a running move.
    Heartbeat,
    Ack(Ack),
    Status(Status),
}

/// The kind of a [`Body`], for errors and counters.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum BodyKind {
    Move,
    Stop,
    Heartbeat,
    Ack,
    Status,
}

impl BodyKind {
    pub fn name(self) -> &'static str {
        match self {
            BodyKind::Move => "move",
            BodyKind::Stop => "stop",
            BodyKind::Heartbeat => "heartbeat",
            BodyKind::Ack => "ack",
            BodyKind::Status => "status",
        }
    }

    /// The direction this kind of body travels in.
    pub fn direction(self) -> Direction {
        match self {
            BodyKind::Move | BodyKind::Stop | BodyKind::Heartbeat => Direction::AgentToRobot,
            BodyKind::Ack | BodyKind::Status => Direction::RobotToAgent,
        }
    }
}

impl fmt::Display for BodyKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl Body {
    pub fn kind(&self) -> BodyKind {
        match self {
            Body::Move(_) => BodyKind::Move,
            Body::Stop => BodyKind::Stop,
            Body::Heartbeat => BodyKind::Heartbeat,
            Body::Ack(_) => BodyKind::Ack,
            Body::Status(_) => BodyKind::Status,
        }
    }

    /// Checks value ranges: the field name and offending value if one is out of range.
    fn check_ranges(&self) -> Result<(), (&'static str, i64)> {
        if let Body::Move(m) = self
            && m.validate().is_err()
        {
            // `MoveCmd::validate` is the rule; name the field it objected to.
            return Err(if !HEADINGS_DEG.contains(&(m.turn_deg as i32)) {
                ("turn_deg", m.turn_deg as i64)
            } else {
                debug_assert!(m.forward_mm > MAX_FORWARD_MM);
                ("forward_mm", m.forward_mm as i64)
            });
        }
        Ok(())
    }
}

/// One message: who sent it (session), its sequence number, and the body.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct Repr {
    pub session: u64,
    pub seq: u64,
    pub body: Body,
}

/// The postcard-encoded part of a datagram (everything before the tag).
#[derive(Serialize, Deserialize, MaxSize)]
struct Frame {
    version: u8,
    session: u64,
    seq: u64,
    body: Body,
}

/// Why a datagram was rejected, for counters (`as_index` indexes [`RejectReason::ALL`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum RejectReason {
    /// Longer than [`MAX_DATAGRAM`].
    Oversized,
    /// Shorter than its own structure plus the tag.
    Truncated,
    /// First byte is not [`VERSION`].
    WrongVersion,
    /// Not a valid (canonical) postcard encoding of a frame.
    Malformed,
    /// Bytes left over after the tag.
    TrailingBytes,
    /// A body kind that does not travel in this direction (e.g. an Ack sent to the robot).
    WrongDirection,
    /// The MAC does not match: forged, corrupted, or another key.
    BadMac,
    /// Authenticated, but a field is out of range.
    OutOfRange,
    /// Sequence number already seen in this session (a replay or network duplicate).
    Replay,
    /// Sequence number below this session's replay window.
    Stale,
    /// Unknown session whose sequence number is not above the robot's floor: an old session
    /// replayed after it was forgotten, or after a restart.
    StaleSession,
}

impl RejectReason {
    pub const ALL: [RejectReason; 11] = [
        RejectReason::Oversized,
        RejectReason::Truncated,
        RejectReason::WrongVersion,
        RejectReason::Malformed,
        RejectReason::TrailingBytes,
        RejectReason::WrongDirection,
        RejectReason::BadMac,
        RejectReason::OutOfRange,
        RejectReason::Replay,
        RejectReason::Stale,
        RejectReason::StaleSession,
    ];

    pub fn as_index(self) -> usize {
        self as usize
    }

    /// snake_case name used in logs and counters.
    pub fn name(self) -> &'static str {
        match self {
            RejectReason::Oversized => "oversized",
            RejectReason::Truncated => "truncated",
            RejectReason::WrongVersion => "wrong_version",
            RejectReason::Malformed => "malformed",
            RejectReason::TrailingBytes => "trailing_bytes",
            RejectReason::WrongDirection => "wrong_direction",
            RejectReason::BadMac => "bad_mac",
            RejectReason::OutOfRange => "out_of_range",
            RejectReason::Replay => "replay",
            RejectReason::Stale => "stale",
            RejectReason::StaleSession => "stale_session",
        }
    }
}

impl fmt::Display for RejectReason {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// A datagram that could not be accepted (or a message that could not be encoded).
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
pub enum WireError {
    #[error("datagram of {len} bytes is longer than the maximum of {MAX_DATAGRAM}")]
    Oversized { len: usize },
    #[error("datagram truncated: {len} bytes, needs at least {need}")]
    Truncated { len: usize, need: usize },
    #[error("protocol version {found}, expected {VERSION}")]
    WrongVersion { found: u8 },
    #[error("malformed datagram: {what}")]
    Malformed { what: &'static str },
    #[error("{extra} trailing bytes after the {TAG_LEN}-byte tag")]
    TrailingBytes { extra: usize },
    #[error("a {kind} body does not travel {expected}")]
    WrongDirection { kind: BodyKind, expected: Direction },
    #[error("bad MAC (forged, corrupted, or made with another key)")]
    BadMac,
    #[error("{field} = {value} is out of range (session {session:016x}, seq {seq})")]
    OutOfRange {
        session: u64,
        seq: u64,
        field: &'static str,
        value: i64,
    },
}

impl WireError {
    /// The counter this error is booked under.
    pub fn reason(&self) -> RejectReason {
        match self {
            WireError::Oversized { .. } => RejectReason::Oversized,
            WireError::Truncated { .. } => RejectReason::Truncated,
            WireError::WrongVersion { .. } => RejectReason::WrongVersion,
            WireError::Malformed { .. } => RejectReason::Malformed,
            WireError::TrailingBytes { .. } => RejectReason::TrailingBytes,
            WireError::WrongDirection { .. } => RejectReason::WrongDirection,
            WireError::BadMac => RejectReason::BadMac,
            WireError::OutOfRange { .. } => RejectReason::OutOfRange,
        }
    }
}

impl Repr {
    pub fn new(session: u64, seq: u64, body: Body) -> Repr {
        Repr { session, seq, body }
    }

    /// Encodes into `buf` and appends the tag for the body's direction; returns the length.
    /// Fails only for out-of-range values (an encoder never emits what a decoder refuses).
    pub fn encode(
        &self,
        keys: &LinkKeys,
        buf: &mut [u8; MAX_DATAGRAM],
    ) -> Result<usize, WireError> {
        if let Err((field, value)) = self.body.check_ranges() {
            return Err(WireError::OutOfRange {
                session: self.session,
                seq: self.seq,
                field,
                value,
            });
        }
        let n = self.encode_frame(&mut buf[..MAX_DATAGRAM - TAG_LEN]);
        let tag = keys.tag(self.body.kind().direction(), &buf[..n]);
        buf[n..n + TAG_LEN].copy_from_slice(&tag);
        Ok(n + TAG_LEN)
    }

    /// Postcard-encodes the frame (no tag) into `out`, which holds at least
    /// `Frame::POSTCARD_MAX_SIZE` bytes; returns the length.
    fn encode_frame(&self, out: &mut [u8]) -> usize {
        let frame = Frame {
            version: VERSION,
            session: self.session,
            seq: self.seq,
            body: self.body,
        };
        match postcard::to_slice(&frame, out) {
            Ok(used) => used.len(),
            // `out` has room for Frame::POSTCARD_MAX_SIZE bytes, and postcard's own size bound
            // says no frame is longer.
            Err(e) => unreachable!("postcard frame exceeded its MaxSize bound: {e}"),
        }
    }

    /// Decodes and authenticates a datagram expected to travel in direction `dir`.
    pub fn decode(keys: &LinkKeys, dir: Direction, data: &[u8]) -> Result<Repr, WireError> {
        let len = data.len();
        if len > MAX_DATAGRAM {
            return Err(WireError::Oversized { len });
        }
        if len < HEADER_MIN_LEN {
            // Name the version problem first when there is a first byte to judge.
            if let Some(&v) = data.first()
                && v != VERSION
            {
                return Err(WireError::WrongVersion { found: v });
            }
            return Err(WireError::Truncated {
                len,
                need: HEADER_MIN_LEN,
            });
        }
        if data[0] != VERSION {
            return Err(WireError::WrongVersion { found: data[0] });
        }
        let (frame, rest) = match postcard::take_from_bytes::<Frame>(data) {
            Ok(v) => v,
            Err(postcard::Error::DeserializeUnexpectedEnd) => {
                return Err(WireError::Truncated { len, need: len + 1 });
            }
            Err(postcard::Error::DeserializeBadVarint) => {
                return Err(WireError::Malformed {
                    what: "varint too long for its field",
                });
            }
            Err(postcard::Error::DeserializeBadEnum) => {
                return Err(WireError::Malformed {
                    what: "enum tag too large",
                });
            }
            Err(_) => {
                return Err(WireError::Malformed {
                    what: "unknown body, outcome, reason or state tag",
                });
            }
        };
        let body_len = len - rest.len();
        let repr = Repr {
            session: frame.session,
            seq: frame.seq,
            body: frame.body,
        };
        // Exactly one byte form per message: reject over-long varints and the like.
        let mut canon = [0u8; MAX_DATAGRAM];
        let n = repr.encode_frame(&mut canon[..MAX_DATAGRAM - TAG_LEN]);
        if canon[..n] != data[..body_len] {
            return Err(WireError::Malformed {
                what: "non-canonical encoding (over-long varint)",
            });
        }
        if rest.len() < TAG_LEN {
            return Err(WireError::Truncated {
                len,
                need: body_len + TAG_LEN,
            });
        }
        if rest.len() > TAG_LEN {
            return Err(WireError::TrailingBytes {
                extra: rest.len() - TAG_LEN,
            });
        }
        let kind = repr.body.kind();
        if kind.direction() != dir {
            return Err(WireError::WrongDirection {
                kind,
                expected: dir,
            });
        }
        if !keys.verify(dir, &data[..body_len], rest) {
            return Err(WireError::BadMac);
        }
        if let Err((field, value)) = repr.body.check_ranges() {
            return Err(WireError::OutOfRange {
                session: repr.session,
                seq: repr.seq,
                field,
                value,
            });
        }
        Ok(repr)
    }
}

#[cfg(test)]
mod tests {
    use super::super::Key;
    use super::*;

    fn keys() -> LinkKeys {
        LinkKeys::new(&Key::from_bytes([7; 32]))
    }

    fn enc(r: &Repr) -> Vec<u8> {
        let mut buf = [0u8; MAX_DATAGRAM];
        let n = r.encode(&keys(), &mut buf).unwrap();
        buf[..n].to_vec()
    }

    fn mv(turn: i8, fwd: u16) -> Body {
        Body::Move(MoveCmd {
            turn_deg: turn,
            forward_mm: fwd,
        })
    }

    #[test]
    fn max_datagram_is_the_largest_message() {
        let big = Repr::new(
            u64::MAX,
            u64::MAX,
            Body::Ack(Ack {
                session: u64::MAX,
                seq: u64::MAX,
                outcome: Outcome::Failed(FailReason::Internal),
                front_mm: Some([u16::MAX; 7]),
            }),
        );
        assert_eq!(enc(&big).len(), MAX_DATAGRAM);
        // Stated in the module docs and in deploy/pepper/navcam_bridge.py.
        assert_eq!(MAX_DATAGRAM, 82);
        let small = enc(&Repr::new(1, 1, Body::Stop));
        assert_eq!(small.len(), HEADER_MIN_LEN);
    }

    #[test]
    fn roundtrip_every_body() {
        let bodies = [
            mv(-30, 0),
            mv(30, 1000),
            Body::Stop,
            Body::Heartbeat,
            Body::Ack(Ack {
                session: 9,
                seq: 1 << 40,
                outcome: Outcome::Refused(RefuseReason::Busy),
                front_mm: None,
            }),
            Body::Ack(Ack {
                session: 9,
                seq: 3,
                outcome: Outcome::Failed(FailReason::MoveFailed),
                front_mm: None,
            }),
            Body::Ack(Ack {
                session: 9,
                seq: 4,
                outcome: Outcome::Done,
                front_mm: Some([0, 127, 128, 420, 1556, 16384, u16::MAX]),
            }),
            Body::Status(Status {
                state: MotionState::Idle,
                session: 0,
                seq: 0,
                executed: 1,
                rejected: 2,
                watchdog_stops: 3,
            }),
        ];
        for b in bodies {
            let r = Repr::new(0xdead_beef_0123_4567, 1_700_000_000_000_000, b);
            let bytes = enc(&r);
            let dir = b.kind().direction();
            assert_eq!(Repr::decode(&keys(), dir, &bytes), Ok(r));
        }
    }

    #[test]
    fn move_layout_matches_the_documented_table() {
        let bytes = enc(&Repr::new(0x81, 5, mv(-10, 300)));
        // version, session 0x81 = varint [0x81, 0x01], seq 5, Move tag 0, turn -10 as a raw
        // byte, forward 300 = varint [0xac, 0x02], then 16 tag bytes.
        assert_eq!(&bytes[..8], &[VERSION, 0x81, 0x01, 5, 0, 0xf6, 0xac, 0x02]);
        assert_eq!(bytes.len(), 8 + TAG_LEN);
    }

    #[test]
    fn ack_layout_matches_the_documented_table() {
        let ack = |front_mm| {
            enc(&Repr::new(
                5,
                6,
                Body::Ack(Ack {
                    session: 5,
                    seq: 1,
                    outcome: Outcome::Done,
                    front_mm,
                }),
            ))
        };
        // version, session 5, seq 6, Ack tag 3, acked session 5 and seq 1, Done 0, then the
        // range reading: 0 = none ...
        let none = ack(None);
        assert_eq!(&none[..8], &[VERSION, 5, 6, 3, 5, 1, 0, 0]);
        assert_eq!(none.len(), 8 + TAG_LEN);
        // ... or 1 and seven varints: 1556 = [0x94, 0x0c], 900 = [0x84, 0x07], 420 =
        // [0xa4, 0x03], 0 = [0].
        let some = ack(Some([1556, 1556, 900, 420, 900, 1556, 0]));
        assert_eq!(
            &some[..21],
            &[
                VERSION, 5, 6, 3, 5, 1, 0, 1, 0x94, 0x0c, 0x94, 0x0c, 0x84, 0x07, 0xa4, 0x03, 0x84,
                0x07, 0x94, 0x0c, 0
            ]
        );
        assert_eq!(some.len(), 21 + TAG_LEN);
        // A flag that is neither 0 nor 1 is malformed.
        let r2a = Direction::RobotToAgent;
        let e = Repr::decode(&keys(), r2a, &tagged(&[VERSION, 5, 6, 3, 5, 1, 0, 2], r2a));
        assert_eq!(e.unwrap_err().reason(), RejectReason::Malformed);
    }

    #[test]
    fn each_defect_gets_its_own_error() {
        let k = keys();
        let a2r = Direction::AgentToRobot;
        let good = enc(&Repr::new(42, 7, mv(10, 500)));
        assert!(Repr::decode(&k, a2r, &good).is_ok());

        // A version-1 peer's datagram.
        let mut v = good.clone();
        v[0] = 1;
        assert_eq!(
            Repr::decode(&k, a2r, &v),
            Err(WireError::WrongVersion { found: 1 })
        );

        let mut v = good.clone();
        *v.last_mut().unwrap() ^= 1;
        assert_eq!(Repr::decode(&k, a2r, &v), Err(WireError::BadMac));

        let other = LinkKeys::new(&Key::from_bytes([8; 32]));
        assert_eq!(Repr::decode(&other, a2r, &good), Err(WireError::BadMac));

        let mut v = good.clone();
        v.push(0);
        assert_eq!(
            Repr::decode(&k, a2r, &v),
            Err(WireError::TrailingBytes { extra: 1 })
        );

        for cut in 1..good.len() {
            let e = Repr::decode(&k, a2r, &good[..cut]).unwrap_err();
            assert!(
                matches!(e.reason(), RejectReason::Truncated | RejectReason::BadMac),
                "cut at {cut}: {e}"
            );
        }
        assert!(matches!(
            Repr::decode(&k, a2r, &good[..good.len() - 1]),
            Err(WireError::Truncated { .. })
        ));
        assert!(matches!(
            Repr::decode(&k, a2r, &[]),
            Err(WireError::Truncated { len: 0, .. })
        ));

        let big = vec![VERSION; MAX_DATAGRAM + 1];
        assert_eq!(
            Repr::decode(&k, a2r, &big),
            Err(WireError::Oversized {
                len: MAX_DATAGRAM + 1
            })
        );

        let status = enc(&Repr::new(
            42,
            8,
            Body::Ack(Ack {
                session: 42,
                seq: 7,
                outcome: Outcome::Done,
                front_mm: None,
            }),
        ));
        assert_eq!(
            Repr::decode(&k, a2r, &status),
            Err(WireError::WrongDirection {
                kind: BodyKind::Ack,
                expected: a2r
            })
        );
    }

    /// A key holder's buggy encoder: the bytes of a frame, tagged with the right key.
    fn tagged(frame: &[u8], dir: Direction) -> Vec<u8> {
        let mut v = frame.to_vec();
        v.extend_from_slice(&keys().tag(dir, frame));
        v
    }

    #[test]
    fn authenticated_out_of_range_values_name_the_field() {
        let a2r = Direction::AgentToRobot;
        // turn 15 (not a heading)
        let e = Repr::decode(&keys(), a2r, &tagged(&[VERSION, 42, 7, 0, 15, 0], a2r));
        assert_eq!(
            e,
            Err(WireError::OutOfRange {
                session: 42,
                seq: 7,
                field: "turn_deg",
                value: 15
            })
        );
        // forward 1001 = varint [0xe9, 0x07]
        let e = Repr::decode(
            &keys(),
            a2r,
            &tagged(&[VERSION, 42, 7, 0, 0, 0xe9, 0x07], a2r),
        );
        assert_eq!(
            e,
            Err(WireError::OutOfRange {
                session: 42,
                seq: 7,
                field: "forward_mm",
                value: 1001
            })
        );
        // Encoding refuses the same values.
        let r = Repr::new(1, 1, mv(15, 0));
        assert!(r.encode(&keys(), &mut [0; MAX_DATAGRAM]).is_err());
    }

    #[test]
    fn non_canonical_and_unknown_tags_are_malformed() {
        let a2r = Direction::AgentToRobot;
        // seq 7 written as the over-long varint [0x87, 0x00].
        let e = Repr::decode(&keys(), a2r, &tagged(&[VERSION, 42, 0x87, 0x00, 1], a2r));
        assert_eq!(e.unwrap_err().reason(), RejectReason::Malformed);
        // body tag 9 does not exist.
        let e = Repr::decode(&keys(), a2r, &tagged(&[VERSION, 42, 7, 9], a2r));
        assert_eq!(e.unwrap_err().reason(), RejectReason::Malformed);
        // forward_mm varint over 16 bits.
        let e = Repr::decode(
            &keys(),
            a2r,
            &tagged(&[VERSION, 42, 7, 0, 0, 0xff, 0xff, 0x7f], a2r),
        );
        assert_eq!(e.unwrap_err().reason(), RejectReason::Malformed);
    }

    #[test]
    fn directions_use_different_keys() {
        let k = keys();
        let frame = [1u8, 42, 7, 1];
        assert_ne!(
            k.tag(Direction::AgentToRobot, &frame),
            k.tag(Direction::RobotToAgent, &frame)
        );
    }
}
