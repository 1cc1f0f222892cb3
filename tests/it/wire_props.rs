//! Property tests for bad input: random and mutated datagrams never panic the decoder or the
//! robot's state machine, never decode to an accepted message without the key, and are each
//! counted as a rejection. Valid messages round-trip.

use navcam::link::{RobotConfig, RobotLink, RobotOutput, SimMotor};
use navcam::nav::{HEADINGS_DEG, MoveCmd};
use navcam::wire::{
    Ack, Body, Direction, FailReason, Key, LinkKeys, MAX_DATAGRAM, MotionState, Outcome,
    RefuseReason, Repr, Status,
};
use proptest::prelude::*;

fn keys() -> LinkKeys {
    LinkKeys::new(&Key::from_bytes([0x42; 32]))
}

fn body() -> impl Strategy<Value = Body> {
    let mv = (0..HEADINGS_DEG.len(), 0u16..=1000).prop_map(|(i, f)| {
        Body::Move(MoveCmd {
            turn_deg: HEADINGS_DEG[i] as i8,
            forward_mm: f,
        })
    });
    let outcome = prop_oneof![
        Just(Outcome::Done),
        (0..RefuseReason::ALL.len()).prop_map(|i| Outcome::Refused(RefuseReason::ALL[i])),
        (0..FailReason::ALL.len()).prop_map(|i| Outcome::Failed(FailReason::ALL[i])),
    ];
    let ack = (
        any::<u64>(),
        any::<u64>(),
        outcome,
        proptest::option::of(any::<[u16; 7]>()),
    )
        .prop_map(|(session, seq, outcome, front_mm)| {
            Body::Ack(Ack {
                session,
                seq,
                outcome,
                front_mm,
            })
        });
    let status = (
        any::<bool>(),
        any::<u64>(),
        any::<u64>(),
        any::<(u32, u32, u32)>(),
    )
        .prop_map(
            |(moving, session, seq, (executed, rejected, watchdog_stops))| {
                Body::Status(Status {
                    state: if moving {
                        MotionState::Moving
                    } else {
                        MotionState::Idle
                    },
                    session,
                    seq,
                    executed,
                    rejected,
                    watchdog_stops,
                })
            },
        );
    prop_oneof![mv, Just(Body::Stop), Just(Body::Heartbeat), ack, status]
}

fn repr() -> impl Strategy<Value = Repr> {
    (any::<u64>(), any::<u64>(), body()).prop_map(|(s, q, b)| Repr::new(s, q, b))
}

fn encode(r: &Repr) -> Vec<u8> {
    let mut buf = [0u8; MAX_DATAGRAM];
    let n = r.encode(&keys(), &mut buf).unwrap();
    buf[..n].to_vec()
}

#[derive(Clone, Debug)]
enum Mutation {
    Flip { at: usize, bit: u8 },
    Set { at: usize, value: u8 },
    Truncate { len: usize },
    Append(Vec<u8>),
    Insert { at: usize, value: u8 },
    Remove { at: usize },
}

fn mutation() -> impl Strategy<Value = Mutation> {
    prop_oneof![
        (any::<usize>(), 0u8..8).prop_map(|(at, bit)| Mutation::Flip { at, bit }),
        (any::<usize>(), any::<u8>()).prop_map(|(at, value)| Mutation::Set { at, value }),
        any::<usize>().prop_map(|len| Mutation::Truncate { len }),
        proptest::collection::vec(any::<u8>(), 1..40).prop_map(Mutation::Append),
        (any::<usize>(), any::<u8>()).prop_map(|(at, value)| Mutation::Insert { at, value }),
        any::<usize>().prop_map(|at| Mutation::Remove { at }),
    ]
}

fn apply(mut d: Vec<u8>, m: &Mutation) -> Vec<u8> {
    let n = d.len();
    match m {
        Mutation::Flip { at, bit } => d[at % n] ^= 1 << bit,
        Mutation::Set { at, value } => d[at % n] = *value,
        Mutation::Truncate { len } => d.truncate(len % n),
        Mutation::Append(extra) => d.extend_from_slice(extra),
        Mutation::Insert { at, value } => d.insert(at % (n + 1), *value),
        Mutation::Remove { at } => {
            d.remove(at % n);
        }
    }
    d
}

fn robot() -> RobotLink<SimMotor, u8> {
    RobotLink::new(keys(), RobotConfig::default(), SimMotor::new(1.0), 1, 1, 0)
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 2000, ..ProptestConfig::default() })]

    #[test]
    fn valid_messages_roundtrip(r in repr()) {
        let bytes = encode(&r);
        prop_assert!(bytes.len() <= MAX_DATAGRAM);
        let dir = r.body.kind().direction();
        prop_assert_eq!(Repr::decode(&keys(), dir, &bytes), Ok(r));
    }

    #[test]
    fn random_bytes_never_decode_or_panic(data in proptest::collection::vec(any::<u8>(), 0..300)) {
        for dir in [Direction::AgentToRobot, Direction::RobotToAgent] {
            prop_assert!(Repr::decode(&keys(), dir, &data).is_err());
        }
        // Random bytes that start like a datagram get further into the decoder.
        let mut v = data.clone();
        if !v.is_empty() {
            v[0] = navcam::wire::VERSION;
        }
        prop_assert!(Repr::decode(&keys(), Direction::AgentToRobot, &v).is_err());
    }

    #[test]
    fn any_change_to_a_datagram_is_rejected(r in repr(), m in mutation()) {
        let good = encode(&r);
        let bad = apply(good.clone(), &m);
        let dir = r.body.kind().direction();
        if bad == good {
            prop_assert_eq!(Repr::decode(&keys(), dir, &bad), Ok(r));
        } else {
            prop_assert!(Repr::decode(&keys(), dir, &bad).is_err(), "{:?} accepted", m);
        }
    }

    #[test]
    fn the_robot_counts_every_bad_datagram_and_never_moves(
        cases in proptest::collection::vec((repr(), mutation(), any::<bool>()), 1..40)
    ) {
        let mut robot = robot();
        let mut out = RobotOutput::new();
        let mut fed = 0;
        for (r, m, wrong_key) in &cases {
            let mut bytes = apply(encode(r), m);
            if *wrong_key {
                // The same message, properly encoded, under another key.
                let mut buf = [0u8; MAX_DATAGRAM];
                let other = LinkKeys::new(&Key::from_bytes([0x43; 32]));
                let n = r.encode(&other, &mut buf).unwrap();
                bytes = buf[..n].to_vec();
            } else if bytes == encode(r) {
                continue;
            }
            out.clear();
            robot.handle(0, 0, &bytes, &mut out);
            robot.poll(1, &mut out);
            fed += 1;
            prop_assert!(out.replies.is_empty(), "answered a bad datagram");
        }
        let c = robot.counters();
        prop_assert_eq!(c.rejected_total(), fed);
        prop_assert_eq!(c.moves_started + c.stops_command + c.heartbeats, 0);
        prop_assert_eq!(c.sessions_admitted, 0);
        prop_assert!(robot.moving().is_none());
    }
}
