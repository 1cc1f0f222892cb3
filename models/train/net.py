"""The direction classifier of the thesis's table 4.4 (PanoNavi-style), for 1x101x101 floor masks,
and cheaper variants of it for the latency study.

    101x101x1 -> [conv 4x4 (32) -> maxpool 2 -> BN -> PReLU] x 4 -> 3x3x32 = 288
              -> FC 288->200 -> dropout -> PReLU -> FC 200->4 -> softmax

The four outputs are Left, Straight, Right, Blocked (`crate::nav::Label::ALL`). The thesis had
three classes and RGB-coded masks (101x101x3); navcam's masks are one channel (0..1, 1 = floor).

Architectures (`arch`), all with the same head (FC 200, dropout, PReLU, FC 4, softmax) and the
same block structure (conv 4x4 -> [maxpool 2] -> BN -> PReLU, four blocks):

* `t44`: table 4.4 exactly: every block is conv 4x4 (stride 1, valid) + max-pool 2;
  101 -> 98 -> 49 -> 46 -> 23 -> 20 -> 10 -> 7 -> 3.
* `s2`: **deviates from table 4.4**: block 1's conv + max-pool 2 becomes one conv 4x4 with
  stride 2 (101 -> 49, the size table 4.4 has after its first pool); blocks 2-4 as `t44`.
  The first conv computes a quarter of the outputs.
* `s22`: **deviates from table 4.4**: blocks 1 and 2 are stride-2 convs without pool
  (101 -> 49 -> 23), blocks 3-4 as `t44` (-> 20 -> 10 -> 7 -> 3).
* `s22c`: `s22` without block 4's max-pool (-> 7): the head sees a 7x7 map instead of 3x3,
  so where the floor ends (the row that tells an obstacle's distance) survives to the FC layer.

`channels` is the number of filters of every conv (the thesis's 32; 16 and 8 are the study's
cheaper widths).

The fully connected layers are written as MatMul + Add rather than `nn.Linear`: exported as Gemm,
onnxruntime's quantiser turns them into QGemm (a com.microsoft op that tract rejects); MatMul
becomes the standard QLinearMatMul that tract runs with int8 kernels.
"""

from __future__ import annotations

import math

import torch
from torch import nn

NUM_CLASSES = 4
CHANNELS = 32
INPUT_SIDE = 101
# Per architecture: for each of the four blocks, True = conv stride 1 + max-pool 2, False = conv
# stride 2 without pool, None = conv stride 1 without pool.
ARCHS = {
    "t44": (True, True, True, True),
    "s2": (False, True, True, True),
    "s22": (False, False, True, True),
    "s22c": (False, False, True, None),
}


class Dense(nn.Module):
    """y = x @ W + b, exported to ONNX as MatMul + Add."""

    def __init__(self, n_in: int, n_out: int) -> None:
        super().__init__()
        bound = 1.0 / math.sqrt(n_in)
        self.weight = nn.Parameter(torch.empty(n_in, n_out).uniform_(-bound, bound))
        self.bias = nn.Parameter(torch.empty(n_out).uniform_(-bound, bound))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return torch.matmul(x, self.weight) + self.bias


def feature_side(arch: str, side: int = INPUT_SIDE) -> int:
    """Side of the last block's output."""
    for pooled in ARCHS[arch]:
        if pooled is None:
            side = side - 3  # conv 4x4, stride 1
        elif pooled:
            side = (side - 3) // 2  # conv 4x4, stride 1, then max-pool 2
        else:
            side = (side - 4) // 2 + 1  # conv 4x4, stride 2
    return side


class PanoNavi(nn.Module):
    def __init__(
        self, dropout: float = 0.5, softmax: bool = True, channels: int = CHANNELS, arch: str = "t44", in_channels: int = 1
    ) -> None:
        super().__init__()
        if arch not in ARCHS:
            raise ValueError(f"unknown architecture {arch!r} (expected one of {sorted(ARCHS)})")
        self.arch = arch
        self.channels = channels
        layers: list[nn.Module] = []
        # 1 for floor masks; 3 (RGB, JET disparity) for the image CNNs of `pipelines.py`.
        c_in = in_channels
        for pooled in ARCHS[arch]:
            if pooled is None:
                layers += [nn.Conv2d(c_in, channels, kernel_size=4)]
            elif pooled:
                layers += [nn.Conv2d(c_in, channels, kernel_size=4), nn.MaxPool2d(2)]
            else:
                layers += [nn.Conv2d(c_in, channels, kernel_size=4, stride=2)]
            layers += [nn.BatchNorm2d(channels), nn.PReLU(channels)]
            c_in = channels
        self.features = nn.Sequential(*layers)
        side = feature_side(arch)
        self.fc1 = Dense(side * side * channels, 200)
        self.dropout = nn.Dropout(dropout)
        self.act = nn.PReLU(200)
        self.fc2 = Dense(200, NUM_CLASSES)
        self.softmax = softmax
        # Optional auxiliary head (training only; `with_free_head`): the seven free distances.
        self.free_head: Dense | None = None
        self.last_free: torch.Tensor | None = None

    def with_free_head(self, n: int = 7) -> "PanoNavi":
        """Adds a training-only head FC 200 -> `n` that regresses the free distance per heading
        from the same hidden layer as the class head; `logits` then leaves its output in
        `last_free`. The exported graph (`forward` traced to ONNX) does not depend on it, so the
        ONNX model is the plain classifier."""
        self.free_head = Dense(200, n)
        return self

    def logits(self, x: torch.Tensor) -> torch.Tensor:
        x = self.features(x).flatten(1)
        h = self.act(self.dropout(self.fc1(x)))
        if self.free_head is not None and self.training:
            self.last_free = self.free_head(h)
        return self.fc2(h)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        z = self.logits(x)
        return torch.softmax(z, dim=1) if self.softmax else z


def macs(model: PanoNavi, side: int = INPUT_SIDE) -> int:
    """Multiply-adds of one forward pass (convolutions and fully connected layers)."""
    total = 0
    for m in model.features:
        if isinstance(m, nn.Conv2d):
            side = (side - m.kernel_size[0]) // m.stride[0] + 1
            total += side * side * m.out_channels * m.in_channels * m.kernel_size[0] * m.kernel_size[1]
        elif isinstance(m, nn.MaxPool2d):
            side //= 2
    total += model.fc1.weight.numel() + model.fc2.weight.numel()
    return total


def params(model: nn.Module) -> int:
    return sum(p.numel() for p in model.parameters())
