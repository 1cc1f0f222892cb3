//! Image-CNN pipelines benchmark (`cargo bench --bench pipelines [-- --data DIR --iters N
//! --model NAME=PATH]`): single-thread tract latency of each of `navcam eval`'s image-CNN
//! pipelines (`disp-jet`, `disp-gray`, `rgb`, `branched`, `transfer`) on one 320x240 stereo pair:
//! the SGM disparity stage alone (half size, as the pipelines run it), the input alone (letterbox
//! and colouring), the network alone, and the whole pipeline (stereo where the input needs it +
//! input + network). Defaults: the committed models `models/cnn_*_int8.onnx` and the first pair
//! of `tests/data/cnn`. Prints a table and ends with one JSON line.

use navcam::cnn::{CnnPipeline, DisparityStage, InputMaker};
use navcam::eval::{PipelineKind, read_class_folders};
use navcam::imageio::read_rgb;
use std::collections::BTreeMap;
use std::path::PathBuf;
use std::time::Instant;

fn median_p90(mut v: Vec<f64>) -> (f64, f64) {
    v.sort_by(f64::total_cmp);
    let q = |p: f64| v[((v.len() - 1) as f64 * p).round() as usize];
    (q(0.5), q(0.9))
}

fn time<F: FnMut()>(iters: usize, mut f: F) -> (f64, f64) {
    for _ in 0..iters / 10 + 3 {
        f();
    }
    let v = (0..iters)
        .map(|_| {
            let t = Instant::now();
            f();
            t.elapsed().as_secs_f64() * 1e3
        })
        .collect();
    median_p90(v)
}

fn main() {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    let mut data = root.join("tests/data/cnn");
    let mut iters = 200usize;
    let mut models: BTreeMap<&'static str, PathBuf> = BTreeMap::new();
    let kinds = [
        PipelineKind::DispJet,
        PipelineKind::DispGray,
        PipelineKind::Rgb,
        PipelineKind::Branched,
        PipelineKind::Transfer,
    ];
    for k in kinds {
        models.insert(k.name(), root.join(k.default_cnn_model().unwrap()));
    }
    let mut args = std::env::args().skip(1);
    while let Some(a) = args.next() {
        match a.as_str() {
            "--data" => data = args.next().expect("--data DIR").into(),
            "--iters" => iters = args.next().expect("--iters N").parse().expect("a number"),
            "--model" => {
                let v = args.next().expect("--model NAME=PATH");
                let (name, path) = v.split_once('=').expect("--model NAME=PATH");
                let k = kinds
                    .into_iter()
                    .find(|k| k.name() == name)
                    .expect("a CNN pipeline name");
                models.insert(k.name(), path.into());
            }
            _ => {} // `cargo bench` passes --bench
        }
    }
    let s = read_class_folders(&data)
        .expect("benchmark data")
        .into_iter()
        .find(|s| s.left.is_some() && s.right.is_some())
        .expect("a stereo pair");
    let left = read_rgb(s.left.as_ref().unwrap()).expect("left image");
    let right = read_rgb(s.right.as_ref().unwrap()).expect("right image");
    let mut stereo = DisparityStage::new(left.width(), left.height()).expect("stereo");
    let stereo_ms = time(iters, || {
        std::hint::black_box(stereo.compute(&left, &right).unwrap());
    });
    println!(
        "image-CNN pipelines ({}x{} pair {}/{}, {iters} runs, one thread; ms median / p90)",
        left.width(),
        left.height(),
        s.label,
        s.id
    );
    println!(
        "{:<10} {:>15} {:>15} {:>15} {:>15} {:>9}",
        "pipeline", "stereo", "input", "network", "total", "bytes"
    );
    let mut json = serde_json::Map::new();
    json.insert("stereo_median_ms".into(), stereo_ms.0.into());
    for k in kinds {
        let path = &models[k.name()];
        let mut p = match CnnPipeline::load(path, k.cnn_input().unwrap()) {
            Ok(p) => p,
            Err(e) => {
                println!("{:<10} skipped: {e}", k.name());
                continue;
            }
        };
        let needs = k.cnn_input().unwrap().needs_disparity();
        p.prepare(left.width(), left.height()).unwrap();
        let r = needs.then_some(&right);
        // The input alone, from a disparity computed beforehand.
        let n = stereo.num_disp();
        let disp = stereo.compute(&left, &right).unwrap().clone();
        let mut maker = InputMaker::new(k.cnn_input().unwrap());
        let input_only = time(iters, || {
            std::hint::black_box(
                maker
                    .make(Some(&left), needs.then_some((&disp, n)))
                    .unwrap(),
            );
        });
        p.make_input(&left, r).unwrap();
        let planes = p.maker().planes().to_vec();
        let net = time(iters, || {
            std::hint::black_box(p.classifier().classify_planes(&planes).unwrap());
        });
        let total = time(iters, || {
            std::hint::black_box(p.predict(&left, r).unwrap());
        });
        let bytes = std::fs::metadata(path).map(|m| m.len()).unwrap_or(0);
        let st = if needs {
            format!("{:.2} / {:.2}", stereo_ms.0, stereo_ms.1)
        } else {
            "-".into()
        };
        println!(
            "{:<10} {:>15} {:>15} {:>15} {:>15} {:>9}",
            k.name(),
            st,
            format!("{:.2} / {:.2}", input_only.0, input_only.1),
            format!("{:.2} / {:.2}", net.0, net.1),
            format!("{:.2} / {:.2}", total.0, total.1),
            bytes
        );
        json.insert(
            k.name().into(),
            serde_json::json!({
                "total_median_ms": total.0,
                "total_p90_ms": total.1,
                "network_median_ms": net.0,
                "input_median_ms": input_only.0,
                "bytes": bytes,
                "model": path,
            }),
        );
    }
    println!("{}", serde_json::Value::Object(json));
}
