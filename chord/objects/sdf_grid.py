"""A dense signed-distance grid around a mesh, with differentiable trilinear lookup in torch.

Exact distance queries (:class:`chord.objects.sdf.MeshSDF`) cost tens of milliseconds per
thousand points; an optimiser that queries a hand's 1600 vertices hundreds of times uses
this grid instead, and checks the result exactly at the end. Trilinear interpolation of
exact samples is exact on planes and within a fraction of a millimetre on surfaces whose
radius of curvature is well above the voxel size; parts thinner than about two voxels
(a knife blade) are under-resolved, which is why final figures use exact distances.
Outside the grid, the value at the nearest grid point plus the distance to the grid box is
returned (an upper bound of the true distance, correct in sign).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
import torch.nn.functional as F

from chord.objects.sdf import MeshSDF


@dataclass
class SdfGrid:
    """Signed distances (m) sampled on a regular grid.

    Attributes:
        values: (Nx,Ny,Nz) float32 signed distances at the grid points, negative inside.
        origin: (3,) position of grid point (0,0,0); spacing: voxel size (m).
    """

    values: torch.Tensor
    origin: torch.Tensor
    spacing: float

    @classmethod
    def from_mesh(cls, mesh, spacing: float = 0.003, margin: float = 0.03) -> SdfGrid:
        """Sample the exact SDF of ``mesh`` (trimesh or :class:`MeshSDF`) on a grid covering
        its bounding box grown by ``margin`` (m) on every side."""
        msdf = mesh if isinstance(mesh, MeshSDF) else MeshSDF(mesh)
        lo = msdf.vertices.min(0) - margin
        hi = msdf.vertices.max(0) + margin
        n = np.ceil((hi - lo) / spacing).astype(int) + 1
        axes = [lo[i] + spacing * np.arange(n[i]) for i in range(3)]
        pts = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
        values = msdf.signed_distance(pts).reshape(*n).astype(np.float32)
        return cls(torch.from_numpy(values), torch.tensor(lo, dtype=torch.float32), float(spacing))

    @property
    def upper(self) -> torch.Tensor:
        """(3,) position of the last grid point."""
        return self.origin + self.spacing * (torch.tensor(self.values.shape, dtype=torch.float32) - 1)

    def __call__(self, points: torch.Tensor) -> torch.Tensor:
        """Trilinear SDF at ``points`` (...,3) (m), differentiable in the points; returns (...)."""
        shape = points.shape[:-1]
        p = points.reshape(-1, 3)
        lo, hi = self.origin.to(p), self.upper.to(p)
        inside_box = torch.minimum(torch.maximum(p, lo), hi)
        outside = (p - inside_box).norm(dim=-1)
        # grid_sample wants (x,y,z) normalised to [-1,1] with x indexing the last volume dim.
        u = 2 * (inside_box - lo) / (hi - lo) - 1
        vol = self.values.to(p)[None, None].permute(0, 1, 4, 3, 2)  # (1,1,Nz,Ny,Nx)
        s = F.grid_sample(vol, u[None, :, None, None, :], mode="bilinear", align_corners=True)
        return (s.reshape(-1) + outside).reshape(shape)
