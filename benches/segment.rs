//! Floor segmenter benchmark (`cargo bench --bench segment [-- --model M --float M --data DIR
//! --iters N]`): single-thread tract latency of the segmenter on a 320x240 frame (letterbox
//! preprocessing alone, and the whole `segment` call: letterbox + network + mask upsampling),
//! the int8 graph's op census, and the floor IoU against ground truth on a class-folder data set
//! (`*.left.png` + `*.floor.png`). Prints a table and ends with one JSON line. Defaults: the
//! committed `models/segment_int8.onnx` and the samples under `tests/data/segment`.
//!
//! tract runs single-threaded unless a multithread executor is configured, which navcam never
//! does; the numbers are therefore one core's.

use navcam::eval::read_class_folders;
use navcam::image::{Gray, Rgb};
use navcam::imageio::{read_gray, read_rgb};
use navcam::segment::{Segmenter, floor_iou, letterbox_into};
use std::path::PathBuf;
use std::time::Instant;

fn quantiles(mut v: Vec<f64>) -> (f64, f64, f64) {
    v.sort_by(f64::total_cmp);
    let q = |p: f64| v[((v.len() - 1) as f64 * p).round() as usize];
    (q(0.5), q(0.9), q(0.99))
}

fn time<F: FnMut()>(iters: usize, mut f: F) -> (f64, f64, f64) {
    for _ in 0..iters / 10 + 3 {
        f();
    }
    let mut v = Vec::with_capacity(iters);
    for _ in 0..iters {
        let t = Instant::now();
        f();
        v.push(t.elapsed().as_secs_f64() * 1e6);
    }
    quantiles(v)
}

fn iou_on(seg: &mut Segmenter, data: &[(Rgb, Gray)]) -> (f64, f64) {
    let (mut inter, mut union, mut sum) = (0f64, 0f64, 0f64);
    let mut mask = Gray::default();
    for (rgb, truth) in data {
        seg.segment(rgb, &mut mask).expect("segment");
        let (mut i, mut u) = (0u64, 0u64);
        for (&p, &t) in mask.data().iter().zip(truth.data()) {
            i += (p >= 128 && t >= 128) as u64;
            u += (p >= 128 || t >= 128) as u64;
        }
        inter += i as f64;
        union += u as f64;
        sum += floor_iou(&mask, truth).unwrap_or(1.0);
    }
    (inter / union.max(1.0), sum / data.len() as f64)
}

fn main() {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    let mut model = root.join("models/segment_int8.onnx");
    let mut float: Option<PathBuf> = None;
    let mut data = root.join("tests/data/segment");
    let mut iters = 300usize;
    let mut side_arg: Option<usize> = None;
    let mut args = std::env::args().skip(1);
    while let Some(a) = args.next() {
        match a.as_str() {
            "--model" => model = args.next().expect("--model PATH").into(),
            "--float" => float = Some(args.next().expect("--float PATH").into()),
            "--data" => data = args.next().expect("--data DIR").into(),
            "--side" => side_arg = Some(args.next().expect("--side N").parse().expect("a number")),
            "--iters" => iters = args.next().expect("--iters N").parse().expect("a number"),
            _ => {} // `cargo bench` passes --bench
        }
    }
    let samples = read_class_folders(&data).expect("benchmark data");
    let pairs: Vec<(Rgb, Gray)> = samples
        .iter()
        .filter_map(|s| {
            Some((
                read_rgb(s.left.as_ref()?).expect("left image"),
                read_gray(s.floor.as_ref()?).expect("floor mask"),
            ))
        })
        .collect();
    assert!(
        !pairs.is_empty(),
        "no *.left.png + *.floor.png under {}",
        data.display()
    );
    let frame = &pairs[0].0;

    let t0 = Instant::now();
    let mut seg = match side_arg {
        Some(side) => Segmenter::load_sized(&model, side),
        None => Segmenter::load(&model),
    }
    .expect("int8 model");
    let load_ms = t0.elapsed().as_secs_f64() * 1e3;
    let side = seg.input_side();
    let norm: [f32; 256] = std::array::from_fn(|v| (v as f32 - 127.0) / 128.0);
    let mut content = Rgb::default();
    let mut input = vec![0f32; 3 * side * side];
    let pre = time(iters, || {
        letterbox_into(frame, side, &norm, &mut content, &mut input);
        std::hint::black_box(&input);
    });
    let int8_ops = seg.ops().iter().filter(|o| o.is_int8_compute()).count();
    let float_ops = seg.ops().iter().filter(|o| o.is_float_compute()).count();
    if std::env::var_os("SEGMENT_BENCH_OPS").is_some() {
        for o in seg.ops() {
            println!(
                "{:<50} {:<40} {:?} -> {:?}",
                o.node, o.op, o.inputs, o.outputs
            );
        }
    }
    let mut mask = Gray::default();
    let t8 = time(iters, || seg.segment(frame, &mut mask).unwrap());
    let (iou8, mean8) = iou_on(&mut seg, &pairs);
    println!(
        "segmenter benchmark ({}x{} frame, {side}x{side} input, {iters} runs, one thread)",
        frame.width(),
        frame.height()
    );
    println!("{:<34} {:>9} {:>9} {:>9}", "", "median", "p90", "p99");
    let row = |name: &str, s: (f64, f64, f64)| {
        println!(
            "{name:<34} {:>7.2}ms {:>7.2}ms {:>7.2}ms",
            s.0 / 1e3,
            s.1 / 1e3,
            s.2 / 1e3
        )
    };
    row("letterbox preprocessing", pre);
    row("int8 segment (letterbox+net+mask)", t8);
    let mut json = serde_json::json!({
        "model": model,
        "model_bytes": std::fs::metadata(&model).map(|m| m.len()).unwrap_or(0),
        "load_ms": load_ms,
        "int8_median_ms": t8.0 / 1e3,
        "int8_p90_ms": t8.1 / 1e3,
        "int8_p99_ms": t8.2 / 1e3,
        "preprocess_median_ms": pre.0 / 1e3,
        "int8_compute_nodes": int8_ops,
        "float_compute_nodes": float_ops,
        "iou_int8": iou8,
        "mean_iou_int8": mean8,
        "n": pairs.len(),
    });
    if let Some(f) = float {
        let mut sf = Segmenter::load_sized(&f, side).expect("float model");
        let tf = time(iters, || sf.segment(frame, &mut mask).unwrap());
        row("float segment", tf);
        let (iouf, meanf) = iou_on(&mut sf, &pairs);
        json["float_median_ms"] = serde_json::json!(tf.0 / 1e3);
        json["iou_float"] = serde_json::json!(iouf);
        json["mean_iou_float"] = serde_json::json!(meanf);
    }
    println!(
        "optimised int8 graph: {int8_ops} int8 conv/matmul nodes, {float_ops} float ones; floor IoU on {} frames of {}: {iou8:.4} (mean per frame {mean8:.4})",
        pairs.len(),
        data.display()
    );
    println!("{json}");
}
