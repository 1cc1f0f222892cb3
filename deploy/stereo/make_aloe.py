#!/usr/bin/env python3
"""Dev-only: makes `tests/data/middlebury-aloe/` from the Middlebury 2006 "Aloe" pair that OpenCV
ships as sample data (Debian package `opencv-doc` 4.6.0, `/usr/share/doc/opencv-doc/examples/data/`
`aloeL.jpg`, `aloeR.jpg`, `aloeGT.png`: 1282x1110, ground truth = full-size disparity in pixels,
0 = unknown).

Downscaled by 4 like the scikit-image motorcycle pair (`cv2.INTER_AREA`, 320x277 after dropping
the last two columns and rows). The ground truth of a 4x4 block is the median of its known
full-size disparities divided by 4, unknown when fewer than half of them are known. Written as
16-bit PNG (d * 256, 0 = unknown), as `tests/data/middlebury-motorcycle/disp0GT.png`.

    apt-get download opencv-doc && dpkg -x opencv-doc_*.deb /tmp/ocvdoc
    python deploy/stereo/make_aloe.py --src /tmp/ocvdoc/usr/share/doc/opencv-doc/examples/data \
        --out tests/data/middlebury-aloe
"""
import argparse
import os

import cv2
import numpy as np

F = 4


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--src", required=True)
    ap.add_argument("--out", required=True)
    a = ap.parse_args()
    os.makedirs(a.out, exist_ok=True)
    gt = cv2.imread(os.path.join(a.src, "aloeGT.png"), cv2.IMREAD_GRAYSCALE)
    h, w = (gt.shape[0] // F) * F, (gt.shape[1] // F) * F
    for side, name in (("L", "left"), ("R", "right")):
        img = cv2.imread(os.path.join(a.src, f"aloe{side}.jpg"), cv2.IMREAD_COLOR)[:h, :w]
        small = cv2.resize(img, (w // F, h // F), interpolation=cv2.INTER_AREA)
        cv2.imwrite(os.path.join(a.out, f"aloe_{name}.png"), small)
    blocks = gt[:h, :w].astype(np.float32).reshape(h // F, F, w // F, F).transpose(0, 2, 1, 3)
    blocks = blocks.reshape(h // F, w // F, F * F)
    known = blocks > 0
    masked = np.where(known, blocks, np.nan)
    med = np.nanmedian(np.where(known.sum(-1, keepdims=True) > 0, masked, 0.0), axis=-1) / F
    ok = known.sum(-1) >= (F * F) // 2
    out = np.where(ok, np.round(med * 256.0), 0).astype(np.uint16)
    cv2.imwrite(os.path.join(a.out, "disp0GT.png"), out)
    d = med[ok]
    print(f"{w // F}x{h // F}, known {ok.mean() * 100:.2f} %, disparity {d.min():.2f}..{d.max():.2f}")


if __name__ == "__main__":
    main()
