//! The renderer: both eyes of the rig at a robot pose in a [`World`], with exact ground truth
//! for the left eye.
//!
//! Each eye is drawn by exact ray casting, organised like a rasteriser: the depth buffer starts
//! with the floor (whose depth per row is known in closed form), then every primitive is
//! tested only against the pixels inside its projected, near-clipped bounding box. Because the
//! rig's pixel rays are scaled to unit optical-axis component, a ray's parameter at a hit *is*
//! the depth `Z`, and the left disparity is exactly `fx * B / Z` with `x_right = x_left - d`.
//! The right eye uses the same intrinsics from an origin `baseline_m` to the right, with its
//! rows shifted by the frame's vertical misalignment (0-1 px, the thesis's alignment problem).
//!
//! Shading: baked textures, ceiling lights (per room), a floor light map with contact shadows
//! and darkness under tables, wall darkening near the floor, Phong highlights on glossy
//! surfaces (view dependent, so they differ between the eyes). The camera model then applies
//! auto-exposure with a random bias, white balance, vignetting, lens blur, a tone curve, sensor
//! noise and JPEG compression ([`Appearance`]).
//!
//! **Floor mask** (ground truth): 255 where the left pixel sees the floor *and* that floor point
//! is drivable, i.e. not under an overhanging blocker such as a table top, chair seat or
//! radiator (Pepper's 1.2 m body does not fit under them, see [`crate::sim::world`]). The
//! per-pixel [`SurfaceClass`] map keeps the distinction (covered floor has its own class) for
//! stages that want the geometric floor, e.g. the stereo floor fit.

// Pixel and colour-channel loops index several parallel buffers at once.
#![allow(clippy::needless_range_loop)]

use crate::image::{FloatMap, Gray, Rgb};
use crate::imageio;
use crate::nav::{FreeSpace, Label, label_from_free};
use crate::rig::Rig;
use crate::sim::geom::{Face, Pose, Ray, Shape};
use crate::sim::texture::value_noise;
use crate::sim::world::{PrimClass, WALL_MAT, World};
use crate::source::StereoFrame;
use rand::RngExt;
use serde::{Deserialize, Serialize};

/// CPU time of the calling thread in nanoseconds (falls back to wall time off Unix). Used for
/// per-stage timings that stay meaningful on a shared, loaded machine.
pub fn thread_cpu_ns() -> u64 {
    #[cfg(unix)]
    {
        let mut ts = libc::timespec {
            tv_sec: 0,
            tv_nsec: 0,
        };
        // SAFETY: clock_gettime writes one timespec into the valid pointer we pass.
        let rc = unsafe { libc::clock_gettime(libc::CLOCK_THREAD_CPUTIME_ID, &mut ts) };
        if rc == 0 {
            return ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64;
        }
    }
    static START: std::sync::OnceLock<std::time::Instant> = std::sync::OnceLock::new();
    START
        .get_or_init(std::time::Instant::now)
        .elapsed()
        .as_nanos() as u64
}

/// CPU time spent per rendering stage since the renderer was made (thread CPU time, ns).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct RenderTimings {
    pub pairs: u64,
    /// Ray casting (visibility) of both eyes.
    pub cast_ns: u64,
    /// Shading of both eyes.
    pub shade_ns: u64,
    /// Ground truth (disparity, masks, free distance, label).
    pub truth_ns: u64,
    /// Camera effects, excluding JPEG.
    pub develop_ns: u64,
    /// JPEG encoding and decoding.
    pub jpeg_ns: u64,
}

const NONE: u32 = u32::MAX;
const FLOOR: u32 = u32::MAX - 1;

/// What a left pixel sees (values of [`GroundTruth::class`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(u8)]
pub enum SurfaceClass {
    Nothing = 0,
    /// Drivable floor.
    Floor = 1,
    /// Floor under an overhanging obstacle (visible, not drivable).
    CoveredFloor = 2,
    Wall = 3,
    Object = 4,
}

/// Per-frame camera effects, drawn at random for datasets ([`Appearance::random`]) or turned
/// off for exact comparisons ([`Appearance::clean`]).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Appearance {
    /// Exposure bias in stops around auto-exposure.
    pub exposure_ev: f32,
    /// White-balance gains (R, G, B).
    pub white_balance: [f32; 3],
    /// Right camera's gain relative to the left (two webcams never match).
    pub right_gain: f32,
    /// Vignetting strength (0 = none).
    pub vignette: f32,
    /// Lens blur: weight of each neighbour in a 3-tap kernel (0 = sharp).
    pub blur: f32,
    /// Read noise standard deviation in 8-bit levels.
    pub noise: f32,
    /// Shot noise at full scale in 8-bit levels.
    pub shot_noise: f32,
    /// JPEG quality of the images (`None`: no compression).
    pub jpeg_quality: Option<u8>,
    /// Vertical misalignment of the right image in pixels (right row `v` sees ideal row
    /// `v + misalign_px`).
    pub misalign_px: f32,
    /// Seed of the noise pattern.
    pub noise_seed: u32,
}

impl Appearance {
    /// No camera effects: ideal exposure, no noise, blur, vignetting, compression or
    /// misalignment.
    pub fn clean() -> Self {
        Appearance {
            exposure_ev: 0.0,
            white_balance: [1.0; 3],
            right_gain: 1.0,
            vignette: 0.0,
            blur: 0.0,
            noise: 0.0,
            shot_noise: 0.0,
            jpeg_quality: None,
            misalign_px: 0.0,
            noise_seed: 0,
        }
    }

    /// Random webcam-like effects.
    pub fn random(rng: &mut impl rand::Rng) -> Self {
        let wb = rng.random_range(-0.12..0.12f32);
        Appearance {
            exposure_ev: rng.random_range(-1.0..0.8),
            white_balance: [1.0 + wb, 1.0, 1.0 - wb],
            right_gain: rng.random_range(0.93..1.07),
            vignette: rng.random_range(0.0..0.45),
            blur: rng.random_range(0.0..0.22),
            noise: rng.random_range(0.5..4.0),
            shot_noise: rng.random_range(0.0..6.0),
            jpeg_quality: if rng.random_bool(0.85) {
                Some(rng.random_range(45..93))
            } else {
                None
            },
            misalign_px: rng.random_range(0.0..1.0),
            noise_seed: rng.random(),
        }
    }
}

/// The ground truth of one stereo pair.
#[derive(Clone, Debug, Default)]
pub struct GroundTruth {
    /// Left disparity in pixels (`x_right = x_left - d`), `inf` where no surface.
    pub disparity: FloatMap,
    /// 255 on drivable floor, 0 elsewhere.
    pub floor: Gray,
    /// [`SurfaceClass`] per left pixel.
    pub class: Gray,
    /// Free distance per heading, metres.
    pub free: FreeSpace,
    pub label: Option<Label>,
    pub pose: Option<Pose>,
    /// Vertical misalignment of the right image, pixels.
    pub misalign_px: f32,
}

/// What both eyes share: the rig, ray directions and the tone curve.
struct Optics {
    rig: Rig,
    w: usize,
    h: usize,
    /// Robot-frame ray directions of the left eye, and of the right eye at `dirs_r_shift`.
    dirs_l: Vec<[f32; 3]>,
    dirs_r: Vec<[f32; 3]>,
    dirs_r_shift: f32,
    /// Length of each direction (for footprints).
    len_l: Vec<f32>,
    lut: Vec<u8>,
}

impl Optics {
    fn dirs(&self, shift: f32) -> Vec<[f32; 3]> {
        let mut out = Vec::with_capacity(self.w * self.h);
        for v in 0..self.h {
            for u in 0..self.w {
                let d = self.rig.pixel_ray(u as f64, v as f64 + shift as f64);
                out.push([d[0] as f32, d[1] as f32, d[2] as f32]);
            }
        }
        out
    }

    fn camera(&self, pose: &Pose, right: bool) -> Ray {
        let p = if right {
            pose.to_world(0.0, -self.rig.baseline_m)
        } else {
            [pose.x, pose.y]
        };
        Ray {
            o: [p[0] as f32, p[1] as f32, self.rig.height_m as f32],
            d: [0.0; 3],
        }
    }

    /// Pixel rectangle `[u0, u1) x [v0, v1)` covering the shape's bounding box, clipped to the
    /// near plane and the image; `None` when it is out of view.
    fn screen_rect(
        &self,
        shape: &Shape,
        pose: &Pose,
        right: bool,
        shift: f64,
    ) -> Option<(f32, [usize; 4])> {
        let o = if right {
            pose.to_world(0.0, -self.rig.baseline_m)
        } else {
            [pose.x, pose.y]
        };
        let (s, c) = pose.yaw_deg.to_radians().sin_cos();
        let [ax, ay, az] = self.rig.camera_axes();
        let hcam = self.rig.height_m;
        let cam = |p: [f64; 3]| {
            let (rx, ry) = (p[0] - o[0], p[1] - o[1]);
            let r = [c * rx + s * ry, -s * rx + c * ry, p[2] - hcam];
            let dot = |a: [f64; 3]| a[0] * r[0] + a[1] * r[1] + a[2] * r[2];
            [dot(ax), dot(ay), dot(az)]
        };
        let corners = shape.bounding_corners().map(cam);
        const NEAR: f64 = 1e-3;
        let k = self.rig.intrinsics;
        let mut lo = [f64::INFINITY; 2];
        let mut hi = [f64::NEG_INFINITY; 2];
        let mut zmin = f64::INFINITY;
        let mut add = |p: [f64; 3]| {
            zmin = zmin.min(p[2]);
            let u = k.cx + k.fx * p[0] / p[2];
            let v = k.cy + k.fy * p[1] / p[2] - shift;
            lo = [lo[0].min(u), lo[1].min(v)];
            hi = [hi[0].max(u), hi[1].max(v)];
        };
        for p in &corners {
            if p[2] >= NEAR {
                add(*p);
            }
        }
        // Edges of the box: pairs of corners differing in one bit.
        for a in 0..8usize {
            for bit in [1usize, 2, 4] {
                let b = a | bit;
                if b == a {
                    continue;
                }
                let (pa, pb) = (corners[a], corners[b]);
                if (pa[2] >= NEAR) != (pb[2] >= NEAR) {
                    let t = (NEAR - pa[2]) / (pb[2] - pa[2]);
                    add([
                        pa[0] + t * (pb[0] - pa[0]),
                        pa[1] + t * (pb[1] - pa[1]),
                        NEAR,
                    ]);
                }
            }
        }
        if lo[0] > hi[0] {
            return None;
        }
        let u0 = (lo[0].floor() - 1.0).max(0.0);
        let v0 = (lo[1].floor() - 1.0).max(0.0);
        let u1 = (hi[0].ceil() + 2.0).min(self.w as f64);
        let v1 = (hi[1].ceil() + 2.0).min(self.h as f64);
        // Depth can only be compared below the box's nearest corner (slightly conservative).
        (u0 < u1 && v0 < v1).then_some((
            (zmin * 0.999 - 1e-4) as f32,
            [u0 as usize, u1 as usize, v0 as usize, v1 as usize],
        ))
    }
}

/// One eye's per-frame buffers and its CPU time per stage.
struct Eye {
    world_dirs: Vec<[f32; 3]>,
    tbuf: Vec<f32>,
    hit: Vec<u32>,
    face: Vec<Face>,
    hdr: Vec<[f32; 3]>,
    tmp: Vec<[f32; 3]>,
    jpeg: Vec<u8>,
    /// Primitives in view, with their nearest depth and pixel rectangles.
    visible: Vec<(f32, usize, [usize; 4])>,
    cast_ns: u64,
    shade_ns: u64,
    develop_ns: u64,
    jpeg_ns: u64,
}

impl Eye {
    /// The left eye's ground truth, from the buffers just cast.
    fn truth(
        &self,
        o: &Optics,
        world: &World,
        pose: &Pose,
        app: &Appearance,
        truth: &mut GroundTruth,
    ) {
        let (w, h) = (o.w, o.h);
        truth.disparity.reshape(w, h);
        truth.floor.reshape(w, h);
        truth.class.reshape(w, h);
        let fb = o.rig.focal_baseline() as f32;
        {
            let cam = o.camera(pose, false);
            let disp = truth.disparity.data_mut();
            let floor = truth.floor.data_mut();
            let class = truth.class.data_mut();
            for i in 0..w * h {
                let t = self.tbuf[i];
                let (d, c) = match self.hit[i] {
                    NONE => (f32::INFINITY, SurfaceClass::Nothing),
                    FLOOR => {
                        let wd = self.world_dirs[i];
                        let p = [(cam.o[0] + t * wd[0]) as f64, (cam.o[1] + t * wd[1]) as f64];
                        let c = if world.under_overhang(p) {
                            SurfaceClass::CoveredFloor
                        } else {
                            SurfaceClass::Floor
                        };
                        (fb / t, c)
                    }
                    k => (
                        fb / t,
                        if world.prims[k as usize].class == PrimClass::Wall {
                            SurfaceClass::Wall
                        } else {
                            SurfaceClass::Object
                        },
                    ),
                };
                disp[i] = d;
                class[i] = c as u8;
                floor[i] = if c == SurfaceClass::Floor { 255 } else { 0 };
            }
        }
        truth.free = world.free_space(pose);
        truth.label = Some(label_from_free(&truth.free));
        truth.pose = Some(*pose);
        truth.misalign_px = app.misalign_px;
    }

    fn new(n: usize) -> Eye {
        Eye {
            world_dirs: vec![[0.0; 3]; n],
            tbuf: vec![0.0; n],
            hit: vec![0; n],
            face: vec![Face::Sphere; n],
            hdr: vec![[0.0; 3]; n],
            tmp: vec![[0.0; 3]; n],
            jpeg: Vec::with_capacity(64 * 1024),
            visible: Vec::with_capacity(1024),
            cast_ns: 0,
            shade_ns: 0,
            develop_ns: 0,
            jpeg_ns: 0,
        }
    }

    /// Casts and shades this eye.
    fn draw(&mut self, o: &Optics, world: &World, pose: &Pose, right: bool) {
        let t0 = thread_cpu_ns();
        self.cast(o, world, pose, right);
        let t1 = thread_cpu_ns();
        self.shade(o, world, pose, right);
        self.cast_ns += t1 - t0;
        self.shade_ns += thread_cpu_ns() - t1;
    }

    /// Develops this eye's image, timing it.
    fn develop_timed(
        &mut self,
        o: &Optics,
        app: &Appearance,
        gain: f32,
        eye: u32,
        out: &mut Rgb,
        encoded: &mut Vec<u8>,
    ) {
        let t0 = thread_cpu_ns();
        let j = self.develop(o, app, gain, eye, out, encoded);
        self.develop_ns += (thread_cpu_ns() - t0).saturating_sub(j);
    }

    /// Fills the depth and hit buffers of one eye.
    fn cast(&mut self, o: &Optics, world: &World, pose: &Pose, right: bool) {
        let (w, h) = (o.w, o.h);
        let cam = o.camera(pose, right);
        let (s, c) = pose.yaw_deg.to_radians().sin_cos();
        let (s, c) = (s as f32, c as f32);
        let dirs = if right { &o.dirs_r } else { &o.dirs_l };
        let oz = cam.o[2];
        for i in 0..w * h {
            let d = dirs[i];
            let wd = [c * d[0] - s * d[1], s * d[0] + c * d[1], d[2]];
            self.world_dirs[i] = wd;
            if wd[2] < -1e-6 {
                self.tbuf[i] = oz / -wd[2];
                self.hit[i] = FLOOR;
            } else {
                self.tbuf[i] = f32::INFINITY;
                self.hit[i] = NONE;
            }
        }
        let shift = if right { o.dirs_r_shift as f64 } else { 0.0 };
        let mut visible = std::mem::take(&mut self.visible);
        visible.clear();
        for (k, prim) in world.prims.iter().enumerate() {
            if let Some((zmin, rect)) = o.screen_rect(&prim.shape, pose, right, shift) {
                visible.push((zmin, k, rect));
            }
        }
        // Front to back, so that hidden primitives fail the cheap depth test below.
        visible.sort_by(|a, b| a.0.total_cmp(&b.0));
        for &(zmin, k, [u0, u1, v0, v1]) in &visible {
            let shape = &world.prims[k].shape;
            match *shape {
                Shape::Box {
                    c,
                    h,
                    z0,
                    z1,
                    cos,
                    sin,
                } if sin == 0.0 && cos == 1.0 => {
                    // Axis-aligned box (walls, most furniture): slab test without rotation.
                    let lo = [c[0] - h[0], c[1] - h[1], z0];
                    let hi = [c[0] + h[0], c[1] + h[1], z1];
                    for v in v0..v1 {
                        for u in u0..u1 {
                            let i = v * w + u;
                            let tmax = self.tbuf[i];
                            if tmax <= zmin {
                                continue;
                            }
                            let d = self.world_dirs[i];
                            let mut tn = f32::NEG_INFINITY;
                            let mut tf = f32::INFINITY;
                            let mut face = Face::Box {
                                axis: 0,
                                positive: false,
                            };
                            let mut miss = false;
                            for a in 0..3 {
                                if d[a].abs() < 1e-12 {
                                    if cam.o[a] < lo[a] || cam.o[a] > hi[a] {
                                        miss = true;
                                        break;
                                    }
                                    continue;
                                }
                                let inv = 1.0 / d[a];
                                let (mut t0, mut t1) =
                                    ((lo[a] - cam.o[a]) * inv, (hi[a] - cam.o[a]) * inv);
                                let mut positive = false;
                                if t0 > t1 {
                                    std::mem::swap(&mut t0, &mut t1);
                                    positive = true;
                                }
                                if t0 > tn {
                                    tn = t0;
                                    face = Face::Box {
                                        axis: a as u8,
                                        positive,
                                    };
                                }
                                tf = tf.min(t1);
                                if tn > tf || tn >= tmax {
                                    miss = true;
                                    break;
                                }
                            }
                            if !miss && tn > 1e-4 && tn < tmax {
                                self.tbuf[i] = tn;
                                self.hit[i] = k as u32;
                                self.face[i] = face;
                            }
                        }
                    }
                }
                _ => {
                    for v in v0..v1 {
                        for u in u0..u1 {
                            let i = v * w + u;
                            let tmax = self.tbuf[i];
                            if tmax <= zmin {
                                continue;
                            }
                            let ray = Ray {
                                o: cam.o,
                                d: self.world_dirs[i],
                            };
                            if let Some((t, f)) = shape.intersect(&ray, 1e-4, tmax) {
                                self.tbuf[i] = t;
                                self.hit[i] = k as u32;
                                self.face[i] = f;
                            }
                        }
                    }
                }
            }
        }
        self.visible = visible;
    }

    /// Linear radiance of every pixel of the eye just cast.
    fn shade(&mut self, o: &Optics, world: &World, pose: &Pose, right: bool) {
        let cam = o.camera(pose, right);
        let fx = o.rig.intrinsics.fx as f32;
        let seed = world.seed as u32;
        for i in 0..o.w * o.h {
            let t = self.tbuf[i];
            let hit = self.hit[i];
            if hit == NONE {
                self.hdr[i] = [0.0; 3];
                continue;
            }
            let d = self.world_dirs[i];
            let dl = o.len_l[i];
            let p = [
                cam.o[0] + t * d[0],
                cam.o[1] + t * d[1],
                cam.o[2] + t * d[2],
            ];
            let view = [-d[0] / dl, -d[1] / dl, -d[2] / dl];
            let (n, st, mat, irr, room) = if hit == FLOOR {
                let room = world.grid.room_at_f32(p[0], p[1]).unwrap_or(0);
                let m = world.rooms[room].floor;
                let mut e = world.grid.irradiance(p[0], p[1]);
                let wear = 0.88 + 0.24 * value_noise(p[0] * 0.7, p[1] * 0.7, seed);
                e = [e[0] * wear, e[1] * wear, e[2] * wear];
                ([0.0, 0.0, 1.0], [p[0], p[1]], m, Some(e), room)
            } else {
                let prim = &world.prims[hit as usize];
                let (n, st) = prim.shape.surface(p, self.face[i]);
                let mut m = if n[2] > 0.5 {
                    prim.mats[1]
                } else if matches!(
                    self.face[i],
                    Face::Box {
                        axis: 0,
                        positive: true
                    }
                ) {
                    prim.mats[2]
                } else {
                    prim.mats[0]
                };
                let mut room = prim.room as usize;
                if m == WALL_MAT || prim.class == PrimClass::Wall {
                    room = world
                        .grid
                        .room_at_f32(p[0] + n[0] * 0.03, p[1] + n[1] * 0.03)
                        .unwrap_or(0);
                    m = world.rooms[room].wall;
                }
                (n, st, m, None, room)
            };
            let mat = &world.materials[mat as usize];
            let cosv = (n[0] * view[0] + n[1] * view[1] + n[2] * view[2])
                .abs()
                .max(0.12);
            let footprint = t * dl / fx / cosv;
            let albedo = mat.tex.sample(st[0], st[1], footprint);
            let lights = &world.rooms[room].lights;
            let e = irr.unwrap_or_else(|| {
                let occl = if p[2] < 0.6 {
                    1.0 - 0.35 * (-p[2] / 0.12).exp()
                } else {
                    1.0
                };
                let mut e = [
                    world.ambient[0] * occl,
                    world.ambient[1] * occl,
                    world.ambient[2] * occl,
                ];
                for &li in lights {
                    let l = world.lights[li as usize];
                    let lv = [l.p[0] - p[0], l.p[1] - p[1], l.p[2] - p[2]];
                    let r2 = lv[0] * lv[0] + lv[1] * lv[1] + lv[2] * lv[2];
                    let cosl = (n[0] * lv[0] + n[1] * lv[1] + n[2] * lv[2]) / r2.sqrt();
                    if cosl > 0.0 {
                        let k = cosl / r2 * occl;
                        for c in 0..3 {
                            e[c] += l.color[c] * k;
                        }
                    }
                }
                e
            });
            let mut out = [albedo[0] * e[0], albedo[1] * e[1], albedo[2] * e[2]];
            if mat.specular > 0.0 {
                // Mirror direction of the view ray: highlights only near it.
                let refl = {
                    let dn = d[0] * n[0] + d[1] * n[1] + d[2] * n[2];
                    [
                        d[0] - 2.0 * dn * n[0],
                        d[1] - 2.0 * dn * n[1],
                        d[2] - 2.0 * dn * n[2],
                    ]
                };
                for &li in lights {
                    let l = world.lights[li as usize];
                    let lv = [l.p[0] - p[0], l.p[1] - p[1], l.p[2] - p[2]];
                    let r2 = lv[0] * lv[0] + lv[1] * lv[1] + lv[2] * lv[2];
                    // nh > 0.9 needs the light within ~50 degrees of the mirror direction.
                    let rd = refl[0] * lv[0] + refl[1] * lv[1] + refl[2] * lv[2];
                    if rd <= 0.0 || rd * rd < 0.4 * r2 * dl * dl {
                        continue;
                    }
                    let inv = 1.0 / r2.sqrt();
                    // Half vector (Blinn-Phong).
                    let hv = [
                        lv[0] * inv + view[0],
                        lv[1] * inv + view[1],
                        lv[2] * inv + view[2],
                    ];
                    let hl = (hv[0] * hv[0] + hv[1] * hv[1] + hv[2] * hv[2]).sqrt();
                    let nh = (n[0] * hv[0] + n[1] * hv[1] + n[2] * hv[2]) / hl;
                    if nh > 0.9 {
                        // nh^n for nh near 1, without powf.
                        let x = 1.0 - nh;
                        let n4 = mat.shininess * 4.0;
                        let k = mat.specular * (-n4 * (x + 0.5 * x * x)).exp() / r2 * 0.25;
                        for c in 0..3 {
                            out[c] += l.color[c] * k;
                        }
                    }
                }
            }
            self.hdr[i] = out;
        }
    }

    /// Exposure gain that brings the left image's mean luminance to mid-grey, biased by the
    /// appearance's exposure.
    fn auto_gain(&self, app: &Appearance) -> f32 {
        let mut sum = 0.0f64;
        let mut n = 0usize;
        for p in self.hdr.iter().step_by(7) {
            sum += (0.3 * p[0] + 0.59 * p[1] + 0.11 * p[2]) as f64;
            n += 1;
        }
        let mean = (sum / n.max(1) as f64).max(1e-6) as f32;
        (0.2 / mean * app.exposure_ev.exp2()).clamp(0.05, 200.0)
    }

    /// Camera response: gain, white balance, vignetting, blur, tone curve, noise, JPEG.
    /// Returns the CPU time spent on JPEG, ns.
    fn develop(
        &mut self,
        o: &Optics,
        app: &Appearance,
        gain: f32,
        eye: u32,
        out: &mut Rgb,
        encoded: &mut Vec<u8>,
    ) -> u64 {
        let (w, h) = (o.w, o.h);
        let (cx, cy) = (o.rig.intrinsics.cx as f32, o.rig.intrinsics.cy as f32);
        let rr = 1.0 / (cx * cx + cy * cy);
        for v in 0..h {
            for u in 0..w {
                let i = v * w + u;
                let (du, dv) = (u as f32 - cx, v as f32 - cy);
                let vig = gain * (1.0 - app.vignette * (du * du + dv * dv) * rr);
                let p = self.hdr[i];
                self.tmp[i] = [
                    p[0] * vig * app.white_balance[0],
                    p[1] * vig * app.white_balance[1],
                    p[2] * vig * app.white_balance[2],
                ];
            }
        }
        if app.blur > 0.0 {
            let a = app.blur;
            let b = 1.0 - 2.0 * a;
            for v in 0..h {
                let row = &self.tmp[v * w..(v + 1) * w];
                for u in 0..w {
                    let l = row[u.saturating_sub(1)];
                    let r = row[(u + 1).min(w - 1)];
                    let m = row[u];
                    self.hdr[v * w + u] = [
                        a * (l[0] + r[0]) + b * m[0],
                        a * (l[1] + r[1]) + b * m[1],
                        a * (l[2] + r[2]) + b * m[2],
                    ];
                }
            }
            for v in 0..h {
                let up = v.saturating_sub(1) * w;
                let dn = (v + 1).min(h - 1) * w;
                for u in 0..w {
                    let (t0, m, t1) = (self.hdr[up + u], self.hdr[v * w + u], self.hdr[dn + u]);
                    self.tmp[v * w + u] = [
                        a * (t0[0] + t1[0]) + b * m[0],
                        a * (t0[1] + t1[1]) + b * m[1],
                        a * (t0[2] + t1[2]) + b * m[2],
                    ];
                }
            }
        }
        out.reshape(w, h);
        let bytes = out.as_bytes_mut();
        let lut = &o.lut;
        let lmax = (lut.len() - 1) as f32;
        let mut rng = (app.noise_seed as u64) << 32
            ^ (eye as u64 + 1).wrapping_mul(0x9e37_79b9_7f4a_7c15)
            | 1;
        let noisy = app.noise > 0.0 || app.shot_noise > 0.0;
        // Noise standard deviation per output level (read noise plus shot noise).
        let mut sigma = [0f32; 256];
        for (y, s) in sigma.iter_mut().enumerate() {
            *s = app.noise + app.shot_noise * (y as f32 / 255.0).sqrt();
        }
        for i in 0..w * h {
            let p = self.tmp[i];
            let r = if noisy {
                rng ^= rng << 13;
                rng ^= rng >> 7;
                rng ^= rng << 17;
                rng
            } else {
                0
            };
            for c in 0..3 {
                let y = lut[((p[c] * 4096.0).clamp(0.0, lmax)) as usize];
                let mut yf = y as f32;
                if noisy {
                    // Triangular noise (sum of two uniforms) from 2 x 10 random bits.
                    let bits = (r >> (c * 20)) as u32;
                    let a = (bits & 0x3ff) as f32;
                    let b = ((bits >> 10) & 0x3ff) as f32;
                    // Unit variance: the sum's standard deviation is 1024 * sqrt(2 / 12) = 418.
                    let g = (a + b - 1023.0) * (1.0 / 418.0);
                    yf += g * sigma[y as usize];
                }
                bytes[i * 3 + c] = yf.clamp(0.0, 255.0) as u8;
            }
        }
        encoded.clear();
        if let Some(q) = app.jpeg_quality {
            let tj = thread_cpu_ns();
            // Compress and decode back, so the image carries the artefacts its bytes have.
            if imageio::encode_jpeg(out, q, &mut self.jpeg).is_ok()
                && crate::session::decode_rgb_into(&self.jpeg, out).is_ok()
            {
                encoded.extend_from_slice(&self.jpeg);
            }
            let dj = thread_cpu_ns() - tj;
            self.jpeg_ns += dj;
            return dj;
        }
        0
    }
}

/// Draws stereo pairs of a rig; owns all per-frame buffers. With `parallel_eyes` (the
/// default) the two eyes are drawn on two threads; turn it off when the caller already runs
/// one renderer per core (dataset generation).
pub struct Renderer {
    o: Optics,
    left: Eye,
    right: Eye,
    truth_ns: u64,
    pairs: u64,
    /// Draw the eyes on two threads.
    pub parallel_eyes: bool,
}

impl Renderer {
    pub fn new(rig: &Rig) -> Renderer {
        let (w, h) = (rig.width as usize, rig.height as usize);
        let n = w * h;
        let mut o = Optics {
            rig: rig.clone(),
            w,
            h,
            dirs_l: Vec::new(),
            dirs_r: Vec::new(),
            dirs_r_shift: f32::NAN,
            len_l: Vec::new(),
            // Tone curve: linear exposure-scaled radiance in [0, 8) -> 8-bit, 4096 steps per unit.
            lut: (0..8 * 4096)
                .map(|i| {
                    let x = i as f32 / 4096.0;
                    let y = x / (1.0 + 0.2 * x);
                    (y.powf(1.0 / 2.2) * 255.0).clamp(0.0, 255.0) as u8
                })
                .collect(),
        };
        o.dirs_l = o.dirs(0.0);
        o.len_l = o
            .dirs_l
            .iter()
            .map(|d| (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt())
            .collect();
        Renderer {
            o,
            left: Eye::new(n),
            right: Eye::new(n),
            truth_ns: 0,
            pairs: 0,
            parallel_eyes: std::thread::available_parallelism().is_ok_and(|n| n.get() > 1),
        }
    }

    pub fn rig(&self) -> &Rig {
        &self.o.rig
    }

    /// Accumulated per-stage CPU time (both eyes' threads added up).
    pub fn timings(&self) -> RenderTimings {
        let (l, r) = (&self.left, &self.right);
        RenderTimings {
            pairs: self.pairs,
            cast_ns: l.cast_ns + r.cast_ns,
            shade_ns: l.shade_ns + r.shade_ns,
            truth_ns: self.truth_ns,
            develop_ns: l.develop_ns + r.develop_ns,
            jpeg_ns: l.jpeg_ns + r.jpeg_ns,
        }
    }

    /// Renders the pair seen from `pose` into `frame` (images, JPEG bytes when the appearance
    /// compresses, label) and its ground truth into `truth`.
    pub fn render(
        &mut self,
        world: &World,
        pose: &Pose,
        app: &Appearance,
        frame: &mut StereoFrame,
        truth: &mut GroundTruth,
    ) {
        if self.o.dirs_r_shift != app.misalign_px {
            self.o.dirs_r = self.o.dirs(app.misalign_px);
            self.o.dirs_r_shift = app.misalign_px;
        }
        let o = &self.o;
        let (left, right) = (&mut self.left, &mut self.right);
        let mut truth_ns = 0;
        let mut left_work = |left: &mut Eye| {
            left.draw(o, world, pose, false);
            let t = thread_cpu_ns();
            left.truth(o, world, pose, app, truth);
            truth_ns = thread_cpu_ns() - t;
        };
        if self.parallel_eyes {
            std::thread::scope(|s| {
                s.spawn(|| right.draw(o, world, pose, true));
                left_work(left);
            });
        } else {
            left_work(left);
            right.draw(o, world, pose, true);
        }
        self.truth_ns += truth_ns;
        let gain = left.auto_gain(app);
        let rgain = gain * app.right_gain;
        let (fl, fle) = (&mut frame.left, &mut frame.left_encoded);
        let (fr, fre) = (&mut frame.right, &mut frame.right_encoded);
        if self.parallel_eyes {
            std::thread::scope(|s| {
                s.spawn(|| right.develop_timed(o, app, rgain, 1, fr, fre));
                left.develop_timed(o, app, gain, 0, fl, fle);
            });
        } else {
            left.develop_timed(o, app, gain, 0, fl, fle);
            right.develop_timed(o, app, rgain, 1, fr, fre);
        }
        self.pairs += 1;
        frame.label = truth.label;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::world::{Rect, WorldConfig};

    fn small_cfg() -> WorldConfig {
        WorldConfig {
            floor_res: 128,
            wall_res: 128,
            object_res: 64,
            clutter: 1.0,
        }
    }

    #[test]
    fn floor_disparity_fits_the_floor_plane() {
        let rig = Rig::default();
        let mut r = Renderer::new(&rig);
        let world = World::generate_with(3, &small_cfg());
        let mut rng = rand_pcg::Pcg64Mcg::new(5);
        let mut f = StereoFrame::default();
        let mut gt = GroundTruth::default();
        let mut n = 0;
        for _ in 0..6 {
            let pose = crate::sim::dataset::sample_pose(&world, &mut rng).0;
            r.render(&world, &pose, &Appearance::clean(), &mut f, &mut gt);
            for v in 0..240 {
                let want = rig.floor_disparity(v as f64) as f32;
                for u in 0..320 {
                    let c = gt.class.get(u, v);
                    if c == SurfaceClass::Floor as u8 || c == SurfaceClass::CoveredFloor as u8 {
                        let d = gt.disparity.get(u, v);
                        assert!(
                            (d - want).abs() < 1e-3 * want.max(1.0),
                            "({u},{v}) {d} vs {want}"
                        );
                        n += 1;
                    } else {
                        // Anything else stands above the floor: nearer than the floor on that row.
                        assert!(gt.disparity.get(u, v) >= want - 1e-3, "({u},{v})");
                    }
                }
            }
        }
        assert!(n > 20000, "too little floor: {n}");
    }

    #[test]
    fn a_wall_ahead_has_the_disparity_of_its_distance() {
        // Empty 6 x 4 room; the robot 2 m from the x = 6 wall, facing it.
        let mut w = World::from_plan(0, vec![(Rect::new(0.0, 0.0, 6.0, 4.0), false)], vec![], 0.1);
        w.finish();
        let rig = Rig::default();
        let mut r = Renderer::new(&rig);
        let pose = Pose::new(4.0, 2.0, 0.0);
        let mut f = StereoFrame::default();
        let mut gt = GroundTruth::default();
        r.render(&w, &pose, &Appearance::clean(), &mut f, &mut gt);
        // The optical-axis pixel at the centre: the wall point on that ray is 2 m ahead
        // horizontally, so Z = 2 / cos(pitch).
        let (u, v) = (rig.intrinsics.cx, rig.intrinsics.cy);
        let z = 2.0 / 25f64.to_radians().cos();
        if rig.floor_depth(v).unwrap() > z {
            let want = (rig.focal_baseline() / z) as f32;
            // cx, cy are half-integers at 320x240: average the four central pixels' depth.
            let (u0, v0) = (u.floor() as usize, v.floor() as usize);
            for (du, dv) in [(0, 0), (1, 0), (0, 1), (1, 1)] {
                let d = gt.disparity.get(u0 + du, v0 + dv);
                assert_eq!(gt.class.get(u0 + du, v0 + dv), SurfaceClass::Wall as u8);
                assert!((d - want).abs() < 0.15, "{d} vs {want}");
            }
        }
        assert_eq!(gt.label, Some(label_from_free(&gt.free)));
        assert!((gt.free[3] - 2.0).abs() < 1e-6, "{:?}", gt.free);
    }
}
