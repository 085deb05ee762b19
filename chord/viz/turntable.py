"""Turntable pictures of a reconstruction: the meshes turning about the vertical, as frames or a GIF.

The parts are camera-frame meshes (OpenCV: x right, y down, z forward) with their colours, as
:func:`chord.viz.recon.two_views` takes them. Frame ``i`` looks at the combined bounding-box
centre from ``angle = 360 i / frames`` degrees about the vertical (camera ``-y``) axis, from
``elevation`` degrees above (towards ``-y``); angle 0 is the input camera's own direction. The
camera orbits and the framing (centre, distance) is that of the whole scene and the same for
every frame, so the meshes appear to turn in place. Rendered with :mod:`chord.viz.raster`:
about 0.4 s a 256^2 frame for a 35k-face object and hand on one core (36 frames: ~15 s).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import trimesh
from PIL import Image

from chord.io.atomic import atomic_path
from chord.viz.contact_sheet import render_meshes

Parts = list[tuple[trimesh.Trimesh, tuple[float, float, float]]]
"""(mesh in the camera frame, RGB in [0,1]) pairs, e.g. ``[(object, OBJECT_RGB), (hand, HAND_RGB)]``."""

UP = (0.0, -1.0, 0.0)
"""The world up of the camera frame (y points down)."""


def view_direction(angle_deg: float, elevation_deg: float) -> np.ndarray:
    """(3,) unit direction from the scene centre to the eye: the input camera's own (0, 0, -1) turned
    ``angle_deg`` about the vertical and raised ``elevation_deg`` towards -y."""
    a, e = np.radians(angle_deg), np.radians(elevation_deg)
    return np.array([np.sin(a) * np.cos(e), -np.sin(e), -np.cos(a) * np.cos(e)])


def turntable_view(parts: Parts, angle_deg: float, size: int = 256, elevation_deg: float = 20.0) -> np.ndarray:
    """One turntable frame at ``angle_deg``: (size, size, 3) uint8, white background.

    Raises:
        ValueError: no parts.
    """
    if not parts:
        raise ValueError("a turntable needs at least one mesh")
    mesh_parts = [(np.asarray(m.vertices, float), np.asarray(m.faces), c) for m, c in parts]
    scene = np.concatenate([v for v, _, _ in mesh_parts])
    return render_meshes(mesh_parts, view_direction(angle_deg, elevation_deg), UP, size, frame=scene)


def turntable_frames(parts: Parts, frames: int = 36, size: int = 256, elevation_deg: float = 20.0) -> list[np.ndarray]:
    """A full turn in ``frames`` equal steps (frame ``frames`` would repeat frame 0).

    Args:
        parts: camera-frame meshes and their colours (see :data:`Parts`).
        frames: frames per turn (>= 1). size: image side in pixels. elevation_deg: the eye's height
            above the centre, in degrees.
    Returns:
        ``frames`` (size, size, 3) uint8 images.
    Raises:
        ValueError: no parts, or ``frames`` < 1.
    """
    if frames < 1:
        raise ValueError(f"frames must be >= 1, got {frames}")
    return [turntable_view(parts, 360.0 * i / frames, size, elevation_deg) for i in range(frames)]


def write_turntable_gif(path: str | Path, parts: Parts, frames: int = 36, size: int = 256, fps: int = 12) -> Path:
    """Write the turntable as a looping GIF (atomically; one shared palette, so the colours hold still).

    Args:
        path: the ``.gif`` to write (folders made). parts, frames, size: as :func:`turntable_frames`.
        fps: frames per second (GIF stores the delay in 1/100 s).
    Returns:
        ``path``.
    """
    images = turntable_frames(parts, frames, size)
    palette = Image.fromarray(np.concatenate(images[:: max(1, len(images) // 8)])).quantize(255)
    gif = [Image.fromarray(f).quantize(palette=palette, dither=Image.Dither.NONE) for f in images]
    with atomic_path(path) as tmp:
        gif[0].save(tmp, format="GIF", save_all=True, append_images=gif[1:], duration=round(1000 / fps), loop=0,
                    disposal=1)
    return Path(path)
