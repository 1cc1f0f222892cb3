#!/usr/bin/env python3
"""Dev-only: builds the OpenCV reference data that navcam's calibration tests compare against.

Run once on the desktop (needs OpenCV's Python bindings and the real chessboard pairs):
    make_reference.py --data ../shared/data/opencv-stereo-calib --out tests/data/stereo-calib

Writes into --out:
- calib.yml: the full calibration from calibrate.py's code path (M1 D1 M2 D2 R T E F R1 R2 P1
  P2 Q, as written by this OpenCV's FileStorage);
- calib_mdrt.yml: only M1 D1 M2 D2 R T, in the OpenCV 3/4 style (`%YAML:1.0` header), so that
  navcam computes the rectification itself;
- reference.json: OpenCV's stereoRectify for alpha -1 and 0 from the M/D/R/T file, its
  initUndistortRectifyMap (CV_32FC1, alpha -1) sampled every 16 px for both eyes, and the
  chessboard corners (findChessboardCorners + cornerSubPix) of every original image;
- left/right JPEGs of a few pairs (copied unchanged) for the rectified-image check.
"""
import argparse
import json
import os
import shutil
import sys

import cv2
import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import calibrate  # noqa: E402

BOARD = (9, 6)
PAIRS_COPIED = ("01", "05", "12")
GRID = 16


def mat_yaml(name, m):
    m = np.asarray(m, dtype=np.float64)
    rows, cols = m.shape if m.ndim == 2 else (m.shape[0], 1)
    vals = ", ".join(repr(float(v)) for v in m.reshape(-1))
    return f"{name}: !!opencv-matrix\n   rows: {rows}\n   cols: {cols}\n   dt: d\n   data: [ {vals} ]\n"


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--data", required=True)
    ap.add_argument("--out", required=True)
    a = ap.parse_args()
    os.makedirs(a.out, exist_ok=True)

    pairs = calibrate.read_list(os.path.join(a.data, "stereo_calib.xml"))
    kept, pts_l, pts_r, size = calibrate.detect(pairs, BOARD)
    c = calibrate.calibrate(pts_l, pts_r, size, BOARD, 1.0)
    r1, r2, p1, p2, q, _, _ = cv2.stereoRectify(c["M1"], c["D1"], c["M2"], c["D2"], size,
                                                c["R"], c["T"], alpha=-1)

    fs = cv2.FileStorage(os.path.join(a.out, "calib.yml"), cv2.FILE_STORAGE_WRITE)
    fs.write("image_width", int(size[0]))
    fs.write("image_height", int(size[1]))
    fs.write("square_size", 1.0)
    fs.write("units", "squares")
    fs.write("rms", float(c["rms"]))
    for k in ("M1", "D1", "M2", "D2", "R", "T", "E", "F"):
        fs.write(k, c[k])
    for k, v in (("R1", r1), ("R2", r2), ("P1", p1), ("P2", p2), ("Q", q)):
        fs.write(k, v)
    fs.release()

    with open(os.path.join(a.out, "calib_mdrt.yml"), "w") as f:
        f.write("%YAML:1.0\n---\n")
        for k in ("M1", "D1", "M2", "D2", "R", "T"):
            f.write(mat_yaml(k, c[k]))

    ref = {"image_size": list(size), "rms": c["rms"], "rectify": {}}
    for alpha in (-1.0, 0.0):
        out = cv2.stereoRectify(c["M1"], c["D1"], c["M2"], c["D2"], size, c["R"], c["T"],
                                alpha=alpha)
        ref["rectify"][str(int(alpha))] = {
            k: np.asarray(v).reshape(-1).tolist()
            for k, v in zip(("R1", "R2", "P1", "P2", "Q"), out[:5])
        }
    xs = list(range(0, size[0], GRID)) + [size[0] - 1]
    ys = list(range(0, size[1], GRID)) + [size[1] - 1]
    ref["map_grid"] = {"xs": xs, "ys": ys}
    for eye, (m, d, r, p) in (("left", (c["M1"], c["D1"], r1, p1)),
                              ("right", (c["M2"], c["D2"], r2, p2))):
        mx, my = cv2.initUndistortRectifyMap(m, d, r, p, size, cv2.CV_32FC1)
        ref["map_grid"][eye] = {
            "x": [[float(mx[y, x]) for x in xs] for y in ys],
            "y": [[float(my[y, x]) for x in xs] for y in ys],
        }
    ref["board"] = list(BOARD)
    ref["corners"] = []
    crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-12)
    for (lp, rp), cl, cr in zip(kept, pts_l, pts_r):
        cl = cl.reshape(-1, 1, 2).astype(np.float64).round(4)
        cr = cr.reshape(-1, 1, 2).astype(np.float64).round(4)
        # The same corners rectified by OpenCV (undistortPoints with R, P; iterated to
        # convergence), for a point-by-point comparison with navcam's mapping.
        ul = cv2.undistortPoints(cl, c["M1"], c["D1"], R=r1, P=p1, criteria=crit)
        ur = cv2.undistortPoints(cr, c["M2"], c["D2"], R=r2, P=p2, criteria=crit)
        ref["corners"].append({
            "left": os.path.basename(lp), "right": os.path.basename(rp),
            "left_corners": cl.reshape(-1, 2).tolist(),
            "right_corners": cr.reshape(-1, 2).tolist(),
            "left_rectified": ul.reshape(-1, 2).round(5).tolist(),
            "right_rectified": ur.reshape(-1, 2).round(5).tolist(),
        })
    ref["opencv_version"] = cv2.__version__
    with open(os.path.join(a.out, "reference.json"), "w") as f:
        json.dump(ref, f, separators=(",", ":"))

    for n in PAIRS_COPIED:
        for eye in ("left", "right"):
            shutil.copy(os.path.join(a.data, f"{eye}{n}.jpg"), a.out)
    print(f"calibrated {len(kept)} pairs, RMS {c['rms']:.4f} px; wrote {a.out}")


if __name__ == "__main__":
    main()
