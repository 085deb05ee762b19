"""Mesh files."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from chord.io.atomic import atomic_path


def write_obj(path: str | Path, vertices: np.ndarray, faces: np.ndarray) -> Path:
    """Write a triangle mesh as Wavefront OBJ, atomically (temporary file + rename).

    Args:
        path: output file (.obj).
        vertices: (V,3) float; faces: (F,3) 0-based indices.
    Returns:
        the path written.
    """
    path = Path(path)
    if path.suffix.lower() != ".obj":
        raise ValueError(f"expected a .obj path, got {path}")
    vertices = np.asarray(vertices, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.int64)
    if vertices.ndim != 2 or vertices.shape[1] != 3 or faces.ndim != 2 or faces.shape[1] != 3:
        raise ValueError("vertices must be (V,3) and faces (F,3)")
    if faces.size and (faces.min() < 0 or faces.max() >= len(vertices)):
        raise ValueError("face indices out of range")
    with atomic_path(path) as tmp, open(tmp, "w") as f:
        f.write("# written by chord\n")
        np.savetxt(f, vertices, fmt="v %.6f %.6f %.6f")
        np.savetxt(f, faces + 1, fmt="f %d %d %d")
    return path


def read_obj(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """Read vertices (V,3) and triangular faces (F,3, 0-based) of an OBJ file (polygons fanned)."""
    vertices, faces = [], []
    with open(path) as f:
        for line in f:
            parts = line.split()
            if not parts:
                continue
            if parts[0] == "v":
                vertices.append([float(x) for x in parts[1:4]])
            elif parts[0] == "f":
                idx = [int(p.split("/")[0]) for p in parts[1:]]
                idx = [i - 1 if i > 0 else len(vertices) + i for i in idx]
                faces.extend([idx[0], idx[k], idx[k + 1]] for k in range(1, len(idx) - 1))
    return np.asarray(vertices, dtype=np.float64).reshape(-1, 3), np.asarray(faces, dtype=np.int64).reshape(-1, 3)
