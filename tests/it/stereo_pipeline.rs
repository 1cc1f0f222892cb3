//! The whole stereo stage on rendered scenes: a textured floor, boxes and a far wall ray-cast
//! for both cameras of the rig (tests/common), then matched, the floor fitted, the free distance
//! per heading and the nearest obstacle compared with the scene's geometry.

use crate::stereo_common as common;

use common::{SceneBox, render, true_free};
use navcam::nav::HEADINGS_DEG;
use navcam::rig::Rig;
use navcam::stereo::pipeline::{PipelineConfig, StereoPipeline};

struct Run {
    free: [f32; 7],
    truth: [f32; 7],
    nearest: Option<f32>,
    /// The nearest **seen** obstacle (`nearest_seen_m`).
    seen: Option<f32>,
    iou: f64,
    fit: navcam::stereo::floor::FloorFit,
}

fn run(scene_rig: &Rig, nominal: &Rig, boxes: &[SceneBox], wall_m: f64) -> Run {
    let (l, _, floor_gt) = render(scene_rig, boxes, wall_m, false);
    let (r, _, _) = render(scene_rig, boxes, wall_m, true);
    let mut p = StereoPipeline::new(nominal, PipelineConfig::default()).unwrap();
    let out = p.process(&l, &r).unwrap();
    let (mut inter, mut union) = (0usize, 0usize);
    for (a, b) in out.floor_mask.data().iter().zip(floor_gt.data()) {
        inter += (*a == 255 && *b == 255) as usize;
        union += (*a == 255 || *b == 255) as usize;
    }
    Run {
        free: out.free_space,
        truth: true_free(boxes, wall_m),
        nearest: out.nearest_obstacle_m,
        seen: out.nearest_seen_m,
        iou: inter as f64 / union.max(1) as f64,
        fit: out.floor,
    }
}

fn check_free(r: &Run) {
    for (i, (&f, &t)) in r.free.iter().zip(&r.truth).enumerate() {
        // Never more than 5 cm beyond the truth (safety), at most 15 cm short of it.
        assert!(
            f <= t + 0.05 && f >= t - 0.15,
            "heading {}: stereo {f}, truth {t}; all {:?} vs {:?}",
            HEADINGS_DEG[i],
            r.free,
            r.truth
        );
    }
}

#[test]
fn open_floor_is_free_and_fitted() {
    let rig = Rig::default();
    let r = run(&rig, &rig, &[], 6.0);
    println!(
        "free {:?} truth {:?} iou {:.3} fit h {:.3} pitch {:.2}",
        r.free, r.truth, r.iou, r.fit.height_m, r.fit.pitch_deg
    );
    assert!(!r.fit.fallback);
    assert!(
        (r.fit.height_m - 0.95).abs() < 0.03 && (r.fit.pitch_deg - 25.0).abs() < 1.0,
        "{:?}",
        r.fit
    );
    assert!(r.iou >= 0.9, "floor IoU {}", r.iou);
    check_free(&r);
    assert_eq!(r.nearest, None);
}

#[test]
fn a_box_ahead() {
    let rig = Rig::default();
    let boxes = [SceneBox {
        x: (1.2, 1.6),
        y: (-0.2, 0.2),
        top: 0.35,
        plain: false,
    }];
    let r = run(&rig, &rig, &boxes, 6.0);
    println!(
        "free {:?} truth {:?} nearest {:?} iou {:.3}",
        r.free, r.truth, r.nearest, r.iou
    );
    check_free(&r);
    let n = r.nearest.expect("the box is in the path");
    assert!((1.05..=1.25).contains(&n), "{n}");
    assert!(r.iou >= 0.85, "floor IoU {}", r.iou);
}

#[test]
fn boxes_left_and_right_with_a_real_mount_that_differs_from_the_nominal_one() {
    // The real mount is lower and pitched more than the rig says; the floor fit must find it.
    let nominal = Rig::default();
    let real = Rig {
        height_m: 0.90,
        pitch_deg: 28.0,
        ..nominal.clone()
    };
    let boxes = [
        SceneBox {
            x: (1.0, 1.3),
            y: (0.25, 0.6),
            top: 0.5,
            plain: false,
        },
        SceneBox {
            x: (1.5, 1.8),
            y: (-0.7, -0.3),
            top: 0.3,
            plain: false,
        },
    ];
    let r = run(&real, &nominal, &boxes, 5.0);
    println!(
        "free {:?} truth {:?} fit h {:.3} pitch {:.2}",
        r.free, r.truth, r.fit.height_m, r.fit.pitch_deg
    );
    // Measured: 0.913 m, 28.5 deg (the fit reads the floor slightly high and steep, ~1.5 cm and
    // ~0.5 deg, also on the nominal mount).
    assert!(
        (r.fit.height_m - 0.90).abs() < 0.03 && (r.fit.pitch_deg - 28.0).abs() < 1.0,
        "{:?}",
        r.fit
    );
    check_free(&r);
}

#[test]
fn a_tall_obstacle_inside_the_blind_zone_is_not_missed() {
    let rig = Rig::default();
    // 0.6 m ahead: its foot is below the view (floor visible from ~0.83 m), its top is not.
    let boxes = [SceneBox {
        x: (0.6, 0.9),
        y: (-0.3, 0.3),
        top: 0.8,
        plain: false,
    }];
    let r = run(&rig, &rig, &boxes, 6.0);
    println!(
        "free {:?} truth {:?} nearest {:?}",
        r.free, r.truth, r.nearest
    );
    let n = r.seen.expect("seen");
    assert!((0.45..=0.65).contains(&n), "{n}");
    // Its foot is hidden below the view and might reach nearer (as a slanting wall does): the
    // path is not known free at all.
    assert_eq!(r.nearest, Some(0.0));
    assert_eq!(r.free[3], 0.0);
}

#[test]
fn a_blank_wall_ahead_is_not_free_space() {
    // A wall painted one flat grey 1.3 m ahead, across the whole view: it gives no matches at
    // all, so there is no obstacle to see, only floor that stops being visible at its foot.
    let rig = Rig::default();
    let boxes = [SceneBox {
        x: (1.3, 1.5),
        y: (-3.0, 3.0),
        top: 2.5,
        plain: true,
    }];
    let r = run(&rig, &rig, &boxes, 6.0);
    println!(
        "free {:?} truth {:?} nearest {:?}",
        r.free, r.truth, r.nearest
    );
    for (i, &f) in r.free.iter().enumerate() {
        // The +-30 deg corridors' outer halves lie outside the view (see stereo::freespace).
        let slack = if i == 0 || i == 6 { 0.1 } else { 0.05 };
        assert!(
            f <= r.truth[i] + slack,
            "heading {}: {f} > {}",
            HEADINGS_DEG[i],
            r.truth[i]
        );
    }
    assert!(r.nearest.is_some_and(|n| n <= 1.35), "{:?}", r.nearest);
}

#[test]
fn a_plain_wall_along_the_corridors_edge_ends_what_is_known_free() {
    // A flat grey wall beside the path, from beside the robot to 3 m ahead, 3 cm inside the
    // straight corridor's left edge. Its face gives no matches and its foot and top are lines
    // converging on the vanishing point (no vertical edge to match, as with a wall seen at a
    // grazing angle); the corridor's edge strip still shows nine tenths of its floor. Only
    // the columns where the floor ends under the blank face tell that it is there.
    let rig = Rig::default();
    let boxes = [SceneBox {
        x: (0.0, 3.0),
        y: (0.27, 1.0),
        top: 0.6,
        plain: true,
    }];
    let (l, _, _) = render(&rig, &boxes, 6.0, false);
    let (r, _, _) = render(&rig, &boxes, 6.0, true);
    let truth = true_free(&boxes, 6.0);
    assert_eq!(truth[3], 0.0, "{truth:?}");
    let mut results = Vec::new();
    for rows in [0, PipelineConfig::default().free.floor_end_rows] {
        let mut config = PipelineConfig::default();
        config.free.floor_end_rows = rows;
        let mut p = StereoPipeline::new(&rig, config).unwrap();
        let out = p.process(&l, &r).unwrap();
        println!(
            "floor_end_rows {rows}: free {:?} nearest {:?} truth {truth:?}",
            out.free_space, out.nearest_obstacle_m
        );
        results.push((
            out.free_space[3],
            out.nearest_obstacle_m,
            p.visible_from_m(),
        ));
    }
    // Without the floor-end scan the wall is missed: the corridor looks free far beyond
    // (measured 1.44 m).
    let (f_off, _, _) = results[0];
    assert!(f_off >= 1.3, "without floor ends: {f_off}");
    // With it, what is known free ends where the camera first sees the wall's foot (the wall
    // beside the robot, in the blind zone, is out of view).
    let (f_on, nearest, visible_from) = results[1];
    let limit = visible_from as f32 + 0.05;
    assert!(
        f_on <= limit,
        "straight ahead {f_on}, first visible floor {visible_from}"
    );
    assert!(nearest.is_some_and(|n| n <= limit), "{nearest:?}");
}
