"""The six object categories: canonical frames, size ranges, symmetries, and sampling.

Every instance lives in its category's canonical frame: metres, centred on its axis-aligned
bounding box, +y up (the symmetry axis where there is one). Per category:

=============== ====================================================================== ============
category        canonical frame                                                        symmetry
=============== ====================================================================== ============
mug             +y up through the body axis, handle towards +x, open top at +y         none
bottle          +y up (revolution axis), cap at +y                                     continuous y
box             +y along the longest side, +x the middle, +z the shortest              discrete (4)
knife           +x from the handle to the tip, +y the spine (edge at -y), +z flat side none
camera          +y up, lens towards +z, hand grip at -x (the user's right)             none
trigger_sprayer +y up, nozzle towards +x, trigger under the head at +x                 none
=============== ====================================================================== ============

``extent_range`` gives, per canonical axis, the minimum and maximum bounding-box extent (m)
that generated instances may have; the generators' parameter ranges are chosen so that the
instances stay inside them, and tests check it. ``principal_axes`` says which canonical axis
the longest, middle and shortest principal axes of a shape map to, used when a real mesh has
to be aligned by estimation (see :func:`chord.objects.canonical.import_mesh`); ``None`` means the
rule is ambiguous for that category.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import trimesh

from chord.objects.symmetry import CUBOID, NO_SYMMETRY, REVOLUTION_Y, Symmetry


@dataclass
class ObjectInstance:
    """One generated object.

    Attributes:
        mesh: watertight ``trimesh.Trimesh`` in the canonical frame (m).
        category: category name.
        seed: the seed it was generated from.
        params: the shape parameters (floats and style names), for records and analysis.
        anchors: named points in the canonical frame that grasp templates use (e.g.
            ``"handle_center"``); each a (3,) float array.
        grasp_proxy: a closed stand-in that grasp synthesis keeps the hand out of, where the
            object has openings a hand should not enter (a mug's cavity); ``None``: the mesh.
    """

    mesh: trimesh.Trimesh
    category: str
    seed: int
    params: dict
    anchors: dict[str, np.ndarray] = field(default_factory=dict)
    grasp_proxy: trimesh.Trimesh | None = None


@dataclass(frozen=True)
class Category:
    """A category's declaration. ``generator`` is the dotted path of a function
    ``(rng: numpy.random.Generator) -> (mesh, params, anchors[, grasp_proxy])`` building an
    instance (not yet centred: :func:`sample_instance` centres it)."""

    name: str
    symmetry: Symmetry
    extent_range: tuple[tuple[float, float], tuple[float, float], tuple[float, float]]
    principal_axes: tuple[int, int, int] | None
    frame: str
    generator: str
    pose_fit_turns: int = 1
    """Starts about canonical y of the object-pose fit (:func:`chord.recon.objfit.fit_object_pose_turns`): 4 for
    the mug, whose nearly round body leaves the handle's side to a local minimum (measured: 65.7 -> 24.2 degrees
    median from the true depth, docs/models.md); 1 elsewhere (four for every category made the mean rotation
    error worse, 25.3 -> 29.0 degrees)."""

    def generate(self) -> Callable:
        module, func = self.generator.rsplit(".", 1)
        return getattr(importlib.import_module(module), func)


CATEGORIES: dict[str, Category] = {
    c.name: c
    for c in (
        Category(
            "mug",
            NO_SYMMETRY,
            ((0.085, 0.17), (0.065, 0.13), (0.065, 0.11)),
            None,
            "+y up through the body axis, handle towards +x, open top at +y",
            "chord.objects.families.mug.build",
            pose_fit_turns=4,
        ),
        Category(
            "bottle",
            REVOLUTION_Y,
            ((0.05, 0.095), (0.14, 0.32), (0.05, 0.095)),
            (1, 0, 2),
            "+y up (revolution axis), cap at +y",
            "chord.objects.families.bottle.build",
        ),
        Category(
            "box",
            CUBOID,
            ((0.04, 0.20), (0.06, 0.26), (0.02, 0.13)),
            (1, 0, 2),
            "+y along the longest side, +x the middle, +z the shortest",
            "chord.objects.families.box.build",
        ),
        Category(
            "knife",
            NO_SYMMETRY,
            ((0.17, 0.36), (0.015, 0.055), (0.010, 0.026)),
            (0, 1, 2),
            "+x from the handle to the tip, +y the spine (edge at -y), +z the flat side",
            "chord.objects.families.knife.build",
        ),
        Category(
            "camera",
            NO_SYMMETRY,
            ((0.085, 0.16), (0.05, 0.13), (0.03, 0.17)),
            None,
            "+y up, lens towards +z, hand grip at -x (the user's right)",
            "chord.objects.families.camera.build",
        ),
        Category(
            "trigger_sprayer",
            NO_SYMMETRY,
            ((0.07, 0.16), (0.18, 0.32), (0.045, 0.11)),
            (1, 0, 2),
            "+y up, nozzle towards +x, trigger under the head at +x",
            "chord.objects.families.sprayer.build",
        ),
    )
}


def category_names() -> tuple[str, ...]:
    """The category names, in their canonical order."""
    return tuple(CATEGORIES)


def get_category(name: str) -> Category:
    """The :class:`Category` called ``name`` (``-`` and ``_`` are interchangeable, case is ignored).

    Raises:
        ValueError: unknown name; the message lists the categories.
    """
    key = str(name).strip().lower().replace("-", "_").replace(" ", "_")
    if key not in CATEGORIES:
        raise ValueError(f"unknown category {name!r}; choose one of: {', '.join(CATEGORIES)}")
    return CATEGORIES[key]


def sample_instance(category: str, seed: int) -> ObjectInstance:
    """Generate one instance of ``category`` from ``seed`` (same seed, same mesh).

    Returns:
        :class:`ObjectInstance` with a watertight mesh centred on its bounding box, in the
        category's canonical frame, metres.
    """
    cat = get_category(category)
    rng = np.random.default_rng([int(seed), sum(map(ord, cat.name))])
    mesh, params, anchors, *proxy = cat.generate()(rng)
    centre = (mesh.bounds[0] + mesh.bounds[1]) / 2
    mesh.apply_translation(-centre)
    proxy = proxy[0].apply_translation(-centre) if proxy else None
    anchors = {k: np.asarray(v, float) - centre for k, v in anchors.items()}
    if not mesh.is_watertight or mesh.body_count != 1:
        raise RuntimeError(f"{cat.name} seed {seed}: the generator made a mesh that is not one watertight body")
    return ObjectInstance(mesh, cat.name, int(seed), params, anchors, proxy)
