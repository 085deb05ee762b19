"""Integral regression (Sun et al., ECCV 2018): soft-argmax over volumetric heatmaps."""

from __future__ import annotations

import torch
from torch import nn


def soft_argmax_3d(heatmaps: torch.Tensor) -> torch.Tensor:
    """Expected voxel position under the softmax of each heatmap.

    Args:
        heatmaps: (B,J,D,H,W) logits.
    Returns:
        (B,J,3) normalised coordinates (x along W, y along H, z along D) in (0,1): voxel
        ``i`` of ``n`` has its centre at ``(i + 0.5) / n``.
    """
    B, J, D, H, W = heatmaps.shape
    p = torch.softmax(heatmaps.reshape(B, J, -1), dim=-1).reshape(B, J, D, H, W)
    grids = [(torch.arange(n, device=heatmaps.device, dtype=p.dtype) + 0.5) / n for n in (W, H, D)]
    x = (p.sum(dim=(2, 3)) * grids[0]).sum(-1)
    y = (p.sum(dim=(2, 4)) * grids[1]).sum(-1)
    z = (p.sum(dim=(3, 4)) * grids[2]).sum(-1)
    return torch.stack([x, y, z], dim=-1)


class VolumetricHead(nn.Module):
    """Deconvolutions from the last backbone stage to ``points`` volumetric heatmaps.

    ``forward(c5 (B,C,h,w)) -> (B, points, depth_bins, 8h, 8w)`` logits (three x2 upsamplings,
    Integral Pose Regression's head; a stride-32 feature becomes stride 4).
    """

    def __init__(self, in_channels: int, points: int, depth_bins: int, channels: int = 64, layers: int = 3):
        super().__init__()
        blocks, c = [], in_channels
        for _ in range(layers):
            blocks += [nn.ConvTranspose2d(c, channels, 4, stride=2, padding=1, bias=False), nn.BatchNorm2d(channels),
                       nn.ReLU(inplace=True)]
            c = channels
        self.deconv = nn.Sequential(*blocks)
        self.out = nn.Conv2d(channels, points * depth_bins, 1)
        self.points, self.depth_bins = points, depth_bins

    def forward(self, c5: torch.Tensor) -> torch.Tensor:
        h = self.out(self.deconv(c5))
        B, _, H, W = h.shape
        return h.reshape(B, self.points, self.depth_bins, H, W)
