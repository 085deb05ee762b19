"""What the two auto-decoder priors (DeepSDF, DIT) share.

Both learn one latent code per training shape together with a network ``f(z, x) -> s`` that
maps a code and a point of the NORMALISED canonical frame (``x = p / scale``, every training
shape inside the unit sphere, see :class:`chord.prior.data.ShapeSet`) to a normalised signed
distance. This module holds, once (their training, on the engine, is :mod:`chord.prior.autodecoder`):

* :class:`SampleBank`: per-shape SDF samples in the normalised frame with DeepSDF's balanced
  draws (half ``sdf > 0``, half ``sdf <= 0``, with replacement, shuffled);
* :func:`clamped_l1`: DeepSDF's loss;
* :class:`CodeSDF`: ``f`` at one code as a metric SDF, with its marching-cubes mesh;
* :func:`fit_code`: latent-code inference on an unseen shape, networks frozen, from several
  starting codes at once (DeepSDF's and DIT's ``reconstruct`` start from one code; with few
  CPU iterations a single start sometimes stops in a poor basin, so we also start from the
  training codes that already explain the samples best, and go on with the start that has
  the lowest clamped L1 on a fixed evaluation draw after a fifth of the steps).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import torch
import trimesh
from torch import nn

from chord.geometry.marching import POINT_BATCH, extract_mesh_fitted
from chord.prior.data import ShapeSet


def check_samples(what: str, points, sdf, min_samples: int = 2) -> tuple[np.ndarray, np.ndarray]:
    """``points`` (N,3) and ``sdf`` (N,) as float32 arrays, checked (``what`` names the shape in errors).

    Raises:
        ValueError: wrong shapes, fewer than ``min_samples`` samples, NaN or infinite values.
    """
    p, s = np.asarray(points, np.float32), np.asarray(sdf, np.float32)
    if p.ndim != 2 or p.shape[1] != 3 or s.shape != (len(p),) or len(p) < min_samples:
        raise ValueError(f"{what}: SDF samples must be (N,3) points and (N,) values with N >= {min_samples}, "
                         f"got {p.shape} and {s.shape}")
    if not (np.isfinite(p).all() and np.isfinite(s).all()):
        raise ValueError(f"{what}: SDF samples contain NaN or infinite values")
    return p, s


class SampleBank:
    """SDF samples of several shapes in the normalised frame (CPU tensors), for balanced draws.

    Attributes: points[i] (N_i,3) and sdf[i] (N_i,) of shape i (normalised units); scale (m per unit).
    """

    def __init__(self, points: list, sdf: list, scale: float, names: list[str] | None = None):
        names = names if names is not None else [f"shape {i}" for i in range(len(points))]
        self.scale = float(scale)
        self.points, self.sdf, self._pos, self._neg = [], [], [], []
        for name, p, s in zip(names, points, sdf, strict=True):
            p, s = check_samples(name, p, s)
            st = torch.from_numpy(s / self.scale)
            self.points.append(torch.from_numpy(p / self.scale))
            self.sdf.append(st)
            self._pos.append(torch.nonzero(st > 0).squeeze(1))
            self._neg.append(torch.nonzero(st <= 0).squeeze(1))

    @classmethod
    def from_shapes(cls, shapes: ShapeSet) -> SampleBank:
        return cls(shapes.sdf_points, shapes.sdf, shapes.scale, list(shapes.instance_ids))

    def __len__(self) -> int:
        return len(self.points)

    def draw(self, i: int, n: int, g: torch.Generator, balanced: bool = True) -> tuple[torch.Tensor, torch.Tensor]:
        """(n,3) points and (n,) SDF of shape ``i`` (normalised), drawn with replacement in random order.

        Balanced: half from ``sdf > 0`` and half from ``sdf <= 0`` when the shape has both; else uniform.
        """
        pos, neg = self._pos[i], self._neg[i]
        if balanced and len(pos) and len(neg):
            half = n // 2
            idx = torch.cat([pos[torch.randint(len(pos), (n - half,), generator=g)],
                             neg[torch.randint(len(neg), (half,), generator=g)]])
            idx = idx[torch.randperm(n, generator=g)]
        else:
            idx = torch.randint(len(self.sdf[i]), (n,), generator=g)
        return self.points[i][idx], self.sdf[i][idx]


def resolve_device(name: str, what: str) -> torch.device:
    device = torch.device(name)
    if device.type == "cuda" and not torch.cuda.is_available():
        raise ValueError(f"{what}.device is {name!r} but CUDA is not available")
    return device


def clamped_l1(pred: torch.Tensor, target: torch.Tensor, clamp: float) -> torch.Tensor:
    """DeepSDF's loss: mean |clamp(pred, -d, d) - clamp(target, -d, d)| over the last dimension."""
    return (pred.clamp(-clamp, clamp) - target.clamp(-clamp, clamp)).abs().mean(-1)


# ----------------------------------------------------------------------------------------- one code's SDF


def level_set_mesh(normalised_sdf: Callable[[torch.Tensor], torch.Tensor], scale: float, resolution: int,
                   what: str) -> trimesh.Trimesh:
    """Zero level set of a normalised SDF in [-1,1]^3, scaled to metres: marching cubes with
    ``resolution`` points along each axis of the surface's box (:func:`extract_mesh_fitted`).

    Raises:
        ValueError: no zero crossing in the cube (the message starts with ``what``).
    """
    def fn(p: np.ndarray) -> np.ndarray:
        with torch.no_grad():
            return normalised_sdf(torch.from_numpy(np.asarray(p, np.float32))).double().numpy()

    try:
        mesh = extract_mesh_fitted(fn, -np.ones(3), np.ones(3), resolution)
    except ValueError as e:
        raise ValueError(f"{what} has no surface in the normalised unit cube ({e})") from None
    mesh.apply_scale(scale)
    return mesh


def batched(fn: Callable[[torch.Tensor], torch.Tensor], x: torch.Tensor) -> torch.Tensor:
    """``fn`` over (N,3) points in chunks of :data:`POINT_BATCH` (N,) -> (N,)."""
    out = [fn(c) for c in x.split(POINT_BATCH)]
    return torch.cat(out) if out else x.new_zeros(0)


class CodeSDF:
    """A network ``f(z, x)`` at one code: torch (N,3) canonical points (m) -> (N,) signed distances (m).

    Differentiable in the points; evaluated in batches on the points' device.
    Attributes: network (eval mode, ``forward(codes (N,L), x (N,3)) -> (N,)``), code (L,), scale (m per unit).
    """

    def __init__(self, network: nn.Module, code: torch.Tensor, scale: float, what: str = "the SDF"):
        self.network = network.eval()
        self.code = code.detach().reshape(-1).float()
        self.scale = float(scale)
        self.what = what

    def normalised(self, x: torch.Tensor) -> torch.Tensor:
        """(N,3) normalised points -> (N,) normalised signed distances."""
        if x.ndim != 2 or x.shape[1] != 3:
            raise ValueError(f"points must be (N,3), got {tuple(x.shape)}")
        if next(self.network.parameters()).device != x.device:
            self.network.to(x.device)
        code = self.code.to(x.device)
        return batched(lambda c: self.network(code.expand(len(c), -1), c), x.float())

    def __call__(self, points: torch.Tensor) -> torch.Tensor:
        return self.normalised(torch.as_tensor(points, dtype=torch.float32) / self.scale) * self.scale

    def mesh(self, resolution: int = 128) -> trimesh.Trimesh:
        """The zero level set (canonical frame, m) by marching cubes on a ``resolution``^3 grid of the
        normalised cube. Raises ValueError when there is no surface."""
        return level_set_mesh(self.normalised, self.scale, resolution, self.what)


# ----------------------------------------------------------------------------------------- inference


@dataclass
class FitResult:
    """A latent code fitted to one shape's SDF samples, networks frozen.

    Attributes:
        code: (L,) float32 fitted code.
        loss: its clamped L1 on the fixed evaluation draw (normalised units).
        start: the starting code that won (e.g. ``"mean"``, ``"random"`` or ``"train:<instance id>"``).
        start_losses: every start's evaluation loss when they were compared (after a fifth of the steps).
        sdf_fn: :class:`CodeSDF` at the code: torch (N,3) canonical points (m) -> (N,) m.
        losses: per-iteration total loss of the winning start (clamped L1 + code term).
    """

    code: torch.Tensor
    loss: float
    start: str
    start_losses: dict[str, float] = field(repr=False)
    sdf_fn: CodeSDF = field(repr=False)
    losses: list[float] = field(default_factory=list, repr=False)

    def mesh(self, resolution: int = 128) -> trimesh.Trimesh:
        """The fitted surface (canonical frame, metres); see :meth:`CodeSDF.mesh`."""
        return self.sdf_fn.mesh(resolution)


def fit_code(network: nn.Module, scale: float, points, sdf, *, clamp: float, start_codes: dict[str, torch.Tensor],
             training_codes: dict[str, torch.Tensor] | None = None, starts: int = 4, iterations: int = 800,
             samples: int = 8000, lr: float = 5e-3, code_reg: float = 1e-4, eval_samples: int = 16384, seed: int = 0,
             device: str = "cpu", progress: bool = False, what: str = "fit") -> FitResult:
    """Optimise a latent code against one shape's SDF samples with ``network`` frozen.

    Starting codes: every entry of ``start_codes`` (e.g. the mean training code), then the
    ``training_codes`` with the lowest clamped L1 on a screening draw of the samples, up to
    ``starts`` in all. Each optimiser step draws ``samples`` balanced samples (half positive,
    half non-positive SDF); the loss is ``clamped L1 + code_reg * |z|^2``, Adam's learning rate
    ``lr`` divided by 10 after half of the ``iterations`` steps. All starts take the first fifth
    of the steps together (Adam is per element, so this equals separate runs on the same draws);
    then only the start with the lowest clamped L1 on a fixed evaluation draw of
    ``eval_samples`` goes on (a fresh Adam, same schedule), which costs about
    ``(starts / 5 + 4 / 5)`` single-start fits instead of ``starts``.

    Args:
        network: ``forward(codes (N,L), x (N,3)) -> (N,)`` on normalised points.
        scale: metres per normalised unit. points: (N,3) canonical samples (m); sdf: (N,) (m).
        start_codes, training_codes: named (L,) codes.
    Raises:
        ValueError: bad samples, ``iterations < 0``, ``samples < 1``, ``starts < 1``, no start code.
    """
    from tqdm import tqdm

    p, s = check_samples(what, points, sdf)
    if iterations < 0 or samples < 1 or starts < 1 or eval_samples < 1:
        raise ValueError(f"{what}: iterations must be >= 0 and samples, eval_samples, starts >= 1, "
                         f"got {iterations}, {samples}, {eval_samples}, {starts}")
    if not start_codes and not training_codes:
        raise ValueError(f"{what}: no starting code")
    dev = resolve_device(device, what)
    bank = SampleBank([p], [s], scale, [what])
    network = network.to(dev).eval()
    for prm in network.parameters():
        prm.requires_grad_(False)

    def eval_losses(codes: torch.Tensor, x: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
        """(K,) clamped L1 of K codes on the same (S,3) points."""
        with torch.no_grad():
            return torch.stack([clamped_l1(batched(lambda c, z=z: network(z.expand(len(c), -1), c), x), t, clamp)
                                for z in codes])

    g = torch.Generator().manual_seed(int(seed))
    names, inits = list(start_codes), [c.reshape(-1).float() for c in start_codes.values()]
    if training_codes and len(names) < starts:
        x, t = (a.to(dev) for a in bank.draw(0, min(4096, eval_samples), g))
        cand = list(training_codes)
        screen = eval_losses(torch.stack([training_codes[k].reshape(-1).float() for k in cand]).to(dev), x, t)
        for j in screen.argsort().tolist()[: starts - len(names)]:
            names.append(cand[j])
            inits.append(training_codes[cand[j]].reshape(-1).float())
    names, inits = names[:starts], inits[:starts]
    eval_x, eval_t = (a.to(dev) for a in bank.draw(0, eval_samples, torch.Generator().manual_seed(int(seed) + 1)))
    half_way = max(1, iterations // 2)
    bar = tqdm(total=iterations, desc=what, unit="it", disable=not progress)

    def adam(codes: torch.Tensor, first: int, last: int) -> tuple[torch.Tensor, list[torch.Tensor]]:
        """Steps ``first..last-1`` of the schedule on (K,L) codes; returns them and the per-step (K,) losses."""
        codes = codes.clone().requires_grad_(True)
        optimizer = torch.optim.Adam([codes], lr=lr)
        k, trace = len(codes), []
        for it in range(first, last):
            optimizer.param_groups[0]["lr"] = lr * 0.1 ** (it // half_way)
            x, t = (a.to(dev) for a in bank.draw(0, samples, g))
            pred = network(codes.repeat_interleave(samples, dim=0), x.repeat(k, 1)).view(k, samples)
            per_start = clamped_l1(pred, t.expand(k, -1), clamp) + code_reg * codes.pow(2).sum(1)
            optimizer.zero_grad(set_to_none=True)
            per_start.sum().backward()
            optimizer.step()
            trace.append(per_start.detach().cpu())
            bar.update()
        return codes.detach(), trace

    # all starts for the first fifth of the steps, then only the best one (on the evaluation draw) goes on
    codes = torch.stack(inits).to(dev)
    prune_at = min(iterations, max(1, iterations // 5)) if len(codes) > 1 else 0
    codes, trace = adam(codes, 0, prune_at)
    screen = eval_losses(codes, eval_x, eval_t).cpu()
    start_losses = {n: float(v) for n, v in zip(names, screen, strict=True)}
    best = int(screen.argmin())
    code, rest = adam(codes[best : best + 1], prune_at, iterations)
    bar.close()
    losses = [float(t[best]) for t in trace] + [float(t[0]) for t in rest]
    loss = float(eval_losses(code, eval_x, eval_t)[0])
    network = network.cpu()
    code = code[0].cpu().clone()
    return FitResult(code, loss, names[best], start_losses, CodeSDF(network, code, scale, f"the {what} surface"), losses)
