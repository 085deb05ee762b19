"""Categorical object priors (CHORD Sec. 3.4): voxel mean, DeepSDF latent mean, Deep Implicit Templates.

>>> from chord.prior import build_prior, load_prior, load_shapes
>>> prior = build_prior("voxel", load_shapes("data/comic", "mug"), out="mug_voxel.prior")  # or "deepsdf", "dit"
>>> prior = load_prior("mug_voxel.prior")
>>> prior.mesh, prior.sdf(points), prior.vertices, prior.metadata

The methods are registered once, in :data:`chord.prior.methods.METHODS`.
"""

from __future__ import annotations

from chord.prior.base import PRIOR_VERSION, Prior, save_prior
from chord.prior.data import ShapeSet, load_shapes
from chord.prior.methods import METHODS, PriorMethod, build_prior, get_method, load_prior

__all__ = ["METHODS", "PRIOR_VERSION", "Prior", "PriorMethod", "ShapeSet", "build_prior", "get_method", "load_prior",
           "load_shapes", "save_prior"]
