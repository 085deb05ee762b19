"""Grasp stability by simulation: the object under gravity, held by the fixed hand (MuJoCo).

The field's standard physical test of a synthesised grasp (Tzionas et al. 2016, used by ObMan,
GraspTTA and their successors): fix the hand, let the object fall under gravity inside it for a
while, and measure how far its centre of mass moves. A grasp that holds moves a few millimetres
(the soft contacts settle); one that does not lets the object drop (about 4.9 m after 1 s of free
fall, reported as is).

Collision shapes (MuJoCo collides convex shapes): the object is split into convex parts by CoACD
(approximate convex decomposition), the hand into one convex hull per part (palm and the 15
phalanges, by dominant skinning weight), grown by :attr:`SimSettings.hand_squeeze` (a rigid hand
does not squeeze; without it a contact carries no force and friction holds nothing). A mug is
simulated with its cavity filled (its grasp stand-in), which the hand never enters anyway.
Gravity points along the object's canonical -y (every category's up axis is +y: a mug or a
bottle is held upright). Choices the papers leave open and we fixed: 1 s at a 2 ms step, sliding
friction 0.8 (skin on plastic or glazed ceramic), MuJoCo's elliptic friction cones with
``impratio`` 10 (its advice for grasping), density 600 kg/m^3 over the object's enclosed volume
(a household object: an empty mug, a half-full bottle), CoACD at concavity 0.05 with at most 16
parts (coarser parts bridge an object's hollows and push the hand's fingers off).
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass

import numpy as np
import trimesh

from chord.config import Config, setting

SIM_MAX_DISPLACEMENT_CM = 2.0
"""A grasp is stable when the simulation moves the object's centre of mass at most this (cm)."""


@dataclass(frozen=True)
class SimSettings(Config):
    """The simulation of :func:`simulate_grasp`."""

    duration_s: float = setting(1.0, gt=0, le=60)
    """Simulated time, seconds."""
    timestep_s: float = setting(0.002, gt=0, le=0.1)
    """Integration step, seconds."""
    gravity: float = setting(9.81, ge=0)
    """Gravity (m/s^2), along the object's canonical -y."""
    friction: float = setting(0.8, ge=0)
    """Sliding friction coefficient of every contact."""
    impratio: float = setting(10.0, ge=1)
    """MuJoCo's frictional-to-normal impedance ratio: 10, as MuJoCo advises for grasping with
    elliptic cones, stops the slow creep of soft contacts (at 1 a held object slides out)."""
    density: float = setting(600.0, gt=0)
    """Object density over its enclosed volume, kg/m^3."""
    coacd_threshold: float = setting(0.05, gt=0)
    """CoACD concavity threshold (smaller: more, tighter parts, slower)."""
    max_parts: int = setting(16, ge=1, le=256)
    """Most convex parts of the object."""
    hand_squeeze: float = setting(0.0015)
    """Each hand part's points move this far (m) out from the part's centroid: the grip's squeeze.
    The simulated hand is rigid, so without it a contact 0-2 mm off carries no force and
    friction holds nothing; 1.5 mm makes the grasp's contacts (within 2 mm) press."""


@dataclass(frozen=True)
class SimResult:
    """What one simulation measured.

    Attributes:
        displacement_cm: distance (cm) the object's centre of mass moved.
        rotation_deg: how far the object turned.
        stable: ``displacement_cm <= SIM_MAX_DISPLACEMENT_CM``.
        object_parts: the convex parts the object was split into.
    """

    displacement_cm: float
    rotation_deg: float
    stable: bool
    object_parts: int


_PART_CACHE: dict[str, list[np.ndarray]] = {}


def convex_parts(vertices: np.ndarray, faces: np.ndarray, settings: SimSettings | None = None) -> list[np.ndarray]:
    """Convex parts of a mesh by CoACD, each as (K,3) hull vertices; cached by mesh and settings.

    A mesh CoACD cannot split (or that is convex) gives its own convex hull.
    """
    import coacd

    s = settings or SimSettings()
    V, F = np.ascontiguousarray(vertices, np.float64), np.ascontiguousarray(faces, np.int64)
    key = hashlib.sha256(V.tobytes() + F.tobytes() + repr((s.coacd_threshold, s.max_parts)).encode()).hexdigest()
    if key not in _PART_CACHE:
        coacd.set_log_level("error")
        # light tree search (CoACD's defaults take minutes on a thin-walled mug on this CPU)
        parts = coacd.run_coacd(coacd.Mesh(V, F), threshold=s.coacd_threshold, max_convex_hull=s.max_parts, seed=0,
                                resolution=500, preprocess_resolution=30, mcts_iterations=30, mcts_max_depth=2,
                                mcts_nodes=8)
        hulls = [np.asarray(p[0], np.float64) for p in parts if len(p[0]) >= 4]
        _PART_CACHE[key] = hulls or [trimesh.convex.convex_hull(V).vertices]
    return _PART_CACHE[key]


def hand_parts(hand_vertices: np.ndarray, part_labels: np.ndarray, squeeze: float) -> list[np.ndarray]:
    """One point set per hand part (labels 0..15), each point moved ``squeeze`` m away from the
    part's centroid (negative: towards it, at most half way); MuJoCo takes their convex hulls."""
    out = []
    for j in np.unique(part_labels):
        p = hand_vertices[part_labels == j]
        if len(p) < 4:
            continue
        c = p.mean(0)
        d = p - c
        n = np.linalg.norm(d, axis=1, keepdims=True)
        out.append(c + d * np.maximum(n + squeeze, 0.5 * n) / np.maximum(n, 1e-12))
    return out


def _mesh_xml(name: str, points: np.ndarray) -> str:
    return f'<mesh name="{name}" vertex="{" ".join(f"{x:.6f}" for x in points.ravel())}"/>'


def simulate_grasp(
    hand_vertices: np.ndarray,
    part_labels: np.ndarray,
    object_vertices: np.ndarray,
    object_faces: np.ndarray,
    settings: SimSettings | None = None,
) -> SimResult:
    """Drop the object in the fixed hand and measure how far it moves.

    Args:
        hand_vertices: (V,3) posed hand, object canonical frame (m).
        part_labels: (V,) hand part ids (:func:`chord.grasp.quality.hand_part_labels`).
        object_vertices, object_faces: the object's collision mesh, canonical frame (m),
            watertight (a mug's grasp stand-in: the cavity filled).
        settings: :class:`SimSettings`.
    Returns:
        :class:`SimResult`.
    """
    import mujoco

    s = settings or SimSettings()
    obj = convex_parts(object_vertices, object_faces, s)
    hand = hand_parts(np.asarray(hand_vertices, np.float64), np.asarray(part_labels), s.hand_squeeze)
    assets = [_mesh_xml(f"o{i}", p) for i, p in enumerate(obj)] + [_mesh_xml(f"h{i}", p) for i, p in enumerate(hand)]
    hand_geoms = "".join(f'<geom type="mesh" mesh="h{i}" contype="1" conaffinity="2"/>' for i in range(len(hand)))
    obj_geoms = "".join(f'<geom type="mesh" mesh="o{i}" density="{s.density}" contype="2" conaffinity="1"/>'
                        for i in range(len(obj)))
    xml = f"""<mujoco>
  <option timestep="{s.timestep_s}" gravity="0 {-s.gravity} 0" cone="elliptic" impratio="{s.impratio}"/>
  <default><geom friction="{s.friction} 0.005 0.0001" condim="4"/></default>
  <asset>{"".join(assets)}</asset>
  <worldbody>{hand_geoms}<body name="object"><freejoint/>{obj_geoms}</body></worldbody>
</mujoco>"""
    model = mujoco.MjModel.from_xml_string(xml)
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    body = model.body("object").id
    com0, R0 = data.xipos[body].copy(), data.xmat[body].reshape(3, 3).copy()
    for _ in range(int(round(s.duration_s / s.timestep_s))):
        mujoco.mj_step(model, data)
    com1, R1 = data.xipos[body], data.xmat[body].reshape(3, 3)
    cos = np.clip((np.trace(R1 @ R0.T) - 1) / 2, -1.0, 1.0)
    disp = float(np.linalg.norm(com1 - com0) * 100.0)
    return SimResult(displacement_cm=disp, rotation_deg=float(np.degrees(np.arccos(cos))),
                     stable=disp <= SIM_MAX_DISPLACEMENT_CM, object_parts=len(obj))


def simulate_instance_grasp(hand_vertices: np.ndarray, part_labels: np.ndarray, instance,
                            settings: SimSettings | None = None) -> SimResult:
    """:func:`simulate_grasp` of a grasp of an :class:`~chord.objects.ObjectInstance`, colliding
    with its grasp stand-in where it has one (a mug with its cavity filled), else its mesh."""
    mesh = instance.grasp_proxy if instance.grasp_proxy is not None else instance.mesh
    return simulate_grasp(hand_vertices, part_labels, np.asarray(mesh.vertices), np.asarray(mesh.faces), settings)
