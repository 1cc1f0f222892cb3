//! Self-consistency of the simulator's ground truth on generated worlds: the right image warped
//! by the left disparity reproduces the left image on textured surfaces; labels follow the
//! rule from the free distances; rendering is deterministic by seed.

use navcam::image::Rgb;
use navcam::nav::label_from_free;
use navcam::rig::Rig;
use navcam::sim::dataset::sample_pose;
use navcam::sim::{Appearance, GroundTruth, Renderer, SurfaceClass, World, WorldConfig};
use navcam::source::StereoFrame;
use rand::SeedableRng;

fn cfg() -> WorldConfig {
    WorldConfig {
        floor_res: 256,
        wall_res: 256,
        object_res: 64,
        clutter: 1.0,
    }
}

fn bilinear(img: &Rgb, x: f32, y: f32) -> Option<[f32; 3]> {
    let (w, h) = (img.width() as f32, img.height() as f32);
    if x < 0.0 || y < 0.0 || x > w - 1.001 || y > h - 1.001 {
        return None;
    }
    let (x0, y0) = (x.floor() as usize, y.floor() as usize);
    let (a, b) = (x - x0 as f32, y - y0 as f32);
    let p = |xx: usize, yy: usize| img.get(xx, yy).map(|c| c as f32);
    let (p00, p10, p01, p11) = (p(x0, y0), p(x0 + 1, y0), p(x0, y0 + 1), p(x0 + 1, y0 + 1));
    let mut out = [0.0; 3];
    for k in 0..3 {
        out[k] =
            (p00[k] * (1.0 - a) + p10[k] * a) * (1.0 - b) + (p01[k] * (1.0 - a) + p11[k] * a) * b;
    }
    Some(out)
}

/// Photometric errors of warping `right` onto `left` with disparity `gt + bias` on textured,
/// unoccluded pixels, sorted.
fn warp_errors(f: &StereoFrame, gt: &GroundTruth, bias: f32, dv: f32) -> Vec<f32> {
    let (w, h) = f.left.size();
    let mut errs = Vec::new();
    for v in 2..h - 2 {
        for u in 2..w - 2 {
            let d = gt.disparity.get(u, v);
            if !d.is_finite() {
                continue;
            }
            // Away from depth edges (occlusions and their neighbourhoods).
            let smooth = (-2i32..=2).all(|k| {
                let dn = gt.disparity.get((u as i32 + k) as usize, v);
                (dn - d).abs() < 0.3
            });
            if !smooth {
                continue;
            }
            // Textured: a horizontal gradient a warp error would show.
            let g: f32 = (0..3)
                .map(|c| (f.left.get(u + 1, v)[c] as f32 - f.left.get(u - 1, v)[c] as f32).abs())
                .sum();
            if g < 12.0 {
                continue;
            }
            let Some(r) = bilinear(&f.right, u as f32 - d - bias, v as f32 - dv) else {
                continue;
            };
            let l = f.left.get(u, v);
            let e = (0..3).map(|c| (l[c] as f32 - r[c]).abs()).sum::<f32>() / 3.0;
            errs.push(e);
        }
    }
    errs.sort_by(|a, b| a.total_cmp(b));
    errs
}

fn pct(v: &[f32], p: f32) -> f32 {
    v[((v.len() - 1) as f32 * p) as usize]
}

#[test]
fn warping_right_by_disparity_reproduces_left() {
    let rig = Rig::default();
    let mut r = Renderer::new(&rig);
    let mut f = StereoFrame::default();
    let mut gt = GroundTruth::default();
    let mut checked = 0;
    for seed in [1u64, 2, 3, 4] {
        let world = World::generate_with(seed, &cfg());
        let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(seed);
        for k in 0..3 {
            let pose = sample_pose(&world, &mut rng).0;
            let mut app = Appearance::clean();
            // Half the views with the right eye misaligned vertically by a whole pixel, so
            // that the check needs no vertical interpolation of point-sampled textures.
            app.misalign_px = if k % 2 == 1 { 1.0 } else { 0.0 };
            r.render(&world, &pose, &app, &mut f, &mut gt);
            let good = warp_errors(&f, &gt, 0.0, gt.misalign_px);
            if good.len() < 500 {
                continue;
            }
            let bad = warp_errors(&f, &gt, 1.5, gt.misalign_px);
            let (m, p90) = (pct(&good, 0.5), pct(&good, 0.9));
            // Textures are point-sampled (no anti-aliasing), so sub-pixel interpolation of
            // fine patterns leaves some error.
            assert!(
                m < 2.0 && p90 < 8.0,
                "seed {seed} view {k}: median {m}, p90 {p90}"
            );
            // A disparity off by 1.5 px is clearly worse: the test can tell.
            let mb = pct(&bad, 0.5);
            assert!(mb > 1.5 * m + 2.0, "seed {seed}: {m} vs {mb}");
            // Ignoring the vertical misalignment, when there is one, is worse too.
            if gt.misalign_px > 0.0 {
                let mi = pct(&warp_errors(&f, &gt, 0.0, 0.0), 0.5);
                assert!(mi > m, "seed {seed}: {m} vs {mi}");
            }
            eprintln!("seed {seed} view {k}: median {m:.2} p90 {p90:.2}, off by 1.5 px: {mb:.2}");
            checked += 1;
        }
    }
    assert!(checked >= 6, "only {checked} views had enough texture");
}

#[test]
fn labels_follow_the_rule_and_masks_match_classes() {
    let rig = Rig::ideal(160, 120, 61.0, 0.05, 0.95, 25.0);
    let mut r = Renderer::new(&rig);
    let mut f = StereoFrame::default();
    let mut gt = GroundTruth::default();
    for seed in 10..14u64 {
        let world = World::generate_with(seed, &cfg());
        let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(seed);
        for _ in 0..4 {
            let pose = sample_pose(&world, &mut rng).0;
            let mut app_rng = rand_pcg::Pcg64Mcg::seed_from_u64(seed * 7);
            r.render(
                &world,
                &pose,
                &Appearance::random(&mut app_rng),
                &mut f,
                &mut gt,
            );
            assert_eq!(gt.free, world.free_space(&pose));
            assert_eq!(gt.label, Some(label_from_free(&gt.free)));
            assert_eq!(f.label, gt.label);
            for (m, c) in gt.floor.data().iter().zip(gt.class.data()) {
                assert_eq!(*m == 255, *c == SurfaceClass::Floor as u8);
                assert!(*m == 0 || *m == 255);
            }
            // JPEG'd frames carry their bytes.
            if f.left_encoded.is_empty() {
                assert!(f.right_encoded.is_empty());
            } else {
                assert!(f.left_encoded.starts_with(&[0xFF, 0xD8]));
            }
        }
    }
}

#[test]
fn rendering_is_deterministic_by_seed() {
    let rig = Rig::ideal(96, 72, 61.0, 0.05, 0.95, 25.0);
    let render = |seed: u64| {
        let world = World::generate_with(seed, &cfg());
        let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(seed);
        let pose = sample_pose(&world, &mut rng).0;
        let app = Appearance::random(&mut rng);
        let mut r = Renderer::new(&rig);
        let mut f = StereoFrame::default();
        let mut gt = GroundTruth::default();
        r.render(&world, &pose, &app, &mut f, &mut gt);
        (f.left, f.right, gt.disparity, gt.floor)
    };
    let a = render(5);
    let b = render(5);
    assert_eq!(a.0, b.0);
    assert_eq!(a.1, b.1);
    assert_eq!(a.2.data(), b.2.data());
    assert_eq!(a.3, b.3);
    let c = render(6);
    assert_ne!(a.0, c.0);
}
