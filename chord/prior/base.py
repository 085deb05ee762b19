"""The prior file and the :class:`Prior` object every method produces.

A prior file is a ``torch.save`` of plain containers (tensors, numbers, strings, lists,
dicts), read back with ``torch.load(..., weights_only=True)``::

    {"format": "chord-prior", "version": 1, "method": "voxel" | "deepsdf" | "dit",
     "category": str, "vertices": (V,3) float64, "faces": (F,3) int64,
     "metadata": {...},        # training instances, config, seed, seconds, scale, ...
     "payload": {...}}         # what the method needs to evaluate its SDF

The mesh is the prior's surface in the category's canonical frame (metres); CHORD anchors
its latent codes on its vertices.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch
import trimesh

from chord.io.atomic import atomic_path
from chord.io.checksum import content_sha256
from chord.io.torch_file import read_torch_file, require_finite_tensors

PRIOR_FORMAT = "chord-prior"
PRIOR_VERSION = 1
BUILD_TIME_METADATA = ("seconds",)
"""Metadata that differs between two otherwise identical builds (wall time); :func:`prior_fingerprint` leaves it out."""


@dataclass
class Prior:
    """A categorical object prior.

    Attributes:
        method: its method's name (:data:`chord.prior.methods.METHODS`); category: its category.
        vertices: (V,3) float64 prior mesh vertices, canonical frame, metres; faces (F,3).
        metadata: method, category, training instances, config, seed, timings, ...
        sdf_fn: callable (N,3) torch points (m) -> (N,) signed distances (m), differentiable.
    """

    method: str
    category: str
    vertices: np.ndarray
    faces: np.ndarray
    metadata: dict
    sdf_fn: Callable[[torch.Tensor], torch.Tensor] = field(repr=False)

    @property
    def mesh(self) -> trimesh.Trimesh:
        return trimesh.Trimesh(self.vertices, self.faces, process=False)

    def sdf(self, points) -> np.ndarray:
        """Signed distances (N,) in metres at (N,3) canonical-frame points (numpy or torch)."""
        with torch.no_grad():
            p = torch.as_tensor(np.asarray(points), dtype=torch.float32)
            return self.sdf_fn(p).double().numpy()


def save_prior(path: str | Path, method: str, category: str, mesh: trimesh.Trimesh, metadata: dict, payload: dict) -> Path:
    """Write a prior file atomically (see the module docstring)."""
    data = {
        "format": PRIOR_FORMAT,
        "version": PRIOR_VERSION,
        "method": method,
        "category": category,
        "vertices": torch.as_tensor(np.asarray(mesh.vertices, dtype=np.float64)),
        "faces": torch.as_tensor(np.asarray(mesh.faces, dtype=np.int64)),
        "metadata": metadata,
        "payload": payload,
    }
    path = Path(path)
    with atomic_path(path) as tmp:
        torch.save(data, tmp)
    return path


def read_prior_file(path: str | Path) -> dict:
    """The checked contents of a prior file (``format``, ``version``, ``method``, ``vertices``, ...).

    Raises:
        FileNotFoundError: no such file. ValueError: not a prior file, or a format version
            this chord cannot read (the message names the file and both versions).
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such prior file")
    data = read_torch_file(path, "chord prior file")
    if not isinstance(data, dict) or data.get("format") != PRIOR_FORMAT:
        raise ValueError(f"{path}: not a chord prior file (format {data.get('format') if isinstance(data, dict) else None!r})")
    version = data.get("version")
    if not isinstance(version, int) or not 1 <= version <= PRIOR_VERSION:
        raise ValueError(
            f"{path}: prior format version {version!r} is unknown or newer than this chord reads (1..{PRIOR_VERSION}); "
            "upgrade chord or rebuild the prior"
        )
    missing = [k for k in ("method", "category", "vertices", "faces", "metadata", "payload") if k not in data]
    if missing:
        raise ValueError(f"{path}: prior file lacks {missing}")
    require_finite_tensors({"vertices": data["vertices"], "payload": data["payload"]}, path)
    return data


def prior_fingerprint(path: str | Path) -> str:
    """The hex SHA-256 of what a prior file holds, without its build time (:data:`BUILD_TIME_METADATA`).

    Two builds from the same data, config, seed and library versions give the same fingerprint, though their
    files' bytes differ (each stores its own ``seconds``). Raises as :func:`read_prior_file`.
    """
    data = read_prior_file(path)
    data["metadata"] = {k: v for k, v in data["metadata"].items() if k not in BUILD_TIME_METADATA}
    return content_sha256(data)


def remesh(mesh: trimesh.Trimesh, resolution: int) -> trimesh.Trimesh:
    """The same surface re-extracted by marching cubes at ``resolution`` points per axis of its box
    (a light copy of a dense mesh: the 78k-face DIT mug template has 17k faces at 40)."""
    from chord.geometry.marching import extract_mesh_fitted
    from chord.objects.sdf import MeshSDF

    lo, hi = np.asarray(mesh.bounds, float)
    pad = 0.05 * (hi - lo).max()
    return extract_mesh_fitted(MeshSDF(mesh).signed_distance, lo - pad, hi + pad, resolution)


def prior_meshes(folder: str | Path, method: str, categories: list[str] | tuple[str, ...],
                 resolution: int = 0) -> dict[str, trimesh.Trimesh]:
    """The prior surfaces ``FOLDER/<category>_<method>.prior`` of ``categories`` (canonical frame, metres),
    re-extracted at ``resolution`` (:func:`remesh`; 0: as stored).

    Raises:
        FileNotFoundError: a category's file is missing (the message says how to build it).
        ValueError: a file that is not a prior, or a prior of another method or category.
    """
    out = {}
    for category in categories:
        path = Path(folder) / f"{category}_{method}.prior"
        if not path.is_file():
            raise FileNotFoundError(f"{path}: no {method} prior of {category}; build it with `chord prior build "
                                    f"--category {category} --method {method} --data DIR --out {path}`")
        data = read_prior_file(path)
        if data["method"] != method or data["category"] != category:
            raise ValueError(f"{path}: holds the {data['method']} prior of {data['category']}, "
                             f"not the {method} prior of {category}")
        mesh = trimesh.Trimesh(data["vertices"].numpy(), data["faces"].numpy(), process=False)
        out[category] = remesh(mesh, resolution) if resolution else mesh
    return out
