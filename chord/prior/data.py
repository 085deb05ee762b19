"""The shapes a prior learns from: a category's instances in a chord dataset.

Only the split asked for is read (``chord prior build`` uses ``"train"``), so test
instances never shape the prior. Learned priors work in a normalised frame: the
canonical frame divided by :attr:`ShapeSet.scale` (the largest bounding radius of the
training instances, times :data:`SCALE_MARGIN`), so every training shape lies inside the
unit sphere, as DeepSDF and Deep Implicit Templates assume.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import trimesh

from chord.data import comic_format as fmt
from chord.objects.categories import get_category

SCALE_MARGIN = 1.03


@dataclass
class ShapeSet:
    """Instances of one category (canonical frame, metres).

    Attributes:
        category: category name; instance_ids: their ids.
        meshes: one trimesh per instance.
        sdf_points: per instance (N_i,3) float32 SDF sample points; sdf: per instance (N_i,).
        scale: metres per normalised unit (see the module docstring).
    """

    category: str
    instance_ids: list[str]
    meshes: list[trimesh.Trimesh]
    sdf_points: list[np.ndarray]
    sdf: list[np.ndarray]
    scale: float

    def __len__(self) -> int:
        return len(self.instance_ids)

    @property
    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """(lo, hi) corners of the box holding every instance."""
        lo = np.min([m.bounds[0] for m in self.meshes], axis=0)
        hi = np.max([m.bounds[1] for m in self.meshes], axis=0)
        return lo, hi


def bounding_scale(meshes: list[trimesh.Trimesh]) -> float:
    """:data:`SCALE_MARGIN` x the largest distance of a vertex from the origin (m)."""
    return SCALE_MARGIN * float(max(np.linalg.norm(m.vertices, axis=1).max() for m in meshes))


def shape_set(category: str, meshes, sdf_points, sdf, instance_ids=None, scale: float | None = None) -> ShapeSet:
    """A :class:`ShapeSet` from arrays (``scale`` from the meshes when not given)."""
    ids = list(instance_ids) if instance_ids is not None else [f"{category}-{i:05d}" for i in range(len(meshes))]
    return ShapeSet(
        get_category(category).name,
        ids,
        list(meshes),
        [np.asarray(p, np.float32) for p in sdf_points],
        [np.asarray(s, np.float32) for s in sdf],
        bounding_scale(meshes) if scale is None else float(scale),
    )


def load_shapes(data_dir: str | Path, category: str, split: str = "train") -> ShapeSet:
    """The ``split`` instances of ``category`` in a chord dataset (meshes and SDF samples).

    Raises:
        ValueError: the dataset has no such instance (the message names the category, split
            and dataset); errors of the files name the file.
    """
    root = Path(data_dir)
    manifest = fmt.read_manifest(root)
    cat = get_category(category).name
    if split not in manifest["splits"]:
        raise ValueError(f"{root}: no split {split!r} (has {sorted(manifest['splits'])})")
    ids = [i for i in manifest["splits"][split] if i.rsplit("-", 1)[0] == cat]
    if not ids:
        raise ValueError(f"{root}: no {cat} instances in the {split} split (categories: {manifest['config']['categories']})")
    meshes, points, values = [], [], []
    for iid in ids:
        d = fmt.read_npz(fmt.instance_path(root, iid), fmt.INSTANCE_ARRAYS)
        meshes.append(trimesh.Trimesh(d["vertices"], d["faces"], process=False))
        points.append(d["sdf_points"])
        values.append(d["sdf"])
    return shape_set(cat, meshes, points, values, ids)
