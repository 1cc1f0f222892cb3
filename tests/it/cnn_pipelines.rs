//! The thesis's image-CNN pipelines (`navcam::cnn`; `navcam eval --pipeline disp-jet |
//! disp-gray | rgb | branched | transfer`) on the committed models (`models/cnn_*_int8.onnx`,
//! model cards in `models/README.md`) and four held-out simulator pairs (`tests/data/cnn`, see
//! `tests/data/README.md`): each model runs on tract's int8 kernels, each pipeline scores the
//! pairs from the binary and prints a consistent JSON line, `navcam cnn-inputs` writes the inputs
//! the pipelines compute, and wrong, corrupt or missing models and missing images give errors
//! that name what was wrong.

use crate::common;

use common::data;
use navcam::cnn::{CnnError, CnnPipeline, InputKind};
use navcam::eval::{PipelineKind, read_class_folders};
use navcam::imageio::{read_gray, read_rgb};
use navcam::nn::NnError;
use std::path::{Path, PathBuf};

const CNN_PIPELINES: [PipelineKind; 5] = [
    PipelineKind::DispJet,
    PipelineKind::DispGray,
    PipelineKind::Rgb,
    PipelineKind::Branched,
    PipelineKind::Transfer,
];

fn root() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

/// Runs `navcam eval --pipeline PIPELINE --data DATA --model MODEL`.
fn eval(pipeline: &str, data: PathBuf, model: PathBuf) -> std::process::Output {
    common::navcam()
        .args(["eval", "--pipeline", pipeline, "--data"])
        .arg(data)
        .arg("--model")
        .arg(model)
        .output()
        .unwrap()
}

fn model(kind: PipelineKind) -> PathBuf {
    root().join(kind.default_cnn_model().unwrap())
}

#[test]
fn committed_models_run_on_int8_kernels_and_give_probabilities() {
    let samples = read_class_folders(&data("cnn")).unwrap();
    assert_eq!(samples.len(), 4);
    for kind in CNN_PIPELINES {
        let input = kind.cnn_input().unwrap();
        let mut p =
            CnnPipeline::load(&model(kind), input).unwrap_or_else(|e| panic!("{kind}: {e}"));
        let int8 = p
            .classifier()
            .ops()
            .iter()
            .filter(|o| o.is_int8_compute())
            .count();
        let float = p
            .classifier()
            .ops()
            .iter()
            .filter(|o| o.is_float_compute())
            .count();
        eprintln!("{kind}: {int8} int8 and {float} float conv/matmul nodes");
        // Every vanilla / branched conv and FC layer is quantised (4 convs + 2 FC per branch);
        // the transfer model keeps its depthwise convs in float but runs the rest in int8.
        assert!(int8 >= 6, "{kind}: only {int8} int8 conv/matmul nodes");
        if kind != PipelineKind::Transfer {
            assert_eq!(float, 0, "{kind}: {float} conv/matmul nodes run in float");
        }
        let mut seen = std::collections::BTreeSet::new();
        for s in &samples {
            let left = read_rgb(s.left.as_ref().unwrap()).unwrap();
            let right = read_rgb(s.right.as_ref().unwrap()).unwrap();
            let probs = p.predict(&left, Some(&right)).unwrap();
            assert!(
                (probs.iter().sum::<f32>() - 1.0).abs() < 1e-3,
                "{kind}: {probs:?}"
            );
            assert!(probs.iter().all(|v| (0.0..=1.0).contains(v)));
            seen.insert(probs.map(|v| (v * 1e4) as i32));
            assert_eq!(p.maker().planes().len(), input.channels() * 101 * 101);
        }
        // Different scenes give different outputs: the model reads its input.
        assert_eq!(seen.len(), samples.len(), "{kind}: identical outputs");
    }
}

#[test]
fn eval_runs_every_cnn_pipeline_and_ends_with_a_consistent_json_line() {
    for kind in CNN_PIPELINES {
        let run = eval(kind.name(), data("cnn"), model(kind));
        let stderr = String::from_utf8_lossy(&run.stderr);
        assert!(run.status.success(), "{kind}: {stderr}");
        let stdout = String::from_utf8(run.stdout).unwrap();
        let last = stdout.lines().last().unwrap();
        let v: serde_json::Value = serde_json::from_str(last).unwrap();
        assert_eq!(v["pipeline"], kind.name());
        assert_eq!(v["n"], 4);
        let conf = v["confusion"].as_array().unwrap();
        let mut diag = 0;
        for (t, row) in conf.iter().enumerate() {
            let row: Vec<u64> = row
                .as_array()
                .unwrap()
                .iter()
                .map(|x| x.as_u64().unwrap())
                .collect();
            assert_eq!(row.iter().sum::<u64>(), 1, "{kind}: one sample per class");
            diag += row[t];
        }
        let acc = v["accuracy"].as_f64().unwrap();
        assert!((acc - diag as f64 / 4.0).abs() < 1e-12, "{kind}: {last}");
    }
}

#[test]
fn cnn_inputs_writes_what_the_pipelines_see() {
    let dir = tempfile::tempdir().unwrap();
    let run = common::navcam()
        .args(["cnn-inputs", "--data"])
        .arg(data("cnn"))
        .arg("--out")
        .arg(dir.path())
        .output()
        .unwrap();
    assert!(
        run.status.success(),
        "{}",
        String::from_utf8_lossy(&run.stderr)
    );
    let v: serde_json::Value =
        serde_json::from_str(String::from_utf8(run.stdout).unwrap().trim()).unwrap();
    assert_eq!(v["written"], 4);
    // The grey disparity file is the disp-gray pipeline's input, byte for byte, and the rgb
    // file the rgb pipeline's.
    let s = &read_class_folders(&data("cnn")).unwrap()[0];
    let (left, right) = (
        read_rgb(s.left.as_ref().unwrap()).unwrap(),
        read_rgb(s.right.as_ref().unwrap()).unwrap(),
    );
    let gray = read_gray(
        &dir.path()
            .join(format!("{}/{}.disp-gray.png", s.label, s.id)),
    )
    .unwrap();
    let mut p = CnnPipeline::load(&model(PipelineKind::DispGray), InputKind::DispGray).unwrap();
    assert_eq!(p.make_input(&left, Some(&right)).unwrap(), gray.data());
    // The near floor at the bottom of the letterbox has a larger disparity than the top rows.
    let row_mean = |y: usize| gray.row(y).iter().map(|&v| v as f64).sum::<f64>() / 101.0;
    assert!(
        row_mean(84) > row_mean(15),
        "{} vs {}",
        row_mean(84),
        row_mean(15)
    );
    let rgb = read_rgb(&dir.path().join(format!("{}/{}.rgb.png", s.label, s.id))).unwrap();
    let mut p = CnnPipeline::load(&model(PipelineKind::Rgb), InputKind::Rgb).unwrap();
    let planes = p.make_input(&left, None).unwrap();
    assert!(
        rgb.data()
            .iter()
            .enumerate()
            .all(|(i, px)| (0..3).all(|c| planes[c * 101 * 101 + i] == px[c]))
    );
}

#[test]
fn wrong_models_are_refused_with_what_was_wrong() {
    // The floor-mask classifier has a 1x1x101x101 input: wrong shape for the RGB pipeline ...
    let mask_model = root().join("models/classifier_int8.onnx");
    match CnnPipeline::load(&mask_model, InputKind::Rgb) {
        Err(CnnError::Model(NnError::InputShape { expected, .. })) => {
            assert_eq!(expected, vec![1, 3, 101, 101])
        }
        other => panic!(
            "expected an input-shape error, got {other:?}",
            other = other.err()
        ),
    }
    // ... and the right shape for disp-gray, but it was not trained on disparity.
    match CnnPipeline::load(&mask_model, InputKind::DispGray) {
        Err(e @ CnnError::WrongInput { found: None, .. }) => {
            assert!(e.to_string().contains("navcam.input"), "{e}")
        }
        other => panic!("expected WrongInput, got {:?}", other.err()),
    }
    // An RGB model has the JET pipeline's shape but says it is an RGB model.
    match CnnPipeline::load(&model(PipelineKind::Rgb), InputKind::DispJet) {
        Err(CnnError::WrongInput {
            found, expected, ..
        }) => {
            assert_eq!(found.as_deref(), Some("rgb"));
            assert_eq!(expected, InputKind::DispJet);
        }
        other => panic!("expected WrongInput, got {:?}", other.err()),
    }
    assert!(matches!(
        CnnPipeline::load(&data("models/corrupt.onnx"), InputKind::Rgb),
        Err(CnnError::Model(NnError::Corrupt { .. }))
    ));
    assert!(matches!(
        CnnPipeline::load(&data("models/nonexistent.onnx"), InputKind::Rgb),
        Err(CnnError::Model(NnError::Io { .. }))
    ));
}

#[test]
fn eval_reports_bad_models_and_missing_right_images() {
    let run = eval("branched", data("cnn"), data("models/corrupt.onnx"));
    assert!(!run.status.success());
    let err = String::from_utf8_lossy(&run.stderr);
    assert!(
        err.contains("corrupt.onnx") && err.contains("branched"),
        "{err}"
    );
    // tests/data/segment has left images only: the disparity pipelines need the right one.
    let run = eval("disp-jet", data("segment"), model(PipelineKind::DispJet));
    assert!(!run.status.success());
    let err = String::from_utf8_lossy(&run.stderr);
    assert!(
        err.contains("right image") && err.contains("disp-jet"),
        "{err}"
    );
    // ... which the RGB pipeline does not.
    let run = eval("rgb", data("segment"), model(PipelineKind::Rgb));
    assert!(
        run.status.success(),
        "{}",
        String::from_utf8_lossy(&run.stderr)
    );
}
