"""The direction classifier of the thesis's table 4.4 (PanoNavi-style), for 1x101x101 floor masks.

    101x101x1 -> [conv 4x4 (32) -> maxpool 2 -> BN -> PReLU] x 4 -> 3x3x32 = 288
              -> FC 288->200 -> dropout -> PReLU -> FC 200->4 -> softmax

The four outputs are Left, Straight, Right, Blocked (`crate::nav::Label::ALL`). The thesis had
three classes and RGB-coded masks (101x101x3); navcam's masks are one channel (0..1, 1 = floor).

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


class Dense(nn.Module):
    """y = x @ W + b, exported to ONNX as MatMul + Add."""

    def __init__(self, n_in: int, n_out: int) -> None:
        super().__init__()
        bound = 1.0 / math.sqrt(n_in)
        self.weight = nn.Parameter(torch.empty(n_in, n_out).uniform_(-bound, bound))
        self.bias = nn.Parameter(torch.empty(n_out).uniform_(-bound, bound))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return torch.matmul(x, self.weight) + self.bias


class PanoNavi(nn.Module):
    def __init__(self, dropout: float = 0.5, softmax: bool = True, channels: int = CHANNELS) -> None:
        """`channels` is the thesis's 32; fewer make a cheaper variant (latency study)."""
        super().__init__()
        layers: list[nn.Module] = []
        c_in = 1
        for _ in range(4):
            layers += [
                nn.Conv2d(c_in, channels, kernel_size=4),
                nn.MaxPool2d(2),
                nn.BatchNorm2d(channels),
                nn.PReLU(channels),
            ]
            c_in = channels
        self.features = nn.Sequential(*layers)
        self.fc1 = Dense(3 * 3 * channels, 200)
        self.dropout = nn.Dropout(dropout)
        self.act = nn.PReLU(200)
        self.fc2 = Dense(200, NUM_CLASSES)
        self.softmax = softmax

    def logits(self, x: torch.Tensor) -> torch.Tensor:
        x = self.features(x).flatten(1)
        return self.fc2(self.act(self.dropout(self.fc1(x))))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        z = self.logits(x)
        return torch.softmax(z, dim=1) if self.softmax else z
