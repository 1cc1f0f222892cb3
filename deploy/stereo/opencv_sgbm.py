#!/usr/bin/env python3
"""Dev-only comparison: OpenCV's StereoSGBM on a rectified pair with the settings of
../shared/data/README.md (64 disparities, block 5, P1 = 8*25, P2 = 32*25, uniqueness 10,
speckle window 100 / range 2, disp12MaxDiff 1, one thread), scored like navcam (bad-N counting
missing pixels as errors, density). Prints one JSON line. Used by `cargo bench --bench stereo`.

    opencv_sgbm.py --left L.png --right R.png [--gt GT.png|GT.pfm] [--num-disp 64] [--repeat 5]
"""
import argparse
import json
import sys
import time

import cv2
import numpy as np


def read_disp(path):
    if path.endswith(".pfm"):
        with open(path, "rb") as f:
            if f.readline().strip() != b"Pf":
                sys.exit(f"{path}: not a one-channel PFM")
            w, h = map(int, f.readline().split())
            scale = float(f.readline())
            d = np.frombuffer(f.read(w * h * 4), "<f4" if scale < 0 else ">f4").reshape(h, w)
        return d[::-1].astype(np.float32)
    v = cv2.imread(path, cv2.IMREAD_UNCHANGED)
    if v is None or v.dtype != np.uint16:
        sys.exit(f"{path}: expected a 16-bit PNG (d * 256, 0 = unknown)")
    return np.where(v > 0, v.astype(np.float32) / 256.0, np.inf)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--left", required=True)
    ap.add_argument("--right", required=True)
    ap.add_argument("--gt")
    ap.add_argument("--num-disp", type=int, default=64)
    ap.add_argument("--block", type=int, default=5)
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--threshold", type=float, default=2.0)
    ap.add_argument("--out", help="write the disparity as PFM")
    a = ap.parse_args()
    cv2.setNumThreads(1)
    left = cv2.imread(a.left, cv2.IMREAD_COLOR)
    right = cv2.imread(a.right, cv2.IMREAD_COLOR)
    if left is None or right is None:
        sys.exit("cannot read the images")
    sgbm = cv2.StereoSGBM_create(minDisparity=0, numDisparities=a.num_disp, blockSize=a.block,
                                 P1=8 * 25,
                                 P2=32 * 25, disp12MaxDiff=1, uniquenessRatio=10,
                                 speckleWindowSize=100, speckleRange=2,
                                 mode=cv2.STEREO_SGBM_MODE_SGBM)
    times, cpu = [], []
    for _ in range(max(1, a.repeat)):
        t, c = time.perf_counter(), time.process_time()
        raw = sgbm.compute(left, right)
        times.append((time.perf_counter() - t) * 1000.0)
        cpu.append((time.process_time() - c) * 1000.0)
    times.sort()
    cpu.sort()
    disp = raw.astype(np.float32) / 16.0
    disp[raw < 0] = np.inf
    out = {"matcher": "opencv-sgbm", "opencv": cv2.__version__, "width": left.shape[1],
           "height": left.shape[0], "num_disp": a.num_disp, "threads": 1,
           "median_ms": times[len(times) // 2], "min_ms": times[0],
           "cpu_median_ms": cpu[len(cpu) // 2]}
    if a.gt:
        gt = read_disp(a.gt)
        known = np.isfinite(gt)
        with np.errstate(invalid="ignore"):
            ok = np.isfinite(disp) & (np.abs(disp - gt) <= a.threshold)
        out["bad"] = float(1.0 - (ok & known).sum() / known.sum())
        out["density"] = float((np.isfinite(disp) & known).sum() / known.sum())
        out["threshold"] = a.threshold
    if a.out:
        h, w = disp.shape
        with open(a.out, "wb") as f:
            f.write(b"Pf\n%d %d\n-1.0\n" % (w, h))
            f.write(disp[::-1].astype("<f4").tobytes())
    print(json.dumps(out))


if __name__ == "__main__":
    main()
