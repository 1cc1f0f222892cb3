//! Stereo pseudo-labels (`navcam::dataset::pseudo`, `navcam dataset pseudo-label`) scored
//! against ground truth: on a rendered, well-textured scene (floor, boxes, a wall) and on a
//! committed simulator session with camera effects (JPEG, noise, blur, vertical misalignment).

use crate::stereo_common as common;
// How to start the binary (through `NAVCAM_BIN_RUNNER` under qemu).
use crate::common::navcam;

use navcam::dataset::pseudo::{FLOOR, OTHER, PseudoLabeler, PseudoParams, TruthCounts, UNKNOWN};
use navcam::image::{Gray, Rgb, gray_to_rgb};
use navcam::rig::Rig;
use std::path::Path;

fn rgb(g: &Gray) -> Rgb {
    let mut out = Rgb::default();
    gray_to_rgb(g, &mut out);
    out
}

#[test]
fn textured_scene_labels_are_precise_and_the_boxes_are_not_floor() {
    let rig = Rig::default();
    let boxes = [
        common::SceneBox {
            x: (1.3, 1.7),
            y: (-0.5, -0.1),
            top: 0.4,
            plain: false,
        },
        common::SceneBox {
            x: (1.6, 1.9),
            y: (0.3, 0.6),
            top: 0.25,
            plain: false,
        },
    ];
    let (l, _, truth) = common::render(&rig, &boxes, 4.0, false);
    let (r, _, _) = common::render(&rig, &boxes, 4.0, true);
    let mut lab = PseudoLabeler::new(&rig, None, PseudoParams::default()).unwrap();
    let mut out = Gray::default();
    let f = lab.label(&rgb(&l), &rgb(&r), &mut out).unwrap();
    assert!(f.skipped.is_none(), "{f:?}");
    assert_eq!(out.size(), (320, 240));
    assert!(
        out.data()
            .iter()
            .all(|&v| v == FLOOR || v == OTHER || v == UNKNOWN)
    );
    // The plane found is near the rig's (the scene is rendered with it); the photometric
    // search has a bias of up to a degree of pitch along the height-pitch valley (see the module doc).
    assert!(
        (f.plane.pitch_deg - rig.pitch_deg).abs() <= 1.01,
        "{:?}",
        f.plane
    );
    let c = TruthCounts::of(&out, &truth);
    assert!(c.floor_precision() >= 0.99, "{c:?}");
    assert!(c.other_precision() >= 0.99, "{c:?}");
    assert!(c.floor_recall() >= 0.2, "{c:?}");
    assert!(c.other > 2000, "{c:?}");
    // Nothing on the boxes' faces is floor: the first box's front face around its middle.
    let (u, v, _) = rig.project([1.3, -0.3, 0.2]).unwrap();
    let (u, v) = (u.round() as usize, v.round() as usize);
    assert_eq!(truth.get(u, v), 0);
    assert_ne!(out.get(u, v), FLOOR);
}

#[test]
fn params_are_set_by_name_and_bad_ones_are_refused() {
    let mut p = PseudoParams::default();
    p.set("min_texture", "2.5").unwrap();
    assert_eq!(p.min_texture, 2.5);
    p.set("fill_gaps", "false").unwrap();
    assert!(!p.fill_gaps);
    assert!(p.set("min_texture", "-1").is_err());
    assert!(p.set("scale", "3").is_err());
    assert!(p.set("no_such_threshold", "1").is_err());
    let rig = Rig::default();
    let bad = PseudoParams {
        max_opposite: 1.5,
        ..PseudoParams::default()
    };
    assert!(PseudoLabeler::new(&rig, None, bad).is_err());
    let mut lab = PseudoLabeler::new(&rig, None, PseudoParams::default()).unwrap();
    let small = Rgb::new(160, 120);
    assert!(lab.label(&small, &small, &mut Gray::default()).is_err());
}

#[test]
fn cli_pseudo_labels_a_committed_session_and_its_labels_are_scored() {
    let session = common::data("sessions/sim-walk-furnished");
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("pseudo");
    let o = navcam()
        .args(["dataset", "pseudo-label", "--session"])
        .arg(&session)
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let s: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let pairs = s["pairs"].as_u64().unwrap();
    let labelled = s["labelled"].as_u64().unwrap();
    assert_eq!(pairs, 14);
    assert_eq!(labelled + s["skipped"].as_u64().unwrap(), pairs);
    assert!(labelled >= 7, "{s}");
    // Pooled over the labelled pairs against the session's ground-truth floor masks.
    let t = &s["truth"];
    assert!(t["precision"].as_f64().unwrap() >= 0.93, "{t}");
    assert!(t["coverage"].as_f64().unwrap() >= 0.004, "{t}");
    // The manifest names every pair; labelled ones have their files, at the image's size.
    let manifest = std::fs::read_to_string(out.join("manifest.jsonl")).unwrap();
    let recs: Vec<serde_json::Value> = manifest
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(recs.len() as u64, pairs);
    for r in recs.iter().filter(|r| r["skipped"].is_null()) {
        let label = navcam::imageio::read_gray(&out.join(r["label"].as_str().unwrap())).unwrap();
        assert_eq!(label.size(), (320, 240));
        assert!(label.data().iter().all(|&v| v == 0 || v == 128 || v == 255));
        assert!(Path::new(&out.join(r["left"].as_str().unwrap())).exists());
        assert!(r["plane"]["height_m"].as_f64().unwrap() > 0.8);
    }
    assert!(out.join("summary.json").exists());
}
