"""CHORD's shape-aware feature (Sec. 3.3 B): latent codes anchored on the prior's vertices,
diffused into a volume by a 3D convolution network, trilinearly sampled at canonical points.

After Neural Body's structured latent codes: each category has ``anchors`` points on its prior
surface (canonical frame) carrying learned ``code_dim`` codes. The codes are scattered
(averaged per voxel) into a ``resolution^3`` grid over the category's cube, a dense Conv3d
network (an encoder-decoder, so that codes spread over several voxels) diffuses them into
the space around the prior, and a query point's canonical coordinates read the volume by
trilinear interpolation (0 outside the cube).

``conv="dense"`` (the default) diffuses with a dense Conv3d encoder-decoder over the whole
grid: at 24^3-32^3 it is cheap and runs everywhere. ``conv="sparse"`` is the paper's
SparseConvNet (spconv, ``pip install chord[sparse]``): three sparse 3x3x3 convolutions that
start from the voxels holding anchors and grow the active set by one voxel each, so the
features reach three voxels around the prior's surface and stay 0 farther out.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn


class ShapeCodeVolume(nn.Module):
    """Per-category anchored latent codes and their diffusion network.

    Args:
        anchors: (C,A,3) canonical anchor points per category (metres); categories with
            fewer anchors repeat some (the scatter averages, so a repeat changes nothing).
        cube_lo: (C,3) the low corner of each category's cube; cube_side: (C,) its side (m).
        code_dim: width of the codes; out_dim: width of the feature; resolution: voxels per
            axis; channels: width of the diffusion network.
    """

    def __init__(self, anchors: torch.Tensor, cube_lo: torch.Tensor, cube_side: torch.Tensor, code_dim: int = 16,
                 out_dim: int = 16, resolution: int = 32, channels: int = 16, conv: str = "dense"):
        super().__init__()
        if anchors.ndim != 3 or anchors.shape[-1] != 3:
            raise ValueError(f"anchors must be (C,A,3), got {tuple(anchors.shape)}")
        if resolution % 2:
            raise ValueError(f"resolution must be even, got {resolution}")
        self.register_buffer("anchors", anchors.float())
        self.register_buffer("cube_lo", cube_lo.float())
        self.register_buffer("cube_side", cube_side.float())
        self.resolution, self.out_dim = resolution, out_dim
        self.codes = nn.Parameter(torch.randn(anchors.shape[0], anchors.shape[1], code_dim) * 0.1)
        self.conv = conv
        c = channels
        if conv == "sparse":
            spconv = _spconv()
            self.sparse = spconv.SparseSequential(
                spconv.SparseConv3d(code_dim, c, 3, padding=1), nn.ReLU(inplace=True),
                spconv.SparseConv3d(c, c, 3, padding=1), nn.ReLU(inplace=True),
                spconv.SparseConv3d(c, out_dim, 3, padding=1))
            return
        if conv != "dense":
            raise ValueError(f"conv must be 'dense' or 'sparse', got {conv!r}")
        self.encode = nn.Sequential(nn.Conv3d(code_dim, c, 3, padding=1), nn.ReLU(inplace=True),
                                    nn.Conv3d(c, 2 * c, 3, stride=2, padding=1), nn.ReLU(inplace=True),
                                    nn.Conv3d(2 * c, 2 * c, 3, padding=1), nn.ReLU(inplace=True))
        self.decode = nn.Sequential(nn.ConvTranspose3d(2 * c, c, 4, stride=2, padding=1), nn.ReLU(inplace=True))
        self.out = nn.Conv3d(2 * c, out_dim, 3, padding=1)  # on [decoded, first stage]: a skip at full resolution

    def voxel_index(self, points_can: torch.Tensor, category: torch.Tensor) -> torch.Tensor:
        """(B,N,3) canonical points of categories (B,) -> (B,N,3) integer voxel indices (may fall outside)."""
        rel = (points_can - self.cube_lo[category][:, None]) / self.cube_side[category][:, None, None]
        return torch.floor(rel * self.resolution).long()

    def scatter(self, category: torch.Tensor) -> torch.Tensor:
        """(K,) category indices -> (K,code_dim,R,R,R) the mean code of the anchors in each voxel (0 where none)."""
        R = self.resolution
        idx = self.voxel_index(self.anchors[category], category).clamp(0, R - 1)  # (K,A,3)
        flat = (idx[..., 0] * R + idx[..., 1]) * R + idx[..., 2]  # x-major: volume[..., ix, iy, iz]
        codes = self.codes[category]  # (K,A,D)
        K, A, D = codes.shape
        flat = (flat + torch.arange(K, device=flat.device)[:, None] * R**3).reshape(-1)  # one index space for all K
        sums = codes.new_zeros(K * R**3, D).index_add_(0, flat, codes.reshape(-1, D))
        counts = codes.new_zeros(K * R**3).index_add_(0, flat, codes.new_ones(K * A))
        mean = (sums / counts.clamp_min(1)[:, None]).reshape(K, R**3, D)
        return mean.transpose(1, 2).reshape(K, D, R, R, R)

    def volumes(self, category: torch.Tensor) -> torch.Tensor:
        """(K,) category indices -> (K,out_dim,R,R,R) diffused feature volumes."""
        if self.conv == "sparse":
            return self._sparse_volumes(category)
        first = self.encode[:2](self.scatter(category))
        deep = self.encode[2:](first)
        return self.out(torch.cat([self.decode(deep), first], dim=1))

    def _sparse_volumes(self, category: torch.Tensor) -> torch.Tensor:
        spconv = _spconv()
        grid = self.scatter(category)  # (K,D,R,R,R): the occupied voxels hold the mean codes
        occupied = torch.nonzero(grid.abs().sum(1) > 0)  # (M,4): k, ix, iy, iz
        feats = grid.permute(0, 2, 3, 4, 1)[tuple(occupied.T)]
        x = spconv.SparseConvTensor(feats, occupied.int().contiguous(), [self.resolution] * 3, len(category))  # spconv reads raw memory
        return self.sparse(x).dense()

    def sample(self, volumes: torch.Tensor, points_can: torch.Tensor, category: torch.Tensor) -> torch.Tensor:
        """Trilinear samples of each item's volume (B,F,R,R,R) at its (B,N,3) canonical points -> (B,N,F); 0 outside."""
        rel = (points_can - self.cube_lo[category][:, None]) / self.cube_side[category][:, None, None]  # [0,1] inside
        grid = (2 * rel - 1).flip(-1)[:, :, None, None]  # align_corners=False: voxel i's centre at (i + 0.5) / R;
        # grid_sample reads (x->W, y->H, z->D) and the volume is indexed (ix, iy, iz), hence the flip
        out = F.grid_sample(volumes, grid, mode="bilinear", padding_mode="zeros", align_corners=False)
        return out[:, :, :, 0, 0].transpose(1, 2)

    def forward(self, points_can: torch.Tensor, category: torch.Tensor) -> torch.Tensor:
        """(B,N,3) canonical query points of categories (B,) -> (B,N,out_dim) shape features
        (each category in the batch builds its volume once)."""
        present, inverse = torch.unique(category, return_inverse=True)
        return self.sample(self.volumes(present)[inverse], points_can, category)


def _spconv():
    """spconv's torch module, or a one-line error saying how to get it."""
    try:
        import spconv.pytorch as spconv
        from spconv.pytorch import ops
    except ImportError:
        raise ValueError("gs.model.shape_conv=sparse needs spconv: pip install 'chord[sparse]' (spconv 2.3.8)") from None
    ops.get_current_stream = lambda: 0  # its CPU backward asks for a CUDA stream otherwise
    return spconv
