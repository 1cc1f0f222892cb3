//! The recorder against fake cameras with injected faults, writing real sessions: latched
//! labels, pause, corrupt frames and an unplug during a recording; a write error that stops
//! the recording cleanly and keeps what was written; step mode with a robot and buffered
//! frames flushed after each move.

use navcam::capture::fake::{FakeOpener, FakeScript, Fault};
use navcam::capture::labels::{Indicator, LabelError, LabelEvent, LabelInput};
use navcam::capture::record::{self, PairSink, RecordOptions, StepRobot, Stopped};
use navcam::capture::{CameraPairSource, CaptureConfig, Eye};
use navcam::clock::{Clock, ManualClock};
use navcam::nav::Label;
use navcam::rig::Rig;
use navcam::session::{
    SessionError, SessionMeta, SessionReader, SessionWriter, SourceKind, TruthData,
};
use navcam::source::StereoFrame;
use std::sync::Arc;
use std::sync::atomic::AtomicBool;
use std::time::Duration;

const PERIOD: u64 = 33_333;
const START: u64 = 1_000_000;

fn cameras(script: FakeScript, clock: &ManualClock) -> CameraPairSource<FakeOpener> {
    let c = CaptureConfig {
        width: 64,
        height: 48,
        out_width: 32,
        out_height: 24,
        ..CaptureConfig::default()
    };
    let opener = FakeOpener::new(script, 64, 48, clock.clone());
    CameraPairSource::new(opener, &c, Arc::new(clock.clone()))
}

/// Operator events at given clock times; records what the LED showed.
struct Scripted {
    clock: ManualClock,
    events: Vec<(u64, LabelEvent)>,
    led: Vec<Indicator>,
}

impl LabelInput for Scripted {
    fn poll(&mut self) -> Result<Option<LabelEvent>, LabelError> {
        let now = self.clock.now_us();
        match self.events.first() {
            Some(&(t, e)) if t <= now => {
                self.events.remove(0);
                Ok(Some(e))
            }
            _ => Ok(None),
        }
    }
    fn indicate(&mut self, state: Indicator) -> Result<(), LabelError> {
        if self.led.last() != Some(&state) {
            self.led.push(state);
        }
        Ok(())
    }
}

fn writer(dir: &std::path::Path, clock: &ManualClock) -> SessionWriter {
    let meta = SessionMeta::new(SourceKind::V4l, Rig::default().scaled_to(64, 48));
    SessionWriter::create(dir, &meta, Arc::new(clock.clone())).unwrap()
}

fn tick_of(t_us: u64) -> u64 {
    (t_us - START) / PERIOD
}

#[test]
fn continuous_recording_latches_labels_pauses_and_rides_out_faults() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("s");
    let clock = ManualClock::starting_at(START - 10_000);
    let at = |k: u64| START + k * PERIOD + 20_000; // after tick k's pair arrived
    let script = FakeScript::steady(160, START, PERIOD, 2_000)
        .fault(Eye::Left, 15, Fault::Truncated)
        .unplug(at(60), at(75));
    let mut src = cameras(script, &clock);
    let mut labels = Scripted {
        clock: clock.clone(),
        events: vec![
            (at(9), LabelEvent::Label(Label::Left)),
            (at(29), LabelEvent::Label(Label::Straight)),
            (at(39), LabelEvent::TogglePause),
            (at(49), LabelEvent::TogglePause),
            (at(99), LabelEvent::Discard),
            (at(109), LabelEvent::Label(Label::Blocked)),
            (at(119), LabelEvent::Quit),
        ],
        led: Vec::new(),
    };
    let mut w = writer(&dir, &clock);
    let stop = AtomicBool::new(false);
    let s = record::record(
        &mut src,
        &mut labels,
        &mut w,
        None,
        &clock,
        &RecordOptions::default(),
        &stop,
    )
    .unwrap();
    w.close().unwrap();
    assert_eq!(s.stopped, Stopped::Quit);
    assert_eq!(s.corrupt, 1);
    assert!(s.source_errors >= 1, "the unplug was reported");
    let r = SessionReader::open(&dir).unwrap();
    assert!(r.issues().is_empty(), "{:?}", r.issues());
    let got: Vec<(u64, Option<Label>)> = r
        .frames()
        .iter()
        .map(|f| (tick_of(f.t_left_us), f.label))
        .collect();
    let label_at = |k: u64| got.iter().find(|(t, _)| *t == k).map(|(_, l)| *l);
    assert_eq!(label_at(5), Some(None), "unlabelled before the first press");
    assert_eq!(label_at(12), Some(Some(Label::Left)));
    assert_eq!(label_at(15), None, "the corrupt pair is not recorded");
    assert_eq!(label_at(35), Some(Some(Label::Straight)));
    assert!(
        got.iter().all(|(t, _)| !(41..=49).contains(t)),
        "nothing recorded while paused"
    );
    assert_eq!(
        label_at(55),
        Some(Some(Label::Straight)),
        "resumed with the latched label"
    );
    assert!(got.iter().all(|(t, _)| !(61..75).contains(t)), "unplugged");
    assert_eq!(label_at(105), Some(None), "discarded: no label");
    assert_eq!(label_at(115), Some(Some(Label::Blocked)));
    assert!(got.iter().all(|(t, _)| *t <= 120));
    assert_eq!(s.written as usize, got.len());
    assert_eq!(
        s.labelled[Label::Left.index()] as usize,
        got.iter().filter(|(_, l)| *l == Some(Label::Left)).count()
    );
    // The bytes stored are the completed MJPEG frames, readable by any decoder.
    let left0 = std::fs::read(r.path(&r.frames()[0].left)).unwrap();
    assert!(image::load_from_memory(&left0).is_ok());
    assert_eq!(
        labels.led,
        vec![
            Indicator::Recording,
            Indicator::Idle,
            Indicator::Recording,
            Indicator::Idle
        ]
    );
}

/// A sink that fails like a full disk once `limit` image bytes were written.
struct FullDisk {
    inner: SessionWriter,
    limit: usize,
    used: usize,
}

impl PairSink for FullDisk {
    fn append(
        &mut self,
        f: &StereoFrame,
        truth: Option<TruthData<'_>>,
    ) -> Result<(), SessionError> {
        let n = f.left_encoded.len() + f.right_encoded.len();
        if self.used + n > self.limit {
            return Err(SessionError::Io {
                path: self.inner.dir().join("left"),
                source: std::io::Error::from_raw_os_error(libc::ENOSPC),
            });
        }
        self.used += n;
        PairSink::append(&mut self.inner, f, truth)
    }
    fn sync(&mut self) -> Result<(), SessionError> {
        PairSink::sync(&mut self.inner)
    }
}

#[test]
fn a_full_disk_stops_the_recording_and_keeps_what_was_written() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("s");
    let clock = ManualClock::starting_at(START - 10_000);
    let mut src = cameras(FakeScript::steady(100, START, PERIOD, 1_000), &clock);
    // Room for about 7.5 pairs of ~2 x 330 bytes.
    let mut sink = FullDisk {
        inner: writer(&dir, &clock),
        limit: 5_000,
        used: 0,
    };
    let mut labels = navcam::capture::labels::NoLabels;
    let s = record::record(
        &mut src,
        &mut labels,
        &mut sink,
        None,
        &clock,
        &RecordOptions::default(),
        &AtomicBool::new(false),
    )
    .unwrap();
    let Stopped::WriteError(msg) = &s.stopped else {
        panic!("{:?}", s.stopped)
    };
    assert!(msg.contains("No space left on device"), "{msg}");
    assert!(s.written >= 2 && s.written < 10, "{}", s.written);
    drop(sink);
    let r = SessionReader::open(&dir).unwrap();
    assert_eq!(r.frames().len() as u64, s.written);
    assert!(src.opener().remaining() > 50, "it stopped at once");
}

/// A robot that records the moves it was asked for and takes its time.
struct FakeRobot {
    clock: ManualClock,
    steps: Vec<Label>,
    stops: u32,
}

impl StepRobot for FakeRobot {
    fn step(&mut self, label: Label) -> Result<Option<String>, String> {
        if label == Label::Blocked {
            return Ok(None);
        }
        self.steps.push(label);
        self.clock.advance(Duration::from_millis(1500));
        Ok(Some(if label == Label::Right {
            "failed (watchdog)".into()
        } else {
            "done".into()
        }))
    }
    fn stop(&mut self) -> Result<(), String> {
        self.stops += 1;
        Ok(())
    }
}

#[test]
fn step_mode_records_one_fresh_pair_per_press_and_moves_the_robot() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("s");
    let clock = ManualClock::starting_at(START - 10_000);
    let mut src = cameras(FakeScript::steady(600, START, PERIOD, 1_000), &clock);
    let s0 = START + 100_000;
    let mut labels = Scripted {
        clock: clock.clone(),
        events: vec![
            (s0, LabelEvent::Label(Label::Left)),
            (s0 + 2_500_000, LabelEvent::Label(Label::Straight)),
            (s0 + 5_000_000, LabelEvent::Label(Label::Blocked)),
            (s0 + 5_500_000, LabelEvent::Discard),
            (s0 + 6_000_000, LabelEvent::Label(Label::Right)),
            (s0 + 9_000_000, LabelEvent::Quit),
        ],
        led: Vec::new(),
    };
    let mut robot = FakeRobot {
        clock: clock.clone(),
        steps: Vec::new(),
        stops: 0,
    };
    let mut w = writer(&dir, &clock);
    let opts = RecordOptions {
        step: true,
        flush_pairs: 4,
        settle: Duration::from_millis(300),
        ..RecordOptions::default()
    };
    let s = record::record(
        &mut src,
        &mut labels,
        &mut w,
        Some(&mut robot),
        &clock,
        &opts,
        &AtomicBool::new(false),
    )
    .unwrap();
    w.close().unwrap();
    assert_eq!(s.stopped, Stopped::Quit);
    assert_eq!(
        robot.steps,
        vec![Label::Left, Label::Straight, Label::Right]
    );
    assert_eq!((s.moves, s.moves_failed), (3, 1));
    let r = SessionReader::open(&dir).unwrap();
    let labels_got: Vec<Option<Label>> = r.frames().iter().map(|f| f.label).collect();
    assert_eq!(
        labels_got,
        vec![
            Some(Label::Left),
            Some(Label::Straight),
            Some(Label::Blocked),
            None,
            Some(Label::Right)
        ]
    );
    // Each pair was captured after its press (frames arrive 5 ms after capture): the four
    // pairs the drivers held from before were thrown away (at the first press, just after
    // opening, those four are live frames: that press waits four frame periods longer).
    let presses = [
        s0,
        s0 + 2_500_000,
        s0 + 5_000_000,
        s0 + 5_500_000,
        s0 + 6_000_000,
    ];
    for (f, press) in r.frames().iter().zip(presses) {
        assert!(
            f.t_left_us + 5_000 > press && f.t_left_us < press + 6 * PERIOD,
            "pair at {} for a press at {press}",
            f.t_left_us
        );
    }
}
