//! The camera-pair source against scripted fake cameras (no V4L2 here): pairing of a steady
//! stream, injected faults (dropped frames, extra skew, damaged buffers, corrupt and
//! truncated JPEGs), unplug with reconnect and backoff, a stalled camera, all on a manual
//! clock.

use navcam::capture::fake::{FakeOpener, FakeScript, Fault, fake_image};
use navcam::capture::{CameraPairSource, CaptureConfig, Eye};
use navcam::clock::{Clock, ManualClock};
use navcam::image::Rgb;
use navcam::source::{FrameSource, SourceError, StereoFrame};
use std::sync::Arc;

const PERIOD: u64 = 33_333;
const START: u64 = 1_000_000;

fn cfg() -> CaptureConfig {
    CaptureConfig {
        width: 64,
        height: 48,
        out_width: 32,
        out_height: 24,
        ..CaptureConfig::default()
    }
}

fn source(script: FakeScript) -> (CameraPairSource<FakeOpener>, ManualClock) {
    let clock = ManualClock::starting_at(START - 10_000);
    let c = cfg();
    let opener = FakeOpener::new(script, c.width as usize, c.height as usize, clock.clone());
    (
        CameraPairSource::new(opener, &c, Arc::new(clock.clone())),
        clock,
    )
}

fn mean(img: &Rgb) -> [f64; 3] {
    let mut s = [0f64; 3];
    for p in img.data() {
        for c in 0..3 {
            s[c] += p[c] as f64;
        }
    }
    s.map(|v| v / img.data().len() as f64)
}

/// Drains the source until it ends (times out after the script): pairs and errors in order.
fn drain(
    src: &mut CameraPairSource<FakeOpener>,
    max_calls: usize,
) -> Vec<Result<StereoFrame, String>> {
    let mut out = Vec::new();
    let mut f = StereoFrame::default();
    for _ in 0..max_calls {
        match src.next_into(&mut f) {
            Ok(true) => out.push(Ok(f.clone())),
            Ok(false) => break,
            Err(e) => out.push(Err(e.to_string())),
        }
        if src.opener().remaining() == 0 && !src.is_open() {
            break;
        }
    }
    out
}

#[test]
fn a_steady_stream_pairs_every_tick_with_standard_tables_inserted() {
    let (mut src, _clock) = source(FakeScript::steady(30, START, PERIOD, 3_000));
    let mut f = StereoFrame::default();
    for k in 0..30u64 {
        assert!(src.next_into(&mut f).unwrap());
        assert_eq!(f.t_left_us, START + k * PERIOD);
        assert_eq!(f.t_right_us, f.t_left_us + 3_000);
        assert_eq!(f.seq, k);
        assert_eq!(f.left.size(), (32, 24));
        // Left frames are reddish, right ones bluish; the green channel encodes the tick.
        let (l, r) = (mean(&f.left), mean(&f.right));
        assert!(l[0] > 150.0 && l[2] < 60.0, "{l:?}");
        assert!(r[2] > 150.0 && r[0] < 60.0, "{r:?}");
        let want_g = (20 + ((k % 8) * 37) % 200) as f64;
        assert!(
            (l[1] - want_g).abs() < 6.0,
            "tick {k}: green {} vs {want_g}",
            l[1]
        );
        // The stored bytes are a complete JPEG any reader opens, matching the decoded image.
        let dec = image::load_from_memory(&f.left_encoded).unwrap().to_rgb8();
        assert_eq!((dec.width(), dec.height()), (64, 48));
        let reference = fake_image(Eye::Left, k % 8, 64, 48);
        let err: f64 = dec
            .pixels()
            .zip(reference.data())
            .map(|(a, b)| (a[0] as f64 - b[0] as f64).abs())
            .sum::<f64>()
            / (64.0 * 48.0);
        assert!(err < 6.0, "JPEG error {err}");
    }
    let s = src.stats();
    assert_eq!(s.delivered, 30);
    assert_eq!(s.tables_inserted, 60);
    assert_eq!(s.pair.dropped(Eye::Left) + s.pair.dropped(Eye::Right), 0);
    assert_eq!(s.pair.max_skew_us, 3_000);
    // Nothing more: the stream stalls and times out (then the source would reopen).
    let e = src.next_into(&mut f).unwrap_err();
    assert!(matches!(e, SourceError::Timeout { .. }), "{e}");
    assert!(!src.is_open());
}

#[test]
fn dropped_and_skewed_frames_are_counted_and_never_mispaired() {
    let script = FakeScript::steady(20, START, PERIOD, 2_000)
        .drop_frame(Eye::Left, 3)
        .drop_frame(Eye::Right, 7)
        .shift(Eye::Right, 10, 14_000) // 16 ms skew: beyond the 10 ms limit
        .shift(Eye::Left, 12, 6_000); // 4 ms the other way: still pairs
    let (mut src, _clock) = source(script);
    let got = drain(&mut src, 40);
    let pairs: Vec<&StereoFrame> = got.iter().filter_map(|r| r.as_ref().ok()).collect();
    let ticks: Vec<u64> = pairs
        .iter()
        .map(|f| (f.t_left_us - START) / PERIOD)
        .collect();
    let want: Vec<u64> = (0..20).filter(|k| ![3, 7, 10].contains(k)).collect();
    assert_eq!(ticks, want);
    for f in &pairs {
        assert!(f.skew_us() <= 10_000);
    }
    let s = src.stats();
    // Unpaired: right 3, left 7, and both frames of tick 10.
    assert_eq!(s.pair.unpaired[0] + s.pair.unpaired[1], 4, "{:?}", s.pair);
    // Sequence numbers count left frames, so the gap at the dropped left frame shows.
    let seqs: Vec<u64> = pairs.iter().map(|f| f.seq).collect();
    assert_eq!(
        &seqs[..4],
        &[0, 1, 2, 3],
        "left 3 was dropped, so left 4 is the 4th"
    );
}

#[test]
fn damaged_and_corrupt_frames_lose_their_pair_only() {
    let script = FakeScript::steady(12, START, PERIOD, 1_000)
        .fault(Eye::Left, 2, Fault::Damaged)
        .fault(Eye::Right, 4, Fault::Truncated)
        .fault(Eye::Left, 6, Fault::Garbage)
        .fault(Eye::Right, 8, Fault::WrongSize);
    let (mut src, _clock) = source(script);
    let got = drain(&mut src, 30);
    let mut ticks = Vec::new();
    let mut errors = Vec::new();
    for r in &got {
        match r {
            Ok(f) => ticks.push((f.t_left_us - START) / PERIOD),
            Err(e) => errors.push(e.clone()),
        }
    }
    // The damaged buffer is skipped by the driver flag; the other three fail to decode:
    // cut short, not a JPEG, and a frame of the wrong size.
    assert_eq!(ticks, vec![0, 1, 3, 5, 7, 9, 10, 11]);
    let corrupt: Vec<&String> = errors
        .iter()
        .filter(|e| e.contains("corrupt frame"))
        .collect();
    assert_eq!(corrupt.len(), 3, "{errors:?}");
    assert!(
        corrupt[0].contains("right") && corrupt[0].contains("cut short"),
        "{}",
        corrupt[0]
    );
    assert!(
        corrupt[1].contains("left") && corrupt[1].contains("SOI"),
        "{}",
        corrupt[1]
    );
    assert!(
        corrupt[2].contains("32x24, expected 64x48"),
        "{}",
        corrupt[2]
    );
    let s = src.stats();
    assert_eq!((s.damaged, s.corrupt), (1, 3));
    assert_eq!(s.opens, 1, "corrupt frames never reopen the cameras");
}

#[test]
fn an_unplug_reports_disconnected_backs_off_and_resumes_after_replug() {
    let unplug_at = START + 20 * PERIOD + 10_000;
    let replug_at = START + 75 * PERIOD;
    let script = FakeScript::steady(200, START, PERIOD, 2_000).unplug(unplug_at, replug_at);
    let (mut src, clock) = source(script);
    let mut f = StereoFrame::default();
    let mut before = 0;
    let err = loop {
        match src.next_into(&mut f) {
            Ok(true) => before += 1,
            Ok(false) => panic!("live sources never end"),
            Err(e) => break e,
        }
    };
    assert_eq!(before, 21, "ticks 0..=20 were paired before the unplug");
    assert!(matches!(err, SourceError::Disconnected { .. }), "{err}");
    assert_eq!(clock.now_us(), unplug_at);
    // Reopen attempts back off: 250 ms, then 500 ms, then 1 s, ... until the replug.
    let mut attempts = Vec::new();
    let resumed = loop {
        match src.next_into(&mut f) {
            Ok(true) => break f.clone(),
            Ok(false) => panic!(),
            Err(e) => {
                assert!(matches!(e, SourceError::Disconnected { .. }), "{e}");
                attempts.push(clock.now_us() - unplug_at);
            }
        }
    };
    // The camera is back after 1.82 s: the attempts at +0.25, +0.75 and +1.75 s failed, the
    // one at +3.75 s opened it.
    assert_eq!(attempts, vec![250_000, 750_000, 1_750_000]);
    assert!(
        resumed.t_left_us >= unplug_at + 3_750_000,
        "only frames after the reopen"
    );
    let s = src.stats();
    assert_eq!(s.opens, 2);
    assert_eq!(s.disconnects, 1);
    assert_eq!(s.failed_opens, 3);
    // Pairs keep flowing after the reopen.
    for _ in 0..10 {
        assert!(src.next_into(&mut f).unwrap());
        assert!(f.skew_us() <= 2_000);
    }
}

#[test]
fn a_stalled_camera_times_out_and_the_source_restarts_the_stream() {
    let mut script = FakeScript::steady(60, START, PERIOD, 1_000);
    // The right camera delivers nothing between ticks 10 and 49.
    for k in 10..50 {
        script = script.drop_frame(Eye::Right, k);
    }
    let (mut src, clock) = source(script);
    let mut f = StereoFrame::default();
    for _ in 0..10 {
        assert!(src.next_into(&mut f).unwrap());
    }
    let t0 = clock.now_us();
    let e = src.next_into(&mut f).unwrap_err();
    assert!(
        matches!(
            e,
            SourceError::Timeout {
                waited_ms: 1000,
                ..
            }
        ),
        "{e}"
    );
    assert_eq!(clock.now_us() - t0, 1_000_000);
    let s = src.stats();
    assert_eq!(s.timeouts, 1);
    // A second of left frames piled up: eight queued, the rest overflowed.
    assert!(s.pair.overflow[0] >= 20, "{:?}", s.pair);
    // The next call reopens (no backoff after a timeout) and pairs again once right is back.
    let mut resumed = None;
    for _ in 0..5 {
        match src.next_into(&mut f) {
            Ok(true) => {
                resumed = Some((f.t_left_us - START) / PERIOD);
                break;
            }
            Ok(false) => panic!(),
            Err(e) => assert!(matches!(e, SourceError::Timeout { .. }), "{e}"),
        }
    }
    assert!(resumed.is_some_and(|k| k >= 50), "{resumed:?}");
    assert!(src.stats().opens >= 2);
}
