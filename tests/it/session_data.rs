//! The committed simulator sessions under `tests/data/sessions/` open, replay and carry
//! consistent ground truth (they are fixtures for later host tests of the pipeline).

use navcam::clock::Clock;
use navcam::nav::label_from_free;
use navcam::session::{Pace, ReplaySource, SessionReader, SourceKind};
use navcam::source::{FrameSource, StereoFrame};

const SESSIONS: [&str; 5] = [
    "sim-walk-furnished",
    "sim-walk-doorway",
    "sim-walk-blocked",
    "sim-walk-continuous-5fps",
    "sim-stereo-truth",
];

use crate::common;

fn dir(name: &str) -> std::path::PathBuf {
    common::data("sessions").join(name)
}

#[test]
fn committed_sessions_replay_with_consistent_labels() {
    for name in SESSIONS {
        let r = SessionReader::open(&dir(name)).unwrap();
        assert!(r.issues().is_empty(), "{name}: {:?}", r.issues());
        assert_eq!(r.meta().source, SourceKind::Sim);
        assert_eq!((r.meta().rig.width, r.meta().rig.height), (320, 240));
        for (i, rec) in r.frames().iter().enumerate() {
            let t = rec.truth.as_ref().expect("simulated frames carry truth");
            assert_eq!(
                rec.label,
                Some(label_from_free(&t.free_m.unwrap())),
                "{name} {i}"
            );
            let m = r.floor_mask(i).unwrap().unwrap();
            assert_eq!(m.size(), (320, 240));
            assert!(m.data().iter().all(|&v| v == 0 || v == 255));
        }
        let n = r.frames().len();
        let clock = std::sync::Arc::new(navcam::clock::ManualClock::new());
        let mut src = ReplaySource::new(r, Pace::Recorded, clock.clone());
        let mut f = StereoFrame::default();
        let mut got = 0;
        let mut first = None;
        while src.next_into(&mut f).unwrap() {
            assert_eq!(f.left.size(), (320, 240));
            assert_eq!(f.right.size(), (320, 240));
            first.get_or_insert(f.t_left_us);
            got += 1;
        }
        assert_eq!(got, n, "{name}");
        // Recorded pace: the clock advanced by the recording's span.
        assert_eq!(clock.now_us(), f.t_left_us - first.unwrap(), "{name}");
    }
}

#[test]
fn stereo_truth_session_has_floor_plane_disparity() {
    let r = SessionReader::open(&dir("sim-stereo-truth")).unwrap();
    let rig = r.meta().rig.clone();
    for i in 0..r.frames().len() {
        let d = r.disparity(i).unwrap().expect("full truth");
        let m = r.floor_mask(i).unwrap().unwrap();
        let mut n = 0;
        for v in 0..240 {
            let want = rig.floor_disparity(v as f64) as f32;
            for u in 0..320 {
                if m.get(u, v) == 255 {
                    assert!((d.get(u, v) - want).abs() < 1e-3 * want.max(1.0));
                    n += 1;
                }
            }
        }
        assert!(n > 1000, "frame {i}: {n} floor pixels");
    }
}
