"""The public datasets' test splits as ``chord eval chord`` / ``chord bench --table F`` reads them.

``chord bench --table F --dataset oakink|dexycb --root PATH`` evaluates CHORD (trained on
chord's data, ``--data``) on the test split of a local copy of OakInk-Image or DexYCB (setup
s0) through their loaders (:mod:`chord.data.oakink`, :mod:`chord.data.dexycb`), per category.
Two things differ from chord's own data, and :class:`PublicTestSet` supplies them:

* The prior's pose. The object models' frames follow no category convention, so each
  sample carries ``T_cam_prior = T_cam_obj @ T_obj_prior``, the prior fitted once per instance
  by :func:`chord.prior.register.prior_pose_on_mesh` (axis-aligned orientation and box centre).
* The hand. The datasets' hand parameters are MANO's; +GT.pose fits the hand model to the true
  21 keypoints instead (:func:`chord.recon.pipeline.estimate_from_keypoints`).

Samples come in the loaders' crops (``size`` pixels around the hand, intrinsics adjusted).
"""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import torch
import trimesh

from chord.prior.register import prior_pose_on_mesh

DATASETS = ("oakink", "dexycb")
"""The public datasets Table F evaluates on (besides chord's own data)."""


def open_loader(name: str, root: str | Path, categories: list[str], size: int = 256):
    """The test split of dataset ``name`` at ``root`` (chord's categories ``categories``; no SDF samples).

    Raises:
        ValueError: an unknown dataset name. FileNotFoundError: (from the loader) a missing folder or file.
    """
    with warnings.catch_warnings():  # without a MANO file the loaders warn that hand vertices are left out
        warnings.filterwarnings("ignore", message=".*MANO is not configured.*")
        if name == "oakink":
            from chord.data.oakink import OakInkImage

            return OakInkImage(root, "test", size=size, sdf_points=0, categories=categories)
        if name == "dexycb":
            from chord.data.dexycb import DexYCB

            return DexYCB(root, "test", size=size, sdf_points=0, categories=categories)
    raise ValueError(f"unknown public dataset {name!r}; choose one of {', '.join(DATASETS)}")


class PublicTestSet:
    """A public loader's samples with ``T_cam_prior`` (see the module docstring).

    Args:
        loader: an opened loader (:func:`open_loader`): ``len``, indexing to chord's sample dict,
            ``instance_mesh(instance_id)`` in its model frame (m).
        priors: the category priors (canonical frames, m) by category name.
    """

    def __init__(self, loader, priors: dict[str, trimesh.Trimesh]):
        self.loader, self.priors = loader, priors
        self._T_obj_prior: dict[str, np.ndarray] = {}

    def __len__(self) -> int:
        return len(self.loader)

    def instance_mesh(self, instance_id: str) -> trimesh.Trimesh:
        """A copy of the instance's mesh in its model frame (the loaders cache theirs; callers may move it)."""
        return self.loader.instance_mesh(instance_id).copy()

    def T_obj_prior(self, instance_id: str, category: str) -> np.ndarray:
        """(4,4) the prior of ``category`` fitted on the instance's mesh, its frame (cached per instance)."""
        if instance_id not in self._T_obj_prior:
            if category not in self.priors:
                raise ValueError(f"no prior of {category!r} (the model knows {', '.join(self.priors)})")
            self._T_obj_prior[instance_id] = prior_pose_on_mesh(self.priors[category], self.instance_mesh(instance_id))
        return self._T_obj_prior[instance_id]

    def __getitem__(self, i: int) -> dict:
        s = dict(self.loader[i])
        T_cam_obj = s["T_cam_obj"].double().numpy()
        s["T_cam_prior"] = torch.from_numpy(T_cam_obj @ self.T_obj_prior(s["instance_id"], s["category"]))
        return s
