//! Shared helpers of the stereo integration tests (and `benches/stereo.rs`): test data paths,
//! synthetic stereo pairs with known disparity (a random texture warped by a disparity field,
//! layered fronto-parallel surfaces) and a ray-caster for floor-and-boxes scenes seen by a rig.
#![allow(dead_code)]

use navcam::image::{FloatMap, Gray};
use std::path::{Path, PathBuf};

pub fn data(rel: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data")
        .join(rel)
}

/// The files of a committed Middlebury pair `tests/data/middlebury-SCENE/`: left, right and
/// ground truth (16-bit PNG, `tests/data/README.md`).
pub fn middlebury_files(scene: &str) -> [PathBuf; 3] {
    let dir = data(&format!("middlebury-{scene}"));
    [
        dir.join(format!("{scene}_left.png")),
        dir.join(format!("{scene}_right.png")),
        dir.join("disp0GT.png"),
    ]
}

/// A committed Middlebury pair as grey images and its ground truth.
pub fn middlebury(scene: &str) -> (Gray, Gray, FloatMap) {
    let [l, r, gt] = middlebury_files(scene);
    (
        navcam::imageio::read_gray(&l).unwrap(),
        navcam::imageio::read_gray(&r).unwrap(),
        navcam::stereo::eval::read_disparity_png16(&gt).unwrap(),
    )
}

/// The Middlebury 2014 motorcycle pair (quarter size, from scikit-image).
pub fn motorcycle() -> (Gray, Gray, FloatMap) {
    middlebury("motorcycle")
}

/// The Middlebury 2006 Aloe pair (quarter size, from OpenCV's sample data).
pub fn aloe() -> (Gray, Gray, FloatMap) {
    middlebury("aloe")
}

/// A `w x h` crop of `img` at `(x0, y0)`.
pub fn crop(img: &Gray, x0: usize, y0: usize, w: usize, h: usize) -> Gray {
    let mut out = Gray::new(w, h);
    for y in 0..h {
        out.row_mut(y).copy_from_slice(&img.row(y0 + y)[x0..x0 + w]);
    }
    out
}

/// A random texture, smoothed a little so that sub-pixel shifts interpolate well.
pub fn texture(w: usize, h: usize, seed: u64) -> Vec<f32> {
    let mut s = seed.wrapping_mul(0x9e37_79b9_7f4a_7c15) | 1;
    let mut next = move || {
        s ^= s << 13;
        s ^= s >> 7;
        s ^= s << 17;
        (s >> 40) as f32 / (1u64 << 24) as f32
    };
    let raw: Vec<f32> = (0..w * h).map(|_| next() * 255.0).collect();
    let mut out = vec![0f32; w * h];
    for y in 0..h {
        for x in 0..w {
            let mut acc = 0.0;
            let mut n = 0.0;
            for dy in -1i32..=1 {
                for dx in -1i32..=1 {
                    let (xx, yy) = (x as i32 + dx, y as i32 + dy);
                    if xx >= 0 && yy >= 0 && (xx as usize) < w && (yy as usize) < h {
                        acc += raw[yy as usize * w + xx as usize];
                        n += 1.0;
                    }
                }
            }
            out[y * w + x] = acc / n;
        }
    }
    out
}

/// A rectified pair whose left image sees `disp(x, y)`: right = the texture, left(x, y) =
/// right(x - disp(x, y), y) by linear interpolation. Returns (left, right, ground truth).
pub fn warped_pair(
    w: usize,
    h: usize,
    seed: u64,
    disp: impl Fn(usize, usize) -> f32,
) -> (Gray, Gray, FloatMap) {
    let tex = texture(w, h, seed);
    let right = Gray::from_vec(
        w,
        h,
        tex.iter()
            .map(|&v| v.round().clamp(0.0, 255.0) as u8)
            .collect(),
    )
    .unwrap();
    let mut left = Gray::new(w, h);
    let mut gt = FloatMap::new(w, h);
    for y in 0..h {
        for x in 0..w {
            let d = disp(x, y);
            gt.set(x, y, d);
            let xs = x as f32 - d;
            let v = if xs < 0.0 {
                // Beyond the right image: texture of its own.
                tex[y * w + ((x * 7919) % w)]
            } else {
                let x0 = xs.floor() as usize;
                let x1 = (x0 + 1).min(w - 1);
                let a = xs - x0 as f32;
                tex[y * w + x0] * (1.0 - a) + tex[y * w + x1] * a
            };
            left.set(x, y, v.round().clamp(0.0, 255.0) as u8);
        }
    }
    (left, right, gt)
}

/// A fronto-parallel layer of a synthetic scene: where it appears in the left image, its
/// (integer) disparity and its texture seed. Nearer layers (larger disparity) hide farther ones.
pub struct Layer {
    pub region: Box<dyn Fn(usize, usize) -> bool>,
    pub disp: usize,
    pub seed: u64,
}

/// A physically consistent pair of layered fronto-parallel surfaces: each image shows, per
/// pixel, the nearest layer there (so occlusions are right in both views).
pub fn layered_pair(w: usize, h: usize, layers: &[Layer]) -> (Gray, Gray, FloatMap) {
    // Textures are indexed by left-image coordinates (padded for the right view's lookups).
    let pad = layers.iter().map(|l| l.disp).max().unwrap_or(0);
    let tex: Vec<Vec<f32>> = layers.iter().map(|l| texture(w + pad, h, l.seed)).collect();
    let tw = w + pad;
    let (mut left, mut right) = (Gray::new(w, h), Gray::new(w, h));
    let mut gt = FloatMap::filled(w, h, f32::INFINITY);
    let px = |v: f32| v.round().clamp(0.0, 255.0) as u8;
    for y in 0..h {
        for x in 0..w {
            let best = (0..layers.len())
                .filter(|&i| (layers[i].region)(x, y))
                .max_by_key(|&i| layers[i].disp);
            if let Some(i) = best {
                left.set(x, y, px(tex[i][y * tw + x]));
                gt.set(x, y, layers[i].disp as f32);
            }
            // The right pixel x sees left position x + d of each layer.
            let best = (0..layers.len())
                .filter(|&i| {
                    x + layers[i].disp < w + pad && (layers[i].region)(x + layers[i].disp, y)
                })
                .max_by_key(|&i| layers[i].disp);
            if let Some(i) = best {
                right.set(x, y, px(tex[i][y * tw + x + layers[i].disp]));
            }
        }
    }
    (left, right, gt)
}

/// Value noise in [0, 1] at a 2-D point (bilinear between hashed lattice values of `cell` m).
fn value_noise(x: f64, y: f64, cell: f64, seed: u64) -> f64 {
    let hash = |i: i64, j: i64| {
        let mut h = (i as u64).wrapping_mul(0x9e37_79b9_7f4a_7c15)
            ^ (j as u64).wrapping_mul(0xc2b2_ae3d_27d4_eb4f)
            ^ seed.wrapping_mul(0x1656_67b1_9e37_79f9);
        h ^= h >> 31;
        h = h.wrapping_mul(0xff51_afd7_ed55_8ccd);
        h ^= h >> 29;
        (h >> 11) as f64 / (1u64 << 53) as f64
    };
    let (gx, gy) = (x / cell, y / cell);
    let (i, j) = (gx.floor() as i64, gy.floor() as i64);
    let (fx, fy) = (gx - i as f64, gy - j as f64);
    let a = hash(i, j) * (1.0 - fx) + hash(i + 1, j) * fx;
    let b = hash(i, j + 1) * (1.0 - fx) + hash(i + 1, j + 1) * fx;
    a * (1.0 - fy) + b * fy
}

/// An axis-aligned box in the robot frame: `[x0, x1] x [y0, y1] x [0, top]`.
#[derive(Clone, Copy, Debug)]
pub struct SceneBox {
    pub x: (f64, f64),
    pub y: (f64, f64),
    pub top: f64,
    /// Painted one flat grey (no texture at all), instead of textured.
    pub plain: bool,
}

/// Ray-casts the floor (z = 0) and boxes for the left (`right = false`) or right camera of
/// `rig`, with textured surfaces (value noise in surface coordinates) and a flat far wall at
/// `wall_m` ahead. Returns the grey image, the true disparity (left camera) and the true floor
/// mask (255 where the floor is the first surface hit).
pub fn render(
    rig: &navcam::rig::Rig,
    boxes: &[SceneBox],
    wall_m: f64,
    right: bool,
) -> (Gray, FloatMap, Gray) {
    let (w, h) = (rig.width as usize, rig.height as usize);
    let mut img = Gray::new(w, h);
    let mut disp = FloatMap::filled(w, h, f32::INFINITY);
    let mut floor = Gray::new(w, h);
    let oy = if right { -rig.baseline_m } else { 0.0 };
    let origin = [0.0, oy, rig.height_m];
    let tex = |a: f64, b: f64, seed: u64| {
        0.55 * value_noise(a, b, 0.015, seed)
            + 0.3 * value_noise(a, b, 0.06, seed + 1)
            + 0.15 * value_noise(a, b, 0.25, seed + 2)
    };
    for v in 0..h {
        for u in 0..w {
            let r = rig.pixel_ray(u as f64, v as f64); // depth along the optical axis = t
            let mut best = (f64::INFINITY, 0.5);
            let mut on_floor = false;
            // Floor.
            if r[2] < -1e-9 {
                let t = -origin[2] / r[2];
                let (x, y) = (origin[0] + r[0] * t, origin[1] + r[1] * t);
                best = (t, tex(x, y, 1));
                on_floor = true;
            }
            // Far wall x = wall_m.
            if r[0] > 1e-9 {
                let t = (wall_m - origin[0]) / r[0];
                if t < best.0 {
                    let (y, z) = (origin[1] + r[1] * t, origin[2] + r[2] * t);
                    best = (t, tex(y, z, 7));
                    on_floor = false;
                }
            }
            for (bi, b) in boxes.iter().enumerate() {
                // Slab intersection.
                let (mut t0, mut t1) = (0.0f64, f64::INFINITY);
                let lo = [b.x.0, b.y.0, 0.0];
                let hi = [b.x.1, b.y.1, b.top];
                let mut hit_axis = 0;
                for k in 0..3 {
                    if r[k].abs() < 1e-12 {
                        if origin[k] < lo[k] || origin[k] > hi[k] {
                            t0 = f64::INFINITY;
                        }
                        continue;
                    }
                    let (a, c) = ((lo[k] - origin[k]) / r[k], (hi[k] - origin[k]) / r[k]);
                    let (a, c) = (a.min(c), a.max(c));
                    if a > t0 {
                        t0 = a;
                        hit_axis = k;
                    }
                    t1 = t1.min(c);
                }
                if t0 <= t1 && t0 > 0.0 && t0 < best.0 {
                    let p = [
                        origin[0] + r[0] * t0,
                        origin[1] + r[1] * t0,
                        origin[2] + r[2] * t0,
                    ];
                    let (a, c) = match hit_axis {
                        0 => (p[1], p[2]),
                        1 => (p[0], p[2]),
                        _ => (p[0], p[1]),
                    };
                    let shade = if b.plain {
                        0.7 - 0.1 * hit_axis as f64
                    } else {
                        tex(a, c, 100 + 10 * bi as u64 + hit_axis as u64)
                    };
                    best = (t0, shade);
                    on_floor = false;
                }
            }
            img.set(u, v, (best.1 * 255.0).round().clamp(0.0, 255.0) as u8);
            if best.0.is_finite() && !right {
                disp.set(u, v, (rig.focal_baseline() / best.0) as f32);
            }
            floor.set(u, v, if on_floor { 255 } else { 0 });
        }
    }
    (img, disp, floor)
}

/// The true free distance per heading for boxes (and a wall at `wall_m`) with the nav
/// definition: how far the corridor of width 0.6 m from the robot origin extends, capped at 2 m.
pub fn true_free(boxes: &[SceneBox], wall_m: f64) -> [f32; 7] {
    let mut f = [0f32; 7];
    for (i, &hd) in navcam::nav::HEADINGS_DEG.iter().enumerate() {
        let t = (hd as f64).to_radians();
        let (c, s) = (t.cos(), t.sin());
        let mut free = navcam::nav::FREE_CAP_M;
        // March along the corridor in 5 mm steps checking its cross-section.
        let mut dist = 0.0;
        'march: while dist < free {
            for k in -30..=30 {
                let lat = k as f64 * 0.01;
                let (x, y) = (dist * c - lat * s, dist * s + lat * c);
                if x >= wall_m
                    || boxes
                        .iter()
                        .any(|b| x >= b.x.0 && x <= b.x.1 && y >= b.y.0 && y <= b.y.1)
                {
                    free = dist;
                    break 'march;
                }
            }
            dist += 0.005;
        }
        f[i] = free as f32;
    }
    f
}
