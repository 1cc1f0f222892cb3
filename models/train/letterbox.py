"""The segmenter's input and output geometry, bit-for-bit identical to `crate::segment` in Rust
(a test there checks a committed fixture made by this module, `python -m
models.train.make_seg_fixtures`).

**Letterbox** (frame -> square network input of side S): the whole frame is kept, aspect ratio
and all, and padded to a square, so the mask covers the whole image.

* content size: the longer side becomes S, the shorter `max(1, (short * S + long // 2) // long)`
  (320x240 -> 160x120 at S = 160, 128x96 at S = 128);
* content origin: `((S - cw) // 2, (S - ch) // 2)` (centred: 20 rows of padding above and below
  a 320x240 frame at S = 160);
* the frame is box-filtered into the content rectangle with `crate::image::resample_region_rgb`
  (an integer area average, `preprocess.resample_region_gray` per channel here);
* the padding is grey 127, which the normalisation maps to exactly 0;
* normalisation `(v - 127) / 128` per channel (EfficientNet-Lite's), float32, NCHW.

**Output mapping** (probability grid G x G at stride S / G -> mask at the frame's size W x H):
frame pixel (x, y) has its centre at square coordinates `sx = x0 + (x + 0.5) * cw / W`,
`sy = y0 + (y + 0.5) * ch / H`; the grid is sampled bilinearly at `gx = sx * G / S - 0.5`,
`gy = sy * G / S - 0.5` with edge clamping (the half-pixel convention of ONNX Resize and
PyTorch's `align_corners=False`), and the pixel is floor when the probability is >= the
threshold (0.5). The column and row tables (index of the left/top neighbour, weight of the
right/bottom one) are computed in float64 and stored as float32, as Rust does.
"""

from __future__ import annotations

import numpy as np

from .preprocess import resample_region_gray

PAD_VALUE = 127
MEAN = 127.0
STD = 128.0


def content_rect(width: int, height: int, side: int) -> tuple[int, int, int, int]:
    """(x0, y0, cw, ch): where a width x height frame lands inside the side x side square."""
    if width <= 0 or height <= 0:
        raise ValueError(f"empty frame {width}x{height}")
    if width >= height:
        cw, ch = side, max(1, (height * side + width // 2) // width)
    else:
        cw, ch = max(1, (width * side + height // 2) // height), side
    return (side - cw) // 2, (side - ch) // 2, cw, ch


def resample_rgb(src: np.ndarray, dw: int, dh: int) -> np.ndarray:
    """Box-filtered resize of a whole H x W x 3 uint8 image (`crate::image::resize_rgb`)."""
    h, w, _ = src.shape
    return np.stack([resample_region_gray(np.ascontiguousarray(src[..., c]), (0, 0, w, h), dw, dh) for c in range(3)], -1)


def letterbox_u8(rgb: np.ndarray, side: int) -> np.ndarray:
    """The side x side x 3 uint8 letterboxed square of an H x W x 3 uint8 frame."""
    h, w, _ = rgb.shape
    x0, y0, cw, ch = content_rect(w, h, side)
    out = np.full((side, side, 3), PAD_VALUE, np.uint8)
    out[y0 : y0 + ch, x0 : x0 + cw] = resample_rgb(rgb, cw, ch)
    return out


def letterbox_mask(mask: np.ndarray, side: int) -> tuple[np.ndarray, np.ndarray]:
    """A uint8 mask (H x W) letterboxed like the frame: (square mask, valid), where `valid` is
    1 inside the content rectangle and 0 on the padding."""
    h, w = mask.shape
    x0, y0, cw, ch = content_rect(w, h, side)
    out = np.zeros((side, side), np.uint8)
    valid = np.zeros((side, side), np.uint8)
    out[y0 : y0 + ch, x0 : x0 + cw] = resample_region_gray(mask, (0, 0, w, h), cw, ch)
    valid[y0 : y0 + ch, x0 : x0 + cw] = 1
    return out, valid


def normalise(square_u8: np.ndarray) -> np.ndarray:
    """(N x) S x S x 3 uint8 -> (N x) 3 x S x S float32, (v - 127) / 128."""
    x = (square_u8.astype(np.float32) - MEAN) / STD
    return np.ascontiguousarray(np.moveaxis(x, -1, -3))


def axis_table(n_out: int, origin: int, extent: int, side: int, grid: int) -> tuple[np.ndarray, np.ndarray]:
    """For each of `n_out` frame pixels along one axis: (index of the lower grid neighbour,
    weight of the upper one), with edge clamping."""
    i = np.arange(n_out, dtype=np.float64)
    s = origin + (i + 0.5) * extent / n_out
    g = s * grid / side - 0.5
    g = np.clip(g, 0.0, grid - 1.0)
    lo = np.minimum(np.floor(g).astype(np.int64), grid - 2) if grid > 1 else np.zeros(n_out, np.int64)
    frac = (g - lo).astype(np.float32) if grid > 1 else np.zeros(n_out, np.float32)
    return lo, frac


def upsample_prob(prob: np.ndarray, width: int, height: int, side: int) -> np.ndarray:
    """The G x G probability grid sampled at every pixel of a width x height frame (float32),
    as `crate::segment` does."""
    grid = prob.shape[0]
    x0, y0, cw, ch = content_rect(width, height, side)
    xi, xf = axis_table(width, x0, cw, side, grid)
    yi, yf = axis_table(height, y0, ch, side, grid)
    p = prob.astype(np.float32)
    xi1 = np.minimum(xi + 1, grid - 1)
    yi1 = np.minimum(yi + 1, grid - 1)
    # Rows first (as Rust does): interpolate along x within rows yi and yi + 1, then along y.
    top = p[yi][:, xi] * (1 - xf)[None] + p[yi][:, xi1] * xf[None]
    bot = p[yi1][:, xi] * (1 - xf)[None] + p[yi1][:, xi1] * xf[None]
    return (top * (1 - yf)[:, None] + bot * yf[:, None]).astype(np.float32)


def prob_to_mask(prob: np.ndarray, width: int, height: int, side: int, threshold: float = 0.5) -> np.ndarray:
    """The uint8 mask (255 floor, 0 other) at the frame's size."""
    return np.where(upsample_prob(prob, width, height, side) >= threshold, 255, 0).astype(np.uint8)
