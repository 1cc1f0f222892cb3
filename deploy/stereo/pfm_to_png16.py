#!/usr/bin/env python3
"""Dev-only: converts a Middlebury ground-truth PFM into a 16-bit PNG for tests/data.

value = round(d * 256) (1/256 px steps, at most 0.002 px off), 0 = unknown (inf in the PFM);
read back by navcam::stereo::eval::read_disparity_png16. Keeps the committed file ~300 KB
instead of 1.5 MB.

    pfm_to_png16.py ../shared/data/middlebury-motorcycle/disp0GT.pfm tests/data/middlebury-motorcycle/disp0GT.png
"""
import sys

import cv2
import numpy as np


def read_pfm(path):
    with open(path, "rb") as f:
        if f.readline().strip() != b"Pf":
            sys.exit(f"{path}: not a one-channel PFM")
        w, h = map(int, f.readline().split())
        scale = float(f.readline())
        data = np.frombuffer(f.read(w * h * 4), "<f4" if scale < 0 else ">f4").reshape(h, w)
    return data[::-1]


def main():
    if len(sys.argv) != 3:
        sys.exit(__doc__)
    d = read_pfm(sys.argv[1])
    known = np.isfinite(d) & (d > 0)
    if d[known].max() * 256 > 65535:
        sys.exit("disparities above 255.99 px do not fit")
    v = np.where(known, np.round(np.where(known, d, 0) * 256), 0).astype(np.uint16)
    cv2.imwrite(sys.argv[2], v, [cv2.IMWRITE_PNG_COMPRESSION, 9])


if __name__ == "__main__":
    main()
