"""4:3 crops of a photograph and its floor mask, to score a segmenter on one real photograph
under many framings (dev only; never run in CI).

A photograph of another aspect than the rig's 4:3 must be fitted to the frame before the
segmenter reads it, and the score on one framing is fragile: on the Middlebury garage
(741x500) stop 27's segmenter (`models/segment_single_int8.onnx`) scores floor IoU 0.334 read
whole (`navcam segment`'s `auto` layout rebuilds a taller frame around it) and 0.641 on its
centred 4:3 crop. This writes the
crops a 4:3 camera would see from the same place with a narrower view: 100 / 88 / 76 % of
the largest 4:3 crop, each at the 3 x 3 positions top / middle / bottom x left / centre / right
(fewer where they coincide), as `cNN.png` and `cNN.gt.png`:

    python -m models.train.crops --image tests/data/middlebury-motorcycle/motorcycle_left.png \
        --mask tests/data/middlebury-motorcycle/floor_from_disp.png --out /tmp/crops
    navcam segment --model M --json --out /tmp/crops/masks /tmp/crops/c??.png \
        --truth /tmp/crops/c??.gt.png

then pool the intersections and unions of the JSON lines' masks (`--pool` here does it).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import cv2
import numpy as np

from .segment import iou_counts

SCALES = (1.0, 0.88, 0.76)


def crop_boxes(width: int, height: int, scales=SCALES) -> list[tuple[int, int, int, int]]:
    """(x0, y0, w, h) of the 4:3 crops: for each scale of the largest 4:3 crop, the distinct
    boxes at the top / middle / bottom and left / centre / right, all inside the photograph."""
    boxes: list[tuple[int, int, int, int]] = []
    h_max = min(height, width * 3 // 4)
    for s in scales:
        h = max(1, int(round(h_max * s)))
        w = h * 4 // 3
        for y0 in sorted({0, (height - h) // 2, height - h}):
            for x0 in sorted({0, (width - w) // 2, width - w}):
                if (x0, y0, w, h) not in boxes:
                    boxes.append((x0, y0, w, h))
    return boxes


def write_crops(image: Path, mask: Path, out: Path) -> int:
    im = cv2.imread(str(image), cv2.IMREAD_COLOR)
    gt = cv2.imread(str(mask), cv2.IMREAD_GRAYSCALE)
    if im is None or gt is None or im.shape[:2] != gt.shape:
        raise SystemExit(f"{image} / {mask}: unreadable or of different sizes")
    out.mkdir(parents=True, exist_ok=True)
    boxes = crop_boxes(im.shape[1], im.shape[0])
    for k, (x0, y0, w, h) in enumerate(boxes):
        cv2.imwrite(str(out / f"c{k:02d}.png"), im[y0 : y0 + h, x0 : x0 + w])
        cv2.imwrite(str(out / f"c{k:02d}.gt.png"), gt[y0 : y0 + h, x0 : x0 + w])
    return len(boxes)


def pool(lines) -> dict:
    """Pooled and per-crop IoU from `navcam segment --json` lines (each names its image and
    mask; the truth is the image's `.gt.png`)."""
    inter = union = 0
    per = []
    for line in lines:
        if not line.strip():
            continue
        r = json.loads(line)
        i, u = iou_counts(cv2.imread(r["mask"], cv2.IMREAD_GRAYSCALE),
                          cv2.imread(r["image"].replace(".png", ".gt.png"), cv2.IMREAD_GRAYSCALE))
        inter += i
        union += u
        per.append(i / u if u else 1.0)
    return {"pooled_iou": inter / max(union, 1), "mean_iou": float(np.mean(per)),
            "min_iou": float(min(per)), "n": len(per)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--image")
    ap.add_argument("--mask")
    ap.add_argument("--out")
    ap.add_argument("--pool", action="store_true",
                    help="read `navcam segment --json` lines on stdin and print the pooled IoU")
    a = ap.parse_args()
    if a.pool:
        import sys

        print(json.dumps(pool(sys.stdin)))
        return
    if not (a.image and a.mask and a.out):
        ap.error("--image, --mask and --out are needed (or --pool)")
    print(f"{write_crops(Path(a.image), Path(a.mask), Path(a.out))} crops in {a.out}")


if __name__ == "__main__":
    main()
