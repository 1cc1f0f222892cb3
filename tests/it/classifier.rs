//! The direction classifier against committed fixtures: preprocessing (crop and letterbox) agrees
//! byte for byte with the Python training code, tract reproduces onnxruntime's probabilities for
//! the stand-in models, the int8 models (stand-in and product) really run on int8 kernels, the
//! product model classifies held-out simulator masks, and bad models give typed errors.
//!
//! The models under `tests/data/models/` are stand-ins trained on synthetic masks (see
//! `tests/data/README.md`); the product model is `models/classifier_int8.onnx` (model card in
//! `models/README.md`).

use navcam::classify::{self, Classifier, ClassifyError, Fit, INPUT_SIDE, top_label};
use navcam::image::Gray;
use navcam::imageio::read_gray;
use navcam::nav::{Label, label_from_free};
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

/// The shipped product models (`models/`).
fn product(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("models")
        .join(name)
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
        let expected = read_gray(&data(&format!(
            "classify/preprocess/{name}.letterbox101.png"
        )))
        .unwrap();
        let mut scratch = Gray::default();
        classify::preprocess_fit(&mask, Fit::Letterbox, &mut scratch, &mut got).unwrap();
        assert_eq!(got.size(), (INPUT_SIDE, INPUT_SIDE));
        let differing = got
            .data()
            .iter()
            .zip(expected.data())
            .filter(|(a, b)| a != b)
            .count();
        assert_eq!(
            differing, 0,
            "{name}: {differing} letterboxed pixels differ from Python's"
        );
    }
    assert_eq!(classify::letterbox(320, 240, INPUT_SIDE), (0, 12, 101, 76));
    assert_eq!(classify::letterbox(240, 320, INPUT_SIDE), (12, 0, 76, 101));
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
    let product_int8 = Classifier::load(&product("classifier_int8.onnx")).unwrap();
    let product_float = Classifier::load(&product("classifier_float.onnx")).unwrap();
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
    // The shipped model: its first convolution stays float (models/train/requantise.py: on a
    // binary mask the int8 form costs more than it saves), the other three convolutions and
    // both fully connected layers run on int8 kernels.
    let (i, f) = count(&product_int8);
    assert!(
        i >= 5 && f == 1,
        "product int8 model: {i} int8 and {f} float products:\n{:#?}",
        product_int8.ops()
    );
    let (i, f) = count(&product_float);
    assert!(
        i == 0 && f >= 6,
        "product float model: {i} int8 and {f} float products"
    );
    // A QDQ model loads but tract computes it in float: exactly what the check must catch.
    let (i, f) = count(&qdq);
    assert!(
        i == 0 && f >= 6,
        "QDQ model: {i} int8 and {f} float products"
    );
}

#[derive(serde::Deserialize)]
struct SimRecord {
    label: Label,
    /// Free distance per heading (-30..30 deg), metres: what the label was computed from.
    f: [f32; 7],
    floor: String,
}

/// Whether the simulator's label is decided by what the floor mask shows: clear-cut (the same if
/// every free distance were 0.1 m shorter or longer, and, for a turn, the two sides' best free
/// distances 0.1 m apart) and, for Blocked, with some heading free to the camera's blind zone
/// edge (~0.83 m): nearer obstacles may be low ones the camera sees over. Since the label rule
/// decides Blocked at 1 m (`navcam::nav::BLOCKED_MAX_M`), turns are always decided in view.
fn decided_in_view(f: &[f32; 7], label: Label) -> bool {
    let shifted = |dm: f32| label_from_free(&f.map(|v| (v + dm).max(0.0)));
    let left = f[4..].iter().cloned().fold(0.0, f32::max);
    let right = f[..3].iter().cloned().fold(0.0, f32::max);
    let seen = match label {
        Label::Left | Label::Right => (left - right).abs() >= 0.1,
        Label::Blocked => f.iter().any(|&v| v >= 0.85),
        Label::Straight => true,
    };
    shifted(-0.1) == label && shifted(0.1) == label && seen
}

#[test]
fn product_model_classifies_held_out_simulator_masks() {
    // 12 ground-truth masks of the held-out test set (seed 900000, worlds never trained on):
    // the first three of each class under the 0.5 m rule they were picked by, not picked by
    // result, their labels re-derived by today's 1 m rule (tests/data/README.md).
    let mut int8 = Classifier::load(&product("classifier_int8.onnx")).unwrap();
    let mut float = Classifier::load(&product("classifier_float.onnx")).unwrap();
    assert_eq!(int8.fit(), Fit::Letterbox);
    assert_eq!(float.fit(), Fit::Letterbox);
    let text = std::fs::read_to_string(data("classify/sim/labels.jsonl")).unwrap();
    let recs: Vec<SimRecord> = text
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(recs.len(), 12);
    let (mut correct, mut in_view, mut in_view_correct) = (0, 0, 0);
    for r in &recs {
        let mask = read_gray(&data(&format!("classify/sim/{}", r.floor))).unwrap();
        let p8 = int8.classify(&mask).unwrap();
        let pf = float.classify(&mask).unwrap();
        let (l8, lf) = (top_label(&p8), top_label(&pf));
        // The labels agree unless the float model's two likeliest classes are within 0.1
        // (a near tie that a small probability shift can flip). Probabilities stay within 0.06
        // here; the largest difference the bench finds over 2,000 test masks is 0.071.
        let mut sorted = pf;
        sorted.sort_by(|a, b| b.total_cmp(a));
        if sorted[0] - sorted[1] > 0.1 {
            assert_eq!(l8, lf, "{}: int8 {p8:?} vs float {pf:?}", r.floor);
        }
        for k in 0..4 {
            assert!(
                (p8[k] - pf[k]).abs() < 0.06,
                "{}: int8 {p8:?} vs float {pf:?}",
                r.floor
            );
        }
        correct += (l8 == r.label) as usize;
        if decided_in_view(&r.f, r.label) {
            in_view += 1;
            in_view_correct += (l8 == r.label) as usize;
            assert_eq!(l8, r.label, "{}: {p8:?} (free {:?})", r.floor, r.f);
        }
    }
    assert!(in_view >= 6, "only {in_view} masks decided in view");
    assert_eq!(in_view_correct, in_view);
    assert!(correct * 4 >= recs.len() * 3, "{correct} of 12 right");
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
