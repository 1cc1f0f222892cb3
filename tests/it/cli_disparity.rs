//! `navcam disparity` as a whole binary: PFM orientation and values on a synthetic pair, the
//! JSON report, colour PNG output, rectification with a calibration file, and clear errors.

// How to start the binary (through `NAVCAM_BIN_RUNNER` under qemu).
use crate::common::navcam;
use crate::stereo_common as common;

/// The JSON report (the last line of stdout) of a run that must have succeeded.
fn json_report(out: std::process::Output) -> serde_json::Value {
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let stdout = String::from_utf8(out.stdout).unwrap();
    serde_json::from_str(stdout.lines().last().unwrap_or("")).unwrap()
}

#[test]
fn writes_middlebury_pfm_bottom_row_first_and_reports_json() {
    let dir = tempfile::tempdir().unwrap();
    let (w, h) = (200usize, 120usize);
    // The top half of the scene is a wall at 10 px, the bottom half a nearer one at 20 px.
    let layers = [
        common::Layer {
            region: Box::new(|_, _| true),
            disp: 10,
            seed: 3,
        },
        common::Layer {
            region: Box::new(move |_, y| y >= h / 2),
            disp: 20,
            seed: 4,
        },
    ];
    let (l, r, _) = common::layered_pair(w, h, &layers);
    let (lp, rp) = (dir.path().join("l.png"), dir.path().join("r.png"));
    navcam::imageio::write_gray(&lp, &l).unwrap();
    navcam::imageio::write_gray(&rp, &r).unwrap();
    let (pfm, png) = (dir.path().join("d.pfm"), dir.path().join("d.png"));
    let out = navcam()
        .args(["disparity", "--left"])
        .arg(&lp)
        .arg("--right")
        .arg(&rp)
        .args([
            "--max-disp",
            "32",
            "--repeat",
            "3",
            "--color",
            "jet",
            "--out",
        ])
        .arg(&pfm)
        .arg("--png")
        .arg(&png)
        .output()
        .unwrap();
    let j = json_report(out);
    assert_eq!(j["method"], "sgm");
    assert_eq!(j["width"], 200);
    assert_eq!(j["num_disp"], 32);
    assert_eq!(j["repeat"], 3);
    assert!(j["median_ms"].as_f64().unwrap() > 0.0);
    assert!(j["density"].as_f64().unwrap() > 0.95);

    // Raw bytes: header, then rows from the bottom of the image to the top.
    let bytes = std::fs::read(&pfm).unwrap();
    let header = format!("Pf\n{w} {h}\n-1.0\n");
    assert!(bytes.starts_with(header.as_bytes()));
    let px = |row_from_bottom: usize, x: usize| {
        let i = header.len() + (row_from_bottom * w + x) * 4;
        f32::from_le_bytes(bytes[i..i + 4].try_into().unwrap())
    };
    assert!(
        (px(5, 100) - 20.0).abs() < 0.5,
        "bottom rows come first: {}",
        px(5, 100)
    );
    assert!(
        (px(h - 6, 100) - 10.0).abs() < 0.5,
        "top rows come last: {}",
        px(h - 6, 100)
    );
    // Read back, row 0 is the top.
    let d = navcam::imageio::read_pfm(&pfm).unwrap();
    assert!((d.get(100, 5) - 10.0).abs() < 0.5 && (d.get(100, h - 6) - 20.0).abs() < 0.5);

    // The colour PNG: nearer (bottom) is redder in JET.
    let rgb = navcam::imageio::read_rgb(&png).unwrap();
    assert_eq!(rgb.size(), (w, h));
    let (top, bottom) = (rgb.get(100, 5), rgb.get(100, h - 6));
    assert!(
        bottom[0] > top[0] && top[2] > bottom[2],
        "top {top:?} bottom {bottom:?}"
    );
}

#[test]
fn rectifies_with_a_calibration_and_runs_sad() {
    let dir = tempfile::tempdir().unwrap();
    let pfm = dir.path().join("d.pfm");
    let out = navcam()
        .args(["disparity", "--method", "sad", "--max-disp", "64", "--left"])
        .arg(common::data("stereo-calib/left01.jpg"))
        .arg("--right")
        .arg(common::data("stereo-calib/right01.jpg"))
        .arg("--calib")
        .arg(common::data("stereo-calib/calib_mdrt.yml"))
        .arg("--out")
        .arg(&pfm)
        .output()
        .unwrap();
    let j = json_report(out);
    assert_eq!(j["method"], "sad");
    assert_eq!(
        (j["width"].as_u64(), j["height"].as_u64()),
        (Some(640), Some(480))
    );
    assert_eq!(navcam::imageio::read_pfm(&pfm).unwrap().size(), (640, 480));
}

#[test]
fn bad_input_gives_clear_errors() {
    let dir = tempfile::tempdir().unwrap();
    let pfm = dir.path().join("d.pfm");
    let left = common::data("stereo-calib/left01.jpg");
    let right = common::data("stereo-calib/right01.jpg");
    let run = |extra: &[&std::ffi::OsStr]| {
        let out = navcam()
            .arg("disparity")
            .args(extra)
            .arg("--out")
            .arg(&pfm)
            .output()
            .unwrap();
        assert!(!out.status.success());
        String::from_utf8(out.stderr).unwrap()
    };
    let e = run(&[
        "--left".as_ref(),
        dir.path().join("missing.png").as_os_str(),
        "--right".as_ref(),
        right.as_os_str(),
    ]);
    assert!(e.contains("missing.png"), "{e}");
    let bad = dir.path().join("bad.yml");
    let text = std::fs::read_to_string(common::data("stereo-calib/calib_mdrt.yml")).unwrap();
    std::fs::write(
        &bad,
        text.replace("rows: 3\n   cols: 1", "rows: 2\n   cols: 1"),
    )
    .unwrap();
    let e = run(&[
        "--left".as_ref(),
        left.as_os_str(),
        "--right".as_ref(),
        right.as_os_str(),
        "--calib".as_ref(),
        bad.as_os_str(),
    ]);
    assert!(e.contains("`T`") && e.contains("bad.yml"), "{e}");
    let e = run(&[
        "--left".as_ref(),
        left.as_os_str(),
        "--right".as_ref(),
        right.as_os_str(),
        "--paths".as_ref(),
        "7".as_ref(),
    ]);
    assert!(e.contains("--paths"), "{e}");
}

#[test]
fn free_space_per_heading_on_a_simulated_pair_with_its_rig() {
    // A committed simulator frame with a wall 0.92 m ahead (truth f(theta) in frames.jsonl:
    // 0.92 0.88 0.89 0.92 0.90 0.88 2.00 for -30..30 deg).
    let s = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data/sessions/sim-walk-doorway");
    let dir = tempfile::tempdir().unwrap();
    let (left, right) = (s.join("left/000005.jpg"), s.join("right/000005.jpg"));
    let run = |left: &std::path::Path, right: &std::path::Path, rig: Option<&std::path::Path>| {
        let mut cmd = navcam();
        cmd.args(["disparity", "--left"])
            .arg(left)
            .arg("--right")
            .arg(right)
            .arg("--out")
            .arg(dir.path().join("d.pfm"))
            .arg("--free-space");
        if let Some(rig) = rig {
            cmd.arg("--rig").arg(rig);
        }
        cmd.output().unwrap()
    };
    let j = json_report(run(&left, &right, Some(&s.join("session.toml"))));
    let f = &j["free_space"];
    let get = |k: &str| -> Vec<f64> {
        f[k].as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_f64().unwrap())
            .collect()
    };
    let (free, seen) = (get("free_m"), get("seen_free_m"));
    assert_eq!(
        get("headings_deg"),
        [-30.0, -20.0, -10.0, 0.0, 10.0, 20.0, 30.0]
    );
    // Free space that must be seen never exceeds free space up to a seen obstacle.
    assert!(
        free.iter().zip(&seen).all(|(a, b)| a <= b),
        "{free:?} {seen:?}"
    );
    // The wall ahead: seen, and not placed farther than it is (the known-free distance sums
    // obstacle points over 20 cm, which here stops it 0.24 m short: measured 0.68 m).
    let nearest = f["nearest_obstacle_m"].as_f64().unwrap();
    assert!(
        (0.6..=0.92 + 0.2).contains(&nearest),
        "nearest obstacle {nearest}"
    );
    assert!((seen[3] - 0.92).abs() <= 0.15, "straight ahead {}", seen[3]);
    assert!(!f["floor"]["fallback"].is_null());
    // Enough of this frame is matched: f(theta) is the seen-obstacle distance, and the pair
    // as captured was good enough (no second look at a denoised copy).
    assert_eq!(f["usable"], true);
    assert_eq!(j["denoised"], false);
    assert_eq!(get("f_theta_m"), seen);
    // A blank grey pair matches nothing: not seeing an obstacle there says nothing, so
    // f(theta) falls back on the floor seen free, which is none.
    let grey = dir.path().join("grey.png");
    image::GrayImage::from_pixel(320, 240, image::Luma([128]))
        .save(&grey)
        .unwrap();
    let j = json_report(run(&grey, &grey, None));
    let g = &j["free_space"];
    assert_eq!(g["usable"], false, "{g}");
    assert_eq!(
        g["seen_free_m"],
        serde_json::json!([2.0f64; 7].to_vec()),
        "{g}"
    );
    assert_eq!(
        g["f_theta_m"],
        serde_json::json!([0.0f64; 7].to_vec()),
        "{g}"
    );
    assert_eq!(g["nearest_obstacle_m"], 0.0, "{g}");
    // The same frame with all but its bottom 55 rows painted grey: the floor there still
    // matches, but under a quarter of the pixels do, so the frame is not usable and nothing
    // is reported known free (the floor evidence of so few matches means nothing).
    let cut = |src: &std::path::Path, name: &str| {
        let mut img = image::open(src).unwrap().to_luma8();
        for y in 0..185 {
            for x in 0..img.width() {
                img.put_pixel(x, y, image::Luma([128]));
            }
        }
        let p = dir.path().join(name);
        img.save(&p).unwrap();
        p
    };
    let (cl, cr) = (cut(&left, "cut_l.png"), cut(&right, "cut_r.png"));
    let j = json_report(run(&cl, &cr, Some(&s.join("session.toml"))));
    let c = &j["free_space"];
    let matched = j["matched_fraction"].as_f64().unwrap();
    assert!((0.05..0.25).contains(&matched), "{matched}");
    // Under a quarter matched: the matcher looked again at a denoised copy (a grey band
    // has nothing to gain from it); `--no-denoise` says never.
    assert_eq!(j["denoised"], true);
    let out = navcam()
        .args(["disparity", "--no-denoise", "--left"])
        .arg(&cl)
        .arg("--right")
        .arg(&cr)
        .arg("--out")
        .arg(dir.path().join("d.pfm"))
        .output()
        .unwrap();
    assert_eq!(json_report(out)["denoised"], false);
    assert_eq!(c["usable"], false, "{c}");
    assert_eq!(c["free_m"], serde_json::json!([0.0f64; 7].to_vec()), "{c}");
    assert_eq!(c["nearest_obstacle_m"], 0.0, "{c}");
    // A rig of another size than the images is refused by name.
    let wrong = dir.path().join("rig.toml");
    std::fs::write(
        &wrong,
        "[rig]\nwidth = 640\nheight = 480\nbaseline_m = 0.05\nheight_m = 0.95\npitch_deg = 25.0\n\
         [rig.intrinsics]\nfx = 543.0\nfy = 543.0\ncx = 319.5\ncy = 239.5\n",
    )
    .unwrap();
    let out = run(&left, &right, Some(&wrong));
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("640x480") && err.contains("320x240"), "{err}");
}
