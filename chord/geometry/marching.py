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


def mesh_from_grid(values: np.ndarray, lo: np.ndarray, spacing, level: float = 0.0) -> trimesh.Trimesh:
    """Marching cubes of a grid (values negative inside); outward-facing triangles, metres.

    ``spacing``: one grid step for all axes or three (an anisotropic grid).

    Raises:
        ValueError: the grid has no crossing of ``level`` (no surface).
    """
    if not (values.min() < level < values.max()):
        raise ValueError(f"the SDF has no {level} level set inside the grid (range {values.min():.4g}..{values.max():.4g})")
    steps = tuple(float(x) for x in np.broadcast_to(np.asarray(spacing, float), (3,)))
    verts, faces, _, _ = measure.marching_cubes(values, level=level, spacing=steps)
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


def extract_mesh_fitted(sdf: Callable[[np.ndarray], np.ndarray], lo, hi, resolution: int = 128, level: float = 0.0,
                        coarse: int = 32) -> trimesh.Trimesh:
    """The ``level`` surface of ``sdf`` in [lo, hi] on a grid fitted to the surface's box.

    Two passes: a ``coarse``^3 cubic grid over [lo, hi] finds the cells within one cell
    diagonal of the level set; the fine grid has ``resolution`` points along EVERY axis of
    their bounding box (grown by one coarse cell, clipped to [lo, hi]). A thin shape (a knife
    blade 2 mm thick in a 25 cm cube) thus gets fine steps across its thin axes, which one
    cubic grid of the same size (2.6 mm steps) would step over.

    Raises:
        ValueError: no ``level`` crossing (no surface).
    """
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    values, step = evaluate_grid(sdf, lo, hi, coarse)
    near = np.argwhere(np.abs(values - level) <= np.sqrt(3.0) * step)
    if len(near):
        box_lo = np.maximum(lo, lo + (near.min(0) - 1) * step)
        box_hi = np.minimum(hi, lo + (near.max(0) + 1) * step)
        box_hi = np.maximum(box_hi, box_lo + step)  # a degenerate box keeps one coarse cell
        lo, hi = box_lo, box_hi
    axes = [np.linspace(lo[i], hi[i], resolution) for i in range(3)]
    pts = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
    fine = np.concatenate([np.asarray(sdf(pts[i : i + 65536]), dtype=np.float64).reshape(-1)
                           for i in range(0, len(pts), 65536)])
    return mesh_from_grid(fine.reshape((resolution,) * 3), lo, (hi - lo) / (resolution - 1), level)
