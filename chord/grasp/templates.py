"""Category grasp templates: where the palm goes, how the hand is turned, its pre-shape,
and which fingers must reach the surface.

A template fixes the hand's orientation by two object-frame directions:

* ``approach`` (n) -- the palm normal, pointing from the palm into the object;
* ``fingers``  (f) -- where the straight fingers point (perpendicular to n).

The hand's rest frame has fingers along -x, the back of the hand along +y and the thumb
along +z, so ``R_obj_hand = [-f, -n, f x n]`` (columns) and the thumb side is ``f x n``.
For a wrap (power) grasp around an axis ``a``, the thumb side runs along the axis
(``f x n = a``, i.e. ``f = n x a``): fingers curl around the axis, the thumb wraps the
other way. The palm's centre is placed ``standoff`` metres off ``palm_target`` along -n.
``tip_targets`` pull named fingertips to points (camera shutter, sprayer trigger, cap
pinch); ``contact_fingers`` are pulled onto the surface by their closest phalanx points.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from chord.grasp.quality import FINGERS
from chord.objects.categories import ObjectInstance, get_category

FINGER_NAMES = tuple(FINGERS)  # thumb, index, middle, ring, little
THICK_BOX_M = 0.09
"""Boxes whose thinnest side is at least this (m) are grasped from above, not by the side (:func:`box_templates`)."""


@dataclass
class GraspTemplate:
    """One hand placement and pre-shape in an object's canonical frame (m)."""

    name: str
    approach: np.ndarray
    fingers: np.ndarray
    palm_target: np.ndarray
    standoff: float = 0.006
    curl: dict[str, float] = field(default_factory=lambda: {"thumb": 0.45} | dict.fromkeys(FINGER_NAMES[1:], 0.25))
    thumb_abduction: float = 0.7
    contact_fingers: tuple[str, ...] = FINGER_NAMES
    palm_contact: bool = True
    tip_targets: dict[str, np.ndarray] = field(default_factory=dict)

    def rotation(self) -> np.ndarray:
        """(3,3) ``R_obj_hand`` from the approach and finger directions."""
        n = self.approach / np.linalg.norm(self.approach)
        f = self.fingers - n * (self.fingers @ n)
        f = f / np.linalg.norm(f)
        return np.stack([-f, -n, np.cross(f, n)], axis=1)


def _unit(v) -> np.ndarray:
    v = np.asarray(v, dtype=float)
    return v / np.linalg.norm(v)


def wrap(name: str, centre, axis, radial, surface_radius: float, **kwargs) -> GraspTemplate:
    """A power grasp around ``axis`` through ``centre``, the palm on the ``radial`` side
    (unit, perpendicular to the axis) at ``surface_radius`` from the axis."""
    a, r = _unit(axis), _unit(radial)
    n = -r
    return GraspTemplate(name, n, np.cross(n, a), np.asarray(centre, float) + r * surface_radius, **kwargs)


def opposed_thumb_target(centre, axis, radial, surface_radius: float, sweep_deg: float = 100.0,
                         rise: float = 0.015) -> np.ndarray:
    """(3,) where the thumb tip goes in a wrap around ``axis`` (see :func:`wrap`): on the surface
    ``sweep_deg`` around the axis from the palm, on the side away from the curling fingers, and
    ``rise`` metres along the axis (the thumb's side of the palm).

    Without it the thumb of a wrap lies along the axis (its rest direction) and, on a mug or a box,
    curls over the rim instead of opposing the fingers: nothing then holds the object up.
    """
    a, r = _unit(axis), _unit(radial)
    back = -np.cross(-r, a)  # the fingers curl towards n x a; the thumb goes the other way
    phi = np.radians(sweep_deg)
    return np.asarray(centre, float) + surface_radius * (np.cos(phi) * r + np.sin(phi) * back) + rise * a


def _azimuth(phi: float) -> np.ndarray:
    return np.array([np.cos(phi), 0.0, np.sin(phi)])


def mug_templates(inst: ObjectInstance, rng: np.random.Generator) -> list[GraspTemplate]:
    p, a = inst.params, inst.anchors
    h_lo, h_hi = a["body_axis_bottom"][1], a["body_axis_top"][1]
    y = h_lo + (h_hi - h_lo) * rng.uniform(0.35, 0.6)
    phi = rng.uniform(np.radians(110), np.radians(250))  # away from the handle at +x
    axis_point = np.array([a["body_axis_top"][0], y, a["body_axis_top"][2]])
    body = wrap("mug body wrap", axis_point, [0, 1, 0], _azimuth(phi), p["body_radius_max"],
                tip_targets={"thumb": opposed_thumb_target(axis_point, [0, 1, 0], _azimuth(phi), p["body_radius_max"])})
    centre = a["handle_center"]
    handle = wrap("mug handle grasp", [a["handle_outer"][0] - p["handle_thickness"], centre[1], 0.0], [0, 1, 0],
                  [1, 0, 0], p["handle_thickness"] * 1.2, contact_fingers=("thumb", "index", "middle", "ring"),
                  palm_contact=False, curl={"thumb": 0.3, "index": 0.45, "middle": 0.45, "ring": 0.45, "little": 0.5},
                  tip_targets={"thumb": a["handle_top"] + np.array([0.0, p["handle_thickness"], 0.0]),
                               # the index hooks under the handle's top bar, inside the loop: it holds the mug up
                               "index": a["handle_top"] - np.array([0.0, p["handle_thickness"] + 0.008, 0.0])})
    return [body, handle]


def bottle_templates(inst: ObjectInstance, rng: np.random.Generator) -> list[GraspTemplate]:
    p, a = inst.params, inst.anchors
    y = a["body_center"][1] + rng.uniform(-0.25, 0.25) * p["body_height"]
    radial = _azimuth(rng.uniform(0, 2 * np.pi))
    body = wrap("bottle wrap", [0.0, y, 0.0], [0, 1, 0], radial, p["radius"],
                tip_targets={"thumb": opposed_thumb_target([0.0, y, 0.0], [0, 1, 0], radial, p["radius"])})
    f = _azimuth(rng.uniform(0, 2 * np.pi))
    n = np.array([0.0, -1.0, 0.0])
    t = np.cross(f, n)
    cap, r = a["cap_center"], p["cap_radius"]
    pinch = GraspTemplate(
        "bottle cap pinch", n, f, a["cap_top"] + f * 0.02, standoff=0.035,
        curl={"thumb": 0.4, "index": 0.45, "middle": 0.45, "ring": 0.5, "little": 0.5},
        contact_fingers=("thumb", "index", "middle"), palm_contact=False,
        tip_targets={"thumb": cap - f * r + 0.3 * t * r, "index": cap + f * r * 0.8 + 0.6 * t * r,
                     "middle": cap + f * r * 0.8 - 0.6 * t * r},
    )
    return [body, pinch]


def box_templates(inst: ObjectInstance, rng: np.random.Generator) -> list[GraspTemplate]:
    p = inst.params
    y = rng.uniform(-0.2, 0.2) * p["size_y"]
    side = rng.choice([-1.0, 1.0])
    # the palm on a narrow (x) face, the fingers around one wide (z) face, the thumb on the other wide face
    # near the edge: a clamp across the thinnest side, as one holds a book by its spine
    inset = min(0.025, 0.35 * p["size_x"])
    thumb = np.array([side * (p["size_x"] / 2 - inset), y + side * 0.015, p["size_z"] / 2])
    # across a wide narrow face the fingers bend at the knuckles to reach round the edge
    bend = 0.25 + 0.35 * float(np.clip((p["size_z"] - 0.05) / 0.06, 0.0, 1.0))
    curl = {"thumb": 0.45} | dict.fromkeys(FINGER_NAMES[1:], bend)
    side_grasp = wrap("box side grasp", [0.0, y, 0.0], [0, side, 0], [side, 0, 0], p["size_x"] / 2,
                      tip_targets={"thumb": thumb}, curl=curl)
    if p["size_z"] < THICK_BOX_M:
        return [side_grasp]
    # a box too thick for the fingers to reach round is taken from above: the palm on the top, the fingers down
    # one wide face, the thumb down the other
    top = GraspTemplate("box top clamp", np.array([0.0, -1.0, 0.0]), np.array([0.0, 0.0, -1.0]),
                        np.array([0.0, p["size_y"] / 2, 0.0]), curl={"thumb": 0.5} | dict.fromkeys(FINGER_NAMES[1:], 0.5),
                        tip_targets={"thumb": np.array([0.0, p["size_y"] / 2 - 0.035, p["size_z"] / 2]),
                                     "middle": np.array([0.0, p["size_y"] / 2 - 0.035, -p["size_z"] / 2])})
    return [top]


def knife_templates(inst: ObjectInstance, rng: np.random.Generator) -> list[GraspTemplate]:
    p, a = inst.params, inst.anchors
    centre = a["handle_center"] + np.array([rng.uniform(-0.1, 0.1) * p["handle_length"], 0.0, 0.0])
    return [wrap("knife handle power grasp", centre, [1, 0, 0], [0, 0, 1], p["handle_thickness"] / 2)]


def camera_templates(inst: ObjectInstance, rng: np.random.Generator) -> list[GraspTemplate]:
    p, a = inst.params, inst.anchors
    w, h = p["body_width"], p["body_height"]
    target = np.array([-w / 2, h / 2 - rng.uniform(0.035, 0.045), rng.uniform(-0.1, 0.2) * p["body_depth"]])
    return [GraspTemplate(
        "camera right-hand grip", np.array([1.0, 0, 0]), np.array([0.0, 0, 1]), target,
        curl={"thumb": 0.2, "index": 0.15, "middle": 0.4, "ring": 0.4, "little": 0.4},
        tip_targets={"index": a["shutter"]},
    )]


def sprayer_templates(inst: ObjectInstance, rng: np.random.Generator) -> list[GraspTemplate]:
    p, a = inst.params, inst.anchors
    trig = a["trigger_center"]
    target = np.array([-p["collar_radius"], trig[1] + rng.uniform(-0.005, 0.005), 0.0])
    return [GraspTemplate(
        "sprayer trigger grasp", np.array([1.0, 0, 0]), np.array([0.0, 0, 1]), target, palm_contact=False,
        curl={"thumb": 0.3, "index": 0.3, "middle": 0.35, "ring": 0.5, "little": 0.5},
        tip_targets={"index": trig + np.array([0.006, 0.01, 0.0])},
    )]


def generic_templates(inst: ObjectInstance, rng: np.random.Generator) -> list[GraspTemplate]:
    """A wrap about the mesh's longest principal axis, for meshes without anchors."""
    v = inst.mesh.vertices - inst.mesh.vertices.mean(0)
    evals, evecs = np.linalg.eigh(v.T @ v)
    axis, radial = evecs[:, 2], evecs[:, 0] * rng.choice([-1.0, 1.0])
    extent = np.abs(v @ radial).max()
    return [wrap("generic wrap", inst.mesh.vertices.mean(0), axis, radial, extent)]


TEMPLATES = {
    "mug": mug_templates,
    "bottle": bottle_templates,
    "box": box_templates,
    "knife": knife_templates,
    "camera": camera_templates,
    "trigger_sprayer": sprayer_templates,
}


def choose_template(inst: ObjectInstance, rng: np.random.Generator, name: str | None = None) -> GraspTemplate:
    """Pick one of the instance's category templates (uniformly, or by ``name``).

    Instances without the anchors their category's templates need (imported meshes) get
    the generic wrap.
    """
    cat = get_category(inst.category).name
    try:
        options = TEMPLATES[cat](inst, rng)
    except KeyError:
        options = generic_templates(inst, rng)
    if name is not None:
        chosen = [t for t in options if t.name == name]
        if not chosen:
            raise ValueError(f"no template {name!r} for {cat}; choose one of: {', '.join(t.name for t in options)}")
        return chosen[0]
    return options[int(rng.integers(len(options)))]
