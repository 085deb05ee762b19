"""Loading the trained networks the pipeline runs: preceding model, G_N, G_S, and the priors.

Each loader reads a ``chord train`` checkpoint or exported weights (:func:`chord.io.weights.read_checkpoint`,
``weights_only=True``) and builds the network from the model part of its recorded config,
so loading needs no training code. Errors are one line: missing file, another kind of
checkpoint, or weights that do not fit the config.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import trimesh
from torch import nn

from chord.config import from_dict
from chord.io.torch_file import require_finite_network
from chord.io.weights import read_checkpoint
from chord.models.gn import GNConfig, NormalDepthNet
from chord.models.gs import ChordSDF, GSConfig, placeholder_frames
from chord.models.preceding import PrecedingConfig, PrecedingModel
from chord.objects.categories import category_names


def _load(path: str | Path, kind: str, required: tuple[str, ...],
          build: Callable[[dict, dict], nn.Module]) -> tuple[nn.Module, dict]:
    config, state = read_checkpoint(path, kind, required=required)
    try:
        net = build(config, state)
    except (KeyError, TypeError) as e:
        raise ValueError(f"{path}: not a usable {kind} checkpoint ({type(e).__name__}: {e})") from None
    try:
        net.load_state_dict(state)
    except RuntimeError as e:
        raise ValueError(f"{path}: the weights do not fit the checkpoint's config ({str(e).splitlines()[0]})") from None
    return require_finite_network(net, path).eval(), config


def load_preceding(path: str | Path) -> PrecedingModel:
    """The preceding network of a ``chord train preceding`` checkpoint (or exported weights), in eval mode."""
    return _load(path, "preceding", ("model", "augment"), lambda c, _: PrecedingModel(from_dict(PrecedingConfig, c["model"])))[0]


def stage_checkpoint(run: str | Path, stage: str) -> Path:
    """The checkpoint of one stage (``gn``, ``gs``) of a ``chord train chord`` run folder: its best, else its last
    (``RUN/<stage>/checkpoints/best.ckpt``; that path when neither exists, for the loader's error)."""
    folder = Path(run) / stage / "checkpoints"
    return next((p for p in (folder / "best.ckpt", folder / "last.ckpt") if p.is_file()), folder / "best.ckpt")


def load_gn(path: str | Path) -> tuple[NormalDepthNet, dict]:
    """G_N of a ``chord train chord`` stage-gn checkpoint, in eval mode, and the run's config dict."""
    return _load(path, "gn", ("stage", "gn", "data"), lambda c, _: NormalDepthNet(from_dict(GNConfig, c["gn"])))


def load_gs(path: str | Path) -> tuple[ChordSDF, dict]:
    """G_S of a ``chord train chord`` stage-gs checkpoint (its prior anchors included), in eval mode, and the config dict."""
    def build(c: dict, state: dict) -> ChordSDF:
        gs = from_dict(GSConfig, c["gs"])
        grid = state["prior_sdf"].shape[1] if "prior_sdf" in state else 1
        frames = placeholder_frames(gs.anchors, state["prior_vertices"].shape[1], state["prior_faces"].shape[1], grid)
        return ChordSDF(gs, frames)

    return _load(path, "gs", ("stage", "gs", "data"), build)


@dataclass
class ChordModels:
    """The deformation networks and the priors they were trained with.

    Attributes: gn (G_N; None where G_S is to read no predicted maps: a G_S without the appearance stream, or
    one given the true maps), gs (G_S), priors (category -> canonical prior mesh), image_size (the side of
    the networks' images), categories (those G_S has priors of).
    """

    gn: NormalDepthNet | None
    gs: ChordSDF
    priors: dict[str, trimesh.Trimesh]
    image_size: int

    @property
    def categories(self) -> list[str]:
        names = category_names()
        return [n for n, k in zip(names, self.gs.known_categories.tolist(), strict=True) if k]


def load_chord(gn_path: str | Path | None, gs_path: str | Path) -> ChordModels:
    """G_N and G_S checkpoints (or exported weights); the priors are those G_S carries. ``gn_path`` None loads
    G_S alone (:attr:`ChordModels.gn`).

    Raises:
        ValueError: the two networks were trained at different image sizes.
    """
    gs, gs_cfg = load_gs(gs_path)
    size = int(gs_cfg["data"]["image_size"])
    if gn_path is None:
        return ChordModels(None, gs, gs.prior_meshes(), size)
    gn, gn_cfg = load_gn(gn_path)
    if int(gn_cfg["data"]["image_size"]) != size:
        raise ValueError(f"{gn_path} and {gs_path} were trained at different image sizes "
                         f"({gn_cfg['data']['image_size']} and {size})")
    return ChordModels(gn, gs, gs.prior_meshes(), size)
