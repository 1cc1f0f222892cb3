//! Procedural indoor worlds: a floor plan of rooms (3-8 m) and corridors (1.5-3 m) joined by
//! doorways, walls with trims, doors and posters, furniture and people, materials and ceiling
//! lights, all drawn from one seed.
//!
//! The plan grows from one rectangle: each new room or corridor is attached to a side of an
//! existing one across a wall of the world's thickness, with a doorway (sometimes a wide
//! opening) through that wall; neighbours that happen to share a wall may get another doorway.
//! The plan is rasterised on a 5 cm grid (every coordinate is a multiple of 5 cm, so the grid
//! is exact); the closed cells next to open ones become wall boxes.
//!
//! **What blocks the robot.** Every primitive whose vertical extent starts below
//! [`ROBOT_HEIGHT_M`] (Pepper is 1.2 m tall) blocks the robot over its whole 2-D footprint.
//! So a table blocks over its top's footprint, not just at its legs, even though the floor
//! between the legs is visible; likewise chair seats, radiators and shelves on legs. The free
//! distance and collisions use these footprints, and the floor mask marks such covered floor
//! as not floor (it is not drivable); see [`crate::sim::render`].

// Pixel and colour-channel loops index several parallel buffers at once.
#![allow(clippy::needless_range_loop)]

use crate::sim::geom::{Footprint, Pose, Shape};
use crate::sim::texture::{self, Material, Surface};
use rand::{RngExt, SeedableRng};
use rand_pcg::Pcg64Mcg;

/// Anything lower than this blocks the robot's body (Pepper's height), metres.
pub const ROBOT_HEIGHT_M: f64 = 1.2;
/// Height of the walls, metres.
pub const WALL_HEIGHT_M: f64 = 2.7;
/// Plan grid resolution, metres.
pub const CELL_M: f64 = 0.05;
/// Material index meaning "the wall finish of the room in front of this face".
pub const WALL_MAT: u16 = u16::MAX;

/// An axis-aligned rectangle on the floor.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Rect {
    pub x0: f64,
    pub y0: f64,
    pub x1: f64,
    pub y1: f64,
}

impl Rect {
    pub fn new(x0: f64, y0: f64, x1: f64, y1: f64) -> Rect {
        Rect {
            x0: x0.min(x1),
            y0: y0.min(y1),
            x1: x0.max(x1),
            y1: y0.max(y1),
        }
    }
    pub fn w(&self) -> f64 {
        self.x1 - self.x0
    }
    pub fn h(&self) -> f64 {
        self.y1 - self.y0
    }
    pub fn area(&self) -> f64 {
        self.w() * self.h()
    }
    pub fn contains(&self, p: [f64; 2]) -> bool {
        p[0] >= self.x0 && p[0] <= self.x1 && p[1] >= self.y0 && p[1] <= self.y1
    }
    pub fn grown(&self, m: f64) -> Rect {
        Rect::new(self.x0 - m, self.y0 - m, self.x1 + m, self.y1 + m)
    }
    pub fn intersects(&self, o: &Rect) -> bool {
        self.x0 < o.x1 && o.x0 < self.x1 && self.y0 < o.y1 && o.y0 < self.y1
    }
    fn snapped(&self) -> Rect {
        let s = |v: f64| (v / CELL_M).round() * CELL_M;
        Rect::new(s(self.x0), s(self.y0), s(self.x1), s(self.y1))
    }
}

/// A room or corridor of the plan.
#[derive(Clone, Debug)]
pub struct Room {
    pub rect: Rect,
    pub corridor: bool,
    /// Floor material index.
    pub floor: u16,
    /// Wall finish material index.
    pub wall: u16,
    /// Indices into [`World::lights`] of this room's ceiling lights.
    pub lights: Vec<u16>,
}

/// A doorway through a wall, belonging (for its floor and light) to `room`.
#[derive(Clone, Copy, Debug)]
pub struct Doorway {
    pub rect: Rect,
    pub room: usize,
    /// `true` when the wall is open along the whole shared side.
    pub open_plan: bool,
}

/// What kind of thing a primitive belongs to.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PrimClass {
    Wall,
    Object,
}

/// A drawable primitive with its materials: `[sides, top, front]` (front = local +x face of
/// boxes; other shapes use `sides` and `top`).
#[derive(Clone, Debug)]
pub struct Prim {
    pub shape: Shape,
    pub mats: [u16; 3],
    pub class: PrimClass,
    /// Room whose lights illuminate it.
    pub room: u8,
}

/// A footprint that blocks the robot.
#[derive(Clone, Debug)]
pub struct Blocker {
    pub fp: Footprint,
    pub lo: [f64; 2],
    pub hi: [f64; 2],
    /// Raised off the floor (floor visible below it: table tops, seats, radiators).
    pub overhang: bool,
    /// Bottom and top of the primitive, metres above the floor.
    pub z: [f64; 2],
}

impl Blocker {
    /// Distance from `p` to the blocker's bounding box (0 inside it): a cheap lower bound of
    /// the distance to its footprint, for skipping far blockers.
    pub fn box_distance(&self, p: [f64; 2]) -> f64 {
        let dx = (self.lo[0] - p[0]).max(p[0] - self.hi[0]).max(0.0);
        let dy = (self.lo[1] - p[1]).max(p[1] - self.hi[1]).max(0.0);
        dx.hypot(dy)
    }
}

/// A ceiling light.
#[derive(Clone, Copy, Debug)]
pub struct Light {
    pub p: [f32; 3],
    /// Linear RGB intensity.
    pub color: [f32; 3],
}

/// Knobs of world generation.
#[derive(Clone, Debug)]
pub struct WorldConfig {
    /// Floor texture resolution (texels per side).
    pub floor_res: usize,
    pub wall_res: usize,
    pub object_res: usize,
    /// Multiplies the number of objects per room.
    pub clutter: f64,
}

impl Default for WorldConfig {
    fn default() -> Self {
        WorldConfig {
            floor_res: 512,
            wall_res: 256,
            object_res: 128,
            clutter: 1.0,
        }
    }
}

/// The 5 cm plan grid: room index per cell (255 = solid) and the floor's irradiance.
#[derive(Clone, Debug)]
pub struct Grid {
    pub x0: f64,
    pub y0: f64,
    pub w: usize,
    pub h: usize,
    pub room: Vec<u8>,
    /// Floor irradiance (lights and ambient occlusion), linear RGB.
    pub light: Vec<[f32; 3]>,
}

impl Grid {
    #[inline]
    fn cell(&self, x: f64, y: f64) -> Option<(usize, usize)> {
        let i = ((x - self.x0) / CELL_M).floor();
        let j = ((y - self.y0) / CELL_M).floor();
        (i >= 0.0 && j >= 0.0 && (i as usize) < self.w && (j as usize) < self.h)
            .then_some((i as usize, j as usize))
    }
    /// Room index of the point, or `None` in solid areas and outside.
    #[inline]
    pub fn room_at(&self, x: f64, y: f64) -> Option<usize> {
        let (i, j) = self.cell(x, y)?;
        let r = self.room[j * self.w + i];
        (r != 255).then_some(r as usize)
    }
    /// Room index at `(x, y)` in single precision (the renderer's hot path).
    #[inline]
    pub fn room_at_f32(&self, x: f32, y: f32) -> Option<usize> {
        let inv = (1.0 / CELL_M) as f32;
        let fi = (x - self.x0 as f32) * inv;
        let fj = (y - self.y0 as f32) * inv;
        if fi < 0.0 || fj < 0.0 {
            return None;
        }
        let (i, j) = (fi as usize, fj as usize);
        if i >= self.w || j >= self.h {
            return None;
        }
        let r = self.room[j * self.w + i];
        (r != 255).then_some(r as usize)
    }

    /// Bilinear floor irradiance at `(x, y)`.
    #[inline]
    pub fn irradiance(&self, x: f32, y: f32) -> [f32; 3] {
        let inv = (1.0 / CELL_M) as f32;
        let fx = ((x - self.x0 as f32) * inv - 0.5).clamp(0.0, self.w as f32 - 1.001);
        let fy = ((y - self.y0 as f32) * inv - 0.5).clamp(0.0, self.h as f32 - 1.001);
        let (i, j) = (fx as usize, fy as usize);
        let (a, b) = (fx - i as f32, fy - j as f32);
        let i1 = (i + 1).min(self.w - 1);
        let j1 = (j + 1).min(self.h - 1);
        let l = &self.light;
        let mut out = [0.0; 3];
        for k in 0..3 {
            let top = l[j * self.w + i][k] * (1.0 - a) + l[j * self.w + i1][k] * a;
            let bot = l[j1 * self.w + i][k] * (1.0 - a) + l[j1 * self.w + i1][k] * a;
            out[k] = top * (1.0 - b) + bot * b;
        }
        out
    }
}

/// A generated indoor world.
#[derive(Clone, Debug)]
pub struct World {
    pub seed: u64,
    pub rooms: Vec<Room>,
    pub doorways: Vec<Doorway>,
    pub prims: Vec<Prim>,
    pub blockers: Vec<Blocker>,
    /// Indices of the overhanging blockers.
    pub overhangs: Vec<usize>,
    pub materials: Vec<Material>,
    pub lights: Vec<Light>,
    /// Light that reaches everywhere (linear RGB).
    pub ambient: [f32; 3],
    pub grid: Grid,
    /// Wall thickness of this world, metres.
    pub wall_thickness: f64,
}

/// One object before it is placed: parts in local coordinates (x forward).
struct Proto {
    parts: Vec<(Part, [u16; 3])>,
    /// Half sizes of the local bounding rectangle.
    half: [f64; 2],
    /// Round objects: footprint radius for placement.
    round: Option<f64>,
}

enum Part {
    Box {
        c: [f64; 2],
        h: [f64; 2],
        z0: f64,
        z1: f64,
    },
    Cyl {
        c: [f64; 2],
        r: f64,
        z0: f64,
        z1: f64,
    },
    Sph {
        c: [f64; 3],
        r: f64,
    },
}

impl World {
    /// A world from `seed` with the default configuration.
    pub fn generate(seed: u64) -> World {
        World::generate_with(seed, &WorldConfig::default())
    }

    /// A world from `seed`.
    pub fn generate_with(seed: u64, cfg: &WorldConfig) -> World {
        let mut rng = Pcg64Mcg::seed_from_u64(seed ^ 0x5157_4f52_4c44);
        let t = (rng.random_range(0.1..0.25f64) / CELL_M).round() * CELL_M;
        let (rects, doors) = grow_plan(&mut rng, t);
        let mut w = World::from_plan(seed, rects, doors, t);
        w.furnish(&mut rng, cfg);
        w
    }

    /// A bare world from explicit rooms and doorways (tests and hand-built scenes); add
    /// objects with [`World::add_box`] / [`World::add_cylinder`] and call [`World::finish`].
    pub fn from_plan(seed: u64, rooms: Vec<(Rect, bool)>, doors: Vec<Doorway>, t: f64) -> World {
        let all: Vec<Rect> = rooms
            .iter()
            .map(|r| r.0)
            .chain(doors.iter().map(|d| d.rect))
            .collect();
        let mut lo = [f64::INFINITY; 2];
        let mut hi = [f64::NEG_INFINITY; 2];
        for r in &all {
            lo = [lo[0].min(r.x0), lo[1].min(r.y0)];
            hi = [hi[0].max(r.x1), hi[1].max(r.y1)];
        }
        let margin = 0.5;
        let x0 = ((lo[0] - margin) / CELL_M).floor() * CELL_M;
        let y0 = ((lo[1] - margin) / CELL_M).floor() * CELL_M;
        let gw = ((hi[0] + margin - x0) / CELL_M).ceil() as usize;
        let gh = ((hi[1] + margin - y0) / CELL_M).ceil() as usize;
        let mut room = vec![255u8; gw * gh];
        let mut paint = |r: &Rect, id: u8| {
            let i0 = ((r.x0 - x0) / CELL_M).round() as usize;
            let i1 = ((r.x1 - x0) / CELL_M).round() as usize;
            let j0 = ((r.y0 - y0) / CELL_M).round() as usize;
            let j1 = ((r.y1 - y0) / CELL_M).round() as usize;
            for j in j0..j1.min(gh) {
                for i in i0..i1.min(gw) {
                    room[j * gw + i] = id;
                }
            }
        };
        for (k, r) in rooms.iter().enumerate() {
            paint(&r.0, k as u8);
        }
        for d in &doors {
            paint(&d.rect, d.room as u8);
        }
        let grid = Grid {
            x0,
            y0,
            w: gw,
            h: gh,
            room,
            light: vec![[1.0; 3]; gw * gh],
        };
        let mut w = World {
            seed,
            rooms: rooms
                .iter()
                .map(|&(rect, corridor)| Room {
                    rect,
                    corridor,
                    floor: 0,
                    wall: 0,
                    lights: Vec::new(),
                })
                .collect(),
            doorways: doors,
            prims: Vec::new(),
            blockers: Vec::new(),
            overhangs: Vec::new(),
            materials: Vec::new(),
            lights: Vec::new(),
            ambient: [0.3; 3],
            grid,
            wall_thickness: t,
        };
        w.build_walls();
        w
    }

    /// Solid cells within 25 cm of open space become wall boxes (greedy rectangles).
    fn build_walls(&mut self) {
        let (gw, gh) = (self.grid.w, self.grid.h);
        let open: Vec<bool> = self.grid.room.iter().map(|&r| r != 255).collect();
        let k = 5usize;
        // Separable dilation of the open mask.
        let mut tmp = vec![false; gw * gh];
        for j in 0..gh {
            for i in 0..gw {
                let a = i.saturating_sub(k);
                let b = (i + k).min(gw - 1);
                tmp[j * gw + i] = (a..=b).any(|x| open[j * gw + x]);
            }
        }
        let mut band = vec![false; gw * gh];
        for j in 0..gh {
            let a = j.saturating_sub(k);
            let b = (j + k).min(gh - 1);
            for i in 0..gw {
                band[j * gw + i] = !open[j * gw + i] && (a..=b).any(|y| tmp[y * gw + i]);
            }
        }
        for j in 0..gh {
            for i in 0..gw {
                if !band[j * gw + i] {
                    continue;
                }
                let mut i1 = i;
                while i1 + 1 < gw && band[j * gw + i1 + 1] {
                    i1 += 1;
                }
                let mut j1 = j;
                while j1 + 1 < gh && (i..=i1).all(|x| band[(j1 + 1) * gw + x]) {
                    j1 += 1;
                }
                for y in j..=j1 {
                    for x in i..=i1 {
                        band[y * gw + x] = false;
                    }
                }
                let r = Rect::new(
                    self.grid.x0 + i as f64 * CELL_M,
                    self.grid.y0 + j as f64 * CELL_M,
                    self.grid.x0 + (i1 + 1) as f64 * CELL_M,
                    self.grid.y0 + (j1 + 1) as f64 * CELL_M,
                );
                self.prims.push(Prim {
                    shape: Shape::cuboid(
                        [(r.x0 + r.x1) / 2.0, (r.y0 + r.y1) / 2.0],
                        [r.w() / 2.0, r.h() / 2.0],
                        0.0,
                        WALL_HEIGHT_M,
                        0.0,
                    ),
                    mats: [WALL_MAT; 3],
                    class: PrimClass::Wall,
                    room: 0,
                });
            }
        }
    }

    /// Adds a material, returning its index.
    pub fn add_material(&mut self, m: Material) -> u16 {
        self.materials.push(m);
        (self.materials.len() - 1) as u16
    }

    /// Adds an oriented box object (yaw in radians).
    pub fn add_box(&mut self, c: [f64; 2], h: [f64; 2], z: (f64, f64), yaw: f64, mats: [u16; 3]) {
        let room = self.grid.room_at(c[0], c[1]).unwrap_or(0) as u8;
        self.prims.push(Prim {
            shape: Shape::cuboid(c, h, z.0, z.1, yaw),
            mats,
            class: PrimClass::Object,
            room,
        });
    }

    /// Adds a vertical cylinder object.
    pub fn add_cylinder(&mut self, c: [f64; 2], r: f64, z: (f64, f64), mats: [u16; 3]) {
        let room = self.grid.room_at(c[0], c[1]).unwrap_or(0) as u8;
        self.prims.push(Prim {
            shape: Shape::Cylinder {
                c: [c[0] as f32, c[1] as f32],
                r: r as f32,
                z0: z.0 as f32,
                z1: z.1 as f32,
            },
            mats,
            class: PrimClass::Object,
            room,
        });
    }

    /// Derives the blockers and the floor light map from the primitives and lights. Call after
    /// the last primitive or light was added (generation does).
    pub fn finish(&mut self) {
        if self.materials.is_empty() {
            let f = self.add_material(Material {
                tex: texture::Texture::solid([0.4, 0.4, 0.4]),
                specular: 0.0,
                shininess: 1.0,
                kind: "plain",
            });
            for r in &mut self.rooms {
                r.floor = f;
                r.wall = f;
            }
        }
        self.blockers = self
            .prims
            .iter()
            .filter_map(|p| blocker_of(&p.shape))
            .collect();
        self.overhangs = (0..self.blockers.len())
            .filter(|&i| self.blockers[i].overhang)
            .collect();
        self.bake_light();
    }

    fn bake_light(&mut self) {
        let g = &mut self.grid;
        let (gw, gh) = (g.w, g.h);
        let mut ao = vec![1.0f32; gw * gh];
        for b in &self.blockers {
            let reach = if b.overhang { 0.25 } else { 0.3 };
            let i0 = (((b.lo[0] - reach - g.x0) / CELL_M).floor().max(0.0)) as usize;
            let j0 = (((b.lo[1] - reach - g.y0) / CELL_M).floor().max(0.0)) as usize;
            let i1 = (((b.hi[0] + reach - g.x0) / CELL_M).ceil() as usize).min(gw);
            let j1 = (((b.hi[1] + reach - g.y0) / CELL_M).ceil() as usize).min(gh);
            for j in j0..j1 {
                for i in i0..i1 {
                    if g.room[j * gw + i] == 255 {
                        continue;
                    }
                    let p = [
                        g.x0 + (i as f64 + 0.5) * CELL_M,
                        g.y0 + (j as f64 + 0.5) * CELL_M,
                    ];
                    let d = b.fp.distance(p) as f32;
                    let k = if b.overhang {
                        1.0 - 0.5 * (1.0 - (d / 0.2).min(1.0)).powi(2)
                    } else {
                        1.0 - 0.45 * (-d / 0.07).exp()
                    };
                    ao[j * gw + i] *= k;
                }
            }
        }
        for j in 0..gh {
            for i in 0..gw {
                let r = g.room[j * gw + i];
                if r == 255 {
                    g.light[j * gw + i] = [0.0; 3];
                    continue;
                }
                let p = [
                    (g.x0 + (i as f64 + 0.5) * CELL_M) as f32,
                    (g.y0 + (j as f64 + 0.5) * CELL_M) as f32,
                ];
                let mut e = self.ambient;
                for &li in &self.rooms[r as usize].lights {
                    let l = self.lights[li as usize];
                    let (dx, dy, dz) = (l.p[0] - p[0], l.p[1] - p[1], l.p[2]);
                    let r2 = dx * dx + dy * dy + dz * dz;
                    let k = dz / (r2 * r2.sqrt());
                    for c in 0..3 {
                        e[c] += l.color[c] * k;
                    }
                }
                let a = ao[j * gw + i];
                g.light[j * gw + i] = [e[0] * a, e[1] * a, e[2] * a];
            }
        }
    }

    /// Distance from `p` to the nearest blocker.
    pub fn clearance(&self, p: [f64; 2]) -> f64 {
        let mut best = f64::INFINITY;
        for b in &self.blockers {
            if b.box_distance(p) < best {
                best = best.min(b.fp.distance(p));
            }
        }
        best
    }

    /// Whether point `p` lies under an overhanging blocker (table top, seat, radiator).
    #[inline]
    pub fn under_overhang(&self, p: [f64; 2]) -> bool {
        self.overhangs.iter().any(|&i| {
            let b = &self.blockers[i];
            p[0] >= b.lo[0]
                && p[0] <= b.hi[0]
                && p[1] >= b.lo[1]
                && p[1] <= b.hi[1]
                && b.fp.distance(p) == 0.0
        })
    }

    /// Whether the robot (a disc of radius `r`) can stand at `p` inside the plan.
    pub fn is_free(&self, p: [f64; 2], r: f64) -> bool {
        self.grid.room_at(p[0], p[1]).is_some() && self.clearance(p) > r
    }

    /// Free distance for each heading of [`crate::nav::HEADINGS_DEG`] from `pose`: how far a
    /// [`crate::nav::CORRIDOR_WIDTH_M`]-wide corridor centred on the robot extends before it
    /// touches a blocker, capped at [`crate::nav::FREE_CAP_M`].
    pub fn free_space(&self, pose: &Pose) -> crate::nav::FreeSpace {
        self.free_space_where(pose, |_, _| true)
    }

    /// The free distances that the left camera of `rig` can show from `pose`: as
    /// [`World::free_space`], but a blocker counts for a heading only if some part of it inside
    /// that heading's corridor (its outline there, 5 cm apart, from its bottom to its top in
    /// 5 cm steps) projects into the image. Occlusion is not modelled (a blocker hidden behind
    /// a nearer one is counted, but the nearer one decides). Where this gives another label
    /// than [`World::free_space`], the label is decided by what the camera cannot see: a low
    /// obstacle in the blind zone under the view, or one beside it (the outer halves of the
    /// +-30 deg corridors lie outside a 61 deg field of view).
    pub fn free_space_shown(&self, pose: &Pose, rig: &crate::rig::Rig) -> crate::nav::FreeSpace {
        use crate::nav::CORRIDOR_WIDTH_M;
        let o = [pose.x, pose.y];
        let (s, c) = pose.yaw_deg.to_radians().sin_cos();
        let (w, h) = (rig.width as f64, rig.height as f64);
        let shown = |q: [f64; 2], z: [f64; 2]| {
            let (dx, dy) = (q[0] - o[0], q[1] - o[1]);
            let (fwd, left) = (c * dx + s * dy, -s * dx + c * dy);
            let steps = (((z[1] - z[0]) / 0.05).ceil() as usize).max(1);
            (0..=steps).any(|k| {
                let zk = z[0] + (z[1] - z[0]) * k as f64 / steps as f64;
                rig.project([fwd, left, zk])
                    .is_some_and(|(u, v, _)| (0.0..w).contains(&u) && (0.0..h).contains(&v))
            })
        };
        self.free_space_where(pose, |b, dir| {
            b.fp.corridor_outline(o, dir, CORRIDOR_WIDTH_M / 2.0, 0.05)
                .into_iter()
                .any(|q| shown(q, b.z))
        })
    }

    /// The free distance per heading counting only the blockers for which `counts(blocker,
    /// heading direction)` holds; asked only of a blocker that would lower the distance.
    fn free_space_where(
        &self,
        pose: &Pose,
        counts: impl Fn(&Blocker, [f64; 2]) -> bool,
    ) -> crate::nav::FreeSpace {
        use crate::nav::{CORRIDOR_WIDTH_M, FREE_CAP_M, HEADINGS_DEG};
        let o = [pose.x, pose.y];
        let reach = FREE_CAP_M + CORRIDOR_WIDTH_M;
        let near: Vec<&Blocker> = self
            .blockers
            .iter()
            .filter(|b| b.box_distance(o) <= reach)
            .collect();
        let mut out = [0f32; 7];
        for (k, &deg) in HEADINGS_DEG.iter().enumerate() {
            let dir = pose.turned(deg as f64).dir();
            let mut f = FREE_CAP_M;
            for b in &near {
                if let Some(t) = b.fp.corridor_hit(o, dir, CORRIDOR_WIDTH_M / 2.0)
                    && t < f
                    && counts(b, dir)
                {
                    f = t;
                }
            }
            out[k] = f as f32;
        }
        out
    }

    /// Slides a disc of radius `r` from `p` along unit `dir` for up to `dist` metres: the
    /// distance travelled and whether it stopped at a contact.
    pub fn sweep(&self, p: [f64; 2], dir: [f64; 2], dist: f64, r: f64) -> (f64, bool) {
        let mut best = dist;
        let mut hit = false;
        let reach = dist + r;
        for b in &self.blockers {
            if b.box_distance(p) > reach {
                continue;
            }
            if let Some(t) = b.fp.disc_sweep_hit(p, dir, r)
                && t <= best
            {
                best = t;
                hit = true;
            }
        }
        if hit {
            // Stop a hair before contact so the robot never overlaps the obstacle.
            best = (best - 1e-6).max(0.0);
        }
        (best, hit)
    }

    /// Plan bounds (grid extent).
    pub fn bounds(&self) -> Rect {
        Rect::new(
            self.grid.x0,
            self.grid.y0,
            self.grid.x0 + self.grid.w as f64 * CELL_M,
            self.grid.y0 + self.grid.h as f64 * CELL_M,
        )
    }

    /// A short description for logs.
    pub fn describe(&self) -> String {
        let corridors = self.rooms.iter().filter(|r| r.corridor).count();
        let objects = self
            .prims
            .iter()
            .filter(|p| p.class == PrimClass::Object)
            .count();
        let floors: Vec<&str> = self
            .rooms
            .iter()
            .map(|r| self.materials[r.floor as usize].kind)
            .collect();
        format!(
            "world {}: {} rooms + {} corridors, {} doorways, {} object parts, floors {:?}",
            self.seed,
            self.rooms.len() - corridors,
            corridors,
            self.doorways.len(),
            objects,
            floors
        )
    }

    // -----------------------------------------------------------------------------------------
    // Furnishing

    fn furnish(&mut self, rng: &mut Pcg64Mcg, cfg: &WorldConfig) {
        // Materials: floors and wall finishes, often shared between rooms.
        let n = self.rooms.len();
        let main_floor = self.add_material(texture::floor(rng, cfg.floor_res));
        let corr_floor = self.add_material(texture::floor(rng, cfg.floor_res));
        let main_wall = self.add_material(texture::wall(rng, cfg.wall_res));
        for k in 0..n {
            let corridor = self.rooms[k].corridor;
            self.rooms[k].floor = if corridor {
                corr_floor
            } else if k == 0 || rng.random_bool(0.5) {
                main_floor
            } else {
                let m = texture::floor(rng, cfg.floor_res);
                self.add_material(m)
            };
            self.rooms[k].wall = if rng.random_bool(0.6) {
                main_wall
            } else {
                let m = texture::wall(rng, cfg.wall_res);
                self.add_material(m)
            };
        }

        // Lighting: colour temperature per world, brightness per room.
        let warm = rng.random_range(0.0..1.0f32);
        let temp = [1.0, 0.9 + 0.08 * (1.0 - warm), 0.75 + 0.25 * (1.0 - warm)];
        let amb = rng.random_range(0.08..0.35f32);
        self.ambient = [amb * temp[0], amb * temp[1], amb * temp[2]];
        for k in 0..n {
            let r = self.rooms[k].rect;
            let z = rng.random_range(2.4..3.0f32);
            // At most about five lights per room: each pixel loops over its room's lights.
            let spacing = rng.random_range(2.0..3.5f64).max((r.area() / 5.0).sqrt());
            let nx = (r.w() / spacing).ceil().max(1.0) as usize;
            let ny = (r.h() / spacing).ceil().max(1.0) as usize;
            let power = rng.random_range(0.6..2.5f32) * z * z;
            let tint = rng.random_range(0.9..1.1f32);
            for i in 0..nx {
                for j in 0..ny {
                    if rng.random_bool(0.1) {
                        continue; // a dead bulb
                    }
                    let p = [
                        (r.x0 + (i as f64 + 0.5) * r.w() / nx as f64) as f32,
                        (r.y0 + (j as f64 + 0.5) * r.h() / ny as f64) as f32,
                        z,
                    ];
                    let c = [
                        power * temp[0] * tint,
                        power * temp[1],
                        power * temp[2] / tint,
                    ];
                    self.lights.push(Light { p, color: c });
                    let li = (self.lights.len() - 1) as u16;
                    self.rooms[k].lights.push(li);
                }
            }
        }

        let mut occupied: Vec<Footprint> = Vec::new();
        // Keep doorways passable: nothing within 0.8 m of a doorway's centre.
        let keep_clear: Vec<Footprint> = self
            .doorways
            .iter()
            .map(|d| Footprint::Circle {
                c: [(d.rect.x0 + d.rect.x1) / 2.0, (d.rect.y0 + d.rect.y1) / 2.0],
                r: 0.8 + d.rect.w().max(d.rect.h()) * 0.25,
            })
            .collect();

        self.door_trims(rng, cfg, &mut occupied);

        for k in 0..n {
            let room = self.rooms[k].clone();
            let r = room.rect;
            // Things on the walls first.
            let n_wall = (r.w() + r.h()) * if room.corridor { 0.5 } else { 0.35 };
            for _ in 0..rng.random_range(0..=(n_wall as usize).max(1)) {
                let kind = match rng.random_range(0..10) {
                    0..=3 => "poster",
                    4 | 5 => "door",
                    6 | 7 => "shelf",
                    8 => "cabinet",
                    _ => "radiator",
                };
                let proto = self.wall_proto(rng, cfg, kind);
                self.place_on_wall(rng, k, proto, &mut occupied, &keep_clear);
            }
            // Free-standing objects.
            let density = rng.random_range(0.0..0.35) * cfg.clutter;
            let area = r.area();
            let count = ((area * density) as usize).min(14)
                + if room.corridor {
                    0
                } else {
                    rng.random_range(0..2)
                };
            for _ in 0..count {
                let kind = match rng.random_range(0..20) {
                    0..=4 => "box",
                    5..=7 => "table",
                    8..=10 => "chair",
                    11..=13 => "person",
                    14..=16 => "plant",
                    17 => "bin",
                    18 => "pillar",
                    _ => "sofa",
                };
                if kind == "table" {
                    self.place_table_set(rng, cfg, k, &mut occupied, &keep_clear);
                } else {
                    let proto = self.free_proto(rng, cfg, kind, k);
                    let corner = kind == "plant" && rng.random_bool(0.5);
                    self.place_free(rng, k, proto, &mut occupied, &keep_clear, corner);
                }
            }
        }
        self.finish();
    }

    fn door_trims(&mut self, rng: &mut Pcg64Mcg, cfg: &WorldConfig, occupied: &mut Vec<Footprint>) {
        let trim = match rng.random_range(0..3) {
            0 => texture::surface(rng, Surface::Wood, cfg.object_res),
            1 => texture::surface(rng, Surface::Metal, cfg.object_res),
            _ => texture::surface(rng, Surface::Laminate, cfg.object_res),
        };
        let trim = self.add_material(trim);
        let doors = self.doorways.clone();
        for d in doors {
            if d.open_plan {
                continue;
            }
            let r = d.rect;
            // The wall runs across the thin side of the doorway.
            let along_y = r.w() < r.h();
            let tw = 0.05;
            let (h, jambs) = if along_y {
                (
                    [r.w() / 2.0 + 0.02, tw / 2.0],
                    [
                        [(r.x0 + r.x1) / 2.0, r.y0 - tw / 2.0 + 0.01],
                        [(r.x0 + r.x1) / 2.0, r.y1 + tw / 2.0 - 0.01],
                    ],
                )
            } else {
                (
                    [tw / 2.0, r.h() / 2.0 + 0.02],
                    [
                        [r.x0 - tw / 2.0 + 0.01, (r.y0 + r.y1) / 2.0],
                        [r.x1 + tw / 2.0 - 0.01, (r.y0 + r.y1) / 2.0],
                    ],
                )
            };
            for c in jambs {
                self.add_box(c, h, (0.0, 2.1), 0.0, [trim; 3]);
            }
            // Sometimes an open door leaf swung against the wall of the owning room.
            if rng.random_bool(0.35) {
                let leaf_m = texture::surface(rng, Surface::Door, cfg.object_res);
                let leaf = self.add_material(leaf_m);
                let width = if along_y { r.h() } else { r.w() } - 0.04;
                let owner = self.rooms[d.room].rect;
                let thick = 0.04;
                let (c, hh) = if along_y {
                    // Wall along y at x in [r.x0, r.x1]; swing into the owner's side.
                    let into_pos = owner.x0 >= r.x1 - 1e-9;
                    let xw = if into_pos { r.x1 } else { r.x0 };
                    let sgn = if into_pos { 1.0 } else { -1.0 };
                    let yh = if rng.random_bool(0.5) {
                        r.y0 + 0.03
                    } else {
                        r.y1 - 0.03 - thick
                    };
                    (
                        [xw + sgn * width / 2.0, yh + thick / 2.0],
                        [width / 2.0, thick / 2.0],
                    )
                } else {
                    let into_pos = owner.y0 >= r.y1 - 1e-9;
                    let yw = if into_pos { r.y1 } else { r.y0 };
                    let sgn = if into_pos { 1.0 } else { -1.0 };
                    let xh = if rng.random_bool(0.5) {
                        r.x0 + 0.03
                    } else {
                        r.x1 - 0.03 - thick
                    };
                    (
                        [xh + thick / 2.0, yw + sgn * width / 2.0],
                        [thick / 2.0, width / 2.0],
                    )
                };
                let fp = Footprint::rect(c, hh, 0.0);
                if self.footprint_inside_plan(&fp) {
                    self.add_box(c, hh, (0.01, 2.0), 0.0, [leaf; 3]);
                    occupied.push(fp);
                }
            }
        }
    }

    /// Whether the footprint lies wholly on open floor.
    fn footprint_inside_plan(&self, fp: &Footprint) -> bool {
        let (lo, hi) = fp.bounds();
        let mut x = lo[0] + 0.005;
        while x <= hi[0] - 0.005 + 1e-9 {
            let mut y = lo[1] + 0.005;
            while y <= hi[1] - 0.005 + 1e-9 {
                if fp.distance([x, y]) == 0.0 && self.grid.room_at(x, y).is_none() {
                    return false;
                }
                y += CELL_M / 2.0;
            }
            x += CELL_M / 2.0;
        }
        true
    }

    fn wall_proto(&mut self, rng: &mut Pcg64Mcg, cfg: &WorldConfig, kind: &str) -> Proto {
        let res = cfg.object_res;
        match kind {
            "poster" => {
                let m_ = texture::surface(rng, Surface::Poster, res);
                let m = self.add_material(m_);
                let w = rng.random_range(0.4..1.2);
                let h = rng.random_range(0.4..1.0);
                let z0 = rng.random_range(0.45..1.05);
                let d = 0.006;
                Proto {
                    parts: vec![(
                        Part::Box {
                            c: [0.0, 0.0],
                            h: [d / 2.0, w / 2.0],
                            z0,
                            z1: z0 + h,
                        },
                        [m, m, m],
                    )],
                    half: [d / 2.0, w / 2.0],
                    round: None,
                }
            }
            "door" => {
                let m_ = texture::surface(rng, Surface::Door, res);
                let m = self.add_material(m_);
                let w = rng.random_range(0.8..1.0);
                let d = 0.03;
                Proto {
                    parts: vec![(
                        Part::Box {
                            c: [0.0, 0.0],
                            h: [d / 2.0, w / 2.0],
                            z0: 0.0,
                            z1: 2.05,
                        },
                        [m, m, m],
                    )],
                    half: [d / 2.0, w / 2.0],
                    round: None,
                }
            }
            "shelf" => {
                let body_s = if rng.random_bool(0.6) {
                    Surface::Wood
                } else {
                    Surface::Laminate
                };
                let body_m = texture::surface(rng, body_s, res);
                let body = self.add_material(body_m);
                let books_m = texture::surface(rng, Surface::Books, res * 2);
                let books = self.add_material(books_m);
                let w = rng.random_range(0.6..1.8);
                let d = rng.random_range(0.25..0.45);
                let h = rng.random_range(0.8..2.0);
                let legs = rng.random_bool(0.3);
                let z0 = if legs {
                    rng.random_range(0.08..0.15)
                } else {
                    0.0
                };
                let mut parts = vec![(
                    Part::Box {
                        c: [0.0, 0.0],
                        h: [d / 2.0, w / 2.0],
                        z0,
                        z1: h,
                    },
                    [body, body, books],
                )];
                if legs {
                    for (sx, sy) in [(-1.0, -1.0), (1.0, -1.0), (-1.0, 1.0), (1.0, 1.0)] {
                        parts.push((
                            Part::Box {
                                c: [sx * (d / 2.0 - 0.02), sy * (w / 2.0 - 0.02)],
                                h: [0.02, 0.02],
                                z0: 0.0,
                                z1: z0,
                            },
                            [body; 3],
                        ));
                    }
                }
                Proto {
                    parts,
                    half: [d / 2.0, w / 2.0],
                    round: None,
                }
            }
            "cabinet" => {
                let s = if rng.random_bool(0.5) {
                    Surface::Laminate
                } else {
                    Surface::Metal
                };
                let m_ = texture::surface(rng, s, res);
                let m = self.add_material(m_);
                let fr_ = texture::surface(rng, Surface::Door, res);
                let fr = self.add_material(fr_);
                let w = rng.random_range(0.4..1.4);
                let d = rng.random_range(0.35..0.6);
                let h = rng.random_range(0.6..1.2);
                Proto {
                    parts: vec![(
                        Part::Box {
                            c: [0.0, 0.0],
                            h: [d / 2.0, w / 2.0],
                            z0: 0.0,
                            z1: h,
                        },
                        [m, m, if rng.random_bool(0.6) { fr } else { m }],
                    )],
                    half: [d / 2.0, w / 2.0],
                    round: None,
                }
            }
            _ => {
                let m_ = texture::surface(rng, Surface::Radiator, res);
                let m = self.add_material(m_);
                let w = rng.random_range(0.6..1.6);
                let d = rng.random_range(0.07..0.12);
                let z0 = rng.random_range(0.1..0.2);
                let z1 = rng.random_range(0.5..0.8);
                Proto {
                    parts: vec![(
                        Part::Box {
                            c: [0.0, 0.0],
                            h: [d / 2.0, w / 2.0],
                            z0,
                            z1,
                        },
                        [m, m, m],
                    )],
                    half: [d / 2.0, w / 2.0],
                    round: None,
                }
            }
        }
    }

    fn free_proto(
        &mut self,
        rng: &mut Pcg64Mcg,
        cfg: &WorldConfig,
        kind: &str,
        room: usize,
    ) -> Proto {
        let res = cfg.object_res;
        let mat = |w: &mut World, rng: &mut Pcg64Mcg, s: Surface, r: usize| {
            let m = texture::surface(rng, s, r);
            w.add_material(m)
        };
        match kind {
            "box" => {
                let s = match rng.random_range(0..4) {
                    0 | 1 => Surface::Cardboard,
                    2 => Surface::Plastic,
                    _ => Surface::Wood,
                };
                let m = mat(self, rng, s, res);
                let hx = rng.random_range(0.12..0.45);
                let hy = rng.random_range(0.12..0.45);
                let h = rng.random_range(0.15..0.9);
                let mut parts = vec![(
                    Part::Box {
                        c: [0.0, 0.0],
                        h: [hx, hy],
                        z0: 0.0,
                        z1: h,
                    },
                    [m, m, m],
                )];
                if rng.random_bool(0.3) {
                    let m2 = mat(self, rng, Surface::Cardboard, res);
                    let (ax, ay) = (
                        hx * rng.random_range(0.5..0.95),
                        hy * rng.random_range(0.5..0.95),
                    );
                    parts.push((
                        Part::Box {
                            c: [
                                rng.random_range(-0.3..0.3) * (hx - ax),
                                rng.random_range(-0.3..0.3) * (hy - ay),
                            ],
                            h: [ax, ay],
                            z0: h,
                            z1: h + rng.random_range(0.1..0.5),
                        },
                        [m2, m2, m2],
                    ));
                }
                Proto {
                    parts,
                    half: [hx, hy],
                    round: None,
                }
            }
            "chair" => self.chair_proto(rng, cfg, None),
            "person" => {
                let tr = mat(self, rng, Surface::Trousers, res);
                let top = mat(self, rng, Surface::Clothes, res);
                let skin = mat(self, rng, Surface::Skin, 4);
                let shoe = mat(self, rng, Surface::Plastic, 4);
                let leg_r = rng.random_range(0.055..0.08);
                let gap = rng.random_range(0.04..0.16);
                let hip = rng.random_range(0.78..0.95);
                let torso_r = rng.random_range(0.15..0.21);
                let skirt = rng.random_bool(0.15);
                let mut parts = Vec::new();
                for s in [-1.0, 1.0] {
                    let y = s * (leg_r + gap / 2.0);
                    parts.push((
                        Part::Cyl {
                            c: [0.0, y],
                            r: leg_r,
                            z0: 0.06,
                            z1: hip + 0.02,
                        },
                        [tr, tr, tr],
                    ));
                    parts.push((
                        Part::Box {
                            c: [0.04, y],
                            h: [0.13, 0.05],
                            z0: 0.0,
                            z1: 0.07,
                        },
                        [shoe, shoe, shoe],
                    ));
                    // Arms.
                    parts.push((
                        Part::Cyl {
                            c: [0.0, s * (torso_r + 0.05)],
                            r: 0.045,
                            z0: hip - 0.05,
                            z1: hip + 0.55,
                        },
                        [top, top, top],
                    ));
                }
                if skirt {
                    parts.push((
                        Part::Cyl {
                            c: [0.0, 0.0],
                            r: torso_r + 0.03,
                            z0: hip - 0.35,
                            z1: hip + 0.05,
                        },
                        [top, top, top],
                    ));
                }
                parts.push((
                    Part::Cyl {
                        c: [0.0, 0.0],
                        r: torso_r,
                        z0: hip,
                        z1: hip + 0.62,
                    },
                    [top, top, top],
                ));
                parts.push((
                    Part::Sph {
                        c: [0.0, 0.0, hip + 0.78],
                        r: 0.11,
                    },
                    [skin, skin, skin],
                ));
                let rr = torso_r + 0.1;
                Proto {
                    parts,
                    half: [rr, rr],
                    round: Some(rr),
                }
            }
            "plant" => {
                let pot = mat(self, rng, Surface::Pot, res);
                let leaf = mat(self, rng, Surface::Foliage, res);
                let pr = rng.random_range(0.1..0.25);
                let ph = rng.random_range(0.2..0.5);
                let mut parts = vec![(
                    Part::Cyl {
                        c: [0.0, 0.0],
                        r: pr,
                        z0: 0.0,
                        z1: ph,
                    },
                    [pot, pot, pot],
                )];
                let mut rad: f64 = pr;
                if rng.random_bool(0.4) {
                    // A tall plant: stem and crown.
                    let top = rng.random_range(0.9..1.5);
                    let cr = rng.random_range(0.2..0.35);
                    parts.push((
                        Part::Cyl {
                            c: [0.0, 0.0],
                            r: 0.02,
                            z0: ph,
                            z1: top,
                        },
                        [pot, pot, pot],
                    ));
                    parts.push((
                        Part::Sph {
                            c: [0.0, 0.0, top],
                            r: cr,
                        },
                        [leaf, leaf, leaf],
                    ));
                    rad = rad.max(cr);
                } else {
                    for _ in 0..rng.random_range(1..4) {
                        let r = rng.random_range(0.12..0.3);
                        let c = [
                            rng.random_range(-0.08..0.08),
                            rng.random_range(-0.08..0.08),
                            ph + r * rng.random_range(0.4..0.9),
                        ];
                        rad = rad.max(r + c[0].abs().max(c[1].abs()));
                        parts.push((Part::Sph { c, r }, [leaf, leaf, leaf]));
                    }
                }
                Proto {
                    parts,
                    half: [rad, rad],
                    round: Some(rad),
                }
            }
            "bin" => {
                let s = if rng.random_bool(0.5) {
                    Surface::Plastic
                } else {
                    Surface::Metal
                };
                let m = mat(self, rng, s, res);
                let r = rng.random_range(0.12..0.22);
                Proto {
                    parts: vec![(
                        Part::Cyl {
                            c: [0.0, 0.0],
                            r,
                            z0: 0.0,
                            z1: rng.random_range(0.3..0.6),
                        },
                        [m, m, m],
                    )],
                    half: [r, r],
                    round: Some(r),
                }
            }
            "pillar" => {
                let m = self.rooms[room].wall;
                if rng.random_bool(0.5) {
                    let r = rng.random_range(0.15..0.35);
                    Proto {
                        parts: vec![(
                            Part::Cyl {
                                c: [0.0, 0.0],
                                r,
                                z0: 0.0,
                                z1: WALL_HEIGHT_M,
                            },
                            [m, m, m],
                        )],
                        half: [r, r],
                        round: Some(r),
                    }
                } else {
                    let h = rng.random_range(0.15..0.3);
                    Proto {
                        parts: vec![(
                            Part::Box {
                                c: [0.0, 0.0],
                                h: [h, h],
                                z0: 0.0,
                                z1: WALL_HEIGHT_M,
                            },
                            [m, m, m],
                        )],
                        half: [h, h],
                        round: None,
                    }
                }
            }
            _ => {
                // Sofa: seat, back, arms.
                let m = mat(self, rng, Surface::Fabric, res);
                let w = rng.random_range(0.7..1.1);
                let d = rng.random_range(0.38..0.48);
                let seat = rng.random_range(0.38..0.46);
                let back = rng.random_range(0.7..0.9);
                let mut parts = vec![
                    (
                        Part::Box {
                            c: [0.05, 0.0],
                            h: [d - 0.05, w],
                            z0: 0.0,
                            z1: seat,
                        },
                        [m, m, m],
                    ),
                    (
                        Part::Box {
                            c: [-d + 0.1, 0.0],
                            h: [0.1, w],
                            z0: 0.0,
                            z1: back,
                        },
                        [m, m, m],
                    ),
                ];
                for s in [-1.0, 1.0] {
                    parts.push((
                        Part::Box {
                            c: [0.0, s * (w - 0.08)],
                            h: [d, 0.08],
                            z0: 0.0,
                            z1: seat + 0.2,
                        },
                        [m, m, m],
                    ));
                }
                Proto {
                    parts,
                    half: [d, w],
                    round: None,
                }
            }
        }
    }

    fn chair_proto(
        &mut self,
        rng: &mut Pcg64Mcg,
        cfg: &WorldConfig,
        shared: Option<[u16; 2]>,
    ) -> Proto {
        let [seat_m, leg_m] = shared.unwrap_or_else(|| self.chair_mats(rng, cfg));
        let hw = rng.random_range(0.2..0.25);
        let sz = rng.random_range(0.42..0.5);
        let st = rng.random_range(0.03..0.08);
        let mut parts = vec![(
            Part::Box {
                c: [0.0, 0.0],
                h: [hw, hw],
                z0: sz - st,
                z1: sz,
            },
            [seat_m; 3],
        )];
        // Backrest on the local -x side (the chair faces +x).
        parts.push((
            Part::Box {
                c: [-hw + 0.02, 0.0],
                h: [0.02, hw],
                z0: sz + 0.05,
                z1: sz + rng.random_range(0.3..0.5),
            },
            [seat_m; 3],
        ));
        if rng.random_bool(0.35) {
            // Office chair: post and a base disc.
            parts.push((
                Part::Cyl {
                    c: [0.0, 0.0],
                    r: 0.025,
                    z0: 0.06,
                    z1: sz - st,
                },
                [leg_m; 3],
            ));
            parts.push((
                Part::Cyl {
                    c: [0.0, 0.0],
                    r: 0.28,
                    z0: 0.0,
                    z1: 0.06,
                },
                [leg_m; 3],
            ));
            Proto {
                parts,
                half: [0.28, 0.28],
                round: Some(0.28),
            }
        } else {
            let lr = rng.random_range(0.012..0.025);
            for (sx, sy) in [(-1.0, -1.0), (1.0, -1.0), (-1.0, 1.0), (1.0, 1.0)] {
                parts.push((
                    Part::Box {
                        c: [sx * (hw - lr - 0.01), sy * (hw - lr - 0.01)],
                        h: [lr, lr],
                        z0: 0.0,
                        z1: sz - st,
                    },
                    [leg_m; 3],
                ));
            }
            Proto {
                parts,
                half: [hw, hw],
                round: None,
            }
        }
    }

    fn chair_mats(&mut self, rng: &mut Pcg64Mcg, cfg: &WorldConfig) -> [u16; 2] {
        let s = match rng.random_range(0..3) {
            0 => Surface::Fabric,
            1 => Surface::Plastic,
            _ => Surface::Wood,
        };
        let a = texture::surface(rng, s, cfg.object_res);
        let b = texture::surface(rng, Surface::Metal, cfg.object_res);
        [self.add_material(a), self.add_material(b)]
    }

    fn place_table_set(
        &mut self,
        rng: &mut Pcg64Mcg,
        cfg: &WorldConfig,
        room: usize,
        occupied: &mut Vec<Footprint>,
        keep: &[Footprint],
    ) {
        let top_s = if rng.random_bool(0.6) {
            Surface::Wood
        } else {
            Surface::Laminate
        };
        let top_m = texture::surface(rng, top_s, cfg.object_res);
        let top = self.add_material(top_m);
        let leg_s = if rng.random_bool(0.5) {
            Surface::Metal
        } else {
            Surface::Wood
        };
        let leg_m = texture::surface(rng, leg_s, cfg.object_res);
        let leg = self.add_material(leg_m);
        let hx = rng.random_range(0.3..0.5);
        let hy = rng.random_range(0.4..1.0);
        let hz = rng.random_range(0.7..0.78);
        let th = rng.random_range(0.02..0.05);
        let lr = rng.random_range(0.02..0.04);
        let inset = rng.random_range(0.03..0.12);
        let mut parts = vec![(
            Part::Box {
                c: [0.0, 0.0],
                h: [hx, hy],
                z0: hz - th,
                z1: hz,
            },
            [top, top, top],
        )];
        if rng.random_bool(0.2) {
            // Pedestal table.
            parts.push((
                Part::Cyl {
                    c: [0.0, 0.0],
                    r: 0.04,
                    z0: 0.03,
                    z1: hz - th,
                },
                [leg; 3],
            ));
            parts.push((
                Part::Cyl {
                    c: [0.0, 0.0],
                    r: hx.min(hy) * 0.8,
                    z0: 0.0,
                    z1: 0.03,
                },
                [leg; 3],
            ));
        } else {
            for (sx, sy) in [(-1.0, -1.0), (1.0, -1.0), (-1.0, 1.0), (1.0, 1.0)] {
                parts.push((
                    Part::Box {
                        c: [sx * (hx - inset), sy * (hy - inset)],
                        h: [lr, lr],
                        z0: 0.0,
                        z1: hz - th,
                    },
                    [leg; 3],
                ));
            }
        }
        let proto = Proto {
            parts,
            half: [hx, hy],
            round: None,
        };
        let Some((pos, yaw)) = self.place_free(rng, room, proto, occupied, keep, false) else {
            return;
        };
        let table = occupied.len() - 1;
        // Chairs around it, pushed partly under the top.
        let mats = self.chair_mats(rng, cfg);
        let n = rng.random_range(0..5);
        let (s, c) = yaw.sin_cos();
        for k in 0..n {
            let side = k % 4;
            let (lx, ly, cyaw) = match side {
                0 => (
                    hx + 0.1,
                    rng.random_range(-0.5..0.5) * hy,
                    std::f64::consts::PI,
                ),
                1 => (-hx - 0.1, rng.random_range(-0.5..0.5) * hy, 0.0),
                2 => (
                    rng.random_range(-0.3..0.3) * hx,
                    hy + 0.1,
                    -std::f64::consts::FRAC_PI_2,
                ),
                _ => (
                    rng.random_range(-0.3..0.3) * hx,
                    -hy - 0.1,
                    std::f64::consts::FRAC_PI_2,
                ),
            };
            let p = [pos[0] + c * lx - s * ly, pos[1] + s * lx + c * ly];
            let cy = yaw + cyaw + rng.random_range(-0.3..0.3);
            let proto = self.chair_proto(rng, cfg, Some(mats));
            let fp = proto_footprint(&proto, p, cy);
            let room_ok = self.fits_room(room, &fp);
            let clash = occupied
                .iter()
                .enumerate()
                .any(|(i, o)| i != table && overlaps(o, &fp, 0.02))
                || keep.iter().any(|o| overlaps(o, &fp, 0.02));
            if room_ok && !clash {
                self.add_proto(&proto, p, cy);
                occupied.push(fp);
            }
        }
    }

    fn fits_room(&self, room: usize, fp: &Footprint) -> bool {
        self.fits_room_inset(room, fp, 0.01)
    }

    fn fits_room_inset(&self, room: usize, fp: &Footprint, inset: f64) -> bool {
        let r = self.rooms[room].rect.grown(-inset);
        let (lo, hi) = fp.bounds();
        lo[0] >= r.x0 && lo[1] >= r.y0 && hi[0] <= r.x1 && hi[1] <= r.y1
    }

    fn add_proto(&mut self, proto: &Proto, pos: [f64; 2], yaw: f64) {
        let (s, c) = yaw.sin_cos();
        let tf = |p: [f64; 2]| [pos[0] + c * p[0] - s * p[1], pos[1] + s * p[0] + c * p[1]];
        for (part, mats) in &proto.parts {
            match *part {
                Part::Box { c: pc, h, z0, z1 } => self.add_box(tf(pc), h, (z0, z1), yaw, *mats),
                Part::Cyl { c: pc, r, z0, z1 } => self.add_cylinder(tf(pc), r, (z0, z1), *mats),
                Part::Sph { c: pc, r } => {
                    let q = tf([pc[0], pc[1]]);
                    let room = self.grid.room_at(q[0], q[1]).unwrap_or(0) as u8;
                    self.prims.push(Prim {
                        shape: Shape::Sphere {
                            c: [q[0] as f32, q[1] as f32, pc[2] as f32],
                            r: r as f32,
                        },
                        mats: *mats,
                        class: PrimClass::Object,
                        room,
                    });
                }
            }
        }
    }

    /// Places a free-standing object at a random spot of `room`; returns where.
    fn place_free(
        &mut self,
        rng: &mut Pcg64Mcg,
        room: usize,
        proto: Proto,
        occupied: &mut Vec<Footprint>,
        keep: &[Footprint],
        corner: bool,
    ) -> Option<([f64; 2], f64)> {
        let r = self.rooms[room].rect;
        for _ in 0..25 {
            let yaw = if rng.random_bool(0.6) {
                rng.random_range(0..4) as f64 * std::f64::consts::FRAC_PI_2
            } else {
                rng.random_range(-std::f64::consts::PI..std::f64::consts::PI)
            };
            let rad = proto.half[0].hypot(proto.half[1]);
            let pos = if corner {
                let m = proto.round.unwrap_or(rad) + 0.02;
                [
                    if rng.random_bool(0.5) {
                        r.x0 + m
                    } else {
                        r.x1 - m
                    },
                    if rng.random_bool(0.5) {
                        r.y0 + m
                    } else {
                        r.y1 - m
                    },
                ]
            } else {
                [rng.random_range(r.x0..r.x1), rng.random_range(r.y0..r.y1)]
            };
            let fp = proto_footprint(&proto, pos, yaw);
            if !self.fits_room(room, &fp) {
                continue;
            }
            // Either touching distance or a gap the robot could pass (random), never overlap.
            if occupied.iter().chain(keep).any(|o| overlaps(o, &fp, 0.03)) {
                continue;
            }
            self.add_proto(&proto, pos, yaw);
            occupied.push(fp);
            return Some((pos, yaw));
        }
        None
    }

    /// Places an object with its back (local -x) against a wall of `room`.
    fn place_on_wall(
        &mut self,
        rng: &mut Pcg64Mcg,
        room: usize,
        proto: Proto,
        occupied: &mut Vec<Footprint>,
        keep: &[Footprint],
    ) {
        let r = self.rooms[room].rect;
        for _ in 0..15 {
            let side = rng.random_range(0..4);
            let [d, w] = proto.half;
            // Inward normal and the wall line.
            let (pos, yaw, along) = match side {
                0 => (
                    [
                        r.x0 + d,
                        rng.random_range(r.y0 + w..(r.y1 - w).max(r.y0 + w + 1e-6)),
                    ],
                    0.0,
                    [0.0, 1.0],
                ),
                1 => (
                    [
                        r.x1 - d,
                        rng.random_range(r.y0 + w..(r.y1 - w).max(r.y0 + w + 1e-6)),
                    ],
                    std::f64::consts::PI,
                    [0.0, 1.0],
                ),
                2 => (
                    [
                        rng.random_range(r.x0 + w..(r.x1 - w).max(r.x0 + w + 1e-6)),
                        r.y0 + d,
                    ],
                    std::f64::consts::FRAC_PI_2,
                    [1.0, 0.0],
                ),
                _ => (
                    [
                        rng.random_range(r.x0 + w..(r.x1 - w).max(r.x0 + w + 1e-6)),
                        r.y1 - d,
                    ],
                    -std::f64::consts::FRAC_PI_2,
                    [1.0, 0.0],
                ),
            };
            // The wall must be solid behind the whole span.
            let back = match side {
                0 => [-1.0, 0.0],
                1 => [1.0, 0.0],
                2 => [0.0, -1.0],
                _ => [0.0, 1.0],
            };
            let mut solid = true;
            let mut s = -w;
            while s <= w {
                let q = [
                    pos[0] + back[0] * (d + 0.03) + along[0] * s,
                    pos[1] + back[1] * (d + 0.03) + along[1] * s,
                ];
                if self.grid.room_at(q[0], q[1]).is_some() {
                    solid = false;
                    break;
                }
                s += CELL_M;
            }
            if !solid {
                continue;
            }
            let fp = proto_footprint(&proto, pos, yaw);
            if !self.fits_room_inset(room, &fp, -0.002) {
                continue;
            }
            if occupied.iter().chain(keep).any(|o| overlaps(o, &fp, 0.02)) {
                continue;
            }
            self.add_proto(&proto, pos, yaw);
            occupied.push(fp);
            return;
        }
    }
}

fn proto_footprint(p: &Proto, pos: [f64; 2], yaw: f64) -> Footprint {
    match p.round {
        Some(r) => Footprint::Circle { c: pos, r },
        None => Footprint::rect(pos, p.half, yaw),
    }
}

/// Whether two footprints come within `margin` of each other.
fn overlaps(a: &Footprint, b: &Footprint, margin: f64) -> bool {
    match (a, b) {
        (Footprint::Circle { c: c1, r: r1 }, Footprint::Circle { c: c2, r: r2 }) => {
            (c1[0] - c2[0]).hypot(c1[1] - c2[1]) < r1 + r2 + margin
        }
        (Footprint::Circle { c, r }, poly @ Footprint::Polygon(_))
        | (poly @ Footprint::Polygon(_), Footprint::Circle { c, r }) => {
            poly.distance(*c) < r + margin
        }
        (Footprint::Polygon(p), Footprint::Polygon(q)) => {
            // Separating axis test with a margin.
            for poly in [p, q] {
                let n = poly.len();
                for i in 0..n {
                    let (a0, a1) = (poly[i], poly[(i + 1) % n]);
                    let (ex, ey) = (a1[0] - a0[0], a1[1] - a0[1]);
                    let l = ex.hypot(ey).max(1e-12);
                    let ax = [-ey / l, ex / l];
                    let proj = |pts: &Vec<[f64; 2]>| {
                        pts.iter()
                            .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| {
                                let d = v[0] * ax[0] + v[1] * ax[1];
                                (lo.min(d), hi.max(d))
                            })
                    };
                    let (l1, h1) = proj(p);
                    let (l2, h2) = proj(q);
                    if l1 > h2 + margin || l2 > h1 + margin {
                        return false;
                    }
                }
            }
            true
        }
    }
}

/// The blocking footprint of a primitive, if it reaches below the robot's height.
fn blocker_of(s: &Shape) -> Option<Blocker> {
    let (fp, z0, z1) = match *s {
        Shape::Box {
            c,
            h,
            z0,
            z1,
            cos,
            sin,
        } => (
            Footprint::rect(
                [c[0] as f64, c[1] as f64],
                [h[0] as f64, h[1] as f64],
                (sin as f64).atan2(cos as f64),
            ),
            z0 as f64,
            z1 as f64,
        ),
        Shape::Cylinder { c, r, z0, z1 } => (
            Footprint::Circle {
                c: [c[0] as f64, c[1] as f64],
                r: r as f64,
            },
            z0 as f64,
            z1 as f64,
        ),
        Shape::Sphere { c, r } => (
            Footprint::Circle {
                c: [c[0] as f64, c[1] as f64],
                r: r as f64,
            },
            (c[2] - r) as f64,
            (c[2] + r) as f64,
        ),
    };
    if z0 >= ROBOT_HEIGHT_M || z1 <= 0.0 {
        return None;
    }
    let (lo, hi) = fp.bounds();
    Some(Blocker {
        fp,
        lo,
        hi,
        overhang: z0 > 0.02,
        z: [z0.max(0.0), z1],
    })
}

/// Grows a floor plan: rooms and corridors attached to each other across walls of thickness
/// `t`, each with a doorway to the one it grew from.
fn grow_plan(rng: &mut Pcg64Mcg, t: f64) -> (Vec<(Rect, bool)>, Vec<Doorway>) {
    let corridor_w = |rng: &mut Pcg64Mcg| rng.random_range(1.5..=3.0f64);
    let room_s = |rng: &mut Pcg64Mcg| rng.random_range(3.0..=8.0f64);
    let mut rects: Vec<(Rect, bool)> = Vec::new();
    let start_corridor = rng.random_bool(0.5);
    if start_corridor {
        let l = rng.random_range(6.0..14.0);
        rects.push((Rect::new(0.0, 0.0, l, corridor_w(rng)).snapped(), true));
    } else {
        rects.push((
            Rect::new(0.0, 0.0, room_s(rng), room_s(rng)).snapped(),
            false,
        ));
    }
    let mut doors: Vec<Doorway> = Vec::new();
    let mut links: Vec<(usize, usize)> = Vec::new();
    let target = rng.random_range(3..=6);
    let mut attempts = 0;
    while rects.len() < target && attempts < 300 {
        attempts += 1;
        let pi = rng.random_range(0..rects.len());
        let (p, p_corr) = rects[pi];
        let side = rng.random_range(0..4); // 0 E, 1 W, 2 N, 3 S
        let corridor = rng.random_bool(if p_corr { 0.2 } else { 0.35 });
        // a: extent along the shared side, b: extent away from it.
        let (a, b) = if corridor {
            let w = corridor_w(rng);
            let l = rng.random_range(4.0..12.0);
            if rng.random_bool(0.5) { (w, l) } else { (l, w) }
        } else {
            (room_s(rng), room_s(rng))
        };
        let (lo, hi) = if side < 2 { (p.y0, p.y1) } else { (p.x0, p.x1) };
        let min_ov = 1.3f64.min(a).min(hi - lo);
        let s0 = rng.random_range((lo - a + min_ov)..=(hi - min_ov).max(lo - a + min_ov));
        let r = match side {
            0 => Rect::new(p.x1 + t, s0, p.x1 + t + b, s0 + a),
            1 => Rect::new(p.x0 - t - b, s0, p.x0 - t, s0 + a),
            2 => Rect::new(s0, p.y1 + t, s0 + a, p.y1 + t + b),
            _ => Rect::new(s0, p.y0 - t - b, s0 + a, p.y0 - t),
        }
        .snapped();
        if rects.iter().any(|(o, _)| o.grown(t - 0.01).intersects(&r)) {
            continue;
        }
        let all = rects.iter().map(|x| x.0).fold(r, |acc, o| {
            Rect::new(
                acc.x0.min(o.x0),
                acc.y0.min(o.y0),
                acc.x1.max(o.x1),
                acc.y1.max(o.y1),
            )
        });
        if all.w() > 24.0 || all.h() > 24.0 {
            continue;
        }
        let ni = rects.len();
        rects.push((r, corridor));
        if let Some(d) = doorway_between(rng, &rects, pi, ni, t) {
            doors.push(d);
            links.push((pi, ni));
        } else {
            rects.pop();
        }
    }
    // Extra doorways between neighbours that share a wall.
    for i in 0..rects.len() {
        for j in i + 1..rects.len() {
            if links.contains(&(i, j)) || links.contains(&(j, i)) {
                continue;
            }
            if rng.random_bool(0.35)
                && let Some(d) = doorway_between(rng, &rects, i, j, t)
            {
                doors.push(d);
            }
        }
    }
    (rects, doors)
}

/// A doorway through the wall between rects `i` and `j` if they face each other across a
/// wall of thickness `t` with at least 1.2 m of overlap.
fn doorway_between(
    rng: &mut Pcg64Mcg,
    rects: &[(Rect, bool)],
    i: usize,
    j: usize,
    t: f64,
) -> Option<Doorway> {
    let (a, b) = (rects[i].0, rects[j].0);
    let eps = 1e-6;
    let (vertical_wall, w0, w1, o0, o1) = if (a.x1 + t - b.x0).abs() < eps {
        (true, a.x1, b.x0, a.y0.max(b.y0), a.y1.min(b.y1))
    } else if (b.x1 + t - a.x0).abs() < eps {
        (true, b.x1, a.x0, a.y0.max(b.y0), a.y1.min(b.y1))
    } else if (a.y1 + t - b.y0).abs() < eps {
        (false, a.y1, b.y0, a.x0.max(b.x0), a.x1.min(b.x1))
    } else if (b.y1 + t - a.y0).abs() < eps {
        (false, b.y1, a.y0, a.x0.max(b.x0), a.x1.min(b.x1))
    } else {
        return None;
    };
    let ov = o1 - o0;
    if ov < 1.2 {
        return None;
    }
    let open_plan = rng.random_bool(0.12);
    let (d0, d1) = if open_plan {
        (o0, o1)
    } else {
        let dw = rng.random_range(0.8..=(1.6f64).min(ov - 0.3));
        let d0 = rng.random_range(o0 + 0.15..=(o1 - 0.15 - dw).max(o0 + 0.15));
        let s = |v: f64| (v / CELL_M).round() * CELL_M;
        (s(d0), s(d0 + dw))
    };
    let rect = if vertical_wall {
        Rect::new(w0, d0, w1, d1)
    } else {
        Rect::new(d0, w0, d1, w1)
    };
    // The doorway's floor belongs to the room (not the corridor) when there is one.
    let room = if rects[i].1 && !rects[j].1 { j } else { i };
    Some(Doorway {
        rect,
        room,
        open_plan,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nav::{FREE_CAP_M, HEADINGS_DEG, label_from_free};

    /// A 6 x 4 m room with nothing in it.
    fn empty_room() -> World {
        let mut w = World::from_plan(0, vec![(Rect::new(0.0, 0.0, 6.0, 4.0), false)], vec![], 0.1);
        w.finish();
        w
    }

    #[test]
    fn wall_at_known_distance_gives_exact_free_distance() {
        let w = empty_room();
        // Facing the x = 6 wall from 1.2 m away.
        let pose = Pose::new(4.8, 2.0, 0.0);
        let f = w.free_space(&pose);
        for (k, &deg) in HEADINGS_DEG.iter().enumerate() {
            let th = (deg as f64).to_radians();
            let want = ((1.2 - 0.3 * th.sin().abs()) / th.cos()).min(FREE_CAP_M);
            assert!(
                (f[k] as f64 - want).abs() < 1e-5,
                "{deg}: {} vs {want}",
                f[k]
            );
        }
        // f(0) = 1.2 < 1.5 and all turns are about as short: the best turn is +-10 (left on a tie).
        assert_eq!(label_from_free(&f), crate::nav::Label::Left);
        // In the middle, looking along the room, everything is open.
        let f = w.free_space(&Pose::new(1.0, 2.0, 0.0));
        assert!(f.iter().all(|&v| v as f64 == FREE_CAP_M));
    }

    #[test]
    fn table_footprint_blocks_though_floor_is_visible() {
        let mut w = World::from_plan(0, vec![(Rect::new(0.0, 0.0, 6.0, 4.0), false)], vec![], 0.1);
        // A table top 1.0 m ahead, 0.8 x 1.2 m, on four thin legs.
        w.add_box([1.9, 2.0], [0.4, 0.6], (0.72, 0.75), 0.0, [0; 3]);
        for (sx, sy) in [(-1.0, -1.0), (1.0, -1.0), (-1.0, 1.0), (1.0, 1.0)] {
            w.add_box(
                [1.9 + sx * 0.35, 2.0 + sy * 0.55],
                [0.02, 0.02],
                (0.0, 0.72),
                0.0,
                [0; 3],
            );
        }
        w.finish();
        let f = w.free_space(&Pose::new(0.5, 2.0, 0.0));
        assert!((f[3] - 1.0).abs() < 1e-6, "f(0) = {}", f[3]);
        assert!(w.under_overhang([1.9, 2.0]));
        assert!(!w.under_overhang([1.0, 2.0]));
        // Driving at it stops at the table's edge, not at the legs.
        let (d, hit) = w.sweep([0.5, 2.0], [1.0, 0.0], 2.0, 0.24);
        assert!(hit && (d - 0.76).abs() < 1e-5, "{d}");
    }

    #[test]
    fn shown_free_space_leaves_out_what_the_camera_cannot_see() {
        let rig = crate::rig::Rig::default();
        let pose = Pose::new(1.0, 2.0, 0.0);
        let with_box = |c: [f64; 2], h: [f64; 2], z1: f64| {
            let mut w =
                World::from_plan(0, vec![(Rect::new(0.0, 0.0, 6.0, 4.0), false)], vec![], 0.1);
            w.add_box(c, h, (0.0, z1), 0.0, [0; 3]);
            w.finish();
            (w.free_space(&pose), w.free_space_shown(&pose, &rig))
        };
        // A 15 cm box 0.5 m ahead, under the view (no floor nearer than 0.83 m is seen): it
        // blocks every heading, and the camera shows none of it.
        let (f, shown) = with_box([1.55, 2.0], [0.05, 0.2], 0.15);
        assert!(f.iter().all(|&v| v < 0.7), "{f:?}");
        assert_eq!(label_from_free(&f), crate::nav::Label::Blocked);
        assert!(shown.iter().all(|&v| v as f64 == FREE_CAP_M), "{shown:?}");
        // The same box 0.8 m tall reaches into the view: shown as it is.
        let (f, shown) = with_box([1.55, 2.0], [0.05, 0.2], 0.8);
        assert_eq!(f, shown);
        // A tall post beside the robot, 48 deg to the left (the half field is 30.5 deg), stands
        // in the +30 deg corridor and out of view.
        let (f, shown) = with_box([1.4, 2.45], [0.05, 0.05], 1.0);
        assert!(
            f[6] < 0.6 && shown[6] as f64 == FREE_CAP_M,
            "{f:?} {shown:?}"
        );
        assert_eq!(f[3], shown[3]);
    }

    #[test]
    fn generated_worlds_are_deterministic_and_plausible() {
        let cfg = WorldConfig {
            floor_res: 64,
            wall_res: 64,
            object_res: 32,
            clutter: 1.0,
        };
        let a = World::generate_with(7, &cfg);
        let b = World::generate_with(7, &cfg);
        assert_eq!(a.prims.len(), b.prims.len());
        assert_eq!(a.grid.room, b.grid.room);
        assert_eq!(
            format!("{:?}", a.prims[a.prims.len() - 1].shape),
            format!("{:?}", b.prims[b.prims.len() - 1].shape)
        );
        let c = World::generate_with(8, &cfg);
        assert!(a.grid.room != c.grid.room || a.prims.len() != c.prims.len());
        for seed in 0..20 {
            let w = World::generate_with(seed, &cfg);
            assert!(w.rooms.len() >= 2, "seed {seed}: {}", w.describe());
            for r in &w.rooms {
                let (short, long) = (r.rect.w().min(r.rect.h()), r.rect.w().max(r.rect.h()));
                if r.corridor {
                    assert!(
                        (1.5 - 1e-9..=3.0 + 1e-9).contains(&short),
                        "corridor {short}"
                    );
                } else {
                    assert!(
                        short >= 3.0 - 0.05 && long <= 8.0 + 0.05,
                        "room {:?}",
                        r.rect
                    );
                }
            }
            // Every doorway connects open floor on both sides, and is passable.
            for d in &w.doorways {
                let c = [(d.rect.x0 + d.rect.x1) / 2.0, (d.rect.y0 + d.rect.y1) / 2.0];
                assert!(w.grid.room_at(c[0], c[1]).is_some());
            }
        }
    }
}
