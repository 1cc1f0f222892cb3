//! Whole-binary tests of `navcam classify` and `navcam eval` on the committed stand-in model and
//! held-out stand-in masks (synthetic; see tests/data/README.md).

use crate::common;

use common::data;

fn navcam(args: &[&str]) -> std::process::Output {
    common::navcam().args(args).output().expect("navcam runs")
}

/// Runs `navcam` with `args`, which must fail, and returns its stderr.
fn failing(args: &[&str]) -> String {
    let out = navcam(args);
    assert!(!out.status.success(), "navcam {args:?} succeeded");
    String::from_utf8_lossy(&out.stderr).into_owned()
}

fn model() -> String {
    data("models/classifier_standin_int8.onnx")
        .display()
        .to_string()
}

#[test]
fn classify_prints_label_and_probabilities_per_image() {
    let a = data("classify/preprocess/standin_320x240.png");
    let b = data("classify/preprocess/pattern_333x217.png");
    let out = navcam(&[
        "classify",
        "--model",
        &model(),
        a.to_str().unwrap(),
        b.to_str().unwrap(),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = String::from_utf8(out.stdout).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    assert_eq!(lines.len(), 2, "{text}");
    for line in &lines {
        let cols: Vec<&str> = line.split('\t').collect();
        assert_eq!(cols.len(), 3, "{line}");
        assert!(["Left", "Straight", "Right", "Blocked"].contains(&cols[1]));
        let probs: Vec<f32> = cols[2]
            .split(' ')
            .map(|kv| kv.split('=').nth(1).unwrap().parse().unwrap())
            .collect();
        assert_eq!(probs.len(), 4);
        assert!((probs.iter().sum::<f32>() - 1.0).abs() < 1e-3, "{line}");
        // The printed label is the most probable class.
        let best = probs
            .iter()
            .enumerate()
            .max_by(|x, y| x.1.total_cmp(y.1))
            .unwrap()
            .0;
        assert_eq!(cols[1], ["Left", "Straight", "Right", "Blocked"][best]);
    }
    let json = navcam(&[
        "classify",
        "--json",
        "--model",
        &model(),
        a.to_str().unwrap(),
    ]);
    let v: serde_json::Value = serde_json::from_slice(&json.stdout).unwrap();
    assert_eq!(v["label"], lines[0].split('\t').nth(1).unwrap());
}

#[test]
fn classify_fused_gives_the_fused_label_with_the_network_and_the_geometry() {
    // The committed classifier and fusion weights on the held-out simulator masks: each line
    // must agree with `eval --pipeline mask-fused` on the same mask, and name the network's and
    // the geometry's own labels.
    let sim = data("classify/sim");
    let masks: Vec<String> = ["Left", "Straight", "Right", "Blocked"]
        .iter()
        .flat_map(|l| std::fs::read_dir(sim.join(l)).unwrap().flatten())
        .map(|e| e.path().display().to_string())
        .collect();
    let mut args = vec!["classify", "--fused"];
    args.extend(masks.iter().map(String::as_str));
    let out = navcam(&args);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = String::from_utf8(out.stdout).unwrap();
    let eval = navcam(&[
        "eval",
        "--data",
        sim.to_str().unwrap(),
        "--pipeline",
        "mask-fused",
        "--verbose",
    ]);
    let eval = String::from_utf8(eval.stdout).unwrap();
    assert_eq!(text.lines().count(), masks.len());
    for line in text.lines() {
        let cols: Vec<&str> = line.split('\t').collect();
        assert_eq!(cols.len(), 4, "{line}");
        let path = std::path::Path::new(cols[0]);
        let id = format!(
            "{}/{}",
            path.parent()
                .unwrap()
                .file_name()
                .unwrap()
                .to_str()
                .unwrap(),
            path.file_name()
                .unwrap()
                .to_str()
                .unwrap()
                .trim_end_matches(".floor.png")
        );
        let row = eval
            .lines()
            .find(|l| l.starts_with(&format!("{id}\t")))
            .unwrap();
        let want: Vec<&str> = row.split('\t').collect();
        assert_eq!(cols[1], want[1], "{line} vs {row}");
        let geometry = want[2]
            .split("geometry ")
            .nth(1)
            .unwrap()
            .split(',')
            .next()
            .unwrap();
        let network = want[2]
            .split('(')
            .nth(1)
            .unwrap()
            .split(')')
            .next()
            .unwrap();
        assert_eq!(
            cols[3],
            format!("network={network} geometry={geometry}"),
            "{row}"
        );
    }
    let json = navcam(&["classify", "--fused", "--json", &masks[0]]);
    let v: serde_json::Value = serde_json::from_slice(&json.stdout).unwrap();
    assert_eq!(v["geometry"]["free_m"].as_array().unwrap().len(), 7);
    assert!(v["network"]["probabilities"]["Left"].is_number());
    let err = failing(&[
        "classify",
        "--fused",
        "--fusion",
        "/nonexistent/w.json",
        &masks[0],
    ]);
    assert!(
        err.contains("cannot read fusion weights /nonexistent/w.json"),
        "{err}"
    );
}

#[test]
fn classify_reports_a_missing_model_or_image() {
    let a = data("classify/preprocess/standin_320x240.png");
    let out = navcam(&[
        "classify",
        "--model",
        "/nonexistent/m.onnx",
        a.to_str().unwrap(),
    ]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("/nonexistent/m.onnx"), "{err}");
    let out = navcam(&["classify", "--model", &model(), "/nonexistent/mask.png"]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("/nonexistent/mask.png"));
}

#[test]
fn eval_scores_class_folders_and_draws_the_matrix() {
    let dir = tempfile::tempdir().unwrap();
    let png = dir.path().join("confusion.png");
    let standin = data("classify/standin");
    let out = navcam(&[
        "eval",
        "--data",
        standin.to_str().unwrap(),
        "--pipeline",
        "mask-gt",
        "--model",
        &model(),
        "--confusion-png",
        png.to_str().unwrap(),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = String::from_utf8(out.stdout).unwrap();
    assert!(
        text.contains("accuracy") && text.contains("recall Blocked"),
        "{text}"
    );
    let last: serde_json::Value = serde_json::from_str(text.lines().last().unwrap()).unwrap();
    let n_files: usize = ["Left", "Straight", "Right", "Blocked"]
        .iter()
        .map(|l| std::fs::read_dir(standin.join(l)).unwrap().count())
        .sum();
    assert_eq!(last["n"], n_files as u64);
    let conf: Vec<Vec<u64>> = serde_json::from_value(last["confusion"].clone()).unwrap();
    let per_row: Vec<u64> = conf.iter().map(|r| r.iter().sum()).collect();
    // Every class folder holds the same number of masks, and the rows count them.
    assert!(
        per_row.iter().all(|&r| r as usize * 4 == n_files),
        "{per_row:?}"
    );
    let diag: u64 = (0..4).map(|i| conf[i][i]).sum();
    let acc = last["accuracy"].as_f64().unwrap();
    assert!((acc - diag as f64 / n_files as f64).abs() < 1e-9);
    let recall_left = last["per_class_recall"]["Left"].as_f64().unwrap();
    assert!((recall_left - conf[0][0] as f64 / per_row[0] as f64).abs() < 1e-9);
    let img = navcam::imageio::read_rgb(&png).unwrap();
    assert!(img.width() > 300 && img.height() > 300);
}

#[test]
fn eval_rejects_unknown_pipelines_and_missing_masks() {
    let standin = data("classify/standin");
    let err = failing(&[
        "eval",
        "--data",
        standin.to_str().unwrap(),
        "--pipeline",
        "psp",
    ]);
    assert!(err.contains("mask-gt"));
    // Class folders holding only left images: mask-gt names the sample without a mask.
    let dir = tempfile::tempdir().unwrap();
    std::fs::create_dir(dir.path().join("Left")).unwrap();
    std::fs::copy(
        data("classify/preprocess/standin_320x240.png"),
        dir.path().join("Left/0007.left.png"),
    )
    .unwrap();
    let left_only = dir.path().to_str().unwrap();
    let model = model();
    let err = failing(&[
        "eval",
        "--data",
        left_only,
        "--pipeline",
        "mask-gt",
        "--model",
        &model,
    ]);
    assert!(err.contains("0007") && err.contains("floor mask"), "{err}");
    // The agent needs the right image beside the left one.
    let err = failing(&["eval", "--data", left_only, "--pipeline", "agent"]);
    assert!(err.contains("0007") && err.contains("right image"), "{err}");
    // `--segmenter` reaches the agent too (it once kept the config's): a corrupt one is named
    // before any sample is read.
    let bad = dir.path().join("bad_segmenter.onnx");
    std::fs::write(&bad, b"not an onnx model").unwrap();
    let err = failing(&[
        "eval",
        "--data",
        left_only,
        "--pipeline",
        "agent",
        "--segmenter",
        bad.to_str().unwrap(),
    ]);
    assert!(err.contains("bad_segmenter.onnx"), "{err}");
}

/// The last stdout line of a successful `navcam eval` as JSON, and its stderr.
fn eval_json(out: &std::process::Output) -> (serde_json::Value, String) {
    let err = String::from_utf8_lossy(&out.stderr).into_owned();
    assert!(out.status.success(), "{err}");
    let text = String::from_utf8_lossy(&out.stdout).into_owned();
    (
        serde_json::from_str(text.lines().last().unwrap()).unwrap(),
        err,
    )
}

#[test]
fn eval_chooses_the_pipeline_by_the_data_and_finds_the_models_from_anywhere() {
    // The held-out simulator masks of tests/data/classify/sim, once as *.floor.png (scored with
    // --pipeline mask-fused from the source tree) and once as plain PNGs (the thesis's layout),
    // scored with no --pipeline and no --model from another working directory: the same
    // pipeline and model must be chosen, and give the same figures.
    let sim = data("classify/sim");
    let repo = env!("CARGO_MANIFEST_DIR");
    let out = common::navcam()
        .current_dir(repo)
        .args([
            "eval",
            "--data",
            sim.to_str().unwrap(),
            "--pipeline",
            "mask-fused",
        ])
        .output()
        .unwrap();
    let (want, _) = eval_json(&out);
    let dir = tempfile::tempdir().unwrap();
    let mut n = 0;
    for label in ["Left", "Straight", "Right", "Blocked"] {
        std::fs::create_dir(dir.path().join(label)).unwrap();
        for e in std::fs::read_dir(sim.join(label)).unwrap().flatten() {
            let name = e
                .file_name()
                .to_string_lossy()
                .replace(".floor.png", ".png");
            std::fs::copy(e.path(), dir.path().join(label).join(name)).unwrap();
            n += 1;
        }
    }
    let out = common::navcam()
        .current_dir(dir.path())
        .args(["eval", "--data", "."])
        .output()
        .unwrap();
    let (got, err) = eval_json(&out);
    assert!(err.contains("pipeline mask-fused"), "{err}");
    assert_eq!(got["n"], n as u64);
    assert_eq!(got["confusion"], want["confusion"], "{err}");

    // A plain photograph: the monocular pipeline (segmenter, then classifier) is chosen, and
    // mask-gt refuses it by name instead of classifying a photo as a mask.
    let photos = tempfile::tempdir().unwrap();
    std::fs::create_dir(photos.path().join("Straight")).unwrap();
    let photo = photos.path().join("Straight/0001.jpg");
    std::fs::copy(format!("{repo}/data/demo-walk/left/000000.jpg"), &photo).unwrap();
    let out = common::navcam()
        .current_dir(photos.path())
        .args(["eval", "--data", "."])
        .output()
        .unwrap();
    let (got, err) = eval_json(&out);
    assert!(err.contains("pipeline seg-fused"), "{err}");
    assert_eq!(got["n"], 1);
    let photos_dir = photos.path().to_str().unwrap();
    let err = failing(&["eval", "--data", photos_dir, "--pipeline", "mask-gt"]);
    assert!(
        err.contains("0001.jpg") && err.contains("not a floor mask"),
        "{err}"
    );
    // The agent needs pairs: the error says which pipelines read plain images.
    let err = failing(&["eval", "--data", photos_dir, "--pipeline", "agent"]);
    assert!(err.contains("plain image") && err.contains("seg"), "{err}");
}

#[test]
fn eval_mask_geom_reads_the_free_distances_off_the_ground_truth_masks() {
    // The 12 simulator masks of classify/sim with their true free distances (labels.jsonl):
    // where the deciding floor is in view (-20..20 deg, 0.9..1.95 m), `mask-geom` must read each
    // heading's free distance off the mask to within 10 cm; where every heading is nearer than
    // the nearest visible floor (0.83 m), the straight corridor must end within 1 m.
    let sim = data("classify/sim");
    let out = navcam(&[
        "eval",
        "--data",
        sim.to_str().unwrap(),
        "--pipeline",
        "mask-geom",
        "--verbose",
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = String::from_utf8(out.stdout).unwrap();
    let mut truth = std::collections::HashMap::new();
    for line in std::fs::read_to_string(sim.join("labels.jsonl"))
        .unwrap()
        .lines()
    {
        let v: serde_json::Value = serde_json::from_str(line).unwrap();
        let id = v["floor"]
            .as_str()
            .unwrap()
            .trim_end_matches(".floor.png")
            .to_owned();
        let f: Vec<f64> = serde_json::from_value(v["f"].clone()).unwrap();
        truth.insert(id, f);
    }
    let (mut checked, mut samples, mut blind) = (0, 0, 0);
    for line in text.lines().filter(|l| l.contains("f(-30..30 deg) = [")) {
        let id = line.split('\t').next().unwrap();
        let inside = line.split('[').nth(1).unwrap().split(']').next().unwrap();
        let est: Vec<f64> = inside.split(", ").map(|v| v.parse().unwrap()).collect();
        let f = &truth[id];
        samples += 1;
        for i in 1..6 {
            if (0.9..1.95).contains(&f[i]) {
                assert!(
                    (est[i] - f[i]).abs() <= 0.1,
                    "{id} heading {i}: {est:?} vs {f:?}"
                );
                checked += 1;
            }
        }
        if f.iter().all(|&v| v < 0.83) {
            // Everything in the blind zone: the straight corridor ends at the nearest floor in
            // view. (Side headings may look free over a low obstacle: Blocked/0027.)
            assert!(est[3] < 1.0, "{id}: {est:?} vs {f:?}");
            blind += 1;
        }
    }
    assert_eq!(samples, 12, "{text}");
    assert!(checked >= 15, "only {checked} headings in view");
    assert!(
        blind >= 3,
        "only {blind} samples with everything in the blind zone"
    );
}

#[test]
fn eval_mask_fused_combines_the_classifier_with_the_masks_geometry() {
    // On the 12 held-out simulator masks: `mask-fused --verbose` shows, per sample, exactly the
    // probabilities `mask-gt` gives and the free distances `mask-geom` reads, and its label is
    // the committed weights' (models/fusion.json) verdict on them, recomputed here.
    let sim = data("classify/sim");
    let sim = sim.to_str().unwrap();
    let run = |pipeline: &str| {
        let out = navcam(&["eval", "--data", sim, "--pipeline", pipeline, "--verbose"]);
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        let text = String::from_utf8(out.stdout).unwrap();
        let rows: std::collections::BTreeMap<String, (String, String)> = text
            .lines()
            .filter_map(|l| {
                let mut it = l.split('\t');
                Some((
                    it.next()?.to_owned(),
                    (it.next()?.to_owned(), it.next()?.to_owned()),
                ))
            })
            .collect();
        rows
    };
    let (fused, net, geom) = (run("mask-fused"), run("mask-gt"), run("mask-geom"));
    assert_eq!(fused.len(), 12);
    let nums = |s: &str| -> Vec<f32> {
        let inside = s.split('[').nth(1).unwrap().split(']').next().unwrap();
        inside.split(", ").map(|v| v.parse().unwrap()).collect()
    };
    let weights: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(format!("{}/models/fusion.json", env!("CARGO_MANIFEST_DIR")))
            .unwrap(),
    )
    .unwrap();
    let w: Vec<Vec<f32>> = serde_json::from_value(weights["mask"]["weights"].clone()).unwrap();
    let b: Vec<f32> = serde_json::from_value(weights["mask"]["bias"].clone()).unwrap();
    let labels = ["Left", "Straight", "Right", "Blocked"];
    let mut differs = 0;
    for (id, (label, why)) in &fused {
        let (net_label, p) = &net[id];
        let (geom_label, f) = &geom[id];
        assert!(
            why.starts_with(&format!("network {p} ({net_label}), geometry {geom_label}")),
            "{id}: {why} vs {p}"
        );
        assert!(why.ends_with(f.as_str()), "{id}: {why} vs {f}");
        // The features of src/classify/fusion.rs, from the printed (rounded) values.
        let mut x: Vec<f32> = nums(p).iter().map(|v| v.max(1e-4).ln()).collect();
        x.extend(nums(f));
        x.extend(labels.map(|l| if l == geom_label { 1.0 } else { 0.0 }));
        let z: Vec<f32> = (0..4)
            .map(|c| b[c] + w[c].iter().zip(&x).map(|(a, v)| a * v).sum::<f32>())
            .collect();
        let (best, second) = {
            let mut s = z.clone();
            s.sort_by(|a, b| b.total_cmp(a));
            (s[0], s[1])
        };
        let want = labels[z.iter().position(|&v| v == best).unwrap()];
        // Rounding to 3 decimals moves the scores a little; skip near-ties.
        if best - second > 0.1 {
            assert_eq!(label, want, "{id}: scores {z:?}");
        }
        differs += usize::from(label != net_label);
    }
    assert!(
        differs < fused.len(),
        "fusion overrode the network everywhere"
    );
    // Weights that are not there, or not weights, are named.
    let with_weights = |w: &str| {
        failing(&[
            "eval",
            "--data",
            sim,
            "--pipeline",
            "mask-fused",
            "--fusion",
            w,
        ])
    };
    let err = with_weights("/nonexistent/fusion.json");
    assert!(err.contains("/nonexistent/fusion.json"), "{err}");
    let dir = tempfile::tempdir().unwrap();
    let bad = dir.path().join("bad.json");
    std::fs::write(
        &bad,
        "{\"mask\": {\"weights\": [[1.0]], \"bias\": [0, 0, 0, 0]}}",
    )
    .unwrap();
    let err = with_weights(bad.to_str().unwrap());
    assert!(
        err.contains("bad.json") && err.contains("expected 4 rows"),
        "{err}"
    );
}

#[test]
fn classify_reads_square_masks_as_crops_or_squashed_frames_by_layout() {
    // The 12 held-out simulator masks (320x240) made 101x101 squares two ways, as users make
    // them: the centred 240x240 crop and the whole frame squashed, both box-filtered and
    // thresholded. Read with the right --layout, the network's probabilities and the geometry's
    // free distances come much nearer the whole frame's than when the square is taken for a
    // whole frame (`--layout frame`, what navcam did before layouts).
    use navcam::image::{Gray, centre_square, resample_region_gray};
    let dir = tempfile::tempdir().unwrap();
    let mut full = Vec::new();
    let (mut crops, mut squashes) = (Vec::new(), Vec::new());
    for class in ["Left", "Straight", "Right", "Blocked"] {
        let class_dir = data("classify/sim").join(class);
        let mut names: Vec<_> = std::fs::read_dir(&class_dir)
            .unwrap()
            .flatten()
            .map(|e| e.path())
            .filter(|p| p.to_string_lossy().ends_with(".floor.png"))
            .collect();
        names.sort();
        for p in names {
            let m = navcam::imageio::read_gray(&p).unwrap();
            let (w, h) = m.size();
            let (x0, y0, side) = centre_square(w, h);
            let stem = p
                .file_name()
                .unwrap()
                .to_string_lossy()
                .replace(".floor.png", "");
            for (region, kind, out) in [
                ((x0, y0, side, side), "crop", &mut crops),
                ((0, 0, w, h), "squash", &mut squashes),
            ] {
                let mut sq = Gray::new(101, 101);
                resample_region_gray(&m, region, &mut sq);
                sq.data_mut()
                    .iter_mut()
                    .for_each(|v| *v = if *v > 127 { 255 } else { 0 });
                let path = dir.path().join(format!("{stem}-{kind}.png"));
                navcam::imageio::write_gray(&path, &sq).unwrap();
                out.push(path.display().to_string());
            }
            full.push(p.display().to_string());
        }
    }
    assert_eq!(full.len(), 12);
    let run = |images: &[String], layout: &str| -> Vec<serde_json::Value> {
        let mut cmd = common::navcam();
        cmd.args(["classify", "--fused", "--json", "--layout", layout])
            .args(images);
        common::stdout_of(&mut cmd)
            .lines()
            .map(|l| serde_json::from_str(l).unwrap())
            .collect()
    };
    let probs = |v: &serde_json::Value| -> Vec<f64> {
        ["Left", "Straight", "Right", "Blocked"]
            .iter()
            .map(|k| v["network"]["probabilities"][k].as_f64().unwrap())
            .collect()
    };
    let free = |v: &serde_json::Value| -> Vec<f64> {
        serde_json::from_value(v["geometry"]["free_m"].clone()).unwrap()
    };
    // Mean L1 distance of the network's probabilities and of the free distances from the
    // whole frame's, and how many fused labels agree with the whole frame's.
    let reference = run(&full, "auto");
    let compare = |rows: &[serde_json::Value]| -> (f64, f64, usize) {
        let (mut dp, mut df, mut same) = (0.0, 0.0, 0);
        for (a, b) in rows.iter().zip(&reference) {
            dp += probs(a)
                .iter()
                .zip(probs(b))
                .map(|(x, y)| (x - y).abs())
                .sum::<f64>();
            df += free(a)
                .iter()
                .zip(free(b))
                .map(|(x, y)| (x - y).abs())
                .sum::<f64>();
            same += usize::from(a["label"] == b["label"]);
        }
        (dp / 12.0, df / 12.0, same)
    };
    assert!(reference.iter().all(|v| v["layout"] == "frame"));
    let crop_auto = run(&crops, "auto");
    assert!(crop_auto.iter().all(|v| v["layout"] == "crop"));
    let squash = run(&squashes, "squash");
    assert!(squash.iter().all(|v| v["layout"] == "squash"));
    let (crop_right, crop_wrong) = (compare(&crop_auto), compare(&run(&crops, "frame")));
    let (squash_right, squash_wrong) = (compare(&squash), compare(&run(&squashes, "frame")));
    eprintln!("crop: {crop_right:?} vs as a frame {crop_wrong:?}");
    eprintln!("squash: {squash_right:?} vs as a frame {squash_wrong:?}");
    assert!(
        crop_right.0 < 0.5 * crop_wrong.0,
        "{crop_right:?} {crop_wrong:?}"
    );
    assert!(crop_right.1 < crop_wrong.1, "{crop_right:?} {crop_wrong:?}");
    assert!(
        squash_right.0 < 0.5 * squash_wrong.0,
        "{squash_right:?} {squash_wrong:?}"
    );
    assert!(
        crop_right.2 >= 10 && squash_right.2 >= 10,
        "{crop_right:?} {squash_right:?}"
    );
}

#[test]
fn classify_reads_class_index_masks_like_black_and_white_ones() {
    // A held-out simulator mask stored as class indices (floor 1, other 0) gives the same
    // output as the same mask stored as 0 / 255.
    let src = data("classify/sim/Left/0005.floor.png");
    let mut m = navcam::imageio::read_gray(&src).unwrap();
    m.data_mut()
        .iter_mut()
        .for_each(|v| *v = u8::from(*v > 127));
    let dir = tempfile::tempdir().unwrap();
    let index = dir.path().join("0005.index.png");
    navcam::imageio::write_gray(&index, &m).unwrap();
    let label_and_probs = |p: &std::path::Path| {
        let mut cmd = common::navcam();
        cmd.args(["classify", "--fused"]).arg(p);
        let out = common::stdout_of(&mut cmd);
        out.split('\t').skip(1).collect::<Vec<_>>().join("\t")
    };
    assert_eq!(label_and_probs(&index), label_and_probs(&src));
}

/// Writes the held-out simulator masks of `labels` into class folders under `dir`, each edited
/// by `edit`, as plain `NAME.png` (the thesis's naming) when `plain` or under their own names.
/// Returns the number written.
fn copy_sim_masks(
    dir: &std::path::Path,
    labels: &[&str],
    plain: bool,
    mut edit: impl FnMut(&mut navcam::image::Gray),
) -> usize {
    let mut n = 0;
    for label in labels {
        std::fs::create_dir(dir.join(label)).unwrap();
        for e in std::fs::read_dir(data("classify/sim").join(label))
            .unwrap()
            .flatten()
        {
            let mut m = navcam::imageio::read_gray(&e.path()).unwrap();
            edit(&mut m);
            let mut name = e.file_name().to_string_lossy().into_owned();
            if plain {
                name = name.replace(".floor.png", ".png");
            }
            navcam::imageio::write_gray(&dir.join(label).join(name), &m).unwrap();
            n += 1;
        }
    }
    n
}

/// The held-out simulator masks as the thesis stored its data: plain PNGs in class folders,
/// floor black and the rest white (its figure 4.14). Returns the number written.
fn write_floor_black_copy(dir: &std::path::Path) -> usize {
    copy_sim_masks(dir, &["Left", "Straight", "Right", "Blocked"], true, |m| {
        m.data_mut().iter_mut().for_each(|v| *v = 255 - *v)
    })
}

/// `navcam eval --data DIR --pipeline PIPELINE --verbose EXTRA...`: its JSON summary, its
/// stderr and one row per sample, `TRUE/ID PREDICTED`.
fn eval_rows(
    dir: &std::path::Path,
    pipeline: &str,
    extra: &[&str],
) -> (serde_json::Value, String, Vec<String>) {
    let d = dir.to_str().unwrap();
    let mut args = vec!["eval", "--data", d, "--pipeline", pipeline, "--verbose"];
    args.extend_from_slice(extra);
    let out = navcam(&args);
    let (summary, err) = eval_json(&out);
    let rows = String::from_utf8_lossy(&out.stdout)
        .lines()
        .filter(|l| l.contains('\t'))
        .map(|l| l.split('\t').take(2).collect::<Vec<_>>().join(" "))
        .collect();
    (summary, err, rows)
}

#[test]
fn eval_and_classify_read_the_thesis_floor_black_masks_as_navcams() {
    let sim = data("classify/sim");
    let sim = sim.to_str().unwrap();
    let dir = tempfile::tempdir().unwrap();
    let n = write_floor_black_copy(dir.path());
    let black = dir.path().to_str().unwrap();
    for pipeline in ["mask-fused", "mask-geom", "mask-gt"] {
        let want = navcam(&["eval", "--data", sim, "--pipeline", pipeline]);
        let (want, err) = eval_json(&want);
        assert!(
            err.contains("floor white in the masks (12 of 12 masks say so)"),
            "{err}"
        );
        assert_eq!(want["floor"], "white");
        // Told by the masks themselves, and as asked: the same confusion as navcam's masks.
        let (got, err) = eval_json(&navcam(&["eval", "--data", black, "--pipeline", pipeline]));
        assert!(
            err.contains("floor black in the masks (12 of 12 masks say so)"),
            "{err}"
        );
        assert_eq!(got["n"], n as u64);
        assert_eq!(got["floor"], "black");
        assert_eq!(got["confusion"], want["confusion"], "{pipeline}");
        let asked = navcam(&[
            "eval",
            "--data",
            black,
            "--pipeline",
            pipeline,
            "--floor",
            "BLACK",
        ]);
        let (asked, err) = eval_json(&asked);
        assert!(err.contains("floor black in the masks (as asked)"), "{err}");
        assert_eq!(asked["confusion"], want["confusion"], "{pipeline}");
        // Read the wrong way round, the negatives score far worse: the option matters.
        let (wrong, _) = eval_json(&navcam(&[
            "eval",
            "--data",
            black,
            "--pipeline",
            pipeline,
            "--floor",
            "white",
        ]));
        let (right, wrong) = (
            want["accuracy"].as_f64().unwrap(),
            wrong["accuracy"].as_f64().unwrap(),
        );
        assert!(wrong + 0.3 < right, "{pipeline}: {wrong} vs {right}");
    }
    // An unknown polarity is refused by name.
    let err = failing(&["eval", "--data", black, "--floor", "grey"]);
    assert!(err.contains("grey") && err.contains("thesis"), "{err}");

    // classify: each mask told by itself, with the same label and probabilities.
    let mut originals = Vec::new();
    let mut negatives = Vec::new();
    for label in ["Left", "Straight", "Right", "Blocked"] {
        let mut names: Vec<_> = std::fs::read_dir(data("classify/sim").join(label))
            .unwrap()
            .flatten()
            .map(|e| e.file_name().to_string_lossy().into_owned())
            .collect();
        names.sort();
        for name in names {
            originals.push(format!("{sim}/{label}/{name}"));
            negatives.push(format!(
                "{black}/{label}/{}",
                name.replace(".floor.png", ".png")
            ));
        }
    }
    let run = |images: &[String], extra: &[&str]| -> Vec<serde_json::Value> {
        let mut cmd = common::navcam();
        cmd.args(["classify", "--fused", "--json"])
            .args(extra)
            .args(images);
        common::stdout_of(&mut cmd)
            .lines()
            .map(|l| serde_json::from_str(l).unwrap())
            .collect()
    };
    let want = run(&originals, &[]);
    let got = run(&negatives, &[]);
    assert_eq!(want.len(), 12);
    for (w, g) in want.iter().zip(&got) {
        assert_eq!(
            (&w["floor"], &g["floor"]),
            (&"white".into(), &"black".into())
        );
        assert_eq!(w["label"], g["label"]);
        assert_eq!(w["probabilities"], g["probabilities"]);
    }
    let forced = run(&negatives, &["--floor", "white"]);
    assert!(forced.iter().all(|v| v["floor"] == "white"));
    let differ = forced
        .iter()
        .zip(&want)
        .filter(|(f, w)| f["label"] != w["label"])
        .count();
    assert!(
        differ >= 6,
        "only {differ} of 12 labels changed when read as negatives"
    );
}

#[test]
fn eval_scores_data_without_blocked_on_the_three_directions() {
    // The held-out masks without their Blocked folder, as the thesis's three-class data: the
    // classes default to Left, Straight, Right, nothing is predicted Blocked, and each sample's
    // prediction is the one of the four-class run unless that was Blocked.
    let dir = tempfile::tempdir().unwrap();
    copy_sim_masks(dir.path(), &["Left", "Straight", "Right"], false, |_| {});
    // Each sample's predicted label.
    let predictions = |extra: &[&str]| -> (serde_json::Value, String, Vec<String>) {
        let (summary, err, rows) = eval_rows(dir.path(), "mask-gt", extra);
        let predicted = rows.iter().map(|r| r.split(' ').nth(1).unwrap().to_owned());
        (summary, err, predicted.collect())
    };
    let (auto, err, auto_rows) = predictions(&[]);
    assert!(
        err.contains("classes Left,Straight,Right (no Blocked samples)"),
        "{err}"
    );
    assert_eq!(auto["classes"], "Left,Straight,Right");
    let (all, err, all_rows) = predictions(&["--classes", "all"]);
    assert!(err.contains("classes all (as asked)"), "{err}");
    assert_eq!(all["classes"], "all");
    assert_eq!(auto_rows.len(), 7);
    assert!(auto_rows.iter().all(|l| l != "Blocked"), "{auto_rows:?}");
    for (a, b) in auto_rows.iter().zip(&all_rows) {
        assert!(a == b || b == "Blocked", "{a} vs {b}");
    }
    let blocked_column = |v: &serde_json::Value| -> u64 {
        (0..4).map(|t| v["confusion"][t][3].as_u64().unwrap()).sum()
    };
    assert_eq!(blocked_column(&auto), 0);
    assert!(auto["accuracy"].as_f64() >= all["accuracy"].as_f64());
    // Asked for classes the data goes beyond, eval names the sample outside them.
    let sim = data("classify/sim");
    let err = failing(&[
        "eval",
        "--data",
        sim.to_str().unwrap(),
        "--pipeline",
        "mask-gt",
        "--classes",
        "left,straight,right",
    ]);
    assert!(
        err.contains("labelled Blocked") && err.contains("Left,Straight,Right"),
        "{err}"
    );
    // classify chooses its label among the classes asked for, the probabilities unchanged.
    let wall = data("classify/sim/Blocked/0001.floor.png");
    let run = |classes: &str| -> serde_json::Value {
        let mut cmd = common::navcam();
        cmd.args(["classify", "--json", "--classes", classes])
            .arg(&wall);
        serde_json::from_str(common::stdout_of(&mut cmd).trim()).unwrap()
    };
    let (four, three) = (run("all"), run("Left,Straight,Right"));
    assert_eq!(four["label"], "Blocked");
    assert_ne!(three["label"], "Blocked");
    assert_eq!(four["probabilities"], three["probabilities"]);
}

#[test]
fn eval_redraws_masks_of_another_camera_as_the_products_camera_sees_the_floor() {
    // The same 32 robot poses (same seed) rendered by the product's camera and by a taller,
    // steeper, wider one: the labels are the robot's, so they are the same. Read as they are,
    // the tall camera's masks put the floor on the wrong rows; with --camera the geometry's
    // predictions are (nearly) the product camera's, sample for sample.
    let tall = "height=1.2,pitch=35,hfov=70";
    let dirs = tempfile::tempdir().unwrap();
    let (product, other) = (dirs.path().join("product"), dirs.path().join("tall"));
    for (dir, camera) in [(&product, "pitch=25"), (&other, tall)] {
        let mut cmd = common::navcam();
        cmd.args(["sim", "dataset", "--n", "32", "--seed", "77", "--balance"])
            .args(["--size", "160x120", "--camera", camera, "--out"])
            .arg(dir);
        common::stdout_of(&mut cmd);
    }
    let labels = |d: &std::path::Path| -> Vec<String> {
        std::fs::read_to_string(d.join("labels.jsonl"))
            .unwrap()
            .lines()
            .map(|l| serde_json::from_str::<serde_json::Value>(l).unwrap()["label"].to_string())
            .collect()
    };
    assert_eq!(labels(&product), labels(&other));
    let predictions = |dir: &std::path::Path, extra: &[&str]| eval_rows(dir, "mask-geom", extra);
    let (want, _, want_rows) = predictions(&product, &[]);
    let (as_is, _, as_is_rows) = predictions(&other, &[]);
    let (got, err, got_rows) = predictions(&other, &["--camera", tall]);
    assert!(
        err.contains("the data's camera height=1.2,pitch=35,hfov=70"),
        "{err}"
    );
    assert_eq!(got["camera"], tall);
    assert!(want.get("camera").is_none());
    let agree = |rows: &[String]| rows.iter().zip(&want_rows).filter(|(a, b)| a == b).count();
    assert_eq!(want_rows.len(), 32);
    let (with_camera, without) = (agree(&got_rows), agree(&as_is_rows));
    eprintln!("agree with the product camera: {with_camera} of 32 (as they are: {without})");
    assert!(
        with_camera >= 29 && with_camera >= without + 4,
        "{with_camera} vs {without}"
    );
    let acc = |v: &serde_json::Value| v["accuracy"].as_f64().unwrap();
    assert!(
        acc(&got) > acc(&as_is) + 0.1,
        "{} vs {}",
        acc(&got),
        acc(&as_is)
    );
    // classify takes the same option, mask by mask.
    let mask = std::fs::read_dir(other.join("Straight"))
        .unwrap()
        .flatten()
        .map(|e| e.path())
        .find(|p| p.to_string_lossy().ends_with(".floor.png"))
        .unwrap();
    let free = |extra: &[&str]| -> Vec<f64> {
        let mut cmd = common::navcam();
        cmd.args(["classify", "--fused", "--json"])
            .args(extra)
            .arg(&mask);
        let v: serde_json::Value =
            serde_json::from_str(common::stdout_of(&mut cmd).trim()).unwrap();
        serde_json::from_value(v["geometry"]["free_m"].clone()).unwrap()
    };
    let truth = std::fs::read_to_string(other.join("labels.jsonl"))
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str::<serde_json::Value>(l).unwrap())
        .find(|v| {
            mask.to_string_lossy()
                .ends_with(v["floor"].as_str().unwrap())
        })
        .unwrap();
    let truth: Vec<f64> = serde_json::from_value(truth["f"].clone()).unwrap();
    let error = |f: &[f64]| {
        f.iter()
            .zip(&truth)
            .map(|(a, b)| (a.min(5.0) - b.min(5.0)).abs())
            .sum::<f64>()
    };
    let (fixed, raw) = (error(&free(&["--camera", tall])), error(&free(&[])));
    assert!(
        fixed < raw,
        "free-distance error {fixed} with --camera vs {raw}"
    );
    // --camera with a pipeline that reads no masks is refused rather than ignored.
    let err = failing(&[
        "eval",
        "--data",
        other.to_str().unwrap(),
        "--pipeline",
        "rgb",
        "--camera",
        tall,
    ]);
    assert!(err.contains("--camera") && err.contains("rgb"), "{err}");
    // A camera that cannot see the floor is refused by name.
    let err = failing(&[
        "eval",
        "--data",
        other.to_str().unwrap(),
        "--camera",
        "pitch=-30,hfov=20",
    ]);
    assert!(err.contains("sees no floor"), "{err}");
}

#[test]
fn eval_removes_specks_from_noisy_masks() {
    // The held-out masks with 2 % salt-and-pepper noise (a deterministic generator), as masks
    // drawn by another segmenter or a label tool come: the geometry reads pepper in the floor
    // as obstacles' feet. Despeckled (the default), mask-geom predicts what it does on the
    // clean masks; with --speckle 0 it does not.
    let sim = data("classify/sim");
    let dir = tempfile::tempdir().unwrap();
    let mut state = 0x2545_f491_u32;
    let labels = ["Left", "Straight", "Right", "Blocked"];
    copy_sim_masks(dir.path(), &labels, false, |m| {
        for v in m.data_mut() {
            state ^= state << 13;
            state ^= state >> 17;
            state ^= state << 5;
            match state % 100 {
                0 => *v = 0,
                1 => *v = 255,
                _ => {}
            }
        }
    });
    let predictions =
        |data: &std::path::Path, extra: &[&str]| eval_rows(data, "mask-geom", extra).2;
    let clean = predictions(&sim, &["--speckle", "0"]);
    assert_eq!(clean.len(), 12);
    let same = |rows: &[String]| rows.iter().zip(&clean).filter(|(a, b)| a == b).count();
    let (cleaned, raw) = (
        same(&predictions(dir.path(), &[])),
        same(&predictions(dir.path(), &["--speckle", "0"])),
    );
    eprintln!("noisy masks agree with the clean ones: {cleaned} of 12 despeckled, {raw} raw");
    assert!(cleaned >= 11 && cleaned >= raw + 3, "{cleaned} vs {raw}");
    let (summary, _) = eval_json(&navcam(&["eval", "--data", dir.path().to_str().unwrap()]));
    assert_eq!(summary["speckle"], 30);
    // The clean masks read the same with and without despeckling.
    assert_eq!(predictions(&sim, &[]), clean);
}
