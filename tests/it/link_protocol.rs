//! The link protocol end to end without sockets: the agent's `AgentCore` and the robot's
//! `RobotLink` (with the simulated motor) exchange datagrams through a simulated lossy,
//! duplicating, reordering network, under hand-driven time. Checks at-most-once execution,
//! acks, heartbeat rate, watchdog timing and Stop preemption exactly, with no wall-clock.

use navcam::link::{
    AgentConfig, AgentCore, Command, RobotConfig, RobotEvent, RobotLink, RobotOutput, SendOutcome,
    SendReport, SimMotor, StopReason,
};
use navcam::nav::{HEADINGS_DEG, MoveCmd};
use navcam::wire::{Body, Direction, Key, LinkKeys, MAX_DATAGRAM, Repr};
use rand::rngs::StdRng;
use rand::{RngExt, SeedableRng};
use std::collections::HashMap;

const MS: u64 = 1000;

#[derive(Clone, Copy, PartialEq, Debug)]
enum To {
    Robot,
    Agent,
}

/// Network faults applied to each datagram, as in `robot-sim --drop --dup --reorder`.
#[derive(Clone, Copy)]
struct Faults {
    drop: f64,
    dup: f64,
    reorder: f64,
    latency_us: u64,
}

struct Net {
    rng: StdRng,
    faults: Faults,
    /// (due time, arrival order, destination, bytes)
    queue: Vec<(u64, u64, To, Vec<u8>)>,
    order: u64,
}

impl Net {
    fn new(seed: u64, faults: Faults) -> Net {
        Net {
            rng: StdRng::seed_from_u64(seed),
            faults,
            queue: vec![],
            order: 0,
        }
    }

    fn send(&mut self, now: u64, to: To, data: &[u8]) {
        let f = self.faults;
        if self.rng.random_bool(f.drop) {
            return;
        }
        let copies = if self.rng.random_bool(f.dup) { 2 } else { 1 };
        for _ in 0..copies {
            let mut due = now + f.latency_us;
            if self.rng.random_bool(f.reorder) {
                due += self.rng.random_range(5 * MS..=40 * MS);
            }
            self.order += 1;
            self.queue.push((due, self.order, to, data.to_vec()));
        }
    }

    fn next_due(&self) -> Option<u64> {
        self.queue.iter().map(|q| q.0).min()
    }

    fn take_due(&mut self, now: u64) -> Option<(To, Vec<u8>)> {
        let i = (0..self.queue.len())
            .filter(|&i| self.queue[i].0 <= now)
            .min_by_key(|&i| (self.queue[i].0, self.queue[i].1))?;
        let (_, _, to, d) = self.queue.swap_remove(i);
        Some((to, d))
    }
}

fn keys() -> LinkKeys {
    LinkKeys::new(&Key::from_bytes(*b"navcam link protocol test key 32"))
}

struct World {
    now: u64,
    net: Net,
    robot: RobotLink<SimMotor, ()>,
    /// Robot events with their time.
    events: Vec<(u64, RobotEvent)>,
    /// Times at which the agent transmitted heartbeats.
    heartbeats: Vec<u64>,
    out: RobotOutput<()>,
}

impl World {
    fn new(seed: u64, faults: Faults, speed: f64) -> World {
        World {
            now: 1_000 * MS,
            net: Net::new(seed, faults),
            robot: RobotLink::new(
                keys(),
                RobotConfig::default(),
                SimMotor::new(speed),
                0x5150,
                1,
                0,
            ),
            events: vec![],
            heartbeats: vec![],
            out: RobotOutput::new(),
        }
    }

    fn robot_out(&mut self) {
        for (_, d) in &self.out.replies {
            self.net.send(self.now, To::Agent, d.as_bytes());
        }
        for e in &self.out.events {
            self.events.push((self.now, *e));
        }
        self.out.clear();
    }

    /// Runs until `agent` reports, or (agent = None, the agent is dead) until `until`.
    fn run(&mut self, mut agent: Option<&mut AgentCore>, until: u64) -> Option<SendReport> {
        let mut buf = [0u8; MAX_DATAGRAM];
        while self.now <= until {
            if let Some(a) = agent.as_deref_mut() {
                while let Some(n) = a.poll_transmit(self.now, &mut buf) {
                    if let Ok(r) = Repr::decode(&keys(), Direction::AgentToRobot, &buf[..n])
                        && r.body == Body::Heartbeat
                    {
                        self.heartbeats.push(self.now);
                    }
                    self.net.send(self.now, To::Robot, &buf[..n]);
                }
                if let Some(r) = a.poll_outcome(self.now) {
                    return Some(r);
                }
            }
            self.robot.poll(self.now, &mut self.out);
            self.robot_out();
            while let Some((to, d)) = self.net.take_due(self.now) {
                match to {
                    To::Robot => {
                        self.robot.handle(self.now, (), &d, &mut self.out);
                        self.robot_out();
                    }
                    To::Agent => {
                        if let Some(a) = agent.as_deref_mut() {
                            let _ = a.on_datagram(self.now, &d);
                        }
                    }
                }
            }
            let mut next = until + 1;
            for t in [
                agent.as_deref().and_then(|a| a.next_wakeup_us()),
                self.robot.next_wakeup_us(),
                self.net.next_due(),
            ]
            .into_iter()
            .flatten()
            {
                next = next.min(t);
            }
            self.now = next.max(self.now + 1);
        }
        None
    }

    fn executed(&self, session: u64, seq: u64) -> usize {
        self.events
            .iter()
            .filter(|(_, e)| match e {
                RobotEvent::Executed {
                    session: s, seq: q, ..
                } => *s == session && *q == seq,
                RobotEvent::Stopped {
                    session: s,
                    seq: q,
                    reason: StopReason::Command,
                    ..
                } => *s == session && *q == seq,
                _ => false,
            })
            .count()
    }
}

fn random_move(rng: &mut StdRng) -> MoveCmd {
    let turn = HEADINGS_DEG[rng.random_range(0..HEADINGS_DEG.len())];
    MoveCmd::new(turn, rng.random_range(0..=1000)).unwrap()
}

#[test]
fn a_clean_network_runs_a_move_with_heartbeats_and_one_ack() {
    let mut w = World::new(
        1,
        Faults {
            drop: 0.0,
            dup: 0.0,
            reorder: 0.0,
            latency_us: 2 * MS,
        },
        1.0,
    );
    let mut agent = AgentCore::new(keys(), AgentConfig::default(), 77, w.now);
    let cmd = MoveCmd::new(-20, 700).unwrap();
    let t0 = w.now;
    let seq = agent.start(w.now, Command::Move(cmd)).unwrap();
    let r = w
        .run(Some(&mut agent), w.now + 10_000 * MS)
        .expect("finished");
    assert_eq!(r.outcome, SendOutcome::Done);
    assert_eq!(r.retries, 0);
    assert_eq!(r.seq, seq);
    let d = SimMotor::new(1.0).duration_us(cmd);
    // Round trip: 2 ms there, the move, 2 ms back.
    assert_eq!(r.rtt.unwrap().as_micros() as u64, d + 4 * MS);
    assert_eq!(w.executed(77, seq), 1);
    // Heartbeats every 50 ms from the first transmission until the Ack.
    let expected = (d + 4 * MS) / (50 * MS);
    assert_eq!(r.heartbeats as u64, expected);
    assert_eq!(w.heartbeats.first(), Some(&(t0 + 50 * MS)));
}

#[test]
fn lossy_network_executes_every_command_at_most_once() {
    let faults = Faults {
        drop: 0.3,
        dup: 0.2,
        reorder: 0.2,
        latency_us: MS,
    };
    let mut rng = StdRng::seed_from_u64(99);
    let mut w = World::new(7, faults, 10.0);
    let mut by_outcome: HashMap<&'static str, u32> = HashMap::new();
    for i in 0..300u64 {
        // Every command comes from a new process: a new session, clock-based numbers.
        let mut agent = AgentCore::new(keys(), AgentConfig::default(), 1000 + i, w.now);
        let cmd = if i % 10 == 9 {
            Command::Stop
        } else {
            Command::Move(random_move(&mut rng))
        };
        let seq = agent.start(w.now, cmd).unwrap();
        let r = w
            .run(Some(&mut agent), w.now + 60_000 * MS)
            .expect("agent reports");
        *by_outcome.entry(r.outcome.name()).or_default() += 1;
        let n = w.executed(1000 + i, seq);
        match r.outcome {
            SendOutcome::Done => assert_eq!(n, 1, "command {i} done but executed {n} times"),
            SendOutcome::NoAck | SendOutcome::Failed(_) => {
                assert!(n <= 1, "command {i} ran {n} times")
            }
            SendOutcome::Refused(_) => assert_eq!(n, 0),
        }
        // Let stragglers (duplicates, reordered copies) arrive before the next process.
        w.run(None, w.now + 100 * MS);
    }
    println!("outcomes over 300 commands at drop 0.3 dup 0.2 reorder 0.2: {by_outcome:?}");
    println!("robot counters: {}", w.robot.counters().to_json());
    // With 16 retries and 20 Hz heartbeats, losing a command at these rates is very unlikely.
    assert!(
        by_outcome.get("done").copied().unwrap_or(0) >= 295,
        "{by_outcome:?}"
    );
    // Every executed command was executed once, across all sessions.
    let mut seen = HashMap::new();
    for (_, e) in &w.events {
        if let RobotEvent::Executed { session, seq, .. } = e {
            *seen.entry((*session, *seq)).or_insert(0) += 1;
        }
    }
    assert!(seen.values().all(|&n| n == 1));
    assert!(
        w.robot.counters().duplicates > 0,
        "the network did duplicate"
    );
    assert!(
        w.robot
            .counters()
            .rejected(navcam::wire::RejectReason::Replay)
            > 0
    );
}

#[test]
fn heartbeats_keep_at_least_5_hz_under_loss() {
    let faults = Faults {
        drop: 0.3,
        dup: 0.0,
        reorder: 0.0,
        latency_us: MS,
    };
    let mut w = World::new(3, faults, 1.0);
    let mut agent = AgentCore::new(keys(), AgentConfig::default(), 5, w.now);
    agent
        .start(w.now, Command::Move(MoveCmd::new(30, 1000).unwrap()))
        .unwrap();
    let r = w.run(Some(&mut agent), w.now + 20_000 * MS).unwrap();
    assert_eq!(r.outcome, SendOutcome::Done, "{r:?}");
    let gaps: Vec<u64> = w.heartbeats.windows(2).map(|p| p[1] - p[0]).collect();
    assert!(gaps.len() > 50);
    assert!(
        gaps.iter().all(|&g| g <= 200 * MS),
        "heartbeat gap over 200 ms: {gaps:?}"
    );
}

#[test]
fn a_dead_agent_is_stopped_by_the_watchdog_500_ms_after_its_last_datagram() {
    let clean = Faults {
        drop: 0.0,
        dup: 0.0,
        reorder: 0.0,
        latency_us: MS,
    };
    let mut w = World::new(4, clean, 1.0);
    let mut agent = AgentCore::new(keys(), AgentConfig::default(), 6, w.now);
    let seq = agent
        .start(w.now, Command::Move(MoveCmd::new(0, 1000).unwrap()))
        .unwrap();
    // The agent lives for 1 s of a 2.9 s move, then is killed.
    let kill_at = w.now + 1000 * MS;
    assert!(w.run(Some(&mut agent), kill_at).is_none());
    let last_hb = *w.heartbeats.last().unwrap();
    w.run(None, kill_at + 3000 * MS);
    let stops: Vec<_> = w
        .events
        .iter()
        .filter(|(_, e)| matches!(e, RobotEvent::Stopped { .. }))
        .collect();
    assert_eq!(stops.len(), 1);
    let (t, e) = stops[0];
    assert!(
        matches!(e, RobotEvent::Stopped { session: 6, seq: s, reason: StopReason::Watchdog, .. } if *s == seq)
    );
    // The heartbeat reached the robot 1 ms after sending; the watchdog fires 500 ms later.
    assert_eq!(*t, last_hb + MS + 500 * MS);
    assert!(
        !w.events
            .iter()
            .any(|(_, e)| matches!(e, RobotEvent::Completed { .. }))
    );
}

#[test]
fn stop_preempts_the_agents_own_move() {
    let clean = Faults {
        drop: 0.0,
        dup: 0.0,
        reorder: 0.0,
        latency_us: MS,
    };
    let mut w = World::new(5, clean, 1.0);
    let mut agent = AgentCore::new(keys(), AgentConfig::default(), 8, w.now);
    let mv = agent
        .start(w.now, Command::Move(MoveCmd::new(0, 1000).unwrap()))
        .unwrap();
    assert!(w.run(Some(&mut agent), w.now + 300 * MS).is_none());
    // A Move cannot be queued behind a pending one; a Stop replaces it.
    assert!(
        agent
            .start(w.now, Command::Move(MoveCmd::new(0, 10).unwrap()))
            .is_err()
    );
    let stop = agent.start(w.now, Command::Stop).unwrap();
    let r = w.run(Some(&mut agent), w.now + 1000 * MS).unwrap();
    assert_eq!((r.seq, r.outcome), (stop, SendOutcome::Done));
    assert!(w.events.iter().any(|(_, e)| matches!(e,
        RobotEvent::Stopped { reason: StopReason::Command, preempted: Some((8, s)), .. } if *s == mv)));
    // The robot acked the preempted move as failed; the agent counted it as stray.
    assert_eq!(agent.counters().stray_acks, 1);
    assert_eq!(agent.counters().abandoned, 1);
}

#[test]
fn an_unreachable_robot_gives_no_ack_after_the_retries() {
    let dead = Faults {
        drop: 1.0,
        dup: 0.0,
        reorder: 0.0,
        latency_us: MS,
    };
    let mut w = World::new(6, dead, 1.0);
    let cfg = AgentConfig::default();
    let mut agent = AgentCore::new(keys(), cfg, 9, w.now);
    let t0 = w.now;
    agent.start(w.now, Command::Stop).unwrap();
    let r = w.run(Some(&mut agent), w.now + 60_000 * MS).unwrap();
    assert_eq!(r.outcome, SendOutcome::NoAck);
    assert_eq!(r.retries, cfg.retries);
    assert_eq!(r.rtt, None);
    // Backoff: 50, 75, 112, 168, 253, 379, then 400 ms capped (11 times): 5.44 s in all.
    let mut rto = 50_000f64;
    let mut total = 0u64;
    for _ in 0..=cfg.retries {
        total += rto as u64;
        rto = (rto * 1.5).min(400_000.0).floor();
    }
    assert_eq!(w.now - t0, total);
}
