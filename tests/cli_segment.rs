//! Whole-binary tests of `navcam segment` on the committed model and held-out simulator frames
//! (tests/data/segment, see tests/data/README.md): masks are written at each image's size, the
//! IoU against ground truth is reported, and a missing model fails with a message naming it.

mod common;

use common::data;
use navcam::imageio::read_gray;

#[test]
fn segment_writes_masks_at_the_image_size_and_scores_them() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("masks");
    let a = data("segment/Straight/0000.left.png");
    let b = data("segment/fixtures/portrait_150x223.png");
    let ta = data("segment/Straight/0000.floor.png");
    let model = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("models/segment_int8.onnx");
    let run = common::navcam()
        .args(["segment", "--model"])
        .arg(&model)
        .arg("--out")
        .arg(&out)
        .arg(&a)
        .arg("--json")
        .arg("--truth")
        .arg(&ta)
        .output()
        .unwrap();
    assert!(
        run.status.success(),
        "{}",
        String::from_utf8_lossy(&run.stderr)
    );
    let text = String::from_utf8(run.stdout).unwrap();
    let v: serde_json::Value = serde_json::from_str(text.trim()).unwrap();
    let iou = v["iou"].as_f64().expect("iou reported");
    assert!(iou > 0.8, "IoU {iou}");
    let mask = read_gray(&out.join("0000.left.mask.png")).unwrap();
    assert_eq!(mask.size(), (320, 240));
    assert!(mask.data().iter().all(|&p| p == 0 || p == 255));
    // The floor fraction printed is the mask's.
    let floor = mask.data().iter().filter(|&&p| p == 255).count() as f64 / (320.0 * 240.0);
    assert!((v["floor_fraction"].as_f64().unwrap() - floor).abs() < 1e-9);

    let run = common::navcam()
        .args(["segment", "--model"])
        .arg(&model)
        .arg("--out")
        .arg(&out)
        .arg(&b)
        .output()
        .unwrap();
    assert!(
        run.status.success(),
        "{}",
        String::from_utf8_lossy(&run.stderr)
    );
    let mask = read_gray(&out.join("portrait_150x223.mask.png")).unwrap();
    assert_eq!(mask.size(), (150, 223));
}

#[test]
fn segment_without_a_model_names_the_file() {
    let dir = tempfile::tempdir().unwrap();
    let run = common::navcam()
        .args(["segment", "--model", "no/such/segmenter.onnx", "--out"])
        .arg(dir.path())
        .arg(data("segment/Straight/0000.left.png"))
        .output()
        .unwrap();
    assert!(!run.status.success());
    let err = String::from_utf8_lossy(&run.stderr);
    assert!(err.contains("no/such/segmenter.onnx"), "{err}");
}

#[test]
fn eval_runs_the_seg_pipeline() {
    // The classifier stand-in (synthetic masks) stands in for the product classifier here:
    // the check is that `seg` runs segmenter -> classifier end to end and scores every sample.
    let model = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("models/segment_int8.onnx");
    let run = common::navcam()
        .args(["eval", "--pipeline", "seg", "--data"])
        .arg(data("segment"))
        .arg("--segmenter")
        .arg(&model)
        .arg("--model")
        .arg(data("models/classifier_standin_int8.onnx"))
        .output()
        .unwrap();
    assert!(
        run.status.success(),
        "{}",
        String::from_utf8_lossy(&run.stderr)
    );
    let text = String::from_utf8(run.stdout).unwrap();
    let last: serde_json::Value = serde_json::from_str(text.lines().last().unwrap()).unwrap();
    assert_eq!(last["n"], 8, "{text}");
    assert_eq!(last["pipeline"], "seg", "{text}");
}
