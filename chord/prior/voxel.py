"""The voxel-mean prior: the mean of the training instances' truncated SDF grids.

Every instance's truncated signed distance (TSDF) is sampled on one grid covering the
normalised unit ball of the category (side ``2 * scale``) in the canonical frame; the
prior's SDF is the voxel-wise mean, its surface the zero level (marching cubes). The
distance is measured to dense surface samples (``surface_samples`` per instance, so a few
tenths of a millimetre off the exact distance, far below a voxel) and signed by the
generalised winding number; truncation keeps far-away voxels from outvoting the shapes.

Alignment (``align="extent"``, the default): averaging instances as they are blurs thin
walls away: mugs of different radii have walls that do not overlap, so their mean TSDF is
positive almost everywhere and the "prior" is a blob. Each instance is therefore first
mapped onto the mean bounding box of the category (per axis, ``x' = (x - c_i) * e / e_i + c``
with ``c_i, e_i`` its box centre and extents and ``c, e`` their means), and the mean is taken
of the aligned instances: walls, handles and necks then land on one another, and the prior
has the category's mean size. This is our reading of the paper's "voxel mean" (it does not
say how instances are aligned); ``align="none"`` averages the instances as they are.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from scipy.spatial import cKDTree

from chord.config import SEED_MAX, Config, setting, to_dict
from chord.geometry.marching import grid_points, mesh_from_grid
from chord.objects.sdf import MeshSDF, sample_surface_points
from chord.objects.sdf_grid import SdfGrid
from chord.prior.data import ShapeSet


@dataclass(frozen=True)
class VoxelConfig(Config):
    """Settings of the voxel-mean prior."""

    resolution: int = setting(64, ge=8, le=512)
    """Grid points per side of the cube of side 2 * scale around the canonical origin."""
    truncation_voxels: float = setting(4.0, gt=0)
    """Truncation of the signed distances, in voxels."""
    surface_samples: int = setting(200_000, ge=1000, le=100_000_000)
    """Surface samples per instance that the distances are measured to."""
    seed: int = setting(0, ge=0, le=SEED_MAX)
    """Seeds the surface samples (instance i uses seed + i)."""
    align: str = setting("extent", choices=("extent", "none"))
    """Map each instance onto the mean bounding box before averaging (extent), or average them as they are."""


PRESETS = {"cpu": VoxelConfig()}
"""Named voxel-prior settings (one pass, cheap: no GPU preset is needed)."""


def tsdf_on_points(mesh, points: np.ndarray, truncation: float, surface_samples: int, seed: int = 0) -> np.ndarray:
    """Truncated signed distances (N,) of a mesh at (N,3) points, metres, negative inside."""
    surface = sample_surface_points(np.asarray(mesh.vertices), np.asarray(mesh.faces), surface_samples, np.random.default_rng(seed))
    dist, _ = cKDTree(surface).query(points, distance_upper_bound=truncation)
    dist = np.minimum(dist, truncation)  # inf beyond the bound
    inside = MeshSDF(mesh).inside(points)
    return np.where(inside, -dist, dist)


def aligned_to_mean_box(meshes: list) -> list:
    """The meshes each mapped per axis onto the mean bounding box of all of them (see the module docstring)."""
    import trimesh

    boxes = np.array([m.bounds for m in meshes])  # (n, 2, 3)
    centres, extents = boxes.mean(1), boxes[:, 1] - boxes[:, 0]
    centre, extent = centres.mean(0), extents.mean(0)
    return [trimesh.Trimesh((np.asarray(m.vertices) - c) * (extent / e) + centre, np.asarray(m.faces), process=False)
            for m, c, e in zip(meshes, centres, extents, strict=True)]


def build(shapes: ShapeSet, config: VoxelConfig = VoxelConfig(), progress: bool = True, checkpoint_dir=None):
    """Build the voxel-mean prior of ``shapes`` (``checkpoint_dir`` is unused: one pass, nothing to resume).

    Returns:
        (mesh, payload, metadata): the prior surface (canonical frame, metres), the payload
        for :func:`sdf_from_payload`, and method-specific metadata.
    """
    from tqdm import tqdm

    r = shapes.scale
    lo = np.full(3, -r)
    pts, spacing = grid_points(lo, -lo, config.resolution)
    trunc = config.truncation_voxels * spacing
    total = np.zeros(len(pts))
    meshes = aligned_to_mean_box(shapes.meshes) if config.align == "extent" else shapes.meshes
    for i, mesh in enumerate(tqdm(meshes, desc="voxel grids", disable=not progress, unit="shape")):
        total += tsdf_on_points(mesh, pts, trunc, config.surface_samples, config.seed + i)
    mean = (total / len(shapes)).reshape((config.resolution,) * 3)
    mesh = mesh_from_grid(mean, lo, spacing)
    payload = {"values": torch.from_numpy(mean.astype(np.float32)), "origin": torch.from_numpy(lo), "spacing": spacing}
    return mesh, payload, {"config": to_dict(config), "truncation_m": trunc}


def sdf_from_payload(payload: dict):
    """The prior's SDF: trilinear lookup in the mean grid (torch (N,3) m -> (N,) m)."""
    grid = SdfGrid(payload["values"].float(), payload["origin"].float(), float(payload["spacing"]))
    return grid
