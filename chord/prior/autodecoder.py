"""The auto-decoder priors (DeepSDF, DIT) trained on the engine (:mod:`chord.engine`).

An auto-decoder learns one latent code per training shape together with a network
``f(z, x) -> s`` (normalised frame, see :mod:`chord.prior.latent`). On the engine:

* :class:`AutoDecoder` is the network: the codes as an ``nn.Embedding`` (n_shapes x L) plus the
  decoder, optimised jointly; ``forward(batch)`` looks up the batch's codes and decodes its points;
* :class:`ShapeDraws` is the data: one item per shape per epoch, ``samples`` balanced SDF draws
  (:meth:`chord.prior.latent.SampleBank.draw`) seeded by ``(seed, epoch, shape)``; its indices are
  epoch-tagged (``DataModule(tag_epoch=True)``), so a resumed run draws what an uninterrupted one drew;
* :func:`train_auto_decoder` runs :func:`chord.engine.fit` in a run folder (the prior's
  ``checkpoint_dir``, else a temporary one) and reads the per-epoch losses back from its logs.

A method supplies its decoder, loss, learning rates per parameter group, its
:class:`chord.engine.TrainConfig` (epochs, batch of shapes, step schedule, seed, device) and,
for DeepSDF, the projection of the codes into their ball after every step (:func:`project_codes`).
"""

from __future__ import annotations

import contextlib
import logging
import tempfile
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from torch import nn
from torch.utils.data import Dataset

from chord.config import Config, ConfigError
from chord.engine import DataModule, EpochLog, TaskModule, TrainConfig, fit
from chord.engine.curves import read_metrics
from chord.engine.sampling import untag
from chord.prior.data import ShapeSet
from chord.prior.latent import SampleBank

LOG_EVERY_STEPS = 50
"""Optimiser steps between the logged per-step losses of a prior's training (the epoch means are always logged)."""


def log_every_steps(steps_per_epoch: int) -> int:
    """:data:`LOG_EVERY_STEPS`, or every step of an epoch with fewer steps (at least one row an epoch)."""
    return max(1, min(LOG_EVERY_STEPS, int(steps_per_epoch)))


def item_generator(seed: int, epoch: int, index: int) -> torch.Generator:
    """The CPU generator of shape ``index``'s draws in (0-based) ``epoch`` of a run seeded ``seed``."""
    state = np.random.SeedSequence([int(seed), int(epoch), int(index)]).generate_state(1, np.uint64)[0]
    return torch.Generator().manual_seed(int(state) >> 1)


class ShapeDraws(Dataset):
    """One item per shape and epoch: balanced SDF samples drawn from ``(seed, epoch, shape)``.

    Takes epoch-tagged indices ``epoch * n + i`` (:func:`chord.engine.sampling.untag`). An item is
    ``{"index": () int64 shape, "epoch": () int64 (0-based), "points": (S,3) float32, "sdf": (S,) float32}``
    in the normalised frame, ``S = samples``.
    """

    def __init__(self, bank: SampleBank, samples: int, seed: int, balanced: bool = True):
        self.bank, self.samples, self.seed, self.balanced = bank, int(samples), int(seed), balanced

    def __len__(self) -> int:
        return len(self.bank)

    def __getitem__(self, k: int) -> dict[str, torch.Tensor]:
        i, epoch = untag(int(k), len(self.bank))
        x, s = self.bank.draw(i, self.samples, item_generator(self.seed, epoch, i), self.balanced)
        return {"index": torch.tensor(i), "epoch": torch.tensor(epoch), "points": x, "sdf": s}


Decode = Callable[[nn.Module, torch.Tensor, torch.Tensor], object]
"""``decode(decoder, codes (N,L), points (N,3))`` -> what the loss reads as ``output["out"]``."""


def _call(decoder: nn.Module, z: torch.Tensor, x: torch.Tensor) -> torch.Tensor:
    return decoder(z, x)


class AutoDecoder(nn.Module):
    """Per-shape latent codes and a decoder, trained jointly.

    Args:
        decoder: ``f(codes (N,L), x (N,3)) -> (N,)`` normalised SDF (or what ``decode`` reads).
        n_shapes, latent: the code table's size; init_std: the codes start from ``N(0, init_std^2)``.
        max_norm: codes are renormalised to this norm when looked up (``nn.Embedding(max_norm=)``; None: off).
        decode: what ``forward`` computes from the decoder (default: ``decoder(z, x)``).
    ``forward(batch)`` -> ``{"codes": (B,L) the batch's codes, "out": decode(decoder, z (B*S,L), x (B*S,3))}``
    for a :class:`ShapeDraws` batch (B shapes x S samples, shape-major).
    """

    def __init__(self, decoder: nn.Module, n_shapes: int, latent: int, init_std: float, max_norm: float | None = None,
                 decode: Decode = _call):
        super().__init__()
        self.decoder = decoder
        self.codes = nn.Embedding(n_shapes, latent, max_norm=max_norm)
        nn.init.normal_(self.codes.weight, 0.0, init_std)
        self.decode = decode

    def forward(self, batch: Mapping[str, torch.Tensor]) -> dict:
        z = self.codes(batch["index"])
        samples = batch["points"].shape[1]
        x = batch["points"].reshape(-1, 3)
        return {"codes": z, "out": self.decode(self.decoder, z.repeat_interleave(samples, dim=0), x)}


def project_codes(radius: float, network: AutoDecoder) -> None:
    """Scale every code longer than ``radius`` back onto the ball of that radius (in place)."""
    w = network.codes.weight
    norm = w.norm(dim=1, keepdim=True)
    w.mul_(torch.where(norm > radius, radius / norm.clamp_min(1e-12), 1.0))


def device_settings(device: str) -> dict:
    """The engine's ``accelerator``, ``devices`` and ``first_device`` of a prior's ``device``
    ('cpu', 'cuda', 'cuda:N').

    Raises:
        ConfigError: another device name, or CUDA asked for but absent.
    """
    kind, _, index = device.partition(":")
    if kind == "cpu" and not index:
        return {"accelerator": "cpu", "devices": 1, "first_device": 0}
    if kind == "cuda" and (not index or index.isdigit()):
        if not torch.cuda.is_available():
            raise ConfigError("device", f"is {device!r} but CUDA is not available")
        return {"accelerator": "gpu", "devices": 1, "first_device": int(index or 0)}
    raise ConfigError("device", f"must be 'cpu', 'cuda' or 'cuda:N', got {device!r}")


@dataclass
class Trained:
    """A finished auto-decoder training.

    Attributes:
        network: the :class:`AutoDecoder` on the CPU in eval mode.
        history: one dict per epoch, ``{"epoch": e (1-based), term: the epoch's mean}`` for every loss term.
        resumed_from_epoch: the epochs the run folder held when this training started (None: a new run).
    """

    network: AutoDecoder
    history: list[dict]
    resumed_from_epoch: int | None


def epoch_history(run: str | Path) -> list[dict]:
    """Per-epoch means of the ``train/*`` terms of a run folder's logs (all starts joined), epoch 1 first."""
    metrics, _ = read_metrics(run)
    terms = {k[len("train/"): -len("_epoch")]: v for k, (_, v) in metrics.items()
             if k.startswith("train/") and k.endswith("_epoch")}
    n = min((len(v) for v in terms.values()), default=0)
    return [{"epoch": e + 1, **{k: float(v[e]) for k, v in terms.items()}} for e in range(n)]


def train_auto_decoder(name: str, shapes: ShapeSet, config: Config, train: TrainConfig, make_network: Callable[[], AutoDecoder],
                       loss: Callable, *, samples: int, lrs: Mapping[str, float], resume_free: Iterable[str],
                       log_every: int, logger: logging.Logger, balanced: bool = True, drop_last: bool = False,
                       after_step: Callable[[nn.Module], None] | None = None, checkpoint_dir: str | Path | None = None,
                       progress: bool = True) -> Trained:
    """Train an auto-decoder on ``shapes`` with the engine.

    Args:
        name: the method, in log lines (``"deepsdf epoch 25/300: total ..."`` every ``log_every`` epochs).
        config: the method's resolved config, recorded in the run folder (resumes refuse another one,
            up to the ``resume_free`` fields); train: the engine's settings derived from it.
        make_network: builds the :class:`AutoDecoder` (after the engine seeded torch).
        loss: ``loss(output, batch)`` -> ``{"total", ...}``; samples: SDF draws per shape per epoch.
        lrs: learning rates per parameter-name prefix (``{"decoder": 1e-3, "codes": 2e-3}``).
        checkpoint_dir: the run folder (resumed when it holds this run; with its curves,
            ``logs/curves.png``); None: a temporary folder, removed afterwards.
    Returns:
        :class:`Trained`.
    Raises:
        ValueError: no shapes, bad samples (naming the instance); ConfigError: the run folder holds
            another run (another config, other instances or scale, more epochs).
    """
    if len(shapes) == 0:
        raise ValueError(f"{name} needs at least one training shape")
    data = DataModule(ShapeDraws(SampleBank.from_shapes(shapes), samples, train.seed, balanced), None, train,
                      tag_epoch=True, drop_last=drop_last)
    built: list[TaskModule] = []

    def build() -> TaskModule:
        built.append(TaskModule(make_network(), loss, train, lrs, after_step))
        return built[-1]

    identity = {"category": shapes.category, "instance_ids": list(shapes.instance_ids), "scale": float(shapes.scale)}
    folder = (contextlib.nullcontext(checkpoint_dir) if checkpoint_dir is not None
              else tempfile.TemporaryDirectory(prefix=f"chord-{name.lower()}-"))
    with folder as run:
        result = fit(build, data, config, run, resume=True, progress=progress, resume_free=resume_free, train=train,
                     data=identity, callbacks=[EpochLog(name, log_every, logger)], curves=checkpoint_dir is not None)
        history = epoch_history(run)
    network = built[-1].network.cpu().eval()
    return Trained(network, history, result.resumed_from_epoch)
