"""How often does a yaw-like augmentation change the true label? (dev only; informs the
augmentation defaults in models/README.md)

A horizontal image shift of s imitates a yaw of about 47.7*s deg on navcam's rig (the 240x240
centre crop spans ~47.7 deg). The label is a function of the geometry relative to the robot, so
yawing the robot can change it. This turns the stand-in generator's scenes by +-deg and counts
label changes:

    python -m models.train.aug_study --scenes 800 --seed 11
"""

from __future__ import annotations

import argparse
import math

import numpy as np

from . import standin as S


def rotated(scene: S.Scene, d: float) -> S.Scene:
    c, s = math.cos(d), math.sin(d)
    r = np.array([[c, -s], [s, c]])
    return S.Scene(r @ scene.room_centre, scene.room_yaw + d, scene.room_half, [(fp @ r.T, h) for fp, h in scene.obstacles])


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--scenes", type=int, default=800)
    ap.add_argument("--seed", type=int, default=11)
    args = ap.parse_args()
    rng = np.random.default_rng(args.seed)
    scenes = [S.random_scene(rng) for _ in range(args.scenes)]
    base = [S.label_from_free(sc.free_distances()) for sc in scenes]
    for deg in (1.0, 2.0, 5.0, 9.5):
        changed = sum(
            S.label_from_free(rotated(sc, math.radians(sign * deg)).free_distances()) != b
            for sc, b in zip(scenes, base)
            for sign in (1, -1)
        )
        print(f"yaw {deg:4.1f} deg (width shift {deg / 47.7:.3f}): label changes in {100 * changed / (2 * len(scenes)):.1f} % of scenes")


if __name__ == "__main__":
    main()
