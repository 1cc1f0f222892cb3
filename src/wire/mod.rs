//! The navcam wire protocol: typed messages ([`Repr`]) and their authenticated byte form.
//!
//! This module owns the datagram format spoken between the agent (the Pi) and the robot (the
//! Pepper bridge, or `navcam robot-sim`). It follows smoltcp's split: a [`Repr`] is the typed,
//! validated message; [`Repr::encode`] writes it into a caller-owned `[u8; MAX_DATAGRAM]` and
//! [`Repr::decode`] turns received bytes back into a `Repr` or a typed [`WireError`] naming
//! what was wrong. Nothing here allocates, touches a socket or reads a clock; the link layer
//! (`crate::link`) adds retransmission, replay windows and the watchdog.
//!
//! # Byte layout
//!
//! A datagram is a [postcard] encoding of the header and body, followed by a 16-byte tag.
//! postcard writes `u8` and `i8` as one raw byte, `u16`/`u32`/`u64` as LEB128 varints (7 bits
//! per byte, least significant group first, high bit = "more follows"), and an enum variant as
//! its index (a varint) followed by the variant's fields in declaration order. navcam has no
//! multi-byte signed field, so no zigzag coding appears on the wire.
//!
//! | offset | field        | encoding            | meaning                                     |
//! |--------|--------------|---------------------|---------------------------------------------|
//! | 0      | `version`    | u8, raw byte        | [`VERSION`] (currently 2)                   |
//! | 1      | `session`    | u64 varint, 1..10 B | sender's session id (random per process)    |
//! | ..     | `seq`        | u64 varint, 1..10 B | sender's sequence number, +1 per datagram   |
//! | ..     | `body` tag   | u32 varint (1 B)    | 0 Move, 1 Stop, 2 Heartbeat, 3 Ack, 4 Status |
//! | ..     | body fields  | see below           |                                             |
//! | len-16 | `tag`        | 16 raw bytes        | HMAC-SHA256(direction key, bytes 0..len-16), first 16 bytes |
//!
//! Body fields (agent → robot: Move, Stop, Heartbeat; robot → agent: Ack, Status):
//!
//! | body          | fields                                                                        |
//! |---------------|-------------------------------------------------------------------------------|
//! | 0 `Move`      | `turn_deg` i8 raw byte (-30..=30, step 10, + = left), `forward_mm` u16 varint (0..=1000) |
//! | 1 `Stop`      | none                                                                          |
//! | 2 `Heartbeat` | none                                                                          |
//! | 3 `Ack`       | `session` u64 varint, `seq` u64 varint (the command acknowledged), `outcome`: u32 varint 0 Done / 1 Refused / 2 Failed, then for Refused a [`RefuseReason`] index, for Failed a [`FailReason`] index (u32 varint each); then `front_mm`: one byte 0 (no reading) or 1 followed by seven u16 varints, the front range reading per heading -30..30 deg in mm ([`Ack::front_mm`], version 2) |
//! | 4 `Status`    | `state` u32 varint (0 Idle, 1 Moving), `session` u64 and `seq` u64 varints (the current or last motion command, 0 if none), `executed`, `rejected`, `watchdog_stops` u32 varints |
//!
//! The largest datagram is [`MAX_DATAGRAM`] = 82 bytes (computed from postcard's `MaxSize` plus the
//! tag: an Ack with a range reading). A Move from a real agent (random 64-bit session id,
//! clock-based seq) is 38-39 bytes. Version 1 had no `front_mm`;
//! a version-1 peer's datagrams are rejected as `WrongVersion`. The MAC labels below kept
//! their "v1".
//!
//! # Authentication and direction
//!
//! Both ends share a 32-byte master key ([`Key`], `navcam keygen`). Each direction has its own
//! MAC key, `HMAC-SHA256(master, "navcam wire v1 agent->robot")` and
//! `HMAC-SHA256(master, "navcam wire v1 robot->agent")`, so a robot's datagram reflected back to
//! the robot never authenticates as a command (and the body kind says the direction too). The
//! tag is compared in constant time.
//!
//! # Decoding order
//!
//! [`Repr::decode`] checks, in order: size (`Oversized`, `Truncated`), `version`
//! (`WrongVersion`), postcard structure (`Truncated`, `Malformed`), canonical encoding
//! (`Malformed`: every message has exactly one byte form), the tag's length (`Truncated`,
//! `TrailingBytes`), the body's direction (`WrongDirection`), the MAC (`BadMac`), and last the
//! value ranges (`OutOfRange`, which carries the authenticated header so the robot can refuse
//! the command by sequence number).

mod key;
mod repr;

pub use key::{KEY_LEN, Key, KeyError, LinkKeys};
pub use repr::{
    Ack, Body, BodyKind, Direction, FailReason, HEADER_MIN_LEN, MAX_DATAGRAM, MotionState, Outcome,
    RefuseReason, RejectReason, Repr, Status, TAG_LEN, VERSION, WireError,
};
