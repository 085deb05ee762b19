"""Chamfer distance and F-score between surfaces, chord's evaluation protocol.

Protocol (pinned, docs/conventions.md): 30,000 points sampled uniformly (by area) on each
surface, in the frame the meshes are given in, no alignment;
``CD = mean_p min_q |p - q|^2 + mean_q min_p |q - p|^2``, reported in mm^2 (the paper's
tables use units of 10 mm^2: divide by 10). F-score at a threshold ``tau``: the harmonic
mean of precision (fraction of predicted points within ``tau`` of the target) and recall.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import trimesh
from scipy.spatial import cKDTree

from chord.objects.sdf import sample_surface_points

N_POINTS = 30_000


@dataclass
class SurfaceDistances:
    """Chamfer distance (mm^2) and F-scores (at 5 and 10 mm) of a prediction against a target."""

    chamfer_mm2: float
    fscore_5mm: float
    fscore_10mm: float


def surface_points(mesh: trimesh.Trimesh, n: int = N_POINTS, seed: int = 0) -> np.ndarray:
    """(n,3) points uniformly distributed on the mesh surface (seeded)."""
    return sample_surface_points(np.asarray(mesh.vertices), np.asarray(mesh.faces), n, np.random.default_rng(seed))


def point_distances(pred: np.ndarray, target: np.ndarray) -> SurfaceDistances:
    """Chamfer distance and F-scores between two point sets (N,3) and (M,3) in metres."""
    d_pt, _ = cKDTree(target).query(pred)
    d_tp, _ = cKDTree(pred).query(target)
    cd = (np.mean(d_pt**2) + np.mean(d_tp**2)) * 1e6

    def fscore(tau: float) -> float:
        p, r = np.mean(d_pt < tau), np.mean(d_tp < tau)
        return float(2 * p * r / (p + r)) if p + r > 0 else 0.0

    return SurfaceDistances(float(cd), fscore(0.005), fscore(0.010))


def surface_distances(pred: trimesh.Trimesh, target: trimesh.Trimesh, n: int = N_POINTS, seed: int = 0) -> SurfaceDistances:
    """The protocol's CD and F-scores between two meshes (same frame, metres)."""
    return point_distances(surface_points(pred, n, seed), surface_points(target, n, seed + 1))


def chamfer_mm2(pred: trimesh.Trimesh, target: trimesh.Trimesh, n: int = N_POINTS, seed: int = 0) -> float:
    """Chamfer distance in mm^2 (see the module docstring)."""
    return surface_distances(pred, target, n, seed).chamfer_mm2
