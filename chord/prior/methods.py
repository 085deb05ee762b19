"""The registry of prior methods: the one list that building, loading and the CLI read.

>>> from chord.prior.methods import METHODS, get_method
>>> sorted(METHODS)                      # ['deepsdf', 'dit', 'voxel']
>>> get_method("dit").presets["paper"]   # DIT's own GPU settings
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, replace
from pathlib import Path

import torch
import trimesh

from chord.config import Config
from chord.prior import deepsdf, dit, voxel
from chord.prior.base import Prior, read_prior_file, save_prior
from chord.prior.data import ShapeSet


@dataclass(frozen=True)
class PriorMethod:
    """One way of making a categorical prior.

    Attributes:
        name: the method's name in files and on the command line.
        summary: one line for ``--help``.
        config: its settings dataclass; presets: named settings (``"cpu"`` is the default).
        build: ``(shapes, config, progress, checkpoint_dir) -> (mesh, payload, metadata)``.
        sdf_from_payload: ``payload -> callable`` (N,3) canonical points (m) -> (N,) m.
    """

    name: str
    summary: str
    config: type[Config]
    presets: Mapping[str, Config]
    build: Callable[..., tuple[trimesh.Trimesh, dict, dict]]
    sdf_from_payload: Callable[[dict], Callable[[torch.Tensor], torch.Tensor]]


METHODS: dict[str, PriorMethod] = {m.name: m for m in (
    PriorMethod("voxel", "the voxel-wise mean of the instances' truncated SDF grids", voxel.VoxelConfig,
                voxel.PRESETS, voxel.build, voxel.sdf_from_payload),
    PriorMethod("deepsdf", "DeepSDF auto-decoder, the decoder at the mean code", deepsdf.DeepSDFConfig,
                deepsdf.PRESETS, deepsdf.build, deepsdf.sdf_from_payload),
    PriorMethod("dit", "Deep Implicit Templates: the template's zero level set", dit.DITConfig,
                dit.PRESETS, dit.build, dit.sdf_from_payload),
)}


def get_method(name: str) -> PriorMethod:
    """The registered method ``name``.

    Raises:
        ValueError: unknown name; the message lists the methods.
    """
    if name not in METHODS:
        raise ValueError(f"unknown prior method {name!r}; choose one of {sorted(METHODS)}")
    return METHODS[name]


def method_of(config: Config) -> PriorMethod:
    """The method whose settings ``config`` is (raises ValueError for other configs)."""
    for m in METHODS.values():
        if type(config) is m.config:
            return m
    raise ValueError(f"{type(config).__name__} is not the config of a prior method ({sorted(METHODS)})")


def build_prior(method: str | Config, shapes: ShapeSet, out: str | Path | None = None, progress: bool = True,
                checkpoint_dir: str | Path | None = None, **overrides) -> Prior:
    """Build a prior from ``shapes`` (a category's training instances).

    Args:
        method: a method name (its ``"cpu"`` preset) or a method's config (``DITConfig(...)``,
            a preset, or ``chord.config.resolve`` output).
        shapes: the training instances (:func:`chord.prior.load_shapes`).
        out: write the prior file here (atomically) when given.
        progress: progress bars.
        checkpoint_dir: learned methods train in this run folder of the engine (:mod:`chord.engine`), resuming
            the run it holds (the same settings and instances; others are refused).
        **overrides: config fields to replace (``epochs=50, seed=3``), validated.
    Returns:
        The :class:`Prior` (as :func:`load_prior` would read it back). Its metadata holds the
        resolved config.
    """
    m = get_method(method) if isinstance(method, str) else method_of(method)
    config = replace(m.presets["cpu"] if isinstance(method, str) else method, **overrides)
    start = time.time()
    mesh, payload, extra = m.build(shapes, config, progress=progress, checkpoint_dir=checkpoint_dir)
    metadata = {
        "method": m.name,
        "category": shapes.category,
        "training_instances": list(shapes.instance_ids),
        "scale_m": shapes.scale,
        "seed": config.seed,
        "seconds": round(time.time() - start, 2),
        **extra,
    }
    if out is not None:
        save_prior(out, m.name, shapes.category, mesh, metadata, payload)
        return load_prior(out)
    return Prior(m.name, shapes.category, mesh.vertices.copy(), mesh.faces.copy(), metadata, m.sdf_from_payload(payload))


def load_prior(path: str | Path) -> Prior:
    """Read a prior file (see :mod:`chord.prior.base` for the format).

    Raises:
        FileNotFoundError: no such file. ValueError: not a prior file, a format version this
            chord cannot read, or an unknown method (each message names the file).
    """
    data = read_prior_file(path)
    if data["method"] not in METHODS:
        raise ValueError(f"{path}: unknown prior method {data['method']!r}; this chord knows {sorted(METHODS)}")
    return Prior(
        method=data["method"],
        category=data["category"],
        vertices=data["vertices"].numpy(),
        faces=data["faces"].numpy(),
        metadata=data["metadata"],
        sdf_fn=METHODS[data["method"]].sdf_from_payload(data["payload"]),
    )
