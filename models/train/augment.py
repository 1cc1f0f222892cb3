"""Training-time augmentation of batches of 101x101 masks (N x 1 x H x W float, 0..1), in the
manner of Keras's ImageDataGenerator that the thesis used (section 3.3.3): random rotation,
width and height shift, shear, no zoom, "nearest" fill (edge pixels extended), bilinear sampling;
plus a label-aware horizontal flip: the mirrored mask of a Left scene is a Right scene.

Geometry note: the label is a function of the floor's geometry, so rotation and shift do not
strictly preserve it. On navcam's rig the 240x240 centre crop spans about 47.7 deg horizontally, so
a width shift of s moves the floor by about 47.7*s deg of yaw: the thesis's s = 0.2 is ~9.5 deg,
nearly one heading step (10 deg). Height shift acts like a change of camera pitch (distance to the
obstacle), rotation like a roll of the mount. `MILD` keeps the augmentation within what a mount
really varies by (`aug_study.py` measures how often a yaw changes the true label: ~2 % of
stand-in scenes at 1 deg, 16 % at 9.5 deg); `THESIS` is the thesis's values. Shear is an angle in degrees, as in Keras
(`shear_range=0.2` there is 0.2 deg).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
import torch.nn.functional as F

LEFT, RIGHT = 0, 2


@dataclass(frozen=True)
class AugmentConfig:
    rotation_deg: float = 20.0
    width_shift: float = 0.2
    height_shift: float = 0.2
    shear_deg: float = 0.2
    flip: bool = True

    def is_identity(self) -> bool:
        return not self.flip and self.rotation_deg == 0 and self.width_shift == 0 and self.height_shift == 0 and self.shear_deg == 0


THESIS = AugmentConfig()
MILD = AugmentConfig(rotation_deg=5.0, width_shift=0.02, height_shift=0.04, shear_deg=0.2, flip=True)
NONE = AugmentConfig(rotation_deg=0.0, width_shift=0.0, height_shift=0.0, shear_deg=0.0, flip=False)
PRESETS = {"thesis": THESIS, "mild": MILD, "none": NONE}


def mirror_labels(y: torch.Tensor) -> torch.Tensor:
    """The labels of the mirrored images: Left and Right swap."""
    return torch.where(y == LEFT, RIGHT, torch.where(y == RIGHT, LEFT, y))


def augment(x: torch.Tensor, y: torch.Tensor, cfg: AugmentConfig, gen: torch.Generator) -> tuple[torch.Tensor, torch.Tensor]:
    """Randomly transforms the batch `x` (N x 1 x H x W) with labels `y` (N), returns new tensors."""
    n = x.shape[0]
    if cfg.is_identity():
        return x, y
    y = y.clone()
    if cfg.flip:
        flip = torch.rand(n, generator=gen) < 0.5
        x = torch.where(flip[:, None, None, None], x.flip(-1), x)
        y = torch.where(flip, mirror_labels(y), y)

    def uniform(r: float) -> torch.Tensor:
        return (torch.rand(n, generator=gen) * 2 - 1) * r

    theta = uniform(math.radians(cfg.rotation_deg))
    shear = uniform(math.radians(cfg.shear_deg))
    # Shifts as fractions of the side; the normalised grid spans 2 units per side.
    tx = uniform(cfg.width_shift) * 2
    ty = uniform(cfg.height_shift) * 2
    if cfg.rotation_deg == 0 and cfg.shear_deg == 0 and cfg.width_shift == 0 and cfg.height_shift == 0:
        return x, y
    c, s = torch.cos(theta), torch.sin(theta)
    # Output -> input sampling map: rotation then shear (Keras's composition), then shift.
    rot = torch.stack([torch.stack([c, -s], -1), torch.stack([s, c], -1)], -2)
    sh = torch.stack(
        [
            torch.stack([torch.ones(n), -torch.sin(shear)], -1),
            torch.stack([torch.zeros(n), torch.cos(shear)], -1),
        ],
        -2,
    )
    a = rot @ sh
    mat = torch.cat([a, torch.stack([tx, ty], -1)[..., None]], -1)
    grid = F.affine_grid(mat, list(x.shape), align_corners=False)
    return F.grid_sample(x, grid, mode="bilinear", padding_mode="border", align_corners=False), y
