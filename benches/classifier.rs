//! Classifier benchmark (`cargo bench --bench classifier [-- --int8 M --float M --data DIR
//! --iters N --profile]`): single-thread tract latency of the int8 and the float model
//! (preprocessing of a 320x240 mask included and also shown alone), and the int8-vs-float label
//! agreement on a class-folder data set. Prints a table and ends with one JSON line. Defaults: the
//! committed product models (`models/classifier_{int8,float}.onnx`) and the held-out sim masks
//! under `tests/data/classify/sim`. `--profile` also prints where the time goes: the optimised
//! graph's nodes with their median time per run, slowest first.
//!
//! tract runs single-threaded unless a multithread executor is configured, which navcam never
//! does; the numbers are therefore one core's.

use navcam::classify::{Classifier, INPUT_SHAPE, preprocess_fit, top_label};
use navcam::eval::read_class_folders;
use navcam::image::Gray;
use navcam::imageio::read_gray;
use std::path::PathBuf;
use std::time::Instant;
use tract_onnx::prelude::*;
use tract_onnx::tract_core::plan::eval;

struct Stats {
    median_us: f64,
    p90_us: f64,
    p99_us: f64,
    mean_us: f64,
}

fn stats(mut v: Vec<f64>) -> Stats {
    v.sort_by(f64::total_cmp);
    let q = |p: f64| v[((v.len() - 1) as f64 * p).round() as usize];
    Stats {
        median_us: q(0.5),
        p90_us: q(0.9),
        p99_us: q(0.99),
        mean_us: v.iter().sum::<f64>() / v.len() as f64,
    }
}

fn time<F: FnMut()>(iters: usize, mut f: F) -> Stats {
    for _ in 0..iters / 10 + 5 {
        f();
    }
    let mut v = Vec::with_capacity(iters);
    for _ in 0..iters {
        let t = Instant::now();
        f();
        v.push(t.elapsed().as_secs_f64() * 1e6);
    }
    stats(v)
}

fn main() {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    let mut int8 = root.join("models/classifier_int8.onnx");
    let mut float = root.join("models/classifier_float.onnx");
    let mut data = root.join("tests/data/classify/sim");
    let mut iters = 1000usize;
    let mut profile = false;
    let mut args = std::env::args().skip(1);
    while let Some(a) = args.next() {
        match a.as_str() {
            "--int8" => int8 = args.next().expect("--int8 PATH").into(),
            "--float" => float = args.next().expect("--float PATH").into(),
            "--data" => data = args.next().expect("--data DIR").into(),
            "--iters" => iters = args.next().expect("--iters N").parse().expect("a number"),
            "--profile" => profile = true,
            _ => {} // `cargo bench` passes --bench
        }
    }
    let samples = read_class_folders(&data).expect("benchmark data");
    let masks: Vec<(navcam::nav::Label, Gray)> = samples
        .iter()
        .filter_map(|s| Some((s.label, read_gray(s.floor.as_ref()?).expect("mask"))))
        .collect();
    assert!(
        !masks.is_empty(),
        "no *.floor.png masks under {}",
        data.display()
    );
    let mask = &masks[0].1;

    let mut c8 = Classifier::load(&int8).expect("int8 model");
    let mut cf = Classifier::load(&float).expect("float model");
    let fit = c8.fit();
    let (mut square, mut scratch) = (Gray::default(), Gray::default());
    let pre = time(iters, || {
        preprocess_fit(mask, fit, &mut scratch, &mut square).unwrap()
    });
    let t8 = time(iters, || {
        std::hint::black_box(c8.classify(mask).unwrap());
    });
    let tf = time(iters, || {
        std::hint::black_box(cf.classify(mask).unwrap());
    });

    let (mut agree, mut ok8, mut okf, mut max_diff) = (0usize, 0usize, 0usize, 0f32);
    for (label, m) in &masks {
        let p8 = c8.classify(m).unwrap();
        let pf = cf.classify(m).unwrap();
        for k in 0..4 {
            max_diff = max_diff.max((p8[k] - pf[k]).abs());
        }
        let (l8, lf) = (top_label(&p8), top_label(&pf));
        agree += (l8 == lf) as usize;
        ok8 += (l8 == *label) as usize;
        okf += (lf == *label) as usize;
    }
    let n = masks.len();
    println!(
        "classifier benchmark ({} x {}x{} mask, {iters} runs, one thread)",
        1,
        mask.width(),
        mask.height()
    );
    println!(
        "{:<28} {:>9} {:>9} {:>9} {:>9}",
        "", "median", "p90", "p99", "mean"
    );
    for (name, s) in [
        ("preprocess (fit + box)", &pre),
        ("int8 (preprocess + net)", &t8),
        ("float (preprocess + net)", &tf),
    ] {
        println!(
            "{name:<28} {:>7.1}us {:>7.1}us {:>7.1}us {:>7.1}us",
            s.median_us, s.p90_us, s.p99_us, s.mean_us
        );
    }
    println!(
        "on {n} masks of {}: int8 vs float label agreement {:.2} % (largest probability difference {max_diff:.4}); accuracy int8 {:.2} %, float {:.2} %",
        data.display(),
        100.0 * agree as f64 / n as f64,
        100.0 * ok8 as f64 / n as f64,
        100.0 * okf as f64 / n as f64
    );
    if profile {
        let input = Tensor::from_shape(&INPUT_SHAPE, &vec![0.5f32; INPUT_SHAPE.iter().product()])
            .expect("input tensor");
        for (name, path) in [("int8", &int8), ("float", &float)] {
            print_profile(name, path, &input, iters.min(300));
        }
    }
    println!(
        "{}",
        serde_json::json!({
            "int8_median_ms": t8.median_us / 1e3,
            "int8_p99_ms": t8.p99_us / 1e3,
            "float_median_ms": tf.median_us / 1e3,
            "float_p99_ms": tf.p99_us / 1e3,
            "preprocess_median_ms": pre.median_us / 1e3,
            "agreement": agree as f64 / n as f64,
            "max_probability_difference": max_diff,
            "accuracy_int8": ok8 as f64 / n as f64,
            "accuracy_float": okf as f64 / n as f64,
            "n": n,
            "int8_model": int8,
            "float_model": float,
        })
    );
}

/// Loads `path` as navcam does (fixed input, optimised) and prints each node's median time per
/// run over `iters` runs, slowest first.
fn print_profile(name: &str, path: &std::path::Path, input: &Tensor, iters: usize) {
    let plan = tract_onnx::onnx()
        .model_for_path(path)
        .and_then(|m| m.with_input_fact(0, f32::fact(INPUT_SHAPE).into()))
        .and_then(|m| m.into_optimized())
        .and_then(|m| m.into_runnable())
        .expect("model loads");
    let mut state = plan.spawn().expect("state");
    let n_nodes = plan.model().nodes().len();
    let mut times: Vec<Vec<f64>> = vec![Vec::with_capacity(iters); n_nodes];
    for i in 0..iters + 10 {
        state
            .run_plan_with_eval(
                tvec![input.clone().into_tvalue()],
                |ctx, st, node, inputs| {
                    let t = Instant::now();
                    let r = eval(ctx, st, node, inputs);
                    if i >= 10 {
                        times[node.id].push(t.elapsed().as_secs_f64() * 1e6);
                    }
                    r
                },
            )
            .expect("run");
    }
    let mut rows: Vec<(f64, String)> = plan
        .model()
        .nodes()
        .iter()
        .filter_map(|n| {
            let t = std::mem::take(&mut times[n.id]);
            (!t.is_empty()).then_some((n, t))
        })
        .map(|(n, t)| {
            let out = plan
                .model()
                .outlet_fact(OutletId::new(n.id, 0))
                .map(|f| format!("{f:?}"))
                .unwrap_or_default();
            let s = stats(t);
            (
                s.median_us,
                format!("{:<44} {:<16} {out}", n.name, n.op.name()),
            )
        })
        .collect();
    rows.sort_by(|a, b| b.0.total_cmp(&a.0));
    let total: f64 = rows.iter().map(|r| r.0).sum();
    println!(
        "profile of the {name} model ({}), sum of node medians {total:.1}us:",
        path.display()
    );
    for (us, what) in rows.iter().filter(|r| r.0 >= 1.0) {
        println!("  {us:>8.1}us  {what}");
    }
}
