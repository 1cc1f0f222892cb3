//! Fuzz target: arbitrary bytes into both directions of the wire decoder and into the robot's
//! state machine. Nothing may panic, nothing unauthenticated may decode, and the robot must
//! never start a move or answer.
#![no_main]

use libfuzzer_sys::fuzz_target;
use navcam::link::{RobotConfig, RobotLink, RobotOutput, SimMotor};
use navcam::wire::{Direction, Key, LinkKeys, Repr};

fuzz_target!(|data: &[u8]| {
    let keys = LinkKeys::new(&Key::from_bytes([0x42; 32]));
    for dir in [Direction::AgentToRobot, Direction::RobotToAgent] {
        // Forging a 128-bit tag by chance is not something a fuzzer does.
        assert!(Repr::decode(&keys, dir, data).is_err());
    }
    let mut robot: RobotLink<SimMotor, u8> =
        RobotLink::new(keys, RobotConfig::default(), SimMotor::new(1.0), 1, 1, 0);
    let mut out = RobotOutput::new();
    // Feed the input whole and split at every MAX_DATAGRAM-th byte (several datagrams in one
    // input).
    robot.handle(0, 0, data, &mut out);
    for chunk in data.chunks(navcam::wire::MAX_DATAGRAM) {
        robot.handle(1, 0, chunk, &mut out);
    }
    robot.poll(1_000_000, &mut out);
    assert!(out.replies.is_empty());
    assert!(robot.moving().is_none());
    assert_eq!(robot.counters().moves_started, 0);
});
