"""Settings of the training engine: optimiser, schedule, hardware, logging (``train.*`` keys)."""

from __future__ import annotations

from dataclasses import dataclass, replace

from chord.config import SEED_MAX, Config, ConfigError, setting


@dataclass(frozen=True)
class TrainConfig(Config):
    """How a network is trained (the ``train`` part of every experiment config)."""

    epochs: int = setting(30, ge=1, le=1_000_000)
    """Training epochs."""
    batch_size: int = setting(16, ge=1, le=65_536)
    """Samples per optimiser step on each device."""
    optimizer: str = setting("adam", choices=("adam", "adamw"))
    """Optimiser: 'adam' or 'adamw' (decoupled weight decay)."""
    lr: float = setting(1e-3, gt=0)
    """Initial learning rate."""
    weight_decay: float = setting(0.0, ge=0)
    """Weight decay (L2 for 'adam', decoupled for 'adamw')."""
    lr_milestones: tuple[int, ...] = setting((20,), ge=1, le=1_000_000)
    """Epochs after which the learning rate is multiplied by lr_factor (a step schedule)."""
    lr_every: int = setting(0, ge=0, le=1_000_000)
    """Also multiply the learning rate by lr_factor after every this many epochs (0: only at lr_milestones)."""
    lr_factor: float = setting(0.1, gt=0, le=1)
    """Factor of each learning-rate step."""
    grad_clip: float = setting(0.0, ge=0)
    """Clip the gradient norm to this value (0: no clipping)."""
    accelerator: str = setting("cpu", choices=("cpu", "gpu", "cuda", "mps", "auto"))
    """Hardware: 'cpu', 'gpu' (CUDA), 'mps' or 'auto'."""
    devices: int = setting(1, ge=1, le=1024)
    """Devices (GPUs, or CPU processes with a ddp strategy) per node."""
    first_device: int = setting(0, ge=0, le=1023)
    """Index of the first GPU used on each node (GPUs first_device .. first_device + devices - 1)."""
    num_nodes: int = setting(1, ge=1, le=1024)
    """Machines; with more than one, launch one process per device on every node (SLURM: srun)."""
    strategy: str = setting("auto", choices=("auto", "ddp", "ddp_spawn", "ddp_find_unused_parameters_true"))
    """Distribution strategy: 'auto' (one device), 'ddp' (one process per device; gloo on CPU, NCCL on GPU)."""
    precision: str = setting("32-true", choices=("32-true", "16-mixed", "bf16-mixed", "64-true"))
    """Numerical precision of the training."""
    num_workers: int = setting(1, ge=0, le=256)
    """Data-loader worker processes per device (0: load in the main process)."""
    seed: int = setting(0, ge=0, le=SEED_MAX)
    """Seeds the initial weights, the sample order and every augmentation (same seed, same run)."""
    log_every_steps: int = setting(10, ge=1, le=10**9)
    """Optimiser steps between logged training losses."""
    val_every_epochs: int = setting(1, ge=1, le=1_000_000)
    """Epochs between validation passes (and best-checkpoint updates)."""
    checkpoint_every_epochs: int = setting(1, ge=1, le=1_000_000)
    """Epochs between refreshes of the resume point checkpoints/last.ckpt (and always after the last epoch)."""
    monitor: str = "val/total"
    """Logged metric that picks the best checkpoint (lower is better; empty: no best checkpoint)."""

    def check(self) -> None:
        if list(self.lr_milestones) != sorted(set(self.lr_milestones)):
            raise ConfigError("lr_milestones", f"must be increasing epochs, got {list(self.lr_milestones)}")
        if self.first_device and self.accelerator not in ("gpu", "cuda"):
            raise ConfigError("first_device", f"picks a GPU; accelerator={self.accelerator!r} has no device index")
        if self.strategy == "auto" and self.devices * self.num_nodes > 1:
            raise ConfigError("strategy", f"'auto' trains on one device; {self.devices} devices x {self.num_nodes} "
                              "nodes need strategy=ddp")


def lr_scale(config: TrainConfig, epoch: int) -> float:
    """The factor of every initial learning rate in the 0-based ``epoch``: ``lr_factor ** k``, ``k`` the
    ``lr_milestones`` at or below ``epoch`` plus ``epoch // lr_every`` (with ``lr_every``)."""
    k = sum(epoch >= m for m in config.lr_milestones) + (epoch // config.lr_every if config.lr_every else 0)
    return config.lr_factor**k


PAPER = replace(TrainConfig(), epochs=100, batch_size=32, lr=1e-4, lr_milestones=(70,), lr_factor=0.1,
                accelerator="gpu", num_workers=8)
"""CHORD's Appendix A: batch 32, 100 epochs, learning rate 1e-4 decayed to 1e-5 after 70 epochs."""
