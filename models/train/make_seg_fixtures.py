"""Writes the fixtures that check `crate::segment`'s geometry against `letterbox.py`
(`tests/it/segment.rs`): for one committed simulator frame and one odd-sized portrait crop of it,
the letterboxed 96x96 uint8 square (the product input), and the mask `prob_to_mask` makes from a synthetic 24x24
probability grid (stored as an 8-bit PNG, probability = v / 255).

    python -m models.train.make_seg_fixtures
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from PIL import Image

from .letterbox import letterbox_u8, prob_to_mask

ROOT = Path(__file__).resolve().parents[2]
OUT = ROOT / "tests/data/segment/fixtures"
SIDE, GRID = 96, 24


def main() -> None:
    OUT.mkdir(parents=True, exist_ok=True)
    frame = np.asarray(Image.open(ROOT / "tests/data/segment/Straight/0000.left.png").convert("RGB"))
    portrait = np.ascontiguousarray(frame[7:230, 61:211])  # 150 x 223, odd sizes
    Image.fromarray(portrait).save(OUT / "portrait_150x223.png")
    yy, xx = np.mgrid[0:GRID, 0:GRID]
    grid_u8 = (127.5 + 120 * np.sin(xx / 3.1) * np.cos(yy / 4.7)).round().astype(np.uint8)
    Image.fromarray(grid_u8).save(OUT / f"prob_grid{GRID}.png")
    prob = grid_u8.astype(np.float32) / 255.0
    for name, img in [("straight_0000", frame), ("portrait_150x223", portrait)]:
        Image.fromarray(letterbox_u8(img, SIDE)).save(OUT / f"{name}.letterbox{SIDE}.png")
        h, w, _ = img.shape
        Image.fromarray(prob_to_mask(prob, w, h, SIDE)).save(OUT / f"{name}.mask_from_grid.png")
    print(f"wrote fixtures to {OUT}")


if __name__ == "__main__":
    main()
