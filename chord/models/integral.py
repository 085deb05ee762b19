"""Integral regression (Sun et al., ECCV 2018): soft-argmax over volumetric heatmaps."""

from __future__ import annotations

import torch
from torch import nn


def integrate(heatmaps: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Soft-argmax of each heatmap, with the marginals of its softmax.

    Args:
        heatmaps: (B,J,D,H,W) logits.
    Returns:
        uvz (B,J,3): expected normalised coordinates (x along W, y along H, z along D) in
        (0,1), voxel ``i`` of ``n`` centred at ``(i + 0.5) / n``; p_xy (B,J,H,W) and p_z (B,J,D):
        the image-plane and depth marginals of the softmax (for :func:`heatmap_divergence`).
    """
    B, J, D, H, W = heatmaps.shape
    p = torch.softmax(heatmaps.reshape(B, J, -1), dim=-1).reshape(B, J, D, H, W)
    grids = [(torch.arange(n, device=heatmaps.device, dtype=p.dtype) + 0.5) / n for n in (W, H, D)]
    p_xy, p_z = p.sum(dim=2), p.sum(dim=(3, 4))
    x = (p_xy.sum(dim=2) * grids[0]).sum(-1)
    y = (p_xy.sum(dim=3) * grids[1]).sum(-1)
    z = (p_z * grids[2]).sum(-1)
    return torch.stack([x, y, z], dim=-1), p_xy, p_z


def soft_argmax_3d(heatmaps: torch.Tensor) -> torch.Tensor:
    """(B,J,D,H,W) logits -> (B,J,3) expected normalised coordinates (see :func:`integrate`)."""
    return integrate(heatmaps)[0]


def _gaussian(centres: torch.Tensor, n: int, sigma: float) -> torch.Tensor:
    """(...,) normalised coordinates -> (..., n) normalised 1-D Gaussians over n bins (sigma in bins)."""
    bins = torch.arange(n, device=centres.device, dtype=centres.dtype) + 0.5
    g = torch.exp(-0.5 * ((bins - centres[..., None] * n) / sigma) ** 2)
    return g / g.sum(-1, keepdim=True).clamp_min(1e-12)


def heatmap_divergence(p_xy: torch.Tensor, p_z: torch.Tensor, target: torch.Tensor, sigma: float = 1.0,
                       kind: str = "js") -> torch.Tensor:
    """A divergence of each heatmap's marginals to Gaussians (``sigma`` bins) at the target,
    mean over points; (B,) per sample.

    Soft-argmax alone leaves a from-scratch network on near-uniform heatmaps, where it barely
    learns; pulling the heatmaps towards a peak at the target gives the features a strong,
    local signal. ``kind="js"``: DSNT's regulariser (Nibali et al., 2018), the Jensen-Shannon
    divergence, whose gradient on the logits scales with ``p`` and so vanishes on a near-uniform
    heatmap of many bins; ``kind="ce"``: the cross-entropy ``-sum q log p`` (KL(q||p) plus q's
    entropy), whose logit gradient is ``p - q`` whatever ``p`` is. Args: p_xy (B,J,H,W), p_z (B,J,D)
    from :func:`integrate`; target (B,J,3) in (0,1).
    """
    H, W = p_xy.shape[-2:]
    q_xy = _gaussian(target[..., 1], H, sigma)[..., :, None] * _gaussian(target[..., 0], W, sigma)[..., None, :]
    q_z = _gaussian(target[..., 2], p_z.shape[-1], sigma)

    def js(p: torch.Tensor, q: torch.Tensor) -> torch.Tensor:
        p, q = p.flatten(2), q.flatten(2)
        m = 0.5 * (p + q)
        kl = lambda a: (a * (torch.log(a.clamp_min(1e-12)) - torch.log(m.clamp_min(1e-12)))).sum(-1)  # noqa: E731
        return 0.5 * (kl(p) + kl(q))

    def ce(p: torch.Tensor, q: torch.Tensor) -> torch.Tensor:
        return -(q.flatten(2) * torch.log(p.flatten(2).clamp_min(1e-12))).sum(-1)

    if kind not in ("js", "ce"):
        raise ValueError(f"heatmap divergence must be 'js' or 'ce', got {kind!r}")
    div = js if kind == "js" else ce
    return (div(p_xy, q_xy) + div(p_z, q_z)).mean(-1)


class VolumetricHead(nn.Module):
    """Deconvolutions from the last backbone stage to ``points`` volumetric heatmaps.

    ``forward(features) -> (B, points, depth_bins, 8h, 8w)`` logits, where ``features`` are the
    backbone's stages (last one (B,C,h,w) at stride 32): three x2 upsamplings (Integral Pose
    Regression's head; stride 32 becomes stride 4). With ``skip_channels`` (the channels of
    the stages at strides 16, 8, 4), each upsampled map is added to a 1x1 projection of the
    stage of its stride (a feature-pyramid head): a network trained from scratch then
    localises from fine features instead of a 4x4 map.
    """

    def __init__(self, in_channels: int, points: int, depth_bins: int, channels: int = 64, layers: int = 3,
                 skip_channels: tuple[int, ...] = ()):
        super().__init__()
        self.ups = nn.ModuleList()
        c = in_channels
        for _ in range(layers):
            self.ups.append(nn.Sequential(nn.ConvTranspose2d(c, channels, 4, stride=2, padding=1, bias=False),
                                          nn.BatchNorm2d(channels), nn.ReLU(inplace=True)))
            c = channels
        self.skips = nn.ModuleList(nn.Sequential(nn.Conv2d(k, channels, 1, bias=False), nn.BatchNorm2d(channels))
                                   for k in skip_channels[:layers])
        self.out = nn.Conv2d(channels, points * depth_bins, 1)
        self.points, self.depth_bins = points, depth_bins

    def forward(self, features: torch.Tensor | list[torch.Tensor]) -> torch.Tensor:
        stages = [features] if isinstance(features, torch.Tensor) else list(features)
        h = stages[-1]
        finer = stages[-2::-1]  # strides 16, 8, 4
        for i, up in enumerate(self.ups):
            h = up(h)
            if i < len(self.skips):
                h = torch.relu(h + self.skips[i](finer[i]))
        h = self.out(h)
        B, _, H, W = h.shape
        return h.reshape(B, self.points, self.depth_bins, H, W)
