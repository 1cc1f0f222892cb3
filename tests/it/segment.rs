//! The floor segmenter against committed fixtures: its letterbox and mask geometry agree pixel
//! for pixel with the Python training code (`models/train/letterbox.py`, fixtures made by
//! `python -m models.train.make_seg_fixtures`), the committed int8 model runs on tract's int8
//! kernels and finds the floor on held-out simulator frames (fresh world seeds, never trained
//! on), masks come out at each image's own size, and bad models give typed errors naming the file.

use navcam::image::{Gray, Rgb, resize_rgb};
use navcam::imageio::{read_gray, read_rgb};
use navcam::nn::NnError;
use navcam::segment::{
    DEFAULT_MODEL, GRID, INPUT_SIDE, MaskSampler, SegmentError, Segmenter, floor_iou,
    letterbox_into,
};
use std::path::{Path, PathBuf};

fn data(p: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data")
        .join(p)
}

fn product_model() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join(DEFAULT_MODEL)
}

/// The committed held-out simulator samples: (name, frame, ground-truth mask).
fn samples() -> Vec<(String, Rgb, Gray)> {
    let mut out = Vec::new();
    for class in ["Left", "Straight", "Right", "Blocked"] {
        let dir = data(&format!("segment/{class}"));
        let mut names: Vec<PathBuf> = std::fs::read_dir(&dir)
            .unwrap()
            .map(|e| e.unwrap().path())
            .filter(|p| p.to_string_lossy().ends_with(".left.png"))
            .collect();
        names.sort();
        for p in names {
            let floor = PathBuf::from(p.to_string_lossy().replace(".left.png", ".floor.png"));
            out.push((
                format!("{class}/{}", p.file_name().unwrap().to_string_lossy()),
                read_rgb(&p).unwrap(),
                read_gray(&floor).unwrap(),
            ));
        }
    }
    assert_eq!(out.len(), 8, "committed samples");
    out
}

#[test]
fn letterbox_matches_the_training_code() {
    let identity: [f32; 256] = std::array::from_fn(|v| v as f32);
    for (name, frame) in [
        ("straight_0000", "segment/Straight/0000.left.png"),
        ("portrait_150x223", "segment/fixtures/portrait_150x223.png"),
    ] {
        let frame = read_rgb(&data(frame)).unwrap();
        let expected = read_rgb(&data(&format!(
            "segment/fixtures/{name}.letterbox{INPUT_SIDE}.png"
        )))
        .unwrap();
        let mut content = Rgb::default();
        let mut input = vec![0f32; 3 * INPUT_SIDE * INPUT_SIDE];
        letterbox_into(&frame, INPUT_SIDE, &identity, &mut content, &mut input);
        let plane = INPUT_SIDE * INPUT_SIDE;
        let mut differing = 0;
        for (i, px) in expected.data().iter().enumerate() {
            for c in 0..3 {
                differing += (input[c * plane + i] != px[c] as f32) as usize;
            }
        }
        assert_eq!(
            differing, 0,
            "{name}: {differing} values differ from Python's"
        );
    }
}

#[test]
fn mask_sampling_matches_the_training_code() {
    let grid = read_gray(&data(&format!("segment/fixtures/prob_grid{GRID}.png"))).unwrap();
    assert_eq!(grid.size(), (GRID, GRID));
    let prob: Vec<f32> = grid.data().iter().map(|&v| v as f32 / 255.0).collect();
    let mut sampler = MaskSampler::new(INPUT_SIDE, GRID);
    for name in ["straight_0000", "portrait_150x223"] {
        let expected = read_gray(&data(&format!(
            "segment/fixtures/{name}.mask_from_grid.png"
        )))
        .unwrap();
        let mut mask = Gray::new(expected.width(), expected.height());
        sampler.write(&prob, &mut mask);
        let differing = mask
            .data()
            .iter()
            .zip(expected.data())
            .filter(|(a, b)| a != b)
            .count();
        assert_eq!(
            differing, 0,
            "{name}: {differing} pixels differ from Python's"
        );
        // The pattern has both classes, so the comparison is not vacuous.
        assert!(mask.data().contains(&0) && mask.data().contains(&255));
    }
}

#[test]
fn committed_model_runs_on_int8_kernels() {
    let seg = Segmenter::load(&product_model()).unwrap();
    let int8 = seg.ops().iter().filter(|o| o.is_int8_compute()).count();
    assert!(
        int8 >= 10,
        "only {int8} int8 conv/matmul nodes in the optimised graph"
    );
}

#[test]
fn committed_model_finds_the_floor_on_held_out_frames() {
    let mut seg = Segmenter::load(&product_model()).unwrap();
    let mut mask = Gray::default();
    let (mut inter, mut union) = (0u64, 0u64);
    let mut ious = Vec::new();
    for (name, frame, truth) in samples() {
        seg.segment(&frame, &mut mask).unwrap();
        assert_eq!(mask.size(), frame.size(), "{name}");
        assert!(mask.data().iter().all(|&v| v == 0 || v == 255), "{name}");
        let (mut wrong, mut other) = (0u64, 0u64);
        for (&p, &t) in mask.data().iter().zip(truth.data()) {
            inter += (p >= 128 && t >= 128) as u64;
            union += (p >= 128 || t >= 128) as u64;
            other += (t < 128) as u64;
            wrong += (p >= 128 && t < 128) as u64;
        }
        let iou = floor_iou(&mask, &truth).expect("the frames show floor");
        // Frames with little floor are the hard ones (Blocked/0021: a dark red box filling the
        // view, 9.5 % floor; Blocked/0006: 2.3 % floor): one wrong blob costs much IoU there (of
        // the 175 frames under 10 % floor of 2,000 fresh ones, test-v2, 29 % score under 0.6
        // with the stop 29 default and with the stop 31 one alike), so their bar is lower.
        let floor =
            truth.data().iter().filter(|&&v| v >= 128).count() as f64 / truth.data().len() as f64;
        let bar = if floor >= 0.1 { 0.9 } else { 0.5 };
        assert!(
            iou > bar,
            "{name}: IoU {iou:.3} ({:.1} % floor)",
            floor * 100.0
        );
        // On every frame, little of what is not floor is marked floor: an obstacle read as floor
        // is the error that drives the robot into it (0021: 3.4 % with the stop 29 default, 6.1 %
        // with the stop 31 one, 12.0 % with its member aB alone).
        let false_floor = wrong as f64 / other as f64;
        assert!(
            false_floor < 0.1,
            "{name}: {:.1} % of what is not floor marked floor",
            false_floor * 100.0
        );
        ious.push(iou);
    }
    let pooled = inter as f64 / union as f64;
    assert!(pooled > 0.9, "pooled IoU {pooled:.3} ({ious:.3?})");
}

#[test]
fn masks_come_out_at_any_image_size_and_follow_the_image() {
    let mut seg = Segmenter::load(&product_model()).unwrap();
    let (_, frame, truth) = samples().swap_remove(2);
    // The same view at half size: the mask is at the new size and still matches the truth
    // (scaled the same way).
    let mut small = Rgb::new(160, 120);
    resize_rgb(&frame, &mut small);
    let mut small_truth = Gray::new(160, 120);
    navcam::image::resize_gray(&truth, &mut small_truth);
    let mut mask = Gray::default();
    seg.segment(&small, &mut mask).unwrap();
    assert_eq!(mask.size(), (160, 120));
    let iou = floor_iou(&mask, &small_truth).unwrap();
    assert!(iou > 0.7, "IoU at 160x120: {iou:.3}");
    // Mirroring the frame mirrors the floor: the mask of the mirrored frame matches the mirrored
    // truth about as well as the original does.
    let mut mirrored = frame.clone();
    for y in 0..frame.height() {
        mirrored.row_mut(y).reverse();
    }
    let mut mirrored_truth = truth.clone();
    for y in 0..truth.height() {
        mirrored_truth.row_mut(y).reverse();
    }
    seg.segment(&mirrored, &mut mask).unwrap();
    let iou = floor_iou(&mask, &mirrored_truth).unwrap();
    assert!(iou > 0.7, "IoU of the mirrored frame: {iou:.3}");
    // A portrait frame of odd size.
    let portrait = read_rgb(&data("segment/fixtures/portrait_150x223.png")).unwrap();
    seg.segment(&portrait, &mut mask).unwrap();
    assert_eq!(mask.size(), (150, 223));
}

#[test]
fn empty_frame_is_an_error() {
    let mut seg = Segmenter::load(&product_model()).unwrap();
    let err = seg
        .segment(&Rgb::default(), &mut Gray::default())
        .unwrap_err();
    assert!(matches!(err, SegmentError::EmptyFrame { .. }), "{err}");
}

#[test]
fn missing_model_names_the_file() {
    let path = data("segment/no_such_model.onnx");
    let err = Segmenter::load(&path).unwrap_err();
    assert!(
        matches!(err, SegmentError::Model(NnError::Io { .. })),
        "{err}"
    );
    assert!(err.to_string().contains("no_such_model.onnx"), "{err}");
}

#[test]
fn corrupt_model_names_the_file() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("garbage.onnx");
    // The committed model cut in half: a protobuf that ends in the middle of a tensor.
    let bytes = std::fs::read(product_model()).unwrap();
    std::fs::write(&path, &bytes[..bytes.len() / 2]).unwrap();
    let err = Segmenter::load(&path).unwrap_err();
    assert!(
        matches!(err, SegmentError::Model(NnError::Corrupt { .. })),
        "{err}"
    );
    assert!(err.to_string().contains("garbage.onnx"), "{err}");
    std::fs::write(&path, b"this is not an onnx model").unwrap();
    assert!(Segmenter::load(&path).is_err());
}

#[test]
fn model_of_the_wrong_shape_is_refused() {
    // The classifier's stand-in takes a 1x1x101x101 mask, not a 1x3x96x96 frame.
    let path = data("models/classifier_standin_int8.onnx");
    let err = Segmenter::load(&path).unwrap_err();
    assert!(
        matches!(err, SegmentError::Model(NnError::InputShape { .. })),
        "{err}"
    );
    assert!(
        err.to_string().contains("classifier_standin_int8.onnx"),
        "{err}"
    );
}

#[test]
fn committed_model_finds_the_floor_in_recorded_jpeg_sessions() {
    // The committed simulator sessions (other worlds, camera exposure and noise, JPEG frames):
    // every frame with a ground-truth floor mask, pooled.
    let mut seg = Segmenter::load(&product_model()).unwrap();
    let mut mask = Gray::default();
    let (mut inter, mut union, mut frames) = (0u64, 0u64, 0usize);
    for session in ["sim-walk-furnished", "sim-walk-doorway", "sim-walk-blocked"] {
        let dir = data(&format!("sessions/{session}"));
        let lines = std::fs::read_to_string(dir.join("frames.jsonl")).unwrap();
        for line in lines.lines() {
            let v: serde_json::Value = serde_json::from_str(line).unwrap();
            let Some(floor) = v["truth"]["floor"].as_str() else {
                continue;
            };
            let frame = read_rgb(&dir.join(v["left"].as_str().unwrap())).unwrap();
            let truth = read_gray(&dir.join(floor)).unwrap();
            seg.segment(&frame, &mut mask).unwrap();
            for (&p, &t) in mask.data().iter().zip(truth.data()) {
                inter += (p >= 128 && t >= 128) as u64;
                union += (p >= 128 || t >= 128) as u64;
            }
            frames += 1;
        }
    }
    assert!(frames >= 30, "{frames} frames with truth");
    let iou = inter as f64 / union as f64;
    assert!(iou > 0.85, "pooled IoU {iou:.3} over {frames} frames");
}
