"""The surroundings of a photo-like render: a table, walls, clutter on the table, occluders.

:func:`sample_surroundings` builds, in the camera frame, what a photo of a hand holding an
object shows around them: a table plane below them (unless the camera looks from below it),
one wall or a room corner behind them, 0-5 distractor objects standing on the table, and
now and then an occluder between the camera and the hand. Everything is a closed (or, for the
planes, a large one-sided quad) triangle mesh with its own material, lit and shadowed by the
same lights as the hand and the object, so the hand's shadow falls on the table and walls.

Frames: camera frame (OpenCV), metres. ``up`` is world up (against gravity) in the camera frame;
every plane's material is evaluated in the plane's own frame (x, z along the plane, y its normal),
every distractor's in its own.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import trimesh

from chord.render.appearance import Material, sample_object_material, sample_surface_material


@dataclass
class SceneItem:
    """One mesh of the surroundings: ``vertices`` (V,3) camera frame, ``faces`` (F,3), ``T_local_cam``
    (4,4) the frame its material is evaluated in, ``material``, and ``kind`` ("table", "wall",
    "distractor", "occluder")."""

    kind: str
    vertices: np.ndarray
    faces: np.ndarray
    T_local_cam: np.ndarray
    material: Material


def _frame(origin: np.ndarray, normal: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """(4,4) T_cam_local of a frame at ``origin`` whose +y is ``normal``, rotated at random about it."""
    y = normal / np.linalg.norm(normal)
    a = np.cross(y, rng.normal(size=3))
    x = a / np.linalg.norm(a)
    z = np.cross(x, y)
    T = np.eye(4)
    T[:3, :3] = np.stack([x, y, z], 1)
    T[:3, 3] = origin
    return T


def _quad(T_cam_local: np.ndarray, half: tuple[float, float]) -> tuple[np.ndarray, np.ndarray]:
    """A rectangle in the local x-z plane (facing +y), camera frame."""
    hx, hz = half
    local = np.array([[-hx, 0, -hz], [hx, 0, -hz], [hx, 0, hz], [-hx, 0, hz]], dtype=np.float64)
    return local @ T_cam_local[:3, :3].T + T_cam_local[:3, 3], np.array([[0, 2, 1], [0, 3, 2]])


def _primitive(rng: np.random.Generator) -> trimesh.Trimesh:
    """A random everyday-sized solid resting on y = 0 (its lowest point), local frame."""
    kind = rng.choice(["box", "cylinder", "sphere", "cone", "capsule", "torus"], p=[0.3, 0.3, 0.1, 0.1, 0.1, 0.1])
    if kind == "box":
        m = trimesh.creation.box(extents=rng.uniform([0.03, 0.02, 0.03], [0.22, 0.22, 0.22]))
    elif kind == "cylinder":
        m = trimesh.creation.cylinder(radius=rng.uniform(0.015, 0.06), height=rng.uniform(0.04, 0.25), sections=24)
        m.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [1, 0, 0]))
    elif kind == "sphere":
        m = trimesh.creation.icosphere(subdivisions=2, radius=rng.uniform(0.02, 0.07))
    elif kind == "cone":
        m = trimesh.creation.cone(radius=rng.uniform(0.02, 0.07), height=rng.uniform(0.05, 0.2), sections=24)
        m.apply_transform(trimesh.transformations.rotation_matrix(-np.pi / 2, [1, 0, 0]))
    elif kind == "capsule":
        m = trimesh.creation.capsule(height=rng.uniform(0.03, 0.15), radius=rng.uniform(0.01, 0.04), count=[12, 12])
        m.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2 * rng.integers(2), [1, 0, 0]))
    else:
        m = trimesh.creation.torus(major_radius=rng.uniform(0.03, 0.08), minor_radius=rng.uniform(0.008, 0.02),
                                   major_sections=24, minor_sections=10)
    m.apply_translation([0.0, -m.bounds[0, 1], 0.0])
    return m


def _place(m: trimesh.Trimesh, T_cam_local: np.ndarray, rng: np.random.Generator, kind: str) -> SceneItem:
    v = m.vertices @ T_cam_local[:3, :3].T + T_cam_local[:3, 3]
    return SceneItem(kind, v, np.asarray(m.faces, dtype=np.int64), np.linalg.inv(T_cam_local), sample_object_material(rng))


def _segment_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> float:
    ab = b - a
    t = np.clip(np.dot(p - a, ab) / max(np.dot(ab, ab), 1e-12), 0.0, 1.0)
    return float(np.linalg.norm(p - (a + t * ab)))


def sample_surroundings(
    rng: np.random.Generator,
    up: np.ndarray,
    target: np.ndarray,
    keep_out: np.ndarray,
    arm: tuple[np.ndarray, np.ndarray] | None = None,
    occluder_prob: float = 0.12,
) -> list[SceneItem]:
    """The surroundings of one view (see the module docstring), camera frame.

    Args:
        up: (3,) unit world up; target: (3,) the hand-object centre the camera looks at.
        keep_out: (N,3) points (the hand's, the object's and the arm's vertices) that nothing may
            touch: the table lies below all of them, distractors keep clear of them.
        arm: the forearm's wrist and elbow points (3,), kept clear by distractors.
        occluder_prob: the chance of an occluder between the camera and the hand.
    """
    up = np.asarray(up, np.float64) / np.linalg.norm(up)
    target = np.asarray(target, np.float64)
    heights = (keep_out - target) @ up
    items: list[SceneItem] = []
    cam_height = -target @ up  # the camera (origin) relative to the target, along up
    # the table: below everything, if the camera is above it
    table_h = heights.min() - float(rng.uniform(0.01, 0.3)) if rng.random() < 0.85 else None
    if table_h is not None and cam_height > table_h + 0.05:
        T_table = _frame(target + table_h * up, up, rng)
        v, f = _quad(T_table, (1.5, 1.5))
        items.append(SceneItem("table", v, f, np.linalg.inv(T_table), sample_surface_material(rng, "table")))
    else:
        table_h = None
    # a wall (or a corner of two) behind the target, facing the camera
    view = target / np.linalg.norm(target)
    back = view - (view @ up) * up
    back = back / max(np.linalg.norm(back), 1e-9) if np.linalg.norm(back) > 1e-6 else np.cross(up, [1.0, 0, 0])
    wall_material = sample_surface_material(rng, "wall")
    walls = [back]
    if rng.random() < 0.5:
        turn = np.radians(rng.uniform(30, 60)) * rng.choice([-1, 1])
        side = np.cross(up, back)
        walls = [np.cos(turn) * back + np.sin(turn) * side, np.cos(turn - np.sign(turn) * np.pi / 2) * back
                 + np.sin(turn - np.sign(turn) * np.pi / 2) * side]
    dist = float(rng.uniform(0.3, 2.0))
    for w in walls:
        centre = target + dist * w + (1.5 - 0.9) * up
        T_wall = _frame(centre, -w, rng)
        # x along up (the local frame is rotated at random about the normal: re-align to vertical)
        T_wall[:3, 0] = up
        T_wall[:3, 2] = np.cross(up, -w)
        v, f = _quad(T_wall, (2.0, 3.0))
        items.append(SceneItem("wall", v, f, np.linalg.inv(T_wall), wall_material))
    # clutter on the table
    if table_h is not None:
        radius = np.linalg.norm(keep_out - target, axis=1).max()
        for _ in range(int(rng.choice([0, 1, 2, 3, 4, 5], p=[0.1, 0.2, 0.25, 0.2, 0.15, 0.1]))):
            m = _primitive(rng)
            size = float(np.linalg.norm(m.extents)) / 2
            for _try in range(6):
                d = rng.uniform(0.08, 0.6)
                side = np.cross(up, rng.normal(size=3))
                side /= np.linalg.norm(side)
                base = target + table_h * up + (radius * 0.5 + d) * side
                centre = base + 0.5 * m.extents[1] * up
                clear = np.linalg.norm(keep_out - centre, axis=1).min() > size + 0.01
                if clear and arm is not None:
                    clear = _segment_distance(centre, *arm) > size + 0.06
                if clear:
                    items.append(_place(m, _frame(base, up, rng), rng, "distractor"))
                    break
    # an occluder between the camera and the hand, towards one side of the view
    if rng.random() < occluder_prob:
        m = _primitive(rng)
        frac = rng.uniform(0.35, 0.7)
        side = np.cross(view, up)
        side /= max(np.linalg.norm(side), 1e-9)
        offset = (rng.choice([-1, 1]) * side * rng.uniform(0.6, 1.3) + rng.uniform(-0.5, 0.5) * up) * 0.06
        centre = frac * target + offset * frac
        base = centre - 0.5 * m.extents[1] * up
        items.append(_place(m, _frame(base, up, rng), rng, "occluder"))
    return items
