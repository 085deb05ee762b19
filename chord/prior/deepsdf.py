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
  iteration) against the same clamped L1 plus the code regulariser.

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
import math
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path

import numpy as np
import torch
import trimesh
from torch import nn

from chord.io.atomic import atomic_path
from chord.prior.data import ShapeSet
from chord.recon.marching import extract_mesh

_log = logging.getLogger(__name__)

CHECKPOINT_NAME = "deepsdf_checkpoint.pt"
CHECKPOINT_FORMAT = "chord-deepsdf-checkpoint"
# config fields that do not change the optimisation up to a checkpoint's epoch: a checkpoint may be
# resumed with other values (more epochs continue a run; the schedules do not depend on the total)
_RESUMABLE_FIELDS = ("epochs", "log_every", "checkpoint_every", "mesh_resolution", "device")
_CHECKPOINT_KEYS = ("config", "seed", "instance_ids", "scale", "epoch", "decoder", "codes", "optimizer", "losses",
                    "losses_l1")
_EVAL_BATCH = 65536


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
    known = {f.name for f in fields(DeepSDFConfig)}
    unknown = sorted(set(d) - known)
    if unknown:
        raise ValueError(f"unknown DeepSDFConfig fields {unknown}")
    return DeepSDFConfig(**d)


def clamped_l1(pred: torch.Tensor, target: torch.Tensor, clamp: float) -> torch.Tensor:
    """DeepSDF's loss: mean |clamp(pred, -d, d) - clamp(target, -d, d)| over (N,) values."""
    return (pred.clamp(-clamp, clamp) - target.clamp(-clamp, clamp)).abs().mean()


def step_lr(initial: float, factor: float, interval: int, epoch: int) -> float:
    """DeepSDF's step schedule: ``initial * factor ** (epoch // interval)``."""
    return initial * factor ** (epoch // interval)


def _resolve_device(name: str) -> torch.device:
    device = torch.device(name)
    if device.type == "cuda" and not torch.cuda.is_available():
        raise ValueError(f"DeepSDFConfig.device is {name!r} but CUDA is not available")
    return device


def _epoch_seed(seed: int, epoch: int) -> int:
    return (int(seed) * 1_000_003 + int(epoch) * 7_919) % (2**63 - 1)


def _draw_index(pos: torch.Tensor, neg: torch.Tensor, n: int, g: torch.Generator, balanced: bool) -> torch.Tensor:
    """(n,) sample indices drawn with replacement: half from ``pos`` (the indices of the samples
    with sdf > 0) and half from ``neg`` (sdf <= 0) when ``balanced`` and both exist, else
    uniformly from all ``len(pos) + len(neg)`` samples."""
    if balanced and len(pos) and len(neg):
        half = n // 2
        return torch.cat([pos[torch.randint(len(pos), (n - half,), generator=g)],
                          neg[torch.randint(len(neg), (half,), generator=g)]])
    return torch.randint(len(pos) + len(neg), (n,), generator=g)


def _split_signs(sdf: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    return torch.nonzero(sdf > 0).squeeze(1), torch.nonzero(sdf <= 0).squeeze(1)


class _Samples:
    """Per-shape normalised SDF samples (CPU tensors) with the positive/negative split precomputed."""

    def __init__(self, shapes: ShapeSet):
        self.points, self.sdf, self.pos, self.neg = [], [], [], []
        for iid, p, s in zip(shapes.instance_ids, shapes.sdf_points, shapes.sdf, strict=True):
            p, s = np.asarray(p, np.float32), np.asarray(s, np.float32)
            if p.ndim != 2 or p.shape[1] != 3 or s.shape != (len(p),):
                raise ValueError(f"instance {iid}: SDF samples must be (N,3) points and (N,) values, got {p.shape} and {s.shape}")
            if len(p) == 0:
                raise ValueError(f"instance {iid}: no SDF samples")
            if not (np.isfinite(p).all() and np.isfinite(s).all()):
                raise ValueError(f"instance {iid}: SDF samples contain NaN or infinite values")
            st = torch.from_numpy(s / shapes.scale)
            self.points.append(torch.from_numpy(p / shapes.scale))
            self.sdf.append(st)
            pos, neg = _split_signs(st)
            self.pos.append(pos)
            self.neg.append(neg)

    def draw(self, i: int, n: int, g: torch.Generator, balanced: bool) -> tuple[torch.Tensor, torch.Tensor]:
        """(n,3) normalised points and (n,) normalised SDF of shape ``i``."""
        idx = _draw_index(self.pos[i], self.neg[i], n, g, balanced)
        return self.points[i][idx], self.sdf[i][idx]


# ----------------------------------------------------------------------------------------- checkpoints


def _checkpoint_path(checkpoint_dir: str | Path) -> Path:
    return Path(checkpoint_dir) / CHECKPOINT_NAME


def _save_checkpoint(path: Path, state: dict) -> None:
    with atomic_path(path) as tmp:
        torch.save(state, tmp)


def _load_checkpoint(path: Path, config: DeepSDFConfig, seed: int, shapes: ShapeSet) -> dict:
    try:
        ck = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as e:  # torch raises several kinds for a bad file
        raise ValueError(f"{path}: not a readable DeepSDF checkpoint ({type(e).__name__}: {e})") from None
    if not isinstance(ck, dict) or ck.get("format") != CHECKPOINT_FORMAT:
        raise ValueError(f"{path}: not a chord DeepSDF checkpoint")
    missing = [k for k in _CHECKPOINT_KEYS if k not in ck]
    if missing:
        raise ValueError(f"{path}: DeepSDF checkpoint lacks {missing}")
    saved = dict(ck["config"])
    now = asdict(config)
    diffs = [f"{k}: {saved.get(k)!r} -> {now[k]!r}" for k in now if k not in _RESUMABLE_FIELDS and saved.get(k) != now[k]]
    if ck["seed"] != seed:
        diffs.append(f"seed: {ck['seed']} -> {seed}")
    if list(ck["instance_ids"]) != list(shapes.instance_ids) or not math.isclose(ck["scale"], shapes.scale, rel_tol=1e-9):
        diffs.append("training instances or scale")
    if diffs:
        raise ValueError(f"{path}: checkpoint of a different training run ({'; '.join(diffs)}); "
                         "use the same settings or another checkpoint_dir")
    if int(ck["epoch"]) > config.epochs:
        raise ValueError(f"{path}: the checkpoint has {ck['epoch']} epochs, more than the {config.epochs} asked")
    return ck


# ----------------------------------------------------------------------------------------- training


def _train_epoch(decoder, codes, optimizer, samples: _Samples, config: DeepSDFConfig, epoch: int, seed: int,
                 device: torch.device) -> tuple[float, float]:
    """One epoch (every shape once, in batches); returns the mean total and clamped-L1 losses."""
    g = torch.Generator().manual_seed(_epoch_seed(seed, epoch))
    torch.manual_seed(_epoch_seed(seed, epoch) + 1)  # dropout (inside fork_rng)
    for group, lr0 in zip(optimizer.param_groups, (config.lr_decoder, config.lr_codes), strict=True):
        group["lr"] = step_lr(lr0, config.lr_factor, config.lr_interval, epoch)
    ramp = min(1.0, epoch / config.code_reg_ramp) if config.code_reg_ramp > 0 else 1.0
    order = torch.randperm(len(samples.points), generator=g)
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
    return total / n_steps, total_l1 / n_steps


def train(shapes: ShapeSet, config: DeepSDFConfig = DeepSDFConfig(), seed: int = 0, progress: bool = True,
          checkpoint_dir: str | Path | None = None) -> tuple[DeepSDFDecoder, torch.Tensor, dict]:
    """Train the auto-decoder on ``shapes`` (resuming from ``checkpoint_dir`` when it holds a checkpoint).

    Returns:
        (decoder on the CPU in eval mode, codes (n_shapes, L) float32 CPU, log) with log
        ``{"losses": [per-epoch mean total loss], "losses_l1": [...], "resumed_from_epoch": int | None}``.
    Raises:
        ValueError: bad samples (naming the instance), a checkpoint of another run (naming the file).
    """
    from tqdm import tqdm

    if len(shapes) == 0:
        raise ValueError("DeepSDF needs at least one training shape")
    device = _resolve_device(config.device)
    samples = _Samples(shapes)
    ck_path = _checkpoint_path(checkpoint_dir) if checkpoint_dir is not None else None
    fork_devices = [device.index or 0] if device.type == "cuda" else []
    with torch.random.fork_rng(devices=fork_devices):
        torch.manual_seed(seed)
        decoder = make_decoder(config).to(device)
        codes = torch.empty(len(shapes), config.latent_size).normal_(0.0, config.code_init_std).to(device)
        codes.requires_grad_(True)
        optimizer = torch.optim.Adam([{"params": list(decoder.parameters()), "lr": config.lr_decoder},
                                      {"params": [codes], "lr": config.lr_codes}])
        losses, losses_l1, start, resumed = [], [], 0, None
        if ck_path is not None and ck_path.is_file():
            ck = _load_checkpoint(ck_path, config, seed, shapes)
            decoder.load_state_dict(ck["decoder"])
            with torch.no_grad():
                codes.copy_(ck["codes"].to(device))
            optimizer.load_state_dict(ck["optimizer"])
            losses, losses_l1, start = list(ck["losses"]), list(ck["losses_l1"]), int(ck["epoch"])
            resumed = start
            msg = f"deepsdf: resuming from {ck_path} at epoch {start}/{config.epochs}"
            if progress:
                tqdm.write(msg)
            else:
                _log.info(msg)

        def checkpoint(epoch: int) -> None:
            _save_checkpoint(ck_path, {
                "format": CHECKPOINT_FORMAT, "config": asdict(config), "seed": int(seed),
                "instance_ids": list(shapes.instance_ids), "scale": float(shapes.scale), "epoch": epoch,
                "decoder": {k: v.detach().cpu() for k, v in decoder.state_dict().items()},
                "codes": codes.detach().cpu().clone(), "optimizer": optimizer.state_dict(),
                "losses": list(losses), "losses_l1": list(losses_l1),
            })

        bar = tqdm(range(start + 1, config.epochs + 1), desc="deepsdf", unit="epoch", initial=start,
                   total=config.epochs, disable=not progress)
        for epoch in bar:
            loss, l1 = _train_epoch(decoder, codes, optimizer, samples, config, epoch, seed, device)
            losses.append(loss)
            losses_l1.append(l1)
            bar.set_postfix(loss=f"{loss:.5f}")
            if epoch % config.log_every == 0 or epoch == config.epochs:
                lrs = [g["lr"] for g in optimizer.param_groups]
                msg = (f"deepsdf epoch {epoch}/{config.epochs}: loss {loss:.6f} (clamped L1 {l1:.6f}), "
                       f"mean |z| {float(codes.detach().norm(dim=1).mean()):.4f}, lr {lrs[0]:.2e}/{lrs[1]:.2e}")
                if progress:
                    bar.write(msg)
                else:
                    _log.info(msg)
            if ck_path is not None and (epoch % config.checkpoint_every == 0 or epoch == config.epochs):
                checkpoint(epoch)
        bar.close()
    decoder = decoder.cpu().eval()
    return decoder, codes.detach().cpu().clone(), {"losses": losses, "losses_l1": losses_l1, "resumed_from_epoch": resumed}


# ----------------------------------------------------------------------------------------- evaluation


class LatentSDF:
    """The SDF of a decoder at one code: torch (N,3) canonical points (m) -> (N,) signed distances (m).

    Differentiable in the points; evaluated in batches of 65536 on the points' device.
    Attributes: decoder (eval mode), code (L,), scale (m per normalised unit).
    """

    def __init__(self, decoder: DeepSDFDecoder, code: torch.Tensor, scale: float):
        self.decoder = decoder.eval()
        self.code = code.detach().reshape(-1).float()
        self.scale = float(scale)

    def normalised(self, x: torch.Tensor) -> torch.Tensor:
        """(N,3) normalised points -> (N,) normalised signed distances."""
        if x.ndim != 2 or x.shape[1] != 3:
            raise ValueError(f"points must be (N,3), got {tuple(x.shape)}")
        w = next(self.decoder.parameters())
        if w.device != x.device:
            self.decoder.to(x.device)
        code = self.code.to(x.device)
        out = [self.decoder(code.expand(len(c), -1), c) for c in x.float().split(_EVAL_BATCH)]
        return torch.cat(out) if out else x.new_zeros(0)

    def __call__(self, points: torch.Tensor) -> torch.Tensor:
        return self.normalised(points / self.scale) * self.scale

    def mesh(self, resolution: int = 128) -> trimesh.Trimesh:
        """The zero level set by marching cubes on a ``resolution``^3 grid of the normalised cube
        [-1,1]^3, scaled to metres (canonical frame).

        Raises:
            ValueError: the SDF has no zero crossing in the cube.
        """
        def fn(p: np.ndarray) -> np.ndarray:
            with torch.no_grad():
                return self.normalised(torch.from_numpy(np.asarray(p, np.float32))).double().numpy()

        try:
            mesh = extract_mesh(fn, -np.ones(3), np.ones(3), resolution)
        except ValueError as e:
            raise ValueError(f"the DeepSDF decoder has no surface in the normalised unit cube ({e})") from None
        mesh.apply_scale(self.scale)
        return mesh


def _payload_parts(payload: dict) -> tuple[DeepSDFConfig, DeepSDFDecoder, torch.Tensor, float]:
    missing = [k for k in ("config", "decoder", "codes", "mean_code", "scale") if k not in payload]
    if missing:
        raise ValueError(f"DeepSDF payload lacks {missing}")
    config = config_from_dict(dict(payload["config"]))
    decoder = make_decoder(config)
    decoder.load_state_dict(payload["decoder"])
    return config, decoder.eval(), payload["mean_code"].float(), float(payload["scale"])


def sdf_from_payload(payload: dict) -> LatentSDF:
    """The prior's SDF (the decoder at the mean training code): torch (N,3) m -> (N,) m, differentiable."""
    _, decoder, mean_code, scale = _payload_parts(payload)
    return LatentSDF(decoder, mean_code, scale)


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
    mesh = LatentSDF(decoder, mean_code, shapes.scale).mesh(config.mesh_resolution)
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


@dataclass
class FitResult:
    """A latent code fitted to one shape with the decoder frozen.

    Attributes:
        code: (L,) float32 fitted code.
        sdf_fn: :class:`LatentSDF` at the code: torch (N,3) canonical points (m) -> (N,) m.
        losses: per-iteration total loss (clamped L1 + code regulariser, normalised units).
    """

    code: torch.Tensor
    sdf_fn: LatentSDF = field(repr=False)
    losses: list[float] = field(default_factory=list, repr=False)

    def mesh(self, resolution: int = 128) -> trimesh.Trimesh:
        """The fitted surface (canonical frame, metres); see :meth:`LatentSDF.mesh`."""
        return self.sdf_fn.mesh(resolution)


def fit_instance(payload: dict, points, sdf, iterations: int = 800, seed: int = 0, progress: bool = False, *,
                 samples: int = 8000, lr: float = 5e-3, init: str = "mean", code_reg: float | None = None,
                 device: str = "cpu") -> FitResult:
    """DeepSDF inference: optimise one code against an (unseen) shape's SDF samples, decoder frozen.

    Adam on the code (``lr``, divided by 10 after half the iterations), each iteration on
    ``samples`` balanced samples (half positive, half non-positive SDF) drawn with replacement;
    loss: clamped L1 (the payload's clamp) + ``code_reg * ||z||^2`` (default the payload's).

    Args:
        payload: a DeepSDF prior payload (``Prior`` files hold it; :func:`build` returns it).
        points: (N,3) sample points, canonical frame, metres; sdf: (N,) their signed distances (m).
        iterations: optimiser steps; seed: seeds the sample draws.
        init: ``"mean"`` (the mean training code) or ``"zero"``.
    Returns:
        :class:`FitResult`.
    Raises:
        ValueError: bad shapes or values of the samples, or an unknown ``init``.
    """
    from tqdm import tqdm

    config, decoder, mean_code, scale = _payload_parts(payload)
    p = np.asarray(points, np.float32)
    s = np.asarray(sdf, np.float32)
    if p.ndim != 2 or p.shape[1] != 3 or s.shape != (len(p),) or len(p) == 0:
        raise ValueError(f"fit_instance needs (N,3) points and (N,) sdf with N > 0, got {p.shape} and {s.shape}")
    if not (np.isfinite(p).all() and np.isfinite(s).all()):
        raise ValueError("fit_instance: the SDF samples contain NaN or infinite values")
    if init not in ("mean", "zero"):
        raise ValueError(f"fit_instance: init must be 'mean' or 'zero', got {init!r}")
    if iterations < 0 or samples < 1:
        raise ValueError(f"fit_instance: iterations must be >= 0 and samples >= 1, got {iterations} and {samples}")
    dev = _resolve_device(device)
    reg = config.code_reg if code_reg is None else float(code_reg)
    x_all = torch.from_numpy(p / scale)
    s_all = torch.from_numpy(s / scale)
    decoder = decoder.to(dev).eval()
    for prm in decoder.parameters():
        prm.requires_grad_(False)
    code = (mean_code.clone() if init == "mean" else torch.zeros_like(mean_code)).to(dev).requires_grad_(True)
    optimizer = torch.optim.Adam([code], lr=lr)
    pos, neg = _split_signs(s_all)
    g = torch.Generator().manual_seed(int(seed))
    half_way = max(1, iterations // 2)
    losses = []
    for it in tqdm(range(iterations), desc="deepsdf fit", unit="it", disable=not progress):
        optimizer.param_groups[0]["lr"] = lr * 0.1 ** (it // half_way)
        idx = _draw_index(pos, neg, samples, g, True)
        x, t = x_all[idx].to(dev), s_all[idx].to(dev)
        loss = clamped_l1(decoder(code.expand(len(x), -1), x), t, config.clamp) + reg * code.pow(2).sum()
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()
        losses.append(loss.item())
    decoder = decoder.cpu()
    return FitResult(code.detach().cpu().clone(), LatentSDF(decoder, code.detach().cpu(), scale), losses)

