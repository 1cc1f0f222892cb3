"""A second, independent renderer of labelled floor scenes, to measure how navcam's models
generalise beyond the simulator they were trained on (dev only; never run in CI). Stop 30 also
tried it as a second source of segmenter training frames (`models/README.md`, "Stop 30"; not in
the committed models).

    python -m models.train.altrender --out /work/data/alt-v1 --n 1000 --seed 1 \
        --textures /tmp/sktex
    # training frames: procedural textures only, so the photographs stay unseen in training
    python -m models.train.altrender --out /work/data/alt-tr/s101 --n 1500 --seed 101

navcam's own simulator (`src/sim/`) renders every training and test set; a model tuned on it
may have learnt its look (its textures, its light, its objects) instead of "floor". This module
shares no code with it: a numpy ray caster written from the product's documented conventions
only (the rig of `src/rig.rs`: 0.95 m up, pitched 25 deg down, fx = fy = 271.63 px at 320x240;
the label rule of `src/nav.rs`: seven headings, 0.6 m corridors, 2 m cap, Straight at 1.5 m,
Blocked under 1 m; the rule itself is `standin.label_from_free`, the Python stand-in generator's
copy). What differs from navcam's simulator on purpose:

- **textures from photographs**: with `--textures DIR` (any folder of PNG / JPEG files; the
  sets in `models/README.md` used 16 samples of the scikit-image 0.26.0 wheel, BSD-3-Clause:
  brick, gravel, grass for floors, the camera man, the coffee cup, ... for walls and objects)
  floors, walls and objects take tiles of real images, as well as procedural planks, tiles and
  carpet (the only textures without `--textures`), tinted at random;
- **light**: one point light under the ceiling with hard cast shadows on the floor and on the
  objects, Lambert shading, an ambient term, exposure and white balance drawn per frame;
- **objects**: oriented boxes, cylinders, thin panels and tables (a top on four legs, the floor
  under them visible but not drivable: their footprint is the top's), in rooms of 3-10 m with
  an optional partition wall;
- **camera effects**: blur, vignetting, Gaussian noise and a JPEG round trip.

Output is navcam's class-folder layout (`DIR/{Left,Straight,Right,Blocked}/NNNN.left.png` +
`NNNN.floor.png`, 255 = floor) with `labels.jsonl` (label, the seven free distances `f`, pose,
room and seed), so `navcam eval --data DIR --pipeline P`, `navcam segment --truth` and the
Python loaders read it as they read `navcam sim dataset`'s. There is no right image: the
stereo pipelines (`agent`, `disp-*`, `branched`) cannot be scored on it.
"""

from __future__ import annotations

import argparse
import io
import json
import math
from pathlib import Path

import numpy as np
from PIL import Image, ImageFilter

from . import standin

W, H = 320, 240
FX = FY = 271.6260990921743
CX, CY = 159.5, 119.5
CAM_H = 0.95
PITCH = math.radians(25.0)
HEADINGS = np.radians(np.array([-30, -20, -10, 0, 10, 20, 30], dtype=np.float64))
HALF_CORRIDOR = 0.30
FREE_CAP = 2.0
BLOCKED_MAX_M = 1.0
CLEARANCE = 0.27  # Pepper's radius (0.24 m) + 3 cm
LABELS = ("Left", "Straight", "Right", "Blocked")
CEILING = 2.6
# Photographs (by file stem) that look like a floor covering: used for floors only; every
# other photograph is used for walls (rarely, as posters would be) and objects.
FLOOR_LIKE = {"brick", "gravel", "grass", "rough-wall"}


def label_from_free(f: np.ndarray) -> str:
    """The rule of `src/nav.rs` (`standin.label_from_free`, with the product's 1 m Blocked
    bound)."""
    return standin.label_from_free(list(f), BLOCKED_MAX_M)


# ---------------------------------------------------------------- textures


class Textures:
    """Grey-level texture tiles (values about 0..1) from image files and procedures."""

    def __init__(self, folder: Path | None, rng: np.random.Generator,
                 photo_share: float | None = None):
        self.photos: list[np.ndarray] = []
        self.floor_photos: list[np.ndarray] = []
        self.photo_share = photo_share
        if folder is not None:
            for p in sorted(folder.iterdir()):
                if p.suffix.lower() in (".png", ".jpg", ".jpeg"):
                    im = np.asarray(Image.open(p).convert("RGB"), dtype=np.float32) / 255.0
                    (self.floor_photos if p.stem in FLOOR_LIKE else self.photos).append(im)
        self.rng = rng

    def procedural(self) -> np.ndarray:
        rng = self.rng
        n = 256
        kind = rng.integers(0, 4)
        yy, xx = np.mgrid[0:n, 0:n].astype(np.float32)
        if kind == 0:  # planks
            k = int(rng.integers(4, 10))
            plank = (yy // (n / k)).astype(int)
            shade = rng.uniform(0.7, 1.0, size=k + 1)[plank]
            grain = 0.08 * np.sin(xx / rng.uniform(3, 12) + 3 * np.sin(yy / 17.0))
            t = shade + grain
            t[(yy % (n / k)) < 2] *= 0.5
        elif kind == 1:  # tiles with grout
            k = int(rng.integers(2, 8))
            s = n / k
            t = rng.uniform(0.8, 1.0, size=(k + 1, k + 1))[(yy // s).astype(int), (xx // s).astype(int)]
            grout = ((yy % s) < 3) | ((xx % s) < 3)
            t = np.where(grout, rng.uniform(0.3, 0.9), t)
        elif kind == 2:  # carpet: smoothed noise
            t = rng.normal(0, 1, size=(n, n)).astype(np.float32)
            for _ in range(int(rng.integers(1, 4))):
                t = (t + np.roll(t, 1, 0) + np.roll(t, 1, 1) + np.roll(t, -1, 0) + np.roll(t, -1, 1)) / 5
            t = 0.75 + 0.25 * t / (np.abs(t).max() + 1e-6)
        else:  # plain with faint noise
            t = 0.9 + 0.03 * rng.normal(0, 1, size=(n, n)).astype(np.float32)
        return np.repeat(t[:, :, None], 3, axis=2).astype(np.float32)

    def draw(self, photo_p: float, floor: bool = False) -> np.ndarray:
        """A texture: a photograph with probability `photo_p` (or the `photo_share` given at
        construction, for every surface) where there are photographs, else a procedural one."""
        bank = self.floor_photos if floor else self.photos
        if self.photo_share is not None:
            photo_p = self.photo_share
        if bank and self.rng.random() < photo_p:
            t = bank[int(self.rng.integers(0, len(bank)))]
            if self.rng.random() < 0.5:
                t = np.repeat(t.mean(axis=2, keepdims=True), 3, axis=2)
            return t
        return self.procedural()


class Material:
    """A texture tinted by a colour, mapped with a scale (m per tile) and a rotation."""

    def __init__(self, tex: np.ndarray, colour: np.ndarray, scale: float, angle: float):
        self.tex, self.colour, self.scale = tex, colour, scale
        self.c, self.s = math.cos(angle), math.sin(angle)

    def sample(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        th, tw = self.tex.shape[:2]
        ua = (self.c * a - self.s * b) / self.scale
        ub = (self.s * a + self.c * b) / self.scale
        i = np.floor((ub % 1.0) * th).astype(int) % th
        j = np.floor((ua % 1.0) * tw).astype(int) % tw
        return self.tex[i, j] * self.colour


def random_colour(rng: np.random.Generator, sat: float) -> np.ndarray:
    base = rng.uniform(0.25, 1.0)
    c = base * (1 - sat) + sat * rng.uniform(0.0, 1.0, size=3)
    return np.clip(c, 0.05, 1.0).astype(np.float32)


# ---------------------------------------------------------------- scene


class Box:
    """An oriented box: centre, half sizes along its own axes, yaw, z range."""

    def __init__(self, cx, cy, hx, hy, yaw, z0, z1, mat):
        self.cx, self.cy, self.hx, self.hy, self.z0, self.z1 = cx, cy, hx, hy, z0, z1
        self.c, self.s = math.cos(yaw), math.sin(yaw)
        self.mat = mat

    def footprint(self) -> np.ndarray:
        pts = []
        for sx, sy in ((-1, -1), (1, -1), (1, 1), (-1, 1)):
            lx, ly = sx * self.hx, sy * self.hy
            pts.append((self.cx + self.c * lx - self.s * ly, self.cy + self.s * lx + self.c * ly))
        return np.array(pts)

    def hit(self, o, d):
        """Ray parameters of the nearest hit (inf where none), the normals, texture coords;
        `o` is one origin (3,) or one per ray (the shadow rays)."""
        ox, oy = o[..., 0] - self.cx, o[..., 1] - self.cy
        lx = self.c * ox + self.s * oy
        ly = -self.s * ox + self.c * oy
        dx = self.c * d[..., 0] + self.s * d[..., 1]
        dy = -self.s * d[..., 0] + self.c * d[..., 1]
        dz = d[..., 2]
        lo = np.array([-self.hx, -self.hy, self.z0])
        hi = np.array([self.hx, self.hy, self.z1])
        org = np.stack(np.broadcast_arrays(lx, ly, o[..., 2]), axis=-1)
        dirs = np.stack([dx, dy, dz], axis=-1)
        with np.errstate(divide="ignore", invalid="ignore"):
            inv = 1.0 / np.where(np.abs(dirs) < 1e-12, 1e-12, dirs)
            t1 = (lo - org) * inv
            t2 = (hi - org) * inv
        tmin = np.minimum(t1, t2)
        tmax = np.maximum(t1, t2)
        tn = tmin.max(axis=-1)
        tf = tmax.min(axis=-1)
        axis = tmin.argmax(axis=-1)
        ok = (tf >= tn) & (tf > 1e-6) & (tn > 1e-6)
        t = np.where(ok, tn, np.inf)
        # local normal of the entry face
        sign = -np.sign(np.take_along_axis(dirs, axis[..., None], axis=-1)[..., 0])
        nl = np.zeros(dirs.shape, dtype=np.float64)
        np.put_along_axis(nl, axis[..., None], sign[..., None], axis=-1)
        nw = np.stack([self.c * nl[..., 0] - self.s * nl[..., 1],
                       self.s * nl[..., 0] + self.c * nl[..., 1], nl[..., 2]], axis=-1)
        p = org + dirs * np.where(np.isfinite(t), t, 0)[..., None]
        ta = np.where(axis == 0, p[..., 1], p[..., 0])
        tb = np.where(axis == 2, p[..., 1], p[..., 2])
        return t, nw, ta, tb


class Cylinder:
    def __init__(self, cx, cy, r, z0, z1, mat):
        self.cx, self.cy, self.r, self.z0, self.z1, self.mat = cx, cy, r, z0, z1, mat

    def footprint(self) -> np.ndarray:
        a = np.linspace(0, 2 * math.pi, 32, endpoint=False)
        return np.stack([self.cx + self.r * np.cos(a), self.cy + self.r * np.sin(a)], axis=1)

    def hit(self, o, d):
        """As `Box.hit`."""
        ox, oy = o[..., 0] - self.cx, o[..., 1] - self.cy
        dx, dy, dz = d[..., 0], d[..., 1], d[..., 2]
        a = dx * dx + dy * dy
        b = 2 * (ox * dx + oy * dy)
        c = ox * ox + oy * oy - self.r * self.r
        disc = b * b - 4 * a * c
        with np.errstate(invalid="ignore", divide="ignore"):
            sq = np.sqrt(np.maximum(disc, 0))
            ts = (-b - sq) / (2 * np.maximum(a, 1e-12))
        z = o[..., 2] + ts * dz
        side = (disc >= 0) & (ts > 1e-6) & (z >= self.z0) & (z <= self.z1)
        t_side = np.where(side, ts, np.inf)
        # top cap (seen from above) and bottom cap (seen from below)
        with np.errstate(divide="ignore", invalid="ignore"):
            tt = (self.z1 - o[..., 2]) / np.where(np.abs(dz) < 1e-12, 1e-12, dz)
            tb_ = (self.z0 - o[..., 2]) / np.where(np.abs(dz) < 1e-12, 1e-12, dz)
        cap_t = np.where(dz < 0, tt, tb_)
        px, py = ox + cap_t * dx, oy + cap_t * dy
        cap = (cap_t > 1e-6) & (px * px + py * py <= self.r * self.r)
        t_cap = np.where(cap, cap_t, np.inf)
        t = np.minimum(t_side, t_cap)
        use_cap = t_cap < t_side
        p = np.stack([ox + t * dx, oy + t * dy], axis=-1)
        p = np.where(np.isfinite(t)[..., None], p, 0)
        nrm = np.zeros(d.shape)
        nrm[..., 0] = np.where(use_cap, 0, p[..., 0] / self.r)
        nrm[..., 1] = np.where(use_cap, 0, p[..., 1] / self.r)
        nrm[..., 2] = np.where(use_cap, np.where(dz < 0, 1.0, -1.0), 0)
        ang = np.arctan2(p[..., 1], p[..., 0]) * self.r
        zz = np.where(use_cap, p[..., 1], o[..., 2] + np.where(np.isfinite(t), t, 0) * dz)
        return t, nrm, np.where(use_cap, p[..., 0], ang), zz


def room_walls(rw: float, rd: float, mats) -> list[Box]:
    """The four walls of a `rw` x `rd` room from the origin, as thin boxes (so one
    intersection routine serves all); `mats[0]` for the walls across x, `mats[1]` the others."""
    t = 0.1
    return [
        Box(rw / 2, -t / 2, rw / 2 + t, t / 2, 0.0, 0.0, CEILING, mats[0]),
        Box(rw / 2, rd + t / 2, rw / 2 + t, t / 2, 0.0, 0.0, CEILING, mats[1]),
        Box(-t / 2, rd / 2, t / 2, rd / 2 + t, 0.0, 0.0, CEILING, mats[1]),
        Box(rw + t / 2, rd / 2, t / 2, rd / 2 + t, 0.0, 0.0, CEILING, mats[0]),
    ]


class Scene:
    def __init__(self, rng: np.random.Generator, tex: Textures):
        self.rng = rng
        self.rw = rng.uniform(3.0, 10.0)
        self.rd = rng.uniform(3.0, 10.0)
        self.floor = Material(tex.draw(0.5, floor=True), random_colour(rng, 0.5), rng.uniform(0.4, 2.5),
                              rng.uniform(0, math.pi))
        wall_mats = [Material(tex.draw(0.15), random_colour(rng, 0.4), rng.uniform(0.5, 3.0), 0.0)
                     for _ in range(2)]
        self.ceiling_colour = random_colour(rng, 0.1) * 0.9
        self.skirting = random_colour(rng, 0.3) * rng.uniform(0.2, 1.0) if rng.random() < 0.6 else None
        self.objects: list = []
        rw, rd = self.rw, self.rd
        self.walls = room_walls(rw, rd, wall_mats)
        if rng.random() < 0.4:  # a partition with a gap
            x = rng.uniform(0.3, 0.7) * rw
            gap0 = rng.uniform(0.2, 0.6) * rd
            gap1 = gap0 + rng.uniform(0.8, 1.6)
            m = wall_mats[int(rng.integers(0, 2))]
            self.walls.append(Box(x, gap0 / 2, 0.05, gap0 / 2, 0.0, 0.0, CEILING, m))
            if gap1 < rd:
                self.walls.append(Box(x, (gap1 + rd) / 2, 0.05, (rd - gap1) / 2, 0.0, 0.0, CEILING, m))
        for _ in range(int(rng.integers(2, 14))):
            self.add_object(tex)
        self.light = np.array([rng.uniform(0.2, 0.8) * rw, rng.uniform(0.2, 0.8) * rd,
                               CEILING - 0.1])
        self.ambient = rng.uniform(0.25, 0.6)
        self.diffuse = rng.uniform(0.5, 1.1)

    def add_object(self, tex: Textures):
        rng = self.rng
        cx, cy = rng.uniform(0.2, self.rw - 0.2), rng.uniform(0.2, self.rd - 0.2)
        mat = Material(tex.draw(0.5), random_colour(rng, 0.8), rng.uniform(0.2, 1.0),
                       rng.uniform(0, math.pi))
        kind = rng.choice(["box", "box", "cyl", "panel", "table"])
        yaw = rng.uniform(0, math.pi)
        if kind == "box":
            hx, hy = rng.uniform(0.05, 0.6, size=2)
            self.objects.append([Box(cx, cy, hx, hy, yaw, 0.0, rng.uniform(0.05, 1.6), mat)])
        elif kind == "cyl":
            self.objects.append([Cylinder(cx, cy, rng.uniform(0.05, 0.4), 0.0,
                                          rng.uniform(0.1, 1.5), mat)])
        elif kind == "panel":
            self.objects.append([Box(cx, cy, rng.uniform(0.3, 1.2), rng.uniform(0.01, 0.04), yaw,
                                     0.0, rng.uniform(0.5, 2.0), mat)])
        else:
            hx, hy = rng.uniform(0.3, 0.8), rng.uniform(0.3, 0.6)
            top = rng.uniform(0.6, 0.8)
            parts = [Box(cx, cy, hx, hy, yaw, top - 0.04, top, mat)]
            c, s = math.cos(yaw), math.sin(yaw)
            for sx, sy in ((-1, -1), (1, -1), (1, 1), (-1, 1)):
                lx, ly = sx * (hx - 0.04), sy * (hy - 0.04)
                parts.append(Box(cx + c * lx - s * ly, cy + s * lx + c * ly, 0.025, 0.025, yaw,
                                 0.0, top - 0.04, mat))
            self.objects.append(parts)

    def footprints(self) -> list[np.ndarray]:
        out = [o[0].footprint() for o in self.objects]  # a table's is its top
        out += [w.footprint() for w in self.walls]
        return out

    def surfaces(self):
        for w in self.walls:
            yield w
        for o in self.objects:
            yield from o


def boundary_points(polys: list[np.ndarray], step: float = 0.01) -> np.ndarray:
    pts = []
    for p in polys:
        q = np.roll(p, -1, axis=0)
        for a, b in zip(p, q):
            n = max(2, int(math.ceil(np.hypot(*(b - a)) / step)) + 1)
            tt = np.linspace(0, 1, n)[:, None]
            pts.append(a + (b - a) * tt)
    return np.concatenate(pts)


def inside_any(p: np.ndarray, polys: list[np.ndarray]) -> bool:
    for poly in polys:
        q = np.roll(poly, -1, axis=0)
        cross = (q[:, 0] - poly[:, 0]) * (p[1] - poly[:, 1]) - (q[:, 1] - poly[:, 1]) * (p[0] - poly[:, 0])
        if (cross >= 0).all() or (cross <= 0).all():
            return True
    return False


def free_space(pose, pts: np.ndarray) -> np.ndarray:
    """Free distance per heading: the corridor's nearest footprint point, capped."""
    x0, y0, yaw = pose
    dx, dy = pts[:, 0] - x0, pts[:, 1] - y0
    c, s = math.cos(yaw), math.sin(yaw)
    fwd, left = c * dx + s * dy, -s * dx + c * dy
    f = np.full(7, FREE_CAP)
    for k, th in enumerate(HEADINGS):
        along = fwd * math.cos(th) + left * math.sin(th)
        lat = -fwd * math.sin(th) + left * math.cos(th)
        m = (along > 0) & (np.abs(lat) <= HALF_CORRIDOR)
        if m.any():
            f[k] = min(FREE_CAP, along[m].min())
    return f


def camera_rays(pose):
    x0, y0, yaw = pose
    u = np.arange(W) + 0.5
    v = np.arange(H) + 0.5
    xn = ((u - CX) / FX)[None, :]
    yn = ((v - CY) / FY)[:, None]
    s, c = math.sin(PITCH), math.cos(PITCH)
    # robot frame (x forward, y left, z up): ray = az + xn * ax + yn * ay
    rx = c - yn * s + 0 * xn
    ry = -xn + 0 * yn
    rz = -s - yn * c + 0 * xn
    cy_, sy_ = math.cos(yaw), math.sin(yaw)
    d = np.stack([cy_ * rx - sy_ * ry, sy_ * rx + cy_ * ry, rz], axis=-1)
    d /= np.linalg.norm(d, axis=-1, keepdims=True)
    return np.array([x0, y0, CAM_H]), d


def render(scene: Scene, pose, rng: np.random.Generator):
    o, d = camera_rays(pose)
    # the ceiling and the floor planes first, then every surface in front of them
    with np.errstate(divide="ignore", invalid="ignore"):
        tc = np.where(d[..., 2] > 1e-9, (CEILING - o[2]) / d[..., 2], np.inf)
        tf = np.where(d[..., 2] < -1e-9, -o[2] / d[..., 2], np.inf)
    colour = np.broadcast_to(scene.ceiling_colour, d.shape).copy()
    normal = np.zeros(d.shape)
    normal[..., 2] = -1
    is_floor = tf < tc
    t_best = np.where(is_floor, tf, tc)
    for surf in scene.surfaces():
        t, n, ta, tb = surf.hit(o, d)
        better = t < t_best
        if not better.any():
            continue
        t_best = np.where(better, t, t_best)
        is_floor &= ~better
        col = surf.mat.sample(ta, tb)
        colour = np.where(better[..., None], col, colour)
        normal = np.where(better[..., None], n, normal)
    p = o + d * np.where(np.isfinite(t_best), t_best, 0)[..., None]
    fc = scene.floor.sample(p[..., 0], p[..., 1])
    colour = np.where(is_floor[..., None], fc, colour)
    normal = np.where(is_floor[..., None], np.array([0.0, 0.0, 1.0]), normal)
    if scene.skirting is not None:
        skirt = (~is_floor) & (p[..., 2] < 0.08) & np.isfinite(t_best)
        wall_like = np.abs(normal[..., 2]) < 0.5
        colour = np.where((skirt & wall_like)[..., None], scene.skirting, colour)
    # light: Lambert + hard shadows from the objects
    lv = scene.light - p
    dist = np.linalg.norm(lv, axis=-1, keepdims=True)
    ld = lv / np.maximum(dist, 1e-9)
    lam = np.clip((normal * ld).sum(-1), 0, 1)
    lit = np.ones(d.shape[:2], dtype=bool)
    po = p + normal * 1e-4
    for obj in scene.objects:
        for surf in obj:
            t = surf.hit(po, ld)[0]
            lit &= ~(t < dist[..., 0])
    fall = 1.0 / (1.0 + 0.05 * dist[..., 0] ** 2)
    shade = scene.ambient + scene.diffuse * lam * lit * fall
    img = colour * shade[..., None]
    left = camera_effects(img, rng)
    mask = Image.fromarray(np.where(is_floor, 255, 0).astype(np.uint8))
    return left, mask


def camera_effects(img: np.ndarray, rng: np.random.Generator,
                   noise_rng: np.random.Generator | None = None) -> Image.Image:
    """A webcam's look on a linear float image (H x W x 3): auto exposure to a mean level
    drawn per frame, white balance, vignetting, gamma, blur, noise and a JPEG round trip (also
    `blendrender.py`'s). For the second camera of a stereo pair, pass a generator in the state
    the first camera's started from, and `noise_rng`: every setting is drawn the same (the
    exposure then adapts to the view's own brightness, as each webcam's auto exposure does) but
    the sensor noise comes from `noise_rng`."""
    img = img * (rng.uniform(0.3, 0.55) / max(float(img.mean()), 1e-3))
    img = img * rng.uniform(0.85, 1.15, size=3)
    yy, xx = np.mgrid[0:H, 0:W]
    r2 = ((xx - CX) / W) ** 2 + ((yy - CY) / H) ** 2
    img *= (1 - rng.uniform(0, 0.6) * r2)[..., None]
    img = np.clip(img, 0, 1) ** rng.uniform(0.8, 1.25)
    im8 = (img * 255).astype(np.uint8)
    pil = Image.fromarray(im8)
    pil = pil.filter(ImageFilter.GaussianBlur(rng.uniform(0.0, 1.2)))
    sigma = rng.uniform(1, 7)
    noise = rng.normal(0, sigma, size=(H, W, 3))
    if noise_rng is not None:  # drawn from `rng` all the same, so that its later draws agree
        noise = noise_rng.normal(0, sigma, size=(H, W, 3))
    arr = np.asarray(pil).astype(np.float32) + noise
    pil = Image.fromarray(np.clip(arr, 0, 255).astype(np.uint8))
    buf = io.BytesIO()
    pil.save(buf, format="JPEG", quality=int(rng.integers(40, 96)))
    buf.seek(0)
    return Image.open(buf).convert("RGB")


def draw_pose(scene: Scene, polys, pts, rng):
    """A pose with the robot's clearance: at random, or facing something 0.35-1.4 m away."""
    for _ in range(200):
        if rng.random() < 0.45 and len(polys):
            poly = polys[int(rng.integers(0, len(polys)))]
            k = int(rng.integers(0, len(poly)))
            a, b = poly[k], poly[(k + 1) % len(poly)]
            q = a + (b - a) * rng.random()
            ang = rng.uniform(0, 2 * math.pi)
            r = rng.uniform(0.35, 1.4)
            x, y = q[0] + r * math.cos(ang), q[1] + r * math.sin(ang)
            yaw = math.atan2(q[1] - y, q[0] - x) + rng.uniform(-0.7, 0.7)
        else:
            x, y = rng.uniform(0.3, scene.rw - 0.3), rng.uniform(0.3, scene.rd - 0.3)
            yaw = rng.uniform(-math.pi, math.pi)
        if not (0.3 < x < scene.rw - 0.3 and 0.3 < y < scene.rd - 0.3):
            continue
        if np.hypot(pts[:, 0] - x, pts[:, 1] - y).min() <= CLEARANCE:
            continue
        if inside_any(np.array([x, y]), polys[: len(scene.objects)]):
            continue
        return (x, y, yaw)
    return None


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--n", type=int, default=1000, help="samples, balanced over the 4 classes")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--textures", type=Path, default=None,
                    help="folder of PNG / JPEG images used as textures (else procedural only)")
    ap.add_argument("--per-scene", type=int, default=4, help="poses drawn per room")
    ap.add_argument("--photo-share", type=float, default=None,
                    help="every surface takes a photograph with this probability (default: "
                         "floors and objects 0.5, walls 0.15)")
    args = ap.parse_args()
    rng = np.random.default_rng(args.seed)
    tex = Textures(args.textures, rng, args.photo_share)
    quota = {c: args.n // 4 + (1 if i < args.n % 4 else 0) for i, c in enumerate(LABELS)}
    counts = {c: 0 for c in LABELS}
    for c in LABELS:
        (args.out / c).mkdir(parents=True, exist_ok=True)
    rec = open(args.out / "labels.jsonl", "w")
    idx = 0
    scenes = 0
    while sum(counts.values()) < args.n:
        scene_seed = int(rng.integers(0, 2**63))
        srng = np.random.default_rng(scene_seed)
        scene = Scene(srng, tex)
        scenes += 1
        polys = scene.footprints()
        pts = boundary_points(polys)
        for _ in range(args.per_scene):
            pose = draw_pose(scene, polys, pts, srng)
            if pose is None:
                continue
            f = free_space(pose, pts)
            lab = label_from_free(f)
            if counts[lab] >= quota[lab]:
                continue
            left, mask = render(scene, pose, srng)
            if not np.asarray(mask).any() and lab != "Blocked":
                continue
            name = f"{lab}/{idx:04d}"
            left.save(args.out / f"{name}.left.png")
            mask.save(args.out / f"{name}.floor.png")
            rec.write(json.dumps({"id": idx, "label": lab, "f": [round(float(v), 4) for v in f],
                                  "pose": {"x": pose[0], "y": pose[1],
                                           "yaw_deg": math.degrees(pose[2])},
                                  "room": [scene.rw, scene.rd], "scene_seed": scene_seed,
                                  "left": f"{name}.left.png", "floor": f"{name}.floor.png"})
                      + "\n")
            counts[lab] += 1
            idx += 1
    rec.close()
    print(f"wrote {idx} samples {counts} from {scenes} rooms to {args.out}")


if __name__ == "__main__":
    main()
