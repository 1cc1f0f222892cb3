"""Trains navcam's direction classifier (thesis table 4.4) on floor masks and exports it for tract.

    python -m models.train.classifier --data DIR [--data DIR2 ...] [--val DIR] \
        --out models/classifier_int8.onnx [--float-out models/classifier_float.onnx]

DIR is a class-folder tree (`navcam sim dataset`, `navcam dataset export`) or a recorded session
(see `datasets.py`). Without `--val` (or DIR/train + DIR/val), 20 % of each class (by group, so
session frames close in time stay together) is held out for validation. Training: the thesis's
Adagrad, batch 128, up to 50 epochs with early stopping on the validation loss (the best epoch's
weights are kept), class-balanced sampling, augmentation (`--aug`, see `augment.py`), fixed seeds.
Then: float ONNX, static int8 QOperator ONNX calibrated on training masks, both checked with
onnxruntime on the validation split, and a JSON report (`--report`, default OUT.json) with the
data counts, metrics, int8-vs-float agreement and sha256 of both files.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import random
import sys
import time
from pathlib import Path

import numpy as np
import torch

from . import augment, datasets, export, loop
from .net import ARCHS, NUM_CLASSES, PanoNavi, macs, params
from .preprocess import FITS, FLOORS, INPUT_SIDE, load_input_u8, vote_floor

LABELS = datasets.LABELS


def split(samples: list[datasets.Sample], val_fraction: float, seed: int):
    """80/20-style split by group (a group never straddles it), stratified: groups are visited in
    a seeded random order and go to validation while no class exceeds `val_fraction` of its
    samples there."""
    rng = random.Random(seed)
    groups: dict[str, list[datasets.Sample]] = {}
    for s in samples:
        groups.setdefault(s.group, []).append(s)
    keys = sorted(groups)
    rng.shuffle(keys)
    total = np.bincount([s.label for s in samples], minlength=NUM_CLASSES)
    target = total * val_fraction
    in_val = np.zeros(NUM_CLASSES)
    train, val = [], []
    for k in keys:
        counts = np.bincount([s.label for s in groups[k]], minlength=NUM_CLASSES)
        if np.all(in_val + counts <= target + 0.5):
            in_val += counts
            val.extend(groups[k])
        else:
            train.extend(groups[k])
    return train, val


def load_arrays(samples: list[datasets.Sample], fit: str = "crop", floor: str = "auto") -> tuple[np.ndarray, np.ndarray]:
    """The samples' network inputs and labels; `floor` says which mask value is the floor
    ("auto": decided once for the set, as `navcam eval --floor auto`)."""
    floor = vote_floor([s.mask for s in samples], floor) if samples else "white"
    x = np.empty((len(samples), INPUT_SIDE, INPUT_SIDE), np.uint8)
    for i, s in enumerate(samples):
        x[i] = load_input_u8(s.mask, fit, floor)
    y = np.array([s.label for s in samples], np.int64)
    return x, y


def metrics(pred: np.ndarray, y: np.ndarray) -> dict:
    conf = np.zeros((NUM_CLASSES, NUM_CLASSES), np.int64)
    for t, p in zip(y, pred):
        conf[t, p] += 1
    recall = {LABELS[c]: (float(conf[c, c] / conf[c].sum()) if conf[c].sum() else None) for c in range(NUM_CLASSES)}
    return {
        "n": int(len(y)),
        "accuracy": float((pred == y).mean()) if len(y) else None,
        "per_class_recall": recall,
        "confusion": conf.tolist(),
    }


@torch.no_grad()
def predict(model: PanoNavi, x_u8: np.ndarray, batch: int = 512) -> tuple[np.ndarray, float, np.ndarray]:
    """(predicted classes, mean NLL placeholder-free logits, probabilities) on uint8 masks."""
    model.eval()
    probs = []
    for i in range(0, len(x_u8), batch):
        xb = torch.from_numpy(x_u8[i : i + batch]).float().div_(255.0)[:, None]
        probs.append(torch.softmax(model.logits(xb), 1))
    p = torch.cat(probs).numpy() if probs else np.zeros((0, NUM_CLASSES), np.float32)
    return p.argmax(1), 0.0, p


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", type=Path, action="append", required=True, help="class folders or a session (repeatable)")
    ap.add_argument("--val", type=Path, action="append", help="held-out validation data (default: a 20 %% split)")
    ap.add_argument("--masks", choices=["floor", "plain"], default="floor", help="class folders: *.floor.png masks, or plain images as masks")
    ap.add_argument(
        "--floor",
        choices=FLOORS,
        default="auto",
        help="which mask value is the floor: white (navcam's), black (the thesis's) or auto (decided per data set: a mask whose top tenth is whiter than its bottom tenth is floor black)",
    )
    ap.add_argument("--out", type=Path, required=True, help="the int8 ONNX model to write")
    ap.add_argument("--float-out", type=Path, help="the float ONNX model (default: OUT with _float)")
    ap.add_argument("--report", type=Path, help="JSON report (default: OUT with .json)")
    ap.add_argument("--aug", choices=sorted(augment.PRESETS), default="mild", help="augmentation preset (default mild; see augment.py)")
    ap.add_argument("--rotation", type=float, help="override: max rotation, degrees")
    ap.add_argument("--width-shift", type=float, help="override: max width shift, fraction")
    ap.add_argument("--height-shift", type=float, help="override: max height shift, fraction")
    ap.add_argument("--shear", type=float, help="override: max shear angle, degrees (Keras semantics)")
    ap.add_argument("--no-flip", action="store_true", help="no label-aware horizontal flip")
    ap.add_argument("--balance", choices=["sampler", "undersample", "none"], default="sampler")
    ap.add_argument("--val-fraction", type=float, default=0.2)
    ap.add_argument("--epochs", type=int, default=50)
    ap.add_argument("--batch", type=int, default=128)
    ap.add_argument("--lr", type=float, default=0.01, help="Adagrad learning rate")
    ap.add_argument("--dropout", type=float, default=0.5)
    ap.add_argument("--channels", type=int, default=32, help="filters per conv layer (the thesis's 32)")
    ap.add_argument(
        "--arch",
        choices=sorted(ARCHS),
        default="t44",
        help="t44: table 4.4; s2 / s22: stride-2 convs replace conv + pool in block 1 / blocks 1-2 (see net.py)",
    )
    ap.add_argument(
        "--fit",
        choices=FITS,
        default="crop",
        help="how the frame becomes the square input: centred square crop, or the whole frame letterboxed (navcam's [classifier] fit)",
    )
    ap.add_argument("--patience", type=int, default=8, help="early stopping: epochs without a better validation loss")
    ap.add_argument("--max-minutes", type=float, help="stop training (keeping the best epoch) before this much time has passed")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--calibration", type=int, default=512, help="training masks used to calibrate int8")
    ap.add_argument(
        "--reduce-range",
        action="store_true",
        help="7-bit weights: only for onnxruntime on x86 without VNNI, whose 8-bit kernels saturate (tract does not need it)",
    )
    ap.add_argument(
        "--float-first-conv",
        action="store_true",
        help="keep the first conv (+ its pool, where the arch has one) in float: skips im2col, zero-point sums and requantisation of its large output (faster in tract on x86)",
    )
    ap.add_argument(
        "--per-tensor",
        action="store_true",
        help="one weight scale per tensor instead of per channel: fewer requantisation passes in tract (the product model's; see requantise.py)",
    )
    ap.add_argument(
        "--free-weight",
        type=float,
        default=0.0,
        help="weight of an auxiliary training-only loss: a second head regresses the seven free distances "
        "(labels.jsonl's f, metres, capped at 2) from the hidden layer (smooth L1); 0 = off. Samples without f add nothing",
    )
    ap.add_argument("--threads", type=int, default=2)
    args = ap.parse_args(argv)

    t0 = time.time()
    torch.manual_seed(args.seed)
    np.random.seed(args.seed)
    random.seed(args.seed)
    torch.set_num_threads(args.threads)
    torch.use_deterministic_algorithms(True)
    float_out = args.float_out or args.out.with_name(args.out.stem.replace("_int8", "") + "_float.onnx")
    report_path = args.report or args.out.with_suffix(".json")

    rep = datasets.LoadReport()
    for d in args.data:
        if (d / "train").is_dir() and (d / "val").is_dir() and not args.val:
            datasets.load(d / "train", args.masks, rep)
            args.val = [d / "val"]
        else:
            datasets.load(d, args.masks, rep)
    if args.val:
        vrep = datasets.LoadReport()
        for d in args.val:
            datasets.load(d, args.masks, vrep)
        train_s, val_s = rep.samples, vrep.samples
        skipped = {**rep.skipped, **{f"val: {k}": v for k, v in vrep.skipped.items()}}
    else:
        train_s, val_s = split(rep.samples, args.val_fraction, args.seed)
        skipped = rep.skipped
    if not train_s or not val_s:
        sys.exit(f"need training and validation samples (train {len(train_s)}, val {len(val_s)}); skipped: {skipped}")
    print(f"samples: train {len(train_s)}, val {len(val_s)}; skipped {skipped}", flush=True)
    x_tr, y_tr = load_arrays(train_s, args.fit, args.floor)
    x_va, y_va = load_arrays(val_s, args.fit, args.floor)
    counts = {
        "train": {LABELS[c]: int((y_tr == c).sum()) for c in range(NUM_CLASSES)},
        "val": {LABELS[c]: int((y_va == c).sum()) for c in range(NUM_CLASSES)},
    }
    print(f"class counts {counts} (loaded in {time.time() - t0:.0f} s)", flush=True)

    cfg = augment.PRESETS[args.aug]
    overrides = {
        "rotation_deg": args.rotation,
        "width_shift": args.width_shift,
        "height_shift": args.height_shift,
        "shear_deg": args.shear,
    }
    cfg = dataclasses.replace(cfg, **{k: v for k, v in overrides.items() if v is not None})
    if args.no_flip:
        cfg = dataclasses.replace(cfg, flip=False)
    print(f"augmentation {cfg}", flush=True)

    model = PanoNavi(dropout=args.dropout, softmax=False, channels=args.channels, arch=args.arch)
    if args.free_weight > 0:
        model.with_free_head()
    print(f"architecture {args.arch}, {args.channels} channels: {macs(model):,} multiply-adds, {params(model):,} parameters", flush=True)
    gen = torch.Generator().manual_seed(args.seed)
    np_gen = np.random.default_rng(args.seed)
    xt = torch.from_numpy(x_tr)
    xv = torch.from_numpy(x_va).float().div_(255.0)[:, None]

    # Free distances for the auxiliary head: NaN where a sample has none (masked out).
    nan7 = (float("nan"),) * 7
    f_tr = torch.tensor([s.free or nan7 for s in train_s] if args.free_weight > 0 else [], dtype=torch.float32)
    batch_free: list[torch.Tensor] = []
    cfg_noflip = dataclasses.replace(cfg, flip=False)

    def make_batch(idx, yb):
        xb = xt[idx].float().div_(255.0)[:, None]
        if args.free_weight <= 0:
            return augment.augment(xb, yb, cfg, gen)
        # The flip done here, so the free distances can follow it (mirrored: heading order
        # reversed, Left and Right swapped); the rest of the augmentation after it.
        fb = f_tr[idx].clamp(max=2.0)
        if cfg.flip:
            flip = torch.rand(len(idx), generator=gen) < 0.5
            xb = torch.where(flip[:, None, None, None], xb.flip(-1), xb)
            yb = torch.where(flip, augment.mirror_labels(yb), yb)
            fb = torch.where(flip[:, None], fb.flip(-1), fb)
        batch_free[:] = [fb]
        return augment.augment(xb, yb, cfg_noflip, gen)

    def free_loss() -> torch.Tensor:
        pred, target = model.last_free, batch_free[0]
        ok = ~torch.isnan(target[:, 0])
        if not bool(ok.any()):
            return pred.sum() * 0.0
        return args.free_weight * torch.nn.functional.smooth_l1_loss(pred[ok], target[ok], beta=0.1)

    best_epoch, stopped, history = loop.fit(
        model,
        model.logits,
        y_tr,
        lambda j: xv[j : j + 512],
        y_va,
        args,
        np_gen,
        make_batch,
        val_step=512,
        extra_loss=free_loss if args.free_weight > 0 else None,
    )
    pred, _, _ = predict(model, x_va)
    torch_metrics = metrics(pred, y_va)
    print(f"best epoch {best_epoch}: validation {json.dumps(torch_metrics)}", flush=True)

    model.softmax = True
    export.export_float(model, float_out)
    calib = x_tr[np_gen.choice(len(x_tr), size=min(args.calibration, len(x_tr)), replace=False)]
    first_block = ("/features/features.0/Conv", "/features/features.1/MaxPool") if ARCHS[args.arch][0] else ("/features/features.0/Conv",)
    exclude = first_block if args.float_first_conv else ()
    export.quantise(float_out, args.out, calib, per_channel=not args.per_tensor, reduce_range=args.reduce_range, exclude=exclude)
    for path in (float_out, args.out):
        export.set_metadata(path, {"navcam.fit": args.fit})
    p_float = export.run_onnxruntime(float_out, x_va)
    p_int8 = export.run_onnxruntime(args.out, x_va)
    agree = float((p_float.argmax(1) == p_int8.argmax(1)).mean())
    report = {
        "model": str(args.out),
        "float_model": str(float_out),
        "sha256": {"int8": export.sha256(args.out), "float": export.sha256(float_out)},
        "bytes": {"int8": args.out.stat().st_size, "float": float_out.stat().st_size},
        "int8_ops": export.op_histogram(args.out),
        "data": [str(d) for d in args.data],
        "val_data": [str(d) for d in args.val] if args.val else f"{args.val_fraction} split by group",
        "counts": counts,
        "skipped": skipped,
        "args": {k: (str(v) if isinstance(v, Path) else v) for k, v in vars(args).items() if k not in ("data", "val")},
        "architecture": {"arch": args.arch, "channels": args.channels, "fit": args.fit, "macs": macs(model), "params": params(model)},
        "augmentation": dataclasses.asdict(cfg),
        "best_epoch": best_epoch,
        "stopped_by": stopped,
        "history": history,
        "val_torch": torch_metrics,
        "val_onnx_float": metrics(p_float.argmax(1), y_va),
        "val_onnx_int8": metrics(p_int8.argmax(1), y_va),
        # onnxruntime's figure; on x86 without VNNI its u8 x s8 kernels saturate, so tract's
        # agreement (cargo bench --bench classifier) is the one that counts for navcam.
        "int8_vs_float_agreement_onnxruntime": agree,
        "seconds": round(time.time() - t0),
    }
    report_path.write_text(json.dumps(report, indent=1) + "\n")
    print(
        json.dumps(
            {
                "val_accuracy_float": report["val_onnx_float"]["accuracy"],
                "val_accuracy_int8_onnxruntime": report["val_onnx_int8"]["accuracy"],
                "int8_vs_float_agreement_onnxruntime": agree,
                "int8": str(args.out),
                "float": str(float_out),
                "report": str(report_path),
            }
        )
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
