"""navcam's floor segmenter: a truncated, ImageNet-pretrained EfficientNet-Lite0 encoder with a
light decoder, for a square RGB input (the letterboxed camera frame, see `letterbox.py`).

    input  1x3xSxS, (rgb - 127) / 128
    encoder: stem + the first `blocks` MBConv blocks of EfficientNet-Lite0 (5 blocks: stride 8,
             40 channels; the stride-4 output after block 3, 24 channels, is the skip)
    decoder: deep 1x1 conv -> BN -> ReLU -> bilinear x2 (x4 from stride 16)
             + skip 1x1 conv -> BN, added (an Add instead of Concat + conv: the same function
             class for a 1x1 conv, and no Concat to quantise), ReLU,
             3x3 depthwise conv -> BN -> ReLU, 1x1 conv -> 1 logit, Sigmoid
    output 1x1x(S/4)x(S/4): floor probability at stride 4. navcam upsamples it bilinearly to
           the frame's own size (`crate::segment`), so no large Resize runs in the network.

Every op is a standard ONNX op tract runs: Conv (dense, depthwise = group conv), Clip (ReLU6),
Relu, Add, Resize (linear, half_pixel, integer scale), Sigmoid. Batch norms fold into the
convolutions at export.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from .effnet_lite import EfficientNetLite0, load_pretrained


class FloorSegNet(nn.Module):
    def __init__(self, blocks: int = 5, skip: int = 3, width: int = 16, pretrained: bool = True) -> None:
        super().__init__()
        if not 0 <= skip <= blocks:
            raise ValueError(f"skip tap {skip} must not come after the deepest tap {blocks}")
        self.encoder = EfficientNetLite0(n_blocks=blocks)
        if pretrained:
            load_pretrained(self.encoder)
        self.blocks, self.skip_tap = blocks, skip
        c_deep, c_skip = self.encoder.channels_of(blocks), self.encoder.channels_of(skip)
        self.scale = self.encoder.stride_of(blocks) // self.encoder.stride_of(skip)
        self.out_stride = self.encoder.stride_of(skip)
        self.deep = nn.Sequential(nn.Conv2d(c_deep, width, 1, bias=False), nn.BatchNorm2d(width), nn.ReLU())
        self.lateral = nn.Sequential(nn.Conv2d(c_skip, width, 1, bias=False), nn.BatchNorm2d(width)) if self.scale > 1 else None
        self.refine = nn.Sequential(
            nn.Conv2d(width, width, 3, padding=1, groups=width, bias=False), nn.BatchNorm2d(width), nn.ReLU()
        )
        self.head = nn.Conv2d(width, 1, 1)
        self.sigmoid = True

    def logits(self, x: torch.Tensor) -> torch.Tensor:
        taps = (self.skip_tap, self.blocks) if self.lateral is not None else (self.blocks,)
        feats = self.encoder.features(x, taps)
        y = self.deep(feats[-1])
        if self.lateral is not None:
            y = F.interpolate(y, scale_factor=float(self.scale), mode="bilinear", align_corners=False)
            y = F.relu(y + self.lateral(feats[0]))
        return self.head(self.refine(y))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        z = self.logits(x)
        return torch.sigmoid(z) if self.sigmoid else z


def macs(model: FloorSegNet, side: int) -> int:
    """Multiply-accumulates of one forward pass (convolutions only)."""
    total = 0

    def hook(m, inp, out):
        nonlocal total
        total += out.numel() * (m.in_channels // m.groups) * m.kernel_size[0] * m.kernel_size[1]

    hs = [m.register_forward_hook(hook) for m in model.modules() if isinstance(m, nn.Conv2d)]
    with torch.no_grad():
        model.eval()(torch.zeros(1, 3, side, side))
    for h in hs:
        h.remove()
    return total
