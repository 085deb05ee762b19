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


def face_parts(faces: np.ndarray) -> np.ndarray:
    """(F,) label of the edge-connected part each face of an (F,3) triangle mesh belongs to (0, 1, ...)."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    faces = np.asarray(faces, dtype=np.int64)
    if len(faces) == 0:
        return np.zeros(0, dtype=np.int64)
    edges = np.sort(np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]]), axis=1)
    owner = np.tile(np.arange(len(faces)), 3)
    _, edge_id = np.unique(edges, axis=0, return_inverse=True)
    order = np.argsort(edge_id.ravel(), kind="stable")
    e, f = edge_id.ravel()[order], owner[order]
    same = e[1:] == e[:-1]  # consecutive faces sharing an edge
    graph = coo_matrix((np.ones(int(same.sum())), (f[:-1][same], f[1:][same])), shape=(len(faces), len(faces)))
    return connected_components(graph, directed=False)[1].astype(np.int64)


def drop_small_parts(vertices: np.ndarray, faces: np.ndarray, min_fraction: float) -> tuple[np.ndarray, np.ndarray]:
    """The mesh without its edge-connected parts whose area is below ``min_fraction`` of the whole
    mesh's: (V',3) vertices (unreferenced ones removed, order kept) and (F',3) faces. ``min_fraction``
    0 keeps everything; the largest part is always kept."""
    v, f = np.asarray(vertices), np.asarray(faces, dtype=np.int64)
    if min_fraction <= 0 or len(f) == 0:
        return v, f
    tri = v[f]
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    label = face_parts(f)
    part_area = np.bincount(label, weights=area)
    keep_part = (part_area >= min_fraction * part_area.sum()) | (np.arange(len(part_area)) == part_area.argmax())
    f = f[keep_part[label]]
    used = np.unique(f)
    remap = np.full(len(v), -1, dtype=np.int64)
    remap[used] = np.arange(len(used))
    return v[used], remap[f]
