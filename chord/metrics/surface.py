"""How clean a reconstructed surface is, beside how close (:mod:`chord.metrics.chamfer`).

* **Normal consistency** (Occupancy Networks, Mescheder et al. 2019): the mean ``|n_p . n_q|`` of
  the face normals at each sampled point ``p`` of one surface and at its nearest sampled point ``q``
  of the other, averaged over both directions; 1 for surfaces that agree in orientation
  everywhere, lower for bumpy, bubbly or wrongly oriented ones. The absolute value makes it
  independent of which way the faces are wound. Sampling as the Chamfer protocol: 30,000
  points per surface by area, in the frame the meshes are given in, no alignment.
* **Topology**: the edge-connected face components and the holes (boundary loops, curves of
  edges used by one face only) of one mesh, and whether it is one watertight component (every
  edge shared by exactly two faces), which a hand-held object's surface is.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import trimesh
from scipy.spatial import cKDTree

from chord.metrics.chamfer import N_POINTS
from chord.objects.canonical import boundary_loop_count, face_components
from chord.objects.sdf import sample_surface


def _points_and_normals(mesh: trimesh.Trimesh, n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    V, F = np.asarray(mesh.vertices, np.float64), np.asarray(mesh.faces)
    points, face = sample_surface(V, F, n, np.random.default_rng(seed))
    tri = V[F[face]]
    normal = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    return points, normal / np.maximum(np.linalg.norm(normal, axis=1, keepdims=True), 1e-30)


def normal_consistency(pred: trimesh.Trimesh, target: trimesh.Trimesh, n: int = N_POINTS, seed: int = 0) -> float:
    """Normal consistency in [0, 1] of two meshes in one frame (see the module docstring).

    Raises:
        ValueError: a mesh with no surface area.
    """
    p, n_p = _points_and_normals(pred, n, seed)
    q, n_q = _points_and_normals(target, n, seed + 1)
    to_q = cKDTree(q).query(p)[1]
    to_p = cKDTree(p).query(q)[1]
    return float(0.5 * (np.abs((n_p * n_q[to_q]).sum(1)).mean() + np.abs((n_q * n_p[to_p]).sum(1)).mean()))


@dataclass(frozen=True)
class MeshTopology:
    """Components, holes and closedness of one mesh (see the module docstring)."""

    components: int
    holes: int
    watertight: bool

    @property
    def one_watertight_component(self) -> bool:
        return self.components == 1 and self.watertight


def mesh_topology(mesh: trimesh.Trimesh) -> MeshTopology:
    """:class:`MeshTopology` of ``mesh``, after merging its coincident vertices and dropping its faces of
    zero area (marching cubes and half-precision weights leave slivers that are no surface: counted, each
    would be a component and two boundary edges); an empty mesh has 0 components and is not watertight."""
    mesh = trimesh.Trimesh(np.asarray(mesh.vertices), np.asarray(mesh.faces), process=True)
    mesh.update_faces(mesh.nondegenerate_faces(height=1e-12))
    mesh.remove_unreferenced_vertices()
    if len(mesh.faces) == 0:
        return MeshTopology(0, 0, False)
    return MeshTopology(int(face_components(mesh)[0]), boundary_loop_count(mesh), bool(mesh.is_watertight))
