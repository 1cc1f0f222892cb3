"""Writes the Rust tests' fixtures under tests/data/ (dev only; the files are committed):

* `tests/data/classify/preprocess/`: two masks (a 320x240 stand-in mask and a 333x217 grey
  pattern with odd offsets and non-integer ratios) and their 101x101 network inputs as computed
  by `preprocess.py`; the Rust tests check that `navcam::classify::preprocess` gives the same bytes.
* `tests/data/classify/standin/{Left,Straight,Right,Blocked}/`: a few held-out stand-in masks
  (fresh generator seed) for the classify / eval tests, and `expected.json`: onnxruntime's
  probabilities for each mask with the float and int8 stand-in models.
* `tests/data/models/`: the stand-in models (copied from --models) and deliberately bad ones:
  `wrong_input.onnx` (input 1x3x101x101), `wrong_output.onnx` (output 1x1),
  `not_probabilities.onnx` (1x4 output that is not a softmax), `corrupt.onnx` (a truncated model).

    python -m models.train.make_test_data --heldout /tmp/standin/heldout --models /tmp/standin/models
"""

from __future__ import annotations

import argparse
import json
import shutil
from pathlib import Path

import numpy as np
import onnx
from onnx import TensorProto, helper
from PIL import Image

from . import datasets, export
from .preprocess import load_gray, mask_to_input_u8

ROOT = Path(__file__).resolve().parents[2]
DATA = ROOT / "tests" / "data"


def tiny_model(path: Path, in_shape, nodes, out_shape, inits=()) -> None:
    g = helper.make_graph(
        nodes,
        "bad",
        [helper.make_tensor_value_info("mask", TensorProto.FLOAT, in_shape)],
        [helper.make_tensor_value_info("probs", TensorProto.FLOAT, out_shape)],
        initializer=list(inits),
    )
    m = helper.make_model(g, opset_imports=[helper.make_opsetid("", 13)])
    m.ir_version = 8
    onnx.checker.check_model(m)
    onnx.save(m, str(path))


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--heldout", type=Path, required=True, help="stand-in class folders from a fresh seed")
    ap.add_argument("--models", type=Path, required=True, help="folder with classifier_standin_{int8,float,qdq}.onnx")
    ap.add_argument("--calib", type=Path, required=True, help="stand-in training class folders (QDQ fixture calibration)")
    ap.add_argument("--per-class", type=int, default=6)
    args = ap.parse_args()

    # Preprocessing fixture.
    pre = DATA / "classify" / "preprocess"
    pre.mkdir(parents=True, exist_ok=True)
    first = sorted((args.heldout / "Left").glob("*.floor.png"))[0]
    shutil.copy(first, pre / "standin_320x240.png")
    rng = np.random.default_rng(5)
    yy, xx = np.mgrid[0:217, 0:333]
    pattern = ((np.sin(xx / 7.3) + np.cos(yy / 4.1)) * 60 + 128 + rng.integers(-40, 40, size=xx.shape)).clip(0, 255)
    pattern[(xx - 200) ** 2 + (yy - 90) ** 2 < 50**2] = 255
    Image.fromarray(pattern.astype(np.uint8), mode="L").save(pre / "pattern_333x217.png")
    for name in ("standin_320x240", "pattern_333x217"):
        out = mask_to_input_u8(load_gray(pre / f"{name}.png"))
        Image.fromarray(out, mode="L").save(pre / f"{name}.input101.png")
        out = mask_to_input_u8(load_gray(pre / f"{name}.png"), fit="letterbox")
        Image.fromarray(out, mode="L").save(pre / f"{name}.letterbox101.png")

    # Stand-in masks and the expected probabilities.
    std = DATA / "classify" / "standin"
    if std.exists():
        shutil.rmtree(std)
    picked = []
    for label in datasets.LABELS:
        (std / label).mkdir(parents=True)
        for p in sorted((args.heldout / label).glob("*.floor.png"))[: args.per_class]:
            shutil.copy(p, std / label / p.name)
            picked.append((label, p.name))
    models = DATA / "models"
    models.mkdir(parents=True, exist_ok=True)
    for kind in ("int8", "float"):
        shutil.copy(args.models / f"classifier_standin_{kind}.onnx", models / f"classifier_standin_{kind}.onnx")
    # The QDQ twin of the stand-in model: a negative fixture for the int8-kernel check.
    calib = [s.mask for s in datasets.load_class_folders(args.calib).samples[::16]][:256]
    calib_u8 = np.stack([mask_to_input_u8(load_gray(p)) for p in calib])
    export.quantise(models / "classifier_standin_float.onnx", models / "classifier_standin_qdq.onnx", calib_u8, qdq=True)
    masks = np.stack([mask_to_input_u8(load_gray(std / l / n)) for l, n in picked])
    expected = {"labels": list(datasets.LABELS), "samples": []}
    probs = {k: export.run_onnxruntime(models / f"classifier_standin_{k}.onnx", masks) for k in ("float", "int8")}
    for i, (l, n) in enumerate(picked):
        expected["samples"].append(
            {"path": f"{l}/{n}", "label": l, "float": probs["float"][i].round(6).tolist(), "int8": probs["int8"][i].round(6).tolist()}
        )
    (std / "expected.json").write_text(json.dumps(expected, indent=1) + "\n")

    # Bad models.
    tiny_model(
        models / "wrong_input.onnx",
        [1, 3, 101, 101],
        [
            helper.make_node("ReduceMean", ["mask"], ["m"], axes=[1, 2, 3], keepdims=0),
            helper.make_node("Unsqueeze", ["m", "ax"], ["m2"]),
            helper.make_node("Tile", ["m2", "reps"], ["probs"]),
        ],
        [1, 4],
        [helper.make_tensor("reps", TensorProto.INT64, [2], [1, 4]), helper.make_tensor("ax", TensorProto.INT64, [1], [1])],
    )
    tiny_model(models / "wrong_output.onnx", [1, 1, 101, 101], [helper.make_node("ReduceMean", ["mask"], ["probs"], axes=[2, 3], keepdims=0)], [1, 1])
    tiny_model(
        models / "not_probabilities.onnx",
        [1, 1, 101, 101],
        [
            helper.make_node("ReduceMean", ["mask"], ["m"], axes=[2, 3], keepdims=0),
            helper.make_node("Tile", ["m", "reps"], ["t"]),
            helper.make_node("Mul", ["t", "w"], ["probs"]),
        ],
        [1, 4],
        [helper.make_tensor("reps", TensorProto.INT64, [2], [1, 4]), helper.make_tensor("w", TensorProto.FLOAT, [4], [1, 2, 3, 4])],
    )
    whole = (models / "classifier_standin_int8.onnx").read_bytes()
    (models / "corrupt.onnx").write_bytes(whole[: len(whole) // 3])
    print(json.dumps({"masks": len(picked), "fixtures": str(DATA)}))


if __name__ == "__main__":
    main()
