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
  halved every 500 of 2000 epochs (step schedule ``lr0 * factor ** (epoch // interval)``);
  codes are kept inside the ball of radius ``CodeBound = 1``.
* an epoch visits every shape once in batches of ``shapes_per_batch`` (8) shapes, drawing
  ``samples_per_shape`` (16384) of each shape's samples, half with positive and half with
  non-positive SDF (with replacement), as DeepSDF's loader does.
* inference on an unseen shape (:func:`fit_instance`): the decoder frozen, one code optimised
  with Adam (lr 5e-3, divided by 10 half-way, 800 iterations, 8000 balanced samples per
  iteration) against the same clamped L1 plus the code regulariser. DeepSDF starts from the
  mean code; we also start from the training codes that fit the samples best and keep the
  best start (``starts``; see :func:`chord.prior.latent.fit_code`).

Determinism: every random choice of epoch ``e`` comes from generators seeded with
``(seed, e)`` (inside :func:`torch.random.fork_rng`, so the caller's global state is left as
it was), hence a run resumed from a checkpoint ends bit-identical to an uninterrupted run on
the CPU. Checkpoints (``checkpoint_dir/deepsdf_checkpoint.pt``: decoder, codes, optimiser,
epoch, losses, config, seed, instance ids) are resumed only with the same training settings,
seed and instances; ``epochs`` may grow (the schedules do not depend on the total), so a
finished run can be continued.
"""

from __future__ import annotations

import logging
from dataclasses import asdict, dataclass
from pathlib import Path

import torch
from torch import nn

from chord.prior import latent
from chord.prior.data import ShapeSet
from chord.prior.latent import (
    CodeSDF,
    FitResult,
    SampleBank,
    clamped_l1,
    epoch_generator,
    fit_code,
    load_checkpoint,
    prepare_training,
    run_epochs,
    save_checkpoint,
)

_log = logging.getLogger(__name__)

CHECKPOINT_NAME = "deepsdf_checkpoint.pt"
CHECKPOINT_FORMAT = "chord-deepsdf-checkpoint"
# config fields that do not change the optimisation up to a checkpoint's epoch: a checkpoint may be
# resumed with other values (more epochs continue a run; the schedules do not depend on the total)
_RESUMABLE_FIELDS = ("epochs", "log_every", "checkpoint_every", "mesh_resolution", "device")


@dataclass(frozen=True)
class DeepSDFConfig:
    """Settings of the DeepSDF prior (CPU defaults: about 4 minutes for 16 shapes on 2 cores).

    DeepSDF's own (GPU) settings: ``--set latent_size=256 --set width=512 --set epochs=2000
    --set samples_per_shape=16384 --set shapes_per_batch=8 --set dropout=0.2 --set lr_decoder=5e-4
    --set lr_codes=1e-3 --set lr_interval=500 --set code_reg_ramp=100 --set mesh_resolution=256
    --set device=cuda``. The CPU defaults take twice DeepSDF's learning rates and half its batch
    (more, larger steps in a 300-epoch budget): on 16 mugs that lowered the final clamped L1 from
    0.0077 to 0.0049 and a training code's own reconstruction error from about 23 to 6 mm^2.

    Attributes:
        latent_size: code dimension L.
        width, layers: hidden layer width and count of the decoder.
        latent_in: index (1..layers-1) of the hidden layer whose input gets ``[z, x]`` again.
        weight_norm: weight normalisation of the hidden layers.
        dropout: dropout probability after every hidden layer during training (0: none).
        epochs: training epochs (each visits every shape once).
        samples_per_shape: SDF samples drawn per shape per step.
        shapes_per_batch: shapes per optimiser step.
        balanced: draw half the samples from positive and half from non-positive SDF values.
        lr_decoder, lr_codes: initial Adam learning rates.
        lr_interval, lr_factor: both rates are multiplied by ``lr_factor`` every ``lr_interval`` epochs.
        clamp: clamping distance d of the L1 loss (normalised units).
        code_init_std: standard deviation of the initial codes.
        code_reg: lambda of the code regulariser (ramped in over ``code_reg_ramp`` epochs).
        code_bound: codes are projected into the ball of this radius after every step (<= 0: off).
        mesh_resolution: marching-cubes grid points per side of the prior mesh.
        log_every: a log line every this many epochs.
        checkpoint_every: with a checkpoint_dir, a checkpoint every this many epochs (and at the end).
        device: torch device of the training (``"cpu"``, ``"cuda"``).
    """

    latent_size: int = 64
    width: int = 256
    layers: int = 8
    latent_in: int = 4
    weight_norm: bool = True
    dropout: float = 0.0
    epochs: int = 300
    samples_per_shape: int = 2048
    shapes_per_batch: int = 4
    balanced: bool = True
    lr_decoder: float = 1e-3
    lr_codes: float = 2e-3
    lr_interval: int = 100
    lr_factor: float = 0.5
    clamp: float = 0.1
    code_init_std: float = 0.01
    code_reg: float = 1e-4
    code_reg_ramp: int = 15
    code_bound: float = 1.0
    mesh_resolution: int = 128
    log_every: int = 25
    checkpoint_every: int = 50
    device: str = "cpu"

    def __post_init__(self):
        positive = ("latent_size", "width", "layers", "epochs", "samples_per_shape", "shapes_per_batch",
                    "lr_interval", "mesh_resolution", "log_every", "checkpoint_every")
        for name in positive:
            if int(getattr(self, name)) < 1:
                raise ValueError(f"DeepSDFConfig.{name} must be >= 1, got {getattr(self, name)}")
        if not 1 <= self.latent_in < self.layers:
            raise ValueError(f"DeepSDFConfig.latent_in must lie in [1, layers-1] = [1, {self.layers - 1}], got {self.latent_in}")
        if self.width <= self.latent_size + 3:
            raise ValueError(f"DeepSDFConfig.width ({self.width}) must exceed latent_size + 3 ({self.latent_size + 3}) "
                             "for the re-injection of [z, x]")
        if not 0.0 <= self.dropout < 1.0:
            raise ValueError(f"DeepSDFConfig.dropout must lie in [0, 1), got {self.dropout}")
        if self.clamp <= 0 or self.lr_decoder <= 0 or self.lr_codes <= 0 or self.lr_factor <= 0:
            raise ValueError("DeepSDFConfig.clamp, lr_decoder, lr_codes and lr_factor must be > 0")
        if self.code_init_std < 0 or self.code_reg < 0 or self.code_reg_ramp < 0:
            raise ValueError("DeepSDFConfig.code_init_std, code_reg and code_reg_ramp must be >= 0")
        if self.mesh_resolution < 2:
            raise ValueError(f"DeepSDFConfig.mesh_resolution must be >= 2, got {self.mesh_resolution}")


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


def config_from_dict(d: dict) -> DeepSDFConfig:
    """A :class:`DeepSDFConfig` from ``asdict(config)`` (unknown keys are an error)."""
    return latent.config_from_dict(DeepSDFConfig, d, "DeepSDFConfig")


def step_lr(initial: float, factor: float, interval: int, epoch: int) -> float:
    """DeepSDF's step schedule: ``initial * factor ** (epoch // interval)``."""
    return initial * factor ** (epoch // interval)


# ----------------------------------------------------------------------------------------- training


def _train_epoch(decoder, codes, optimizer, samples: SampleBank, config: DeepSDFConfig, epoch: int, seed: int,
                 device: torch.device) -> dict[str, float]:
    """One epoch (every shape once, in batches); returns the mean total and clamped-L1 losses."""
    g = epoch_generator(seed, epoch)
    torch.manual_seed(int(torch.randint(2**62, (1,), generator=g)))  # dropout (inside fork_rng)
    for group, lr0 in zip(optimizer.param_groups, (config.lr_decoder, config.lr_codes), strict=True):
        group["lr"] = step_lr(lr0, config.lr_factor, config.lr_interval, epoch)
    ramp = min(1.0, epoch / config.code_reg_ramp) if config.code_reg_ramp > 0 else 1.0
    order = torch.randperm(len(samples), generator=g)
    total, total_l1, n_steps = 0.0, 0.0, 0
    S = config.samples_per_shape
    decoder.train()
    for start in range(0, len(order), config.shapes_per_batch):
        batch = order[start : start + config.shapes_per_batch]
        drawn = [samples.draw(int(i), S, g, config.balanced) for i in batch]
        x = torch.cat([d[0] for d in drawn]).to(device)
        s = torch.cat([d[1] for d in drawn]).to(device)
        batch_codes = codes[batch.to(device)]
        z = batch_codes.repeat_interleave(S, dim=0)
        l1 = clamped_l1(decoder(z, x), s, config.clamp)
        loss = l1 + config.code_reg * ramp * batch_codes.pow(2).sum(1).mean()
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()
        if config.code_bound > 0:
            with torch.no_grad():
                norm = codes.norm(dim=1, keepdim=True)
                codes.mul_(torch.where(norm > config.code_bound, config.code_bound / norm.clamp_min(1e-12), 1.0))
        total += loss.item()
        total_l1 += l1.item()
        n_steps += 1
    return {"total": total / n_steps, "l1": total_l1 / n_steps}


def train(shapes: ShapeSet, config: DeepSDFConfig = DeepSDFConfig(), seed: int = 0, progress: bool = True,
          checkpoint_dir: str | Path | None = None) -> tuple[DeepSDFDecoder, torch.Tensor, dict]:
    """Train the auto-decoder on ``shapes`` (resuming from ``checkpoint_dir`` when it holds a checkpoint).

    Returns:
        (decoder on the CPU in eval mode, codes (n_shapes, L) float32 CPU, log) with log
        ``{"losses": [per-epoch mean total loss], "losses_l1": [...], "resumed_from_epoch": int | None}``.
    Raises:
        ValueError: bad samples (naming the instance), a checkpoint of another run (naming the file).
    """
    device, samples, ck_path, fork_devices = prepare_training(shapes, config.device, "DeepSDF", checkpoint_dir,
                                                              CHECKPOINT_NAME)
    with torch.random.fork_rng(devices=fork_devices):
        torch.manual_seed(seed)
        decoder = make_decoder(config).to(device)
        codes = torch.empty(len(shapes), config.latent_size).normal_(0.0, config.code_init_std).to(device)
        codes.requires_grad_(True)
        optimizer = torch.optim.Adam([{"params": list(decoder.parameters()), "lr": config.lr_decoder},
                                      {"params": [codes], "lr": config.lr_codes}])
        history, start = [], 0
        if ck_path is not None and ck_path.is_file():
            ck = load_checkpoint(ck_path, CHECKPOINT_FORMAT, "DeepSDF", config, seed, shapes, _RESUMABLE_FIELDS,
                                 ("decoder", "codes", "optimizer", "history"))
            decoder.load_state_dict(ck["decoder"])
            with torch.no_grad():
                codes.copy_(ck["codes"].to(device))
            optimizer.load_state_dict(ck["optimizer"])
            history, start = list(ck["history"]), int(ck["epoch"])

        def checkpoint(epoch: int) -> None:
            save_checkpoint(ck_path, CHECKPOINT_FORMAT, config, seed, shapes, epoch, {
                "decoder": {k: v.detach().cpu() for k, v in decoder.state_dict().items()},
                "codes": codes.detach().cpu().clone(), "optimizer": optimizer.state_dict(), "history": list(history)})

        def describe(epoch: int, losses: dict[str, float]) -> str:
            lrs = [g["lr"] for g in optimizer.param_groups]
            return (f"deepsdf epoch {epoch}/{config.epochs}: loss {losses['total']:.6f} (clamped L1 {losses['l1']:.6f}), "
                    f"mean |z| {float(codes.detach().norm(dim=1).mean()):.4f}, lr {lrs[0]:.2e}/{lrs[1]:.2e}")

        run_epochs("deepsdf", start, config.epochs,
                   lambda e: _train_epoch(decoder, codes, optimizer, samples, config, e, seed, device), describe,
                   config.log_every, config.checkpoint_every, checkpoint if ck_path is not None else None, history,
                   progress, _log, ck_path)
    decoder = decoder.cpu().eval()
    log = {"losses": [h["total"] for h in history], "losses_l1": [h["l1"] for h in history],
           "resumed_from_epoch": start or None}
    return decoder, codes.detach().cpu().clone(), log


# ----------------------------------------------------------------------------------------- evaluation


def _payload_parts(payload: dict) -> tuple[DeepSDFConfig, DeepSDFDecoder, torch.Tensor, float]:
    missing = [k for k in ("config", "decoder", "codes", "mean_code", "scale") if k not in payload]
    if missing:
        raise ValueError(f"DeepSDF payload lacks {missing}")
    config = config_from_dict(dict(payload["config"]))
    decoder = make_decoder(config)
    decoder.load_state_dict(payload["decoder"])
    return config, decoder.eval(), payload["mean_code"].float(), float(payload["scale"])


def sdf_from_payload(payload: dict) -> CodeSDF:
    """The prior's SDF (the decoder at the mean training code): torch (N,3) m -> (N,) m, differentiable."""
    _, decoder, mean_code, scale = _payload_parts(payload)
    return CodeSDF(decoder, mean_code, scale, "the DeepSDF decoder")


def build(shapes: ShapeSet, config: DeepSDFConfig = DeepSDFConfig(), seed: int = 0, progress: bool = True,
          checkpoint_dir: str | Path | None = None):
    """Build the DeepSDF latent-mean prior of ``shapes``.

    Returns:
        (mesh, payload, metadata): the prior surface (canonical frame, metres), the payload
        ``{"config", "decoder" (state_dict), "codes" (n,L), "mean_code" (L,), "scale",
        "instance_ids"}`` for :func:`sdf_from_payload` / :func:`fit_instance`, and metadata
        (config, per-epoch losses, code statistics, the epoch resumed from).
    """
    decoder, codes, log = train(shapes, config, seed=seed, progress=progress, checkpoint_dir=checkpoint_dir)
    mean_code = codes.mean(0)
    mesh = CodeSDF(decoder, mean_code, shapes.scale, "the DeepSDF decoder").mesh(config.mesh_resolution)
    payload = {
        "config": asdict(config),
        "decoder": {k: v.detach().cpu() for k, v in decoder.state_dict().items()},
        "codes": codes,
        "mean_code": mean_code,
        "scale": float(shapes.scale),
        "instance_ids": list(shapes.instance_ids),
    }
    norms = codes.norm(dim=1)
    extra = {
        "config": asdict(config),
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
