"""Composes the segmenter's report image (`docs/segment_real.jpg`): each input image next to the
floor mask `navcam segment` wrote for it, tinted green over the image, with a caption.

    navcam segment IMG... --out /tmp/masks
    python -m models.train.seg_report --masks /tmp/masks --out docs/segment_real.jpg IMG...

Masks are read from `MASKS/<stem>.mask.png` (the names `navcam segment` writes); each panel is
scaled to a height of `--height` pixels. With `--masks` given more than once (two models'
masks of the same images), each image gets one tinted copy per folder, captioned by `--name`
(in the same order), and the sheet has one image per row.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
from PIL import Image, ImageDraw


def panel(img_path: Path, mask_paths: list[Path], height: int, names: list[str]) -> Image.Image:
    img = Image.open(img_path).convert("RGB")
    w = round(img.width * height / img.height)
    small = img.resize((w, height), Image.BILINEAR)
    a = np.asarray(small).astype(np.float32)
    out = Image.new("RGB", ((1 + len(mask_paths)) * (w + 6) - 6, height + 18), (255, 255, 255))
    out.paste(small, (0, 18))
    caption = [img_path.name]
    for k, mask_path in enumerate(mask_paths):
        mask = Image.open(mask_path).convert("L")
        if mask.size != img.size:
            raise SystemExit(f"{mask_path} is {mask.size}, {img_path} is {img.size}")
        m = np.asarray(mask.resize((w, height), Image.NEAREST)) >= 128
        over = a.copy()
        over[m] = 0.45 * a[m] + 0.55 * np.array([40, 220, 60], np.float32)
        out.paste(Image.fromarray(over.astype(np.uint8)), ((k + 1) * (w + 6), 18))
        caption.append(f"{names[k] + ' ' if names else ''}floor {m.mean() * 100:.0f} %")
    ImageDraw.Draw(out).text((2, 3), ": ".join(caption[:2]) + "".join("; " + c for c in caption[2:]),
                             fill=(0, 0, 0))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("images", nargs="+", type=Path)
    ap.add_argument("--masks", type=Path, required=True, action="append",
                    help="folder of masks; more than once for several models")
    ap.add_argument("--name", action="append", default=[], help="caption of each --masks folder")
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--height", type=int, default=180)
    ap.add_argument("--title", default="navcam segment (int8, tract): floor in green")
    a = ap.parse_args()
    if a.name and len(a.name) != len(a.masks):
        raise SystemExit("give one --name per --masks")
    panels = [panel(p, [d / f"{p.stem}.mask.png" for d in a.masks], a.height, a.name) for p in a.images]
    cols = 2 if len(a.masks) == 1 else 1
    rows = (len(panels) + cols - 1) // cols
    pw = max(p.width for p in panels)
    ph = max(p.height for p in panels)
    sheet = Image.new("RGB", (cols * pw + (cols - 1) * 10, rows * (ph + 10) + 22), (255, 255, 255))
    ImageDraw.Draw(sheet).text((4, 4), a.title, fill=(0, 0, 0))
    for i, p in enumerate(panels):
        sheet.paste(p, ((i % cols) * (pw + 10), 22 + (i // cols) * (ph + 10)))
    a.out.parent.mkdir(parents=True, exist_ok=True)
    sheet.save(a.out, optimize=True, **({"quality": 85} if a.out.suffix.lower() in (".jpg", ".jpeg") else {}))
    print(f"wrote {a.out} ({sheet.width}x{sheet.height})")


if __name__ == "__main__":
    main()
