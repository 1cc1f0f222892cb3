"""Training, evaluation and int8 export of navcam's floor segmenter (`FloorSegNet`, see
`segnet.py`), from simulator class folders (`DIR/{Left,Straight,Right,Blocked}/NNNN.left.png` +
`NNNN.floor.png`, the layout of `navcam sim dataset`).

    python -m models.train.segment train --data /work/data/train --side 128 --max-minutes 35 \
        --out models/build/segment
    python -m models.train.segment train --data /work/data/train --pseudo /tmp/pseudo \
        --init models/build/segment/segment.pt --side 96 --lr 3e-4 --max-minutes 10 --out models/build/ft
    python -m models.train.segment eval --model models/build/segment/segment_int8.onnx \
        --data /work/data/test
    python -m models.train.segment export --ckpt models/build/segment/segment.pt \
        --data /work/data/train --out models/segment_int8.onnx

Frames are letterboxed exactly as `crate::segment` does (`letterbox.py`); the loss is binary
cross-entropy over the content rectangle only (the grey padding is ignored), at the network's
output stride (the mask box-filtered to the output grid, i.e. a soft target).

Stereo pseudo-labels (`navcam dataset pseudo-label`, `--pseudo DIR`, repeatable): a directory
with a `manifest.jsonl` (or one whose sub-directories have one) lists left images with a label
PNG, 255 floor, 0 not floor, 128 unknown. They are mixed into the batches (`--pseudo-share` of
each) and their unknown pixels are ignored in the loss exactly like the letterbox padding: the
target of an output cell is the floor share of its *known* pixels, weighted by how much of the
cell is known.

Appearance randomisation (the check uses another renderer and real photographs): per sample,
random brightness / contrast / gamma / saturation, hue rotation, per-channel gains (white
balance), Gaussian blur, Gaussian + salt noise, JPEG re-encoding at quality 20..95, and
horizontal flips; plus mild geometry (random crop of 80..100 % of the frame, resized back).
Off by default, for other renderers and real rooms: `--retexture` repaints the surfaces guided
by the mask (the floor's pattern laid through each sample's camera, from `labels.jsonl`),
`--shadows` casts random soft shadows, `--randconv` passes samples through a random convolution
(RandConv) after letterboxing. `--data` is repeatable (e.g. the rig's frames and frames of other
cameras, `navcam sim dataset --camera`); `--data DIR@K` draws DIR's frames K times per epoch
(loaded once; the validation frames are drawn before the repeat, so none is trained on), to give
a small set weight among large ones.

`--teacher CKPT` (repeatable) distils: the target becomes the truth mixed with the teacher's
(or the teachers' ensemble's) floor probability on the same augmented frame (`--teacher-weight`).
`export` with several `--ckpt` writes one ensemble graph (`SegEnsemble`: the mean of the
members' logits), quantised as one model; the product's default segmenter is such a pair.
"""

from __future__ import annotations

import argparse
import json
import math
import re
import time
from pathlib import Path

import cv2
import onnx
import numpy as np
import torch
import torch.nn.functional as F

from . import export as ex
from .letterbox import content_rect, letterbox_mask, letterbox_u8, normalise, prob_to_mask
from .segnet import FloorSegNet, macs
from .standin import CAM_HEIGHT_M, HFOV_DEG, PITCH_DEG, Camera

CLASSES = ("Left", "Straight", "Right", "Blocked")
INPUT_NAME = "rgb"
OUTPUT_NAME = "floor"


def list_samples(root: Path) -> list[tuple[Path, Path]]:
    out = []
    for c in CLASSES:
        d = root / c
        if not d.is_dir():
            continue
        for p in sorted(d.glob("*.left.png")):
            f = p.with_name(p.name.replace(".left.png", ".floor.png"))
            if f.exists():
                out.append((p, f))
    if not out:
        raise SystemExit(f"{root}: no NNNN.left.png + NNNN.floor.png samples in class folders")
    return out


def list_pseudo(root: Path) -> list[tuple[Path, Path]]:
    """(left image, pseudo-label) pairs of a `navcam dataset pseudo-label` output directory, or
    of every sub-directory of `root` that is one; skipped pairs (no label) are left out."""
    manifests = [root / "manifest.jsonl"] if (root / "manifest.jsonl").exists() else sorted(root.glob("*/manifest.jsonl"))
    out = []
    for m in manifests:
        for line in m.read_text().splitlines():
            if not line.strip():
                continue
            r = json.loads(line)
            if r.get("label") and r.get("left"):
                out.append((m.parent / r["left"], m.parent / r["label"]))
    if not out:
        raise SystemExit(f"{root}: no pseudo-labelled pairs (manifest.jsonl with left + label)")
    return out


def load_pseudo(pairs):
    """RGB frames and H x W x 2 masks: channel 0 floor (255 where the label is 255), channel 1
    known (255 where the label is not 128)."""
    rgb, mask = [], []
    for p, f in pairs:
        rgb.append(cv2.cvtColor(cv2.imread(str(p), cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB))
        lab = cv2.imread(str(f), cv2.IMREAD_GRAYSCALE)
        mask.append(np.stack([np.where(lab == 255, 255, 0), np.where(lab == 128, 0, 255)], -1).astype(np.uint8))
    return np.stack(rgb), np.stack(mask)


def data_arg(arg: str) -> tuple[Path, int]:
    """`DIR` or `DIR@K` (K >= 1, the times DIR's frames are drawn per epoch) -> (DIR, K)."""
    path, sep, k = arg.rpartition("@")
    if not sep or "/" in k:
        return Path(arg), 1
    if not k.isdigit() or int(k) < 1:
        raise ValueError(f"--data {arg!r}: the repeat after '@' must be a whole number >= 1")
    return Path(path), int(k)


def subsample(n: int, limit: int | None, seed: int) -> list[int]:
    """Indices of `limit` of `n` items drawn at random (all `n` when `limit` is None or not
    smaller), in order."""
    if limit is None or limit >= n:
        return list(range(n))
    return sorted(int(i) for i in np.random.default_rng(seed).choice(n, limit, replace=False))


def load_all(pairs, limit: int | None = None, seed: int = 0):
    """RGB frames (N x H x W x 3 uint8) and floor masks (N x H x W uint8)."""
    pairs = [pairs[i] for i in subsample(len(pairs), limit, seed)]
    rgb, mask = [], []
    for p, f in pairs:
        rgb.append(cv2.cvtColor(cv2.imread(str(p), cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB))
        mask.append(cv2.imread(str(f), cv2.IMREAD_GRAYSCALE))
    return np.stack(rgb), np.stack(mask)


# ---------------------------------------------------------------- augmentation


def _hsv_jitter(img: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    hsv = cv2.cvtColor(img, cv2.COLOR_RGB2HSV).astype(np.float32)
    hsv[..., 0] = (hsv[..., 0] + rng.uniform(-90, 90)) % 180 if rng.random() < 0.7 else hsv[..., 0]
    hsv[..., 1] = np.clip(hsv[..., 1] * rng.uniform(0.2, 1.6), 0, 255)
    return cv2.cvtColor(hsv.astype(np.uint8), cv2.COLOR_HSV2RGB)


_FLOOR_XY: dict[tuple, np.ndarray] = {}

# A sample's camera: (height m, pitch deg, horizontal field of view deg); None is the rig's.
CameraKey = tuple[float, float, float] | None


def sample_cameras(root: Path, pairs: list[tuple[Path, Path]]) -> list[CameraKey]:
    """The camera each sample was rendered from, read from `root/labels.jsonl` (`navcam sim
    dataset` records it per sample; `--camera` renders from another than the rig's): a
    (height m, pitch deg, horizontal field of view deg) key, or None for the product's rig
    (also where a directory has no labels.jsonl or a record no camera)."""
    cams: dict[str, tuple[float, float, float]] = {}
    lab = root / "labels.jsonl"
    if lab.exists():
        for line in lab.read_text().splitlines():
            if not line.strip():
                continue
            r = json.loads(line)
            c = r.get("camera")
            if c and r.get("left"):
                hfov = math.degrees(2 * math.atan((c["width"] / 2) / c["fx"]))
                key = (round(c["height_m"], 4), round(c["pitch_deg"], 4), round(hfov, 3))
                rig = (CAM_HEIGHT_M, PITCH_DEG, HFOV_DEG)
                cams[r["left"]] = None if all(abs(a - b) < 1e-3 for a, b in zip(key, rig)) else key
    return [cams.get(p.relative_to(root).as_posix()) for p, _ in pairs]


def _floor_xy(w: int, h: int, cam: CameraKey = None) -> np.ndarray:
    """Per pixel of a `w` x `h` frame of the product's rig (`standin.Camera`), or of the camera
    `cam` (`sample_cameras`): the floor point its ray meets (m, forward and left), NaN above
    the horizon. Cached per size and camera."""
    if (w, h, cam) not in _FLOOR_XY:
        if cam is None:
            c = Camera(w, h)
        else:
            height_m, pitch_deg, hfov = cam
            c = Camera(w, h, height_m, pitch_deg, (w / 2) / math.tan(math.radians(hfov / 2)))
        xy = np.stack([c.floor_x, c.floor_y], axis=-1)
        _FLOOR_XY[(w, h, cam)] = np.where(c.sees_floor[..., None], xy, np.nan).astype(np.float32)
    return _FLOOR_XY[(w, h, cam)]


def _pattern(rng: np.random.Generator, n: int = 128) -> np.ndarray:
    """A random procedural texture, n x n x 3 in 0..1: multi-scale value noise, a grating or a
    checkerboard, in one or two random colours."""
    kind = rng.integers(0, 3)
    if kind == 0:
        t = np.zeros((n, n), np.float32)
        for octave in range(int(rng.integers(1, 4))):
            k = int(rng.integers(2, 24)) * (octave + 1)
            t += cv2.resize(rng.random((k, k)).astype(np.float32), (n, n),
                            interpolation=cv2.INTER_CUBIC) / (octave + 1)
        t = (t - t.min()) / (np.ptp(t) + 1e-6)
    elif kind == 1:
        yy, xx = np.mgrid[0:n, 0:n].astype(np.float32)
        a = rng.uniform(0, np.pi)
        t = 0.5 + 0.5 * np.sign(np.sin((np.cos(a) * xx + np.sin(a) * yy) * 2 * np.pi / rng.uniform(4, 40)))
        t = cv2.GaussianBlur(t, (0, 0), rng.uniform(0.3, 2.0))
    else:
        k = int(rng.integers(2, 12))
        t = ((np.arange(n)[:, None] * k // n + np.arange(n)[None, :] * k // n) % 2).astype(np.float32)
    c0, c1 = rng.random(3), rng.random(3)
    return (c0[None, None] * (1 - t[..., None]) + c1[None, None] * t[..., None]).astype(np.float32)


def retexture(img: np.ndarray, mask: np.ndarray, rng: np.random.Generator,
              cam: CameraKey = None) -> np.ndarray:
    """Paints new surfaces on a frame of the product's rig (or of the camera `cam`, see
    `sample_cameras`), guided by its floor mask: the floor
    gets a procedural pattern laid on the floor plane (so it shrinks with distance as a real
    floor's does), the rest (or only the floor) another pattern in image coordinates; each new
    colour is multiplied by the frame's own brightness there, so shadows and shading stay. The
    segmenter then cannot learn the simulator's textures instead of "floor". The patterns are
    procedural only, none of the photographs `altrender.py` textures its test scenes with."""
    h, w = mask.shape[:2]
    floor = (mask if mask.ndim == 2 else mask[..., 0]) >= 128
    lum = img.astype(np.float32).mean(axis=2, keepdims=True) / 255.0
    lum = lum / max(float(lum.mean()), 0.05) * 0.5
    out = img.astype(np.float32) / 255.0
    mix = rng.uniform(0.6, 1.0)
    if rng.random() < 0.8:
        xy = _floor_xy(w, h, cam)
        tex = _pattern(rng)
        scale = rng.uniform(0.3, 3.0)
        a = rng.uniform(0, np.pi)
        ca, sa = np.cos(a), np.sin(a)
        px = np.nan_to_num(ca * xy[..., 0] - sa * xy[..., 1]) / scale
        py = np.nan_to_num(sa * xy[..., 0] + ca * xy[..., 1]) / scale
        n = tex.shape[0]
        col = tex[((py % 1.0) * n).astype(int) % n, ((px % 1.0) * n).astype(int) % n]
        new = col * lum * 1.6
        out = np.where(floor[..., None], mix * new + (1 - mix) * out, out)
    if rng.random() < 0.6:
        tex = cv2.resize(_pattern(rng), (w, h), interpolation=cv2.INTER_LINEAR)
        new = tex * lum * 1.6
        out = np.where(~floor[..., None], mix * new + (1 - mix) * out, out)
    return (np.clip(out, 0, 1) * 255).astype(np.uint8)


def cast_shadows(img: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Darkens one to three random polygons (soft-edged), as cast shadows darken floor and
    walls alike under one strong light; the mask is unchanged. navcam's simulator darkens the
    floor only at obstacles' feet and under tables (contact shadows, `src/sim/render.rs`); real
    rooms and other renderers also have shadows cast by their lights."""
    h, w = img.shape[:2]
    shade = np.ones((h, w), np.float32)
    for _ in range(int(rng.integers(1, 4))):
        c = rng.uniform([0, h * 0.3], [w, h * 1.2])
        k = int(rng.integers(3, 7))
        ang = np.sort(rng.uniform(0, 2 * np.pi, k))
        rad = rng.uniform(0.1, 0.6, k) * w
        pts = np.stack([c[0] + rad * np.cos(ang), c[1] + rad * np.sin(ang) * 0.6], 1)
        poly = np.zeros((h, w), np.float32)
        cv2.fillPoly(poly, [pts.astype(np.int32)], 1.0)
        poly = cv2.GaussianBlur(poly, (0, 0), rng.uniform(0.5, 4.0))
        shade *= 1 - poly * rng.uniform(0.25, 0.65)
    return np.clip(img.astype(np.float32) * shade[..., None], 0, 255).astype(np.uint8)


def augment(img: np.ndarray, mask: np.ndarray, rng: np.random.Generator,
            retex: float = 0.0, shadows: float = 0.0,
            cam: CameraKey = None) -> tuple[np.ndarray, np.ndarray]:
    """One randomised copy of (frame, mask); both stay at the frame's size (the mask may have a
    second, "known" channel). With probability `retex` the surfaces are first repainted
    (`retexture`; simulator frames only: it needs the frame's camera `cam` and a full mask), with
    probability `shadows` shadows are cast (`cast_shadows`)."""
    h, w = mask.shape[:2]
    if retex > 0 and mask.ndim == 2 and rng.random() < retex:
        img = retexture(img, mask, rng, cam)
    if shadows > 0 and rng.random() < shadows:
        img = cast_shadows(img, rng)
    if rng.random() < 0.5:
        img, mask = img[:, ::-1], mask[:, ::-1]
    if rng.random() < 0.5:
        s = rng.uniform(0.8, 1.0)
        cw, ch = int(round(w * s)), int(round(h * s))
        x0, y0 = rng.integers(0, w - cw + 1), rng.integers(0, h - ch + 1)
        img = cv2.resize(np.ascontiguousarray(img[y0 : y0 + ch, x0 : x0 + cw]), (w, h), interpolation=cv2.INTER_LINEAR)
        mask = cv2.resize(np.ascontiguousarray(mask[y0 : y0 + ch, x0 : x0 + cw]), (w, h), interpolation=cv2.INTER_LINEAR)
    img = np.ascontiguousarray(img)
    mask = np.ascontiguousarray(mask)
    if rng.random() < 0.8:
        img = _hsv_jitter(img, rng)
    x = img.astype(np.float32)
    if rng.random() < 0.5:  # white balance
        x *= rng.uniform(0.7, 1.3, 3)[None, None]
    if rng.random() < 0.8:  # contrast / brightness
        m = x.mean()
        x = (x - m) * rng.uniform(0.5, 1.5) + m + rng.uniform(-60, 60)
    if rng.random() < 0.3:  # gamma
        x = 255.0 * (np.clip(x, 0, 255) / 255.0) ** rng.uniform(0.6, 1.6)
    if rng.random() < 0.3:  # vertical illumination gradient / vignetting
        yy = np.linspace(-1, 1, h, dtype=np.float32)[:, None, None]
        x = x * (1 + rng.uniform(-0.3, 0.3) * yy)
    if rng.random() < 0.4:
        x = cv2.GaussianBlur(x, (0, 0), rng.uniform(0.3, 1.8))
    if rng.random() < 0.5:
        x = x + rng.normal(0, rng.uniform(2, 14), x.shape).astype(np.float32)
    img = np.clip(x, 0, 255).astype(np.uint8)
    if rng.random() < 0.6:
        ok, buf = cv2.imencode(".jpg", img[..., ::-1], [cv2.IMWRITE_JPEG_QUALITY, int(rng.integers(20, 96))])
        img = cv2.imdecode(buf, cv2.IMREAD_COLOR)[..., ::-1]
    return np.ascontiguousarray(img), mask


def _masked_stats(t: torch.Tensor, keep: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Per-channel mean and standard deviation of `t` (1 x C x H x W) over the pixels `keep`."""
    n = keep.sum().clamp(min=1)
    m = (t * keep).sum((2, 3), keepdim=True) / n
    return m, (((t - m) * keep) ** 2).sum((2, 3), keepdim=True).div(n).sqrt()


def rand_conv(x: torch.Tensor, p: float, rng: np.random.Generator) -> torch.Tensor:
    """Random convolution (RandConv, Xu et al., ICLR 2021) on a normalised batch: with
    probability `p` a sample's content goes through a random 3 -> 3 convolution (kernel 1, 3, 5
    or 7, weights N(0, 1 / (3 k^2))), rescaled to the sample's own per-channel mean and spread
    and mixed with the original at a random share. Local texture and colour change, shapes
    and edges stay, so the network cannot lean on one renderer's surface statistics. The
    letterbox's grey rows (exactly 0 after `normalise`) are left as they are."""
    out = x.clone()
    for i in range(x.shape[0]):
        if rng.random() >= p:
            continue
        k = int(rng.choice([1, 3, 5, 7]))
        w = torch.from_numpy(rng.normal(0, 1 / np.sqrt(3 * k * k), (3, 3, k, k)).astype(np.float32))
        xi = x[i : i + 1]
        y = F.conv2d(xi, w, padding=k // 2)
        bar = (xi.abs().sum(1, keepdim=True) == 0)
        mx, sx = _masked_stats(xi, ~bar)
        my, sy = _masked_stats(y, ~bar)
        y = (y - my) / (sy + 1e-5) * sx + mx
        a = float(rng.uniform(0.0, 1.0))
        out[i] = torch.where(bar, xi, a * xi + (1 - a) * y)[0]
    return out


def make_batch(rgb, mask, idx, side, grid, rng, aug: bool, retex: float = 0.0,
               shadows: float = 0.0, cams=None):
    xs, ys, vs = [], [], []
    f = side // grid
    for i in idx:
        src_rgb, src_mask = (rgb, mask) if not isinstance(i, tuple) else i[0]
        i = i if not isinstance(i, tuple) else i[1]
        cam = cams[i] if cams is not None and src_rgb is rgb else None
        im, m = (augment(src_rgb[i], src_mask[i], rng, retex, shadows, cam) if aug else (src_rgb[i], src_mask[i]))
        xs.append(letterbox_u8(im, side))
        if m.ndim == 3:  # pseudo-label: floor and known channels; unknown pixels are ignored
            sq, valid = letterbox_mask(np.ascontiguousarray(m[..., 0]), side)
            kn, _ = letterbox_mask(np.ascontiguousarray(m[..., 1]), side)
            known = kn.astype(np.float32) / 255.0 * valid
            kc = known.reshape(grid, f, grid, f).mean((1, 3))
            fc = (sq.astype(np.float32) / 255.0 * valid).reshape(grid, f, grid, f).mean((1, 3))
            ys.append(np.where(kc > 0, fc / np.maximum(kc, 1e-6), 0.0))
            vs.append(kc)
        else:
            sq, valid = letterbox_mask(m, side)
            ys.append(sq.reshape(grid, f, grid, f).mean((1, 3)) / 255.0)
            vs.append(valid.reshape(grid, f, grid, f).mean((1, 3)))
    x = torch.from_numpy(normalise(np.stack(xs)))
    y = torch.from_numpy(np.stack(ys).astype(np.float32))[:, None]
    v = torch.from_numpy(np.stack(vs).astype(np.float32))[:, None]
    return x, y, v


# ---------------------------------------------------------------- scoring


def iou_counts(pred: np.ndarray, truth: np.ndarray) -> tuple[int, int]:
    p, t = pred >= 128, truth >= 128
    return int((p & t).sum()), int((p | t).sum())


def predict_torch(model, rgb, side):
    x = torch.from_numpy(normalise(letterbox_u8(rgb, side)[None]))
    with torch.no_grad():
        return model(x)[0, 0].numpy()


def evaluate_masks(predict, rgb, mask, side) -> dict:
    inter = union = 0
    per = []
    for im, m in zip(rgb, mask):
        prob = predict(im)
        pm = prob_to_mask(prob, m.shape[1], m.shape[0], side)
        i, u = iou_counts(pm, m)
        inter += i
        union += u
        per.append(i / u if u else 1.0)
    return {"iou": inter / max(union, 1), "mean_iou": float(np.mean(per)), "n": len(per)}


# ---------------------------------------------------------------- training


def train(args) -> None:
    torch.set_num_threads(args.threads)
    torch.manual_seed(args.seed)
    rng = np.random.default_rng(args.seed)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.time()
    rgb, mask, cams, reps = [], [], [], []
    for arg in args.data:
        d, k = data_arg(arg)
        pairs = list_samples(d)
        keep = subsample(len(pairs), args.limit, args.seed)
        pairs = [pairs[i] for i in keep]
        r, m = load_all(pairs)
        c = sample_cameras(d, pairs)
        reps += [k] * len(r)
        rgb.append(r)
        mask.append(m)
        cams += c
    rgb, mask = np.concatenate(rgb), np.concatenate(mask)
    n_off = sum(c is not None for c in cams)
    print(f"loaded {len(rgb)} samples from {len(args.data)} dirs in {time.time() - t0:.0f}s "
          f"({n_off} from {len(set(cams) - {None})} cameras other than the rig's)", flush=True)
    pseudo_pairs = [q for d in args.pseudo for q in list_pseudo(Path(d))]
    if pseudo_pairs:
        prgb, pmask = load_pseudo(pseudo_pairs)
        known = float((pmask[..., 1] > 0).mean())
        floor = float((pmask[..., 0] > 0).mean())
        print(f"loaded {len(prgb)} pseudo-labelled frames from {len(args.pseudo)} dirs: "
              f"{known:.3f} of their pixels labelled ({floor:.3f} floor)", flush=True)
    perm = rng.permutation(len(rgb))
    n_val = min(200, len(rgb) // 10)
    val_idx, tr_idx = perm[:n_val], perm[n_val:]
    tr_idx = np.repeat(tr_idx, np.asarray(reps)[tr_idx])
    if len(tr_idx) > len(perm) - n_val:
        print(f"{len(tr_idx)} draws per epoch with the repeats", flush=True)
    model = FloorSegNet(blocks=args.blocks, skip=args.skip, width=args.width)
    if args.init:
        # The network is fully convolutional: weights trained at one input side fine-tune at
        # another.
        model.load_state_dict(torch.load(args.init, map_location="cpu", weights_only=False)["state"])
        print(f"initialised from {args.init}", flush=True)
    grid = args.side // model.out_stride
    print(f"blocks={args.blocks} skip={args.skip} width={args.width} side={args.side} grid={grid} "
          f"MACs={macs(model, args.side) / 1e6:.1f}M params={sum(p.numel() for p in model.parameters())}", flush=True)
    model.sigmoid = False
    teacher = None
    if args.teacher:
        members = [load_ckpt(Path(c))[0] for c in args.teacher]
        teacher = (members[0] if len(members) == 1 else SegEnsemble(members)).eval()
        print(f"distilling from {args.teacher} (weight {args.teacher_weight})", flush=True)
    opt = torch.optim.AdamW(model.parameters(), lr=args.lr, weight_decay=1e-4)
    deadline = t0 + args.max_minutes * 60
    steps_per_epoch = len(tr_idx) // args.batch
    total_steps = args.epochs * steps_per_epoch
    step = 0
    t_start = time.time()
    best = -1.0
    log = []
    for epoch in range(args.epochs):
        model.train()
        order = rng.permutation(tr_idx)
        losses = []
        for b in range(steps_per_epoch):
            frac = max(step / total_steps, (time.time() - t_start) / (deadline - t_start))
            lr = args.lr * 0.5 * (1 + np.cos(np.pi * min(frac, 1.0)))
            for g in opt.param_groups:
                g["lr"] = lr
            idx = list(order[b * args.batch : (b + 1) * args.batch])
            if pseudo_pairs:
                n_p = int(round(args.batch * args.pseudo_share))
                idx = [((rgb, mask), i) for i in idx[: args.batch - n_p]] + [
                    ((prgb, pmask), int(j)) for j in rng.integers(0, len(prgb), n_p)]
            x, y, v = make_batch(rgb, mask, idx, args.side, grid, rng, True, args.retexture,
                                  args.shadows, cams)
            if args.randconv > 0:
                x = rand_conv(x, args.randconv, rng)
            if teacher is not None:  # distillation: the target mixes the truth and the teacher
                with torch.no_grad():
                    y = (1 - args.teacher_weight) * y + args.teacher_weight * teacher(x)
            z = model.logits(x)
            loss = (F.binary_cross_entropy_with_logits(z, y, reduction="none") * v).sum() / v.sum()
            opt.zero_grad()
            loss.backward()
            opt.step()
            losses.append(float(loss.detach()))
            step += 1
            if time.time() > deadline:
                break
        model.eval()
        model.sigmoid = True
        r = evaluate_masks(lambda im: predict_torch(model, im, args.side), rgb[val_idx], mask[val_idx], args.side)
        model.sigmoid = False
        rec = {"epoch": epoch, "steps": step, "loss": float(np.mean(losses)), "val_iou": r["iou"],
               "minutes": (time.time() - t0) / 60}
        log.append(rec)
        print(json.dumps(rec), flush=True)
        if r["iou"] > best:
            best = r["iou"]
            torch.save({"state": model.state_dict(), "cfg": vars(args)}, out / "segment.pt")
        if time.time() > deadline:
            print("time limit reached", flush=True)
            break
    (out / "train_log.json").write_text(json.dumps(log, indent=1))


def load_ckpt(path: Path) -> tuple[FloorSegNet, dict]:
    ck = torch.load(str(path), map_location="cpu", weights_only=False)
    cfg = ck["cfg"]
    model = FloorSegNet(blocks=cfg["blocks"], skip=cfg["skip"], width=cfg["width"], pretrained=False)
    model.load_state_dict(ck["state"])
    model.sigmoid = True
    return model.eval(), cfg


class SegEnsemble(torch.nn.Module):
    """Several segmenters on one input: the floor probability of their mean logit. Exported as
    one ONNX graph (the members side by side), so the product loads it as any segmenter."""

    def __init__(self, members: list[FloorSegNet]) -> None:
        super().__init__()
        self.members = torch.nn.ModuleList(members)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        z = self.members[0].logits(x)
        for m in self.members[1:]:
            z = z + m.logits(x)
        return torch.sigmoid((1.0 / len(self.members)) * z)


def _is_float_node(name: str, wanted: list[str]) -> bool:
    """Whether ONNX node `name` is one of `wanted` (`--float-node`) or its copy in a later
    ensemble member, which torch names with a suffix on the module (`/conv_stem_1/Conv`)."""
    parts = name.split("/")
    if len(parts) >= 2:
        parts[-2] = re.sub(r"_\d+$", "", parts[-2])
    return name in wanted or "/".join(parts) in wanted


def export(args) -> None:
    torch.set_num_threads(args.threads)
    loaded = [load_ckpt(Path(c)) for c in args.ckpt]
    if len({c["side"] for _, c in loaded}) != 1:
        raise SystemExit(f"{args.ckpt}: checkpoints of different input sides")
    model, cfg = loaded[0] if len(loaded) == 1 else (SegEnsemble([m for m, _ in loaded]).eval(), loaded[0][1])
    side = cfg["side"]
    out = Path(args.out)
    flt = out.with_name(out.name.replace("_int8", "_float")) if "_int8" in out.name else out.with_suffix(".float.onnx")
    if args.float_out:
        flt = Path(args.float_out)
    ex.export_float(model, flt, side=side, channels=3, input_name=INPUT_NAME, output_name=OUTPUT_NAME)
    ex.constants_to_initializers(flt)
    pairs = list_samples(Path(args.data))
    rgb, _ = load_all(pairs, args.calib, seed=123)
    rng = np.random.default_rng(5)
    calib = []
    for i, im in enumerate(rgb):
        if i % 2:
            im, _ = augment(im, np.zeros(im.shape[:2], np.uint8), rng)
        calib.append(normalise(letterbox_u8(im, side)))
    calib = np.stack(calib).astype(np.float32)
    g = onnx.load(str(flt))
    exclude = tuple(
        n.name for n in g.graph.node
        if _is_float_node(n.name, args.float_node) or (
            args.depthwise == "float" and n.op_type == "Conv"
            and any(a.name == "group" and a.i > 1 for a in n.attribute))
    )
    ex.quantise(flt, out, calib, input_name=INPUT_NAME, op_types=["Conv", "Clip", "Relu"],
                required=("QLinearConv",), per_channel=args.per_channel, exclude=exclude,
                calibrate=args.calibrate)
    print(json.dumps({"float": str(flt), "int8": str(out), "ops": ex.op_histogram(out),
                      "bytes": out.stat().st_size, "sha256": ex.sha256(out)}))


def run_ort(path: Path, side: int):
    import onnxruntime as ort

    so = ort.SessionOptions()
    so.intra_op_num_threads = 1
    sess = ort.InferenceSession(str(path), so, providers=["CPUExecutionProvider"])
    return lambda im: sess.run(None, {INPUT_NAME: normalise(letterbox_u8(im, side)[None])})[0][0, 0]


def evaluate(args) -> None:
    pairs = list_samples(Path(args.data))
    rgb, mask = load_all(pairs, args.limit, seed=1)
    if args.model.endswith(".pt"):
        torch.set_num_threads(args.threads)
        model, cfg = load_ckpt(Path(args.model))
        side = cfg["side"]
        pred = lambda im: predict_torch(model, im, side)  # noqa: E731
    else:
        import onnx

        m = onnx.load(args.model)
        side = m.graph.input[0].type.tensor_type.shape.dim[2].dim_value
        pred = run_ort(Path(args.model), side)
    r = evaluate_masks(pred, rgb, mask, side)
    r.update({"model": args.model, "data": args.data, "side": side})
    print(json.dumps(r))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="cmd", required=True)
    t = sub.add_parser("train")
    t.add_argument("--data", required=True, action="append",
                   help="class folders of `navcam sim dataset` (repeatable; `--limit` applies to each; "
                        "DIR@K draws DIR's frames K times per epoch)")
    t.add_argument("--out", default="models/build/segment")
    t.add_argument("--side", type=int, default=128)
    t.add_argument("--blocks", type=int, default=5)
    t.add_argument("--skip", type=int, default=3)
    t.add_argument("--width", type=int, default=16)
    t.add_argument("--batch", type=int, default=32)
    t.add_argument("--lr", type=float, default=3e-3)
    t.add_argument("--epochs", type=int, default=12)
    t.add_argument("--max-minutes", type=float, default=35)
    t.add_argument("--limit", type=int, default=None)
    t.add_argument("--seed", type=int, default=0)
    t.add_argument("--init", default=None, help="start from this checkpoint (same blocks/skip/width)")
    t.add_argument("--pseudo", action="append", default=[],
                   help="a `navcam dataset pseudo-label` output directory (or a parent of several); repeatable")
    t.add_argument("--pseudo-share", type=float, default=0.5,
                   help="share of each batch drawn from the pseudo-labelled frames")
    t.add_argument("--threads", type=int, default=1)
    t.add_argument("--retexture", type=float, default=0.0,
                   help="share of training frames whose floor and other surfaces are repainted "
                        "with procedural patterns first (`retexture`); 0 = the stop 24 recipe")
    t.add_argument("--shadows", type=float, default=0.0,
                   help="share of training frames with random cast shadows (`cast_shadows`)")
    t.add_argument("--randconv", type=float, default=0.0,
                   help="share of training samples passed through a random convolution "
                        "(`rand_conv`) before the network")
    t.add_argument("--teacher", action="append", default=[],
                   help="distil: a checkpoint (repeatable: their ensemble) whose floor "
                        "probability is mixed into the target")
    t.add_argument("--teacher-weight", type=float, default=0.5,
                   help="share of the teacher's probability in the target (the rest: the truth)")
    e = sub.add_parser("export")
    e.add_argument("--ckpt", required=True, action="append",
                   help="a trained checkpoint; two or more: one ensemble graph (`SegEnsemble`)")
    e.add_argument("--data", required=True)
    e.add_argument("--out", default="models/segment_int8.onnx")
    e.add_argument("--float-out", default=None)
    e.add_argument("--calib", type=int, default=200)
    e.add_argument("--depthwise", choices=["float", "int8"], default="float",
                   help="float: keep depthwise convs in float (tract runs int8 depthwise convs "
                        "through im2col, several times slower than its float depthwise kernel)")
    e.add_argument("--float-node", action="append", default=[],
                   help="keep this node in float (repeatable), e.g. /head/Conv")
    e.add_argument("--calibrate", choices=["minmax", "percentile", "entropy"], default="minmax")
    e.add_argument("--per-channel", action="store_true",
                   help="per-channel weight scales (default per-tensor: fewer requantisation passes in tract)")
    e.add_argument("--threads", type=int, default=1)
    v = sub.add_parser("eval")
    v.add_argument("--model", required=True)
    v.add_argument("--data", required=True)
    v.add_argument("--limit", type=int, default=None)
    v.add_argument("--threads", type=int, default=1)
    a = ap.parse_args()
    {"train": train, "export": export, "eval": evaluate}[a.cmd](a)


if __name__ == "__main__":
    main()
