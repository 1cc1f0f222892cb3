"""A third renderer of labelled floor scenes, on Blender's Cycles path tracer, to measure navcam's
models on images that neither navcam's simulator nor `altrender.py` made (dev only; never run in
CI; the committed segmenters never trained on its frames: stop 32's candidates that did, on
other seeds than the test sets', were not kept, see `models/README.md`).

    apt-get install blender        # Debian's 3.4; Cycles on the CPU, no GPU needed
    python -m models.train.blendrender --out /work/data/blend-v1 --n 400 --seed 1

Two halves in one file. Run by the training environment's Python (above), it draws rooms,
furniture and poses with numpy, labels every pose with the product's rule (the free distances
and the label of `altrender.free_space` / `standin.label_from_free`: seven headings, 0.6 m
corridors, 2 m cap, Straight at 1.5 m, Blocked under 1 m), writes them as a job file, and runs
`blender -b -P blendrender.py -- --job FILE`; inside Blender (the second half, `bpy` and the
standard library only) each room is built as meshes and rendered twice per pose: a path-traced
frame, and a mask frame with flat emission shaders (floor and rugs white, all else black, one
sample at the pixel centre). The first half then applies `altrender.camera_effects` (exposure,
white balance, vignetting, blur, noise, JPEG) and writes navcam's class-folder layout
(`DIR/{Left,Straight,Right,Blocked}/NNNN.left.png` + `NNNN.floor.png`, `labels.jsonl`), which
`navcam eval --data DIR --pipeline P` and `navcam segment --truth` read as they read
`navcam sim dataset`'s. With `--stereo` each pose is also rendered from the right camera,
`BASELINE` (50 mm) to the left camera's right with the same orientation (a rectified pair, as
navcam's rig), and written as `NNNN.right.png` with the same camera settings as the left (its
own sensor noise and its own auto exposure): the stereo pipelines (`agent`, `disp-jet`,
`disp-gray`, `branched`) can then be scored too. Run again on an existing set with `--stereo`
and the same `--n`, `--seed` and `--per-room`, it renders only the right views and leaves the
left images as they were (byte for byte).

What differs from both other renderers on purpose: global illumination (light bounces between
walls, soft shadows from one to three ceiling area lights and bright windows), glossy floors
that mirror the room, rugs (floor, but looking like an object), Blender's procedural textures
(brick, wave, noise, Voronoi, checker, magic; bump-mapped), bevelled edges, and furniture and
people instead of primitives: sofas, chairs, round and square tables, shelves, cabinets, plants,
bins, pillars, people, low steps. The camera is the rig of `src/rig.rs` (0.95 m up, pitched 25 deg
down, fx = fy = 271.63 px at 320x240). Rendering takes about 5 s a frame on this machine's two
cores (see `models/README.md`, "Stop 31").
"""

from __future__ import annotations

import argparse
import json
import math
import subprocess
import sys
from pathlib import Path

W, H = 320, 240
FX = 271.6260990921743
CAM_H = 0.95
BASELINE = 0.05
PITCH_DEG = 25.0
LABELS = ("Left", "Straight", "Right", "Blocked")


# ================================================================ the scene (numpy side)


def _colour(rng, sat: float, lo: float = 0.1, hi: float = 0.9) -> list[float]:
    base = rng.uniform(lo, hi)
    c = base * (1 - sat) + sat * rng.uniform(0.0, 1.0, size=3) * hi
    return [round(float(v), 4) for v in c.clip(0.02, 1.0)]


def _material(rng, role: str) -> dict:
    """A material description that the Blender half turns into a node tree."""
    if role == "floor":
        kind = rng.choice(["planks", "tiles", "noise", "noise", "checker", "wave", "plain", "voronoi"])
        sat = 0.35
    elif role == "wall":
        kind = rng.choice(["plain", "plain", "plain", "noise", "brick", "wave", "voronoi"])
        sat = 0.25
    else:
        kind = rng.choice(["plain", "noise", "wave", "voronoi", "magic", "checker", "brick", "tiles"])
        sat = 0.8
    c1 = _colour(rng, sat)
    # the second colour: near the first (a pattern) or anything (a print)
    c2 = _colour(rng, sat) if rng.random() < 0.35 else [round(float(v * rng.uniform(0.55, 0.95)), 4)
                                                         for v in c1]
    glossy = role == "floor" and rng.random() < 0.4
    return {
        "kind": str(kind), "c1": c1, "c2": c2,
        "scale": float(rng.uniform(0.4, 4.0) if kind != "planks" else rng.uniform(0.8, 2.5)),
        "angle": float(rng.uniform(0, math.pi)),
        "rough": float(rng.uniform(0.03, 0.25) if glossy else rng.uniform(0.35, 0.95)),
        "bump": float(rng.uniform(0.05, 0.4) if rng.random() < 0.5 else 0.0),
        "detail": float(rng.uniform(0, 8)),
    }


def _box(cx, cy, hx, hy, yaw, z0, z1, m, bevel=0.0) -> dict:
    return {"k": "box", "c": [cx, cy], "h": [hx, hy], "yaw": yaw, "z": [z0, z1], "m": m,
            "bevel": bevel}


def _rect(cx, cy, hx, hy, yaw):
    import numpy as np

    c, s = math.cos(yaw), math.sin(yaw)
    pts = [(-hx, -hy), (hx, -hy), (hx, hy), (-hx, hy)]
    return np.array([(cx + c * x - s * y, cy + s * x + c * y) for x, y in pts])


def _disc(cx, cy, r, n=16):
    import numpy as np

    a = np.linspace(0, 2 * math.pi, n, endpoint=False)
    return np.stack([cx + r * np.cos(a), cy + r * np.sin(a)], axis=1)


class Room:
    """One room: `parts` (the meshes the Blender half builds), `polys` (obstacle footprints
    first, then the walls'), `n_obstacles`, `rugs`, `lights`, `materials`."""

    def __init__(self, rng):
        self.rng = rng
        self.rw, self.rd = float(rng.uniform(3.0, 9.0)), float(rng.uniform(3.0, 9.0))
        self.ceiling = float(rng.uniform(2.4, 3.2))
        self.materials: list[dict] = []
        self.parts: list[dict] = []
        self.polys: list = []
        self.floor = self.mat(_material(rng, "floor"))
        self.ceiling_mat = self.mat({"kind": "plain", "c1": _colour(rng, 0.05, 0.6, 0.95), "c2": [0, 0, 0],
                                     "scale": 1.0, "angle": 0.0, "rough": 0.9, "bump": 0.0,
                                     "detail": 0.0})
        walls = [self.mat(_material(rng, "wall")) for _ in range(2)]
        self.rugs = []
        for _ in range(int(rng.integers(0, 3)) if rng.random() < 0.5 else 0):
            self.rugs.append({"c": [float(rng.uniform(0.5, self.rw - 0.5)), float(rng.uniform(0.5, self.rd - 0.5))],
                              "h": [float(rng.uniform(0.4, 1.5)), float(rng.uniform(0.3, 1.0))],
                              "yaw": float(rng.uniform(0, math.pi)),
                              "m": self.mat(_material(rng, "object"))})
        self.lights = []
        for _ in range(int(rng.integers(1, 4))):
            t = rng.uniform(0.0, 1.0)  # warm to cold
            self.lights.append({"p": [float(rng.uniform(0.2, 0.8) * self.rw), float(rng.uniform(0.2, 0.8) * self.rd),
                                      self.ceiling - 0.02],
                                "size": float(rng.uniform(0.2, 1.2)),
                                "power": float(rng.uniform(40, 250) * self.rw * self.rd / 20),
                                "colour": [1.0, 0.8 + 0.2 * t, 0.6 + 0.4 * t]})
        self.world = float(rng.uniform(0.0, 0.05))
        self.look = str(rng.choice(["None", "Medium Low Contrast", "Medium High Contrast", "High Contrast"]))
        self._walls(walls)
        obstacle_polys = []
        for _ in range(int(rng.integers(3, 15))):
            poly = self._furniture()
            if poly is not None:
                obstacle_polys.append(poly)
        self.n_obstacles = len(obstacle_polys)
        self.polys = obstacle_polys + self.polys

    def mat(self, spec: dict) -> int:
        self.materials.append(spec)
        return len(self.materials) - 1

    def _walls(self, walls):
        rng, rw, rd, top = self.rng, self.rw, self.rd, self.ceiling
        t = 0.1
        for cx, cy, hx, hy, m in ((rw / 2, -t / 2, rw / 2 + t, t / 2, walls[0]),
                                  (rw / 2, rd + t / 2, rw / 2 + t, t / 2, walls[0]),
                                  (-t / 2, rd / 2, t / 2, rd / 2 + t, walls[1]),
                                  (rw + t / 2, rd / 2, t / 2, rd / 2 + t, walls[1])):
            self.parts.append(_box(cx, cy, hx, hy, 0.0, 0.0, top, m))
            self.polys.append(_rect(cx, cy, hx + 0.02, hy + 0.02, 0.0))  # + the skirting
        if rng.random() < 0.6:  # skirting boards
            sk = self.mat({"kind": "plain", "c1": _colour(rng, 0.2, 0.05, 0.95), "c2": [0, 0, 0], "scale": 1.0,
                           "angle": 0.0, "rough": 0.4, "bump": 0.0, "detail": 0.0})
            h = float(rng.uniform(0.05, 0.12))
            for cx, cy, hx, hy in ((rw / 2, 0.008, rw / 2, 0.008), (rw / 2, rd - 0.008, rw / 2, 0.008),
                                   (0.008, rd / 2, 0.008, rd / 2), (rw - 0.008, rd / 2, 0.008, rd / 2)):
                self.parts.append(_box(cx, cy, hx, hy, 0.0, 0.0, h, sk))
        for _ in range(int(rng.integers(0, 3))):  # windows (bright) and doors (dark) on the walls
            window = rng.random() < 0.6
            along = rng.uniform(0.8, 0.8 + max(0.1, min(rw, rd) - 1.6))
            side = int(rng.integers(0, 4))
            w = float(rng.uniform(0.6, 1.4)) / 2
            z0, z1 = (rng.uniform(0.8, 1.2), rng.uniform(1.7, 2.3)) if window else (0.0, 2.05)
            m = self.mat({"kind": "emit" if window else "plain",
                          "c1": [1.0, 0.97, 0.93] if window else _colour(rng, 0.4, 0.1, 0.8),
                          "c2": [0, 0, 0], "scale": 1.0, "angle": 0.0, "rough": 0.5, "bump": 0.0,
                          "detail": float(rng.uniform(2, 8))})
            d = 0.006
            cx, cy, hx, hy = [(along, d, w, d), (along, rd - d, w, d), (d, along, d, w),
                              (rw - d, along, d, w)][side]
            if cx > rw or cy > rd:
                continue
            self.parts.append(_box(float(cx), float(cy), hx, hy, 0.0, float(z0), float(z1), m))
        if rng.random() < 0.35:  # a partition with a doorway
            x = float(rng.uniform(0.3, 0.7) * rw)
            gap0 = float(rng.uniform(0.2, 0.6) * rd)
            gap1 = gap0 + float(rng.uniform(0.8, 1.6))
            m = walls[int(rng.integers(0, 2))]
            for y0, y1 in ((0.0, gap0), (gap1, rd)):
                if y1 > y0:
                    self.parts.append(_box(x, (y0 + y1) / 2, 0.06, (y1 - y0) / 2, 0.0, 0.0, top, m))
                    self.polys.append(_rect(x, (y0 + y1) / 2, 0.06, (y1 - y0) / 2, 0.0))

    def _furniture(self):
        """Adds one piece; returns its footprint (convex polygon, world metres)."""
        rng = self.rng
        kind = str(rng.choice(["box", "box", "cabinet", "shelf", "sofa", "chair", "chair", "table",
                               "round", "person", "person", "plant", "bin", "pillar", "low"]))
        m = self.mat(_material(rng, "object"))
        m2 = self.mat(_material(rng, "object"))
        yaw = float(rng.uniform(0, math.pi))
        cx, cy = float(rng.uniform(0.3, self.rw - 0.3)), float(rng.uniform(0.3, self.rd - 0.3))
        bev = float(rng.uniform(0.005, 0.03)) if rng.random() < 0.6 else 0.0
        if kind in ("cabinet", "shelf", "sofa") and rng.random() < 0.6:  # against a wall
            side = int(rng.integers(0, 4))
            hy = {"cabinet": 0.25, "shelf": 0.18, "sofa": 0.45}[kind]
            if side == 0:
                cy, yaw = hy + 0.03, 0.0
            elif side == 1:
                cy, yaw = self.rd - hy - 0.03, math.pi
            elif side == 2:
                cx, yaw = hy + 0.03, -math.pi / 2
            else:
                cx, yaw = self.rw - hy - 0.03, math.pi / 2
        c, s = math.cos(yaw), math.sin(yaw)

        def at(lx, ly):
            return cx + c * lx - s * ly, cy + s * lx + c * ly

        P = self.parts
        if kind == "box":
            hx, hy = (float(v) for v in rng.uniform(0.08, 0.6, size=2))
            P.append(_box(cx, cy, hx, hy, yaw, 0.0, float(rng.uniform(0.15, 1.4)), m, bev))
            return _rect(cx, cy, hx, hy, yaw)
        if kind == "low":
            hx, hy = (float(v) for v in rng.uniform(0.2, 0.8, size=2))
            P.append(_box(cx, cy, hx, hy, yaw, 0.0, float(rng.uniform(0.04, 0.15)), m, bev))
            return _rect(cx, cy, hx, hy, yaw)
        if kind == "cabinet":
            hx, hy, h = float(rng.uniform(0.3, 1.0)), 0.25, float(rng.uniform(0.7, 2.0))
            P.append(_box(cx, cy, hx, hy, yaw, 0.06, h, m, bev))
            P.append(_box(cx, cy, hx - 0.03, hy - 0.03, yaw, 0.0, 0.06, m2))  # plinth
            return _rect(cx, cy, hx, hy, yaw)
        if kind == "shelf":
            hx, hy, h = float(rng.uniform(0.35, 0.9)), 0.18, float(rng.uniform(0.9, 2.0))
            t = 0.02
            for sx in (-1, 1):
                x, y = at(sx * (hx - t), 0.0)
                P.append(_box(x, y, t, hy, yaw, 0.0, h, m))
            x, y = at(0.0, hy - 0.005)
            P.append(_box(x, y, hx, 0.005, yaw, 0.0, h, m2))  # back
            for k in range(int(rng.integers(3, 6))):
                P.append(_box(cx, cy, hx, hy, yaw, 0.05 + k * (h - 0.1) / 4, 0.07 + k * (h - 0.1) / 4, m))
            return _rect(cx, cy, hx, hy, yaw)
        if kind == "sofa":
            hx, hy = float(rng.uniform(0.6, 1.1)), 0.45
            P.append(_box(cx, cy, hx, hy, yaw, 0.08, 0.45, m, 0.04))
            x, y = at(0.0, hy - 0.1)
            P.append(_box(x, y, hx, 0.1, yaw, 0.45, float(rng.uniform(0.75, 0.95)), m, 0.04))
            for sx in (-1, 1):
                x, y = at(sx * (hx - 0.1), 0.0)
                P.append(_box(x, y, 0.1, hy, yaw, 0.45, 0.62, m, 0.04))
            for sx in (-1, 1):
                for sy in (-1, 1):
                    x, y = at(sx * (hx - 0.08), sy * (hy - 0.08))
                    P.append({"k": "cyl", "c": [x, y], "r": 0.025, "z": [0.0, 0.08], "m": m2})
            return _rect(cx, cy, hx, hy, yaw)
        if kind in ("chair", "table"):
            if kind == "chair":
                hx = hy = float(rng.uniform(0.2, 0.26))
                top = float(rng.uniform(0.42, 0.48))
            else:
                hx, hy = float(rng.uniform(0.35, 0.9)), float(rng.uniform(0.3, 0.5))
                top = float(rng.uniform(0.65, 0.78))
            th = 0.04
            P.append(_box(cx, cy, hx, hy, yaw, top - th, top, m, bev))
            r = float(rng.uniform(0.012, 0.03))
            for sx in (-1, 1):
                for sy in (-1, 1):
                    x, y = at(sx * (hx - 0.04), sy * (hy - 0.04))
                    P.append({"k": "cyl", "c": [x, y], "r": r, "z": [0.0, top - th], "m": m2})
            if kind == "chair":
                x, y = at(0.0, hy - 0.015)
                P.append(_box(x, y, hx, 0.015, yaw, top, top + float(rng.uniform(0.35, 0.5)), m, bev))
            return _rect(cx, cy, hx, hy, yaw)
        if kind == "round":
            r, top = float(rng.uniform(0.3, 0.6)), float(rng.uniform(0.65, 0.78))
            P.append({"k": "cyl", "c": [cx, cy], "r": r, "z": [top - 0.03, top], "m": m})
            P.append({"k": "cyl", "c": [cx, cy], "r": 0.04, "z": [0.02, top - 0.03], "m": m2})
            P.append({"k": "cyl", "c": [cx, cy], "r": r * 0.6, "z": [0.0, 0.02], "m": m2})
            return _disc(cx, cy, r)
        if kind == "person":
            hgt = float(rng.uniform(1.5, 1.9))
            k = hgt / 1.75
            for sx in (-1, 1):
                x, y = at(0.0, sx * 0.1 * k)
                P.append({"k": "cyl", "c": [x, y], "r": 0.07 * k, "z": [0.0, 0.85 * k], "m": m2})
            P.append(_box(cx, cy, 0.12 * k, 0.2 * k, yaw, 0.85 * k, 1.45 * k, m, 0.05))
            for sx in (-1, 1):
                x, y = at(0.0, sx * 0.25 * k)
                P.append({"k": "cyl", "c": [x, y], "r": 0.045 * k, "z": [0.8 * k, 1.42 * k], "m": m})
            skin = self.mat({"kind": "plain", "c1": _colour(rng, 0.3, 0.25, 0.85), "c2": [0, 0, 0], "scale": 1.0,
                             "angle": 0.0, "rough": 0.6, "bump": 0.0, "detail": 0.0})
            P.append({"k": "sph", "c": [cx, cy, 1.6 * k], "r": 0.11 * k, "m": skin})
            return _disc(cx, cy, 0.3 * k)
        if kind == "plant":
            pr, ph = float(rng.uniform(0.1, 0.22)), float(rng.uniform(0.2, 0.45))
            fr = float(rng.uniform(0.2, 0.45))
            P.append({"k": "cyl", "c": [cx, cy], "r": pr, "z": [0.0, ph], "m": m})
            green = self.mat({"kind": "noise", "c1": [0.05, float(rng.uniform(0.15, 0.4)), 0.04],
                              "c2": [0.02, 0.1, 0.02], "scale": 0.1, "angle": 0.0, "rough": 0.7,
                              "bump": 0.4, "detail": 4.0})
            P.append({"k": "sph", "c": [cx, cy, ph + fr * 0.9], "r": fr, "m": green})
            return _disc(cx, cy, max(pr, fr * 0.85))
        if kind == "bin":
            r = float(rng.uniform(0.12, 0.22))
            P.append({"k": "cyl", "c": [cx, cy], "r": r, "z": [0.0, float(rng.uniform(0.3, 0.7))], "m": m})
            return _disc(cx, cy, r)
        # pillar
        if rng.random() < 0.5:
            r = float(rng.uniform(0.12, 0.3))
            P.append({"k": "cyl", "c": [cx, cy], "r": r, "z": [0.0, self.ceiling], "m": m})
            return _disc(cx, cy, r)
        h = float(rng.uniform(0.12, 0.3))
        P.append(_box(cx, cy, h, h, yaw, 0.0, self.ceiling, m, bev))
        return _rect(cx, cy, h, h, yaw)

    def spec(self) -> dict:
        return {"rw": self.rw, "rd": self.rd, "ceiling": self.ceiling, "floor": self.floor,
                "ceiling_mat": self.ceiling_mat, "materials": self.materials, "parts": self.parts,
                "rugs": self.rugs, "lights": self.lights, "world": self.world,
                "look": self.look}


def plan(n: int, seed: int, per_room: int):
    """Rooms and labelled poses, balanced over the four classes: (job, records)."""
    import numpy as np
    from types import SimpleNamespace

    from . import altrender as ar

    rng = np.random.default_rng(seed)
    quota = {c: n // 4 + (1 if i < n % 4 else 0) for i, c in enumerate(LABELS)}
    counts = {c: 0 for c in LABELS}
    rooms, records = [], []
    while sum(counts.values()) < n:
        room_seed = int(rng.integers(0, 2**63))
        room = Room(np.random.default_rng(room_seed))
        pts = ar.boundary_points(room.polys)
        view = SimpleNamespace(rw=room.rw, rd=room.rd, objects=room.polys[: room.n_obstacles])
        frames = []
        for _ in range(per_room):
            pose = ar.draw_pose(view, room.polys, pts, room.rng)
            if pose is None:
                continue
            f = ar.free_space(pose, pts)
            lab = ar.label_from_free(f)
            if counts[lab] >= quota[lab]:
                continue
            idx = len(records)
            frames.append({"id": idx, "pose": [float(v) for v in pose]})
            records.append({"id": idx, "label": lab, "f": [round(float(v), 4) for v in f],
                            "pose": {"x": pose[0], "y": pose[1], "yaw_deg": math.degrees(pose[2])},
                            "room": [room.rw, room.rd], "room_seed": room_seed,
                            "effects_seed": int(rng.integers(0, 2**63))})
            counts[lab] += 1
        if frames:
            rooms.append(dict(room.spec(), frames=frames))
    return {"rooms": rooms}, records


def blender_exe() -> str | None:
    import shutil

    return shutil.which("blender")


def render_job(job: dict, raw: Path, threads: int, samples: int, stereo: bool = False) -> None:
    """Runs the Blender half on `job` (with `stereo`, the right views too); frames already in
    `raw` are kept."""
    exe = blender_exe()
    if exe is None:
        sys.exit("blendrender: no `blender` on PATH (apt-get install blender)")
    raw.mkdir(parents=True, exist_ok=True)
    path = raw / "job.json"
    path.write_text(json.dumps(dict(job, raw=str(raw), threads=threads, samples=samples, stereo=stereo)))
    cmd = [exe, "-b", "--factory-startup", "--python-exit-code", "1", "-P", str(Path(__file__).resolve()),
           "--", "--job", str(path)]
    r = subprocess.run(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    if r.returncode != 0:
        sys.exit(f"blendrender: blender failed (rc {r.returncode}):\n{r.stdout[-4000:]}")


def finish(records: list[dict], raw: Path, out: Path) -> dict:
    """Camera effects on the raw frames, thresholded masks, the class-folder layout."""
    import numpy as np
    from PIL import Image

    from . import altrender as ar

    for c in LABELS:
        (out / c).mkdir(parents=True, exist_ok=True)
    counts = {c: 0 for c in LABELS}
    with open(out / "labels.jsonl", "w") as rec:
        for r in records:
            i = r["id"]
            img = np.asarray(Image.open(raw / f"{i:05d}.png").convert("RGB"), dtype=np.float64) / 255.0
            mask = np.asarray(Image.open(raw / f"{i:05d}.mask.png").convert("L")) > 127
            if not mask.any() and r["label"] != "Blocked":
                continue
            seed = r.pop("effects_seed")
            left = ar.camera_effects(img, np.random.default_rng(seed))
            name = f"{r['label']}/{i:04d}"
            left.save(out / f"{name}.left.png")
            if (raw / f"{i:05d}.right.png").exists():
                img_r = np.asarray(Image.open(raw / f"{i:05d}.right.png").convert("RGB"), dtype=np.float64) / 255.0
                right = ar.camera_effects(img_r, np.random.default_rng(seed), noise_rng=np.random.default_rng([seed, 1]))
                right.save(out / f"{name}.right.png")
            Image.fromarray(np.where(mask, 255, 0).astype(np.uint8)).save(out / f"{name}.floor.png")
            rec.write(json.dumps(dict(r, left=f"{name}.left.png", floor=f"{name}.floor.png")) + "\n")
            counts[r["label"]] += 1
    return counts


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--n", type=int, default=400, help="samples, balanced over the 4 classes")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--per-room", type=int, default=6, help="poses drawn per room")
    ap.add_argument("--samples", type=int, default=48, help="Cycles samples per pixel")
    ap.add_argument("--threads", type=int, default=0, help="Cycles threads (0: all cores)")
    ap.add_argument("--stereo", action="store_true", help="render the right camera's views too")
    args = ap.parse_args()
    job, records = plan(args.n, args.seed, args.per_room)
    raw = args.out / "raw"
    render_job(job, raw, args.threads, args.samples, args.stereo)
    counts = finish(records, raw, args.out)
    print(f"wrote {sum(counts.values())} samples {counts} from {len(job['rooms'])} rooms to {args.out}")


# ================================================================ the Blender half (bpy only)


def _bpy_material(bpy, spec: dict):
    m = bpy.data.materials.new("m")
    m.use_nodes = True
    nt = m.node_tree
    N, L = nt.nodes, nt.links
    bsdf = N["Principled BSDF"]
    c1 = list(spec["c1"]) + [1.0]
    c2 = list(spec["c2"]) + [1.0]
    bsdf.inputs["Roughness"].default_value = spec["rough"]
    kind = spec["kind"]
    if kind == "emit":
        bsdf.inputs["Base Color"].default_value = c1
        bsdf.inputs["Emission"].default_value = c1
        bsdf.inputs["Emission Strength"].default_value = spec["detail"]
        return m
    if kind == "plain":
        bsdf.inputs["Base Color"].default_value = c1
        return m
    tc = N.new("ShaderNodeTexCoord")
    mp = N.new("ShaderNodeMapping")
    L.new(tc.outputs["Object"], mp.inputs["Vector"])
    s = 1.0 / max(spec["scale"], 1e-3)
    mp.inputs["Scale"].default_value = (s, s, s)
    mp.inputs["Rotation"].default_value = (math.pi / 2 if spec.get("wall") else 0.0, 0.0, spec["angle"])
    if kind in ("planks", "tiles", "brick"):
        t = N.new("ShaderNodeTexBrick")
        t.offset = {"planks": 0.37, "tiles": 0.0, "brick": 0.5}[kind]
        t.inputs["Color1"].default_value = c1
        t.inputs["Color2"].default_value = c2
        t.inputs["Mortar"].default_value = [0.5 * v for v in c2[:3]] + [1.0]
        t.inputs["Scale"].default_value = 1.0
        t.inputs["Mortar Size"].default_value = 0.01 if kind == "planks" else 0.02
        t.inputs["Brick Width"].default_value = {"planks": 1.2, "tiles": 0.3, "brick": 0.5}[kind]
        t.inputs["Row Height"].default_value = {"planks": 0.15, "tiles": 0.3, "brick": 0.25}[kind]
        colour, fac = t.outputs["Color"], t.outputs["Fac"]
    elif kind == "checker":
        t = N.new("ShaderNodeTexChecker")
        t.inputs["Color1"].default_value = c1
        t.inputs["Color2"].default_value = c2
        t.inputs["Scale"].default_value = 2.0
        colour, fac = t.outputs["Color"], t.outputs["Fac"]
    else:
        node = {"noise": "ShaderNodeTexNoise", "wave": "ShaderNodeTexWave",
                "voronoi": "ShaderNodeTexVoronoi", "magic": "ShaderNodeTexMagic"}[kind]
        t = N.new(node)
        t.inputs["Scale"].default_value = 3.0
        if kind in ("noise", "wave"):
            t.inputs["Detail"].default_value = spec["detail"]
        if kind == "wave":
            t.inputs["Distortion"].default_value = spec["detail"]
        fac = t.outputs["Distance" if kind == "voronoi" else "Fac"]
        mix = N.new("ShaderNodeMixRGB")
        mix.inputs["Color1"].default_value = c1
        mix.inputs["Color2"].default_value = c2
        L.new(fac, mix.inputs["Fac"])
        colour = mix.outputs["Color"]
    L.new(mp.outputs["Vector"], t.inputs["Vector"])
    L.new(colour, bsdf.inputs["Base Color"])
    if spec["bump"] > 0:
        b = N.new("ShaderNodeBump")
        b.inputs["Strength"].default_value = spec["bump"]
        b.inputs["Distance"].default_value = 0.01
        L.new(fac, b.inputs["Height"])
        L.new(b.outputs["Normal"], bsdf.inputs["Normal"])
    return m


def _bpy_emission(bpy, value: float):
    m = bpy.data.materials.new("mask")
    m.use_nodes = True
    nt = m.node_tree
    for node in list(nt.nodes):
        nt.nodes.remove(node)
    e = nt.nodes.new("ShaderNodeEmission")
    e.inputs["Color"].default_value = (value, value, value, 1.0)
    e.inputs["Strength"].default_value = 1.0
    out = nt.nodes.new("ShaderNodeOutputMaterial")
    nt.links.new(e.outputs["Emission"], out.inputs["Surface"])
    return m


def _bpy_mesh(bpy, part: dict, coll):
    verts, faces = [], []
    k = part["k"]
    if k == "box":
        hx, hy = part["h"]
        z0, z1 = part["z"]
        verts = [(x, y, z) for z in (z0, z1) for x, y in ((-hx, -hy), (hx, -hy), (hx, hy), (-hx, hy))]
        faces = [(0, 3, 2, 1), (4, 5, 6, 7), (0, 1, 5, 4), (1, 2, 6, 5), (2, 3, 7, 6), (3, 0, 4, 7)]
        loc = (part["c"][0], part["c"][1], 0.0)
    elif k == "plane":
        hx, hy = part["h"]
        z = part["z"]
        verts = [(-hx, -hy, z), (hx, -hy, z), (hx, hy, z), (-hx, hy, z)]
        faces = [(0, 1, 2, 3)]
        loc = (part["c"][0], part["c"][1], 0.0)
    elif k == "cyl":
        n = 24
        r = part["r"]
        z0, z1 = part["z"]
        for z in (z0, z1):
            for i in range(n):
                a = 2 * math.pi * i / n
                verts.append((r * math.cos(a), r * math.sin(a), z))
        faces = [tuple(range(n - 1, -1, -1)), tuple(range(n, 2 * n))]
        faces += [(i, (i + 1) % n, n + (i + 1) % n, n + i) for i in range(n)]
        loc = (part["c"][0], part["c"][1], 0.0)
    else:  # sphere
        seg, rings, r = 20, 10, part["r"]
        verts.append((0.0, 0.0, -r))
        for j in range(1, rings):
            phi = -math.pi / 2 + math.pi * j / rings
            for i in range(seg):
                a = 2 * math.pi * i / seg
                verts.append((r * math.cos(phi) * math.cos(a), r * math.cos(phi) * math.sin(a), r * math.sin(phi)))
        verts.append((0.0, 0.0, r))
        top = len(verts) - 1
        faces += [(0, 1 + (i + 1) % seg, 1 + i) for i in range(seg)]
        for j in range(rings - 2):
            b = 1 + j * seg
            faces += [(b + i, b + (i + 1) % seg, b + seg + (i + 1) % seg, b + seg + i) for i in range(seg)]
        b = 1 + (rings - 2) * seg
        faces += [(b + i, b + (i + 1) % seg, top) for i in range(seg)]
        loc = tuple(part["c"])
    me = bpy.data.meshes.new(k)
    me.from_pydata(verts, [], faces)
    me.update()
    if k in ("cyl", "sph"):
        me.use_auto_smooth = True
        me.auto_smooth_angle = math.radians(50)
        for p in me.polygons:
            p.use_smooth = True
    ob = bpy.data.objects.new(k, me)
    ob.location = loc
    ob.rotation_euler = (0.0, 0.0, part.get("yaw", 0.0))
    if part.get("bevel", 0.0) > 0:
        mod = ob.modifiers.new("bevel", "BEVEL")
        mod.width = part["bevel"]
        mod.segments = 2
    coll.objects.link(ob)
    return ob


def _bpy_settings(sc, threads: int, samples: int, mask: bool, look: str = "None") -> None:
    sc.render.engine = "CYCLES"
    sc.cycles.device = "CPU"
    sc.cycles.samples = 1 if mask else samples
    sc.cycles.use_adaptive_sampling = not mask
    sc.cycles.adaptive_threshold = 0.05
    sc.cycles.use_denoising = False
    sc.cycles.max_bounces = 0 if mask else 4
    sc.cycles.diffuse_bounces = 2
    sc.cycles.glossy_bounces = 2
    sc.cycles.transmission_bounces = 0
    sc.cycles.transparent_max_bounces = 0
    sc.cycles.sample_clamp_indirect = 4.0
    sc.cycles.filter_width = 0.01 if mask else 1.5
    sc.render.resolution_x, sc.render.resolution_y = W, H
    sc.render.resolution_percentage = 100
    sc.render.image_settings.file_format = "PNG"
    sc.render.image_settings.color_mode = "RGB"
    sc.render.image_settings.color_depth = "8"
    sc.render.film_transparent = False
    sc.render.use_persistent_data = True
    sc.view_settings.view_transform = "Standard" if mask else "Filmic"
    sc.view_settings.look = "None"
    if not mask and look != "None":
        for name in (look, "Filmic - " + look):  # the enum's names vary between versions
            try:
                sc.view_settings.look = name
                break
            except TypeError:
                pass
    sc.view_settings.exposure = 0.0
    sc.view_settings.gamma = 1.0
    if threads > 0:
        sc.render.threads_mode = "FIXED"
        sc.render.threads = threads


def blender_main(job_path: str) -> None:
    import bpy

    job = json.loads(Path(job_path).read_text())
    raw = Path(job["raw"])
    for room in job["rooms"]:
        todo = [f for f in room["frames"] if not (raw / f"{f['id']:05d}.mask.png").exists()]
        todo_r = [f for f in room["frames"] if job.get("stereo") and not (raw / f"{f['id']:05d}.right.png").exists()]
        if not todo and not todo_r:
            continue
        bpy.ops.wm.read_factory_settings(use_empty=True)
        sc = bpy.context.scene
        coll = sc.collection
        mats = []
        for i, spec in enumerate(room["materials"]):
            if spec["kind"] != "plain" and i != room["floor"]:
                spec = dict(spec, wall=True)  # walls' and objects' patterns stand upright
            mats.append(_bpy_material(bpy, spec))
        rw, rd = room["rw"], room["rd"]
        floors, others = [], []
        fl = _bpy_mesh(bpy, {"k": "plane", "c": [rw / 2, rd / 2], "h": [rw / 2 + 0.3, rd / 2 + 0.3], "z": 0.0}, coll)
        fl.data.materials.append(mats[room["floor"]])
        floors.append(fl)
        ce = _bpy_mesh(bpy, {"k": "plane", "c": [rw / 2, rd / 2], "h": [rw / 2 + 0.3, rd / 2 + 0.3],
                             "z": room["ceiling"]}, coll)
        ce.data.materials.append(mats[room["ceiling_mat"]])
        others.append(ce)
        for rug in room["rugs"]:
            ob = _bpy_mesh(bpy, {"k": "plane", "c": rug["c"], "h": rug["h"], "yaw": rug["yaw"], "z": 0.003}, coll)
            ob.data.materials.append(mats[rug["m"]])
            floors.append(ob)
        for part in room["parts"]:
            ob = _bpy_mesh(bpy, part, coll)
            ob.data.materials.append(mats[part["m"]])
            others.append(ob)
        lights = []
        for li in room["lights"]:
            ld = bpy.data.lights.new("l", "AREA")
            ld.size = li["size"]
            ld.energy = li["power"]
            ld.color = li["colour"]
            lo = bpy.data.objects.new("l", ld)
            lo.location = li["p"]
            coll.objects.link(lo)
            lights.append(lo)
        world = bpy.data.worlds.new("w")
        world.use_nodes = True
        world.node_tree.nodes["Background"].inputs["Color"].default_value = (room["world"],) * 3 + (1.0,)
        sc.world = world
        cam = bpy.data.cameras.new("cam")
        cam.sensor_fit = "HORIZONTAL"
        cam.sensor_width = 36.0
        cam.lens = FX * 36.0 / W
        cam.clip_start = 0.01
        cam.clip_end = 60.0
        co = bpy.data.objects.new("cam", cam)
        coll.objects.link(co)
        sc.camera = co

        def shoot(frame, suffix, right=False):
            x, y, yaw = frame["pose"]
            if right:  # the robot's right: its heading turned by -90 degrees
                x, y = x + BASELINE * math.sin(yaw), y - BASELINE * math.cos(yaw)
            # Cycles' sampling pattern differs between the two views, as two sensors' noise does.
            sc.cycles.seed = 1 if right else 0
            co.location = (x, y, CAM_H)
            co.rotation_euler = (math.radians(90.0 - PITCH_DEG), 0.0, yaw - math.pi / 2)
            sc.render.filepath = str(raw / f"{frame['id']:05d}{suffix}.png")
            bpy.ops.render.render(write_still=True)

        _bpy_settings(sc, job["threads"], job["samples"], mask=False, look=room.get("look", "None"))
        for frame in todo:
            shoot(frame, "")
        for frame in todo_r:
            shoot(frame, ".right", right=True)
        white, black = _bpy_emission(bpy, 1.0), _bpy_emission(bpy, 0.0)
        for ob in floors:
            ob.data.materials[0] = white
        for ob in others:
            ob.data.materials[0] = black
        for lo in lights:
            lo.hide_render = True
        world.node_tree.nodes["Background"].inputs["Color"].default_value = (0.0, 0.0, 0.0, 1.0)
        _bpy_settings(sc, job["threads"], job["samples"], mask=True)
        for frame in todo:
            shoot(frame, ".mask")


if __name__ == "__main__":
    if "--job" in sys.argv:  # inside Blender
        blender_main(sys.argv[sys.argv.index("--job") + 1])
    else:
        main()
