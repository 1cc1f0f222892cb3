"""The classifier's input preprocessing, bit-for-bit identical to navcam's Rust code.

A floor mask (255 floor, 0 other; a floor-black one, as the thesis drew them, is inverted first:
`make_floor_white`) of any size becomes the network's 101x101 input in two steps:

1. the **centred square crop** (`crate::image::centre_square`): side = min(width, height),
   origin ((width - side) // 2, (height - side) // 2). The thesis (figure 5.8) found that
   squashing a rectangular frame into a square input moves the floor sideways;
2. the **box-filter resize** (`crate::image::resample_region_gray`): destination pixel (dx, dy)
   averages the source pixels x in [x0 + dx*w//dw, x0 + ceil((dx+1)*w/dw)) (at least one pixel,
   clipped to the region) and likewise for y, rounded half up in integers. This is an area average
   in which partly covered source pixels count fully; OpenCV's INTER_AREA weighs them, so it is not
   used here.

The network then sees the 8-bit result divided by 255 (float32, 0..1). `tests/data/classify/`
holds a fixture that the Rust tests check against this module's output.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from PIL import Image

INPUT_SIDE = 101


def centre_square(width: int, height: int) -> tuple[int, int, int]:
    """(x0, y0, side) of the centred square crop of a width x height frame."""
    side = min(width, height)
    return (width - side) // 2, (height - side) // 2, side


def _bounds(origin: int, length: int, dst: int) -> tuple[np.ndarray, np.ndarray]:
    d = np.arange(dst, dtype=np.int64)
    lo = origin + d * length // dst
    hi = origin + -((-(d + 1) * length) // dst)  # ceil((d + 1) * length / dst)
    hi = np.minimum(np.maximum(hi, lo + 1), origin + length)
    return lo, hi


def resample_region_gray(src: np.ndarray, region: tuple[int, int, int, int], dw: int, dh: int) -> np.ndarray:
    """Box-filtered resampling of `region` (x0, y0, w, h) of the uint8 image `src` (H x W) to dh x dw."""
    if src.dtype != np.uint8 or src.ndim != 2:
        raise ValueError(f"expected a 2-D uint8 image, got {src.dtype} with shape {src.shape}")
    x0, y0, w, h = region
    xs0, xs1 = _bounds(x0, w, dw)
    ys0, ys1 = _bounds(y0, h, dh)
    # Integral image with a zero row and column in front: S[y, x] = sum(src[:y, :x]).
    integral = np.zeros((src.shape[0] + 1, src.shape[1] + 1), dtype=np.int64)
    integral[1:, 1:] = src.astype(np.int64).cumsum(0).cumsum(1)
    total = (
        integral[ys1[:, None], xs1[None, :]]
        - integral[ys0[:, None], xs1[None, :]]
        - integral[ys1[:, None], xs0[None, :]]
        + integral[ys0[:, None], xs0[None, :]]
    )
    n = (ys1 - ys0)[:, None] * (xs1 - xs0)[None, :]
    return ((total + n // 2) // n).astype(np.uint8)


FITS = ("crop", "letterbox")


def letterbox(width: int, height: int, side: int = INPUT_SIDE) -> tuple[int, int, int, int]:
    """(x0, y0, w, h): where the whole width x height frame goes, aspect kept, centred in a
    side x side square (the rest is 0 = not floor). 320x240 -> 101x76 at (0, 12)."""
    m = max(width, height)
    w = max(1, (width * side + m // 2) // m)
    h = max(1, (height * side + m // 2) // m)
    return (side - w) // 2, (side - h) // 2, w, h


def mask_to_input_u8(mask: np.ndarray, side: int = INPUT_SIDE, fit: str = "crop") -> np.ndarray:
    """`mask` (uint8, H x W) as the side x side network input (uint8). `fit="crop"`: the centred
    square crop, box-resized; `fit="letterbox"`: the whole frame box-resized with its aspect kept
    and centred, the borders 0 (not floor)."""
    h, w = mask.shape
    if fit == "crop":
        x0, y0, s = centre_square(w, h)
        return resample_region_gray(mask, (x0, y0, s, s), side, side)
    if fit == "letterbox":
        x0, y0, lw, lh = letterbox(w, h, side)
        out = np.zeros((side, side), np.uint8)
        out[y0 : y0 + lh, x0 : x0 + lw] = resample_region_gray(mask, (0, 0, w, h), lw, lh)
        return out
    raise ValueError(f"fit must be one of {FITS}, not {fit!r}")


def load_gray(path: Path) -> np.ndarray:
    """Reads an image as 8-bit grey (H x W uint8). Grey PNGs load exactly as Rust's `read_gray`."""
    with Image.open(path) as img:
        if img.mode != "L":
            img = img.convert("L")
        return np.asarray(img, dtype=np.uint8).copy()


FLOORS = ("auto", "white", "black")


def looks_floor_black(mask: np.ndarray) -> bool:
    """As Rust's `looks_floor_black` (`src/classify/polarity.rs`): the mask's top tenth (at least
    one row) whiter (>= 128) than its bottom tenth by over 5 % of their pixels, or, the two about
    as white, its top tenth over half white."""
    h, w = mask.shape
    if h == 0 or w == 0:
        return False
    rows = -(-h // 10)
    top = float((mask[:rows] >= 128).mean())
    bottom = float((mask[h - rows :] >= 128).mean())
    if abs(top - bottom) > 0.05:
        return top > bottom
    return top > 0.5


def make_floor_white(mask: np.ndarray, floor: str = "auto") -> tuple[np.ndarray, str]:
    """`mask` made floor white, as Rust's `MaskPolarity::apply` (`src/classify/polarity.rs`):
    the thesis drew its masks floor black (its figure 4.14). `floor="auto"` calls a mask floor
    black when its top tenth is whiter than its bottom tenth (a camera looking ahead sees walls at
    the top, the floor before the robot at the bottom; `looks_floor_black`).
    Returns the mask and the polarity it was read with ("white" or "black")."""
    if floor not in FLOORS:
        raise ValueError(f"floor must be one of {FLOORS}, not {floor!r}")
    if floor == "auto":
        floor = "black" if looks_floor_black(mask) else "white"
    return (255 - mask if floor == "black" else mask), floor


def vote_floor(paths: list[Path], floor: str = "auto", max_masks: int = 64) -> str:
    """`floor` resolved once for a data set, as `navcam eval` does (`eval::vote_polarity`): by
    the majority of up to `max_masks` masks spread evenly over `paths` (ties: white)."""
    if floor != "auto":
        return floor
    n = min(len(paths), max_masks)
    black = sum(looks_floor_black(load_gray(paths[i * len(paths) // n])) for i in range(n))
    return "black" if black * 2 > n else "white"


def load_mask(path: Path, floor: str = "auto") -> np.ndarray:
    """Reads a floor mask as floor white (H x W uint8), inverting a floor-black one."""
    return make_floor_white(load_gray(path), floor)[0]


def load_input_u8(path: Path, fit: str = "crop", floor: str = "auto") -> np.ndarray:
    """Loads a mask file (floor white or black) and preprocesses it to the network's 101x101
    uint8 input."""
    return mask_to_input_u8(load_mask(path, floor), fit=fit)
