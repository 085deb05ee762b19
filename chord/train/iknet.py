"""Training IKNet (keypoints -> hand pose and shape) on hands drawn within the joint limits
and, optionally, on the grasp poses of a chord dataset.

``chord train iknet --out RUN [--data DIR]`` runs :func:`train_iknet`. The training hands are
drawn once from the experiment's seed: ``hands`` random poses within the joint limits
(:func:`chord.hand.limits.sample_plausible_poses`) and, with a dataset, ``data_copies``
copies of every TRAIN-split grasp pose, each with a random global rotation, its finger
angles jittered by ``data_jitter`` rad (then clamped to the limits). Every hand gets a
random shape (standard normal, clipped to +-``shape_clip``). The input keypoints get
Gaussian noise whose SD is drawn per hand and epoch from ``[0, noise_mm]`` (so that IKNet
learns to read the noisy keypoints a keypoint estimator gives); the loss compares with the
clean ones. Validation: ``val_hands`` further random hands with fixed noise.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import torch
from torch.utils.data import Dataset

from chord.config import Config, setting
from chord.data import comic_format as fmt
from chord.data.generate import config_of_manifest
from chord.engine.config import TrainConfig
from chord.engine.datamodule import DataModule
from chord.engine.module import TaskModule
from chord.engine.sampling import untag
from chord.engine.trainer import FitResult, fit
from chord.geometry.rotations import matrix_to_axis_angle, random_rotations
from chord.hand import load_hand_model
from chord.hand.limits import (
    anatomical_to_pose,
    clamp_to_limits,
    joint_limits,
    pose_to_anatomical,
    sample_plausible_poses,
)
from chord.models.batches import IKBatch, collate
from chord.models.iknet import IKNet, IKNetConfig, hand_keypoints, iknet_loss


@dataclass(frozen=True)
class IKNetExperiment(Config):
    """Everything that determines an IKNet run."""

    model: IKNetConfig = setting(factory=IKNetConfig)
    """The network and its loss weights."""
    train: TrainConfig = setting(factory=lambda: TrainConfig(epochs=40, batch_size=256, lr=1e-3, lr_milestones=(30,),
                                                             num_workers=0, monitor="val/keypoints"))
    """Optimiser, schedule, hardware."""
    hands: int = setting(32768, ge=1, le=10_000_000)
    """Random hands within the joint limits in the training set."""
    data_copies: int = setting(8, ge=0, le=1000)
    """Copies of each train-split grasp pose of --data (random global rotation, jittered fingers, random shape)."""
    data_jitter: float = setting(0.05, ge=0)
    """SD (rad) of the jitter added to the finger angles of each data-pose copy."""
    noise_mm: float = setting(6.0, ge=0)
    """Input keypoint noise: per hand and epoch, Gaussian with an SD drawn uniformly from [0, noise_mm] mm."""
    shape_clip: float = setting(2.5, gt=0)
    """Shape coefficients are standard normal, clipped to +-shape_clip."""
    val_hands: int = setting(2048, ge=1, le=1_000_000)
    """Held-out random hands for validation (noise of SD noise_mm/2)."""


PRESETS = {"cpu": IKNetExperiment()}
"""Named experiments (``chord config show train.iknet.cpu``)."""


def data_poses(root: str | Path, split: str = "train") -> torch.Tensor:
    """The full poses (N,16,3) of the grasps of a chord dataset's ``split`` (object frame)."""
    root = Path(root)
    manifest = fmt.read_manifest(root)
    config = config_of_manifest(manifest)
    poses = []
    for iid in manifest["splits"][split]:
        for g in range(config.grasps):
            path = fmt.grasp_path(root, fmt.grasp_id(iid, g))
            if path.is_file():
                poses.append(fmt.read_npz(path, fmt.GRASP_ARRAYS)["pose"])
    if not poses:
        raise ValueError(f"{root}: no {split} grasps on disk")
    return torch.as_tensor(np.stack(poses), dtype=torch.float64)


class HandSamples(Dataset):
    """Hands for IKNet: an :class:`~chord.models.batches.IKBatch` sample per index (``joints_cam`` the noisy
    input, ``joints_true``, ``pose`` and ``shape`` the truth).

    Args:
        pose: (N,16,3) full poses; shape: (N,10); hand: the hand model (keypoints).
        noise_mm: the noise SD bound (see the module docstring); seed: noise draws.
        tagged: indices are epoch-tagged (training: fresh noise every epoch); else the
            noise is fixed with SD ``noise_mm / 2``.
    """

    def __init__(self, pose: torch.Tensor, shape: torch.Tensor, hand, noise_mm: float, seed: int, tagged: bool):
        self.pose, self.shape = pose.float(), shape.float()
        self.joints = hand_keypoints(hand, pose, shape)
        self.noise_mm, self.seed, self.tagged = noise_mm, seed, tagged

    def __len__(self) -> int:
        return len(self.pose)

    def __getitem__(self, k: int) -> IKBatch:
        i, epoch = untag(k, len(self.pose)) if self.tagged else (k, 0)
        rng = np.random.default_rng((self.seed, epoch, i))
        sd = rng.uniform(0.0, self.noise_mm) if self.tagged else self.noise_mm / 2
        noise = torch.from_numpy(rng.standard_normal((21, 3)).astype(np.float32)) * (sd / 1000.0)
        return IKBatch(joints_cam=self.joints[i] + noise, joints_true=self.joints[i], pose=self.pose[i],
                       shape=self.shape[i])


def training_hands(hand, experiment: IKNetExperiment, data: str | Path | None = None,
                   seed_offset: int = 0, count: int | None = None) -> tuple[torch.Tensor, torch.Tensor]:
    """The (pose (N,16,3), shape (N,10)) of the training hands (see the module docstring)."""
    e = experiment
    g = torch.Generator().manual_seed(e.train.seed * 7_919 + 101 + seed_offset)
    limits = joint_limits(hand).to(dtype=torch.float64)
    poses = [sample_plausible_poses(count or e.hands, limits, generator=g).double()]
    if data is not None and e.data_copies > 0:
        base = data_poses(data).repeat(e.data_copies, 1, 1)
        angles = pose_to_anatomical(base, limits)
        angles = angles + torch.randn(angles.shape, generator=g, dtype=torch.float64) * e.data_jitter
        jittered = clamp_to_limits(anatomical_to_pose(angles, limits), limits)
        jittered[:, 0] = matrix_to_axis_angle(random_rotations(len(base), generator=g, dtype=torch.float64))
        poses.append(jittered)
    pose = torch.cat(poses)
    shape = torch.randn(len(pose), hand.num_betas, generator=g, dtype=torch.float64).clamp(-e.shape_clip, e.shape_clip)
    return pose, shape


def build_module(experiment: IKNetExperiment, hand) -> TaskModule:
    """IKNet and its loss in a :class:`TaskModule`."""
    loss = functools.partial(iknet_loss, hand=hand, config=experiment.model)
    return TaskModule(IKNet(experiment.model, hand), loss, experiment.train)


def train_iknet(out: str | Path, experiment: IKNetExperiment = PRESETS["cpu"], data: str | Path | None = None,
                resume: bool = False, progress: bool = True) -> FitResult:
    """Train IKNet for the default hand model in the run folder ``out`` (see the module docstring)."""
    hand = load_hand_model()
    seed = experiment.train.seed
    pose, shape = training_hands(hand, experiment, data)
    train = HandSamples(pose, shape, hand, experiment.noise_mm, seed, tagged=True)
    val_pose, val_shape = training_hands(hand, replace(experiment, data_copies=0), None, seed_offset=1,
                                         count=experiment.val_hands)
    val = HandSamples(val_pose, val_shape, hand, experiment.noise_mm, seed + 1, tagged=False)
    return fit(lambda: build_module(experiment, hand),
               DataModule(train, val, experiment.train, collate=collate, tag_epoch=True), experiment, out,
               resume=resume, progress=progress)
