"""Training the preceding model (hand keypoints + object prior pose) on chord datasets.

``chord train preceding --data DIR --out RUN`` runs :func:`train_preceding`; the experiment
is one :class:`PrecedingExperiment` (model, augmentation, training), presets ``cpu`` (the
default, sized for a 2-core CPU) and ``paper`` (Appendix A: ResNet-34, 256^2 crops, batch 32,
100 epochs, learning rate 1e-4 decayed to 1e-5 after 70 epochs, on a GPU).
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import torch
from torch.utils.data import Dataset

from chord.config import Config, setting
from chord.data.augment import AugmentConfig, augment, hand_crop
from chord.data.comic import ComicDataset
from chord.engine.config import PAPER as PAPER_TRAIN
from chord.engine.config import TrainConfig
from chord.engine.datamodule import DataModule
from chord.engine.module import TaskModule
from chord.engine.sampling import untag
from chord.engine.trainer import FitResult, fit
from chord.models.backbone import BackboneConfig
from chord.models.batches import PrecedingBatch, collate, preceding_sample
from chord.models.preceding import PrecedingConfig, PrecedingModel, preceding_loss
from chord.train.validation import validation_samples


@dataclass(frozen=True)
class PrecedingExperiment(Config):
    """Everything that determines a preceding-model run."""

    model: PrecedingConfig = setting(factory=lambda: PrecedingConfig(heatmap_scale=8.0, depth_bins=16))
    """The network and its loss weights (cpu: sharper heatmap logits and 16 depth bins, which cut an epoch
    from 83 s to 65 s on a 2-core CPU; the soft-argmax still reads depth to a fraction of a 31 mm bin)."""
    augment: AugmentConfig = setting(factory=AugmentConfig)
    """Training augmentations (validation samples are not augmented)."""
    train: TrainConfig = setting(factory=lambda: TrainConfig(epochs=54, batch_size=16, lr=1e-3, lr_milestones=(44,)))
    """Optimiser, schedule, hardware."""
    categories: tuple[str, ...] = ()
    """Train on these categories only (empty: every category of the dataset)."""
    cache: bool = True
    """Hold the training and validation samples' images and labels in memory (read once)."""


PRESETS = {
    "cpu": PrecedingExperiment(),
    "paper": replace(PrecedingExperiment(), model=replace(PrecedingConfig(), backbone=BackboneConfig(depth=34, width=64),
                                                         input_size=256, head_channels=256, depth_bins=64),
                     train=PAPER_TRAIN),
}
"""Named experiments (``chord config show train.preceding.paper``)."""


class PrecedingSamples(Dataset):
    """The preceding model's view of a split: :class:`~chord.models.batches.PrecedingBatch` samples (image, K,
    category; joints and object pose for the loss).

    With ``crop = (size, expand)`` the image is the crop around the hand
    (:func:`chord.data.augment.hand_crop`). With ``augment`` set, index ``k`` is epoch-tagged (:func:`chord.engine.sampling.untag`) and
    the sample is augmented with draws from ``(seed, epoch, sample)``. With ``cache`` the
    fields it needs (image as uint8, K, joints, object pose, category) are read once into
    memory (about 0.2 MB per 256^2 sample) instead of decoding every sample file each epoch.
    """

    def __init__(self, root: str | Path, split: str, categories: tuple[str, ...] = (),
                 augment: AugmentConfig | None = None, seed: int = 0, cache: bool = False,
                 crop: tuple[int, float] | None = None):
        self.data = ComicDataset(root, split, sdf_points=0, categories=list(categories) or None)
        if len(self.data) == 0:
            raise ValueError(f"{root}: no {split} samples" + (f" of {list(categories)}" if categories else ""))
        self.augment, self.seed, self.crop = augment, seed, crop
        self.cached = [self._plain(i, uint8=True) for i in range(len(self.data))] if cache else None

    def _plain(self, i: int, uint8: bool = False) -> dict:
        sample = self.data[i]
        if self.crop is not None:
            sample = hand_crop(sample, *self.crop)
        out = {key: sample[key] for key in ("K", "joints_cam", "T_cam_obj", "category")}
        out["image"] = (sample["image"] * 255.0).round().to(torch.uint8) if uint8 else sample["image"]
        return out

    def __len__(self) -> int:
        return len(self.data)

    def __getitem__(self, k: int) -> PrecedingBatch:
        i, epoch = untag(k, len(self.data)) if self.augment is not None else (k, 0)
        if self.cached is not None:
            sample = dict(self.cached[i])
            sample["image"] = sample["image"].float() / 255.0
        else:
            sample = self._plain(i)
        if self.augment is not None:
            sample = augment(sample, np.random.default_rng((self.seed, epoch, i)), self.augment)
        return preceding_sample(sample["image"], sample["K"], sample["category"], sample["joints_cam"],
                                sample["T_cam_obj"])


def build_module(experiment: PrecedingExperiment) -> TaskModule:
    """The preceding network and its loss in a :class:`TaskModule`."""
    loss = functools.partial(preceding_loss, config=experiment.model)
    return TaskModule(PrecedingModel(experiment.model), loss, experiment.train)


def train_preceding(data: str | Path, out: str | Path, experiment: PrecedingExperiment = PRESETS["cpu"],
                    resume: bool = False, progress: bool = True) -> FitResult:
    """Train on the ``train`` split of the dataset ``data`` (validating on ``val``) in the run folder ``out``."""
    m = experiment.model
    crop = (m.input_size, m.crop_expand) if m.crop_expand > 0 else None
    return fit_on_crops(data, out, experiment, crop, lambda: build_module(experiment), "the preceding model", resume,
                        progress)


def fit_on_crops(data: str | Path, out: str | Path, experiment, crop: tuple[int, float] | None,
                 module: Callable[[], TaskModule], what: str, resume: bool, progress: bool) -> FitResult:
    """Train ``module()`` on the train split's :class:`PrecedingSamples` (validating on val) with ``experiment``'s
    categories, augmentation, cache and ``train`` settings, in the run folder ``out``: the preceding model's and
    the 2D hand estimator's training."""
    t = experiment.train
    train = PrecedingSamples(data, "train", experiment.categories, experiment.augment, t.seed, experiment.cache, crop)
    val = validation_samples(data, experiment.categories, what,
                             lambda: PrecedingSamples(data, "val", experiment.categories, cache=experiment.cache,
                                                      crop=crop))
    return fit(module, DataModule(train, val, t, collate=collate, tag_epoch=True), experiment, out, resume=resume,
               progress=progress)
