"""Dev-only comparison for `cargo bench --bench classifier`: the same models in onnxruntime
(CPU, one thread), latency per single-mask run and int8-vs-float label agreement on class folders.
navcam runs tract, not onnxruntime; this only puts tract's numbers in context.

    python -m models.train.bench_onnxruntime --int8 M --float M --data DIR [--iters N]
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from . import datasets
from .export import INPUT_NAME, run_onnxruntime
from .preprocess import load_input_u8


def latency(path: Path, x: np.ndarray, iters: int) -> dict:
    import onnxruntime as ort

    so = ort.SessionOptions()
    so.intra_op_num_threads = 1
    so.inter_op_num_threads = 1
    so.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
    sess = ort.InferenceSession(str(path), so, providers=["CPUExecutionProvider"])
    feed = {INPUT_NAME: x}
    for _ in range(iters // 10 + 5):
        sess.run(None, feed)
    t = []
    for _ in range(iters):
        t0 = time.perf_counter()
        sess.run(None, feed)
        t.append((time.perf_counter() - t0) * 1e3)
    t = np.array(t)
    return {"median_ms": float(np.median(t)), "p99_ms": float(np.percentile(t, 99)), "mean_ms": float(t.mean())}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--int8", type=Path, required=True)
    ap.add_argument("--float", type=Path, required=True)
    ap.add_argument("--data", type=Path, required=True)
    ap.add_argument("--iters", type=int, default=1000)
    args = ap.parse_args()
    samples = datasets.load_class_folders(args.data).samples
    masks = np.stack([load_input_u8(s.mask) for s in samples])
    y = np.array([s.label for s in samples])
    x = (masks[0].astype(np.float32) / 255.0)[None, None]
    res = {"int8": latency(args.int8, x, args.iters), "float": latency(args.float, x, args.iters)}
    p8 = run_onnxruntime(args.int8, masks).argmax(1)
    pf = run_onnxruntime(args.float, masks).argmax(1)
    res.update(
        {
            "n": int(len(y)),
            "agreement": float((p8 == pf).mean()),
            "accuracy_int8": float((p8 == y).mean()),
            "accuracy_float": float((pf == y).mean()),
            "note": "onnxruntime CPU, 1 thread, network only (preprocessing excluded)",
        }
    )
    print(json.dumps(res))


if __name__ == "__main__":
    main()
