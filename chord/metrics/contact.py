"""Hand-object interpenetration, chord's evaluation protocol (docs/conventions.md).

* Penetration depth (PD, cm): the largest distance from a hand vertex inside the object to
  the object's surface; 0 when no hand vertex is inside.
* Intersection volume (PV, cm^3): both meshes voxelised on one grid of ``voxel_cm`` steps
  (default 0.5 cm, as in ObMan's protocol) over the overlap of their bounding boxes; a voxel
  counts when its centre is inside both (generalised winding number > 0.5), and PV is their
  number times the voxel volume.

Meshes are in one frame (the camera's), metres.
"""

from __future__ import annotations

import numpy as np
import trimesh

from chord.objects.sdf import MeshSDF

VOXEL_CM = 0.5


def penetration_depth_cm(hand_vertices: np.ndarray, obj: trimesh.Trimesh) -> float:
    """PD: the deepest (N,3) hand vertex inside ``obj``, cm."""
    sdf = MeshSDF(obj).signed_distance(np.asarray(hand_vertices, np.float64))
    return float(max(0.0, -sdf.min()) * 100) if len(sdf) else 0.0


def intersection_volume_cm3(hand: trimesh.Trimesh, obj: trimesh.Trimesh, voxel_cm: float = VOXEL_CM) -> float:
    """PV: the volume inside both meshes on a ``voxel_cm`` grid, cm^3."""
    lo = np.maximum(hand.bounds[0], obj.bounds[0])
    hi = np.minimum(hand.bounds[1], obj.bounds[1])
    if np.any(hi <= lo):
        return 0.0
    step = voxel_cm / 100
    axes = [np.arange(lo[i] + step / 2, hi[i], step) for i in range(3)]
    if any(len(a) == 0 for a in axes):
        return 0.0
    centres = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
    inside = MeshSDF(hand).inside(centres)
    if inside.any():
        inside[inside] = MeshSDF(obj).inside(centres[inside])
    return float(inside.sum() * voxel_cm**3)
