//! Calibration against OpenCV on real chessboard pairs (OpenCV's stereo sample, see
//! tests/data/README.md): navcam's stereoRectify and lookup tables agree with OpenCV's, and
//! rectified real pairs put matching chessboard corners on the same rows.
//!
//! Corner method: `reference.json` holds the corners OpenCV found (findChessboardCorners +
//! cornerSubPix) in the *original* images. (1) They are mapped through navcam's rectification
//! (`Rectifier::rectify_point`, the undistortPoints equivalent) and the left/right rows are
//! compared. (2) The committed JPEGs are rectified with navcam's fixed-point remap, each mapped
//! corner is refined in the *rectified* images with a gradient-orthogonality sub-pixel refiner
//! (the principle of OpenCV's cornerSubPix, written here), and the rows are compared again:
//! this checks the remapped pixels, not just the geometry.

use navcam::calib::{Rectifier, RectifyOptions, StereoCalibration};
use navcam::image::Gray;
use navcam::imageio::read_gray;
use serde_json::Value;
use std::path::{Path, PathBuf};

fn data(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data/stereo-calib")
        .join(name)
}

fn reference() -> Value {
    serde_json::from_str(&std::fs::read_to_string(data("reference.json")).unwrap()).unwrap()
}

fn nums(v: &Value) -> Vec<f64> {
    v.as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect()
}

fn assert_close(what: &str, got: &[f64], want: &[f64], abs: f64, rel: f64) {
    assert_eq!(got.len(), want.len(), "{what}");
    for (i, (g, w)) in got.iter().zip(want).enumerate() {
        assert!(
            (g - w).abs() <= abs + rel * w.abs(),
            "{what}[{i}]: navcam {g} vs OpenCV {w}"
        );
    }
}

fn flat<const N: usize>(m: &[[f64; N]]) -> Vec<f64> {
    m.iter().flat_map(|r| r.iter().copied()).collect()
}

fn rectifier(file: &str, alpha: Option<f64>) -> Rectifier {
    let c = StereoCalibration::load(&data(file)).unwrap();
    Rectifier::new(
        &c,
        (640, 480),
        RectifyOptions {
            alpha,
            prefer_file: true,
        },
    )
    .unwrap()
}

#[test]
fn stereo_rectify_matches_opencv() {
    let r = reference();
    for (alpha, key) in [(None, "-1"), (Some(0.0), "0")] {
        let rect = rectifier("calib_mdrt.yml", alpha);
        assert!(!rect.uses_file_rectification());
        let want = &r["rectify"][key];
        let got = rect.rectification();
        assert_close("R1", &flat(&got.r1), &nums(&want["R1"]), 1e-9, 0.0);
        assert_close("R2", &flat(&got.r2), &nums(&want["R2"]), 1e-9, 0.0);
        assert_close("P1", &flat(&got.p1), &nums(&want["P1"]), 1e-6, 1e-9);
        assert_close("P2", &flat(&got.p2), &nums(&want["P2"]), 1e-6, 1e-9);
        assert_close("Q", &flat(&got.q), &nums(&want["Q"]), 1e-6, 1e-9);
    }
    // The full file's own R1..P2 are used as they are.
    let full = rectifier("calib.yml", None);
    assert!(full.uses_file_rectification());
    let want = &r["rectify"]["-1"];
    assert_close(
        "P1",
        &flat(&full.rectification().p1),
        &nums(&want["P1"]),
        1e-9,
        1e-12,
    );
}

#[test]
fn lookup_tables_match_init_undistort_rectify_map() {
    let r = reference();
    let grid = &r["map_grid"];
    let xs: Vec<usize> = nums(&grid["xs"]).iter().map(|&v| v as usize).collect();
    let ys: Vec<usize> = nums(&grid["ys"]).iter().map(|&v| v as usize).collect();
    for file in ["calib.yml", "calib_mdrt.yml"] {
        let rect = rectifier(file, None);
        let (tl, tr) = rect.tables();
        let mut worst = 0.0f64;
        let mut n = 0;
        for (eye, table) in [("left", tl), ("right", tr)] {
            for (j, &y) in ys.iter().enumerate() {
                let mx = nums(&grid[eye]["x"][j]);
                let my = nums(&grid[eye]["y"][j]);
                for (i, &x) in xs.iter().enumerate() {
                    let (sx, sy) = table
                        .source_of(x, y)
                        .unwrap_or_else(|| panic!("{eye} ({x},{y}) has no source"));
                    let e = (sx - mx[i]).abs().max((sy - my[i]).abs());
                    worst = worst.max(e);
                    n += 1;
                }
            }
        }
        println!("{file}: {n} grid points, worst map difference {worst:.4} px");
        assert!(
            worst <= 0.1,
            "{file}: maps differ from OpenCV by {worst} px"
        );
    }
}

fn percentile(v: &mut [f64], p: f64) -> f64 {
    v.sort_by(|a, b| a.total_cmp(b));
    v[((v.len() - 1) as f64 * p).round() as usize]
}

#[test]
fn mapped_corners_share_rows() {
    let r = reference();
    let rect = rectifier("calib_mdrt.yml", None);
    let mut dys = Vec::new();
    let mut vs_opencv = 0.0f64;
    for pair in r["corners"].as_array().unwrap() {
        let l = pair["left_corners"].as_array().unwrap();
        let rr = pair["right_corners"].as_array().unwrap();
        let lo = pair["left_rectified"].as_array().unwrap();
        let ro = pair["right_rectified"].as_array().unwrap();
        assert_eq!(l.len(), 54);
        for i in 0..l.len() {
            let (a, b) = (nums(&l[i]), nums(&rr[i]));
            let (xl, yl) = rect.rectify_point(false, a[0], a[1]);
            let (xr, yr) = rect.rectify_point(true, b[0], b[1]);
            assert!(xl > xr, "disparity must be positive: {xl} vs {xr}");
            let (ol, or) = (nums(&lo[i]), nums(&ro[i]));
            vs_opencv = vs_opencv
                .max((xl - ol[0]).abs().max((yl - ol[1]).abs()))
                .max((xr - or[0]).abs().max((yr - or[1]).abs()));
            dys.push((yl - yr).abs());
        }
    }
    let n = dys.len();
    let over = dys.iter().filter(|&&d| d > 0.5).count();
    let (p50, p95, max) = (
        percentile(&mut dys, 0.5),
        percentile(&mut dys, 0.95),
        percentile(&mut dys, 1.0),
    );
    println!(
        "{n} corners: |dy| median {p50:.3} px, p95 {p95:.3} px, max {max:.3} px, {over} over 0.5 px; \
         navcam vs OpenCV undistortPoints: worst {vs_opencv:.5} px"
    );
    // navcam's mapping is OpenCV's, point by point.
    assert!(vs_opencv <= 0.01, "{vs_opencv}");
    // Rows agree to well under half a pixel. A few corners (1-2 %) are off by more with
    // OpenCV's rectification too: detection and calibration residuals (stereo RMS 0.44 px),
    // e.g. corner 45 of pair 05 at 3.8 px; hence percentiles, not the maximum.
    assert!(p50 <= 0.25 && p95 <= 0.5, "median {p50}, p95 {p95}");
    // Without rectification the same corners are far off the same rows: the check has teeth.
    let mut raw = Vec::new();
    for pair in r["corners"].as_array().unwrap() {
        for (a, b) in pair["left_corners"]
            .as_array()
            .unwrap()
            .iter()
            .zip(pair["right_corners"].as_array().unwrap())
        {
            raw.push((nums(a)[1] - nums(b)[1]).abs());
        }
    }
    let raw95 = percentile(&mut raw, 0.95);
    assert!(raw95 > 2.0, "{raw95}");
}

/// Refines a corner near `(x, y)` in `img`: the corner `q` is where every image gradient in the
/// window is orthogonal to the vector from `q` to its pixel (Gaussian-weighted least squares,
/// iterated). Returns `None` if the system is degenerate or the refinement runs away.
fn refine_corner(img: &Gray, x: f64, y: f64) -> Option<(f64, f64)> {
    const HALF: i32 = 5;
    let sample = |fx: f64, fy: f64| -> f64 {
        let (x0, y0) = (fx.floor(), fy.floor());
        let (ax, ay) = (fx - x0, fy - y0);
        let g = |xx: f64, yy: f64| img.get(xx as usize, yy as usize) as f64;
        g(x0, y0) * (1.0 - ax) * (1.0 - ay)
            + g(x0 + 1.0, y0) * ax * (1.0 - ay)
            + g(x0, y0 + 1.0) * (1.0 - ax) * ay
            + g(x0 + 1.0, y0 + 1.0) * ax * ay
    };
    let (mut qx, mut qy) = (x, y);
    let margin = (HALF + 3) as f64;
    for _ in 0..20 {
        if qx < margin
            || qy < margin
            || qx > img.width() as f64 - margin
            || qy > img.height() as f64 - margin
        {
            return None;
        }
        let (mut a, mut b, mut c, mut bx, mut by) = (0.0, 0.0, 0.0, 0.0, 0.0);
        for j in -HALF..=HALF {
            for i in -HALF..=HALF {
                // A dead zone at the centre, where gradients are ill-defined (as cornerSubPix).
                if i.abs() <= 1 && j.abs() <= 1 {
                    continue;
                }
                let (px, py) = (qx + i as f64, qy + j as f64);
                let gx = (sample(px + 1.0, py) - sample(px - 1.0, py)) * 0.5;
                let gy = (sample(px, py + 1.0) - sample(px, py - 1.0)) * 0.5;
                let w = (-((i * i + j * j) as f64) / (2.0 * 9.0)).exp();
                let (gxx, gxy, gyy) = (gx * gx * w, gx * gy * w, gy * gy * w);
                a += gxx;
                b += gxy;
                c += gyy;
                bx += gxx * px + gxy * py;
                by += gxy * px + gyy * py;
            }
        }
        let det = a * c - b * b;
        if det.abs() < 1e-9 {
            return None;
        }
        let nx = (c * bx - b * by) / det;
        let ny = (a * by - b * bx) / det;
        let step = ((nx - qx).powi(2) + (ny - qy).powi(2)).sqrt();
        (qx, qy) = (nx, ny);
        if step < 1e-3 {
            break;
        }
    }
    (((qx - x).powi(2) + (qy - y).powi(2)).sqrt() < 3.0).then_some((qx, qy))
}

#[test]
fn rectified_real_pairs_have_corners_on_the_same_rows() {
    let r = reference();
    let rect = rectifier("calib_mdrt.yml", None);
    let (mut rl, mut rr) = (Gray::default(), Gray::default());
    let mut dys = Vec::new();
    let mut moved = Vec::new();
    for pair in r["corners"].as_array().unwrap() {
        let path = data(pair["left"].as_str().unwrap());
        if !path.exists() {
            continue; // only a few pairs' images are committed
        }
        let left = read_gray(&path).unwrap();
        let right = read_gray(&data(pair["right"].as_str().unwrap())).unwrap();
        rect.rectify(&left, &right, &mut rl, &mut rr).unwrap();
        for (a, b) in pair["left_corners"]
            .as_array()
            .unwrap()
            .iter()
            .zip(pair["right_corners"].as_array().unwrap())
        {
            let (a, b) = (nums(a), nums(b));
            let ml = rect.rectify_point(false, a[0], a[1]);
            let mr = rect.rectify_point(true, b[0], b[1]);
            let (Some(cl), Some(cr)) = (
                refine_corner(&rl, ml.0, ml.1),
                refine_corner(&rr, mr.0, mr.1),
            ) else {
                continue;
            };
            moved.push((cl.1 - ml.1).abs());
            moved.push((cr.1 - mr.1).abs());
            dys.push((cl.1 - cr.1).abs());
        }
    }
    let n = dys.len();
    let (p50, p95) = (percentile(&mut dys, 0.5), percentile(&mut dys, 0.95));
    let moved50 = percentile(&mut moved, 0.5);
    println!(
        "{n} corners refined in navcam-rectified images: |dy| median {p50:.3} px, p95 {p95:.3} px; \
         refined vs mapped row: median {moved50:.3} px"
    );
    assert!(n >= 150, "only {n} of 162 corners could be refined");
    // The remapped pixels put the corners where the geometry says ...
    assert!(moved50 <= 0.1, "{moved50}");
    // ... and on the same rows in both eyes.
    assert!(p50 <= 0.25 && p95 <= 0.5, "median {p50}, p95 {p95}");
}
