"""Small triangle-mesh utilities (numpy): boundary loops, hole closing, volume, bounding sphere."""

from __future__ import annotations

import numpy as np


def boundary_loops(faces: np.ndarray) -> list[np.ndarray]:
    """Ordered boundary loops of a triangle mesh.

    Args:
        faces: (F,3) vertex indices, consistently oriented.
    Returns:
        list of (n,) vertex index arrays; each loop follows the boundary edges in the
        direction they have in their faces (v0 -> v1 -> ... -> v0).
    """
    edges = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    key = np.sort(edges, 1)
    _, inverse, counts = np.unique(key, axis=0, return_inverse=True, return_counts=True)
    boundary = edges[counts[inverse.ravel()] == 1]
    nxt = {int(a): int(b) for a, b in boundary}
    if len(nxt) != len(boundary):
        raise ValueError("mesh boundary is not a set of simple loops (a vertex starts two boundary edges)")
    loops, seen = [], set()
    for start in sorted(nxt):
        if start in seen:
            continue
        loop, v = [], start
        while v not in seen:
            seen.add(v)
            loop.append(v)
            v = nxt[v]
        loops.append(np.array(loop))
    return loops


def close_holes(faces: np.ndarray) -> np.ndarray:
    """Close every boundary loop with a fan from its first vertex (no new vertices).

    Suitable for near-planar, near-convex holes such as a hand's wrist opening. The cap
    triangles are oriented consistently with the rest of the mesh.

    Args:
        faces: (F,3) consistently oriented triangles.
    Returns:
        (F + sum(n_loop - 2), 3) triangles.
    """
    caps = []
    for loop in boundary_loops(faces):
        for i in range(1, len(loop) - 1):
            caps.append((loop[0], loop[i + 1], loop[i]))
    if not caps:
        return faces
    return np.concatenate([faces, np.asarray(caps, dtype=faces.dtype)])


def signed_volume(vertices: np.ndarray, faces: np.ndarray) -> float:
    """Enclosed volume of a closed mesh by the divergence theorem (positive if outward-facing).

    Args:
        vertices: (V,3); faces: (F,3).
    Returns:
        volume in the cube of the vertices' unit.
    """
    tri = vertices[faces].astype(np.float64)
    return float(np.einsum("fi,fi->f", tri[:, 0], np.cross(tri[:, 1], tri[:, 2])).sum() / 6.0)


def bounding_sphere(vertices: np.ndarray) -> tuple[np.ndarray, float]:
    """The sphere about the bounding box's centre that holds every vertex: ``(centre (3,), radius)``, the
    vertices' frame and unit. The cube meshes are extracted in (``chord.recon.pipeline.ReconConfig.cube_scale``)
    and G_S's far-field training samples (``chord.train.chord.ChordDataConfig.far_radius``) are measured in it."""
    v = np.asarray(vertices, np.float64)
    centre = (v.min(0) + v.max(0)) / 2
    return centre, float(np.linalg.norm(v - centre, axis=1).max())


def is_watertight(faces: np.ndarray) -> bool:
    """True if every edge is shared by exactly two faces, with opposite directions."""
    edges = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    directed = {tuple(e) for e in edges.tolist()}
    if len(directed) != len(edges):
        return False  # a directed edge repeats: inconsistent orientation or non-manifold
    return all((b, a) in directed for a, b in directed)
