//! The direction classifier against committed fixtures: preprocessing agrees byte for byte with
//! the Python training code, tract reproduces onnxruntime's probabilities for the stand-in
//! models, the int8 model really runs on int8 kernels, and bad models give typed errors.
//!
//! The models under `tests/data/models/` are stand-ins trained on synthetic masks (see
//! `tests/data/README.md`), not the product model.

use navcam::classify::{self, Classifier, ClassifyError, INPUT_SIDE, top_label};
use navcam::image::Gray;
use navcam::imageio::read_gray;
use navcam::nav::Label;
use navcam::nn::NnError;
use std::path::{Path, PathBuf};

fn data(p: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data")
        .join(p)
}

fn model(name: &str) -> PathBuf {
    data(&format!("models/{name}"))
}

#[test]
fn preprocessing_matches_the_training_code() {
    for name in ["standin_320x240", "pattern_333x217"] {
        let mask = read_gray(&data(&format!("classify/preprocess/{name}.png"))).unwrap();
        let expected =
            read_gray(&data(&format!("classify/preprocess/{name}.input101.png"))).unwrap();
        let mut got = Gray::default();
        classify::preprocess(&mask, &mut got).unwrap();
        assert_eq!(got.size(), (INPUT_SIDE, INPUT_SIDE));
        let differing = got
            .data()
            .iter()
            .zip(expected.data())
            .filter(|(a, b)| a != b)
            .count();
        assert_eq!(
            differing, 0,
            "{name}: {differing} pixels differ from Python's"
        );
    }
}

#[derive(serde::Deserialize)]
struct Expected {
    samples: Vec<ExpectedSample>,
}

#[derive(serde::Deserialize)]
struct ExpectedSample {
    path: String,
    label: Label,
    float: [f32; 4],
}

fn expected() -> Expected {
    let text = std::fs::read_to_string(data("classify/standin/expected.json")).unwrap();
    serde_json::from_str(&text).unwrap()
}

#[test]
fn tract_reproduces_onnxruntime_float_and_int8_stays_close() {
    let exp = expected();
    let mut float = Classifier::load(&model("classifier_standin_float.onnx")).unwrap();
    let mut int8 = Classifier::load(&model("classifier_standin_int8.onnx")).unwrap();
    let (mut worst_float, mut worst_int8, mut agree, mut correct) = (0f32, 0f32, 0, 0);
    for s in &exp.samples {
        let mask = read_gray(&data(&format!("classify/standin/{}", s.path))).unwrap();
        let pf = float.classify(&mask).unwrap();
        let pi = int8.classify(&mask).unwrap();
        for k in 0..4 {
            worst_float = worst_float.max((pf[k] - s.float[k]).abs());
            worst_int8 = worst_int8.max((pi[k] - pf[k]).abs());
        }
        assert!((pf.iter().sum::<f32>() - 1.0).abs() < 1e-4);
        assert!((pi.iter().sum::<f32>() - 1.0).abs() < 1e-4);
        agree += (top_label(&pf) == top_label(&pi)) as usize;
        correct += (top_label(&pf) == s.label) as usize;
    }
    let n = exp.samples.len();
    assert!(n >= 12);
    // Same float arithmetic up to summation order.
    assert!(
        worst_float < 1e-4,
        "float: tract differs from onnxruntime by {worst_float}"
    );
    // Both run the same int8 graph; rounding of requantisation may differ by a step here and there.
    assert!(
        worst_int8 < 0.05,
        "int8: tract differs from onnxruntime by {worst_int8}"
    );
    assert!(
        agree * 10 >= n * 9,
        "int8 and float agree on only {agree} of {n}"
    );
    // The stand-in model learnt its (synthetic) task: held-out masks are mostly right.
    assert!(
        correct * 10 >= n * 7,
        "only {correct} of {n} held-out masks right"
    );
}

#[test]
fn int8_model_runs_on_int8_kernels_and_float_does_not() {
    let int8 = Classifier::load(&model("classifier_standin_int8.onnx")).unwrap();
    let float = Classifier::load(&model("classifier_standin_float.onnx")).unwrap();
    let qdq = Classifier::load(&model("classifier_standin_qdq.onnx")).unwrap();
    let count = |c: &Classifier| {
        let i = c
            .ops()
            .iter()
            .filter(|o| o.is_int8_compute() && o.op == "OptMatMul")
            .count();
        let f = c
            .ops()
            .iter()
            .filter(|o| o.is_float_compute() && o.op == "OptMatMul")
            .count();
        (i, f)
    };
    // 4 convolutions (im2col + matrix product) and 2 fully connected layers.
    let (i, f) = count(&int8);
    assert!(
        i >= 6 && f == 0,
        "int8 model: {i} int8 and {f} float products:\n{:#?}",
        int8.ops()
    );
    let (i, f) = count(&float);
    assert!(
        i == 0 && f >= 6,
        "float model: {i} int8 and {f} float products"
    );
    // A QDQ model loads but tract computes it in float: exactly what the check must catch.
    let (i, f) = count(&qdq);
    assert!(
        i == 0 && f >= 6,
        "QDQ model: {i} int8 and {f} float products"
    );
}

#[test]
fn masks_of_any_size_are_classified_and_state_is_reused() {
    let mut c = Classifier::load(&model("classifier_standin_int8.onnx")).unwrap();
    let mask = read_gray(&data("classify/preprocess/standin_320x240.png")).unwrap();
    let first = c.classify(&mask).unwrap();
    // A portrait frame and a tiny one work too.
    c.classify(&Gray::filled(240, 320, 255)).unwrap();
    c.classify(&Gray::filled(7, 5, 0)).unwrap();
    // Reusing the state gives the same answer again.
    assert_eq!(c.classify(&mask).unwrap(), first);
    // Mirroring the mask swaps the Left and Right probabilities' roles (not exact: the model
    // learnt the symmetry from flipped training data only approximately).
    let mut mirrored = mask.clone();
    for y in 0..mask.height() {
        mirrored.row_mut(y).reverse();
    }
    let m = c.classify(&mirrored).unwrap();
    assert_eq!(top_label(&m), top_label(&first).mirrored());
    assert!(matches!(
        c.classify(&Gray::new(0, 0)),
        Err(ClassifyError::EmptyMask { .. })
    ));
    assert!(matches!(
        c.classify_input(&Gray::new(100, 101)),
        Err(ClassifyError::InputSize { width: 100, .. })
    ));
}

#[test]
fn bad_models_give_typed_errors() {
    let err = Classifier::load(&model("no_such_model.onnx")).unwrap_err();
    assert!(
        matches!(&err, ClassifyError::Model(NnError::Io { error, .. }) if error.kind() == std::io::ErrorKind::NotFound),
        "{err:?}"
    );
    assert!(err.to_string().contains("no_such_model.onnx"));

    let err = Classifier::load(&model("corrupt.onnx")).unwrap_err();
    assert!(
        matches!(&err, ClassifyError::Model(NnError::Corrupt { .. })),
        "{err:?}"
    );
    assert!(err.to_string().contains("corrupt.onnx"));

    // Not a model at all: a PNG.
    let err = Classifier::load(&data("classify/preprocess/standin_320x240.png")).unwrap_err();
    assert!(
        matches!(&err, ClassifyError::Model(NnError::Corrupt { .. })),
        "{err:?}"
    );

    let err = Classifier::load(&model("wrong_input.onnx")).unwrap_err();
    assert!(
        matches!(&err, ClassifyError::Model(NnError::InputShape { .. })),
        "{err:?}"
    );
    assert!(err.to_string().contains("1, 1, 101, 101"), "{err}");

    let err = Classifier::load(&model("wrong_output.onnx")).unwrap_err();
    assert!(
        matches!(&err, ClassifyError::Model(NnError::OutputShape { .. })),
        "{err:?}"
    );

    let err = Classifier::load(&model("not_probabilities.onnx")).unwrap_err();
    assert!(
        matches!(&err, ClassifyError::NotProbabilities { .. }),
        "{err:?}"
    );
}
