//! Geometry of the simulated world: robot poses, the 3-D primitives the renderer ray-casts
//! (oriented boxes, vertical cylinders, spheres), their 2-D floor footprints, and the exact
//! 2-D queries the ground truth and the closed loop need (how far a corridor extends before it
//! touches a footprint, how far a disc can slide before it touches one).
//!
//! World frame: x, y on the floor, z up, floor at `z = 0`; yaw counter-clockwise from +x.
//! Ray parameters are in the units of the direction vector: the renderer scales its directions
//! so that the parameter equals the camera depth `Z`.

use serde::{Deserialize, Serialize};

/// Where the robot stands: the robot frame's origin (on the floor below the left camera) in
/// world coordinates, and its heading.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Pose {
    pub x: f64,
    pub y: f64,
    /// Heading in degrees, counter-clockwise from the world's +x axis.
    pub yaw_deg: f64,
}

impl Pose {
    pub fn new(x: f64, y: f64, yaw_deg: f64) -> Self {
        Pose { x, y, yaw_deg }
    }
    /// Unit vector of the heading.
    pub fn dir(&self) -> [f64; 2] {
        let (s, c) = self.yaw_deg.to_radians().sin_cos();
        [c, s]
    }
    /// World point of a robot-frame point `(fx, ly)` (x forward, y left).
    pub fn to_world(&self, fwd: f64, left: f64) -> [f64; 2] {
        let (s, c) = self.yaw_deg.to_radians().sin_cos();
        [self.x + c * fwd - s * left, self.y + s * fwd + c * left]
    }
    /// The pose after turning by `deg` (positive = left), yaw kept in (-180, 180].
    pub fn turned(&self, deg: f64) -> Pose {
        let mut y = (self.yaw_deg + deg) % 360.0;
        if y > 180.0 {
            y -= 360.0;
        } else if y <= -180.0 {
            y += 360.0;
        }
        Pose {
            yaw_deg: y,
            ..*self
        }
    }
    /// The pose after walking `m` metres along the heading.
    pub fn stepped(&self, m: f64) -> Pose {
        let d = self.dir();
        Pose {
            x: self.x + d[0] * m,
            y: self.y + d[1] * m,
            ..*self
        }
    }
}

/// A 2-D footprint on the floor: the region an obstacle occupies for the robot's body.
#[derive(Clone, Debug, PartialEq)]
pub enum Footprint {
    /// Convex polygon, counter-clockwise.
    Polygon(Vec<[f64; 2]>),
    Circle {
        c: [f64; 2],
        r: f64,
    },
}

impl Footprint {
    /// The oriented rectangle of centre `c`, half sizes `h` and yaw `yaw` (radians).
    pub fn rect(c: [f64; 2], h: [f64; 2], yaw: f64) -> Footprint {
        let (s, co) = yaw.sin_cos();
        let corner = |a: f64, b: f64| [c[0] + co * a - s * b, c[1] + s * a + co * b];
        Footprint::Polygon(vec![
            corner(-h[0], -h[1]),
            corner(h[0], -h[1]),
            corner(h[0], h[1]),
            corner(-h[0], h[1]),
        ])
    }

    /// Axis-aligned bounding box `(min, max)`.
    pub fn bounds(&self) -> ([f64; 2], [f64; 2]) {
        match self {
            Footprint::Circle { c, r } => ([c[0] - r, c[1] - r], [c[0] + r, c[1] + r]),
            Footprint::Polygon(p) => {
                let mut lo = [f64::INFINITY; 2];
                let mut hi = [f64::NEG_INFINITY; 2];
                for q in p {
                    for k in 0..2 {
                        lo[k] = lo[k].min(q[k]);
                        hi[k] = hi[k].max(q[k]);
                    }
                }
                (lo, hi)
            }
        }
    }

    /// Euclidean distance from `p` to the footprint (0 inside).
    pub fn distance(&self, p: [f64; 2]) -> f64 {
        match self {
            Footprint::Circle { c, r } => ((p[0] - c[0]).hypot(p[1] - c[1]) - r).max(0.0),
            Footprint::Polygon(poly) => {
                let n = poly.len();
                let mut inside = true;
                let mut best = f64::INFINITY;
                for i in 0..n {
                    let a = poly[i];
                    let b = poly[(i + 1) % n];
                    let cross = (b[0] - a[0]) * (p[1] - a[1]) - (b[1] - a[1]) * (p[0] - a[0]);
                    if cross < 0.0 {
                        inside = false;
                    }
                    best = best.min(seg_dist(p, a, b));
                }
                if inside { 0.0 } else { best }
            }
        }
    }

    /// How far a corridor of half width `hw`, starting at `o` and pointing along the unit
    /// vector `dir`, extends before it touches this footprint: `None` when the footprint does
    /// not meet the half-infinite corridor (including footprints wholly behind `o`), `Some(0)`
    /// when it already overlaps the corridor's start line.
    pub fn corridor_hit(&self, o: [f64; 2], dir: [f64; 2], hw: f64) -> Option<f64> {
        // Coordinates along (u) and across (w, left positive) the corridor.
        let to_uw = |q: [f64; 2]| {
            let (dx, dy) = (q[0] - o[0], q[1] - o[1]);
            [dx * dir[0] + dy * dir[1], -dx * dir[1] + dy * dir[0]]
        };
        let (umin, umax) = match self {
            Footprint::Circle { c, r } => {
                let [cu, cw] = to_uw(*c);
                let dw = (cw.abs() - hw).max(0.0);
                if dw >= *r {
                    return None;
                }
                let half = (r * r - dw * dw).sqrt();
                (cu - half, cu + half)
            }
            Footprint::Polygon(poly) => {
                let pts: Vec<[f64; 2]> = poly.iter().map(|&q| to_uw(q)).collect();
                let pts = clip_halfplane(&pts, |q| hw - q[1]);
                let pts = clip_halfplane(&pts, |q| q[1] + hw);
                if pts.is_empty() {
                    return None;
                }
                let umin = pts.iter().map(|q| q[0]).fold(f64::INFINITY, f64::min);
                let umax = pts.iter().map(|q| q[0]).fold(f64::NEG_INFINITY, f64::max);
                (umin, umax)
            }
        };
        if umax < 0.0 {
            None
        } else {
            Some(umin.max(0.0))
        }
    }

    /// Points on the outline of the part of this footprint inside the corridor of
    /// [`Footprint::corridor_hit`] (ahead of `o`, within `hw` of its centre line), no more than
    /// `step` apart along each edge; circles are taken as 32-gons. Empty when the footprint
    /// does not meet the corridor.
    pub fn corridor_outline(
        &self,
        o: [f64; 2],
        dir: [f64; 2],
        hw: f64,
        step: f64,
    ) -> Vec<[f64; 2]> {
        let to_uw = |q: [f64; 2]| {
            let (dx, dy) = (q[0] - o[0], q[1] - o[1]);
            [dx * dir[0] + dy * dir[1], -dx * dir[1] + dy * dir[0]]
        };
        let poly: Vec<[f64; 2]> = match self {
            Footprint::Polygon(p) => p.iter().map(|&q| to_uw(q)).collect(),
            Footprint::Circle { c, r } => (0..32)
                .map(|k| {
                    let a = k as f64 * std::f64::consts::TAU / 32.0;
                    to_uw([c[0] + r * a.cos(), c[1] + r * a.sin()])
                })
                .collect(),
        };
        let poly = clip_halfplane(&poly, |q| hw - q[1]);
        let poly = clip_halfplane(&poly, |q| q[1] + hw);
        let poly = clip_halfplane(&poly, |q| q[0]);
        let mut out = Vec::new();
        let n = poly.len();
        for i in 0..n {
            let (a, b) = (poly[i], poly[(i + 1) % n]);
            let len = (b[0] - a[0]).hypot(b[1] - a[1]);
            let k = ((len / step.max(1e-3)).ceil() as usize).max(1);
            for j in 0..k {
                let t = j as f64 / k as f64;
                let (u, w) = (a[0] + t * (b[0] - a[0]), a[1] + t * (b[1] - a[1]));
                // Back to world coordinates.
                out.push([
                    o[0] + u * dir[0] - w * dir[1],
                    o[1] + u * dir[1] + w * dir[0],
                ]);
            }
        }
        out
    }

    /// How far a disc of radius `r` centred at `p` can move along the unit vector `dir` before
    /// it touches this footprint: `None` if it never does, `Some(0)` if it already touches and
    /// the motion does not lead away.
    pub fn disc_sweep_hit(&self, p: [f64; 2], dir: [f64; 2], r: f64) -> Option<f64> {
        match self {
            Footprint::Circle { c, r: rc } => ray_circle(p, dir, *c, rc + r),
            Footprint::Polygon(poly) => {
                if self.distance(p) < r - 1e-9 {
                    // Overlapping already (should not happen): moving is a collision unless
                    // the motion increases the distance.
                    let ahead = [p[0] + dir[0] * 1e-4, p[1] + dir[1] * 1e-4];
                    return (self.distance(ahead) <= self.distance(p)).then_some(0.0);
                }
                let n = poly.len();
                let mut best: Option<f64> = None;
                for i in 0..n {
                    let a = poly[i];
                    let b = poly[(i + 1) % n];
                    if let Some(t) = ray_capsule(p, dir, a, b, r) {
                        best = Some(best.map_or(t, |x: f64| x.min(t)));
                    }
                }
                best
            }
        }
    }
}

fn seg_dist(p: [f64; 2], a: [f64; 2], b: [f64; 2]) -> f64 {
    let (abx, aby) = (b[0] - a[0], b[1] - a[1]);
    let l2 = abx * abx + aby * aby;
    let t = if l2 > 0.0 {
        (((p[0] - a[0]) * abx + (p[1] - a[1]) * aby) / l2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    (p[0] - a[0] - t * abx).hypot(p[1] - a[1] - t * aby)
}

/// Sutherland-Hodgman clip of a convex polygon to `{q : f(q) >= 0}` for an affine `f`.
fn clip_halfplane(pts: &[[f64; 2]], f: impl Fn([f64; 2]) -> f64) -> Vec<[f64; 2]> {
    let n = pts.len();
    let mut out = Vec::with_capacity(n + 2);
    for i in 0..n {
        let a = pts[i];
        let b = pts[(i + 1) % n];
        let (fa, fb) = (f(a), f(b));
        if fa >= 0.0 {
            out.push(a);
        }
        if (fa >= 0.0) != (fb >= 0.0) {
            let t = fa / (fa - fb);
            out.push([a[0] + t * (b[0] - a[0]), a[1] + t * (b[1] - a[1])]);
        }
    }
    out
}

/// First `t >= 0` where `p + t*dir` (unit `dir`) is at distance `r` from `c`; `Some(0)` when it
/// starts inside and is not moving away.
fn ray_circle(p: [f64; 2], dir: [f64; 2], c: [f64; 2], r: f64) -> Option<f64> {
    let (mx, my) = (p[0] - c[0], p[1] - c[1]);
    let b = mx * dir[0] + my * dir[1];
    let cc = mx * mx + my * my - r * r;
    if cc <= 0.0 {
        // Touching or inside: a collision unless moving away.
        return (b < 0.0).then_some(0.0);
    }
    let disc = b * b - cc;
    if disc < 0.0 || b >= 0.0 {
        return None;
    }
    Some((-b - disc.sqrt()).max(0.0))
}

/// First contact of the moving point with the capsule of segment `ab` and radius `r`.
fn ray_capsule(p: [f64; 2], dir: [f64; 2], a: [f64; 2], b: [f64; 2], r: f64) -> Option<f64> {
    let mut best: Option<f64> = None;
    let mut take = |t: Option<f64>| {
        if let Some(t) = t {
            best = Some(best.map_or(t, |x: f64| x.min(t)));
        }
    };
    take(ray_circle(p, dir, a, r));
    take(ray_circle(p, dir, b, r));
    // The two long sides of the capsule.
    let (ex, ey) = (b[0] - a[0], b[1] - a[1]);
    let len = ex.hypot(ey);
    if len > 1e-12 {
        let (ux, uy) = (ex / len, ey / len);
        let (nx, ny) = (-uy, ux);
        let dist = (p[0] - a[0]) * nx + (p[1] - a[1]) * ny;
        let vel = dir[0] * nx + dir[1] * ny;
        if vel.abs() > 1e-12 {
            for side in [r, -r] {
                // Reach the offset line only from outside it (a hair of penetration from
                // rounding counts as touching).
                if (dist - side) * side.signum() >= -1e-9 && (vel * side) < 0.0 {
                    let t = ((side - dist) / vel).max(0.0);
                    let along = (p[0] + dir[0] * t - a[0]) * ux + (p[1] + dir[1] * t - a[1]) * uy;
                    if (0.0..=len).contains(&along) {
                        take(Some(t));
                    }
                }
            }
        }
    }
    best
}

/// A ray in world coordinates (f32 for the renderer's inner loops).
#[derive(Clone, Copy, Debug)]
pub struct Ray {
    pub o: [f32; 3],
    pub d: [f32; 3],
}

/// Which face of a primitive a ray hit.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Face {
    /// Box face along local axis 0 (x), 1 (y) or 2 (z), positive or negative side.
    Box {
        axis: u8,
        positive: bool,
    },
    CylinderSide,
    CylinderTop,
    Sphere,
}

/// A solid the renderer draws.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Shape {
    /// Box with centre `c` (xy), half sizes `h` (xy), vertical extent `z0..z1` and yaw.
    Box {
        c: [f32; 2],
        h: [f32; 2],
        z0: f32,
        z1: f32,
        cos: f32,
        sin: f32,
    },
    /// Vertical cylinder.
    Cylinder {
        c: [f32; 2],
        r: f32,
        z0: f32,
        z1: f32,
    },
    Sphere {
        c: [f32; 3],
        r: f32,
    },
}

impl Shape {
    pub fn cuboid(c: [f64; 2], h: [f64; 2], z0: f64, z1: f64, yaw: f64) -> Shape {
        let (s, co) = yaw.sin_cos();
        Shape::Box {
            c: [c[0] as f32, c[1] as f32],
            h: [h[0] as f32, h[1] as f32],
            z0: z0 as f32,
            z1: z1 as f32,
            cos: co as f32,
            sin: s as f32,
        }
    }

    /// The eight corners of a world-aligned bounding box.
    pub fn bounding_corners(&self) -> [[f64; 3]; 8] {
        let (lo, hi) = match *self {
            Shape::Box {
                c,
                h,
                z0,
                z1,
                cos,
                sin,
            } => {
                let ex = (h[0] * cos.abs() + h[1] * sin.abs()) as f64;
                let ey = (h[0] * sin.abs() + h[1] * cos.abs()) as f64;
                (
                    [c[0] as f64 - ex, c[1] as f64 - ey, z0 as f64],
                    [c[0] as f64 + ex, c[1] as f64 + ey, z1 as f64],
                )
            }
            Shape::Cylinder { c, r, z0, z1 } => (
                [(c[0] - r) as f64, (c[1] - r) as f64, z0 as f64],
                [(c[0] + r) as f64, (c[1] + r) as f64, z1 as f64],
            ),
            Shape::Sphere { c, r } => (
                [(c[0] - r) as f64, (c[1] - r) as f64, (c[2] - r) as f64],
                [(c[0] + r) as f64, (c[1] + r) as f64, (c[2] + r) as f64],
            ),
        };
        let mut out = [[0.0; 3]; 8];
        for (i, o) in out.iter_mut().enumerate() {
            *o = [
                if i & 1 == 0 { lo[0] } else { hi[0] },
                if i & 2 == 0 { lo[1] } else { hi[1] },
                if i & 4 == 0 { lo[2] } else { hi[2] },
            ];
        }
        out
    }

    /// Nearest entry `t` in `(tmin, tmax)` of `ray` into the solid, with the face hit.
    #[inline]
    pub fn intersect(&self, ray: &Ray, tmin: f32, tmax: f32) -> Option<(f32, Face)> {
        match *self {
            Shape::Box {
                c,
                h,
                z0,
                z1,
                cos,
                sin,
            } => {
                let (ox, oy) = (ray.o[0] - c[0], ray.o[1] - c[1]);
                let lo = [cos * ox + sin * oy, -sin * ox + cos * oy, ray.o[2]];
                let ld = [
                    cos * ray.d[0] + sin * ray.d[1],
                    -sin * ray.d[0] + cos * ray.d[1],
                    ray.d[2],
                ];
                let bmin = [-h[0], -h[1], z0];
                let bmax = [h[0], h[1], z1];
                let mut tn = f32::NEG_INFINITY;
                let mut tf = f32::INFINITY;
                let mut face = Face::Box {
                    axis: 0,
                    positive: false,
                };
                for k in 0..3 {
                    if ld[k].abs() < 1e-12 {
                        if lo[k] < bmin[k] || lo[k] > bmax[k] {
                            return None;
                        }
                        continue;
                    }
                    let inv = 1.0 / ld[k];
                    let (mut t0, mut t1) = ((bmin[k] - lo[k]) * inv, (bmax[k] - lo[k]) * inv);
                    let mut positive = false;
                    if t0 > t1 {
                        std::mem::swap(&mut t0, &mut t1);
                        positive = true;
                    }
                    if t0 > tn {
                        tn = t0;
                        face = Face::Box {
                            axis: k as u8,
                            positive,
                        };
                    }
                    tf = tf.min(t1);
                    if tn > tf {
                        return None;
                    }
                }
                (tn > tmin && tn < tmax).then_some((tn, face))
            }
            Shape::Cylinder { c, r, z0, z1 } => {
                let (ox, oy) = (ray.o[0] - c[0], ray.o[1] - c[1]);
                let (dx, dy) = (ray.d[0], ray.d[1]);
                let a = dx * dx + dy * dy;
                let mut best: Option<(f32, Face)> = None;
                if a > 1e-12 {
                    let b = ox * dx + oy * dy;
                    let cc = ox * ox + oy * oy - r * r;
                    let disc = b * b - a * cc;
                    if disc >= 0.0 {
                        let t = (-b - disc.sqrt()) / a;
                        let z = ray.o[2] + t * ray.d[2];
                        if t > tmin && t < tmax && z >= z0 && z <= z1 {
                            best = Some((t, Face::CylinderSide));
                        }
                    }
                }
                if ray.o[2] > z1 && ray.d[2] < 0.0 {
                    let t = (z1 - ray.o[2]) / ray.d[2];
                    let (px, py) = (ox + t * dx, oy + t * dy);
                    if t > tmin && t < tmax && px * px + py * py <= r * r {
                        match best {
                            Some((tb, _)) if tb <= t => {}
                            _ => best = Some((t, Face::CylinderTop)),
                        }
                    }
                }
                best
            }
            Shape::Sphere { c, r } => {
                let o = [ray.o[0] - c[0], ray.o[1] - c[1], ray.o[2] - c[2]];
                let d = ray.d;
                let a = d[0] * d[0] + d[1] * d[1] + d[2] * d[2];
                let b = o[0] * d[0] + o[1] * d[1] + o[2] * d[2];
                let cc = o[0] * o[0] + o[1] * o[1] + o[2] * o[2] - r * r;
                let disc = b * b - a * cc;
                if disc < 0.0 {
                    return None;
                }
                let t = (-b - disc.sqrt()) / a;
                (t > tmin && t < tmax).then_some((t, Face::Sphere))
            }
        }
    }

    /// Outward unit normal at world point `p` on `face`, and surface texture coordinates in
    /// metres `(s, t)`.
    pub fn surface(&self, p: [f32; 3], face: Face) -> ([f32; 3], [f32; 2]) {
        match *self {
            Shape::Box { c, cos, sin, h, .. } => {
                let (ox, oy) = (p[0] - c[0], p[1] - c[1]);
                let lx = cos * ox + sin * oy;
                let ly = -sin * ox + cos * oy;
                let Face::Box { axis, positive } = face else {
                    return ([0.0, 0.0, 1.0], [lx, ly]);
                };
                let sg = if positive { 1.0 } else { -1.0 };
                match axis {
                    0 => ([sg * cos, sg * sin, 0.0], [ly + h[1], p[2]]),
                    1 => ([-sg * sin, sg * cos, 0.0], [lx + h[0], p[2]]),
                    _ => ([0.0, 0.0, sg], [lx + h[0], ly + h[1]]),
                }
            }
            Shape::Cylinder { c, r, .. } => {
                let (ox, oy) = (p[0] - c[0], p[1] - c[1]);
                if face == Face::CylinderTop {
                    ([0.0, 0.0, 1.0], [ox, oy])
                } else {
                    let inv = 1.0 / r.max(1e-6);
                    ([ox * inv, oy * inv, 0.0], [oy.atan2(ox) * r, p[2]])
                }
            }
            Shape::Sphere { c, r } => {
                let inv = 1.0 / r.max(1e-6);
                let n = [
                    (p[0] - c[0]) * inv,
                    (p[1] - c[1]) * inv,
                    (p[2] - c[2]) * inv,
                ];
                (n, [n[1].atan2(n[0]) * r, n[2].acos() * r])
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn corridor_hits_a_wall_at_an_angle() {
        // A wall occupying x in [2, 2.1]: the corridor at heading theta meets it where its
        // near corner (w = -0.3 sign(theta)) reaches x = 2.
        let wall = Footprint::rect([2.05, 0.0], [0.05, 10.0], 0.0);
        for deg in [-30.0f64, -10.0, 0.0, 20.0] {
            let (s, c) = deg.to_radians().sin_cos();
            let f = wall.corridor_hit([0.0, 0.0], [c, s], 0.3).unwrap();
            let want = (2.0 - 0.3 * s.abs()) / c;
            assert!((f - want).abs() < 1e-9, "{deg}: {f} vs {want}");
        }
        // Facing away: nothing.
        assert!(wall.corridor_hit([0.0, 0.0], [-1.0, 0.0], 0.3).is_none());
    }

    #[test]
    fn corridor_hits_a_circle_beside_the_centre_line() {
        let person = Footprint::Circle {
            c: [1.0, 0.4],
            r: 0.2,
        };
        let f = person.corridor_hit([0.0, 0.0], [1.0, 0.0], 0.3).unwrap();
        assert!((f - (1.0 - (0.04f64 - 0.01).sqrt())).abs() < 1e-12);
        // Just outside the corridor's edge.
        let far = Footprint::Circle {
            c: [1.0, 0.51],
            r: 0.2,
        };
        assert!(far.corridor_hit([0.0, 0.0], [1.0, 0.0], 0.3).is_none());
    }

    #[test]
    fn disc_stops_at_contact() {
        let wall = Footprint::rect([2.05, 0.0], [0.05, 10.0], 0.0);
        let t = wall.disc_sweep_hit([0.0, 0.0], [1.0, 0.0], 0.24).unwrap();
        assert!((t - 1.76).abs() < 1e-9, "{t}");
        // Sliding parallel to the wall never touches it.
        assert!(wall.disc_sweep_hit([1.5, 0.0], [0.0, 1.0], 0.24).is_none());
        // At contact, moving away is free and moving in is blocked at once.
        assert!(
            wall.disc_sweep_hit([1.76, 0.0], [-1.0, 0.0], 0.24)
                .is_none()
        );
        assert!(wall.disc_sweep_hit([1.76, 0.0], [1.0, 0.0], 0.24).unwrap() < 1e-6);
        // Corner: the disc meets the rounded corner of the Minkowski sum.
        let b = Footprint::rect([1.0, 1.0], [0.5, 0.5], 0.0);
        let t = b.disc_sweep_hit([0.0, 0.3], [1.0, 0.0], 0.24).unwrap();
        let want = 0.5 - (0.24f64 * 0.24 - 0.2 * 0.2).sqrt();
        assert!((t - want).abs() < 1e-9, "{t} vs {want}");
        let c = Footprint::Circle {
            c: [1.0, 0.0],
            r: 0.2,
        };
        assert!((c.disc_sweep_hit([0.0, 0.0], [1.0, 0.0], 0.24).unwrap() - 0.56).abs() < 1e-12);
    }

    #[test]
    fn footprint_distance() {
        let b = Footprint::rect([0.0, 0.0], [1.0, 0.5], std::f64::consts::FRAC_PI_2);
        assert_eq!(b.distance([0.0, 0.0]), 0.0);
        assert!((b.distance([0.0, 2.0]) - 1.0).abs() < 1e-9);
        assert!((b.distance([1.5, 0.0]) - 1.0).abs() < 1e-9);
    }

    #[test]
    fn ray_meets_box_cylinder_sphere() {
        let ray = Ray {
            o: [0.0, 0.0, 0.5],
            d: [1.0, 0.0, 0.0],
        };
        let b = Shape::cuboid([3.0, 0.0], [0.5, 0.5], 0.0, 1.0, 0.3);
        let (t, face) = b.intersect(&ray, 0.0, 100.0).unwrap();
        assert!(matches!(
            face,
            Face::Box {
                axis: 0,
                positive: false
            }
        ));
        let p = [t, 0.0, 0.5];
        let (n, _) = b.surface(p, face);
        assert!(n[0] < -0.9, "{n:?}");
        let cyl = Shape::Cylinder {
            c: [3.0, 0.0],
            r: 0.25,
            z0: 0.0,
            z1: 1.0,
        };
        assert!((cyl.intersect(&ray, 0.0, 100.0).unwrap().0 - 2.75).abs() < 1e-5);
        let low = Shape::Cylinder {
            c: [3.0, 0.0],
            r: 0.25,
            z0: 0.0,
            z1: 0.4,
        };
        assert!(low.intersect(&ray, 0.0, 100.0).is_none());
        let sph = Shape::Sphere {
            c: [3.0, 0.0, 0.5],
            r: 0.5,
        };
        assert!((sph.intersect(&ray, 0.0, 100.0).unwrap().0 - 2.5).abs() < 1e-5);
        // Top cap seen from above.
        let down = Ray {
            o: [3.0, 0.0, 2.0],
            d: [0.0, 0.0, -1.0],
        };
        let (t, f) = low.intersect(&down, 0.0, 100.0).unwrap();
        assert_eq!(f, Face::CylinderTop);
        assert!((t - 1.6).abs() < 1e-6);
    }
}
