//! Closed-loop driving in simulated worlds (`navcam sim drive`): a virtual Pepper sees the
//! rendered pair, a [`Policy`] decides a [`MoveCmd`], the move executes (turn in place, then
//! walk straight), and collisions are found geometrically against the world's blocking
//! footprints. A move that would collide stops the robot at contact and counts one collision;
//! driving continues from there.
//!
//! The [`Policy`] trait is the seam for the real agent: it receives the rendered
//! [`StereoFrame`] and the rig, exactly what the cameras deliver on the robot; only policies
//! that ask for it ([`Policy::needs_truth`], the oracle) also receive the [`GroundTruth`].

use crate::clock::{Clock, ManualClock};
use crate::nav::{HEADINGS_DEG, Label, MoveCmd, PEPPER_FOOTPRINT_M, best_turn, heading_index};
use crate::range::Fan;
use crate::rig::Rig;
use crate::sim::geom::{Footprint, Pose};
use crate::sim::render::{Appearance, GroundTruth, Renderer};
use crate::sim::world::World;
use crate::sim::{SimError, mix_seed};
use crate::source::StereoFrame;
use rand::{RngExt, SeedableRng};
use rand_pcg::Pcg64Mcg;
use serde::Serialize;

/// Default step length of the built-in policies, metres.
pub const DEFAULT_STEP_M: f64 = 0.4;

/// What a policy sees before each move.
pub struct Observation<'a> {
    pub frame: &'a StereoFrame,
    pub rig: &'a Rig,
    /// Ground truth of this pair; `Some` only for policies whose [`Policy::needs_truth`] is
    /// true.
    pub truth: Option<&'a GroundTruth>,
}

/// Decides the next move from what the robot sees.
pub trait Policy {
    /// Short name for reports.
    fn name(&self) -> &str;
    /// Whether this policy is given the ground truth (only the oracle should).
    fn needs_truth(&self) -> bool {
        false
    }
    /// The next move: turn by one of [`HEADINGS_DEG`], then walk `forward_mm` (0 = turn in
    /// place).
    fn decide(&mut self, obs: &Observation<'_>) -> Result<MoveCmd, String>;
    /// What became of the last move (a real robot reports a failed move, e.g. when its
    /// bumpers stop it; here: a collision).
    fn outcome(&mut self, _out: &MoveOutcome) {}
    /// Before the first move: the robot's front range reading at the start pose, as the Ack
    /// of the agent's opening Stop carries it (`None` without a range sensor).
    fn begin(&mut self, _front: Option<crate::nav::FreeSpace>) {}
}

impl<P: Policy + ?Sized> Policy for Box<P> {
    fn name(&self) -> &str {
        (**self).name()
    }
    fn needs_truth(&self) -> bool {
        (**self).needs_truth()
    }
    fn decide(&mut self, obs: &Observation<'_>) -> Result<MoveCmd, String> {
        (**self).decide(obs)
    }
    fn outcome(&mut self, out: &MoveOutcome) {
        (**self).outcome(out)
    }
    fn begin(&mut self, front: Option<crate::nav::FreeSpace>) {
        (**self).begin(front)
    }
}

/// Drives by the ground-truth label: Straight walks ahead, Left/Right turn to the freest
/// heading and walk, Blocked turns in place by 30 degrees (keeping the direction it chose
/// until it is free again). Steps are shortened so the robot stops `margin_m` short of what
/// the free distance saw.
#[derive(Clone, Debug)]
pub struct OraclePolicy {
    pub step_m: f64,
    pub margin_m: f64,
    escape: Option<i32>,
}

impl OraclePolicy {
    pub fn new(step_m: f64) -> Self {
        OraclePolicy {
            step_m,
            margin_m: 0.05,
            escape: None,
        }
    }

    /// The move for free distances `f`.
    pub fn decide_from_free(&mut self, f: &crate::nav::FreeSpace) -> MoveCmd {
        let label = crate::nav::label_from_free(f);
        let step = |fv: f32| -> u16 {
            let m = (fv as f64 - PEPPER_FOOTPRINT_M / 2.0 - self.margin_m).clamp(0.0, self.step_m);
            (m * 1000.0).floor() as u16
        };
        let (turn, fwd) = match label {
            Label::Straight => {
                self.escape = None;
                (0, step(f[3]))
            }
            Label::Left | Label::Right => {
                self.escape = None;
                let (deg, _) = best_turn(f);
                (deg, step(f[heading_index(deg).expect("a heading")]))
            }
            Label::Blocked => {
                let dir = *self.escape.get_or_insert_with(|| {
                    let left: f32 = f[4..].iter().sum();
                    let right: f32 = f[..3].iter().sum();
                    if left >= right { 30 } else { -30 }
                });
                (dir, 0)
            }
        };
        MoveCmd {
            turn_deg: turn as i8,
            forward_mm: fwd.min(crate::nav::MAX_FORWARD_MM),
        }
    }
}

impl Policy for OraclePolicy {
    fn name(&self) -> &str {
        "oracle"
    }
    fn needs_truth(&self) -> bool {
        true
    }
    fn decide(&mut self, obs: &Observation<'_>) -> Result<MoveCmd, String> {
        let t = obs.truth.ok_or("the oracle needs the ground truth")?;
        Ok(self.decide_from_free(&t.free))
    }
}

/// Turns by a random heading and walks a fixed step: a baseline that ignores what it sees.
#[derive(Clone, Debug)]
pub struct RandomPolicy {
    rng: Pcg64Mcg,
    pub step_m: f64,
}

impl RandomPolicy {
    pub fn new(seed: u64, step_m: f64) -> Self {
        RandomPolicy {
            rng: Pcg64Mcg::seed_from_u64(seed),
            step_m,
        }
    }
}

impl Policy for RandomPolicy {
    fn name(&self) -> &str {
        "random"
    }
    fn decide(&mut self, _obs: &Observation<'_>) -> Result<MoveCmd, String> {
        let deg = HEADINGS_DEG[self.rng.random_range(0..HEADINGS_DEG.len())];
        Ok(MoveCmd {
            turn_deg: deg as i8,
            forward_mm: (self.step_m * 1000.0) as u16,
        })
    }
}

/// Result of executing one move.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MoveOutcome {
    pub pose: Pose,
    /// Metres walked (less than commanded after a collision).
    pub travelled_m: f64,
    pub collided: bool,
    /// The robot's front range reading at the new pose ([`fan_reading`]), as Pepper's bridge
    /// reports it with the move's acknowledgement; `None` without a range sensor.
    pub front: Option<crate::nav::FreeSpace>,
}

/// What the range-finder `fan` at `pose` reads in `world` ([`Fan::reading`]): rays 1 degree
/// apart across the fan, each stopped by the first blocker whose height range contains the
/// fan's height (a table top or seat above it is not seen; walls and anything standing on the
/// floor are).
pub fn fan_reading(world: &World, pose: &Pose, fan: &Fan) -> crate::nav::FreeSpace {
    let dir = pose.dir();
    let origin = [
        pose.x + dir[0] * fan.origin_x_m as f64,
        pose.y + dir[1] * fan.origin_x_m as f64,
    ];
    let h = fan.height_m as f64;
    let reach = fan.range_m as f64 + 0.1;
    let near: Vec<_> = world
        .blockers
        .iter()
        .filter(|b| b.z[0] <= h && b.z[1] >= h)
        .filter(|b| b.box_distance(origin) <= reach)
        .collect();
    let n = (2.0 * fan.half_angle_deg).round() as i32;
    let hits = (0..=n).filter_map(|k| {
        let a = (-fan.half_angle_deg as f64 + k as f64).to_radians();
        let d = pose.turned(a.to_degrees()).dir();
        let t = near
            .iter()
            .filter_map(|b| b.fp.disc_sweep_hit(origin, d, 0.001))
            .fold(f64::INFINITY, f64::min);
        (t <= fan.range_m as f64).then(|| {
            let (s, c) = a.sin_cos();
            ((fan.origin_x_m as f64 + t * c) as f32, (t * s) as f32)
        })
    });
    fan.reading(hits)
}

/// Executes `cmd` from `pose` in `world`: turn in place (a disc turning on the spot cannot
/// collide), then slide the footprint forward, stopping at the first contact.
pub fn execute_move(world: &World, pose: &Pose, cmd: &MoveCmd) -> MoveOutcome {
    let turned = pose.turned(cmd.turn_deg as f64);
    let want = cmd.forward_mm as f64 / 1000.0;
    if want <= 0.0 {
        return MoveOutcome {
            pose: turned,
            travelled_m: 0.0,
            collided: false,
            front: None,
        };
    }
    let (d, hit) = world.sweep(
        [turned.x, turned.y],
        turned.dir(),
        want,
        PEPPER_FOOTPRINT_M / 2.0,
    );
    MoveOutcome {
        pose: turned.stepped(d),
        travelled_m: d,
        collided: hit,
        front: None,
    }
}

/// Per-world (or total) driving statistics.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct DriveStats {
    pub distance_m: f64,
    pub collisions: u64,
    /// `distance_m / max(collisions, 1)`: with no collision it is the distance driven, a
    /// lower bound.
    pub mean_distance_between_collisions_m: f64,
    pub moves: u64,
    /// Intruders put down in the robot's blind zone ([`DriveConfig::intruders`]).
    pub intruders: u64,
    /// Collisions whose contact was with an intruder (also counted in `collisions`).
    pub intruder_collisions: u64,
}

impl DriveStats {
    fn finish(&mut self) {
        self.mean_distance_between_collisions_m = self.distance_m / self.collisions.max(1) as f64;
    }
    /// Adds another run's counts.
    pub fn add(&mut self, o: &DriveStats) {
        self.distance_m += o.distance_m;
        self.collisions += o.collisions;
        self.moves += o.moves;
        self.intruders += o.intruders;
        self.intruder_collisions += o.intruder_collisions;
        self.finish();
    }
}

/// Settings of a closed-loop run.
#[derive(Clone, Debug)]
pub struct DriveConfig {
    pub moves: u64,
    /// Random camera effects on the frames the policy sees.
    pub camera_effects: bool,
    /// The robot's front range sensor, read after every move and reported to the policy
    /// ([`MoveOutcome::front`]); `None`: no range sensor.
    pub front_range: Option<Fan>,
    /// The chance, after each move, that something is put down where the robot's cameras
    /// cannot see it ([`place_intruder`]: a bag or a sleeping pet at its feet, in the blind zone
    /// under the view), before the range sensor reads. 0: the world stays as generated. Drawn
    /// from a random stream of its own, so a run with 0 is the run without the option.
    pub intruders: f64,
}

/// The nearest an intruder's footprint comes to the robot's centre, metres: 6 cm in front of
/// Pepper's 0.48 m footprint.
pub const INTRUDER_NEAR_M: f64 = 0.30;
/// The farthest point of an intruder ahead of the robot's centre, metres. With the product's
/// camera (0.95 m up, pitched 25 deg down) a 25 cm box whose far edge is this near stays under
/// the view; [`place_intruder`] checks each placement against the rendered view anyway.
pub const INTRUDER_FAR_M: f64 = 0.60;

/// Puts a low box (12-25 cm tall, 16-30 cm deep, 20-34 cm wide) on the floor 0.30-0.60 m ahead of `pose` and
/// within 0.2 m of its path, clear of every other blocker by 5 cm, where the left camera does
/// not see it: a placement is kept only if the ground truth of the view from `pose` is the same
/// pixel for pixel with and without it. Tries up to eight placements; returns the box's
/// footprint, or `None` (and `world` unchanged) if none fitted.
pub fn place_intruder(
    world: &mut World,
    pose: &Pose,
    renderer: &mut Renderer,
    rng: &mut Pcg64Mcg,
) -> Option<Footprint> {
    let [fx, fy] = pose.dir();
    let (lx, ly) = (-fy, fx);
    let app = Appearance::clean();
    let mut frame = StereoFrame::default();
    let mut before = GroundTruth::default();
    let mut after = GroundTruth::default();
    renderer.render(world, pose, &app, &mut frame, &mut before);
    for _ in 0..8 {
        // Depth (along the path) 16-30 cm, so that it fits between the near and far bounds.
        let half: [f64; 2] = [rng.random_range(0.08..0.15), rng.random_range(0.10..0.17)];
        let height = rng.random_range(0.12..0.25);
        let reach = half[0].hypot(half[1]);
        // Box-aligned with the robot: its near face at distance `ahead - half[0]`.
        let ahead = rng.random_range(INTRUDER_NEAR_M + half[0]..=INTRUDER_FAR_M - half[0]);
        let side = rng.random_range(-0.2..=0.2);
        let c = [
            pose.x + fx * ahead + lx * side,
            pose.y + fy * ahead + ly * side,
        ];
        if world.grid.room_at(c[0], c[1]).is_none() || world.clearance(c) < reach + 0.05 {
            continue;
        }
        let mats = [rng.random_range(0..world.materials.len().max(1)) as u16; 3];
        let mut w = world.clone();
        w.add_box(c, half, (0.0, height), pose.yaw_deg.to_radians(), mats);
        w.finish();
        renderer.render(&w, pose, &app, &mut frame, &mut after);
        if after.class != before.class || after.floor != before.floor {
            continue;
        }
        let fp = Footprint::rect(c, half, pose.yaw_deg.to_radians());
        *world = w;
        return Some(fp);
    }
    None
}

/// Drives `policy` for `cfg.moves` moves in `world` from `start`. Every move renders the pair
/// the robot sees; time on `clock` advances by each move's duration at Pepper's speeds.
pub fn drive_world(
    world: &World,
    start: Pose,
    policy: &mut dyn Policy,
    renderer: &mut Renderer,
    cfg: &DriveConfig,
    clock: &ManualClock,
    seed: u64,
) -> Result<DriveStats, SimError> {
    let mut frame = StereoFrame::default();
    let mut gt = GroundTruth::default();
    let mut rng = Pcg64Mcg::seed_from_u64(seed);
    let mut pose = start;
    let mut stats = DriveStats::default();
    let rig = renderer.rig().clone();
    // The world changes only when intruders are put down: copied on the first.
    let mut world = std::borrow::Cow::Borrowed(world);
    let mut intruder_rng = Pcg64Mcg::seed_from_u64(mix_seed(seed, 0x494e_5452));
    let mut intruders: Vec<Footprint> = Vec::new();
    policy.begin(cfg.front_range.map(|fan| fan_reading(&world, &pose, &fan)));
    for k in 0..cfg.moves {
        let app = if cfg.camera_effects {
            Appearance::random(&mut rng)
        } else {
            Appearance::clean()
        };
        renderer.render(&world, &pose, &app, &mut frame, &mut gt);
        frame.seq = k;
        frame.t_left_us = clock.now_us();
        frame.t_right_us = frame.t_left_us;
        let truth = policy.needs_truth().then_some(&gt);
        let cmd = policy
            .decide(&Observation {
                frame: &frame,
                rig: &rig,
                truth,
            })
            .map_err(|reason| SimError::Policy {
                policy: policy.name().to_string(),
                reason,
            })?;
        cmd.validate().map_err(|reason| SimError::Policy {
            policy: policy.name().to_string(),
            reason: format!("invalid move {cmd:?}: {reason}"),
        })?;
        let mut out = execute_move(&world, &pose, &cmd);
        let contact = [out.pose.x, out.pose.y];
        let hit_intruder = out.collided
            && intruders
                .iter()
                .any(|fp| fp.distance(contact) <= PEPPER_FOOTPRINT_M / 2.0 + 0.01);
        if hit_intruder {
            log::debug!("move {k}: the collision is with an intruder");
        }
        stats.intruder_collisions += u64::from(hit_intruder);
        if cfg.intruders > 0.0 && intruder_rng.random_bool(cfg.intruders.min(1.0)) {
            if let Some(fp) = place_intruder(world.to_mut(), &out.pose, renderer, &mut intruder_rng)
            {
                log::debug!("move {k}: an intruder put down at {fp:?}");
                intruders.push(fp);
                stats.intruders += 1;
            }
        }
        out.front = cfg
            .front_range
            .map(|fan| fan_reading(&world, &out.pose, &fan));
        log::debug!(
            "move {k}: {cmd:?} from ({:.2}, {:.2}, {:.0} deg): travelled {:.2} m{}",
            pose.x,
            pose.y,
            pose.yaw_deg,
            out.travelled_m,
            if out.collided { ", COLLIDED" } else { "" }
        );
        if let Some(f) = out.front {
            log::debug!("move {k}: front range {f:.2?} m");
        }
        policy.outcome(&out);
        pose = out.pose;
        stats.distance_m += out.travelled_m;
        stats.collisions += u64::from(out.collided);
        stats.moves += 1;
        clock.advance(cmd.pepper_duration());
    }
    stats.finish();
    Ok(stats)
}

/// The seed of world `i` of a drive run.
pub fn drive_world_seed(seed: u64, i: u64) -> u64 {
    mix_seed(seed ^ 0x0044_5249_5645, i)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::world::{Rect, WorldConfig};

    #[test]
    fn collision_stops_at_contact() {
        let mut w = World::from_plan(0, vec![(Rect::new(0.0, 0.0, 6.0, 4.0), false)], vec![], 0.1);
        w.finish();
        // 1.0 m from the wall, asking for 1.0 m: stops 0.24 m short.
        let out = execute_move(
            &w,
            &Pose::new(5.0, 2.0, 0.0),
            &MoveCmd::new(0, 1000).unwrap(),
        );
        assert!(out.collided);
        assert!((out.travelled_m - 0.76).abs() < 1e-4, "{}", out.travelled_m);
        // From contact, walking away is free.
        let back = execute_move(
            &w,
            &out.pose,
            &MoveCmd {
                turn_deg: 30,
                forward_mm: 0,
            },
        );
        assert!(!back.collided);
        let mut p = back.pose;
        for _ in 0..5 {
            p = p.turned(30.0);
        }
        let away = execute_move(&w, &p, &MoveCmd::new(0, 500).unwrap());
        assert!(!away.collided && (away.travelled_m - 0.5).abs() < 1e-9);
    }

    #[test]
    fn the_front_fan_reads_what_stands_on_the_floor_and_not_a_table_top_above_it() {
        let room = |z: (f64, f64)| {
            let mut w =
                World::from_plan(0, vec![(Rect::new(0.0, 0.0, 6.0, 4.0), false)], vec![], 0.1);
            // A 0.4 m box 1.0 m ahead of a robot at (2, 2) facing +x, 0.1 m left of its path.
            w.add_box([3.2, 2.1], [0.2, 0.2], z, 0.0, [0, 0, 0]);
            w.finish();
            w
        };
        let pose = Pose::new(2.0, 2.0, 0.0);
        let fan = Fan::PEPPER;
        let on_floor = fan_reading(&room((0.0, 0.5)), &pose, &fan);
        assert!((on_floor[3] - 1.0).abs() < 0.01, "{on_floor:?}");
        // The box is left of the path: the -30 deg corridor passes it.
        assert_eq!(on_floor[0], fan.max_reading_m(), "{on_floor:?}");
        // Raised 0.4..0.75 m (a table top): the fan passes under it.
        let raised = fan_reading(&room((0.4, 0.75)), &pose, &fan);
        assert_eq!(raised, [fan.max_reading_m(); 7]);
        // Facing the wall 1.0 m away: the wall is read.
        let wall = fan_reading(&room((0.4, 0.75)), &Pose::new(5.0, 1.0, 0.0), &fan);
        assert!((0.9..=1.05).contains(&wall[3]), "{wall:?}");
        // Turned away from the box, beside the fan: nothing.
        let aside = fan_reading(&room((0.0, 0.5)), &Pose::new(2.0, 2.0, 90.0), &fan);
        assert_eq!(aside, [fan.max_reading_m(); 7]);
    }

    #[test]
    fn an_intruder_lands_under_the_view_in_the_path_and_only_the_fan_sees_it() {
        let rig = Rig::ideal(160, 120, 61.0, 0.05, 0.95, 25.0);
        let mut r = Renderer::new(&rig);
        let fan = Fan::PEPPER;
        let mut placed = 0;
        for seed in 0..6u64 {
            let mut w =
                World::from_plan(0, vec![(Rect::new(0.0, 0.0, 6.0, 4.0), false)], vec![], 0.1);
            w.finish();
            let pose = Pose::new(1.5, 2.0, 20.0 * seed as f64);
            let app = Appearance::clean();
            let (mut f, mut before, mut after) = (
                StereoFrame::default(),
                GroundTruth::default(),
                GroundTruth::default(),
            );
            r.render(&w, &pose, &app, &mut f, &mut before);
            let blockers = w.blockers.len();
            let mut rng = Pcg64Mcg::seed_from_u64(seed);
            let Some(fp) = place_intruder(&mut w, &pose, &mut r, &mut rng) else {
                continue;
            };
            placed += 1;
            assert_eq!(w.blockers.len(), blockers + 1);
            // Its footprint lies 0.30-0.60 m ahead, clear of the robot.
            let d = fp.distance([pose.x, pose.y]);
            assert!((INTRUDER_NEAR_M - 1e-6..INTRUDER_FAR_M).contains(&d), "{d}");
            // The cameras' view is unchanged: the same floor and classes in every pixel.
            r.render(&w, &pose, &app, &mut f, &mut after);
            assert_eq!(after.floor, before.floor);
            assert_eq!(after.class, before.class);
            // The fan reads it in the corridors it stands in, nearer than the fan's reach.
            let reading = fan_reading(&w, &pose, &fan);
            assert!(reading[3] < INTRUDER_FAR_M as f32 + 0.05, "{reading:?}");
            // And walking 0.5 m ahead runs into it.
            let out = execute_move(&w, &pose, &MoveCmd::new(0, 500).unwrap());
            assert!(out.collided, "{out:?}");
        }
        assert!(placed >= 4, "only {placed} of 6 placed");
    }

    #[test]
    fn oracle_drives_without_collisions_and_beats_random() {
        let cfg = WorldConfig {
            floor_res: 64,
            wall_res: 64,
            object_res: 16,
            clutter: 1.5,
        };
        let rig = Rig::ideal(80, 60, 61.0, 0.05, 0.95, 25.0);
        let mut r = Renderer::new(&rig);
        let dc = DriveConfig {
            moves: 60,
            camera_effects: false,
            front_range: None,
            intruders: 0.0,
        };
        let clock = ManualClock::new();
        let mut oracle_total = DriveStats::default();
        let mut random_total = DriveStats::default();
        for i in 0..4 {
            let world = World::generate_with(drive_world_seed(1, i), &cfg);
            let start = crate::sim::dataset::sample_pose(&world, &mut Pcg64Mcg::seed_from_u64(i)).0;
            let mut o = OraclePolicy::new(DEFAULT_STEP_M);
            oracle_total.add(&drive_world(&world, start, &mut o, &mut r, &dc, &clock, i).unwrap());
            let mut rp = RandomPolicy::new(i, DEFAULT_STEP_M);
            random_total.add(&drive_world(&world, start, &mut rp, &mut r, &dc, &clock, i).unwrap());
        }
        assert_eq!(oracle_total.collisions, 0, "{oracle_total:?}");
        assert!(oracle_total.distance_m > 20.0, "{oracle_total:?}");
        assert!(random_total.collisions > 5, "{random_total:?}");
        assert_eq!(oracle_total.moves, 240);
        assert!(clock.now_us() > 0);
    }
}
