"""Training the 2D hand estimator (keypoint heatmaps + relative depths) on chord datasets.

``chord train hand2d --data DIR --out RUN`` runs :func:`train_hand2d`; the experiment is one
:class:`Hand2DExperiment` (model, augmentation, training), presets ``cpu`` (the default: the
preceding model's cpu encoder, crops and schedule, so the two compare at equal steps) and
``tiny`` (seconds: a width-8 encoder on 64^2 crops without augmentation, for tests and smoke runs).
The samples are the preceding model's (:class:`chord.train.preceding.PrecedingSamples`: the hand
crop, its K and the true keypoints, augmented per epoch). Besides the loss terms every step logs the
estimate's errors, ``uv_px`` (2D, crop pixels) and ``mpjpe_rr_mm`` (root-relative, after lifting with
the true wrist depth; :func:`chord.models.hand2d.hand2d_errors`), so the training curves and the
``val/*`` figures show both; :func:`evaluate_hand2d` scores a trained network on any split.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import torch

from chord.config import Config, setting
from chord.data.augment import AugmentConfig
from chord.engine.config import TrainConfig
from chord.engine.module import TaskModule
from chord.engine.trainer import FitResult
from chord.models.backbone import BackboneConfig
from chord.models.batches import PrecedingBatch, collate
from chord.models.hand2d import Hand2DConfig, Hand2DNet, Hand2DOutput, hand2d_errors, hand2d_loss
from chord.train.preceding import PRESETS as PRECEDING_PRESETS
from chord.train.preceding import PrecedingSamples, fit_on_crops

NO_AUGMENT = AugmentConfig(brightness=0, contrast=0, saturation=0, channel_gain=0, noise=0, scale=0, shift=0,
                           rotation_deg=0)
"""Every augmentation off."""


@dataclass(frozen=True)
class Hand2DExperiment(Config):
    """Everything that determines a 2D hand estimator run."""

    model: Hand2DConfig = setting(factory=Hand2DConfig)
    """The network and its loss weights."""
    augment: AugmentConfig = setting(factory=AugmentConfig)
    """Training augmentations (validation samples are not augmented)."""
    train: TrainConfig = setting(factory=lambda: PRECEDING_PRESETS["cpu"].train)
    """Optimiser, schedule, hardware (the preceding model's cpu schedule)."""
    categories: tuple[str, ...] = ()
    """Train on these categories only (empty: every category of the dataset)."""
    cache: bool = True
    """Hold the training and validation samples' images and labels in memory (read once)."""


PRESETS = {
    "cpu": Hand2DExperiment(),
    "tiny": Hand2DExperiment(
        model=Hand2DConfig(backbone=BackboneConfig(width=8), input_size=64, head_channels=16, sigma=1.0),
        augment=NO_AUGMENT, train=TrainConfig(epochs=2, batch_size=4, lr=1e-3, lr_milestones=(), num_workers=0,
                                              log_every_steps=1)),
}
"""Named experiments (``chord config show train.hand2d.cpu``)."""


def crop_of(config: Hand2DConfig) -> tuple[int, float] | None:
    """The ``(size, expand)`` hand crop the network reads (None: the whole image)."""
    return (config.input_size, config.crop_expand) if config.crop_expand > 0 else None


def loss_and_errors(out: Hand2DOutput, batch: PrecedingBatch, config: Hand2DConfig) -> dict[str, torch.Tensor]:
    """The loss terms (:func:`chord.models.hand2d.hand2d_loss`) and the batch means of the estimate's errors
    (:func:`chord.models.hand2d.hand2d_errors`; logged, not trained on)."""
    errors = {k: v.mean() for k, v in hand2d_errors(out, batch).items()}
    return {**hand2d_loss(out, batch, config), **errors}


def build_module(experiment: Hand2DExperiment) -> TaskModule:
    """The 2D hand estimator and its loss in a :class:`TaskModule`."""
    return TaskModule(Hand2DNet(experiment.model), lambda out, batch: loss_and_errors(out, batch, experiment.model),
                      experiment.train)


def train_hand2d(data: str | Path, out: str | Path, experiment: Hand2DExperiment = PRESETS["cpu"],
                 resume: bool = False, progress: bool = True) -> FitResult:
    """Train on the ``train`` split of the dataset ``data`` (validating on ``val``) in the run folder ``out``."""
    return fit_on_crops(data, out, experiment, crop_of(experiment.model), lambda: build_module(experiment),
                        "the 2D hand estimator", resume, progress)


def evaluate_hand2d(net: Hand2DNet, data: str | Path, split: str = "test", categories: tuple[str, ...] = (),
                    batch_size: int = 16) -> dict:
    """The errors of a trained network (eval mode) on a split, the crops its config names.

    Returns:
        ``{"split", "samples", "uv_px": {"mean", "median"}, "mpjpe_rr_mm": {"mean", "median"}}``: the
        per-sample errors of :func:`chord.models.hand2d.hand2d_errors` (crop pixels; mm, root-aligned).
    Raises:
        ValueError: the split has no samples (of ``categories``).
    """
    samples = PrecedingSamples(data, split, categories, crop=crop_of(net.config))
    loader = torch.utils.data.DataLoader(samples, batch_size=batch_size, shuffle=False, collate_fn=collate)
    errors: dict[str, list[torch.Tensor]] = {}
    with torch.no_grad():
        for batch in loader:
            for key, value in hand2d_errors(net(batch), batch).items():
                errors.setdefault(key, []).append(value)
    stats = {k: {"mean": torch.cat(v).mean().item(), "median": torch.cat(v).median().item()} for k, v in errors.items()}
    return {"split": split, "samples": len(samples), **stats}

