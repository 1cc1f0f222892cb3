"""Re-quantises a trained float classifier (`classifier_float.onnx`) to int8 without retraining.

    python -m models.train.requantise --float models/classifier_float.onnx --data DIR \
        --out models/classifier_int8.onnx [--per-channel] [--int8-first-conv]

The int8 layout is a latency choice for tract, not an accuracy one, so it can change while the
trained weights stay: this script rebuilds the int8 model from the float one, with the same
calibration as `classifier.py` (`--calibration` masks of the training split of DIR, the split
and fit of the training run) and prints onnxruntime's int8-vs-float agreement on the
validation split. tract's agreement, the figure that counts for navcam, comes from
`cargo bench --bench classifier -- --int8 OUT --data TEST_DIR`.

Defaults are the product's: **per-tensor** weight scales and the **first convolution in float**.
Measured with `cargo bench --bench classifier` (tract, one thread, 320x240 mask preprocessing
included, this x86 machine at load ~2.3): per-channel, all convs int8 1.60 ms; per-tensor
0.97 ms; per-tensor with the first conv in float 0.86 ms (float model 0.58 ms). Per-channel
scales add a requantisation pass per conv in tract; the first conv's int8 form pays im2col,
zero-point sums and requantisation over its 49x49x8 output for a binary input mask, which its
float form does not need.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
import onnx

from . import datasets, export
from .classifier import load_arrays, metrics, split

FIRST_CONV = "/features/features.0/Conv"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--float", dest="float_path", type=Path, required=True, help="the trained float ONNX classifier")
    ap.add_argument("--data", type=Path, action="append", required=True, help="the training data (class folders or sessions)")
    ap.add_argument("--masks", choices=["floor", "plain"], default="floor")
    ap.add_argument("--out", type=Path, required=True, help="the int8 ONNX model to write")
    ap.add_argument("--val-fraction", type=float, default=0.2)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--calibration", type=int, default=512, help="training masks used to calibrate int8")
    ap.add_argument("--per-channel", action="store_true", help="per-channel weight scales (slower in tract)")
    ap.add_argument("--int8-first-conv", action="store_true", help="quantise the first convolution too (slower in tract on x86)")
    args = ap.parse_args(argv)

    meta = {p.key: p.value for p in onnx.load(str(args.float_path)).metadata_props}
    fit = meta.get("navcam.fit", "crop")
    rep = datasets.LoadReport()
    for d in args.data:
        datasets.load(d, args.masks, rep)
    train_s, val_s = split(rep.samples, args.val_fraction, args.seed)
    if not train_s or not val_s:
        sys.exit(f"need training and validation samples (train {len(train_s)}, val {len(val_s)})")
    rng = np.random.default_rng(args.seed)
    pick = rng.choice(len(train_s), size=min(args.calibration, len(train_s)), replace=False)
    calib, _ = load_arrays([train_s[i] for i in pick], fit)
    exclude = () if args.int8_first_conv else (FIRST_CONV,)
    export.quantise(args.float_path, args.out, calib, per_channel=args.per_channel, exclude=exclude)
    export.set_metadata(args.out, {"navcam.fit": fit})
    x_va, y_va = load_arrays(val_s, fit)
    p_float = export.run_onnxruntime(args.float_path, x_va)
    p_int8 = export.run_onnxruntime(args.out, x_va)
    print(
        json.dumps(
            {
                "int8": str(args.out),
                "sha256": export.sha256(args.out),
                "bytes": args.out.stat().st_size,
                "fit": fit,
                "per_channel": args.per_channel,
                "first_conv": "int8" if args.int8_first_conv else "float",
                "int8_ops": export.op_histogram(args.out),
                "val_accuracy_float": metrics(p_float.argmax(1), y_va)["accuracy"],
                "val_accuracy_int8_onnxruntime": metrics(p_int8.argmax(1), y_va)["accuracy"],
                "int8_vs_float_agreement_onnxruntime": float((p_float.argmax(1) == p_int8.argmax(1)).mean()),
            }
        )
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
