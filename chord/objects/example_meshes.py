"""A folder of "your own" object meshes, as a user would bring them: for the README's worked
example of importing, grasping and generating from meshes, and for the tests.

Eight files, modelled here from solid primitives (not by chord's procedural families), each
written the way real downloads come: different formats (OBJ, PLY, STL), units (m, cm, mm) and
axes (z up, turned), one with a missing face, one that is not a mesh at all::

    DIR/objects.json          the up axes of the mug and the camera (their fronts: handle, lens)
    DIR/knife/chef.stl        mm, turned arbitrarily: the frame is estimated
    DIR/mug/diner.obj         cm, z up (objects.json: up +z; the front comes from the handle)
    DIR/camera/compact.ply    m, z up, lens along -y (objects.json: up +z; the lens gives the front)
    DIR/bottle/water.obj      m, lying along x: the frame is estimated
    DIR/bottle/sauce.ply      cm, upside down: the frame is estimated
    DIR/box/tea.obj           m, one face missing (repaired)
    DIR/box/cereal.stl        mm, 18 x 24 x 12 cm: thicker than a hand spans (noted)
    DIR/bottle/broken.obj     not a usable mesh: skipped with a reason

``python -m chord.objects.example_meshes DIR`` writes them.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import trimesh

from chord.io.atomic import atomic_path
from chord.objects import build as B


def _turn(seed: int) -> np.ndarray:
    q, r = np.linalg.qr(np.random.default_rng(seed).normal(size=(3, 3)))
    q = q * np.sign(np.diag(r))
    return q if np.linalg.det(q) > 0 else -q


def chef_knife() -> trimesh.Trimesh:
    """Canonical frame: handle -x, spine +y. Handle 11 cm, blade 19 cm x 4.2 cm x 2 mm."""
    handle = B.rounded_box((0.11, 0.024, 0.018), 0.006, center=(-0.055, 0.0, 0.0))
    outline = np.array([[0.0, 0.010], [0.15, 0.010], [0.19, -0.004], [0.12, -0.026], [0.0, -0.032]])
    blade = B.extrude_z(outline, 0.002)
    return B.to_trimesh(B.union(handle, blade))


def diner_mug() -> trimesh.Trimesh:
    """Canonical frame: y up, handle +x. Body 8.4 cm wide, 9 cm high, a D handle."""
    outer = np.array([[0.0, 0.0], [0.040, 0.0], [0.042, 0.004], [0.042, 0.09], [0.0, 0.09]])
    cavity = np.array([[0.0, 0.007], [0.037, 0.007], [0.037, 0.095], [0.0, 0.095]])
    body = B.lathe(outer) - B.lathe(cavity)
    s = np.linspace(0, np.pi, 15)
    path = np.stack([0.040 + 0.028 * np.sin(s), 0.045 + 0.030 * np.cos(s), 0 * s], 1)
    return B.to_trimesh(B.union(body, B.tube(path, 0.006)))


def compact_camera() -> trimesh.Trimesh:
    """Canonical frame: y up, lens +z, grip -x. Body 11 x 6.5 x 3.5 cm."""
    body = B.rounded_box((0.11, 0.065, 0.035), 0.005)
    lens = B.cylinder((0.015, 0.0, 0.015), (0.015, 0.0, 0.05), 0.021)
    grip = B.rounded_box((0.025, 0.055, 0.012), 0.005, center=(-0.04, -0.004, 0.021))
    button = B.cylinder((-0.04, 0.031, 0.0), (-0.04, 0.037, 0.0), 0.005)
    return B.to_trimesh(B.union(body, lens, grip, button))


def water_bottle() -> trimesh.Trimesh:
    """Canonical frame: y up. 6.6 cm wide, 22.5 cm high, neck and cap."""
    r = [[0.0, 0.0], [0.031, 0.0], [0.033, 0.004], [0.033, 0.15], [0.018, 0.185], [0.012, 0.195],
         [0.012, 0.205], [0.014, 0.205], [0.014, 0.225], [0.0, 0.225]]
    return B.to_trimesh(B.lathe(np.array(r)))


def sauce_bottle() -> trimesh.Trimesh:
    """Canonical frame: y up. A squat 8 cm wide body, 17 cm high, a narrow spout."""
    r = [[0.0, 0.0], [0.036, 0.0], [0.040, 0.01], [0.040, 0.11], [0.030, 0.13], [0.010, 0.145],
         [0.010, 0.16], [0.006, 0.17], [0.0, 0.17]]
    return B.to_trimesh(B.lathe(np.array(r)))


def _box(extents) -> trimesh.Trimesh:
    return B.to_trimesh(B.rounded_box(extents, 0.003))


def _write(mesh: trimesh.Trimesh, path: Path, T: np.ndarray, scale: float, drop_face: bool = False) -> None:
    v = np.asarray(mesh.vertices) @ T.T * scale
    f = np.asarray(mesh.faces)
    if drop_face:
        f = f[1:]
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(path) as tmp:
        trimesh.Trimesh(v, f, process=False).export(tmp, file_type=path.suffix[1:])


# canonical -> source axes: z up (canonical y -> source z, canonical x -> source x)
_Z_UP = np.array([[1.0, 0, 0], [0, 0, -1], [0, 1, 0]])
# camera: canonical x -> source x, y -> z, z (lens) -> -y
_CAMERA = np.array([[1.0, 0, 0], [0, 0, -1], [0, 1, 0]])
_LYING = np.array([[0.0, -1, 0], [1, 0, 0], [0, 0, 1]])  # canonical y -> source x (a bottle on its side)
_UPSIDE_DOWN = np.diag([1.0, -1, -1])


def write_example_meshes(root: str | Path) -> list[Path]:
    """Write the example folder (see the module docstring) into ``root``; returns the mesh paths."""
    root = Path(root)
    files = [
        (chef_knife(), root / "knife" / "chef.stl", _turn(7), 1000.0, False),
        (diner_mug(), root / "mug" / "diner.obj", _Z_UP, 100.0, False),
        (compact_camera(), root / "camera" / "compact.ply", _CAMERA, 1.0, False),
        (water_bottle(), root / "bottle" / "water.obj", _LYING, 1.0, False),
        (sauce_bottle(), root / "bottle" / "sauce.ply", _UPSIDE_DOWN, 100.0, False),
        (_box((0.07, 0.12, 0.05)), root / "box" / "tea.obj", np.eye(3), 1.0, True),
        (_box((0.18, 0.24, 0.12)), root / "box" / "cereal.stl", _turn(3), 1000.0, False),
    ]
    for mesh, path, T, scale, drop in files:
        _write(mesh, path, T, scale, drop)
    broken = root / "bottle" / "broken.obj"
    with atomic_path(broken) as tmp:
        tmp.write_text("# a download that went wrong: three points, one degenerate face\n"
                       "v 0 0 0\nv 1 0 0\nv 2 0 0\nf 1 2 3\n")
    manifest = {"objects": [
        {"file": "mug/diner.obj", "up": "+z"},
        {"file": "camera/compact.ply", "up": "+z"},
    ]}
    with atomic_path(root / "objects.json") as tmp:
        tmp.write_text(json.dumps(manifest, indent=1) + "\n")
    return [p for _, p, *_ in files] + [broken]


if __name__ == "__main__":
    if len(sys.argv) != 2:
        sys.exit("usage: python -m chord.objects.example_meshes DIR")
    for p in write_example_meshes(sys.argv[1]):
        print(p)
