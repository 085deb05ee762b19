"""Extracting the zero level set of an SDF callable on a regular grid (marching cubes).

Three ways, one grid convention (a cube [lo, lo + cells * step], ``cells + 1`` points per
axis, x the first array axis): :func:`extract_mesh` (one dense grid), :func:`extract_mesh_fitted`
(a grid fitted to the surface's box, for thin shapes) and :func:`extract_mesh_coarse_to_fine`
(CHORD's inference: a coarse grid, then finer levels only where the surface can be).
Every SDF call goes through :func:`evaluate_points`, in chunks of :data:`POINT_BATCH`.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import torch
import torch.nn.functional as F
import trimesh
from skimage import measure

POINT_BATCH = 65536
"""Points per SDF call when a grid or point set is evaluated (the one chunk size of chord)."""


def evaluate_points(sdf: Callable[[np.ndarray], np.ndarray], points: np.ndarray, batch: int = POINT_BATCH) -> np.ndarray:
    """``sdf`` over (N,3) points in chunks of ``batch``: (N,) float64."""
    points = np.asarray(points)
    if len(points) == 0:
        return np.zeros(0)
    return np.concatenate([np.asarray(sdf(points[i : i + batch]), dtype=np.float64).reshape(-1)
                           for i in range(0, len(points), batch)])


def grid_points(lo: np.ndarray, hi: np.ndarray, resolution: int) -> tuple[np.ndarray, float]:
    """(R^3,3) grid points of the cube [lo, hi] (the larger side sets the spacing) and the spacing."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    spacing = float((hi - lo).max() / (resolution - 1))
    axes = [lo[i] + spacing * np.arange(resolution) for i in range(3)]
    return np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3), spacing


def evaluate_grid(sdf: Callable[[np.ndarray], np.ndarray], lo, hi, resolution: int, batch: int = POINT_BATCH) -> tuple[np.ndarray, float]:
    """SDF values (R,R,R) on the grid of :func:`grid_points` (evaluated in batches) and the spacing."""
    pts, spacing = grid_points(lo, hi, resolution)
    return evaluate_points(sdf, pts, batch).reshape(resolution, resolution, resolution), spacing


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
    fine = evaluate_points(sdf, pts)
    return mesh_from_grid(fine.reshape((resolution,) * 3), lo, (hi - lo) / (resolution - 1), level)


@dataclass
class CoarseToFine:
    """What :func:`extract_mesh_coarse_to_fine` found.

    Attributes:
        mesh: the surface (outward faces, the SDF's frame, metres), or None where the finest
            grid has no crossing of the level (no surface).
        queries: SDF evaluations made, all levels together.
        cells: cells per axis of the finest grid; step: its spacing (m).
        dense_queries: what one dense grid of that resolution would cost, ``(cells + 1)^3``.
    """

    mesh: trimesh.Trimesh | None
    queries: int
    cells: int
    step: float

    @property
    def dense_queries(self) -> int:
        return (self.cells + 1) ** 3


def _cell_corners(values: np.ndarray) -> np.ndarray:
    """(n+1)^3 grid values -> (8,n,n,n) the values at each cell's corners."""
    return np.stack([values[a : a + values.shape[0] - 1, b : b + values.shape[1] - 1, c : c + values.shape[2] - 1]
                     for a in (0, 1) for b in (0, 1) for c in (0, 1)])


def surface_cells(values: np.ndarray, step: float, level: float = 0.0, margin: float = 1.0) -> np.ndarray:
    """(n,n,n) bool: the cells of a (n+1)^3 grid that the ``level`` set can cross.

    A cell is kept if its corners straddle the level or one corner is within ``margin`` cell
    diagonals of it. For an exact distance field ``margin=0.5`` (half a diagonal: every point
    of a cell is that close to a corner) already misses no surface; learned SDFs are only
    roughly metric, hence the default of one diagonal.
    """
    corners = _cell_corners(values - level)
    straddle = (corners.min(0) <= 0) & (corners.max(0) >= 0)
    return straddle | (np.abs(corners).min(0) <= margin * np.sqrt(3.0) * step)


def extract_mesh_coarse_to_fine(sdf: Callable[[np.ndarray], np.ndarray], lo, hi, coarse: int = 32, levels: int = 1,
                                level: float = 0.0, margin: float = 1.0) -> CoarseToFine:
    """CHORD's coarse-to-fine surface extraction (Appendix A) of an SDF callable in the cube [lo, hi].

    A ``coarse``-cell grid (``(coarse+1)^3`` points, the larger side of [lo, hi] sets the step)
    is evaluated everywhere; each of ``levels`` refinements halves the step and evaluates the
    SDF only at the new points of the cells :func:`surface_cells` keeps, the rest of the finer
    grid taking the trilinear interpolation of the coarser one (same-sign corners, so no
    surface appears there). Marching cubes then runs on the finest grid
    (``coarse * 2^levels`` cells). Where the kept cells hold the whole surface, the mesh is the
    dense grid's of the same resolution, vertex for vertex, at a fraction of the queries.

    Args:
        sdf: (N,3) points -> (N,) signed distances (negative inside), the frame of lo, hi.
        coarse: cells per axis of the first grid (the paper's 32); levels: refinements
            (1: the paper's 64^3); margin: see :func:`surface_cells`.
    """
    return extract_meshes_coarse_to_fine(lambda pts: [evaluate_points(sdf, p) for p in pts], [(lo, hi)], coarse,
                                         levels, level, margin)[0]


def extract_meshes_coarse_to_fine(sdf_many: Callable[[list[np.ndarray]], list[np.ndarray]], boxes, coarse: int = 32,
                                  levels: int = 1, level: float = 0.0, margin: float = 1.0) -> list[CoarseToFine]:
    """:func:`extract_mesh_coarse_to_fine` of several SDFs at once, level by level.

    ``sdf_many([points_0 (N_0,3), points_1, ...]) -> [sdf_0 (N_0,), ...]`` gets every object's
    queries of a level in one call (a network evaluates them as one batch); ``boxes`` is one
    ``(lo, hi)`` cube per object.
    """
    if coarse < 1 or levels < 0:
        raise ValueError(f"need coarse >= 1 and levels >= 0, got coarse={coarse}, levels={levels}")
    los = [np.asarray(lo, float) for lo, _ in boxes]
    steps = [float((np.asarray(hi, float) - lo).max() / coarse) for lo, (_, hi) in zip(los, boxes, strict=True)]
    grids = [grid_points(lo, lo + coarse * step, coarse + 1)[0] for lo, step in zip(los, steps, strict=True)]
    values = [np.asarray(v, np.float64).reshape((coarse + 1,) * 3) for v in sdf_many(grids)]
    queries, cells = [v.size for v in values], coarse
    for _ in range(levels):
        todo_points, todo_index, fines = [], [], []
        for k, v in enumerate(values):
            keep = surface_cells(v, steps[k], level, margin)
            fine = F.interpolate(torch.from_numpy(v)[None, None], size=(2 * cells + 1,) * 3, mode="trilinear",
                                 align_corners=True)[0, 0].numpy()
            todo = np.zeros(fine.shape, bool)
            for a in range(3):  # the 3^3 fine points of every kept coarse cell
                for b in range(3):
                    for c in range(3):
                        todo[a : a + 2 * cells : 2, b : b + 2 * cells : 2, c : c + 2 * cells : 2] |= keep
            todo[::2, ::2, ::2] = False  # the coarse points are known already
            idx = np.argwhere(todo)
            steps[k] /= 2
            todo_points.append(los[k] + idx * steps[k])
            todo_index.append(idx)
            fines.append(fine)
        for k, new in enumerate(sdf_many(todo_points)):
            fines[k][tuple(todo_index[k].T)] = np.asarray(new, np.float64).reshape(-1)
            queries[k] += len(todo_index[k])
        values, cells = fines, 2 * cells
    out = []
    for k, v in enumerate(values):
        try:
            mesh = mesh_from_grid(v, los[k], steps[k], level)
        except ValueError:
            mesh = None
        out.append(CoarseToFine(mesh, queries[k], cells, steps[k]))
    return out
