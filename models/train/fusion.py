"""Fits navcam's network + geometry fusion (`src/classify/fusion.rs`) and writes `models/fusion.json`.

    python -m models.train.fusion --data /work/data/fit-v1 --navcam target/release/navcam \
        --out models/fusion.json [--check /work/data/test-v2 --check /work/data/test-v3]

For each mask source (`mask`: the ground-truth masks, `seg`: the segmenter's masks of the left
images) it runs `navcam eval --verbose` twice on the labelled class folders `--data` (the
classifier alone: `mask-gt` / `seg`; the geometry alone: `mask-geom` / `seg-geom`), builds the
fifteen features of `fusion.rs` per sample (log network probabilities clamped at 1e-4, the seven
free distances, the geometry label one-hot) and fits a multinomial logistic regression (features
standardised, full-batch Adam, weight decay, fixed seed), folding the standardisation into the
weights it writes. The data must be samples the classifier and segmenter were not trained on
(their probabilities are over-confident on their own training data). `--check DIR` scores the
fitted weights on other class folders (the same arithmetic as the Rust code; `navcam eval
--pipeline mask-fused` gives the product's figure). `--layout L` passes `navcam eval --layout`
on (masks or photographs of another shape than the rig's 4:3 frame; recorded in the JSON).
`--classifier M` / `--segmenter M` fit for other models than navcam's defaults.
"""

from __future__ import annotations

import argparse
import json
import re
import subprocess
from pathlib import Path

import numpy as np
import torch

LABELS = ["Left", "Straight", "Right", "Blocked"]
SOURCES = {"mask": ("mask-gt", "mask-geom"), "seg": ("seg", "seg-geom")}
MIN_PROB = 1e-4
FREE_CAP_M = 2.0


def run_eval(navcam: str, data: Path, pipeline: str, layout: str = "auto",
             models: tuple[str, ...] = ()) -> dict[str, tuple[str, list[float]]]:
    """`navcam eval --verbose` per sample: id -> (predicted label, the numbers it printed).
    `models` are extra `navcam eval` arguments naming the classifier and segmenter."""
    out = subprocess.run(
        [navcam, "eval", "--data", str(data), "--pipeline", pipeline, "--verbose",
         "--layout", layout, *models],
        check=True, capture_output=True, text=True,
    ).stdout
    rows = {}
    for line in out.splitlines():
        parts = line.split("\t")
        if len(parts) != 3:
            continue
        nums = [float(x) for x in re.findall(r"-?\d+(?:\.\d+)?", parts[2].split("=")[-1])]
        rows[parts[0]] = (parts[1], nums)
    if not rows:
        raise SystemExit(f"navcam eval --pipeline {pipeline} on {data} printed no samples")
    return rows


def features(probs: np.ndarray, free: np.ndarray, geom: np.ndarray) -> np.ndarray:
    """The features of `fusion.rs` (`Fusion::features`)."""
    lp = np.log(np.maximum(probs, MIN_PROB))
    return np.hstack([lp, np.clip(free, 0.0, FREE_CAP_M), np.eye(4)[geom]]).astype(np.float32)


def load(navcam: str, data: Path, source: str, layout: str = "auto",
         models: tuple[str, ...] = ()):
    net, geo = SOURCES[source]
    a, b = run_eval(navcam, data, net, layout, models), run_eval(navcam, data, geo, layout, models)
    ids = sorted(a)
    y = np.array([LABELS.index(i.split("/")[0]) for i in ids])
    probs = np.array([a[i][1][:4] for i in ids])
    free = np.array([b[i][1][:7] for i in ids])
    geom = np.array([LABELS.index(b[i][0]) for i in ids])
    return features(probs, free, geom), y, probs.argmax(1), geom


def fit(x: np.ndarray, y: np.ndarray, seed: int, steps: int, wd: float):
    torch.manual_seed(seed)
    xt, yt = torch.tensor(x), torch.tensor(y)
    mu, sd = xt.mean(0), xt.std(0) + 1e-3
    lin = torch.nn.Linear(x.shape[1], 4)
    opt = torch.optim.Adam(lin.parameters(), lr=1e-2, weight_decay=wd)
    for _ in range(steps):
        opt.zero_grad()
        loss = torch.nn.functional.cross_entropy(lin((xt - mu) / sd), yt)
        loss.backward()
        opt.step()
    with torch.no_grad():
        w = lin.weight / sd
        b = lin.bias - (lin.weight * (mu / sd)).sum(1)
    return w.numpy().astype(np.float64), b.numpy().astype(np.float64)


def predict(w: np.ndarray, b: np.ndarray, x: np.ndarray) -> np.ndarray:
    return (x @ w.T + b).argmax(1)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--data", type=Path, required=True)
    ap.add_argument("--navcam", default="target/release/navcam")
    ap.add_argument("--out", type=Path, default=Path("models/fusion.json"))
    ap.add_argument("--check", type=Path, action="append", default=[])
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--steps", type=int, default=3000)
    ap.add_argument("--weight-decay", type=float, default=1e-3)
    ap.add_argument("--layout", default="auto",
                    help="how the masks and photographs lie on the rig's frame "
                    "(navcam eval --layout: auto, frame, crop, squash)")
    ap.add_argument("--classifier", help="the classifier to fit for (navcam eval --model; "
                    "default: navcam's own default)")
    ap.add_argument("--segmenter", help="the segmenter to fit for (navcam eval --segmenter)")
    args = ap.parse_args()
    models = tuple(a for flag, v in (("--model", args.classifier), ("--segmenter", args.segmenter))
                   if v for a in (flag, v))
    out = {
        "about": "navcam's network + geometry fusion (src/classify/fusion.rs), "
        "fitted by models/train/fusion.py",
        "data": str(args.data),
        "seed": args.seed,
        "steps": args.steps,
        "weight_decay": args.weight_decay,
        "layout": args.layout,
    }
    for source in SOURCES:
        x, y, net, geom = load(args.navcam, args.data, source, args.layout, models)
        w, b = fit(x, y, args.seed, args.steps, args.weight_decay)
        fused = predict(w, b, x)
        scores = {
            "n": int(len(y)),
            "network": float((net == y).mean()),
            "geometry": float((geom == y).mean()),
            "fused": float((fused == y).mean()),
        }
        print(f"{source} on {args.data}: {scores}")
        for d in args.check:
            xc, yc, netc, geomc = load(args.navcam, d, source, args.layout, models)
            print(f"  check {d}: network {(netc == yc).mean():.4f}, geometry "
                  f"{(geomc == yc).mean():.4f}, fused {(predict(w, b, xc) == yc).mean():.4f}")
        out[source] = {
            "weights": [[round(v, 6) for v in row] for row in w.tolist()],
            "bias": [round(v, 6) for v in b.tolist()],
            "fit": scores,
        }
    args.out.write_text(json.dumps(out, indent=1) + "\n")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
