"""The networks' inputs: one dataclass per network, built in one place each.

Every network's ``forward(batch)`` takes one of these, never a string-keyed dict, so a missing or
misspelt input is an error where the batch is built (``TypeError: unexpected keyword``), not a
``KeyError`` deep in ``forward``:

================= =========================================== ===================================
batch             network                                     built by
================= =========================================== ===================================
PrecedingBatch    the preceding model (chord.models.preceding) :func:`preceding_sample`
                  and the 2D hand estimator (chord.models.hand2d)
GNBatch           G_N (chord.models.gn)                       :func:`gn_sample`
GSBatch           G_S (chord.models.gs)                       :func:`gs_sample`
IKBatch           IKNet (chord.models.iknet)                  its constructor (one tensor, no
                                                              conversion)
================= =========================================== ===================================

The builders make one *sample* (the fields without their leading batch dimension B), what a
``Dataset`` returns; :func:`collate` stacks samples into a batch (the ``DataLoader``'s
``collate_fn``), :meth:`Batch.batched` makes a batch of one. The training data
(:mod:`chord.train.chord_data`, :mod:`chord.train.preceding`, :mod:`chord.train.iknet`) and the
reconstruction pipeline (:mod:`chord.recon.pipeline`) call the same builders.

Frames and units: the OpenCV camera frame (x right, y down, z forward), metres; images in [0,1];
depth maps in metres with 0 where nothing is seen; normal maps unit camera-frame vectors, 0 where
nothing is seen; ``K`` the intrinsics (pixels) of the batch's image at its size.

A batch moves with :meth:`Batch.to` (Lightning moves any object with a ``to`` method).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from typing import Self

import torch

from chord.objects.categories import category_names


def category_index(category: str | int) -> torch.Tensor:
    """() long: the index of ``category`` (a name, or already an index) in
    :func:`chord.objects.categories.category_names`.

    Raises:
        ValueError: an unknown category name.
    """
    if isinstance(category, str):
        names = category_names()
        if category not in names:
            raise ValueError(f"unknown category {category!r}; choose one of {', '.join(names)}")
        category = names.index(category)
    return torch.tensor(int(category))


@dataclass(kw_only=True)
class Batch:
    """Tensor fields of one network's input; a field that is None is absent (targets at test time)."""

    def tensors(self) -> Iterator[tuple[str, torch.Tensor]]:
        """(name, tensor) of every field that is set, in declaration order."""
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if value is not None:
                yield f.name, value

    def __iter__(self) -> Iterator[torch.Tensor]:
        """The set fields' tensors in order: what generic code that walks a batch sees (the training engine's
        batch size is the leading dimension of the first)."""
        return (value for _, value in self.tensors())

    def to(self, device: torch.device | str, non_blocking: bool = False) -> Self:
        """The batch with every tensor on ``device``."""
        return dataclasses.replace(self, **{k: v.to(device, non_blocking=non_blocking) for k, v in self.tensors()})

    @property
    def batch_size(self) -> int:
        """B, the leading dimension of the first field (of a batch; a sample has none)."""
        return len(next(iter(self)))

    def batched(self) -> Self:
        """This sample as a batch of one."""
        return collate([self])

    def require(self, name: str, what: str) -> torch.Tensor:
        """The field ``name``, which ``what`` (a loss) needs.

        Raises:
            ValueError: the field is not set.
        """
        value = getattr(self, name)
        if value is None:
            raise ValueError(f"{what} needs the batch's {name}, which this {type(self).__name__} does not have")
        return value


def collate(samples: Sequence[Batch]) -> Batch:
    """Samples of one :class:`Batch` type -> the batch: each field stacked along a new first dimension.

    Raises:
        ValueError: no samples, samples of different types, or a field set in some samples only.
    """
    if not samples:
        raise ValueError("no samples to collate")
    kind = type(samples[0])
    if any(type(s) is not kind for s in samples):
        raise ValueError(f"cannot collate {sorted({type(s).__name__ for s in samples})} into one batch")
    fields = {}
    for f in dataclasses.fields(kind):
        values = [getattr(s, f.name) for s in samples]
        if all(v is None for v in values):
            continue
        if any(v is None for v in values):
            raise ValueError(f"{kind.__name__}.{f.name} is set in some samples only")
        fields[f.name] = torch.stack(values)
    return kind(**fields)


@dataclass(kw_only=True)
class PrecedingBatch(Batch):
    """The preceding model's input (:class:`chord.models.preceding.PrecedingModel`).

    Attributes:
        image: (B,3,H,W) the hand-centred crop, in [0,1].
        K: (B,3,3) the crop's intrinsics (pixels).
        category_index: (B,) long, the object's category (:func:`category_index`).
        joints_cam: (B,21,3) the true keypoints (OpenPose order), for the loss.
        T_cam_obj: (B,4,4) the object's true pose, for the loss.
    """

    image: torch.Tensor
    K: torch.Tensor
    category_index: torch.Tensor
    joints_cam: torch.Tensor | None = None
    T_cam_obj: torch.Tensor | None = None


def preceding_sample(image: torch.Tensor, K: torch.Tensor, category: str | int, joints_cam: torch.Tensor | None = None,
                     T_cam_obj: torch.Tensor | None = None) -> PrecedingBatch:
    """One preceding-model sample: the (3,H,W) crop and its (3,3) K, the category (name or index), and for training
    the true (21,3) keypoints and (4,4) object pose (see :class:`PrecedingBatch`)."""
    f = lambda x: None if x is None else torch.as_tensor(x).float()  # noqa: E731
    return PrecedingBatch(image=f(image), K=f(K), category_index=category_index(category), joints_cam=f(joints_cam),
                          T_cam_obj=f(T_cam_obj))


@dataclass(kw_only=True)
class GNBatch(Batch):
    """G_N's input (:class:`chord.models.gn.NormalDepthNet`), all in the image's frame.

    Attributes:
        image: (B,3,H,W) in [0,1].
        hand_depth, prior_depth: (B,H,W) the estimated hand's and posed prior's depth maps (m, 0 empty).
        hand_normal, prior_normal: (B,3,H,W) their normal maps (unit, 0 empty).
        z_ref: (B,) the posed prior's centre depth ``T_cam_prior[2, 3]`` (m): depths are encoded relative to it.
        obj_depth: (B,H,W) and obj_normal: (B,3,H,W) the object's true maps, for the loss.
    """

    image: torch.Tensor
    hand_depth: torch.Tensor
    hand_normal: torch.Tensor
    prior_depth: torch.Tensor
    prior_normal: torch.Tensor
    z_ref: torch.Tensor
    obj_depth: torch.Tensor | None = None
    obj_normal: torch.Tensor | None = None


def gn_sample(image: torch.Tensor, hand_depth: torch.Tensor, hand_normal: torch.Tensor, prior_depth: torch.Tensor,
              prior_normal: torch.Tensor, T_cam_prior: torch.Tensor, obj_depth: torch.Tensor | None = None,
              obj_normal: torch.Tensor | None = None) -> GNBatch:
    """One G_N sample from the (3,H,W) image, the (H,W) depth and (3,H,W) normal maps rendered from the estimated
    hand and the prior at its (4,4) pose ``T_cam_prior``, and for training the object's true maps (float32;
    see :class:`GNBatch`)."""
    f = lambda x: None if x is None else torch.as_tensor(x).float()  # noqa: E731
    return GNBatch(image=f(image), hand_depth=f(hand_depth), hand_normal=f(hand_normal), prior_depth=f(prior_depth),
                   prior_normal=f(prior_normal), z_ref=f(T_cam_prior)[2, 3], obj_depth=f(obj_depth),
                   obj_normal=f(obj_normal))


@dataclass(kw_only=True)
class GSBatch(Batch):
    """G_S's input (:class:`chord.models.gs.ChordSDF`): one image's estimate and the query points.

    Attributes:
        image: (B,3,H,W) in [0,1]; K: (B,3,3) its intrinsics.
        T_cam_prior: (B,4,4) the prior's estimated pose.
        hand_transforms: (B,16,4,4) the estimated hand's joint frames ``T_cam_joint`` (MANO joint order).
        hand_keypoints: (B,21,3) its keypoints (OpenPose order).
        hand_surface, hand_surface_normals: (B,P,3) points on its surface and their unit normals
            (:func:`chord.hand.pose_features.hand_surface`).
        hand_depth: (B,H,W) and hand_normal: (B,3,H,W) its rendered maps (m, unit; 0 empty).
        category_index: (B,) long (:func:`category_index`).
        obj_depth: (B,H,W) and obj_normal: (B,3,H,W) the object's maps (G_N's, or the truth's); None where G_S
            has no appearance stream and nothing gives them.
        prior_depth: (B,H,W) and prior_normal: (B,3,H,W) the posed prior's rendered maps (read by the prior scale
            head, ``GSConfig.prior_scale``; None where it is off).
        points_cam: (B,N,3) the query points (``forward``; :meth:`ChordSDF.encode` does not read them).
        sdf: (B,N) their true signed distances (m, negative inside), for the loss.
    """

    image: torch.Tensor
    K: torch.Tensor
    T_cam_prior: torch.Tensor
    hand_transforms: torch.Tensor
    hand_keypoints: torch.Tensor
    hand_surface: torch.Tensor
    hand_surface_normals: torch.Tensor
    hand_depth: torch.Tensor
    hand_normal: torch.Tensor
    category_index: torch.Tensor
    obj_depth: torch.Tensor | None = None
    obj_normal: torch.Tensor | None = None
    prior_depth: torch.Tensor | None = None
    prior_normal: torch.Tensor | None = None
    points_cam: torch.Tensor | None = None
    sdf: torch.Tensor | None = None


def gs_sample(image: torch.Tensor, K: torch.Tensor, T_cam_prior: torch.Tensor, hand_transforms: torch.Tensor,
              hand_keypoints: torch.Tensor, hand_surface: torch.Tensor, hand_surface_normals: torch.Tensor,
              hand_depth: torch.Tensor, hand_normal: torch.Tensor, category: str | int,
              obj_depth: torch.Tensor | None = None, obj_normal: torch.Tensor | None = None,
              points_cam: torch.Tensor | None = None, sdf: torch.Tensor | None = None,
              prior_depth: torch.Tensor | None = None, prior_normal: torch.Tensor | None = None) -> GSBatch:
    """One G_S sample (float32; the shapes of :class:`GSBatch` without B; ``category`` a name or index)."""
    f = lambda x: None if x is None else torch.as_tensor(x).float()  # noqa: E731
    return GSBatch(image=f(image), K=f(K), T_cam_prior=f(T_cam_prior), hand_transforms=f(hand_transforms),
                   hand_keypoints=f(hand_keypoints), hand_surface=f(hand_surface),
                   hand_surface_normals=f(hand_surface_normals), hand_depth=f(hand_depth), hand_normal=f(hand_normal),
                   category_index=category_index(category), obj_depth=f(obj_depth), obj_normal=f(obj_normal),
                   prior_depth=f(prior_depth), prior_normal=f(prior_normal), points_cam=f(points_cam), sdf=f(sdf))


@dataclass(kw_only=True)
class IKBatch(Batch):
    """IKNet's input (:class:`chord.models.iknet.IKNet`).

    Attributes:
        joints_cam: (B,21,3) keypoints (OpenPose order, m; any frame: IKNet reads them wrist-relative).
        joints_true: (B,21,3) the clean keypoints when ``joints_cam`` is noisy, for the loss.
        pose: (B,16,3) the true full pose (axis-angle) and shape: (B,10) the true shape, for the loss.
    """

    joints_cam: torch.Tensor
    joints_true: torch.Tensor | None = None
    pose: torch.Tensor | None = None
    shape: torch.Tensor | None = None
