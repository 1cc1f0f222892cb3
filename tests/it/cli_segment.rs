//! Whole-binary tests of `navcam segment` on the committed model and held-out simulator frames
//! (tests/data/segment, see tests/data/README.md): masks are written at each image's size, the
//! IoU against ground truth is reported, a missing model fails with a message naming it, the
//! default and the stop 24 models find the floor of a real photograph (Middlebury
//! "Motorcycle"), also stored upright with an EXIF orientation tag, and the default marks little
//! floor in real photographs that show none.

use crate::common;

use common::{data, repo};
use navcam::imageio::read_gray;

#[test]
fn segment_writes_masks_at_the_image_size_and_scores_them() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("masks");
    let a = data("segment/Straight/0000.left.png");
    let b = data("segment/fixtures/portrait_150x223.png");
    let ta = data("segment/Straight/0000.floor.png");
    let model = repo("models/segment_int8.onnx");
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
    assert_eq!(v["truth_floor"], "white");
    // The same ground truth drawn floor black (the thesis's masks) scores the same, told by
    // itself or as asked; read as floor white it is the mask's negative.
    let mut negative = read_gray(&ta).unwrap();
    negative.data_mut().iter_mut().for_each(|p| *p = 255 - *p);
    let tb = dir.path().join("0000.thesis.png");
    navcam::imageio::write_gray(&tb, &negative).unwrap();
    for (floor, want_floor) in [("auto", "black"), ("black", "black"), ("white", "white")] {
        let mut cmd = common::navcam();
        cmd.args(["segment", "--json", "--floor", floor, "--model"])
            .arg(&model)
            .arg("--out")
            .arg(&out)
            .arg(&a)
            .arg("--truth")
            .arg(&tb);
        let v: serde_json::Value =
            serde_json::from_str(common::stdout_of(&mut cmd).trim()).unwrap();
        assert_eq!(v["truth_floor"], want_floor);
        let got = v["iou"].as_f64().unwrap();
        if want_floor == "black" {
            assert_eq!(got, iou, "--floor {floor}");
        } else {
            assert!(got < 0.2, "the negative scored IoU {got}");
        }
    }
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
    let model = repo("models/segment_int8.onnx");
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

#[test]
fn eval_fits_square_photographs_to_the_frame_before_segmenting() {
    // The 8 held-out frames as their centred 240x240 crops (a square camera, or the thesis's
    // square images): with the default `--layout auto` the segmenter reads each crop inside a
    // rebuilt 4:3 frame, at the scale it was trained on, and the free distances `seg-geom`
    // reads off its mask come near the whole frame's; taken as a whole frame (`--layout
    // frame`) they do not.
    let dir = tempfile::tempdir().unwrap();
    square_crops(dir.path());
    let free = |data_dir: &std::path::Path, layout: &str| -> Vec<(String, Vec<f64>)> {
        let mut cmd = common::navcam();
        cmd.args([
            "eval",
            "--pipeline",
            "seg-geom",
            "--verbose",
            "--layout",
            layout,
            "--data",
        ])
        .arg(data_dir);
        common::stdout_of(&mut cmd)
            .lines()
            .filter_map(|l| {
                let mut it = l.split('\t');
                let id = it.next()?.to_owned();
                let f = it.nth(1)?.split('[').nth(1)?.split(']').next()?;
                Some((id, f.split(", ").map(|v| v.parse().unwrap()).collect()))
            })
            .collect()
    };
    let whole = free(&data("segment"), "auto");
    // The summary line names the layout asked for.
    let mut cmd = common::navcam();
    cmd.args([
        "eval",
        "--pipeline",
        "seg-geom",
        "--layout",
        "crop",
        "--data",
    ])
    .arg(dir.path());
    let text = common::stdout_of(&mut cmd);
    let last: serde_json::Value = serde_json::from_str(text.lines().last().unwrap()).unwrap();
    assert_eq!(last["layout"], "crop", "{text}");
    assert_eq!(whole.len(), 8);
    let dist = |rows: &[(String, Vec<f64>)]| -> f64 {
        assert_eq!(rows.len(), 8);
        rows.iter()
            .zip(&whole)
            .map(|((ia, a), (ib, b))| {
                assert_eq!(ia, ib);
                a.iter().zip(b).map(|(x, y)| (x - y).abs()).sum::<f64>()
            })
            .sum::<f64>()
            / 8.0
    };
    let (fitted, as_frame) = (
        dist(&free(dir.path(), "auto")),
        dist(&free(dir.path(), "frame")),
    );
    eprintln!(
        "mean L1 of f(theta) from the whole frame's: fitted {fitted:.3} m, as a frame {as_frame:.3} m"
    );
    assert!(fitted < 0.6 * as_frame, "{fitted} vs {as_frame}");
}

#[test]
fn segment_writes_square_photographs_masks_at_their_size_from_the_rebuilt_frame() {
    // The 8 held-out frames and their ground-truth masks as centred 240x240 crops: `navcam
    // segment` (default `--layout auto`) segments each inside its rebuilt 4:3 frame and writes
    // the crop's part, at 240x240; its IoU beats segmenting the square as it is.
    let dir = tempfile::tempdir().unwrap();
    let (images, truths): (Vec<_>, Vec<_>) = square_crops(dir.path()).into_iter().unzip();
    assert_eq!(images.len(), 8);
    let mean_iou = |layout: &str| -> f64 {
        let out = dir.path().join(format!("masks-{layout}"));
        let mut cmd = common::navcam();
        cmd.args(["segment", "--json", "--layout", layout, "--out"])
            .arg(&out)
            .args(&images)
            .arg("--truth")
            .args(&truths);
        let text = common::stdout_of(&mut cmd);
        let rows: Vec<serde_json::Value> = text
            .lines()
            .map(|l| serde_json::from_str(l).unwrap())
            .collect();
        assert_eq!(rows.len(), 8);
        for r in &rows {
            let mask = read_gray(std::path::Path::new(r["mask"].as_str().unwrap())).unwrap();
            assert_eq!(mask.size(), (240, 240));
        }
        rows.iter()
            .map(|r| r["iou"].as_f64().unwrap_or(1.0))
            .sum::<f64>()
            / 8.0
    };
    let (fitted, as_is) = (mean_iou("auto"), mean_iou("frame"));
    eprintln!("mean IoU of 240x240 crops: fitted {fitted:.3}, as they are {as_is:.3}");
    assert!(fitted > as_is + 0.03, "{fitted} vs {as_is}");
    assert!(fitted > 0.85, "{fitted}");
}

/// Writes the 8 held-out frames (`tests/data/segment`) and their ground-truth masks as their
/// centred squares into class folders under `out` (`out/CLASS/ID.left.png`, `ID.floor.png`);
/// returns the (image, mask) paths.
fn square_crops(out: &std::path::Path) -> Vec<(std::path::PathBuf, std::path::PathBuf)> {
    fn centre_square<T: Copy + Default>(img: &navcam::image::Image<T>) -> navcam::image::Image<T> {
        let (w, h) = img.size();
        let x0 = (w - h) / 2;
        let mut sq = navcam::image::Image::new(h, h);
        for y in 0..h {
            sq.row_mut(y).copy_from_slice(&img.row(y)[x0..x0 + h]);
        }
        sq
    }
    let mut pairs = Vec::new();
    for class in ["Left", "Straight", "Right", "Blocked"] {
        let dir = out.join(class);
        std::fs::create_dir_all(&dir).unwrap();
        for e in std::fs::read_dir(data("segment").join(class))
            .unwrap()
            .flatten()
        {
            let name = e.file_name().to_string_lossy().into_owned();
            let Some(stem) = name.strip_suffix(".left.png") else {
                continue;
            };
            let rgb = navcam::imageio::read_rgb(&e.path()).unwrap();
            let truth = read_gray(&e.path().with_file_name(format!("{stem}.floor.png"))).unwrap();
            let (pi, pt) = (dir.join(&name), dir.join(format!("{stem}.floor.png")));
            navcam::imageio::write_rgb(&pi, &centre_square(&rgb)).unwrap();
            navcam::imageio::write_gray(&pt, &centre_square(&truth)).unwrap();
            pairs.push((pi, pt));
        }
    }
    pairs
}

/// The one real photograph with a floor ground truth (the Middlebury garage; the mask is the
/// floor plane of its ground-truth disparity, `models/train/disp_floor.py`): the default model
/// (stop 31's ensemble, IoU 0.664 when committed; stop 29's 0.596) and the stop 24 model kept as
/// `models/segment_sim_int8.onnx` (0.665) find that floor. The single network of stop 27,
/// `models/segment_single_int8.onnx`, scored 0.334 there; its score is printed, not asserted
/// (`models/README.md`, "Stop 29", on how fragile one photograph's score is).
#[test]
fn the_default_and_the_stop_24_models_find_the_real_garage_floor() {
    let dir = tempfile::tempdir().unwrap();
    let photo = data("middlebury-motorcycle/motorcycle_left.png");
    let truth = data("middlebury-motorcycle/floor_from_disp.png");
    let iou_of = |rel: &str| {
        let mut cmd = common::navcam();
        cmd.args(["segment", "--json", "--model"])
            .arg(repo(rel))
            .arg("--out")
            .arg(dir.path())
            .arg(&photo)
            .arg("--truth")
            .arg(&truth);
        let v: serde_json::Value =
            serde_json::from_str(common::stdout_of(&mut cmd).trim()).unwrap();
        v["iou"].as_f64().expect("iou reported")
    };
    let default = iou_of("models/segment_int8.onnx");
    let sim = iou_of("models/segment_sim_int8.onnx");
    let single = iou_of("models/segment_single_int8.onnx");
    eprintln!(
        "real garage floor IoU: default {default:.3}, stop 24 model {sim:.3}, stop 27 single network {single:.3}"
    );
    assert!(
        default > 0.5,
        "default model: IoU {default:.3} on the real garage floor"
    );
    assert!(
        sim > 0.6,
        "stop 24 model: IoU {sim:.3} on the real garage floor"
    );
}

/// Real photographs with no floor in view (OpenCV's stereo calibration sample: a man holding a
/// chessboard in an office; all 13 left images, in `tests/data/stereo-calib` and its
/// `left-only/`): the default model marks little of them as floor, under 10 % on average and
/// under 20 % of any one. The stop 31 default (an ensemble of two networks trained on two
/// renderers) marks 7.6 % on average, 15.3 % at worst (left01); the stop 29 default 7.5 / 17.3 %
/// (left03); the stop 24 model (`segment_sim_int8.onnx`, one renderer's look only) fails both
/// bars with 14.1 / 31.2 % (his striped shirt among them).
#[test]
fn the_default_model_marks_little_floor_where_a_real_photograph_shows_none() {
    let dir = tempfile::tempdir().unwrap();
    // Three with their right images (the calibration tests' pairs), ten left images alone.
    let mut names: Vec<_> = ["stereo-calib", "stereo-calib/left-only"]
        .iter()
        .flat_map(|d| std::fs::read_dir(data(d)).unwrap())
        .map(|e| e.unwrap().path())
        .filter(|p| {
            let n = p.file_name().unwrap().to_string_lossy();
            n.starts_with("left") && n.ends_with(".jpg")
        })
        .collect();
    names.sort();
    assert_eq!(names.len(), 13, "the bundled office photographs");
    let mut cmd = common::navcam();
    cmd.args(["segment", "--json", "--model"])
        .arg(repo("models/segment_int8.onnx"))
        .arg("--out")
        .arg(dir.path())
        .args(&names);
    let text = common::stdout_of(&mut cmd);
    let shares: Vec<f64> = text
        .lines()
        .map(|l| {
            let v: serde_json::Value = serde_json::from_str(l).unwrap();
            v["floor_fraction"]
                .as_f64()
                .expect("floor_fraction reported")
        })
        .collect();
    assert_eq!(shares.len(), names.len(), "{text}");
    let mean = shares.iter().sum::<f64>() / shares.len() as f64;
    let worst = shares.iter().cloned().fold(0.0, f64::max);
    assert!(
        mean < 0.10 && worst < 0.20,
        "floor shares {shares:.3?} of photographs with no floor: mean {mean:.3}, worst {worst:.3}"
    );
}

/// A phone held upright stores its sensor's landscape frame with an EXIF "rotate 90" tag. The
/// real garage photograph stored that way (turned a quarter counter-clockwise, JPEG, tag 6) is
/// segmented as shown: its mask has the shown size, scores against the shown ground truth, and
/// finds the floor as the PNG does.
#[test]
fn segment_reads_a_photograph_turned_as_its_exif_orientation_says() {
    use image::ImageEncoder;
    let dir = tempfile::tempdir().unwrap();
    let photo = data("middlebury-motorcycle/motorcycle_left.png");
    let truth = data("middlebury-motorcycle/floor_from_disp.png");
    let shown = navcam::imageio::read_rgb(&photo).unwrap();
    let (w, h) = shown.size();
    // Stored S (h x w) such that S turned 90 degrees clockwise is the shown image.
    let mut stored = Vec::with_capacity(w * h * 3);
    for y in 0..w {
        for x in 0..h {
            stored.extend_from_slice(&shown.get(w - 1 - y, x));
        }
    }
    let mut jpeg = Vec::new();
    let mut enc = image::codecs::jpeg::JpegEncoder::new_with_quality(&mut jpeg, 95);
    // TIFF header (big endian), one IFD entry: orientation (0x0112), SHORT x1 = 6.
    let mut exif = b"MM\0*\0\0\0\x08\0\x01\x01\x12\0\x03\0\0\0\x01\0\x06".to_vec();
    exif.extend_from_slice(&[0, 0, 0, 0, 0, 0]);
    enc.set_exif_metadata(exif).unwrap();
    enc.write_image(&stored, h as u32, w as u32, image::ExtendedColorType::Rgb8)
        .unwrap();
    let upright = dir.path().join("upright.jpg");
    std::fs::write(&upright, jpeg).unwrap();

    let iou_of = |img: &std::path::Path| {
        let mut cmd = common::navcam();
        cmd.args(["segment", "--json", "--out"])
            .arg(dir.path())
            .arg(img)
            .arg("--truth")
            .arg(&truth);
        let v: serde_json::Value =
            serde_json::from_str(common::stdout_of(&mut cmd).trim()).unwrap();
        v["iou"].as_f64().expect("iou reported")
    };
    let png = iou_of(&photo);
    let turned = iou_of(&upright);
    eprintln!("garage floor IoU: PNG {png:.3}, upright JPEG with EXIF orientation {turned:.3}");
    let mask = read_gray(&dir.path().join("upright.mask.png")).unwrap();
    assert_eq!(mask.size(), (w, h));
    assert!(turned > 0.5, "IoU {turned:.3}");
    assert!(
        (turned - png).abs() < 0.05,
        "PNG {png:.3}, JPEG {turned:.3}"
    );
}
