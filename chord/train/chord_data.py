"""The training samples of G_N and G_S: a split of a chord dataset at the networks' resolution,
with perturbed poses and the maps rendered from them, computed once and held in memory.

Per sample and per perturbation ``variant`` (drawn from ``(seed, variant, sample)``):

* the prior at a perturbed pose ``T_cam_prior`` and the hand at a perturbed pose (its joint
  transforms ``hand_transforms``), both rendered into depth and normal maps
  (:func:`chord.recon.inputs.render_pose_maps`) at ``size``^2 with the downsampled K;
* the ground truth, block-averaged to ``size``: the image, the object's depth and normal maps.

Epoch ``e`` uses variant ``e % variants``, so no epoch waits on the renderer. G_N learns
``(image, hand maps, prior maps) -> object maps``; G_S learns the SDF at the instance's stored
SDF samples (``sdf_points`` per sample, drawn afresh from ``(seed, epoch, sample)``; a share
``far_fraction`` of them from a far-field bank of uniform points in the ball of radius ``far_radius``
prior bounding-sphere radii about the prior, which holds the cube meshes are extracted in) from the
image, the perturbed poses, the rendered hand maps and object maps: the ground truth's (the
paper's "ground truths with perturbation"), or, given a trained G_N (``gn``), G_N's
prediction from that draw's image and perturbed prior maps, computed once per draw like the
renders. At test time the object maps come from G_N; training on its predictions shows G_S
the same kind of maps (measured in docs/chord.md: with the ground truth's it learns to trust
maps G_N cannot give it).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch
import trimesh
from torch.utils.data import Dataset
from tqdm import tqdm

from chord.data.augment import AugmentConfig, colour_jitter
from chord.data.comic import ComicDataset
from chord.data.sample import subsample_sdf
from chord.engine.sampling import untag
from chord.geometry.mesh import bounding_sphere
from chord.hand import HandModel
from chord.hand.pose_features import hand_surface
from chord.models.batches import GNBatch, GSBatch, gn_sample, gs_sample
from chord.models.gn import NormalDepthNet
from chord.objects.sdf import MeshSDF
from chord.recon.inputs import PriorRenderer, downsample_maps, render_pose_maps
from chord.recon.pipeline import resize_image
from chord.train.perturb import PerturbConfig, perturb_hand, perturb_object


class ChordSamples(Dataset):
    """One split as G_N (``stage="gn"``: :class:`~chord.models.batches.GNBatch`) or G_S (``stage="gs"``:
    :class:`~chord.models.batches.GSBatch`) training samples (see the module docstring); batch them with
    :func:`chord.models.batches.collate`.

    Args:
        root: the dataset; split: "train" | "val" | "test"; stage: "gn" | "gs".
        size: side of the networks' images (the dataset's side divided by an integer).
        priors: the category priors' renderer; hand: the hand model of the dataset.
        perturb: the pose perturbations; variants: perturbation draws per sample.
        sdf_points: SDF samples per G_S item. seed: seeds every draw.
        augment: colour jitter of training images (None: none); with it, index ``k`` is
            epoch-tagged (:func:`chord.engine.sampling.untag`).
        categories: a subset of the dataset's categories (empty: all).
        gn: a trained G_N (stage "gs" only): G_S's object maps are its predictions, not the ground truth.
        far_fraction, far_radius: the far-field share of each item's SDF samples and its ball's radius (prior
            radii); see :class:`chord.train.chord.ChordDataConfig`.
    """

    FAR_BANK = 8192
    """Far-field points per instance (drawn once from ``(seed, instance)``, exact SDF of the instance mesh)."""

    def __init__(self, root: str | Path, split: str, stage: str, size: int, priors: PriorRenderer, hand: HandModel,
                 perturb: PerturbConfig | None = None, variants: int = 1, sdf_points: int = 1024, seed: int = 0,
                 augment: AugmentConfig | None = None, categories: tuple[str, ...] = (), progress: bool = True,
                 gn: NormalDepthNet | None = None, far_fraction: float = 0.0, far_radius: float = 2.4):
        if stage not in ("gn", "gs"):
            raise ValueError(f"stage must be 'gn' or 'gs', got {stage!r}")
        if gn is not None and stage != "gs":
            raise ValueError("G_N's predicted maps are inputs of stage 'gs' only")
        self.data = ComicDataset(root, split, sdf_points=0, categories=list(categories) or None, instance_cache=1)
        if len(self.data) == 0:
            raise ValueError(f"{root}: no {split} samples" + (f" of {list(categories)}" if categories else ""))
        self.stage, self.size, self.variants, self.sdf_points = stage, size, variants, sdf_points
        self.seed, self.augment = seed, augment
        self.n_far = int(round(far_fraction * sdf_points)) if stage == "gs" else 0
        perturb = perturb if perturb is not None else PerturbConfig()
        self.gn = gn.eval() if gn is not None else None
        self.items = [self._prepare(i, priors, hand, perturb) for i in
                      tqdm(range(len(self.data)), desc=f"preparing {split} ({stage})", disable=not progress, unit="sample")]
        self.sdf_banks: dict[str, tuple[np.ndarray, np.ndarray]] = {}
        self.far_banks: dict[str, tuple[np.ndarray, np.ndarray]] = {}
        if stage == "gs":
            for k, iid in enumerate(self.data.instance_ids):
                inst = self.data._instance(iid)
                self.sdf_banks[iid] = (inst["sdf_points"].astype(np.float32), inst["sdf"].astype(np.float32))
                if self.n_far:
                    self.far_banks[iid] = far_field_samples(inst, priors.meshes[str(inst["category"])], far_radius,
                                                            self.FAR_BANK, np.random.default_rng((seed, k, 3)))

    def _prepare(self, i: int, priors: PriorRenderer, hand: HandModel, perturb: PerturbConfig) -> dict:
        s = self.data[i]
        H = s["image"].shape[-1]
        if H % self.size:
            raise ValueError(f"the dataset's {H}^2 images cannot be reduced to {self.size}^2 by an integer factor")
        f = H // self.size
        obj_depth, obj_normal = downsample_maps(s["obj_depth"], s["obj_normal"], f)
        image, K_s = resize_image(s["image"], s["K"], self.size)
        item = {"image": (image * 255).round().to(torch.uint8), "K": K_s,
                "obj_depth": obj_depth.half(), "obj_normal": obj_normal.half(), "T_cam_obj": s["T_cam_obj"],
                "category": s["category"], "instance_id": s["instance_id"], "variants": []}
        faces = hand.faces.numpy()
        for v in range(self.variants):
            rng = np.random.default_rng((self.seed, v, i))
            T = perturb_object(s["T_cam_obj"].double().numpy(), rng, perturb)
            pose, transl = perturb_hand(s["hand_pose"].double().numpy(), s["hand_transl"].double().numpy(), rng, perturb)
            with torch.no_grad():
                out = hand(torch.from_numpy(pose).float()[None], s["hand_shape"][None], torch.from_numpy(transl).float()[None])
            maps = render_pose_maps(out.vertices[0].numpy(), faces, priors, s["category"], T, K_s.double().numpy(),
                                    (self.size, self.size))
            surface, surface_normals = hand_surface(out.vertices, hand.faces)
            variant = {
                "T_cam_prior": torch.from_numpy(T).float(), "hand_transforms": out.transforms[0],
                "hand_keypoints": out.joints[0], "hand_surface": surface[0], "hand_surface_normals": surface_normals[0],
                "hand_depth": torch.from_numpy(maps.hand_depth).half(), "hand_normal": torch.from_numpy(maps.hand_normal).half(),
                "prior_depth": torch.from_numpy(maps.prior_depth).half(),
                "prior_normal": torch.from_numpy(maps.prior_normal).half()}
            if self.gn is not None:
                variant.update(self._predicted_maps(item["image"], variant))
            item["variants"].append(variant)
        return item

    @staticmethod
    def _gn_input(image: torch.Tensor, variant: dict, truth: dict | None = None) -> GNBatch:
        """G_N's sample of one draw (``image`` in [0,1]); with the object's true maps of ``truth`` for the loss."""
        truth = truth or {}
        return gn_sample(image, variant["hand_depth"], variant["hand_normal"], variant["prior_depth"],
                         variant["prior_normal"], variant["T_cam_prior"], truth.get("obj_depth"), truth.get("obj_normal"))

    def _predicted_maps(self, image: torch.Tensor, variant: dict) -> dict:
        """G_N's object depth and normal maps of one draw (its input image as training will see it, unjittered)."""
        with torch.no_grad():
            out = self.gn(self._gn_input(image.float() / 255.0, variant).batched())
        return {"obj_depth": out.obj_depth[0].half(), "obj_normal": out.obj_normal[0].half()}

    def __len__(self) -> int:
        return len(self.items)

    def __getitem__(self, k: int) -> GNBatch | GSBatch:
        i, epoch = untag(k, len(self.items)) if self.augment is not None else (k, 0)
        item = self.items[i]
        var = item["variants"][epoch % self.variants]
        image = item["image"].float() / 255.0
        if self.augment is not None:
            image = colour_jitter(image, np.random.default_rng((self.seed, epoch, i, 1)), self.augment)
        if self.stage == "gn":
            return self._gn_input(image, var, item)
        maps = var if "obj_depth" in var else item  # G_N's prediction of this draw, else the ground truth
        rng = np.random.default_rng((self.seed, epoch, i, 2))
        pts, sdf = subsample_sdf(*self.sdf_banks[item["instance_id"]], self.sdf_points - self.n_far, rng)
        if self.n_far:
            far_pts, far_sdf = subsample_sdf(*self.far_banks[item["instance_id"]], self.n_far, rng)
            pts, sdf = np.concatenate([pts, far_pts]), np.concatenate([sdf, far_sdf])
        T = item["T_cam_obj"]
        return gs_sample(image, item["K"], var["T_cam_prior"], var["hand_transforms"], var["hand_keypoints"],
                         var["hand_surface"], var["hand_surface_normals"], var["hand_depth"], var["hand_normal"],
                         item["category"], maps["obj_depth"], maps["obj_normal"],
                         points_cam=torch.from_numpy(pts) @ T[:3, :3].T + T[:3, 3], sdf=torch.from_numpy(sdf))


def far_field_samples(instance: dict, prior: trimesh.Trimesh, radius: float, n: int,
                      rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """``n`` points uniform in the ball of ``radius`` x the prior's bounding-sphere radius about its centre
    (:func:`chord.geometry.mesh.bounding_sphere`; object frame = the prior's canonical frame, m) and the instance
    mesh's exact signed distances there: ``points (n,3)``, ``sdf (n,)``, float32.

    Args:
        instance: a dataset instance (``vertices``, ``faces``; object frame, m). prior: its category's prior.
    """
    centre, r = bounding_sphere(prior.vertices)
    direction = rng.standard_normal((n, 3))
    direction /= np.linalg.norm(direction, axis=1, keepdims=True)
    points = centre + direction * (radius * r * rng.uniform(0, 1, (n, 1)) ** (1 / 3))  # uniform in the ball
    sdf = MeshSDF(trimesh.Trimesh(instance["vertices"], instance["faces"], process=False)).signed_distance(points)
    return points.astype(np.float32), sdf.astype(np.float32)
