//! The matchers on real and synthetic data: accuracy on the Middlebury motorcycle and aloe pairs, known
//! disparity on warped synthetic pairs (a slanted floor, a box in front of a wall), every SIMD
//! backend equal to the scalar reference, threaded results close to single-threaded ones,
//! uniform views (a covered lens, a flat pair) matching nothing, and the second look at a
//! denoised copy of a faint, noisy pair.

use crate::stereo_common as common;

use navcam::image::FloatMap;
use navcam::stereo::eval::{Scores, score};
use navcam::stereo::sgm::{Paths, SgmMatcher, SgmParams};
use navcam::stereo::simd::Backend;
use navcam::stereo::{MatcherConfig, Method, StereoMatcher};

fn run(config: MatcherConfig, l: &navcam::image::Gray, r: &navcam::image::Gray) -> (FloatMap, f64) {
    let mut m = StereoMatcher::new(l.width(), l.height(), config).unwrap();
    let mut out = FloatMap::default();
    m.compute(l, r, &mut out).unwrap();
    let matched = m.matched_pixels() as f64 / (l.width() * l.height()) as f64;
    (out, matched)
}

/// The default SGM (64 disparities, one thread) on a committed Middlebury pair: its scores
/// at bad-2.0 and its matched share, printed.
fn sgm_on_middlebury(scene: &str) -> (Scores, f64) {
    let (l, r, gt) = common::middlebury(scene);
    let (d, matched) = run(MatcherConfig::new(Method::Sgm, 64, 1), &l, &r);
    let s = score(&d, &gt, 2.0);
    println!(
        "SGM {scene}: bad-2.0 {:.2} %, density {:.1} %, matched {:.1} %",
        s.bad * 100.0,
        s.density * 100.0,
        matched * 100.0
    );
    (s, matched)
}

#[test]
fn sgm_on_middlebury_motorcycle() {
    let (l, r, gt) = common::motorcycle();
    let (s, matched) = sgm_on_middlebury("motorcycle");
    // Measured 7.51 % with the 9x7 checkerboard census, P2 20 at intensity edges and the hole
    // filler's grey threshold 32 (stop 21: 9.34 %; OpenCV's SGBM: about 18 %); the issue's
    // target is 12 %.
    assert!(s.bad <= 0.085, "bad-2.0 {}", s.bad);
    assert!(s.density >= 0.99);
    assert!(matched >= 0.8, "{matched}");
    // Without hole filling the matched pixels alone are mostly right.
    let mut c = MatcherConfig::new(Method::Sgm, 64, 1);
    c.fill = false;
    let (raw, _) = run(c, &l, &r);
    let sr = score(&raw, &gt, 2.0);
    let wrong_among_matched = sr.bad - (1.0 - sr.density);
    assert!(wrong_among_matched <= 0.06, "{sr:?}");
}

/// A second real pair, not used to choose the matcher's settings until stop 22 (Middlebury 2006
/// "Aloe" at quarter size, 320x277, disparities 10.8-52.8 px; `tests/data/README.md`). Stop 22
/// scored it first with the settings chosen on the motorcycle: 11.64 % bad-2.0; then the hole
/// filler's grey-level threshold (16 -> 32) and P2 at intensity edges (80 -> 20) were set on
/// both pairs: 7.63 %. OpenCV's SGBM with the motorcycle's settings: 33.1 %, density 71.6 %
/// (`cargo bench --bench stereo`).
#[test]
fn sgm_on_middlebury_aloe() {
    let (l, r, gt) = common::aloe();
    let (s, matched) = sgm_on_middlebury("aloe");
    assert!(s.bad <= 0.09, "bad-2.0 {}", s.bad);
    // The lower P2 at intensity edges is what keeps the leaves' outlines: one P2 everywhere
    // (measured 11.26 %) smooths the background across them.
    let mut flat = MatcherConfig::new(Method::Sgm, 64, 1);
    flat.sgm.p2_edge = flat.sgm.p2;
    let sf = score(&run(flat, &l, &r).0, &gt, 2.0);
    assert!(
        sf.bad > s.bad + 0.02,
        "one P2 {sf:?} against edge-aware {s:?}"
    );
    assert!(s.density >= 0.99);
    assert!(matched >= 0.8, "{matched}");
    let (sad, _) = run(MatcherConfig::new(Method::Sad, 64, 1), &l, &r);
    let ss = score(&sad, &gt, 2.0);
    assert!(ss.bad > 2.0 * s.bad, "SAD {ss:?} against SGM {s:?}");
}

#[test]
fn sad_baseline_on_middlebury_is_worse_than_sgm() {
    let (l, r, gt) = common::motorcycle();
    let (d, _) = run(MatcherConfig::new(Method::Sad, 64, 1), &l, &r);
    let s = score(&d, &gt, 2.0);
    println!(
        "SAD motorcycle: bad-2.0 {:.2} %, density {:.1} %",
        s.bad * 100.0,
        s.density * 100.0
    );
    assert!(s.bad > 0.15 && s.bad < 0.6, "{s:?}");
}

#[test]
fn slanted_floor_has_its_known_disparity() {
    // A floor-like surface: disparity grows linearly from 4 px (top) to 28 px (bottom).
    let (w, h) = (320, 240);
    let truth = |_x: usize, y: usize| 4.0 + 24.0 * y as f32 / (h - 1) as f32;
    let (l, r, gt) = common::warped_pair(w, h, 11, truth);
    for method in [Method::Sgm, Method::Sad] {
        let (d, _) = run(MatcherConfig::new(method, 32, 1), &l, &r);
        let (mut n, mut good, mut err) = (0, 0, 0.0f64);
        for y in 8..h - 8 {
            for x in 40..w - 8 {
                let (v, g) = (d.get(x, y), gt.get(x, y));
                n += 1;
                if (v - g).abs() <= 0.5 {
                    good += 1;
                }
                if v.is_finite() {
                    err += (v - g).abs() as f64;
                }
            }
        }
        let frac = good as f64 / n as f64;
        println!(
            "{method:?} slanted floor: {:.1} % within 0.5 px, mean error {:.3} px",
            frac * 100.0,
            err / n as f64
        );
        let want = if method == Method::Sgm { 0.95 } else { 0.85 };
        assert!(frac >= want, "{method:?}: {frac}");
        if method == Method::Sgm {
            assert!(err / (n as f64) <= 0.2);
        }
    }
}

/// Where the box of [`wall_and_box`] is in the left image.
fn in_box(x: usize, y: usize) -> bool {
    (120..220).contains(&x) && (70..170).contains(&y)
}

/// A 320x240 pair: a fronto-parallel wall at 9 px and, in front of it, a box at `box_disp` px
/// ([`in_box`]); textures from `seed` and `seed + 1`.
fn wall_and_box(
    box_disp: usize,
    seed: u64,
) -> (navcam::image::Gray, navcam::image::Gray, FloatMap) {
    let layers = [
        common::Layer {
            region: Box::new(|_, _| true),
            disp: 9,
            seed,
        },
        common::Layer {
            region: Box::new(in_box),
            disp: box_disp,
            seed: seed + 1,
        },
    ];
    common::layered_pair(320, 240, &layers)
}

#[test]
fn box_in_front_of_a_wall() {
    // A fronto-parallel wall at 9 px and a box at 25 px.
    let (w, h) = (320, 240);
    let (l, r, gt) = wall_and_box(25, 5);
    let (d, _) = run(MatcherConfig::new(Method::Sgm, 48, 1), &l, &r);
    let (mut nb, mut gb, mut nw, mut gw) = (0, 0, 0, 0);
    for y in 4..h - 4 {
        for x in 40..w - 4 {
            // Skip 6 px around the box's outline (occlusions and the matcher's window).
            let near_edge = (114..226).contains(&x)
                && (64..176).contains(&y)
                && !((126..214).contains(&x) && (76..164).contains(&y));
            if near_edge {
                continue;
            }
            let ok = (d.get(x, y) - gt.get(x, y)).abs() <= 1.0;
            if in_box(x, y) {
                nb += 1;
                gb += ok as usize;
            } else {
                nw += 1;
                gw += ok as usize;
            }
        }
    }
    let (fb, fw) = (gb as f64 / nb as f64, gw as f64 / nw as f64);
    println!(
        "box {:.1} %, wall {:.1} % within 1 px",
        fb * 100.0,
        fw * 100.0
    );
    assert!(fb >= 0.97 && fw >= 0.97, "box {fb}, wall {fw}");
}

fn sgm_raw(
    l: &navcam::image::Gray,
    r: &navcam::image::Gray,
    params: SgmParams,
) -> (Vec<u32>, Vec<u8>) {
    let mut m = SgmMatcher::new(l.width(), l.height(), params).unwrap();
    let mut out = FloatMap::default();
    m.compute(l, r, &mut out).unwrap();
    (
        out.data().iter().map(|v| v.to_bits()).collect(),
        m.invalid_kinds().to_vec(),
    )
}

#[test]
fn every_simd_backend_equals_the_scalar_reference() {
    let (l, r, _) = common::motorcycle();
    let (l, r) = (
        common::crop(&l, 200, 150, 240, 120),
        common::crop(&r, 200, 150, 240, 120),
    );
    let backends = Backend::available();
    println!("backends: {backends:?}");
    assert!(backends.len() >= 2, "no SIMD backend on this CPU");
    for paths in [Paths::Five, Paths::Eight] {
        for num_disp in [64, 96] {
            let base = SgmParams {
                num_disp,
                paths,
                backend: Some(Backend::Scalar),
                ..SgmParams::default()
            };
            let reference = sgm_raw(&l, &r, base.clone());
            let valid = reference.1.iter().filter(|&&k| k == 0).count();
            assert!(
                valid > l.width() * l.height() / 2,
                "reference is mostly invalid"
            );
            for &b in &backends[1..] {
                let got = sgm_raw(
                    &l,
                    &r,
                    SgmParams {
                        backend: Some(b),
                        ..base.clone()
                    },
                );
                assert!(
                    got == reference,
                    "{b:?} differs from scalar ({paths:?}, {num_disp})"
                );
            }
        }
    }
}

#[test]
fn threads_agree_with_a_single_thread() {
    let (l, r, gt) = common::motorcycle();
    for paths in [Paths::Five, Paths::Eight] {
        let mut c1 = MatcherConfig::new(Method::Sgm, 64, 1);
        c1.sgm.paths = paths;
        let mut c4 = c1.clone();
        c4.sgm.threads = 4;
        let (d1, _) = run(c1, &l, &r);
        let (d4, _) = run(c4, &l, &r);
        let same = d1
            .data()
            .iter()
            .zip(d4.data())
            .filter(|(a, b)| {
                a == b || (a.is_finite() && b.is_finite() && (**a - **b).abs() <= 0.25)
            })
            .count();
        let frac = same as f64 / d1.data().len() as f64;
        let (s1, s4) = (score(&d1, &gt, 2.0), score(&d4, &gt, 2.0));
        println!(
            "{paths:?}: {:.2} % of pixels agree; bad-2.0 {:.2} % vs {:.2} %",
            frac * 100.0,
            s1.bad * 100.0,
            s4.bad * 100.0
        );
        assert!(frac >= 0.97, "{frac}");
        assert!((s1.bad - s4.bad).abs() <= 0.005);
    }
}

#[test]
fn bad_sizes_and_parameters_are_errors() {
    let g = navcam::image::Gray::new(64, 48);
    let mut m = StereoMatcher::new(64, 48, MatcherConfig::default()).unwrap();
    let mut out = FloatMap::default();
    let e = m
        .compute(&g, &navcam::image::Gray::new(63, 48), &mut out)
        .unwrap_err();
    assert!(e.to_string().contains("right image is 63x48"), "{e}");
    let mut c = MatcherConfig::default();
    c.sgm.p1 = 200;
    assert!(StereoMatcher::new(64, 48, c).is_err());
    let d = MatcherConfig::default().sgm;
    for p2_edge in [d.p1 - 1, d.p2 + 1] {
        let mut c = MatcherConfig::default();
        c.sgm.p2_edge = p2_edge;
        let e = StereoMatcher::new(64, 48, c)
            .err()
            .expect("a bad P2 at edges");
        assert!(e.to_string().contains("P2 at edges"), "{e}");
    }
    let mut c = MatcherConfig::new(Method::Sad, 64, 1);
    c.sad.window = 4;
    assert!(StereoMatcher::new(64, 48, c).is_err());
    assert!(StereoMatcher::new(1, 48, MatcherConfig::default()).is_err());
}

#[test]
fn sgm_searches_only_the_disparities_asked_for() {
    // A wall at 9 px and a box at 40 px; 36 disparities asked for (the matcher's vectors hold
    // 64): the box lies beyond the range and must not be matched at its true disparity.
    let (w, h) = (320, 240);
    let (l, r, gt) = wall_and_box(40, 7);
    for (asked, box_matched) in [(36, false), (48, true)] {
        let mut config = MatcherConfig::new(Method::Sgm, asked, 1);
        config.fill = false;
        config.speckle_size = 0;
        let (d, _) = run(config, &l, &r);
        let mut max = f32::NEG_INFINITY;
        let (mut nbox, mut okbox, mut nwall, mut okwall) = (0, 0, 0, 0);
        for y in 4..h - 4 {
            for x in 60..w - 4 {
                let v = d.get(x, y);
                if v.is_finite() {
                    max = max.max(v);
                }
                let ok = (v - gt.get(x, y)).abs() <= 1.0;
                if (126..214).contains(&x) && (76..164).contains(&y) {
                    nbox += 1;
                    okbox += ok as usize;
                } else if !((100..240).contains(&x) && (50..190).contains(&y)) {
                    nwall += 1;
                    okwall += ok as usize;
                }
            }
        }
        let (fb, fw) = (okbox as f64 / nbox as f64, okwall as f64 / nwall as f64);
        println!("asked {asked}: max disparity {max}, box {fb:.3}, wall {fw:.3}");
        assert!(
            max < asked as f32,
            "asked {asked}, got a disparity of {max}"
        );
        assert!(fw >= 0.97, "asked {asked}: wall matched {fw}");
        if box_matched {
            assert!(fb >= 0.97, "asked {asked}: box matched {fb}");
        } else {
            assert!(fb == 0.0, "asked {asked}: box at 40 px matched {fb}");
        }
    }
}

#[test]
fn a_uniform_view_matches_nothing() {
    // A textured left view with the right lens covered (uniform black), and a pair that is
    // one flat grey: every disparity costs the same, so nothing can be matched. Before, the
    // paths' start at the left border made d = 0 win everywhere: half the pixels of the
    // covered-lens pair and all of the grey pair counted as matched.
    let (l, r, _) = wall_and_box(20, 3);
    let (w, h) = (l.width(), l.height());
    let black = navcam::image::Gray::filled(w, h, 2);
    let grey = navcam::image::Gray::filled(w, h, 128);
    for (name, a, b) in [("right covered", &l, &black), ("flat grey", &grey, &grey)] {
        let (d, matched) = run(MatcherConfig::new(Method::Sgm, 64, 1), a, b);
        println!("{name}: matched {matched:.4}");
        assert_eq!(matched, 0.0, "{name}");
        // Nothing to fill the holes from either.
        let valid = d.data().iter().filter(|v| v.is_finite()).count();
        assert_eq!(valid, 0, "{name}: {valid} valid pixels");
    }
    // The textured pair itself still matches.
    let (_, matched) = run(MatcherConfig::new(Method::Sgm, 64, 1), &l, &r);
    assert!(matched >= 0.9, "textured pair matched {matched}");
    // The SAD baseline: equal costs are a tie, not a unique match.
    let mut sad = MatcherConfig::new(Method::Sad, 64, 1);
    sad.fill = false;
    let (_, matched) = run(sad.clone(), &grey, &grey);
    // Before: 1.0. Measured 0.019: columns 0-5, whose costs beyond the image's edge differ.
    assert!(
        matched < 0.03,
        "SAD on the flat grey pair matched {matched}"
    );
    let (_, matched) = run(sad, &l, &r);
    assert!(matched >= 0.5, "SAD on the textured pair matched {matched}");
}

/// A pair whose texture varies by a few grey levels under sensor noise of the same size (a
/// plain carpet on a webcam): `contrast` scales the texture about mid-grey, then each image
/// gets its own uniform noise of +-`noise` levels. Constant disparity 12.
fn faint_noisy_pair(
    contrast: f32,
    noise: f32,
    seed: u64,
) -> (navcam::image::Gray, navcam::image::Gray) {
    let (l, r, _) = common::warped_pair(320, 240, seed, |_, _| 12.0);
    let mut s = seed.wrapping_mul(0x2545_f491_4f6c_dd1d) | 1;
    let mut noisy = |img: &navcam::image::Gray| {
        let mut out = img.clone();
        for v in out.data_mut() {
            s ^= s << 13;
            s ^= s >> 7;
            s ^= s << 17;
            let u = (s >> 40) as f32 / (1u64 << 24) as f32 * 2.0 - 1.0;
            *v = (128.0 + (*v as f32 - 128.0) * contrast + u * noise)
                .round()
                .clamp(0.0, 255.0) as u8;
        }
        out
    };
    (noisy(&l), noisy(&r))
}

/// Share of the pixels (away from the left border) matched within 2 px of the true 12 (bad-2.0).
fn right_share(d: &FloatMap) -> f64 {
    let (w, h) = d.size();
    let (mut n, mut ok) = (0, 0);
    for y in 0..h {
        for x in 16..w {
            n += 1;
            ok += ((d.get(x, y) - 12.0).abs() <= 2.0) as usize;
        }
    }
    ok as f64 / n as f64
}

#[test]
fn a_faint_noisy_pair_gets_a_second_look_at_a_denoised_copy() {
    let (l, r) = faint_noisy_pair(0.08, 8.0, 5);
    let mut once = MatcherConfig::new(Method::Sgm, 64, 1);
    once.denoise_below = 0.0;
    once.fill = false;
    let mut twice = once.clone();
    twice.denoise_below = MatcherConfig::default().denoise_below;
    let (d1, m1) = run(once, &l, &r);
    let mut m = StereoMatcher::new(320, 240, twice.clone()).unwrap();
    let mut d2 = FloatMap::default();
    m.compute(&l, &r, &mut d2).unwrap();
    let m2 = m.matched_pixels() as f64 / (320.0 * 240.0);
    let (ok1, ok2) = (right_share(&d1), right_share(&d2));
    println!(
        "faint noisy pair: once matched {m1:.3} right {ok1:.3}; second look matched {m2:.3} right {ok2:.3}"
    );
    assert!(
        m1 < twice.denoise_below as f64,
        "the pair should be hard: {m1}"
    );
    assert!(m.denoised(), "no second look at {m1:.3} matched");
    assert!(
        m2 > m1 + 0.2 && ok2 > ok1 + 0.2,
        "second look: {m2:.3} / {ok2:.3} against {m1:.3} / {ok1:.3}"
    );
    // What it matched is mostly right.
    assert!(ok2 >= 0.9 * m2, "matched {m2:.3}, right {ok2:.3}");

    // A clean pair matches well the first time: no second look, the same result as without.
    let (l, r, _) = common::warped_pair(320, 240, 9, |_, _| 12.0);
    let mut m = StereoMatcher::new(320, 240, twice).unwrap();
    m.compute(&l, &r, &mut d2).unwrap();
    assert!(!m.denoised());
    let (d1, _) = run(
        {
            let mut c = MatcherConfig::new(Method::Sgm, 64, 1);
            c.fill = false;
            c.denoise_below = 0.0;
            c
        },
        &l,
        &r,
    );
    assert_eq!(d1.data(), d2.data());
}

#[test]
fn the_second_look_is_checked_and_can_be_turned_off() {
    for bad in [-0.1, 1.5, f32::NAN] {
        let c = MatcherConfig {
            denoise_below: bad,
            ..Default::default()
        };
        let e = StereoMatcher::new(64, 48, c).err().expect("a bad share");
        assert!(e.to_string().contains("denoise_below"), "{e}");
    }
    // Off: a flat pair (nothing matches) is not looked at twice.
    let g = navcam::image::Gray::filled(64, 48, 128);
    let c = MatcherConfig {
        denoise_below: 0.0,
        ..Default::default()
    };
    let mut m = StereoMatcher::new(64, 48, c).unwrap();
    let mut out = FloatMap::default();
    m.compute(&g, &g, &mut out).unwrap();
    assert!(!m.denoised());
    let mut m = StereoMatcher::new(64, 48, MatcherConfig::default()).unwrap();
    m.compute(&g, &g, &mut out).unwrap();
    assert!(m.denoised());
}
