"""A floor mask for a real stereo photograph from its ground-truth disparity (dev only).

    python -m models.train.disp_floor --disp tests/data/middlebury-motorcycle/disp0GT.png \
        --out tests/data/middlebury-motorcycle/floor_from_disp.png

A plane in the world is a plane in disparity space, d = a x + b y + c (rectified pair). The
plane is fitted by RANSAC (3,000 tries, seed 0, inliers within 1 px, then least squares on
them) to the known disparities of the bottom `--band` of the rows, where the floor is; every
pixel within `--tol` px of it is floor (255), the rest 0, unknown disparities included. So the
mask is the floor plane's pixels, with no hand labelling; parts of objects that touch the floor
(the bottoms of tyres) fall inside the tolerance too. Disparity PNGs are navcam's 16-bit
format (value = d * 256, 0 unknown; `deploy/stereo/pfm_to_png16.py`).
"""

from __future__ import annotations

import argparse

import numpy as np
from PIL import Image


def fit_floor(d: np.ndarray, band: float, tol: float, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """The floor mask (bool) and the plane (a, b, c) of disparity map `d` (0 = unknown)."""
    h, w = d.shape
    yy, xx = np.mgrid[0:h, 0:w]
    valid = d > 0
    sel = valid & (yy >= h * (1 - band))
    pts = np.stack([xx[sel], yy[sel], d[sel]], 1).astype(np.float64)
    if len(pts) < 3:
        raise SystemExit("too few known disparities in the bottom band to fit a floor")
    rng = np.random.default_rng(seed)
    design = np.c_[pts[:, :2], np.ones(len(pts))]
    best_n, best_p = -1, None
    for _ in range(3000):
        s = pts[rng.choice(len(pts), 3, replace=False)]
        try:
            p = np.linalg.solve(np.c_[s[:, :2], np.ones(3)], s[:, 2])
        except np.linalg.LinAlgError:
            continue
        n = int((np.abs(design @ p - pts[:, 2]) < 1.0).sum())
        if n > best_n:
            best_n, best_p = n, p
    inl = np.abs(design @ best_p - pts[:, 2]) < 1.0
    plane = np.linalg.lstsq(design[inl], pts[inl, 2], rcond=None)[0]
    floor = valid & (np.abs(xx * plane[0] + yy * plane[1] + plane[2] - d) < tol)
    return floor, plane


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--disp", required=True, help="16-bit disparity PNG, value = d * 256, 0 unknown")
    ap.add_argument("--out", required=True)
    ap.add_argument("--band", type=float, default=0.15, help="bottom share of rows the plane is fitted to")
    ap.add_argument("--tol", type=float, default=1.5, help="floor: within this many px of the plane")
    a = ap.parse_args()
    d = np.array(Image.open(a.disp)).astype(np.float64) / 256.0
    floor, plane = fit_floor(d, a.band, a.tol)
    Image.fromarray((floor * 255).astype(np.uint8)).save(a.out)
    print(f"plane d = {plane[0]:.5f} x + {plane[1]:.5f} y + {plane[2]:.3f}; floor {floor.mean():.4f} "
          f"of the image; wrote {a.out}")


if __name__ == "__main__":
    main()
