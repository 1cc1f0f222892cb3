//! [`SimSource`]: a walk through a simulated world as a [`FrameSource`], for
//! `navcam capture --source sim`, demos and `navcam sim session`.
//!
//! The robot follows the oracle (it never collides). In [`WalkMode::PerMove`] one pair is
//! captured at each stop, as the thesis collected its data (capture, move, capture); in
//! [`WalkMode::Continuous`] pairs come at a fixed rate while the robot turns and walks at
//! Pepper's speeds. Timestamps advance with simulated time; with `paced` the source also
//! waits on its [`Clock`] so that pairs arrive in real time.

use crate::clock::Clock;
use crate::nav::{MoveCmd, PEPPER_TURN_SPEED_RADPS, PEPPER_WALK_SPEED_MPS};
use crate::rig::Rig;
use crate::sim::drive::{DEFAULT_STEP_M, OraclePolicy, execute_move};
use crate::sim::geom::Pose;
use crate::sim::render::{Appearance, GroundTruth, Renderer};
use crate::sim::world::{World, WorldConfig};
use crate::sim::{SimError, dataset, mix_seed};
use crate::source::{FrameSource, SourceError, StereoFrame};
use rand::SeedableRng;
use rand_pcg::Pcg64Mcg;
use std::sync::Arc;
use std::time::Duration;

/// When pairs are captured.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum WalkMode {
    /// One pair per move, at each stop.
    PerMove,
    /// Pairs at `fps` while moving.
    Continuous { fps: f64 },
}

/// Settings of a simulated walk.
#[derive(Clone, Debug)]
pub struct SimSourceConfig {
    pub seed: u64,
    pub rig: Rig,
    pub world: WorldConfig,
    pub mode: WalkMode,
    pub step_m: f64,
    /// Random camera effects per pair (otherwise clean images).
    pub camera_effects: bool,
    /// Wait on the clock so that pairs arrive in real time.
    pub paced: bool,
    /// Stop after this many pairs (`None`: never ends).
    pub max_frames: Option<u64>,
    /// Which walk through the world: 0 (the default) is the original one; another value
    /// draws another start pose and other camera effects in the same world.
    pub walk: u64,
}

impl SimSourceConfig {
    pub fn new(seed: u64) -> Self {
        SimSourceConfig {
            seed,
            rig: Rig::default(),
            world: WorldConfig::default(),
            mode: WalkMode::PerMove,
            step_m: DEFAULT_STEP_M,
            camera_effects: true,
            paced: false,
            max_frames: None,
            walk: 0,
        }
    }
}

/// A walk through one simulated world.
pub struct SimSource {
    cfg: SimSourceConfig,
    world: World,
    renderer: Renderer,
    oracle: OraclePolicy,
    pose: Pose,
    /// The move under way (continuous mode) and time spent in it, seconds.
    current: Option<(Pose, MoveCmd, f64, f64)>,
    clock: Arc<dyn Clock>,
    rng: Pcg64Mcg,
    seq: u64,
    /// Simulated time of the next pair, microseconds since the start.
    sim_us: u64,
    start_us: u64,
    truth: GroundTruth,
    distance_m: f64,
}

impl SimSource {
    pub fn new(cfg: SimSourceConfig, clock: Arc<dyn Clock>) -> Result<Self, SimError> {
        if let WalkMode::Continuous { fps } = cfg.mode
            && !(fps > 0.0 && fps <= 1000.0)
        {
            return Err(SimError::Config(format!(
                "frame rate {fps} is not in (0, 1000]"
            )));
        }
        let world = World::generate_with(cfg.seed, &cfg.world);
        let mut rng = Pcg64Mcg::seed_from_u64(mix_seed(cfg.seed, 0x504f_5345 ^ (cfg.walk << 32)));
        // Start somewhere open, looking down a free stretch of floor when there is one.
        let mut pose = dataset::sample_pose(&world, &mut rng).0;
        for _ in 0..100 {
            if world.free_space(&pose)[3] as f64 >= crate::nav::FREE_CAP_M
                && world.clearance([pose.x, pose.y]) > 0.6
            {
                break;
            }
            pose = dataset::sample_pose(&world, &mut rng).0;
        }
        if world.clearance([pose.x, pose.y]) <= dataset::MIN_CLEARANCE_M {
            return Err(SimError::NoFreePose {
                seed: cfg.seed,
                tries: 22000,
            });
        }
        let start_us = clock.now_us();
        Ok(SimSource {
            renderer: Renderer::new(&cfg.rig),
            oracle: OraclePolicy::new(cfg.step_m),
            world,
            pose,
            current: None,
            clock,
            rng,
            seq: 0,
            sim_us: 0,
            start_us,
            truth: GroundTruth::default(),
            distance_m: 0.0,
            cfg,
        })
    }

    pub fn world(&self) -> &World {
        &self.world
    }
    /// Where the robot is now.
    pub fn pose(&self) -> Pose {
        self.pose
    }
    /// Ground truth of the last pair delivered.
    pub fn truth(&self) -> &GroundTruth {
        &self.truth
    }
    /// Metres walked so far.
    pub fn distance_m(&self) -> f64 {
        self.distance_m
    }

    /// Advances the robot by `dt` seconds of its current move (continuous mode).
    fn advance(&mut self, mut dt: f64) {
        while dt > 1e-9 {
            let (start, cmd, elapsed, walk_m) = match self.current.take() {
                Some(c) => c,
                None => {
                    let f = self.world.free_space(&self.pose);
                    let cmd = self.oracle.decide_from_free(&f);
                    // Plan the walk now so the motion ends at the contact-free distance.
                    let out = execute_move(&self.world, &self.pose, &cmd);
                    (self.pose, cmd, 0.0, out.travelled_m)
                }
            };
            let turn_s = (cmd.turn_deg as f64).to_radians().abs() / PEPPER_TURN_SPEED_RADPS;
            let walk_s = walk_m / PEPPER_WALK_SPEED_MPS;
            let total = (turn_s + walk_s).max(0.05);
            let t = (elapsed + dt).min(total);
            dt -= t - elapsed;
            // Pose at time t into the move.
            let turned_frac = if turn_s > 0.0 {
                (t / turn_s).min(1.0)
            } else {
                1.0
            };
            let mut p = start.turned(cmd.turn_deg as f64 * turned_frac);
            let walked = ((t - turn_s).max(0.0) * PEPPER_WALK_SPEED_MPS).min(walk_m);
            p = p.stepped(walked);
            let prev_walked = ((elapsed - turn_s).max(0.0) * PEPPER_WALK_SPEED_MPS).min(walk_m);
            self.distance_m += walked - prev_walked;
            self.pose = p;
            if t < total {
                self.current = Some((start, cmd, t, walk_m));
            }
        }
    }
}

impl FrameSource for SimSource {
    fn rig(&self) -> &Rig {
        &self.cfg.rig
    }

    fn next_into(&mut self, frame: &mut StereoFrame) -> Result<bool, SourceError> {
        if self.cfg.max_frames.is_some_and(|m| self.seq >= m) {
            return Ok(false);
        }
        if self.cfg.paced {
            let due = self.start_us + self.sim_us;
            let now = self.clock.now_us();
            if due > now {
                self.clock.sleep(Duration::from_micros(due - now));
            }
        }
        let app = if self.cfg.camera_effects {
            Appearance::random(&mut self.rng)
        } else {
            Appearance::clean()
        };
        self.renderer
            .render(&self.world, &self.pose, &app, frame, &mut self.truth);
        frame.seq = self.seq;
        frame.t_left_us = self.start_us + self.sim_us;
        frame.t_right_us = frame.t_left_us;
        self.seq += 1;
        // Move on to where the next pair is taken.
        match self.cfg.mode {
            WalkMode::PerMove => {
                let cmd = self.oracle.decide_from_free(&self.truth.free);
                let out = execute_move(&self.world, &self.pose, &cmd);
                self.pose = out.pose;
                self.distance_m += out.travelled_m;
                // The move's duration plus a short pause to capture.
                self.sim_us += (cmd.pepper_duration().as_secs_f64() * 1e6) as u64 + 200_000;
            }
            WalkMode::Continuous { fps } => {
                self.advance(1.0 / fps);
                self.sim_us += (1e6 / fps) as u64;
            }
        }
        Ok(true)
    }

    fn describe(&self) -> String {
        format!("sim world {}", self.cfg.seed)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::clock::ManualClock;

    fn cfg(mode: WalkMode) -> SimSourceConfig {
        let mut c = SimSourceConfig::new(21);
        c.rig = Rig::ideal(64, 48, 61.0, 0.05, 0.95, 25.0);
        c.world = WorldConfig {
            floor_res: 32,
            wall_res: 32,
            object_res: 16,
            clutter: 1.0,
        };
        c.mode = mode;
        c.max_frames = Some(30);
        c
    }

    #[test]
    fn walks_are_deterministic_collision_free_and_end() {
        let clock = Arc::new(ManualClock::new());
        let mut a = SimSource::new(cfg(WalkMode::PerMove), clock.clone()).unwrap();
        let mut b = SimSource::new(cfg(WalkMode::PerMove), clock.clone()).unwrap();
        let (mut fa, mut fb) = (StereoFrame::default(), StereoFrame::default());
        let mut n = 0;
        let mut last_t = None;
        while a.next_into(&mut fa).unwrap() {
            assert!(b.next_into(&mut fb).unwrap());
            assert_eq!(fa.left, fb.left);
            assert_eq!(fa.right_encoded, fb.right_encoded);
            assert!(a.world().clearance([a.pose().x, a.pose().y]) > 0.24);
            if let Some(t) = last_t {
                assert!(fa.t_left_us > t);
            }
            last_t = Some(fa.t_left_us);
            assert_eq!(fa.label, a.truth().label);
            n += 1;
        }
        assert_eq!(n, 30);
        assert!(a.distance_m() > 1.0, "{}", a.distance_m());
    }

    #[test]
    fn continuous_walk_is_paced_by_the_clock() {
        let clock = Arc::new(ManualClock::new());
        let mut c = cfg(WalkMode::Continuous { fps: 10.0 });
        c.paced = true;
        let mut s = SimSource::new(c, clock.clone()).unwrap();
        let mut f = StereoFrame::default();
        for _ in 0..20 {
            assert!(s.next_into(&mut f).unwrap());
        }
        // 20 pairs at 10 fps: the 20th is due 1.9 s after the first.
        assert_eq!(f.t_left_us, 1_900_000);
        assert_eq!(clock.now_us(), 1_900_000);
        // After the 20th pair the robot has moved on for 2.0 s, at most at walking speed; it
        // starts facing open floor, so it does walk.
        assert!(s.distance_m() <= 0.35 * 2.0 + 1e-9, "{}", s.distance_m());
        assert!(s.distance_m() > 0.3, "{}", s.distance_m());
    }
}
