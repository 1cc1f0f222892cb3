"""Export of a trained classifier to ONNX (float) and to a static int8 ONNX for tract.

* Float: `torch.onnx.export` (TorchScript exporter, opset 13), fixed input `mask` 1x1x101x101
  float32, output `probs` 1x4 (softmax).
* int8: onnxruntime's `quantize_static` in **QOperator** format (QLinearConv, QLinearMatMul with
  uint8 activations and int8 per-channel weights), calibrated on real training masks. Only Conv,
  MatMul and MaxPool are quantised: BatchNormalization, PRelu, Add and Softmax have no standard
  QLinear form (onnxruntime would emit com.microsoft QLinearAdd / QLinearSoftmax / QLinearLeakyRelu,
  which tract rejects), so they run in float between DequantizeLinear / QuantizeLinear. QDQ format
  is not used: tract runs QDQ graphs in float.

`check_standard_ops` refuses a model with any op outside the default ONNX domain.
"""

from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np
import onnx
import torch

OPSET = 13
INPUT_NAME = "mask"
OUTPUT_NAME = "probs"
QUANTISED_OPS = ["Conv", "MatMul", "MaxPool"]


def export_float(
    model: torch.nn.Module,
    path: Path,
    side: int = 101,
    channels: int = 1,
    input_name: str = INPUT_NAME,
    output_name: str = OUTPUT_NAME,
) -> None:
    """Float ONNX with the fixed input `input_name` (1 x channels x side x side)."""
    model = model.eval()
    dummy = torch.zeros(1, channels, side, side)
    path.parent.mkdir(parents=True, exist_ok=True)
    torch.onnx.export(
        model,
        (dummy,),
        str(path),
        input_names=[input_name],
        output_names=[output_name],
        opset_version=OPSET,
        dynamo=False,
        do_constant_folding=True,
    )
    m = onnx.load(str(path))
    onnx.checker.check_model(m)
    check_standard_ops(m, path)


def set_metadata(path: Path, props: dict[str, str]) -> None:
    """Sets ONNX `metadata_props` entries of the model at `path` (navcam reads `navcam.fit`, the
    preprocessing the model was trained with: `crop` or `letterbox`)."""
    m = onnx.load(str(path))
    keep = [p for p in m.metadata_props if p.key not in props]
    del m.metadata_props[:]
    m.metadata_props.extend(keep)
    for k, v in props.items():
        e = m.metadata_props.add()
        e.key, e.value = k, v
    onnx.save(m, str(path))


def constants_to_initializers(path: Path) -> None:
    """Rewrites `path` with every `Constant` node turned into an initializer, and every
    `Identity` of an initializer (the TorchScript exporter's way of sharing equal folded conv
    biases) into a copy of it: onnxruntime's quantiser needs each Conv's bias and each Clip's
    bounds as initializers of their own. The function computed is unchanged."""
    from onnx import numpy_helper

    m = onnx.load(str(path))
    inits = {i.name: i for i in m.graph.initializer}
    keep = []
    for n in m.graph.node:
        if n.op_type == "Constant" and len(n.attribute) == 1 and n.attribute[0].name == "value":
            t = onnx.TensorProto()
            t.CopyFrom(n.attribute[0].t)
            t.name = n.output[0]
            m.graph.initializer.append(t)
            inits[t.name] = t
        elif n.op_type == "Identity" and n.input[0] in inits:
            t = numpy_helper.from_array(numpy_helper.to_array(inits[n.input[0]]), n.output[0])
            m.graph.initializer.append(t)
            inits[t.name] = t
        else:
            keep.append(n)
    del m.graph.node[:]
    m.graph.node.extend(keep)
    used = {i for n in m.graph.node for i in n.input} | {o.name for o in m.graph.output}
    unused = [i for i in m.graph.initializer if i.name not in used]
    for i in unused:
        m.graph.initializer.remove(i)
    onnx.checker.check_model(m)
    onnx.save(m, str(path))


def check_standard_ops(m: onnx.ModelProto, path: Path) -> None:
    foreign = sorted({f"{n.domain}:{n.op_type}" for n in m.graph.node if n.domain not in ("", "ai.onnx")})
    if foreign:
        raise RuntimeError(f"{path}: non-standard ONNX ops {foreign} (tract cannot run them)")
    foreign_sets = [o.domain for o in m.opset_import if o.domain not in ("", "ai.onnx")]
    if foreign_sets:
        raise RuntimeError(f"{path}: imports non-standard opsets {foreign_sets}")


def op_histogram(path: Path) -> dict[str, int]:
    m = onnx.load(str(path))
    hist: dict[str, int] = {}
    for n in m.graph.node:
        hist[n.op_type] = hist.get(n.op_type, 0) + 1
    return hist


class _Reader:
    """onnxruntime CalibrationDataReader over preprocessed uint8 masks (N x 101 x 101, fed as
    v / 255), or over ready network inputs (float32, N x C x H x W, fed one at a time)."""

    def __init__(self, masks_u8: np.ndarray, input_name: str = INPUT_NAME) -> None:
        self.masks = masks_u8
        self.input_name = input_name
        self.i = 0

    def get_next(self):
        if self.i >= len(self.masks):
            return None
        m = self.masks[self.i]
        x = m[None].astype(np.float32) if m.dtype == np.float32 else (m.astype(np.float32) / 255.0)[None, None]
        self.i += 1
        return {self.input_name: x}

    def rewind(self) -> None:
        self.i = 0


def quantise(
    float_path: Path, int8_path: Path, calibration_u8: np.ndarray, per_channel: bool = True, qdq: bool = False,
    reduce_range: bool = False,
    exclude: tuple[str, ...] = (),
    input_name: str = INPUT_NAME,
    op_types: list[str] | None = None,
    required: tuple[str, ...] = ("QLinearConv", "QLinearMatMul"),
    calibrate: str = "minmax",
) -> None:
    """Static int8 quantisation. `calibration_u8` holds uint8 masks (the classifier) or float32
    network inputs (N x C x H x W). `op_types` are the ops to quantise (default
    `QUANTISED_OPS`); `required` the QLinear ops the result must contain; `calibrate` the
    activation range estimate (minmax, percentile, entropy). `qdq=True` writes QDQ
    format instead, only as a negative test fixture (tract loads it but computes in float)."""
    from onnxruntime.quantization import CalibrationMethod, QuantFormat, QuantType, quantize_static
    from onnxruntime.quantization.shape_inference import quant_pre_process

    pre = int8_path.with_suffix(".pre.onnx")
    # No graph optimisation: onnxruntime would fuse MatMul + Add into Gemm (quantised to QGemm).
    quant_pre_process(str(float_path), str(pre), skip_optimization=True, skip_symbolic_shape=True)
    try:
        quantize_static(
            str(pre),
            str(int8_path),
            _Reader(calibration_u8, input_name),
            quant_format=QuantFormat.QDQ if qdq else QuantFormat.QOperator,
            op_types_to_quantize=op_types or QUANTISED_OPS,
            per_channel=per_channel,
            reduce_range=reduce_range,
            nodes_to_exclude=list(exclude),
            activation_type=QuantType.QUInt8,
            weight_type=QuantType.QInt8,
            calibrate_method={"minmax": CalibrationMethod.MinMax, "percentile": CalibrationMethod.Percentile,
                              "entropy": CalibrationMethod.Entropy}[calibrate],
        )
    finally:
        pre.unlink(missing_ok=True)
    m = onnx.load(str(int8_path))
    # The quantiser declares opsets of every domain it knows (com.microsoft, ...) whether used
    # or not; keep only the domains the nodes use.
    used = {n.domain for n in m.graph.node} | {""}
    keep = [o for o in m.opset_import if o.domain in used or o.domain == "ai.onnx"]
    del m.opset_import[:]
    m.opset_import.extend(keep)
    onnx.save(m, str(int8_path))
    onnx.checker.check_model(m)
    check_standard_ops(m, int8_path)
    hist = op_histogram(int8_path)
    for op in () if qdq else required:
        if hist.get(op, 0) == 0:
            raise RuntimeError(f"{int8_path}: quantisation produced no {op} (ops: {hist})")


def run_onnxruntime(path: Path, masks_u8: np.ndarray, threads: int = 1) -> np.ndarray:
    """Probabilities (N x 4) from onnxruntime, one mask at a time (the robot's batch size)."""
    import onnxruntime as ort

    so = ort.SessionOptions()
    so.intra_op_num_threads = threads
    so.inter_op_num_threads = 1
    sess = ort.InferenceSession(str(path), so, providers=["CPUExecutionProvider"])
    out = np.empty((len(masks_u8), 4), np.float32)
    for i, m in enumerate(masks_u8):
        out[i] = sess.run(None, {INPUT_NAME: (m.astype(np.float32) / 255.0)[None, None]})[0][0]
    return out


def sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()
