"""ConeNet: a small CenterNet-style cone detector (torch).

Input: 1x3xHxW float32, BGR, 0..255 (H, W multiples of 32). Backbone of dense 3x3 conv blocks
(strides 2..32), an FPN top-down path back to stride 4, and two heads at stride 4:

* ``heat`` (N, 5, H/4, W/4): per-class centre probability (sigmoid), and ``peak`` the same map
  after a 3x3 max-pool (a cell is a detection where heat == peak);
* ``reg`` (N, 4, H/4, W/4): centre offset in the cell (dx, dy) and log box size (log w, log h),
  in cells.

Decoding (numpy) is :func:`fsactors.perception.centernet.decode`.
"""

from __future__ import annotations

import math

import torch
from torch import nn
from torch.nn import functional as F

from fsactors.perception.synthetic import NUM_CLASSES


def _cbr(cin: int, cout: int, stride: int = 1) -> nn.Sequential:
    return nn.Sequential(nn.Conv2d(cin, cout, 3, stride, 1, bias=False), nn.BatchNorm2d(cout),
                         nn.ReLU(inplace=True))


class ConeNet(nn.Module):
    """``width`` scales all channel counts (1.0: ~0.3 M parameters)."""

    def __init__(self, width: float = 1.0, num_classes: int = NUM_CLASSES):
        super().__init__()
        c = [max(8, int(round(v * width / 8)) * 8) for v in (16, 32, 48, 64, 96)]
        f = c[2]
        self.width = width
        self.stem = _cbr(3, c[0], 2)
        self.s4 = nn.Sequential(_cbr(c[0], c[1], 2), _cbr(c[1], c[1]))
        self.s8 = nn.Sequential(_cbr(c[1], c[2], 2), _cbr(c[2], c[2]))
        self.s16 = nn.Sequential(_cbr(c[2], c[3], 2), _cbr(c[3], c[3]))
        self.s32 = nn.Sequential(_cbr(c[3], c[4], 2), _cbr(c[4], c[4]))
        self.lat = nn.ModuleList(nn.Conv2d(ci, f, 1) for ci in c[1:])
        self.smooth = _cbr(f, f)
        self.head = _cbr(f, f)
        self.heat = nn.Conv2d(f, num_classes, 1)
        self.reg = nn.Conv2d(f, 4, 1)
        nn.init.constant_(self.heat.bias, -math.log((1 - 0.01) / 0.01))  # prior p = 0.01

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        x = x * (1.0 / 255.0) - 0.5
        feats = []
        x = self.stem(x)
        for stage in (self.s4, self.s8, self.s16, self.s32):
            x = stage(x)
            feats.append(x)
        y = self.lat[3](feats[3])
        for i in (2, 1, 0):
            y = F.interpolate(y, scale_factor=2.0, mode="nearest") + self.lat[i](feats[i])
        y = self.head(self.smooth(y))
        heat = torch.sigmoid(self.heat(y))
        peak = F.max_pool2d(heat, 3, 1, 1)
        return heat, peak, self.reg(y)


def focal_loss(pred: torch.Tensor, gt: torch.Tensor) -> torch.Tensor:
    """CenterNet's penalty-reduced focal loss on a sigmoid heatmap, per object."""
    pred = pred.clamp(1e-4, 1 - 1e-4)
    pos = gt.eq(1).float()
    pos_loss = torch.log(pred) * (1 - pred) ** 2 * pos
    neg_loss = torch.log(1 - pred) * pred ** 2 * (1 - gt) ** 4 * (1 - pos)
    n = pos.sum().clamp(min=1.0)
    return -(pos_loss.sum() + neg_loss.sum()) / n


def reg_loss(reg: torch.Tensor, ind: torch.Tensor, target: torch.Tensor,
             mask: torch.Tensor, size_weight: float = 1.0) -> torch.Tensor:
    """L1 loss of offsets and log sizes at the objects' centre cells."""
    n, c = reg.shape[:2]
    flat = reg.view(n, c, -1).permute(0, 2, 1)
    pred = flat.gather(1, ind[..., None].expand(-1, -1, c))
    err = (pred - target).abs() * mask[..., None]
    w = torch.tensor([1.0, 1.0, size_weight, size_weight], device=reg.device)
    return (err * w).sum() / mask.sum().clamp(min=1.0)


def count_parameters(model: nn.Module) -> int:
    return sum(p.numel() for p in model.parameters())
