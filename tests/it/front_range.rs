//! The robot's own front range sensor in closed loop (`navcam::range`): a low box in the blind
//! zone at the robot's feet, which the cameras cannot see, is walked into by the agent without
//! the sensor's reading and avoided with it. The whole chain runs: the simulated fan reads the
//! world, the reading reaches the decider as the opening Stop's Ack would bring it, and the
//! agent (committed segmenter and classifier, stereo, obstacle memory) decides.

use navcam::agent::build::{Models, build};
use navcam::agent::policy::AgentPolicy;
use navcam::clock::ManualClock;
use navcam::config::Config;
use navcam::range::Fan;
use navcam::rig::Rig;
use navcam::sim::dataset::sample_pose;
use navcam::sim::drive::{DriveConfig, DriveStats, drive_world, fan_reading};
use navcam::sim::geom::Pose;
use navcam::sim::render::Renderer;
use navcam::sim::world::{World, WorldConfig};
use rand::SeedableRng;

use crate::common;

fn agent(rig: &Rig) -> AgentPolicy {
    let mut cfg = Config::default();
    cfg.models.classifier = common::repo("models/classifier_int8.onnx");
    cfg.models.segmenter = common::repo("models/segment_int8.onnx");
    cfg.models.fusion = common::repo("models/fusion.json");
    cfg.stereo.threads = 1;
    let (p, d) = build(&cfg, rig, None, Models::Required).expect("committed models load");
    AgentPolicy::new(p, d)
}

/// `world` with a box 0.15 m tall, 0.15 m deep and 0.4 m wide whose front face is 0.45 m ahead
/// of `pose` (0.21 m beyond Pepper's front): under the camera's view, which starts at 0.83 m,
/// and low enough that no image row shows it.
fn with_low_box(world: &World, pose: &Pose) -> World {
    let mut w = world.clone();
    let d = pose.dir();
    let c = [pose.x + d[0] * 0.525, pose.y + d[1] * 0.525];
    let mat = w.rooms[0].wall;
    w.add_box(
        c,
        [0.075, 0.2],
        (0.0, 0.15),
        pose.yaw_deg.to_radians(),
        [mat; 3],
    );
    w.finish();
    w
}

fn drive(world: &World, start: Pose, fan: Option<Fan>, rig: &Rig) -> DriveStats {
    let mut renderer = Renderer::new(rig);
    let cfg = DriveConfig {
        moves: 3,
        camera_effects: false,
        front_range: fan,
        intruders: 0.0,
    };
    let mut policy = agent(rig);
    drive_world(
        world,
        start,
        &mut policy,
        &mut renderer,
        &cfg,
        &ManualClock::new(),
        1,
    )
    .unwrap()
}

#[test]
fn the_front_laser_keeps_the_agent_out_of_a_low_box_the_cameras_cannot_see() {
    let rig = Rig::default();
    let fan = Fan::PEPPER;
    let mut found = 0;
    for seed in 0..12u64 {
        let base = World::generate_with(9_000 + seed, &WorldConfig::default());
        let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(seed);
        let start = sample_pose(&base, &mut rng).0;
        // A start with the straight corridor free for 2 m, so that the box is all there is.
        if base.free_space(&start)[3] < 2.0 {
            continue;
        }
        let world = with_low_box(&base, &start);
        let reading = fan_reading(&world, &start, &fan);
        assert!(
            (reading[3] - 0.45).abs() < 0.02,
            "the fan sees the box: {reading:?}"
        );
        assert!(world.free_space(&start)[3] < 0.5);
        let blind = drive(&world, start, None, &rig);
        if blind.collisions == 0 {
            // The agent did not walk straight ahead here (it turned for something else).
            continue;
        }
        found += 1;
        let seeing = drive(&world, start, Some(fan), &rig);
        assert_eq!(
            seeing.collisions, 0,
            "seed {seed}: with the reading {seeing:?}, without {blind:?}"
        );
        if found == 2 {
            break;
        }
    }
    assert!(
        found > 0,
        "no start where the agent without the fan walks into the box"
    );
}
