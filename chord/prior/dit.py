"""The Deep Implicit Templates prior (Zheng et al., CVPR 2021), CHORD Sec. 3.4 (3).

DIT decomposes the signed distance of instance ``i`` into a code-conditioned warp and one
instance-independent template::

    sdf_i(x) = T(W(x, c_i))

* ``c_i``: a learned latent code per training instance (auto-decoder, DeepSDF style).
* ``W`` (the Spatial Warping LSTM): an ``LSTMCell`` fed ``[c, p_k]`` for ``warp_steps``
  steps; from its hidden state a linear layer predicts a per-axis scale and a translation
  ``a = (s, t)`` and moves the point, ``p_{k+1} = (1 + s) * p_k + t``; ``W(x, c)`` is the last
  point. The output layer starts at ~zero (identity warp), the forget-gate biases at 1.
* ``T``: an MLP ``3 -> width x layers -> 1`` (ReLU, final tanh), optionally weight-normed.

Everything inside the networks is in the normalised frame of :class:`chord.prior.data.ShapeSet`
(canonical frame / ``scale``, every shape in the unit sphere); the public functions take and
return METRES in the canonical frame.

Losses (DIT's ``train_deep_implicit_templates.py``), per batch of shapes x samples:

* reconstruction: SDF targets and predictions clamped to ``+-clamp``; with ``curriculum``
  DIT's progressive reconstruction: the points after every ``warp_steps // 4`` steps are
  decoded by ``T`` and scored by the soft L1 ``max(|p - g| - eps_k, 0) * (1 + lam_k sign(g)
  sign(g - p))`` with ``eps = (0.025, 0.01, 0.0025, 0)`` and ``lam = (0, 0.1, 0.2, 0.5)``
  (coarse levels get a wider tolerance), averaged over the 4 levels; without it the plain
  clamped L1 of the final warp.
* point-wise warp regulariser: ``Huber_{0.25}(|W_k(x, c) - x|)`` averaged over the samples
  (DeepSDF samples: 92% near the surface) and over the 4 levels, weight
  ``pointwise_weight * max(1, 10 (1 - epoch / ramp_epochs))``.
* point-pair regulariser (DIT's ``LipschitzLoss``): for pairs of samples of one shape,
  ``relu(|d_a - d_b| / (|x_a - x_b| + 1e-3) - k)`` with the displacements ``d = W(x, c) - x``
  of the final warp and ``k = 0.5``, weight ``pointpair_weight * min(1, epoch / ramp_epochs)``.
  DIT pairs the first 1/8 of a shape's 5000 shuffled samples with the rest (625 x 4375 pairs)
  and divides the sum by the sample count: 2e-5 x 546.9 = 0.0109 x the mean over pairs. We
  pair ``pair_anchors`` samples with the rest and use that mean with ``pointpair_weight``
  (default 0.0109, DIT's effective weight).
* code regulariser: ``code_reg * min(1, epoch / ramp_epochs) * mean_i |c_i|`` (DIT's sum of
  per-sample code norms over the sample count); codes start at ``N(0, code_init_std^2 /
  latent)`` and are renormalised to ``|c| <= code_bound`` when looked up.

Adam with three parameter groups (warper, template, codes), each learning rate halved every
``lr_step_epochs``. Each epoch visits every shape once, in shuffled full batches of
``shapes_per_batch`` shapes, each with ``samples_per_shape`` samples, half with ``sdf > 0``
and half with ``sdf <= 0`` (DeepSDF's balanced subsampling, :class:`chord.prior.latent.SampleBank`).
Training runs on the engine (:mod:`chord.engine`, through
:func:`chord.prior.autodecoder.train_auto_decoder`); ``checkpoint_dir`` is its run folder.

The prior is the template's zero level set (marching cubes of ``T`` over the normalised cube
``[-1, 1]^3``, scaled to metres); :func:`sdf_from_payload` returns ``T`` in metres.
:func:`fit_instance` follows DIT's ``reconstruct``: a new code from ``N(0, 0.01^2)``, Adam
(learning rate divided by 10 half-way), clamped L1 + ``1e-4 * mean(c^2)``, with ``W`` and
``T`` frozen, here on balanced sample draws and also from the best-fitting training codes
(see :func:`chord.prior.latent.fit_code`).
"""

from __future__ import annotations

import functools
import logging
import math
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path

import torch
import trimesh
from torch import nn

from chord.config import SEED_MAX, Config, ConfigError, from_dict, setting, to_dict
from chord.engine import TrainConfig
from chord.prior.autodecoder import AutoDecoder, device_settings, log_every_steps, train_auto_decoder
from chord.prior.base import read_prior_file
from chord.prior.data import ShapeSet
from chord.prior.latent import CodeSDF, FitResult, batched, fit_code, level_set_mesh

log = logging.getLogger(__name__)

CURRICULUM_EPS = (2.5e-2, 1e-2, 2.5e-3, 0.0)  # DIT soft-L1 tolerances, coarse -> fine level
CURRICULUM_LAMBDA = (0.0, 0.1, 0.2, 0.5)  # DIT soft-L1 sign weights
POINTWISE_HUBER_DELTA = 0.25  # normalised units
POINTPAIR_EPS = 1e-3  # DIT's LipschitzLoss denominator offset


@dataclass(frozen=True)
class DITConfig(Config):
    """Deep Implicit Templates settings (CPU defaults: 16 shapes in a few minutes on 2 cores).

    The defaults train 16 mugs (100k samples each) in ~2.5 min on one CPU thread: smaller
    networks than DIT's, 512 samples per shape, 400 optimiser steps, and learning rates 2-4x
    DIT's so that so few steps converge; the warm-up ramps are shortened to match (DIT's 100
    epochs are ~5000 steps on ShapeNet). DIT's own settings (``examples/*_dit/specs.json``),
    for a GPU, are the preset :data:`PAPER` (``chord config show prior.dit.paper``).
    Lengths are in normalised units unless said otherwise.
    """

    latent: int = setting(64, ge=1, le=4096)
    """Code length."""
    warp_hidden: int = setting(64, ge=1, le=4096)
    """Hidden size of the warping LSTM."""
    warp_steps: int = setting(8, ge=1, le=256)
    """Steps of the warping LSTM (a multiple of 4 with curriculum)."""
    width: int = setting(128, ge=1, le=8192)
    """Width of the template MLP."""
    layers: int = setting(5, ge=1, le=64)
    """Hidden layers of the template MLP."""
    weight_norm: bool = True
    """Weight normalisation of the template MLP."""
    dropout: float = setting(0.0, ge=0, lt=1)
    """Dropout of the template MLP while training."""
    epochs: int = setting(400, ge=1, le=1_000_000)
    """Training epochs (one visit of every shape each)."""
    samples_per_shape: int = setting(512, ge=1, le=1_000_000)
    """SDF samples per shape per epoch."""
    shapes_per_batch: int = setting(16, ge=1, le=65_536)
    """Shapes per optimiser step."""
    lr_warper: float = setting(2e-3, gt=0)
    """Initial Adam learning rate of the warper (halved every lr_step_epochs)."""
    lr_template: float = setting(2e-3, gt=0)
    """Initial Adam learning rate of the template (halved every lr_step_epochs)."""
    lr_codes: float = setting(4e-3, gt=0)
    """Initial Adam learning rate of the codes (halved every lr_step_epochs)."""
    lr_step_epochs: int = setting(150, ge=1, le=1_000_000)
    """Epochs between halvings of the learning rates."""
    clamp: float = setting(0.1, gt=0)
    """SDF clamping distance."""
    curriculum: bool = True
    """DIT's progressive reconstruction (coarse-to-fine tolerances over the warp steps)."""
    code_reg: float = setting(1e-4, ge=0)
    """Weight of the code regulariser."""
    code_bound: float = setting(1.0, gt=0)
    """Codes are renormalised to this norm at most when looked up."""
    code_init_std: float = setting(1.0, ge=0)
    """Initial codes: N(0, code_init_std^2 / latent)."""
    pointwise_weight: float = setting(0.005, ge=0)
    """Weight of the point-wise warp regulariser."""
    pointpair_weight: float = setting(0.0109, ge=0)
    """Weight of the point-pair (Lipschitz) warp regulariser."""
    pointpair_k: float = setting(0.5, ge=0)
    """Lipschitz slack k of the point-pair regulariser."""
    pair_anchors: int = setting(64, ge=1, le=65_536)
    """Samples of a shape paired with all its other samples (fewer than samples_per_shape)."""
    ramp_epochs: int = setting(30, ge=1, le=1_000_000)
    """Warm-up length of the regularisers (DIT: 100)."""
    checkpoint_every: int = setting(50, ge=1, le=1_000_000)
    """Epochs between refreshes of checkpoints/last.ckpt (with a checkpoint_dir, the engine's run folder)."""
    log_every: int = setting(25, ge=1, le=1_000_000)
    """Epochs between log lines."""
    mesh_resolution: int = setting(96, ge=8, le=512)
    """Marching-cubes grid of the template mesh."""
    fit_iterations: int = setting(300, ge=1, le=1_000_000)
    """Default Adam steps of fit_instance."""
    fit_samples: int = setting(4096, ge=1, le=1_000_000)
    """Default balanced samples per step of fit_instance."""
    fit_lr: float = setting(5e-3, gt=0)
    """Default initial learning rate of fit_instance."""
    device: str = "cpu"
    """Device of the training ('cpu', 'cuda', 'cuda:1')."""
    seed: int = setting(0, ge=0, le=SEED_MAX)
    """Seeds every random choice of the build."""

    def check(self) -> None:
        if self.curriculum and self.warp_steps % 4:
            raise ConfigError("warp_steps", f"must be a multiple of 4 with curriculum=True, got {self.warp_steps}")
        if self.pair_anchors >= self.samples_per_shape:
            raise ConfigError("pair_anchors", f"must be below samples_per_shape ({self.samples_per_shape}), "
                              f"got {self.pair_anchors}")


PAPER = replace(DITConfig(), latent=256, warp_hidden=512, warp_steps=8, width=256, layers=5, weight_norm=True,
                dropout=0.05, epochs=2001, samples_per_shape=5000, shapes_per_batch=24, lr_warper=5e-4,
                lr_template=1e-3, lr_codes=1e-3, lr_step_epochs=500, ramp_epochs=100, pair_anchors=625,
                fit_iterations=800, fit_samples=8000, device="cuda")
"""DIT's own settings (``examples/*_dit/specs.json``), for a GPU."""

PRESETS = {"cpu": DITConfig(), "paper": PAPER}
"""Named DIT settings (``chord config show prior.dit.paper``)."""

# fields that do not change the training trajectory: a checkpoint may be resumed with others
_RESUME_FREE = {"epochs", "checkpoint_every", "log_every", "mesh_resolution", "fit_iterations", "fit_samples", "fit_lr",
                "device"}


# --------------------------------------------------------------------------- networks


def _clamp_grad(g: torch.Tensor) -> torch.Tensor:
    return g.clamp(-10.0, 10.0)


class Warper(nn.Module):
    """DIT's Spatial Warping LSTM (normalised units).

    ``forward(codes (N,L), points (N,3)) -> [p_1, ..., p_S]``, each (N,3): the point after each
    of the ``steps`` steps; ``p_S`` is ``W(x, c)``.
    """

    def __init__(self, latent: int, hidden: int, steps: int):
        super().__init__()
        self.steps = steps
        self.lstm = nn.LSTMCell(latent + 3, hidden)
        for name, p in self.lstm.named_parameters():
            if "weight_ih" in name:
                nn.init.kaiming_normal_(p)
            elif "weight_hh" in name:
                nn.init.orthogonal_(p)
            else:  # biases: zero, forget gate (second quarter) one
                nn.init.zeros_(p)
                with torch.no_grad():
                    p[hidden : 2 * hidden] = 1.0
        self.out = nn.Linear(hidden, 6)  # (scale - 1, translation) per axis
        nn.init.uniform_(self.out.weight, -1e-5, 1e-5)
        nn.init.zeros_(self.out.bias)

    def forward(self, codes: torch.Tensor, points: torch.Tensor) -> list[torch.Tensor]:
        # nn.LSTMCell's update (gates i, f, g, o) written out so that the code's share of the
        # input projection, the same at every step, is computed once.
        lstm = self.lstm
        latent = codes.shape[1]
        w_code, w_xyz = lstm.weight_ih[:, :latent], lstm.weight_ih[:, latent:]
        code_term = torch.addmm(lstm.bias_ih + lstm.bias_hh, codes, w_code.t())
        h = c = None
        xyz = points
        out = []
        for _ in range(self.steps):
            gates = torch.addmm(code_term, xyz, w_xyz.t())
            if h is not None:
                gates = torch.addmm(gates, h, lstm.weight_hh.t())
            i, f, g, o = gates.chunk(4, 1)
            i, f, g, o = torch.sigmoid(i), torch.sigmoid(f), torch.tanh(g), torch.sigmoid(o)
            c = i * g if c is None else torch.addcmul(i * g, f, c)
            h = o * torch.tanh(c)
            if h.requires_grad:
                h.register_hook(_clamp_grad)  # DIT clamps the hidden state's gradient to [-10, 10]
            a = self.out(h)
            xyz = torch.addcmul(a[:, 3:], 1.0 + a[:, :3], xyz)
            out.append(xyz)
        return out

    def reference_forward(self, codes: torch.Tensor, points: torch.Tensor) -> list[torch.Tensor]:
        """The same warp through ``nn.LSTMCell`` (slower; for checking :meth:`forward`)."""
        state = None
        xyz = points
        out = []
        for _ in range(self.steps):
            state = self.lstm(torch.cat([codes, xyz], 1), state)
            a = self.out(state[0])
            xyz = torch.addcmul(a[:, 3:], 1.0 + a[:, :3], xyz)
            out.append(xyz)
        return out


class Template(nn.Module):
    """The template SDF ``T``: ``(N,3)`` normalised points -> ``(N,)`` normalised distances."""

    def __init__(self, width: int, layers: int, weight_norm: bool, dropout: float):
        super().__init__()
        dims = [3] + [width] * layers + [1]
        lins = []
        for i in range(len(dims) - 1):
            lin = nn.Linear(dims[i], dims[i + 1])
            if weight_norm and i < len(dims) - 2:
                lin = nn.utils.parametrizations.weight_norm(lin)
            lins.append(lin)
        # the last bias starts at 0 (PyTorch's default draws it from +-1/sqrt(width), which for a
        # narrow net can put T beyond the clamp everywhere, where the clamped loss has no gradient)
        nn.init.zeros_(lins[-1].bias)
        self.lins = nn.ModuleList(lins)
        self.dropout = dropout

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        for i, lin in enumerate(self.lins):
            x = lin(x)
            if i < len(self.lins) - 1:
                x = torch.relu(x)
                if self.dropout > 0:
                    x = nn.functional.dropout(x, self.dropout, self.training)
        return torch.tanh(x)[:, 0]


class DITNetwork(nn.Module):
    """Warper + template; ``forward(codes (N,L), x (N,3)) -> (N,)`` = ``T(W(x, c))`` (normalised)."""

    def __init__(self, cfg: DITConfig):
        super().__init__()
        self.warper = Warper(cfg.latent, cfg.warp_hidden, cfg.warp_steps)
        self.template = Template(cfg.width, cfg.layers, cfg.weight_norm, cfg.dropout)

    def forward(self, codes: torch.Tensor, x: torch.Tensor) -> torch.Tensor:
        return self.template(self.warper(codes, x)[-1])


# --------------------------------------------------------------------------- losses


def soft_l1(pred: torch.Tensor, target: torch.Tensor, eps: float, lam: float) -> torch.Tensor:
    """DIT's soft L1 (per element): ``max(|p - g| - eps, 0) * (1 + lam sign(g) sign(g - p))``."""
    err = torch.clamp((pred - target).abs() - eps, min=0.0)
    return err * (1.0 + lam * torch.sign(target) * torch.sign(target - pred))


def huber(x: torch.Tensor, delta: float) -> torch.Tensor:
    """Huber penalty (per element): ``x^2 / 2`` below ``delta``, ``delta (|x| - delta / 2)`` above."""
    n = x.abs()
    return torch.where(n < delta, 0.5 * n**2, delta * n - 0.5 * delta**2)


def pointpair_loss(x: torch.Tensor, d: torch.Tensor, anchors: int, k: float) -> torch.Tensor:
    """DIT's point-pair (Lipschitz) regulariser, mean over pairs.

    Args:
        x: (S,M,3) sample points of S shapes; d: (S,M,3) their warp displacements.
        anchors: the first ``anchors`` samples of each shape are paired with the other M - anchors.
        k: allowed ratio ``|d_a - d_b| / |x_a - x_b|`` before a penalty.
    """
    xa, xb = x[:, :anchors, None], x[:, None, anchors:]
    da, db = d[:, :anchors, None], d[:, None, anchors:]
    ratio = (da - db).norm(dim=-1) / ((xa - xb).norm(dim=-1) + POINTPAIR_EPS)
    return torch.relu(ratio - k).mean()


def curriculum_levels(cfg: DITConfig) -> list[int]:
    """Indices into the warper's per-step outputs scored by the losses."""
    if not cfg.curriculum:
        return [cfg.warp_steps - 1]
    q = cfg.warp_steps // 4
    return [q * (j + 1) - 1 for j in range(4)]


def warp_and_decode(net: DITNetwork, codes: torch.Tensor, x: torch.Tensor,
                    levels: tuple[int, ...]) -> tuple[list[torch.Tensor], list[torch.Tensor]]:
    """The warped points ``W_k(x, c)`` (N,3) at the warper steps ``levels`` and the template there ``T(W_k)`` (N,)."""
    steps = net.warper(codes, x)
    warped = [steps[k] for k in levels]
    return warped, [net.template(w) for w in warped]


def dit_losses(warped: list[torch.Tensor], preds: list[torch.Tensor], x: torch.Tensor, sdf: torch.Tensor,
               codes: torch.Tensor, cfg: DITConfig, epoch: int) -> dict[str, torch.Tensor]:
    """The DIT training losses of one batch of B shapes x S samples (normalised units).

    Args:
        warped, preds: :func:`warp_and_decode` at :func:`curriculum_levels` (N = B x S samples, shape-major;
            the last level is the final warp).
        x: (N,3) samples; sdf: (N,) targets; codes: (B,L) the shapes' codes.
        epoch: 1-based epoch (for the warm-up ramps).
    Returns:
        ``{"total", "sdf", "pointwise", "pointpair", "code"}`` scalars.
    """
    target = sdf.clamp(-cfg.clamp, cfg.clamp)
    rec = []
    for j, p in enumerate(preds):
        pred = p.clamp(-cfg.clamp, cfg.clamp)
        if cfg.curriculum:
            rec.append(soft_l1(pred, target, CURRICULUM_EPS[j], CURRICULUM_LAMBDA[j]).mean())
        else:
            rec.append((pred - target).abs().mean())
    l_sdf = sum(rec) / len(rec)
    l_pw = sum(huber((w - x).norm(dim=1), POINTWISE_HUBER_DELTA).mean() for w in warped) / len(warped)
    shapes = len(codes)
    l_pp = pointpair_loss(x.view(shapes, -1, 3), (warped[-1] - x).view(shapes, -1, 3), cfg.pair_anchors, cfg.pointpair_k)
    l_code = codes.norm(dim=1).mean()
    ramp = min(1.0, epoch / cfg.ramp_epochs) if cfg.ramp_epochs > 0 else 1.0
    pw_boost = max(1.0, 10.0 * (1.0 - epoch / cfg.ramp_epochs)) if cfg.ramp_epochs > 0 else 1.0
    total = (l_sdf + cfg.pointwise_weight * pw_boost * l_pw + cfg.pointpair_weight * ramp * l_pp
             + cfg.code_reg * ramp * l_code)
    return {"total": total, "sdf": l_sdf, "pointwise": l_pw, "pointpair": l_pp, "code": l_code}


def dit_loss(output: dict, batch: dict, cfg: DITConfig) -> dict[str, torch.Tensor]:
    """:func:`dit_losses` of an :class:`chord.prior.autodecoder.AutoDecoder` output
    (``{"codes": (B,L), "out": warp_and_decode(...)}``) and its :class:`chord.prior.autodecoder.ShapeDraws` batch."""
    warped, preds = output["out"]
    return dit_losses(warped, preds, batch["points"].reshape(-1, 3), batch["sdf"].reshape(-1), output["codes"], cfg,
                      int(batch["epoch"][0]) + 1)


# --------------------------------------------------------------------------- training


def train_config(cfg: DITConfig, n_shapes: int) -> TrainConfig:
    """The engine's settings of a DIT training on ``n_shapes``: full batches of ``min(shapes_per_batch,
    n_shapes)`` shapes, Adam (three groups), every rate halved every ``lr_step_epochs`` epochs, a
    checkpoint every ``checkpoint_every`` epochs, no best checkpoint."""
    batch = min(cfg.shapes_per_batch, n_shapes)
    return TrainConfig(epochs=cfg.epochs, batch_size=batch, lr=cfg.lr_template, lr_milestones=(),
                       lr_every=cfg.lr_step_epochs, lr_factor=0.5, num_workers=0, seed=cfg.seed,
                       log_every_steps=log_every_steps(n_shapes // batch), checkpoint_every_epochs=cfg.checkpoint_every,
                       monitor="", **device_settings(cfg.device))


def train(shapes: ShapeSet, cfg: DITConfig, progress: bool = True,
          checkpoint_dir: str | Path | None = None) -> tuple[DITNetwork, torch.Tensor, list[dict]]:
    """Train DIT on ``shapes`` (auto-decoder: the codes are learned with the networks) on the engine
    (:func:`chord.prior.autodecoder.train_auto_decoder`); ``checkpoint_dir`` is the engine's run folder,
    resumed when it holds this run.

    Deterministic on CPU for a given ``cfg.seed``: epoch ``e``'s order comes from ``(seed, e)``, each
    shape's draws from ``(seed, e, shape)`` and dropout from ``(seed, e)``, hence a resumed run repeats
    the same epochs; the caller's random generators are left as they were.

    Returns:
        (network on the CPU in eval mode, codes (n_shapes, latent) float32 within ``code_bound``, loss
        history: one dict per epoch).
    Raises:
        ValueError: bad samples (naming the instance); ConfigError: ``checkpoint_dir`` holds another run.
    """
    levels = tuple(curriculum_levels(cfg))
    trained = train_auto_decoder(
        "DIT", shapes, cfg, train_config(cfg, len(shapes)),
        lambda: AutoDecoder(DITNetwork(cfg), len(shapes), cfg.latent, cfg.code_init_std / math.sqrt(cfg.latent),
                            max_norm=cfg.code_bound, decode=functools.partial(warp_and_decode, levels=levels)),
        functools.partial(dit_loss, cfg=cfg), samples=cfg.samples_per_shape,
        lrs={"decoder.warper": cfg.lr_warper, "decoder.template": cfg.lr_template, "codes": cfg.lr_codes},
        resume_free=_RESUME_FREE, log_every=cfg.log_every, logger=log, drop_last=True, checkpoint_dir=checkpoint_dir,
        progress=progress)
    with torch.no_grad():  # the bound the lookups apply, for codes never looked up since the last step
        w = trained.network.codes.weight.detach().float().clone()
        norm = w.norm(dim=1, keepdim=True)
        w = torch.where(norm > cfg.code_bound, w * (cfg.code_bound / (norm + 1e-7)), w)
    return trained.network.decoder, w, trained.history


# --------------------------------------------------------------------------- payload and evaluation


def _network_from_payload(payload: dict) -> tuple[DITNetwork, DITConfig, float]:
    cfg = from_dict(DITConfig, payload["config"])
    net = DITNetwork(cfg)
    net.load_state_dict(payload["network"])
    net.eval()
    for p in net.parameters():
        p.requires_grad_(False)
    return net, cfg, float(payload["scale"])


def _as_points(points) -> torch.Tensor:
    p = torch.as_tensor(points, dtype=torch.float32)
    if p.ndim != 2 or p.shape[1] != 3:
        raise ValueError(f"points must be an (N,3) array, got shape {tuple(p.shape)}")
    return p


def sdf_from_payload(payload: dict) -> Callable[[torch.Tensor], torch.Tensor]:
    """The prior's SDF, the template ``T``: torch (N,3) canonical points (m) -> (N,) distances (m).

    Differentiable in the points. ``T`` is only trained within ``clamp x scale`` of surfaces;
    farther away its value is a bounded (tanh) proxy with the right sign.
    """
    net, _, scale = _network_from_payload(payload)

    def sdf(points: torch.Tensor) -> torch.Tensor:
        p = _as_points(points)
        return net.template(p / scale) * scale

    return sdf


def warp_points(payload: dict, code: torch.Tensor, points_m) -> torch.Tensor:
    """``W(x, c)``: (N,3) canonical points (m) warped into the template space (m), for a (L,) code.

    Differentiable in the points and the code.
    """
    net, cfg, scale = _network_from_payload(payload)
    p = _as_points(points_m)
    c = torch.as_tensor(code, dtype=torch.float32).reshape(1, -1)
    if c.shape[1] != cfg.latent:
        raise ValueError(f"the code must have {cfg.latent} entries, got {c.shape[1]}")
    return net.warper(c.expand(len(p), -1), p / scale)[-1] * scale


def code_sdf(payload: dict, code: torch.Tensor) -> CodeSDF:
    """The SDF of the shape of ``code`` (L,): torch (N,3) points (m) -> (N,) ``T(W(x, c))`` (m)."""
    net, cfg, scale = _network_from_payload(payload)
    c = torch.as_tensor(code, dtype=torch.float32).reshape(-1)
    if len(c) != cfg.latent:
        raise ValueError(f"the code must have {cfg.latent} entries, got {len(c)}")
    return CodeSDF(net, c, scale, "the DIT shape")


def instance_sdf(payload: dict, i: int) -> CodeSDF:
    """The learned SDF of training instance ``i`` (its trained code): torch (N,3) m -> (N,) m."""
    codes = payload["codes"]
    if not 0 <= i < len(codes):
        raise ValueError(f"training instance {i} out of range (0..{len(codes) - 1})")
    return code_sdf(payload, codes[i])


def template_mesh(payload: dict, resolution: int | None = None) -> trimesh.Trimesh:
    """The prior surface: the template's zero level set (canonical frame, m)."""
    net, cfg, scale = _network_from_payload(payload)
    return level_set_mesh(lambda x: batched(net.template, x), scale, resolution or cfg.mesh_resolution,
                          "the DIT template")


def instance_mesh(payload: dict, i: int, resolution: int = 64) -> trimesh.Trimesh:
    """The zero level set of ``T(W(x, c_i))`` of training instance ``i`` (canonical frame, m)."""
    return instance_sdf(payload, i).mesh(resolution)


def load_payload(path: str | Path) -> dict:
    """The payload of a DIT prior file (for :func:`warp_points`, :func:`fit_instance`, ...)."""
    data = read_prior_file(path)
    if data["method"] != "dit":
        raise ValueError(f"{path}: not a DIT prior file (method {data['method']!r})")
    return data["payload"]


# --------------------------------------------------------------------------- build


def build(shapes: ShapeSet, config: DITConfig = DITConfig(), progress: bool = True,
          checkpoint_dir: str | Path | None = None):
    """Train DIT on ``shapes`` and extract the template surface.

    Returns:
        (mesh, payload, metadata): the template's zero level set (canonical frame, m); the
        payload ``{"config": dict, "scale": m per normalised unit, "network": state_dict,
        "codes": (n, latent) float32, "instance_ids": [...]}``; metadata with the config
        and the final losses.
    """
    net, codes, history = train(shapes, config, progress=progress, checkpoint_dir=checkpoint_dir)
    payload = {"config": to_dict(config), "scale": float(shapes.scale),
               "network": {k: v.detach().cpu().clone() for k, v in net.state_dict().items()},
               "codes": codes, "instance_ids": list(shapes.instance_ids)}
    mesh = template_mesh(payload)
    extra = {"config": to_dict(config), "final_losses": history[-1] if history else {}}
    return mesh, payload, extra


# --------------------------------------------------------------------------- fitting a new instance


def fit_instance(payload: dict, points, sdf, iterations: int | None = None, seed: int = 0, progress: bool = False,
                 samples: int | None = None, lr: float | None = None, starts: int = 4, device: str = "cpu") -> FitResult:
    """Fit a code to an unseen instance's SDF samples (DIT's ``reconstruct``), networks frozen.

    DIT starts from a code drawn from N(0, 0.01^2) and minimises the clamped L1 +
    ``1e-4 * mean(c^2)`` with Adam (learning rate divided by 10 half-way); with ``starts`` > 1
    it also starts from the ``starts - 1`` training codes that fit the samples best and keeps
    the best (:func:`chord.prior.latent.fit_code`); ``starts=1`` is DIT's own.

    Args:
        payload: a DIT payload. points: (N,3) canonical-frame samples (m); sdf: (N,) their
            signed distances (m, negative inside).
        iterations, samples, lr: Adam steps, balanced samples per step and initial learning rate;
            ``None``: the config's ``fit_*`` values.
        seed: the random start and the sample draws. device: where the fit runs (``"cpu"``, ``"cuda"``).
    Returns:
        :class:`chord.prior.latent.FitResult`.
    """
    net, cfg, scale = _network_from_payload(payload)
    ids = payload.get("instance_ids") or [str(i) for i in range(len(payload["codes"]))]
    training = {f"train:{iid}": c for iid, c in zip(ids, payload["codes"].float(), strict=True)}
    random = torch.randn(cfg.latent, generator=torch.Generator().manual_seed(int(seed))) * 0.01
    return fit_code(net, scale, points, sdf, clamp=cfg.clamp, start_codes={"random": random}, training_codes=training,
                    starts=starts, iterations=cfg.fit_iterations if iterations is None else int(iterations),
                    samples=cfg.fit_samples if samples is None else int(samples),
                    lr=cfg.fit_lr if lr is None else float(lr), code_reg=1e-4 / cfg.latent, seed=seed,
                    device=device, progress=progress, what="DIT fit")
