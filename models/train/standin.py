"""A stand-in dataset of synthetic floor masks, ONLY to exercise training, export, quantisation
and tract end to end before the simulator (`navcam sim dataset`) exists.

It is not the product's data: a model trained on it is a test fixture, never the product model.

Each sample is a random indoor scene seen by navcam's default rig (320x240 left camera, 61 deg
horizontal field of view, optical centre 0.95 m above the floor, pitched 25 deg down; robot frame
x forward, y left, z up): a rectangular room (1.5-8 m by 3-8 m) around the robot, boxes, thin wall
pieces and cylinders ("people") of random size and height. The floor mask (255 floor, 0 other) is
rendered exactly: a pixel is floor when its ray meets the floor inside the room and no obstacle's
image (the convex hull of its projected prism, clipped at the camera's near plane) covers it. The
label follows navcam's rule as it was when the stand-in models were made (`crate::nav::
label_from_free` before stop 17, which raised Blocked's bound to 1.0 m): the free distance f(theta) per heading
theta in {-30..30} is how far a 0.60 m wide corridor reaches before touching an obstacle or wall,
capped at 2 m; Straight if f(0) >= 1.5 m; Blocked if every f < 0.5 m; otherwise the freest non-zero
heading (ties: smaller |theta|, then left), Left for theta > 0.

Writes `OUT/{Left,Straight,Right,Blocked}/NNNN.floor.png` and `OUT/labels.jsonl` (id, label, f),
the layout of `navcam sim dataset`:

    python -m models.train.standin --out /tmp/standin --n 8000 --seed 1
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

import cv2
import numpy as np
from PIL import Image

LABELS = ("Left", "Straight", "Right", "Blocked")
HEADINGS_DEG = (-30, -20, -10, 0, 10, 20, 30)
CORRIDOR_WIDTH_M = 0.60
FREE_CAP_M = 2.0
STRAIGHT_MIN_M = 1.5
# The bound the committed stand-in models and fixtures were made with; navcam's own
# `crate::nav::BLOCKED_MAX_M` is 1.0 m since stop 17 (the camera's blind zone, see nav.rs).
BLOCKED_MAX_M = 0.5

WIDTH, HEIGHT = 320, 240
HFOV_DEG = 61.0
CAM_HEIGHT_M = 0.95
PITCH_DEG = 25.0
NEAR_M = 0.05


def label_from_free(f: list[float], blocked_max_m: float = BLOCKED_MAX_M) -> str:
    """navcam's label rule (`crate::nav::label_from_free`), by default with the stand-in's 0.5 m
    Blocked bound (the product's is 1.0 m)."""
    if f[3] >= STRAIGHT_MIN_M:
        return "Straight"
    if all(v < blocked_max_m for v in f):
        return "Blocked"
    order = (4, 2, 5, 1, 6, 0)  # smaller |theta| first, left before right
    best = order[0]
    for i in order[1:]:
        if f[i] > f[best]:
            best = i
    return "Left" if HEADINGS_DEG[best] > 0 else "Right"


class Camera:
    """The left camera of the default rig at `width` x `height` (the field of view kept), or
    of another camera (`height_m`, `pitch_deg`, focal length `f` in pixels at this size; the
    `--camera` of `navcam sim dataset`); precomputes each pixel's ray (`rays`, robot frame: x
    forward, y left, z up; component 1 along the optical axis) and floor point (`floor_x`,
    `floor_y`, 0 where `sees_floor` is false)."""

    def __init__(self, width: int = WIDTH, height: int = HEIGHT, height_m: float = CAM_HEIGHT_M,
                 pitch_deg: float = PITCH_DEG, f: float | None = None) -> None:
        self.f = f if f is not None else (width / 2) / math.tan(math.radians(HFOV_DEG / 2))
        self.cx, self.cy = width / 2, height / 2
        p = math.radians(pitch_deg)
        self.forward = np.array([math.cos(p), 0.0, -math.sin(p)])
        self.down = np.array([-math.sin(p), 0.0, -math.cos(p)])
        self.right = np.array([0.0, -1.0, 0.0])
        self.centre = np.array([0.0, 0.0, height_m])
        u, v = np.meshgrid(np.arange(width) + 0.5, np.arange(height) + 0.5)
        xc, yc = (u - self.cx) / self.f, (v - self.cy) / self.f
        self.rays = rays = xc[..., None] * self.right + yc[..., None] * self.down + self.forward
        down_z = -rays[..., 2]
        self.sees_floor = down_z > 1e-6
        t = np.where(self.sees_floor, height_m / np.maximum(down_z, 1e-6), 0.0)
        self.floor_x = rays[..., 0] * t
        self.floor_y = rays[..., 1] * t

    def to_camera(self, pts: np.ndarray) -> np.ndarray:
        """Robot-frame points (N x 3) to camera coordinates (N x 3: right, down, forward)."""
        v = pts - self.centre
        return np.stack([v @ self.right, v @ self.down, v @ self.forward], axis=1)

    def project_prism(self, footprint: np.ndarray, height: float) -> np.ndarray | None:
        """Image polygon (convex hull) of a vertical prism over `footprint` (K x 2), or None."""
        k = len(footprint)
        bottom = np.column_stack([footprint, np.zeros(k)])
        top = np.column_stack([footprint, np.full(k, height)])
        verts = self.to_camera(np.vstack([bottom, top]))
        edges = [(i, (i + 1) % k) for i in range(k)]
        edges += [(k + i, k + (i + 1) % k) for i in range(k)]
        edges += [(i, k + i) for i in range(k)]
        pts = [verts[i] for i in range(2 * k) if verts[i, 2] > NEAR_M]
        for a, b in edges:
            za, zb = verts[a, 2], verts[b, 2]
            if (za > NEAR_M) != (zb > NEAR_M):
                s = (NEAR_M - za) / (zb - za)
                pts.append(verts[a] + s * (verts[b] - verts[a]))
        if len(pts) < 3:
            return None
        p = np.array(pts)
        uv = np.column_stack([self.cx + self.f * p[:, 0] / p[:, 2], self.cy + self.f * p[:, 1] / p[:, 2]])
        uv = np.clip(uv, -30000, 30000)
        return cv2.convexHull(np.round(uv).astype(np.int32))


class Scene:
    """A room (rotated rectangle) and obstacles (convex footprints with heights), robot frame."""

    def __init__(self, room_centre, room_yaw, room_half, obstacles):
        self.room_centre = np.asarray(room_centre, float)
        self.room_yaw = room_yaw
        self.room_half = np.asarray(room_half, float)
        self.obstacles = obstacles  # list of (footprint K x 2, height)

    def inside_room(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        c, s = math.cos(self.room_yaw), math.sin(self.room_yaw)
        dx, dy = x - self.room_centre[0], y - self.room_centre[1]
        lx, ly = c * dx + s * dy, -s * dx + c * dy
        return (np.abs(lx) < self.room_half[0]) & (np.abs(ly) < self.room_half[1])

    def occupied(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        occ = ~self.inside_room(x, y)
        for fp, _h in self.obstacles:
            occ |= inside_convex(fp, x, y)
        return occ

    def free_distances(self) -> list[float]:
        s = np.arange(0.0, FREE_CAP_M + 1e-9, 0.01)
        w = np.linspace(-CORRIDOR_WIDTH_M / 2, CORRIDOR_WIDTH_M / 2, 25)
        out = []
        for deg in HEADINGS_DEG:
            th = math.radians(deg)
            x = s[:, None] * math.cos(th) - w[None, :] * math.sin(th)
            y = s[:, None] * math.sin(th) + w[None, :] * math.cos(th)
            hit = self.occupied(x, y).any(axis=1)
            first = int(np.argmax(hit)) if hit.any() else None
            out.append(FREE_CAP_M if first is None else float(s[max(first - 1, 0)]))
        return out

    def render(self, cam: Camera) -> np.ndarray:
        floor = cam.sees_floor & self.inside_room(cam.floor_x, cam.floor_y)
        mask = np.where(floor, 255, 0).astype(np.uint8)
        for fp, h in self.obstacles:
            hull = cam.project_prism(fp, h)
            if hull is not None:
                cv2.fillConvexPoly(mask, hull, 0)
        return mask


def inside_convex(poly: np.ndarray, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Whether points lie inside a counter-clockwise convex polygon."""
    inside = np.ones(np.broadcast(x, y).shape, dtype=bool)
    for i in range(len(poly)):
        ax, ay = poly[i]
        bx, by = poly[(i + 1) % len(poly)]
        inside &= (bx - ax) * (y - ay) - (by - ay) * (x - ax) >= 0
    return inside


def box(cx, cy, length, width, yaw) -> np.ndarray:
    c, s = math.cos(yaw), math.sin(yaw)
    local = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]]) * [length / 2, width / 2]
    return local @ np.array([[c, s], [-s, c]]) + [cx, cy]


def cylinder(cx, cy, r, n=12) -> np.ndarray:
    a = np.arange(n) * 2 * math.pi / n
    return np.column_stack([cx + r * np.cos(a), cy + r * np.sin(a)])


def random_scene(rng: np.random.Generator) -> Scene:
    """One random room with obstacles around the robot (which stands at the origin, facing +x)."""
    corridor = rng.random() < 0.3
    half = np.array([rng.uniform(1.5, 4.0), rng.uniform(0.75, 1.5) if corridor else rng.uniform(1.5, 4.0)])
    room_yaw = rng.uniform(-math.pi, math.pi)
    if rng.random() < 0.15:
        # Facing a wall closely: the robot stands 0.3-0.7 m from the wall at +x, turned a little.
        room_yaw = rng.uniform(-0.5, 0.5)
        gap = rng.uniform(0.3, 0.7)
        lat = rng.uniform(-half[1] + 0.4, half[1] - 0.4)
        centre_local = np.array([half[0] - gap, lat])
    else:
        centre_local = np.array([rng.uniform(-half[0] + 0.4, half[0] - 0.4), rng.uniform(-half[1] + 0.4, half[1] - 0.4)])
    c, s = math.cos(room_yaw), math.sin(room_yaw)
    # The room's centre in the robot frame: the robot sits at -centre_local in room coordinates.
    rot = np.array([[c, -s], [s, c]])
    room_centre = -(rot @ centre_local)
    obstacles = []
    for _ in range(rng.integers(0, 7)):
        kind = rng.choice(["box", "box", "wall", "person"])
        dist = rng.uniform(0.35, 4.0)
        ang = rng.normal(0, 0.6)
        ox, oy = dist * math.cos(ang), dist * math.sin(ang)
        if kind == "box":
            fp = box(ox, oy, rng.uniform(0.2, 1.2), rng.uniform(0.2, 0.8), rng.uniform(0, math.pi))
            h = rng.uniform(0.15, 1.2)
        elif kind == "wall":
            fp = box(ox, oy, rng.uniform(0.6, 2.5), rng.uniform(0.06, 0.15), rng.uniform(0, math.pi))
            h = 2.5
        else:
            fp = cylinder(ox, oy, rng.uniform(0.15, 0.3))
            h = rng.uniform(1.4, 1.9)
        # The robot (footprint 0.48 m) cannot stand inside an obstacle.
        if inside_convex(fp, *np.array(cylinder(0, 0, 0.25, 16)).T).any() or inside_convex(
            fp, np.array([0.0]), np.array([0.0])
        ).any():
            continue
        obstacles.append((fp, h))
    return Scene(room_centre, room_yaw, half, obstacles)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--n", type=int, required=True, help="number of samples")
    ap.add_argument("--seed", type=int, required=True)
    ap.add_argument("--no-balance", action="store_true", help="keep the natural class mix (default: n/4 per class)")
    args = ap.parse_args()
    rng = np.random.default_rng(args.seed)
    cam = Camera()
    quota = {l: (args.n + 3) // 4 for l in LABELS}
    counts = {l: 0 for l in LABELS}
    for l in LABELS:
        (args.out / l).mkdir(parents=True, exist_ok=True)
    written = 0
    with open(args.out / "labels.jsonl", "w") as log:
        while written < args.n:
            scene = random_scene(rng)
            f = scene.free_distances()
            label = label_from_free(f)
            if not args.no_balance and counts[label] >= quota[label]:
                continue
            mask = scene.render(cam)
            name = f"{written:06d}"
            Image.fromarray(mask, mode="L").save(args.out / label / f"{name}.floor.png")
            log.write(json.dumps({"id": name, "label": label, "f": [round(v, 3) for v in f], "seed": args.seed}) + "\n")
            counts[label] += 1
            written += 1
    print(json.dumps({"out": str(args.out), "n": written, "counts": counts, "seed": args.seed}))


if __name__ == "__main__":
    main()
