"""First-hit ray casting against triangle meshes with Embree (via ``embreex``).

Exact (no rasterisation approximations), deterministic, needs no GL context and is safe
in forked worker processes. About 10 ms for 256^2 rays against 20k faces on one core.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from embreex import rtcore_scene
from embreex.mesh_construction import TriangleMesh


@dataclass
class RayHits:
    """First hits of N rays ``origin + t * direction``.

    Attributes:
        t: (N,) float64 ray parameter of the hit (``inf`` on a miss). With directions whose
            z component is 1 (camera rays from :func:`camera_rays`), ``t`` is the camera z.
        mesh_id: (N,) int32 index of the mesh hit, -1 on a miss.
        face_id: (N,) int32 face index within that mesh, -1 on a miss.
        bary: (N,3) float64 barycentric weights of the hit on the face's three vertices.
    """

    t: np.ndarray
    mesh_id: np.ndarray
    face_id: np.ndarray
    bary: np.ndarray

    @property
    def hit(self) -> np.ndarray:
        """(N,) bool, the ray hit something."""
        return self.mesh_id >= 0


class RayScene:
    """An Embree scene of one or more triangle meshes.

    Args:
        meshes: sequence of ``(vertices (V,3), faces (F,3))`` in one frame (the rays'
            frame). Mesh ``i`` reports ``mesh_id == i``.
    """

    def __init__(self, meshes: list[tuple[np.ndarray, np.ndarray]]):
        self._scene = rtcore_scene.EmbreeScene()
        self._geom_to_mesh: dict[int, int] = {}
        self.meshes = [(np.asarray(v, dtype=np.float64), np.asarray(f, dtype=np.int64)) for v, f in meshes]
        for i, (v, f) in enumerate(self.meshes):
            if len(f) == 0:
                continue
            TriangleMesh(self._scene, v[f].astype(np.float32))
            # Embree numbers the geometries of a fresh scene 0, 1, ... in attach order.
            self._geom_to_mesh[len(self._geom_to_mesh)] = i

    def cast(self, origins: np.ndarray, directions: np.ndarray, refine: bool = True) -> RayHits:
        """First hits of rays (N,3) origins and (N,3) directions (any length); ``refine=False`` keeps
        Embree's float32 ray parameter (enough to shade an image, not for exact depth maps)."""
        directions = np.ascontiguousarray(directions, dtype=np.float32)
        origins = np.ascontiguousarray(np.broadcast_to(origins, directions.shape), dtype=np.float32)
        n = len(directions)
        mesh_id = np.full(n, -1, dtype=np.int32)
        face_id = np.full(n, -1, dtype=np.int32)
        t = np.full(n, np.inf)
        bary = np.zeros((n, 3))
        if n == 0 or not self._geom_to_mesh:
            return RayHits(t, mesh_id, face_id, bary)
        out = self._scene.run(origins, directions, output=1)
        prim = np.asarray(out["primID"], dtype=np.int64)
        hit = prim >= 0
        geom = np.asarray(out["geomID"], dtype=np.int64)
        lut = np.full(max(self._geom_to_mesh) + 1, -1, dtype=np.int32)
        for g, m in self._geom_to_mesh.items():
            lut[g] = m
        mesh_id[hit] = lut[geom[hit]]
        face_id[hit] = prim[hit]
        u = np.asarray(out["u"], dtype=np.float64)
        v = np.asarray(out["v"], dtype=np.float64)
        bary[hit] = np.stack([1.0 - u[hit] - v[hit], u[hit], v[hit]], axis=1)
        t[hit] = np.asarray(out["tfar"], dtype=np.float64)[hit]
        # Refine t in float64 from the hit triangle's plane (Embree works in float32).
        if refine and hit.any():
            refined = self._refine_t(origins[hit], directions[hit], mesh_id[hit], face_id[hit])
            t[hit] = np.where(np.isfinite(refined), refined, t[hit])
        return RayHits(t, mesh_id, face_id, bary)

    def occluded(self, origins: np.ndarray, directions: np.ndarray, max_t: np.ndarray) -> np.ndarray:
        """(N,) bool: something lies on the segment ``origin + t * direction``, ``0 <= t < max_t``.

        An Embree occlusion query (any hit, no hit record): about three times cheaper than
        :meth:`cast`, and all a shadow ray needs.
        """
        if len(origins) == 0 or not self._geom_to_mesh:
            return np.zeros(len(origins), dtype=bool)
        out = self._scene.run(
            np.ascontiguousarray(origins, dtype=np.float32),
            np.ascontiguousarray(directions, dtype=np.float32),
            dists=np.minimum(max_t, 1e30).astype(np.float32),
            query="OCCLUDED",
        )
        return np.asarray(out) >= 0

    def _refine_t(self, origins, directions, mesh_id, face_id) -> np.ndarray:
        """Exact ray parameter of the hit: intersect the ray with the hit face's plane."""
        o = origins.astype(np.float64)
        d = directions.astype(np.float64)
        t = np.empty(len(o))
        for i in np.unique(mesh_id):
            sel = mesh_id == i
            v, f = self.meshes[i]
            tri = v[f[face_id[sel]]]  # (n,3,3)
            n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
            denom = np.einsum("ij,ij->i", n, d[sel])
            num = np.einsum("ij,ij->i", n, tri[:, 0] - o[sel])
            with np.errstate(divide="ignore", invalid="ignore"):
                t[sel] = np.where(np.abs(denom) > 1e-20, num / denom, np.nan)
        return t


def camera_rays(K: np.ndarray, height: int, width: int, pixels: np.ndarray | None = None) -> np.ndarray:
    """Directions (H*W,3) through every pixel centre, camera frame, z component 1; or (N,3) through
    the pixels of the flat indices ``pixels`` (N,) alone.

    Row-major: ray ``i * width + j`` goes through pixel (row i, column j), i.e. the
    continuous coordinates ``(j + 0.5, i + 0.5)``. Computed as ``K^-1 (u, v, 1)`` written out term by
    term: the same numbers as the matrix product, several times faster than numpy's (N,3) @ (3,3).
    """
    inv = np.linalg.inv(np.asarray(K, dtype=np.float64))
    idx = np.arange(height * width) if pixels is None else np.asarray(pixels)
    rows, cols = np.divmod(idx, width)
    u, v = cols + 0.5, rows + 0.5
    return np.stack([u * inv[i, 0] + v * inv[i, 1] + inv[i, 2] for i in range(3)], axis=1)
