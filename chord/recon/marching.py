"""Extracting the zero level set of an SDF callable on a regular grid (marching cubes)."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import trimesh
from skimage import measure


def grid_points(lo: np.ndarray, hi: np.ndarray, resolution: int) -> tuple[np.ndarray, float]:
    """(R^3,3) grid points of the cube [lo, hi] (the larger side sets the spacing) and the spacing."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    spacing = float((hi - lo).max() / (resolution - 1))
    axes = [lo[i] + spacing * np.arange(resolution) for i in range(3)]
    return np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3), spacing


def evaluate_grid(sdf: Callable[[np.ndarray], np.ndarray], lo, hi, resolution: int, batch: int = 65536) -> tuple[np.ndarray, float]:
    """SDF values (R,R,R) on the grid of :func:`grid_points` (evaluated in batches) and the spacing."""
    pts, spacing = grid_points(lo, hi, resolution)
    values = np.concatenate([np.asarray(sdf(pts[i : i + batch]), dtype=np.float64).reshape(-1) for i in range(0, len(pts), batch)])
    return values.reshape(resolution, resolution, resolution), spacing


def mesh_from_grid(values: np.ndarray, lo: np.ndarray, spacing: float, level: float = 0.0) -> trimesh.Trimesh:
    """Marching cubes of a grid (values negative inside); outward-facing triangles, metres.

    Raises:
        ValueError: the grid has no crossing of ``level`` (no surface).
    """
    if not (values.min() < level < values.max()):
        raise ValueError(f"the SDF has no {level} level set inside the grid (range {values.min():.4g}..{values.max():.4g})")
    verts, faces, _, _ = measure.marching_cubes(values, level=level, spacing=(spacing,) * 3)
    # scikit-image orders triangles for the gradient direction (increasing values = outside):
    # with negative-inside SDFs that faces outwards already; check and fix by signed volume.
    mesh = trimesh.Trimesh(verts + np.asarray(lo, float), faces[:, ::-1], process=True)
    if mesh.volume < 0:
        mesh.invert()
    return mesh


def extract_mesh(sdf: Callable[[np.ndarray], np.ndarray], lo, hi, resolution: int = 128, level: float = 0.0) -> trimesh.Trimesh:
    """The ``level`` surface of ``sdf`` ((N,3) metres -> (N,)) in the cube [lo, hi]."""
    values, spacing = evaluate_grid(sdf, lo, hi, resolution)
    return mesh_from_grid(values, np.asarray(lo, float), spacing, level)
