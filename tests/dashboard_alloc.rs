//! Publishing to the dashboard costs the pipeline thread no allocation per frame: with a
//! running dashboard and no viewer, the agent's frames are published (status slot, operator
//! control) without allocating. navcam's counting allocator is this binary's allocator and
//! this is its only test; the server's threads are idle while it counts. (With a viewer, the
//! pipeline composes into the `ViewComposer`'s canvas and the slot's image, both reused, which
//! `tests/agent_alloc.rs` covers for the composer; the encoder thread then allocates on its
//! own, which the global counter cannot tell apart.)

use navcam::agent::perceive::{MaskSource, Perceiver};
use navcam::agent::run::{AgentStats, FrameEvent, RobotState};
use navcam::alloc_count::{CountingAlloc, allocations};
use navcam::clock::{Clock, ManualClock};
use navcam::dashboard::{Dashboard, DashboardConfig, DashboardMode};
use navcam::decide::{DecideConfig, Decider};
use navcam::link::AgentCounters;
use navcam::session::{Pace, ReplaySource};
use navcam::source::{FrameSource, StereoFrame};
use navcam::stereo::pipeline::PipelineConfig;
use std::path::Path;
use std::sync::Arc;
use std::time::Duration;

#[global_allocator]
static GLOBAL: CountingAlloc = CountingAlloc;

#[test]
fn publishing_frames_allocates_nothing_in_the_pipeline_thread() {
    let clock: Arc<dyn Clock> = Arc::new(ManualClock::new());
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("data/demo-walk");
    let mut src = ReplaySource::open(&dir, Pace::Fast, clock).unwrap();
    let rig = src.rig().clone();
    let mut frames = Vec::new();
    for _ in 0..4 {
        let mut f = StereoFrame::with_size(rig.width as usize, rig.height as usize);
        assert!(src.next_into(&mut f).unwrap());
        frames.push(f);
    }
    let mut perceiver = Perceiver::new(
        &rig,
        PipelineConfig::default(),
        None,
        None,
        None,
        MaskSource::Stereo,
    )
    .unwrap();
    let mut decider = Decider::new(DecideConfig::default()).unwrap();
    let d = Dashboard::start(
        "127.0.0.1:0",
        &DashboardConfig::default(),
        DashboardMode::Agent,
    )
    .unwrap();
    let mut p = d.publisher();
    let control = d.control();
    let mut decisions = Vec::new();
    for f in &frames {
        let perception = perceiver.perceive(f).unwrap();
        decisions.push(decider.decide(&perception));
    }
    let mut publish = |k: usize| {
        let f = &frames[k % frames.len()];
        let ev = FrameEvent {
            frame: f,
            perceiver: &perceiver,
            decision: decisions[k % frames.len()],
            sent: None,
            timings: perceiver.timings(),
            e2e: Duration::from_millis(10),
            robot: RobotState::Moving,
            stats: AgentStats::default(),
            link: AgentCounters::default(),
            paused: false,
        };
        p.frame(&ev);
        assert_eq!(control.take(), None);
    };
    for k in 0..4 {
        publish(k);
    }
    // Let the server threads settle (they start, then wait).
    std::thread::sleep(Duration::from_millis(200));
    let before = allocations();
    for k in 0..32 {
        publish(k);
    }
    let n = allocations() - before;
    assert_eq!(n, 0, "{n} allocations in 32 published frames");
}
