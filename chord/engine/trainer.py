"""The training engine: one Lightning ``Trainer`` setup for every network of chord.

A run lives in one folder::

    RUN/config.yaml              the resolved experiment config (written atomically)
    RUN/code.json                the code that ran it (chord.io.version.code_version: version, commit, dirty)
    RUN/data.json                what it trains on, when the caller names it (e.g. a prior's instances)
    RUN/checkpoints/last.ckpt    the resume point: every ``train.checkpoint_every_epochs`` epochs and the last
    RUN/checkpoints/best.ckpt    the lowest ``train.monitor`` so far (none with an empty monitor)
    RUN/logs/version_K/          CSV logs (metrics.csv) of the K-th start of the run
    RUN/logs/curves.png          the training curves of all starts (redrawn during and after training)
    RUN/tensorboard/version_K/   TensorBoard events (``tensorboard --logdir RUN/tensorboard``)

Every checkpoint also holds the resolved config (key ``"chord_config"``); resuming with a
different config (or other data) is refused, naming the differing fields (``train.epochs`` may
grow, and ``train.num_workers`` and ``train.checkpoint_every_epochs`` change, without changing the
run). Determinism: the weights are built after ``seed_everything(train.seed)``, the sample order
is :class:`EpochShuffle` of ``(seed, epoch)``, torch's generator is reseeded from ``(seed,
epoch, step)`` before every step (:class:`chord.engine.module.TaskModule`), Lightning runs with
``deterministic=True``; a resumed run therefore repeats an uninterrupted one bit for bit on the
CPU. :func:`fit` leaves the caller's random generators (torch, numpy, ``random``) as they were.

Scale-out is a config away: ``--set train.accelerator=gpu train.devices=8 train.num_nodes=2
train.strategy=ddp``. On a SLURM cluster launch one task per GPU, e.g.::

    #SBATCH --nodes=2 --ntasks-per-node=8 --gpus-per-node=8
    srun chord train preceding --data DIR --out RUN \\
        --set train.accelerator=gpu train.devices=8 train.num_nodes=2 train.strategy=ddp

(Lightning reads the ranks from SLURM's environment.)
"""

from __future__ import annotations

import contextlib
import json
import logging
import random
import warnings
from collections.abc import Callable, Iterable, Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytorch_lightning as pl
import torch
from pytorch_lightning.callbacks import Callback, Checkpoint, LearningRateMonitor, ModelCheckpoint
from pytorch_lightning.loggers import CSVLogger, TensorBoardLogger

from chord.config import Config, ConfigError, require_same, resolve, to_dict, to_yaml
from chord.engine.config import TrainConfig
from chord.engine.curves import TrainingCurves
from chord.engine.module import TaskModule
from chord.io.atomic import atomic_path
from chord.io.version import code_version

log = logging.getLogger(__name__)

CONFIG_FILE = "config.yaml"
CODE_FILE = "code.json"
DATA_FILE = "data.json"
LAST = "last.ckpt"
CHECKPOINT_KEY = "chord_config"
RESUME_FREE = ("train.epochs", "train.num_workers", "train.checkpoint_every_epochs")
"""Config fields that may differ when a run is resumed (they do not change the epochs already run)."""


class _ConfigRecord(Callback):
    """Writes the resolved config into every checkpoint and checks it when one is loaded."""

    def __init__(self, config: Config, resume_free: Iterable[str]):
        self.config, self.resume_free = config, tuple(resume_free)

    def on_save_checkpoint(self, trainer, pl_module, checkpoint: dict) -> None:
        checkpoint[CHECKPOINT_KEY] = to_dict(self.config)

    def on_load_checkpoint(self, trainer, pl_module, checkpoint: dict) -> None:
        if CHECKPOINT_KEY not in checkpoint:
            raise ValueError("the checkpoint holds no chord config; it was not written by chord's training engine")
        require_same(checkpoint[CHECKPOINT_KEY], self.config, "the checkpoint", ignore=self.resume_free)


class _LastCheckpoint(Checkpoint):
    """Writes the resume point ``path`` after every ``every``-th epoch and after the last one.

    (Lightning's ``save_last`` refreshes it only when the best checkpoint changes, and its
    ``every_n_epochs`` skips the last epoch.)
    """

    def __init__(self, path: Path, every: int):
        self.path, self.every = path, every

    def on_train_epoch_end(self, trainer, pl_module) -> None:
        done = trainer.current_epoch + 1
        if done % self.every == 0 or done >= trainer.max_epochs:
            trainer.save_checkpoint(self.path)


class EpochLog(Callback):
    """A log line ``"NAME epoch E/N: total 0.012345, l1 ..."`` (the epoch means of the ``train/*``
    terms, ``total`` first) every ``every`` epochs and after the last, on global rank 0."""

    def __init__(self, name: str, every: int, logger: logging.Logger):
        self.name, self.every, self.logger = name, every, logger

    def on_train_epoch_end(self, trainer, pl_module) -> None:
        done = trainer.current_epoch + 1
        if not trainer.is_global_zero or (done % self.every and done < trainer.max_epochs):
            return
        terms = {k[len("train/"): -len("_epoch")]: float(v) for k, v in trainer.callback_metrics.items()
                 if k.startswith("train/") and k.endswith("_epoch")}
        shown = ", ".join(f"{k} {v:.6f}" for k, v in sorted(terms.items(), key=lambda kv: (kv[0] != "total", kv[0])))
        self.logger.info(f"{self.name} epoch {done}/{trainer.max_epochs}: {shown}")


@dataclass
class FitResult:
    """What :func:`fit` leaves behind: the run folder, the checkpoints and the final logged metrics."""

    out: Path
    last: Path
    best: Path | None
    metrics: dict[str, float]
    resumed_from_epoch: int | None


def check_run_folder(out: Path, config: Config, resume: bool, resume_free: Iterable[str] = RESUME_FREE,
                     data: Mapping | None = None) -> Path | None:
    """Refuse to mix runs in one folder; returns the checkpoint to resume from (or None).

    Raises:
        ConfigError: ``out`` holds a run and ``resume`` is False, or it holds a run of another
            config (the differing fields named) or on other ``data`` (the differing keys named),
            or its config file is unreadable.
    """
    path = out / CONFIG_FILE
    if not path.is_file():
        return None
    if not resume:
        raise ConfigError(None, f"{out} already holds a run; pass --resume to continue it or choose another --out")
    stored = to_dict(resolve(type(config)(), files=[path]))
    require_same(stored, config, f"the run in {out}", ignore=resume_free)
    if data is not None and (out / DATA_FILE).is_file():
        before = json.loads((out / DATA_FILE).read_text())
        now = json.loads(json.dumps(dict(data)))
        differ = sorted(k for k in set(before) | set(now) if before.get(k) != now.get(k))
        if differ:
            raise ConfigError(None, f"the run in {out} was trained on other data (other {', '.join(differ)}); "
                              "use the same data or another run folder")
    last = out / "checkpoints" / LAST
    return last if last.is_file() else None


def read_resume_epoch(ckpt: Path) -> int:
    """The last finished epoch of a run's ``last.ckpt``, after checking the file is a readable, undamaged
    training checkpoint (``weights_only``, CRC-checked) whose network weights are finite.

    Raises:
        ValueError: one line naming the file: unreadable, refused, damaged, not a training checkpoint, or
            NaN or inf in its weights.
    """
    from chord.io.torch_file import read_torch_file, require_finite_tensors

    ck = read_torch_file(ckpt, "training checkpoint")
    if not isinstance(ck, dict) or not isinstance(ck.get("epoch"), int) or not isinstance(ck.get("state_dict"), dict):
        raise ValueError(f"{ckpt}: not a chord training checkpoint (no epoch and state_dict); delete it to start over")
    require_finite_tensors(ck["state_dict"], ckpt, allow_inf=True)  # buffers may hold infinite bounds
    return int(ck["epoch"])


@contextlib.contextmanager
def kept_random_state() -> Iterator[None]:
    """Restore torch's (CPU and initialised CUDA), numpy's and ``random``'s global generators on exit."""
    cuda = torch.cuda.is_available() and torch.cuda.is_initialized()
    states = (torch.get_rng_state(), torch.cuda.get_rng_state_all() if cuda else None, np.random.get_state(),
              random.getstate())
    try:
        yield
    finally:
        torch.set_rng_state(states[0])
        if states[1] is not None:
            torch.cuda.set_rng_state_all(states[1])
        np.random.set_state(states[2])
        random.setstate(states[3])


def fit(build: Callable[[], TaskModule], datamodule: pl.LightningDataModule, config: Config, out: str | Path,
        resume: bool = False, progress: bool = True, resume_free: Iterable[str] = RESUME_FREE,
        train: TrainConfig | None = None, data: Mapping | None = None, callbacks: Iterable[Callback] = (),
        curves: bool = True) -> FitResult:
    """Train a network in the run folder ``out`` (see the module docstring).

    Args:
        build: makes the :class:`TaskModule` (called after ``seed_everything(train.seed)``, so the
            initial weights follow the seed).
        datamodule: the data (usually :class:`chord.engine.datamodule.DataModule`).
        config: the whole resolved experiment config, recorded in the run folder and checkpoints.
        out: the run folder. resume: continue the run in ``out`` from ``checkpoints/last.ckpt``.
        progress: progress bars (else the CSV/TensorBoard logs only).
        resume_free: the fields of ``config`` that may change on resume.
        train: the trainer's settings; default ``config.train`` (or ``config``, if a :class:`TrainConfig`).
        data: a JSON-able description of the training data (e.g. instance ids), kept in ``RUN/data.json``;
            resuming on other data is refused.
        callbacks: more Lightning callbacks (e.g. :class:`EpochLog`).
        curves: draw ``logs/curves.png`` (off for a run folder nobody will look at: a second or so a run).
    Returns:
        :class:`FitResult`.
    Raises:
        ConfigError: the folder holds another run, a run of another config or on other data, or a
            run with more epochs than ``train.epochs``.
    """
    out = Path(out)
    ckpt = check_run_folder(out, config, resume, resume_free, data)
    if train is None:
        train = config if isinstance(config, TrainConfig) else getattr(config, "train", None)
    if not isinstance(train, TrainConfig):
        raise TypeError(f"{type(config).__name__} has no `train: TrainConfig` field")
    resumed = None
    if ckpt is not None:
        resumed = read_resume_epoch(ckpt) + 1
        if resumed > train.epochs:
            raise ConfigError(None, f"{ckpt}: the run has {resumed} epochs, more than the {train.epochs} asked")
    out.mkdir(parents=True, exist_ok=True)
    with atomic_path(out / CONFIG_FILE) as tmp:
        tmp.write_text(to_yaml(config))
    with atomic_path(out / CODE_FILE) as tmp:  # which code trained it (a resume by other code overwrites it)
        tmp.write_text(json.dumps(code_version(), indent=1) + "\n")
    if data is not None:
        with atomic_path(out / DATA_FILE) as tmp:
            tmp.write_text(json.dumps(dict(data), indent=1) + "\n")
    with kept_random_state():
        pl.seed_everything(train.seed, workers=True, verbose=False)
        module = build()
        if not isinstance(module, TaskModule):
            raise TypeError(f"build() must return a TaskModule, got {type(module).__name__}")
        has_val = bool(getattr(datamodule, "val_set", True))
        monitor = (train.monitor if has_val else "train/total_epoch") if train.monitor else None
        checkpoints = [_LastCheckpoint(out / "checkpoints" / LAST, train.checkpoint_every_epochs)]
        best = None
        if monitor is not None:
            best = ModelCheckpoint(dirpath=out / "checkpoints", filename="best", monitor=monitor, mode="min",
                                   save_top_k=1, auto_insert_metric_name=False, enable_version_counter=False)
            checkpoints.insert(0, best)
        first = train.first_device
        devices = list(range(first, first + train.devices)) if first else train.devices
        trainer = pl.Trainer(
            accelerator=train.accelerator, devices=devices, num_nodes=train.num_nodes, strategy=train.strategy,
            precision=train.precision, max_epochs=train.epochs, deterministic=True, use_distributed_sampler=False,
            gradient_clip_val=train.grad_clip or None, log_every_n_steps=train.log_every_steps,
            check_val_every_n_epoch=train.val_every_epochs, enable_progress_bar=progress,
            enable_model_summary=progress, num_sanity_val_steps=0, default_root_dir=out,
            logger=[CSVLogger(out, name="logs"), TensorBoardLogger(out, name="tensorboard", default_hp_metric=False)],
            callbacks=[*checkpoints, LearningRateMonitor(logging_interval="epoch"), _ConfigRecord(config, resume_free),
                       *([TrainingCurves(out)] if curves else []), *callbacks],
        )
        if resumed is not None:
            log.info(f"resuming {out} from {ckpt} (epoch {resumed} done)")
        log.info(f"training: logs in {out}/logs and {out}/tensorboard, checkpoints in {out}/checkpoints")
        with warnings.catch_warnings():
            # resuming writes into the run's own checkpoint folder, on purpose
            warnings.filterwarnings("ignore", message="Checkpoint directory .* exists and is not empty")
            trainer.fit(module, datamodule=datamodule, ckpt_path=ckpt)
    best_path = Path(best.best_model_path) if best is not None and best.best_model_path else None
    metrics = {k: float(v) for k, v in trainer.callback_metrics.items()}
    return FitResult(out, out / "checkpoints" / LAST, best_path, metrics, resumed)
