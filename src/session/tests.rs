//! Round trips of the session format: write, read, torn tails, replay pacing.

use super::*;
use crate::clock::ManualClock;
use crate::image::Rgb;

fn frame(seq: u64, w: usize, h: usize) -> StereoFrame {
    let mut f = StereoFrame::with_size(w, h);
    for y in 0..h {
        for x in 0..w {
            f.left
                .set(x, y, [(x * 7 + seq as usize) as u8, (y * 5) as u8, 90]);
            f.right
                .set(x, y, [(x * 3) as u8, (y * 9 + seq as usize) as u8, 30]);
        }
    }
    f.seq = seq;
    f.t_left_us = 1_000_000 + seq * 100_000;
    f.t_right_us = f.t_left_us + 1_500;
    f.label = Label::from_index(seq as usize % 4);
    f
}

fn meta() -> SessionMeta {
    SessionMeta::new(SourceKind::Sim, Rig::ideal(32, 24, 61.0, 0.05, 0.95, 25.0))
}

/// Writes `n` frames (PNG-encoded, so decoding is exact) and returns the encoded left images.
fn write_session(dir: &Path, n: u64, clock: Arc<ManualClock>) -> Vec<Vec<u8>> {
    let mut w = SessionWriter::create(dir, &meta(), clock.clone()).unwrap();
    let mut out = Vec::new();
    for s in 0..n {
        let mut f = frame(s, 32, 24);
        imageio::encode_png_rgb(&f.left, &mut f.left_encoded).unwrap();
        imageio::encode_png_rgb(&f.right, &mut f.right_encoded).unwrap();
        out.push(f.left_encoded.clone());
        let disp = FloatMap::filled(32, 24, 3.5);
        let floor = Gray::filled(32, 24, 255);
        w.append_frame(
            &f,
            Some(TruthData {
                disparity: Some(&disp),
                floor: Some(&floor),
                free_m: Some([1.0; 7]),
                pose: Some(Pose::new(1.0, 2.0, 30.0)),
                misalign_px: Some(0.5),
            }),
        )
        .unwrap();
        clock.advance(Duration::from_millis(100));
    }
    w.close().unwrap();
    out
}

#[test]
fn write_then_read_roundtrips_bytes_records_and_truth() {
    let dir = tempfile::tempdir().unwrap();
    let clock = Arc::new(ManualClock::new());
    let lefts = write_session(dir.path(), 5, clock);
    let r = SessionReader::open(dir.path()).unwrap();
    assert!(r.issues().is_empty(), "{:?}", r.issues());
    assert_eq!(r.meta(), &meta());
    assert_eq!(r.frames().len(), 5);
    for (i, rec) in r.frames().iter().enumerate() {
        let f = frame(i as u64, 32, 24);
        assert_eq!(rec.seq, i as u64);
        assert_eq!((rec.t_left_us, rec.t_right_us), (f.t_left_us, f.t_right_us));
        assert_eq!(rec.label, f.label);
        assert_eq!(rec.left, format!("left/{i:06}.png"));
        // Images are stored byte for byte.
        assert_eq!(std::fs::read(r.path(&rec.left)).unwrap(), lefts[i]);
        let t = rec.truth.as_ref().unwrap();
        assert_eq!(t.free_m, Some([1.0; 7]));
        assert_eq!(t.pose, Some(Pose::new(1.0, 2.0, 30.0)));
    }
    assert_eq!(r.disparity(2).unwrap().unwrap().get(3, 4), 3.5);
    assert_eq!(r.floor_mask(2).unwrap().unwrap().get(3, 4), 255);
    // A second session cannot be created over the first.
    assert!(matches!(
        SessionWriter::create(dir.path(), &meta(), Arc::new(ManualClock::new())),
        Err(SessionError::Exists { .. })
    ));
}

#[test]
fn jpeg_frames_without_bytes_are_encoded() {
    let dir = tempfile::tempdir().unwrap();
    let mut w = SessionWriter::create(dir.path(), &meta(), Arc::new(ManualClock::new())).unwrap();
    w.append_frame(&frame(0, 32, 24), None).unwrap();
    w.close().unwrap();
    let r = SessionReader::open(dir.path()).unwrap();
    assert_eq!(r.frames()[0].left, "left/000000.jpg");
    assert!(r.frames()[0].truth.is_none());
    assert!(
        ImageKind::sniff(&std::fs::read(r.path(&r.frames()[0].right)).unwrap())
            == Some(ImageKind::Jpeg)
    );
}

#[test]
fn writer_rejects_bytes_that_are_not_images() {
    let dir = tempfile::tempdir().unwrap();
    let mut w = SessionWriter::create(dir.path(), &meta(), Arc::new(ManualClock::new())).unwrap();
    let e = w
        .append(3, 0, 0, b"garbage", b"garbage", None, None)
        .unwrap_err();
    assert!(e.to_string().contains("frame 3"), "{e}");
}

#[test]
fn syncs_at_most_once_per_interval_and_on_close() {
    let dir = tempfile::tempdir().unwrap();
    let clock = Arc::new(ManualClock::new());
    let mut w = SessionWriter::create(dir.path(), &meta(), clock.clone()).unwrap();
    let mut f = frame(0, 32, 24);
    imageio::encode_png_rgb(&f.left, &mut f.left_encoded).unwrap();
    imageio::encode_png_rgb(&f.right, &mut f.right_encoded).unwrap();
    // 25 frames 100 ms apart: 2.4 s of recording.
    for s in 0..25 {
        f.seq = s;
        w.append_frame(&f, None).unwrap();
        clock.advance(Duration::from_millis(100));
    }
    // One sync per elapsed second, not one per frame.
    assert_eq!(w.syncs(), 2);
    // Everything up to the last sync is complete on disk even before close.
    let r = SessionReader::open(dir.path()).unwrap();
    assert_eq!(r.frames().len(), 25);
    w.close().unwrap();
}

#[test]
fn torn_last_line_and_truncated_tail_images_are_tolerated() {
    let dir = tempfile::tempdir().unwrap();
    write_session(dir.path(), 6, Arc::new(ManualClock::new()));
    let fpath = dir.path().join("frames.jsonl");
    // Cut the last line in half, as a power loss while appending would.
    let text = std::fs::read_to_string(&fpath).unwrap();
    let cut = text.len() - text.lines().last().unwrap().len() / 2 - 1;
    std::fs::write(&fpath, &text[..cut]).unwrap();
    // Truncate the right image of frame 4 and delete the left image of... nothing else.
    let p = dir.path().join("right/000004.png");
    let b = std::fs::read(&p).unwrap();
    std::fs::write(&p, &b[..b.len() / 2]).unwrap();
    let r = SessionReader::open(dir.path()).unwrap();
    assert_eq!(r.frames().len(), 4, "frames 0-3 survive");
    assert!(
        matches!(r.issues()[0], ReadIssue::TornLastLine { line: 6, .. }),
        "{:?}",
        r.issues()
    );
    assert!(
        matches!(&r.issues()[1], ReadIssue::IncompleteTailFrame { seq: 4, reason } if reason.contains("truncated"))
    );
    // A missing file at the tail is dropped the same way.
    std::fs::remove_file(dir.path().join("left/000003.png")).unwrap();
    let r = SessionReader::open(dir.path()).unwrap();
    assert_eq!(r.frames().len(), 3);
}

#[test]
fn corrupt_line_in_the_middle_is_an_error_naming_the_line() {
    let dir = tempfile::tempdir().unwrap();
    write_session(dir.path(), 3, Arc::new(ManualClock::new()));
    let fpath = dir.path().join("frames.jsonl");
    let text = std::fs::read_to_string(&fpath).unwrap();
    let mut lines: Vec<&str> = text.lines().collect();
    lines[1] = "{\"seq\": oops";
    std::fs::write(&fpath, lines.join("\n") + "\n").unwrap();
    let e = SessionReader::open(dir.path()).unwrap_err().to_string();
    assert!(e.contains("frames.jsonl:2"), "{e}");
    // Paths that escape the session are refused.
    lines[1] =
        r#"{"seq":1,"t_left_us":0,"t_right_us":0,"left":"../x.png","right":"right/000001.png"}"#;
    std::fs::write(&fpath, lines.join("\n") + "\n").unwrap();
    let e = SessionReader::open(dir.path()).unwrap_err().to_string();
    assert!(e.contains("leaves the session"), "{e}");
    // A broken session.toml names the file.
    std::fs::write(dir.path().join("session.toml"), "navcam_version = 3").unwrap();
    let e = SessionReader::open(dir.path()).unwrap_err().to_string();
    assert!(e.contains("session.toml"), "{e}");
}

#[test]
fn replay_fast_decodes_into_caller_buffers() {
    let dir = tempfile::tempdir().unwrap();
    let lefts = write_session(dir.path(), 4, Arc::new(ManualClock::new()));
    let clock = Arc::new(ManualClock::new());
    let mut src = ReplaySource::open(dir.path(), Pace::Fast, clock.clone()).unwrap();
    assert_eq!(src.rig().width, 32);
    let mut f = StereoFrame::default();
    for i in 0..4u64 {
        assert!(src.next_into(&mut f).unwrap());
        let want = frame(i, 32, 24);
        assert_eq!(f.seq, i);
        assert_eq!(f.left, want.left);
        assert_eq!(f.right, want.right);
        assert_eq!(f.label, want.label);
        assert_eq!(f.left_encoded, lefts[i as usize]);
        assert_eq!(f.t_right_us, want.t_right_us);
    }
    assert!(!src.next_into(&mut f).unwrap());
    assert_eq!(clock.now_us(), 0, "fast replay never waits");
}

#[test]
fn replay_at_recorded_pace_waits_on_the_clock() {
    let dir = tempfile::tempdir().unwrap();
    write_session(dir.path(), 4, Arc::new(ManualClock::new()));
    let clock = Arc::new(ManualClock::starting_at(5_000_000));
    let mut src = ReplaySource::open(dir.path(), Pace::Recorded, clock.clone()).unwrap();
    let mut f = StereoFrame::default();
    let mut delivered = Vec::new();
    while src.next_into(&mut f).unwrap() {
        delivered.push(clock.now_us());
    }
    // Frames were recorded 100 ms apart.
    assert_eq!(delivered, vec![5_000_000, 5_100_000, 5_200_000, 5_300_000]);
    // Looping starts over.
    src.set_looping(true);
    assert!(src.next_into(&mut f).unwrap());
    assert_eq!(f.seq, 0);
}

#[test]
fn replay_reports_a_corrupt_frame_and_goes_on() {
    let dir = tempfile::tempdir().unwrap();
    write_session(dir.path(), 4, Arc::new(ManualClock::new()));
    // Corrupt a frame in the middle (the tail check only looks at the end).
    std::fs::write(
        dir.path().join("left/000001.png"),
        b"\x89PNG\r\n\x1a\nbroken",
    )
    .unwrap();
    let mut src = ReplaySource::open(dir.path(), Pace::Fast, Arc::new(ManualClock::new())).unwrap();
    let mut f = StereoFrame::default();
    assert!(src.next_into(&mut f).unwrap());
    let e = src.next_into(&mut f).unwrap_err();
    assert!(matches!(e, SourceError::Corrupt { seq: 1, .. }), "{e}");
    assert!(e.to_string().contains("000001.png"));
    assert!(src.next_into(&mut f).unwrap());
    assert_eq!(f.seq, 2);
}

#[test]
fn replay_rejects_images_of_the_wrong_size() {
    let dir = tempfile::tempdir().unwrap();
    write_session(dir.path(), 2, Arc::new(ManualClock::new()));
    let mut small = Vec::new();
    imageio::encode_png_rgb(&Rgb::new(8, 8), &mut small).unwrap();
    std::fs::write(dir.path().join("left/000000.png"), &small).unwrap();
    let mut src = ReplaySource::open(dir.path(), Pace::Fast, Arc::new(ManualClock::new())).unwrap();
    let e = src
        .next_into(&mut StereoFrame::default())
        .unwrap_err()
        .to_string();
    assert!(e.contains("8x8 image in a 32x24 session"), "{e}");
}

#[test]
fn decode_handles_grey_and_rejects_garbage() {
    let g = Gray::filled(4, 3, 77);
    let p = tempfile::tempdir().unwrap();
    let path = p.path().join("g.png");
    imageio::write_gray(&path, &g).unwrap();
    let mut out = Rgb::default();
    decode_rgb_into(&std::fs::read(&path).unwrap(), &mut out).unwrap();
    assert_eq!(out.size(), (4, 3));
    assert_eq!(out.get(2, 1), [77, 77, 77]);
    assert!(decode_rgb_into(b"nope", &mut out).is_err());
    assert!(decode_rgb_into(&[0xFF, 0xD8, 0xFF, 0x00], &mut out).is_err());
}
