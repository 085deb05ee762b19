"""The training samples of G_N and G_S: a split of a chord dataset at the networks' resolution,
with perturbed poses and the maps rendered from them, computed once and held in memory, or, for a
split too large for that, written to a store on disk and read back one sample at a time.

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

The store (``store``): one uncompressed ``.npz`` per sample (``<index>.npz``: its arrays, each variant's
under ``v<k>/``) and, for G_S, one per instance (``banks/<instance id>.npz``: its SDF samples and its far-field
bank), each written atomically; a preparation cut short resumes with the files that are missing. About
0.45 MB per sample and variant at 128^2 (a 24,000-sample split: 11 GB on disk instead of in memory).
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
from chord.io.atomic import atomic_path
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
        store: a folder for the prepared samples on disk (see the module docstring; the caller keeps one folder
            per set of inputs), used when the split has more than ``memory_samples`` samples (None: always);
            without a store they are held in memory.
    """

    FAR_BANK = 8192
    """Far-field points per instance (drawn once from ``(seed, instance)``, exact SDF of the instance mesh)."""

    def __init__(self, root: str | Path, split: str, stage: str, size: int, priors: PriorRenderer, hand: HandModel,
                 perturb: PerturbConfig | None = None, variants: int = 1, sdf_points: int = 1024, seed: int = 0,
                 augment: AugmentConfig | None = None, categories: tuple[str, ...] = (), progress: bool = True,
                 gn: NormalDepthNet | None = None, far_fraction: float = 0.0, far_radius: float = 2.4,
                 store: str | Path | None = None, memory_samples: int | None = None):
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
        on_disk = store is not None and (memory_samples is None or len(self.data) > memory_samples)
        self.store = Path(store) if on_disk else None
        todo = [i for i in range(len(self.data)) if self.store is None or not self._item_path(i).is_file()]
        prepared = {}
        for i in tqdm(todo, desc=f"preparing {split} ({stage})", disable=not progress or not todo, unit="sample"):
            item = self._prepare(i, priors, hand, perturb)
            if self.store is None:
                prepared[i] = item
            else:
                _write_arrays(self._item_path(i), _flatten(item))
        self.items = [prepared[i] for i in range(len(self.data))] if self.store is None else None
        self.banks: dict[str, dict[str, np.ndarray]] = {}
        if stage == "gs":
            for k, iid in enumerate(self.data.instance_ids):
                if self.store is not None and self._bank_path(iid).is_file():
                    continue
                inst = self.data._instance(iid)
                bank = {"sdf_points": inst["sdf_points"].astype(np.float32), "sdf": inst["sdf"].astype(np.float32)}
                if self.n_far:
                    bank["far_points"], bank["far_sdf"] = far_field_samples(
                        inst, priors.meshes[str(inst["category"])], far_radius, self.FAR_BANK,
                        np.random.default_rng((seed, k, 3)))
                if self.store is None:
                    self.banks[iid] = bank
                else:
                    _write_arrays(self._bank_path(iid), bank)

    def _item_path(self, i: int) -> Path:
        return self.store / f"{i:06d}.npz"

    def _bank_path(self, instance_id: str) -> Path:
        return self.store / "banks" / f"{instance_id}.npz"

    def _item(self, i: int) -> dict:
        """Sample ``i``'s prepared item (from memory, or read from the store)."""
        return self.items[i] if self.store is None else _unflatten(_read_arrays(self._item_path(i)))

    def bank(self, instance_id: str) -> dict[str, np.ndarray]:
        """An instance's SDF samples (``sdf_points`` (N,3), ``sdf`` (N,)) and, with a far field, its far-field bank
        (``far_points``, ``far_sdf``): object frame, m, float32 (stage gs)."""
        if self.store is None:
            return self.banks[instance_id]
        return _read_arrays(self._bank_path(instance_id))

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
        return len(self.data)

    def __getitem__(self, k: int) -> GNBatch | GSBatch:
        i, epoch = untag(k, len(self)) if self.augment is not None else (k, 0)
        item = self._item(i)
        var = item["variants"][epoch % self.variants]
        image = item["image"].float() / 255.0
        if self.augment is not None:
            image = colour_jitter(image, np.random.default_rng((self.seed, epoch, i, 1)), self.augment)
        if self.stage == "gn":
            return self._gn_input(image, var, item)
        maps = var if "obj_depth" in var else item  # G_N's prediction of this draw, else the ground truth
        rng = np.random.default_rng((self.seed, epoch, i, 2))
        bank = self.bank(item["instance_id"])
        pts, sdf = subsample_sdf(bank["sdf_points"], bank["sdf"], self.sdf_points - self.n_far, rng)
        if self.n_far:
            far_pts, far_sdf = subsample_sdf(bank["far_points"], bank["far_sdf"], self.n_far, rng)
            pts, sdf = np.concatenate([pts, far_pts]), np.concatenate([sdf, far_sdf])
        T = item["T_cam_obj"]
        return gs_sample(image, item["K"], var["T_cam_prior"], var["hand_transforms"], var["hand_keypoints"],
                         var["hand_surface"], var["hand_surface_normals"], var["hand_depth"], var["hand_normal"],
                         item["category"], maps["obj_depth"], maps["obj_normal"],
                         points_cam=torch.from_numpy(pts) @ T[:3, :3].T + T[:3, 3], sdf=torch.from_numpy(sdf),
                         prior_depth=var["prior_depth"], prior_normal=var["prior_normal"])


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


_STRINGS = ("category", "instance_id")


def _flatten(item: dict) -> dict[str, np.ndarray]:
    """A prepared item as flat numpy arrays: its own under their names, variant ``k``'s under ``v<k>/<name>``."""
    flat = {k: (np.array(v) if k in _STRINGS else v.numpy()) for k, v in item.items() if k != "variants"}
    for k, variant in enumerate(item["variants"]):
        flat.update({f"v{k}/{name}": value.numpy() for name, value in variant.items()})
    return flat


def _unflatten(flat: dict[str, np.ndarray]) -> dict:
    """The item :func:`_flatten` wrote (tensors, the strings as ``str``, the variants in order)."""
    item, variants = {}, {}
    for key, value in flat.items():
        if "/" in key:
            k, name = key.split("/", 1)
            variants.setdefault(int(k[1:]), {})[name] = torch.from_numpy(value)
        else:
            item[key] = str(value) if key in _STRINGS else torch.from_numpy(value)
    item["variants"] = [variants[k] for k in sorted(variants)]
    return item


def _write_arrays(path: Path, arrays: dict[str, np.ndarray]) -> None:
    with atomic_path(path) as tmp, open(tmp, "wb") as f:
        np.savez(f, **arrays)


def _read_arrays(path: Path) -> dict[str, np.ndarray]:
    try:
        with np.load(path, allow_pickle=False) as z:
            return {k: z[k] for k in z.files}
    except (OSError, ValueError, EOFError) as e:
        raise ValueError(f"{path}: an unreadable prepared sample ({type(e).__name__}: {e}); delete it and rerun to "
                         "prepare it again") from None
