//! The agent's per-frame path allocates nothing outside tract: perception (grey conversion,
//! stereo, floor mask), decision, the command link (encode, HMAC, UDP send, retransmissions)
//! and the view picture the dashboard and the report draw, on recorded pairs of the bundled
//! walk. navcam's counting allocator is this test binary's allocator; the binary holds this
//! single test so nothing else allocates meanwhile. (The classifier and segmenter run in
//! tract, whose allocations `navcam bench` counts separately.)

use navcam::agent::perceive::{MaskSource, Perceiver};
use navcam::agent::run::{Agent, AgentSettings, Mode};
use navcam::agent::view::ViewComposer;
use navcam::alloc_count::{CountingAlloc, allocations};
use navcam::clock::{Clock, MonotonicClock};
use navcam::decide::{DecideConfig, Decider};
use navcam::link::{AgentConfig, AgentLink, UdpTransport};
use navcam::session::{Pace, ReplaySource};
use navcam::source::{FrameSource, StereoFrame};
use navcam::stereo::pipeline::PipelineConfig;
use navcam::stereo::{MatcherConfig, Method};
use navcam::wire::{Key, LinkKeys};
use std::path::Path;
use std::sync::Arc;

#[global_allocator]
static GLOBAL: CountingAlloc = CountingAlloc;

#[test]
fn the_agent_allocates_nothing_per_frame() {
    let clock: Arc<dyn Clock> = Arc::new(MonotonicClock::new());
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("data/demo-walk");
    let mut src = ReplaySource::open(&dir, Pace::Fast, clock.clone()).unwrap();
    let rig = src.rig().clone();
    let mut frames = Vec::new();
    for _ in 0..8 {
        let mut f = StereoFrame::with_size(rig.width as usize, rig.height as usize);
        assert!(src.next_into(&mut f).unwrap());
        frames.push(f);
    }
    let stereo = PipelineConfig {
        // Two matcher threads: the worker hand-off must not allocate either.
        matcher: MatcherConfig::new(Method::Sgm, 64, 2),
        ..Default::default()
    };
    // Stereo at half size (the default), with the stereo mask brought back to full size.
    let perceiver =
        Perceiver::with_stereo_scale(&rig, stereo, 2, None, None, None, MaskSource::Stereo)
            .unwrap();
    assert_eq!(perceiver.stereo_scale(), 2);
    let decider = Decider::new(DecideConfig::default()).unwrap();
    // A robot address nobody answers: every command is retransmitted, then given up.
    let silent = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
    let key = Key::generate().unwrap();
    let link = AgentLink::new(
        UdpTransport::bind("127.0.0.1:0").unwrap(),
        silent.local_addr().unwrap(),
        LinkKeys::new(&key),
        clock.clone(),
        AgentConfig::default(),
    );
    let settings = AgentSettings {
        mode: Mode::Continuous,
        ..AgentSettings::default()
    };
    let mut agent = Agent::new(perceiver, decider, link, clock.clone(), settings);
    let mut view = ViewComposer::new(rig.width as usize, rig.height as usize);
    let mut step = |k: usize| {
        let f = &frames[k % frames.len()];
        let ev = agent.on_frame(f, clock.now_us());
        let (d, t) = (ev.decision, ev.timings);
        view.compose(f.seq, &f.left, ev.perceiver, &d, &t, 1.0);
        d
    };
    for k in 0..4 {
        step(k);
    }
    let before = allocations();
    let mut stops = 0;
    for k in 4..20 {
        stops += usize::from(step(k).is_stop());
    }
    let per_frame = (allocations() - before) as f64 / 16.0;
    assert_eq!(per_frame, 0.0, "allocations per frame");
    // The frames were really decided on (not all faults): some moves and the link's sends.
    assert!(stops < 16, "every frame stopped");
    assert!(agent.link().counters().datagrams_sent > 0);
}
