"""The DeepSDF latent-mean prior (Park et al., CVPR 2019; CHORD Sec. 3.4, "deep latent mean").

An auto-decoder: every training instance ``i`` owns a latent code ``z_i`` (initialised from
N(0, 0.01^2)), and one MLP decoder ``f(z, x) -> s`` maps a code and a point of the normalised
canonical frame (``x = p / scale``, so every training shape lies in the unit sphere) to a
signed distance in normalised units (``s = sdf / scale``). Codes and decoder are optimised
jointly; the prior is the decoder at the MEAN of the learned codes, its mesh the zero level
set extracted by marching cubes in the normalised cube [-1, 1]^3 and scaled to metres.

DeepSDF's choices (facebookresearch/DeepSDF: ``networks/deep_sdf_decoder.py``,
``train_deep_sdf.py``, ``reconstruct.py``, ``deep_sdf/data.py``, ``examples/*/specs.json``),
scaled down for the CPU by default (:class:`DeepSDFConfig` gives the GPU-sized settings):

* decoder: ``layers`` fully connected hidden layers of ``width`` (8 x 512), weight norm on
  every hidden layer, ReLU, dropout (0.2 in the examples, off here by default); the input
  ``[z, x]`` is concatenated again to the input of hidden layer ``latent_in`` (4) and the layer
  before it outputs ``width - (latent + 3)`` features so the widths match; a linear output
  layer followed by tanh. One departure: the output layer starts with zero bias and weights
  x 0.01 so that the first predictions lie inside the clamp band (see :class:`DeepSDFDecoder`).
* loss: ``|clamp(f, -d, d) - clamp(s, -d, d)|`` averaged over the samples, ``d = 0.1``,
  plus the code regulariser ``lambda * min(1, epoch / 100) * mean_i ||z_i||^2`` over the
  batch's codes. The paper writes the prior term as ``||z||^2 / sigma^2`` with sigma = 0.01 for
  a loss SUMMED over samples; the released code averages the L1 over samples and weights the
  code term with ``CodeRegularizationLambda = 1e-4`` (= sigma^2), which is what we use.
* Adam with one learning rate for the decoder (5e-4) and one for the codes (1e-3), each
  halved every 500 of 2000 epochs (step schedule ``lr0 * factor ** (e // interval)`` in the
  0-based epoch ``e``);
  codes are kept inside the ball of radius ``CodeBound = 1``.
* an epoch visits every shape once in batches of ``shapes_per_batch`` (8) shapes, drawing
  ``samples_per_shape`` (16384) of each shape's samples, half with positive and half with
  non-positive SDF (with replacement), as DeepSDF's loader does.
* inference on an unseen shape (:func:`fit_instance`): the decoder frozen, one code optimised
  with Adam (lr 5e-3, divided by 10 half-way, 800 iterations, 8000 balanced samples per
  iteration) against the same clamped L1 plus the code regulariser. DeepSDF starts from the
  mean code; we also start from the training codes that fit the samples best and keep the
  best start (``starts``; see :func:`chord.prior.latent.fit_code`).

Training runs on the engine (:mod:`chord.engine`, through
:func:`chord.prior.autodecoder.train_auto_decoder`): the codes are an embedding of the
:class:`chord.prior.autodecoder.AutoDecoder` network, an epoch's item per shape draws its balanced
samples from ``(seed, epoch, shape)``, the learning rates are two parameter groups on the engine's
step schedule and the codes are projected into their ball after every optimiser step. A run
resumed from its run folder (``checkpoint_dir``: ``config.yaml``, ``data.json``,
``checkpoints/last.ckpt``) ends bit-identical to an uninterrupted run on the CPU; it is resumed
only with the same training settings, seed and instances; ``epochs`` may grow (the schedules do
not depend on the total), so a finished run can be continued. Training leaves the caller's random
generators as they were.
"""

from __future__ import annotations

import functools
import logging
from dataclasses import dataclass, replace
from pathlib import Path

import torch
from torch import nn

from chord.config import SEED_MAX, Config, ConfigError, from_dict, setting, to_dict
from chord.engine import TrainConfig
from chord.prior.autodecoder import AutoDecoder, device_settings, log_every_steps, project_codes, train_auto_decoder
from chord.prior.data import ShapeSet
from chord.prior.latent import CodeSDF, FitResult, clamped_l1, fit_code

_log = logging.getLogger(__name__)

# config fields that do not change the optimisation up to a checkpoint's epoch: a checkpoint may be
# resumed with other values (more epochs continue a run; the schedules do not depend on the total)
_RESUMABLE_FIELDS = ("epochs", "log_every", "checkpoint_every", "mesh_resolution", "device")


@dataclass(frozen=True)
class DeepSDFConfig(Config):
    """Settings of the DeepSDF prior (CPU defaults: about 4 minutes for 16 shapes on 2 cores).

    The CPU defaults take twice DeepSDF's learning rates and half its batch (more, larger
    steps in a 300-epoch budget): on 16 mugs that lowered the final clamped L1 from 0.0077 to
    0.0049 and a training code's own reconstruction error from about 23 to 6 mm^2. DeepSDF's
    own (GPU) settings are the preset :data:`PAPER` (``chord config show prior.deepsdf.paper``).
    """

    latent_size: int = setting(64, ge=1, le=4096)
    """Code dimension L."""
    width: int = setting(256, ge=1, le=8192)
    """Width of the decoder's hidden layers."""
    layers: int = setting(8, ge=2, le=64)
    """Number of hidden layers of the decoder."""
    latent_in: int = setting(4, ge=1, le=64)
    """Index (1..layers-1) of the hidden layer whose input gets [z, x] again."""
    weight_norm: bool = True
    """Weight normalisation of the hidden layers."""
    dropout: float = setting(0.0, ge=0, lt=1)
    """Dropout probability after every hidden layer during training (0: none)."""
    epochs: int = setting(300, ge=1, le=1_000_000)
    """Training epochs (each visits every shape once)."""
    samples_per_shape: int = setting(2048, ge=1, le=1_000_000)
    """SDF samples drawn per shape per step."""
    shapes_per_batch: int = setting(4, ge=1, le=65_536)
    """Shapes per optimiser step."""
    balanced: bool = True
    """Draw half the samples from positive and half from non-positive SDF values."""
    lr_decoder: float = setting(1e-3, gt=0)
    """Initial Adam learning rate of the decoder."""
    lr_codes: float = setting(2e-3, gt=0)
    """Initial Adam learning rate of the codes."""
    lr_interval: int = setting(100, ge=1, le=1_000_000)
    """Both learning rates are multiplied by lr_factor every this many epochs."""
    lr_factor: float = setting(0.5, gt=0, le=1)
    """Step factor of the learning rates."""
    clamp: float = setting(0.1, gt=0)
    """Clamping distance d of the L1 loss (normalised units)."""
    code_init_std: float = setting(0.01, ge=0)
    """Standard deviation of the initial codes."""
    code_reg: float = setting(1e-4, ge=0)
    """Lambda of the code regulariser (ramped in over code_reg_ramp epochs)."""
    code_reg_ramp: int = setting(15, ge=0, le=1_000_000)
    """Epochs over which the code regulariser ramps in."""
    code_bound: float = 1.0
    """Codes are projected into the ball of this radius after every step (<= 0: off)."""
    mesh_resolution: int = setting(128, ge=2, le=512)
    """Marching-cubes grid points per side of the prior mesh."""
    log_every: int = setting(25, ge=1, le=1_000_000)
    """A log line every this many epochs."""
    checkpoint_every: int = setting(50, ge=1, le=1_000_000)
    """With a checkpoint_dir (the engine's run folder), checkpoints/last.ckpt every this many epochs (and at the end)."""
    device: str = "cpu"
    """Device of the training ('cpu', 'cuda', 'cuda:1')."""
    seed: int = setting(0, ge=0, le=SEED_MAX)
    """Seeds every random choice of the build."""

    def check(self) -> None:
        if not 1 <= self.latent_in < self.layers:
            raise ConfigError("latent_in", f"must lie in [1, layers-1] = [1, {self.layers - 1}], got {self.latent_in}")
        if self.width <= self.latent_size + 3:
            raise ConfigError("width", f"({self.width}) must exceed latent_size + 3 ({self.latent_size + 3}) "
                              "for the re-injection of [z, x]")


PAPER = replace(DeepSDFConfig(), latent_size=256, width=512, epochs=2000, samples_per_shape=16384, shapes_per_batch=8,
                dropout=0.2, lr_decoder=5e-4, lr_codes=1e-3, lr_interval=500, code_reg_ramp=100, mesh_resolution=256,
                device="cuda")
"""DeepSDF's own settings (``examples/*/specs.json``), for a GPU."""

PRESETS = {"cpu": DeepSDFConfig(), "paper": PAPER}
"""Named DeepSDF settings (``chord config show prior.deepsdf.paper``)."""


class DeepSDFDecoder(nn.Module):
    """DeepSDF's decoder f(z, x): (N,L) codes and (N,3) normalised points -> (N,) normalised SDF in (-1, 1)."""

    def __init__(self, latent_size: int, width: int = 256, layers: int = 8, latent_in: int = 4,
                 weight_norm: bool = True, dropout: float = 0.0):
        super().__init__()
        self.latent_size, self.latent_in, self.dropout = latent_size, latent_in, dropout
        d_in = latent_size + 3
        dims = [d_in] + [width] * layers + [1]
        self.layers = nn.ModuleList()
        for i in range(layers + 1):
            # the layer before latent_in leaves room for the re-injected [z, x]
            n_out = dims[i + 1] - d_in if i + 1 == latent_in else dims[i + 1]
            lin = nn.Linear(dims[i], n_out)
            if weight_norm and i < layers:
                lin = nn.utils.parametrizations.weight_norm(lin)
            self.layers.append(lin)
        # the output starts near 0, inside the clamp band: where a prediction and its target
        # both lie beyond +-d the clamped loss has no gradient, and torch's default init can put
        # the whole initial output there (about 0.1 for small decoders), which never trains
        with torch.no_grad():
            self.layers[-1].weight.mul_(0.01)
            self.layers[-1].bias.zero_()

    def forward(self, z: torch.Tensor, x: torch.Tensor) -> torch.Tensor:
        inp = torch.cat([z, x], dim=1)
        h = inp
        last = len(self.layers) - 1
        for i, lin in enumerate(self.layers):
            if i == self.latent_in:
                h = torch.cat([h, inp], dim=1)
            h = lin(h)
            if i < last:
                h = torch.relu(h)
                if self.dropout > 0:
                    h = nn.functional.dropout(h, p=self.dropout, training=self.training)
        return torch.tanh(h).squeeze(1)


def make_decoder(config: DeepSDFConfig) -> DeepSDFDecoder:
    """The decoder of ``config`` (freshly initialised with torch's default Linear init)."""
    return DeepSDFDecoder(config.latent_size, config.width, config.layers, config.latent_in, config.weight_norm,
                          config.dropout)


# ----------------------------------------------------------------------------------------- training


def train_config(config: DeepSDFConfig, n_shapes: int) -> TrainConfig:
    """The engine's settings of a DeepSDF training on ``n_shapes``: batches of ``shapes_per_batch`` shapes,
    Adam at ``lr_decoder`` (the codes' group at ``lr_codes``), both multiplied by ``lr_factor`` every
    ``lr_interval`` epochs, a checkpoint every ``checkpoint_every`` epochs, no best checkpoint."""
    steps = -(-n_shapes // config.shapes_per_batch)
    return TrainConfig(epochs=config.epochs, batch_size=config.shapes_per_batch, lr=config.lr_decoder, lr_milestones=(),
                       lr_every=config.lr_interval, lr_factor=config.lr_factor, num_workers=0, seed=config.seed,
                       log_every_steps=log_every_steps(steps), checkpoint_every_epochs=config.checkpoint_every,
                       monitor="", **device_settings(config.device))


def deepsdf_loss(output: dict, batch: dict, config: DeepSDFConfig) -> dict[str, torch.Tensor]:
    """DeepSDF's loss of a batch of B shapes x S samples (normalised units).

    Args:
        output: :class:`chord.prior.autodecoder.AutoDecoder`'s ``{"codes": (B,L), "out": (B*S,) predictions}``.
        batch: a :class:`chord.prior.autodecoder.ShapeDraws` batch (``"sdf"`` (B,S), ``"epoch"`` (B,) 0-based).
    Returns:
        ``{"total": l1 + code_reg * min(1, epoch / code_reg_ramp) * code, "l1": clamped L1, "code": mean |z|^2}``
        with the 1-based epoch.
    """
    epoch = int(batch["epoch"][0]) + 1
    ramp = min(1.0, epoch / config.code_reg_ramp) if config.code_reg_ramp > 0 else 1.0
    l1 = clamped_l1(output["out"], batch["sdf"].reshape(-1), config.clamp)
    code = output["codes"].pow(2).sum(1).mean()
    return {"total": l1 + config.code_reg * ramp * code, "l1": l1, "code": code}


def train(shapes: ShapeSet, config: DeepSDFConfig = DeepSDFConfig(), progress: bool = True,
          checkpoint_dir: str | Path | None = None) -> tuple[DeepSDFDecoder, torch.Tensor, dict]:
    """Train the auto-decoder on ``shapes`` with the engine (:func:`chord.prior.autodecoder.train_auto_decoder`),
    seeded by ``config.seed``; ``checkpoint_dir`` is the engine's run folder, resumed when it holds this run.

    Returns:
        (decoder on the CPU in eval mode, codes (n_shapes, L) float32 CPU, log) with log
        ``{"losses": [per-epoch mean total loss], "losses_l1": [...], "resumed_from_epoch": int | None}``.
    Raises:
        ValueError: bad samples (naming the instance); ConfigError: ``checkpoint_dir`` holds another run.
    """
    after = functools.partial(project_codes, config.code_bound) if config.code_bound > 0 else None
    trained = train_auto_decoder(
        "deepsdf", shapes, config, train_config(config, len(shapes)),
        lambda: AutoDecoder(make_decoder(config), len(shapes), config.latent_size, config.code_init_std),
        functools.partial(deepsdf_loss, config=config), samples=config.samples_per_shape,
        lrs={"decoder": config.lr_decoder, "codes": config.lr_codes}, resume_free=_RESUMABLE_FIELDS,
        log_every=config.log_every, logger=_log, balanced=config.balanced, after_step=after,
        checkpoint_dir=checkpoint_dir, progress=progress)
    history = trained.history
    log = {"losses": [h["total"] for h in history], "losses_l1": [h["l1"] for h in history],
           "resumed_from_epoch": trained.resumed_from_epoch}
    return trained.network.decoder, trained.network.codes.weight.detach().clone(), log


# ----------------------------------------------------------------------------------------- evaluation


def _payload_parts(payload: dict) -> tuple[DeepSDFConfig, DeepSDFDecoder, torch.Tensor, float]:
    missing = [k for k in ("config", "decoder", "codes", "mean_code", "scale") if k not in payload]
    if missing:
        raise ValueError(f"DeepSDF payload lacks {missing}")
    config = from_dict(DeepSDFConfig, payload["config"])
    decoder = make_decoder(config)
    decoder.load_state_dict(payload["decoder"])
    return config, decoder.eval(), payload["mean_code"].float(), float(payload["scale"])


def sdf_from_payload(payload: dict) -> CodeSDF:
    """The prior's SDF (the decoder at the mean training code): torch (N,3) m -> (N,) m, differentiable."""
    _, decoder, mean_code, scale = _payload_parts(payload)
    return CodeSDF(decoder, mean_code, scale, "the DeepSDF decoder")


def build(shapes: ShapeSet, config: DeepSDFConfig = DeepSDFConfig(), progress: bool = True,
          checkpoint_dir: str | Path | None = None):
    """Build the DeepSDF latent-mean prior of ``shapes``.

    Returns:
        (mesh, payload, metadata): the prior surface (canonical frame, metres), the payload
        ``{"config", "decoder" (state_dict), "codes" (n,L), "mean_code" (L,), "scale",
        "instance_ids"}`` for :func:`sdf_from_payload` / :func:`fit_instance`, and metadata
        (config, per-epoch losses, code statistics, the epoch resumed from).
    """
    decoder, codes, log = train(shapes, config, progress=progress, checkpoint_dir=checkpoint_dir)
    mean_code = codes.mean(0)
    mesh = CodeSDF(decoder, mean_code, shapes.scale, "the DeepSDF decoder").mesh(config.mesh_resolution)
    payload = {
        "config": to_dict(config),
        "decoder": {k: v.detach().cpu() for k, v in decoder.state_dict().items()},
        "codes": codes,
        "mean_code": mean_code,
        "scale": float(shapes.scale),
        "instance_ids": list(shapes.instance_ids),
    }
    norms = codes.norm(dim=1)
    extra = {
        "config": to_dict(config),
        "epochs": config.epochs,
        "final_loss": log["losses"][-1] if log["losses"] else None,
        "losses": [float(x) for x in log["losses"]],
        "losses_l1": [float(x) for x in log["losses_l1"]],
        "resumed_from_epoch": log["resumed_from_epoch"],
        "code_norm_mean": float(norms.mean()),
        "mean_code_norm": float(mean_code.norm()),
    }
    return mesh, payload, extra


# ----------------------------------------------------------------------------------------- inference


def fit_instance(payload: dict, points, sdf, iterations: int = 800, seed: int = 0, progress: bool = False, *,
                 samples: int = 8000, lr: float = 5e-3, starts: int = 4, code_reg: float | None = None,
                 device: str = "cpu") -> FitResult:
    """DeepSDF inference: optimise a code against an (unseen) shape's SDF samples, decoder frozen.

    DeepSDF's ``reconstruct``: Adam on the code (``lr``, divided by 10 after half the
    iterations), each iteration on ``samples`` balanced samples (half positive, half
    non-positive SDF) drawn with replacement; loss: clamped L1 (the payload's clamp) +
    ``code_reg * ||z||^2`` (default the payload's). It starts from the mean training code and,
    with ``starts`` > 1, also from the ``starts - 1`` training codes that fit the samples best,
    keeping the best (:func:`chord.prior.latent.fit_code`); ``starts=1`` is DeepSDF's own.

    Args:
        payload: a DeepSDF prior payload (``Prior`` files hold it; :func:`build` returns it).
        points: (N,3) sample points, canonical frame, metres; sdf: (N,) their signed distances (m).
        iterations: optimiser steps; seed: seeds the sample draws.
    Returns:
        :class:`chord.prior.latent.FitResult`.
    Raises:
        ValueError: bad shapes or values of the samples or settings.
    """
    config, decoder, mean_code, scale = _payload_parts(payload)
    ids = payload.get("instance_ids") or [str(i) for i in range(len(payload["codes"]))]
    training = {f"train:{iid}": c for iid, c in zip(ids, payload["codes"].float(), strict=True)}
    return fit_code(decoder, scale, points, sdf, clamp=config.clamp, start_codes={"mean": mean_code},
                    training_codes=training, starts=starts, iterations=iterations, samples=samples, lr=lr,
                    code_reg=config.code_reg if code_reg is None else float(code_reg), seed=seed, device=device,
                    progress=progress, what="deepsdf fit")
