"""Categorical object priors (CHORD Sec. 3.4): voxel mean, DeepSDF latent mean, Deep Implicit Templates.

>>> from chord.prior import build_prior, load_prior
>>> prior = build_prior("voxel", load_shapes("data/comic", "mug"))   # or "deepsdf", "dit"
>>> prior.save("mug_voxel.prior"); prior = load_prior("mug_voxel.prior")
>>> prior.mesh, prior.sdf(points), prior.vertices, prior.metadata
"""

from __future__ import annotations

import time
from pathlib import Path

from chord.prior.base import METHODS, PRIOR_VERSION, Prior, load_prior, save_prior
from chord.prior.data import ShapeSet, load_shapes


def _module(method: str):
    if method == "voxel":
        from chord.prior import voxel as m
    elif method == "deepsdf":
        from chord.prior import deepsdf as m
    elif method == "dit":
        from chord.prior import dit as m
    else:
        raise ValueError(f"unknown prior method {method!r}; choose one of {METHODS}")
    return m


def config_class(method: str):
    """The method's config dataclass (``VoxelConfig``, ``DeepSDFConfig``, ``DITConfig``)."""
    module = _module(method)  # unknown methods: a clear ValueError
    return getattr(module, {"voxel": "VoxelConfig", "deepsdf": "DeepSDFConfig", "dit": "DITConfig"}[method])


def build_prior(
    method: str,
    shapes: ShapeSet,
    out: str | Path | None = None,
    seed: int = 0,
    progress: bool = True,
    checkpoint_dir: str | Path | None = None,
    **config,
) -> Prior:
    """Build a prior of ``method`` from ``shapes`` (a category's training instances).

    Args:
        method: ``"voxel"``, ``"deepsdf"`` or ``"dit"``.
        shapes: the training instances (:func:`load_shapes`).
        out: write the prior file here (atomically) when given.
        seed: seeds every random choice of the build.
        progress: progress bars.
        checkpoint_dir: learned methods save (and resume from) training checkpoints here.
        **config: overrides of the method's config fields.
    Returns:
        The :class:`Prior` (as :func:`load_prior` would read it back).
    """
    m = _module(method)
    cfg = config_class(method)(**config)
    start = time.time()
    mesh, payload, extra = m.build(shapes, cfg, seed=seed, progress=progress, checkpoint_dir=checkpoint_dir)
    metadata = {
        "method": method,
        "category": shapes.category,
        "training_instances": list(shapes.instance_ids),
        "scale_m": shapes.scale,
        "seed": seed,
        "seconds": round(time.time() - start, 2),
        **extra,
    }
    if out is not None:
        save_prior(out, method, shapes.category, mesh, metadata, payload)
        return load_prior(out)
    return Prior(method, shapes.category, mesh.vertices.copy(), mesh.faces.copy(), metadata, m.sdf_from_payload(payload))


__all__ = ["METHODS", "PRIOR_VERSION", "Prior", "ShapeSet", "build_prior", "config_class", "load_prior", "load_shapes", "save_prior"]
