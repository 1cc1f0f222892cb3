//! Procedural textures for the simulated world: floors (tiles, wood, carpet, concrete, glossy
//! stone and vinyl), walls (paint, two-tone, wallpaper, blocks, panelling, with skirting
//! boards), and obstacle surfaces (cardboard, wood, laminate, metal, fabric, books, clothes,
//! foliage, posters, doors).
//!
//! Each texture is baked once per world into a small mip-mapped image that tiles seamlessly
//! over a period in metres (periodic value noise, patterns with an integer count per period),
//! so the per-pixel cost is one bilinear lookup at the mip level that matches the pixel's
//! footprint on the surface, which also keeps distant fine patterns (carpet, grout) from
//! aliasing. Colours are stored linear; the renderer applies the camera response.

use rand::RngExt;
use rand_pcg::Pcg64Mcg;

/// Linear RGB.
pub type Color = [f32; 3];

/// A baked, mip-mapped, seamlessly tiling texture.
#[derive(Clone, Debug)]
pub struct Texture {
    /// Extent of one tile in metres along s and t.
    period: [f32; 2],
    /// `false`: t is clamped to `[0, period_t]` instead of wrapping (walls: t is height).
    wrap_t: bool,
    /// `1 / period` and level 0 texels per metre along s (avoid divisions when sampling).
    inv_period: [f32; 2],
    texels_per_m: f32,
    levels: Vec<Level>,
}

#[derive(Clone, Debug)]
struct Level {
    w: usize,
    h: usize,
    data: Vec<Color>,
}

impl Texture {
    /// Bakes `f(s, t)` (metres) into a `w x h` texture covering `period`.
    pub fn bake(
        w: usize,
        h: usize,
        period: [f32; 2],
        wrap_t: bool,
        f: impl Fn(f32, f32) -> Color,
    ) -> Texture {
        // Power-of-two sizes let sampling wrap with a mask instead of a division.
        let (w, h) = (w.max(1).next_power_of_two(), h.max(1).next_power_of_two());
        let mut data = Vec::with_capacity(w * h);
        for j in 0..h {
            let t = (j as f32 + 0.5) / h as f32 * period[1];
            for i in 0..w {
                let s = (i as f32 + 0.5) / w as f32 * period[0];
                data.push(f(s, t));
            }
        }
        let mut levels = vec![Level { w, h, data }];
        while levels.last().is_some_and(|l| l.w > 1 && l.h > 1) {
            let prev = levels.last().expect("non-empty");
            let (nw, nh) = (prev.w / 2, prev.h / 2);
            let mut d = Vec::with_capacity(nw * nh);
            for j in 0..nh {
                for i in 0..nw {
                    let mut acc = [0.0f32; 3];
                    for (di, dj) in [(0, 0), (1, 0), (0, 1), (1, 1)] {
                        let p = prev.data[(2 * j + dj) * prev.w + 2 * i + di];
                        for k in 0..3 {
                            acc[k] += p[k] * 0.25;
                        }
                    }
                    d.push(acc);
                }
            }
            levels.push(Level {
                w: nw,
                h: nh,
                data: d,
            });
        }
        Texture {
            period,
            wrap_t,
            inv_period: [1.0 / period[0], 1.0 / period[1]],
            texels_per_m: w as f32 / period[0],
            levels,
        }
    }

    /// A single colour.
    pub fn solid(c: Color) -> Texture {
        Texture::bake(1, 1, [1.0, 1.0], true, |_, _| c)
    }

    /// Colour at surface coordinates `(s, t)` in metres for a pixel whose footprint on the
    /// surface is `footprint` metres.
    #[inline]
    pub fn sample(&self, s: f32, t: f32, footprint: f32) -> Color {
        let ratio = footprint * self.texels_per_m;
        let lvl = if ratio < 2.0 {
            0
        } else {
            // floor(log2(ratio)) from the float's exponent bits.
            (((ratio.to_bits() >> 23) & 0xff) as usize - 127).min(self.levels.len() - 1)
        };
        let l = &self.levels[lvl];
        let fs = s * self.inv_period[0] * l.w as f32 - 0.5;
        let mut ft = t * self.inv_period[1] * l.h as f32 - 0.5;
        if !self.wrap_t {
            ft = ft.clamp(0.0, l.h as f32 - 1.0);
        }
        let (i0, j0) = (fs.floor(), ft.floor());
        let (a, b) = (fs - i0, ft - j0);
        // Sizes are powers of two: two's-complement masking wraps negative indices too.
        let (i0, j0) = (i0 as i32, j0 as i32);
        let (mw, mh) = (l.w as i32 - 1, l.h as i32 - 1);
        let (x0, x1) = ((i0 & mw) as usize, ((i0 + 1) & mw) as usize);
        let (y0, y1) = if self.wrap_t {
            ((j0 & mh) as usize, ((j0 + 1) & mh) as usize)
        } else {
            let y0 = j0.clamp(0, mh) as usize;
            (y0, (y0 + 1).min(l.h - 1))
        };
        let p00 = l.data[y0 * l.w + x0];
        let p10 = l.data[y0 * l.w + x1];
        let p01 = l.data[y1 * l.w + x0];
        let p11 = l.data[y1 * l.w + x1];
        let mut out = [0.0; 3];
        for k in 0..3 {
            let top = p00[k] + (p10[k] - p00[k]) * a;
            let bot = p01[k] + (p11[k] - p01[k]) * a;
            out[k] = top + (bot - top) * b;
        }
        out
    }

    /// Extent of one tile in metres `(s, t)`.
    pub fn period(&self) -> [f32; 2] {
        self.period
    }

    /// Mean colour of the whole texture.
    pub fn mean(&self) -> Color {
        self.levels.last().expect("at least one level").data[0]
    }
}

// ---------------------------------------------------------------------------------------------
// Noise and colour helpers

#[inline]
fn hash2(x: i64, y: i64, seed: u32) -> u32 {
    let mut h = (x as u32).wrapping_mul(0x8da6_b343)
        ^ (y as u32).wrapping_mul(0xd816_3841)
        ^ seed.wrapping_mul(0xcb1a_b31f);
    h ^= h >> 13;
    h = h.wrapping_mul(0x5bd1_e995);
    h ^= h >> 15;
    h
}

/// Uniform in [0, 1) from integer coordinates.
#[inline]
pub fn hash01(x: i64, y: i64, seed: u32) -> f32 {
    (hash2(x, y, seed) >> 8) as f32 / (1u32 << 24) as f32
}

/// Periodic value noise in [0, 1): lattice `(x, y)`, periods `px, py` in lattice cells.
fn pnoise(x: f32, y: f32, px: i64, py: i64, seed: u32) -> f32 {
    let (xi, yi) = (x.floor(), y.floor());
    let (fx, fy) = (x - xi, y - yi);
    let (xi, yi) = (xi as i64, yi as i64);
    let sx = fx * fx * (3.0 - 2.0 * fx);
    let sy = fy * fy * (3.0 - 2.0 * fy);
    let h = |i: i64, j: i64| hash01(i.rem_euclid(px.max(1)), j.rem_euclid(py.max(1)), seed);
    let a = h(xi, yi) + (h(xi + 1, yi) - h(xi, yi)) * sx;
    let b = h(xi, yi + 1) + (h(xi + 1, yi + 1) - h(xi, yi + 1)) * sx;
    a + (b - a) * sy
}

/// Non-periodic value noise in [0, 1) at lattice coordinates (for large-scale variation that
/// breaks up the repetition of baked tiles).
#[inline]
pub fn value_noise(x: f32, y: f32, seed: u32) -> f32 {
    let (xi, yi) = (x.floor(), y.floor());
    let (fx, fy) = (x - xi, y - yi);
    let (xi, yi) = (xi as i64, yi as i64);
    let sx = fx * fx * (3.0 - 2.0 * fx);
    let sy = fy * fy * (3.0 - 2.0 * fy);
    let h = |i: i64, j: i64| hash01(i, j, seed);
    let a = h(xi, yi) + (h(xi + 1, yi) - h(xi, yi)) * sx;
    let b = h(xi, yi + 1) + (h(xi + 1, yi + 1) - h(xi, yi + 1)) * sx;
    a + (b - a) * sy
}

/// Periodic fractal noise in about [0, 1] over a tile of `period` metres with base feature
/// size `scale` metres (rounded so that an integer number of cells fits the period).
fn fbm(s: f32, t: f32, period: [f32; 2], scale: f32, octaves: u32, seed: u32) -> f32 {
    let mut sum = 0.0;
    let mut amp = 0.5;
    let mut norm = 0.0;
    let mut cells = [
        ((period[0] / scale).round() as i64).max(1),
        ((period[1] / scale).round() as i64).max(1),
    ];
    for o in 0..octaves {
        let x = s / period[0] * cells[0] as f32;
        let y = t / period[1] * cells[1] as f32;
        sum += amp * pnoise(x, y, cells[0], cells[1], seed.wrapping_add(o * 7919));
        norm += amp;
        amp *= 0.5;
        cells = [cells[0] * 2, cells[1] * 2];
    }
    sum / norm
}

/// sRGB-ish (gamma 2.2) colour to linear.
pub fn lin(c: [f32; 3]) -> Color {
    [c[0].powf(2.2), c[1].powf(2.2), c[2].powf(2.2)]
}

/// HSV (h in degrees, s and v in [0, 1]) to gamma-encoded RGB.
pub fn hsv(h: f32, s: f32, v: f32) -> [f32; 3] {
    let h = h.rem_euclid(360.0) / 60.0;
    let c = v * s;
    let x = c * (1.0 - (h % 2.0 - 1.0).abs());
    let (r, g, b) = match h as u32 {
        0 => (c, x, 0.0),
        1 => (x, c, 0.0),
        2 => (0.0, c, x),
        3 => (0.0, x, c),
        4 => (x, 0.0, c),
        _ => (c, 0.0, x),
    };
    let m = v - c;
    [r + m, g + m, b + m]
}

fn scale(c: Color, k: f32) -> Color {
    [c[0] * k, c[1] * k, c[2] * k]
}

fn mix(a: Color, b: Color, t: f32) -> Color {
    [
        a[0] + (b[0] - a[0]) * t,
        a[1] + (b[1] - a[1]) * t,
        a[2] + (b[2] - a[2]) * t,
    ]
}

fn smooth(e0: f32, e1: f32, x: f32) -> f32 {
    let t = ((x - e0) / (e1 - e0)).clamp(0.0, 1.0);
    t * t * (3.0 - 2.0 * t)
}

/// Distance-to-line mask: 1 on a line of half width `hw` at multiples of `spacing`.
fn lines(x: f32, spacing: f32, hw: f32) -> f32 {
    let d = (x - (x / spacing).round() * spacing).abs();
    1.0 - smooth(hw * 0.6, hw * 1.4, d)
}

/// A random linear colour: hue range, saturation and value ranges (gamma space).
fn rand_color(rng: &mut Pcg64Mcg, hue: (f32, f32), sat: (f32, f32), val: (f32, f32)) -> Color {
    let h = rng.random_range(hue.0..=hue.1);
    let s = rng.random_range(sat.0..=sat.1);
    let v = rng.random_range(val.0..=val.1);
    lin(hsv(h, s, v))
}

/// Any hue, moderate saturation: painted and manufactured surfaces.
fn rand_paint(rng: &mut Pcg64Mcg) -> Color {
    match rng.random_range(0..10) {
        // Whites, off-whites, greys: most office walls.
        0..=4 => rand_color(rng, (20.0, 60.0), (0.0, 0.15), (0.6, 0.97)),
        5 => rand_color(rng, (0.0, 360.0), (0.0, 0.05), (0.3, 0.8)),
        _ => rand_color(rng, (0.0, 360.0), (0.15, 0.6), (0.35, 0.95)),
    }
}

fn rand_wood_color(rng: &mut Pcg64Mcg) -> Color {
    rand_color(rng, (18.0, 42.0), (0.3, 0.75), (0.25, 0.9))
}

fn seed32(rng: &mut Pcg64Mcg) -> u32 {
    rng.random::<u32>()
}

// ---------------------------------------------------------------------------------------------
// Surface materials

/// How a surface reflects light: a baked colour texture plus a specular term.
#[derive(Clone, Debug)]
pub struct Material {
    pub tex: Texture,
    /// Specular strength (0 = matte).
    pub specular: f32,
    /// Phong exponent of the highlights.
    pub shininess: f32,
    /// What it is, for logs and the dataset's metadata.
    pub kind: &'static str,
}

impl Material {
    fn matte(tex: Texture, kind: &'static str) -> Material {
        Material {
            tex,
            specular: 0.0,
            shininess: 1.0,
            kind,
        }
    }
}

/// Floor material families.
pub const FLOOR_KINDS: [&str; 6] = ["tiles", "wood", "carpet", "concrete", "glossy", "vinyl"];

/// A random floor material.
pub fn floor(rng: &mut Pcg64Mcg, res: usize) -> Material {
    let kind = FLOOR_KINDS[rng.random_range(0..FLOOR_KINDS.len())];
    let sd = seed32(rng);
    match kind {
        "tiles" => {
            let tile = [0.2f32, 0.3, 0.4, 0.5, 0.6][rng.random_range(0..5)];
            let n = ((2.4 / tile).round() as i64).max(2);
            // An even count keeps the checkerboard seamless across the period.
            let n = n + n % 2;
            let period = tile * n as f32;
            let a = match rng.random_range(0..3) {
                0 => rand_color(rng, (20.0, 45.0), (0.05, 0.5), (0.4, 0.9)),
                1 => rand_color(rng, (0.0, 360.0), (0.0, 0.1), (0.2, 0.95)),
                _ => rand_color(rng, (0.0, 360.0), (0.2, 0.6), (0.3, 0.8)),
            };
            let checker = rng.random_bool(0.3);
            let b = if checker {
                rand_color(rng, (0.0, 360.0), (0.0, 0.4), (0.1, 0.95))
            } else {
                a
            };
            let grout = rand_color(rng, (20.0, 40.0), (0.0, 0.2), (0.2, 0.8));
            let gw = rng.random_range(0.002..0.006f32);
            let jitter = rng.random_range(0.03..0.15f32);
            let mottle = rng.random_range(0.05..0.3f32);
            let tex = Texture::bake(res, res, [period, period], true, move |s, t| {
                let (i, j) = ((s / tile) as i64, (t / tile) as i64);
                let base = if (i + j) % 2 == 0 { a } else { b };
                let k = 1.0 + jitter * (hash01(i % n, j % n, sd) - 0.5) * 2.0;
                let m = 1.0 + mottle * (fbm(s, t, [period, period], 0.05, 3, sd) - 0.5);
                let c = scale(base, k * m);
                let g = lines(s, tile, gw).max(lines(t, tile, gw));
                mix(c, grout, g)
            });
            Material {
                tex,
                specular: rng.random_range(0.0..0.25),
                shininess: 30.0,
                kind,
            }
        }
        "wood" => {
            let pw = rng.random_range(0.08..0.22f32);
            let rows = ((2.4 / pw).round() as i64).max(4);
            let pt = pw * rows as f32;
            let len = rng.random_range(0.6..1.6f32);
            let ps = len * 2.0;
            let base = rand_wood_color(rng);
            let dark = scale(base, rng.random_range(0.4..0.7));
            let var = rng.random_range(0.08..0.3f32);
            let ring = rng.random_range(20.0..80.0f32);
            let tex = Texture::bake(res, res, [ps, pt], true, move |s, t| {
                let row = (t / pw) as i64;
                let off = hash01(row % rows, 1, sd) * len;
                let ss = (s + off).rem_euclid(ps);
                let plank = (ss / len) as i64;
                let k = 1.0 + var * (hash01(row % rows, plank, sd ^ 77) - 0.5) * 2.0;
                let n = fbm(s, t, [ps, pt], 0.05, 3, sd);
                let grain = 0.5 + 0.5 * ((t - row as f32 * pw) * ring + n * 6.0).sin();
                let c = mix(scale(base, k), scale(dark, k), grain * 0.35);
                let seam = lines(t, pw, 0.0015).max(lines(ss, len, 0.0015));
                mix(c, scale(dark, 0.5), seam * 0.8)
            });
            Material {
                tex,
                specular: rng.random_range(0.0..0.35),
                shininess: 20.0,
                kind,
            }
        }
        "carpet" => {
            let base = rand_color(rng, (0.0, 360.0), (0.05, 0.5), (0.15, 0.7));
            let fleck = rand_color(rng, (0.0, 360.0), (0.0, 0.5), (0.1, 0.9));
            let tiles = rng.random_bool(0.4);
            let tsz = 0.5f32;
            let alt = scale(base, rng.random_range(0.75..1.2));
            let tex = Texture::bake(res, res, [2.0, 2.0], true, move |s, t| {
                let fine = fbm(s, t, [2.0, 2.0], 0.006, 2, sd);
                let mot = fbm(s, t, [2.0, 2.0], 0.25, 2, sd ^ 5);
                let mut c = if tiles && ((s / tsz) as i64 + (t / tsz) as i64) % 2 == 1 {
                    alt
                } else {
                    base
                };
                c = scale(c, 0.7 + 0.6 * fine * (0.8 + 0.4 * mot));
                if hash01((s * 200.0) as i64, (t * 200.0) as i64, sd ^ 9) > 0.97 {
                    c = mix(c, fleck, 0.35);
                }
                c
            });
            Material::matte(tex, kind)
        }
        "concrete" => {
            let base = rand_color(rng, (20.0, 50.0), (0.0, 0.12), (0.35, 0.75));
            let joint = rng.random_range(1.0..3.0f32);
            let per = joint * 2.0;
            let tex = Texture::bake(res, res, [per, per], true, move |s, t| {
                let n = fbm(s, t, [per, per], 0.4, 5, sd);
                let spots = fbm(s, t, [per, per], 0.02, 2, sd ^ 3);
                let mut c = scale(base, 0.75 + 0.5 * n);
                if spots > 0.72 {
                    c = scale(c, 0.85);
                }
                let j = lines(s, joint, 0.003).max(lines(t, joint, 0.003));
                mix(c, scale(base, 0.45), j)
            });
            Material {
                tex,
                specular: rng.random_range(0.0..0.15),
                shininess: 10.0,
                kind,
            }
        }
        "glossy" => {
            let tile = [0.4f32, 0.6, 0.8][rng.random_range(0..3)];
            let n = ((2.4 / tile).round() as i64).max(2);
            let per = tile * n as f32;
            let base = rand_color(rng, (0.0, 360.0), (0.0, 0.25), (0.45, 0.95));
            let vein = scale(base, rng.random_range(0.5..0.85));
            let tex = Texture::bake(res, res, [per, per], true, move |s, t| {
                let n1 = fbm(s, t, [per, per], 0.3, 4, sd);
                let v = (1.0 - ((n1 * 12.0).sin()).abs()).powf(8.0);
                let c = mix(base, vein, v * 0.7);
                mix(
                    c,
                    scale(base, 0.6),
                    lines(s, tile, 0.0015).max(lines(t, tile, 0.0015)),
                )
            });
            Material {
                tex,
                specular: rng.random_range(0.5..1.2),
                shininess: rng.random_range(60.0..300.0),
                kind,
            }
        }
        _ => {
            // Vinyl / linoleum with speckles.
            let base = rand_color(rng, (0.0, 360.0), (0.05, 0.45), (0.35, 0.85));
            let sp = rand_color(rng, (0.0, 360.0), (0.0, 0.3), (0.1, 0.95));
            let density = rng.random_range(0.85..0.97f32);
            let tex = Texture::bake(res, res, [2.0, 2.0], true, move |s, t| {
                let n = fbm(s, t, [2.0, 2.0], 0.15, 3, sd);
                let mut c = scale(base, 0.88 + 0.24 * n);
                if hash01((s * 250.0) as i64, (t * 250.0) as i64, sd) > density {
                    c = mix(c, sp, 0.7);
                }
                c
            });
            Material {
                tex,
                specular: rng.random_range(0.1..0.6),
                shininess: 40.0,
                kind,
            }
        }
    }
}

/// Height of wall textures (t = height above the floor); above it the top row repeats.
pub const WALL_TEX_HEIGHT: f32 = 1.6;

/// A random wall finish, with a skirting board.
pub fn wall(rng: &mut Pcg64Mcg, res: usize) -> Material {
    let sd = seed32(rng);
    let paint = rand_paint(rng);
    let skirt_h = rng.random_range(0.0..0.14f32);
    let skirt = match rng.random_range(0..3) {
        0 => lin([0.92, 0.92, 0.9]),
        1 => rand_wood_color(rng),
        _ => rand_color(rng, (0.0, 360.0), (0.0, 0.3), (0.08, 0.5)),
    };
    let style = rng.random_range(0..6);
    let second = rand_paint(rng);
    let dado = rng.random_range(0.7..1.1f32);
    let stripe = rng.random_range(0.03..0.3f32);
    let (bw, bh) = (
        rng.random_range(0.3..0.5f32),
        rng.random_range(0.1..0.25f32),
    );
    let grime = rng.random_range(0.0..0.15f32);
    let per = 2.4f32;
    let tex = Texture::bake(res, res, [per, WALL_TEX_HEIGHT], false, move |s, z| {
        let n = fbm(s, z, [per, WALL_TEX_HEIGHT], 0.2, 3, sd);
        let fine = fbm(s, z, [per, WALL_TEX_HEIGHT], 0.01, 1, sd ^ 1);
        let mut c = match style {
            // Two-tone with a dado rail.
            1 => {
                let mut c = if z < dado { second } else { paint };
                if (z - dado).abs() < 0.02 {
                    c = scale(skirt, 0.9);
                }
                c
            }
            // Striped wallpaper.
            2 => {
                let k = ((s / stripe) as i64) % 2;
                if k == 0 {
                    paint
                } else {
                    mix(paint, second, 0.5)
                }
            }
            // Painted concrete blocks.
            3 => {
                let row = (z / bh) as i64;
                let off = if row % 2 == 0 { 0.0 } else { bw * 0.5 };
                let m = lines(z, bh, 0.004).max(lines(s + off, bw, 0.004));
                mix(paint, scale(paint, 0.7), m)
            }
            // Wood panelling below the dado.
            4 => {
                if z < dado {
                    let board = lines(s, 0.12, 0.002);
                    mix(scale(second, 0.9 + 0.2 * n), scale(second, 0.5), board)
                } else {
                    paint
                }
            }
            _ => paint,
        };
        c = scale(c, 0.93 + 0.1 * n + 0.04 * fine);
        // Scuffs near the floor.
        c = scale(c, 1.0 - grime * (1.0 - smooth(0.0, 0.35, z)) * n);
        if z < skirt_h {
            c = if z > skirt_h - 0.008 {
                scale(skirt, 0.7)
            } else {
                skirt
            };
        }
        c
    });
    Material::matte(tex, "wall")
}

/// Obstacle surface families.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Surface {
    Cardboard,
    Wood,
    Laminate,
    Metal,
    Fabric,
    Plastic,
    Books,
    Clothes,
    Trousers,
    Skin,
    Foliage,
    Pot,
    Poster,
    Door,
    Radiator,
}

/// A random material of family `kind`.
pub fn surface(rng: &mut Pcg64Mcg, kind: Surface, res: usize) -> Material {
    let sd = seed32(rng);
    let n2 = move |s: f32, t: f32, per: f32, sc: f32| fbm(s, t, [per, per], sc, 2, sd);
    match kind {
        Surface::Cardboard => {
            let base = rand_color(rng, (25.0, 40.0), (0.35, 0.6), (0.45, 0.8));
            let tape = rng.random_bool(0.5);
            let tex = Texture::bake(res, res, [1.0, 1.0], true, move |s, t| {
                let mut c = scale(base, 0.85 + 0.3 * n2(s, t, 1.0, 0.05));
                c = scale(c, 1.0 - 0.08 * lines(t, 0.008, 0.001));
                if tape && (s - 0.5).abs() < 0.025 {
                    c = mix(c, lin([0.8, 0.7, 0.5]), 0.6);
                }
                // Printed markings.
                if hash01((s * 6.0) as i64, (t * 4.0) as i64, sd) > 0.93
                    && lines(s * 6.0, 1.0, 0.3) < 0.5
                {
                    c = scale(c, 0.45);
                }
                c
            });
            Material::matte(tex, "cardboard")
        }
        Surface::Wood => {
            let base = rand_wood_color(rng);
            let ring = rng.random_range(20.0..70.0f32);
            let tex = Texture::bake(res, res, [1.0, 1.0], true, move |s, t| {
                let n = n2(s, t, 1.0, 0.1);
                let g = 0.5 + 0.5 * (t * ring + n * 8.0).sin();
                scale(base, 0.75 + 0.3 * g)
            });
            Material {
                tex,
                specular: 0.15,
                shininess: 20.0,
                kind: "wood",
            }
        }
        Surface::Laminate | Surface::Plastic => {
            let base = if kind == Surface::Plastic {
                rand_color(rng, (0.0, 360.0), (0.4, 0.95), (0.3, 0.95))
            } else {
                rand_paint(rng)
            };
            let tex = Texture::bake(res / 4, res / 4, [1.0, 1.0], true, move |s, t| {
                scale(base, 0.95 + 0.1 * n2(s, t, 1.0, 0.1))
            });
            Material {
                tex,
                specular: 0.3,
                shininess: 40.0,
                kind: "laminate",
            }
        }
        Surface::Metal => {
            let base = rand_color(rng, (0.0, 360.0), (0.0, 0.15), (0.05, 0.85));
            let tex = Texture::bake(res / 4, res / 4, [0.5, 0.5], true, move |s, t| {
                scale(base, 0.9 + 0.2 * fbm(s, t, [0.5, 0.5], 0.01, 1, sd))
            });
            Material {
                tex,
                specular: 0.8,
                shininess: 60.0,
                kind: "metal",
            }
        }
        Surface::Fabric | Surface::Clothes | Surface::Trousers => {
            let base = match kind {
                Surface::Trousers => rand_color(rng, (200.0, 240.0), (0.0, 0.6), (0.08, 0.45)),
                _ => rand_color(rng, (0.0, 360.0), (0.0, 0.85), (0.15, 0.9)),
            };
            let other = rand_color(rng, (0.0, 360.0), (0.0, 0.9), (0.1, 0.95));
            let pattern = if kind == Surface::Clothes {
                rng.random_range(0..3)
            } else {
                0
            };
            let sw = rng.random_range(0.02..0.1f32);
            let tex = Texture::bake(res / 2, res / 2, [1.0, 1.0], true, move |s, t| {
                let w = 0.9 + 0.2 * fbm(s, t, [1.0, 1.0], 0.004, 1, sd);
                let fold = 0.85 + 0.3 * n2(s, t, 1.0, 0.12);
                let c = match pattern {
                    1 if ((t / sw) as i64) % 2 == 0 => other,
                    2 if ((s / sw) as i64 + (t / sw) as i64) % 2 == 0 => other,
                    _ => base,
                };
                scale(c, w * fold)
            });
            Material::matte(tex, "fabric")
        }
        Surface::Skin => {
            let base = rand_color(rng, (15.0, 35.0), (0.25, 0.6), (0.3, 0.95));
            Material::matte(Texture::solid(base), "skin")
        }
        Surface::Books => {
            let board = rand_wood_color(rng);
            let level = rng.random_range(0.3..0.4f32);
            let tex = Texture::bake(res, res, [2.0, level * 4.0], true, move |s, z| {
                let zl = z.rem_euclid(level);
                if zl < 0.025 {
                    return board;
                }
                // Books of random width, height and colour along the shelf.
                let slot = (s / 0.035) as i64;
                let row = (z / level) as i64;
                let hgt = 0.15 + 0.18 * hash01(slot, row, sd ^ 2);
                if zl - 0.025 > hgt.min(level - 0.04) || hash01(slot, row, sd ^ 4) > 0.85 {
                    return scale(board, 0.25);
                }
                let h = hash01(slot, row, sd) * 360.0;
                let c = lin(hsv(
                    h,
                    0.3 + 0.5 * hash01(slot, row, sd ^ 3),
                    0.25 + 0.6 * hash01(row, slot, sd),
                ));
                let edge = lines(s, 0.035, 0.001);
                mix(c, scale(c, 0.4), edge)
            });
            Material::matte(tex, "books")
        }
        Surface::Foliage => {
            let g = rand_color(rng, (70.0, 140.0), (0.4, 0.9), (0.15, 0.6));
            let g2 = rand_color(rng, (60.0, 150.0), (0.3, 0.9), (0.05, 0.4));
            let tex = Texture::bake(res / 2, res / 2, [0.8, 0.8], true, move |s, t| {
                let n = fbm(s, t, [0.8, 0.8], 0.03, 3, sd);
                let leaf = smooth(0.45, 0.6, n);
                mix(g2, g, leaf)
            });
            Material::matte(tex, "foliage")
        }
        Surface::Pot => {
            let base = match rng.random_range(0..3) {
                0 => rand_color(rng, (10.0, 25.0), (0.5, 0.8), (0.4, 0.8)),
                _ => rand_color(rng, (0.0, 360.0), (0.0, 0.6), (0.1, 0.95)),
            };
            let tex = Texture::bake(res / 4, res / 4, [1.0, 1.0], true, move |s, t| {
                scale(base, 0.9 + 0.2 * n2(s, t, 1.0, 0.1))
            });
            Material {
                tex,
                specular: 0.3,
                shininess: 30.0,
                kind: "pot",
            }
        }
        Surface::Poster => {
            // An abstract print: background, blocks, circles and lines of "text".
            let bg = rand_color(rng, (0.0, 360.0), (0.0, 0.9), (0.2, 0.98));
            let mut blocks = Vec::new();
            for _ in 0..rng.random_range(2..7) {
                let c = rand_color(rng, (0.0, 360.0), (0.2, 1.0), (0.1, 0.95));
                let x0 = rng.random_range(0.0..0.9f32);
                let y0 = rng.random_range(0.0..0.9f32);
                let w = rng.random_range(0.05..0.6f32);
                let h = rng.random_range(0.05..0.6f32);
                let round = rng.random_bool(0.4);
                blocks.push((c, x0, y0, w, h, round));
            }
            let text = rng.random_bool(0.7);
            let ink = rand_color(rng, (0.0, 360.0), (0.0, 0.5), (0.0, 0.3));
            let tex = Texture::bake(res / 2, res / 2, [1.0, 1.0], false, move |s, t| {
                let mut c = bg;
                for &(bc, x0, y0, w, h, round) in &blocks {
                    let inside = if round {
                        let (dx, dy) = (
                            (s - x0 - w / 2.0) / (w / 2.0),
                            (t - y0 - h / 2.0) / (h / 2.0),
                        );
                        dx * dx + dy * dy < 1.0
                    } else {
                        s > x0 && s < x0 + w && t > y0 && t < y0 + h
                    };
                    if inside {
                        c = bc;
                    }
                }
                if text && t < 0.3 && t > 0.05 && s > 0.08 && s < 0.92 {
                    let line = ((t / 0.035) as i64) % 2 == 0;
                    let word = hash01((s / 0.03) as i64, (t / 0.035) as i64, sd) > 0.25;
                    if line && word {
                        c = ink;
                    }
                }
                // White border.
                if !(0.03..=0.97).contains(&s) || !(0.03..=0.97).contains(&t) {
                    c = lin([0.93, 0.93, 0.93]);
                }
                c
            });
            Material::matte(tex, "poster")
        }
        Surface::Door => {
            let base = if rng.random_bool(0.5) {
                rand_wood_color(rng)
            } else {
                rand_paint(rng)
            };
            let tex = Texture::bake(res / 2, res / 2, [1.0, 2.0], false, move |s, z| {
                let n = n2(s, z, 1.0, 0.1);
                let panel = lines(s, 1.0, 0.08).max(lines(z, 0.7, 0.05));
                scale(base, (0.85 + 0.2 * n) * (1.0 - 0.15 * panel))
            });
            Material {
                tex,
                specular: 0.2,
                shininess: 20.0,
                kind: "door",
            }
        }
        Surface::Radiator => {
            let base = rand_color(rng, (0.0, 360.0), (0.0, 0.1), (0.75, 0.95));
            let fin = rng.random_range(0.03..0.07f32);
            let tex = Texture::bake(res / 2, res / 2, [1.0, 1.0], true, move |s, _| {
                scale(base, 1.0 - 0.45 * lines(s, fin, fin * 0.15))
            });
            Material {
                tex,
                specular: 0.3,
                shininess: 30.0,
                kind: "radiator",
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn textures_tile_seamlessly_and_mip_to_their_mean() {
        let mut rng = Pcg64Mcg::seed_from_u64(3);
        for _ in 0..6 {
            let m = floor(&mut rng, 64);
            let a = m.tex.sample(0.001, 0.5, 0.0);
            let b = m.tex.sample(m.tex.period()[0] + 0.001, 0.5, 0.0);
            for k in 0..3 {
                assert!((a[k] - b[k]).abs() < 1e-6, "{} not periodic", m.kind);
            }
            // A huge footprint samples the coarsest level: the mean.
            let far = m.tex.sample(0.3, 0.7, 1e6);
            assert_eq!(far, m.tex.mean());
        }
    }

    #[test]
    fn periodic_noise_wraps() {
        for (x, y) in [(0.3f32, 0.7f32), (2.9, 1.1)] {
            let a = pnoise(x, y, 3, 2, 9);
            let b = pnoise(x + 3.0, y + 2.0, 3, 2, 9);
            assert!((a - b).abs() < 1e-6);
        }
    }
}
