"""Turntable: frames of the right shape that turn, a full turn back at the start, a looping GIF."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from PIL import Image, ImageSequence

from chord.viz.recon import HAND_RGB, OBJECT_RGB
from chord.viz.turntable import turntable_frames, turntable_view, view_direction, write_turntable_gif


@pytest.fixture(scope="module")
def parts():
    """A 6 x 4 x 2 cm box and a 2 cm sphere beside it, 0.5 m in front of the camera."""
    box = trimesh.creation.box((0.06, 0.04, 0.02))
    box.apply_translation((0.0, 0.0, 0.5))
    ball = trimesh.creation.icosphere(subdivisions=2, radius=0.02)
    ball.apply_translation((0.06, 0.0, 0.5))
    return [(box, OBJECT_RGB), (ball, HAND_RGB)]


def colour_fraction(img: np.ndarray, rgb) -> float:
    """Share of pixels of a shade of ``rgb`` (the same hue, any brightness)."""
    c = np.asarray(rgb) / np.linalg.norm(rgb)
    v = img.reshape(-1, 3).astype(float)
    n = np.linalg.norm(v, axis=1)
    return float(((v @ c) > 0.995 * n)[n > 30].sum() / len(v))


def test_view_direction_starts_at_the_camera_and_turns_about_minus_y():
    assert view_direction(0, 0) == pytest.approx([0, 0, -1])
    assert view_direction(90, 0) == pytest.approx([1, 0, 0])
    up = view_direction(30, 20)
    assert np.linalg.norm(up) == pytest.approx(1)
    assert up[1] == pytest.approx(-np.sin(np.radians(20)))  # above: towards -y (y points down)


def test_frames_turn_and_come_back(parts):
    frames = turntable_frames(parts, frames=8, size=64)
    assert len(frames) == 8
    assert all(f.shape == (64, 64, 3) and f.dtype == np.uint8 for f in frames)
    for a, b in zip(frames, frames[1:], strict=False):
        assert np.abs(a.astype(int) - b).sum(-1).astype(bool).mean() > 0.02  # every step changes the picture
    full = turntable_view(parts, 360.0, size=64)
    assert (full == frames[0]).all(-1).mean() > 0.999  # a whole turn later: the first frame again
    # angle 0 is the camera's view from above: the sphere at +x is on the right, both colours seen
    right, left = frames[0][:, 40:], frames[0][:, :24]
    assert colour_fraction(right, HAND_RGB) > colour_fraction(left, HAND_RGB) + 0.05
    assert colour_fraction(frames[0], OBJECT_RGB) > 0.05
    # half a turn: seen from behind, the sphere is on the left
    back = turntable_view(parts, 180.0, size=64)
    assert colour_fraction(back[:, :24], HAND_RGB) > colour_fraction(back[:, 40:], HAND_RGB) + 0.05


def test_the_gif_loops_with_every_frame(parts, tmp_path):
    path = write_turntable_gif(tmp_path / "out" / "turntable.gif", parts, frames=6, size=48, fps=10)
    assert path == tmp_path / "out" / "turntable.gif"
    with Image.open(path) as gif:
        assert gif.size == (48, 48)
        assert gif.info["loop"] == 0
        shown = [np.asarray(f.convert("RGB")) for f in ImageSequence.Iterator(gif)]
        assert gif.info["duration"] == 100
    assert len(shown) == 6
    first = turntable_frames(parts, frames=6, size=48)[0]
    assert np.abs(shown[0].astype(int) - first).mean() < 6  # the palette keeps the colours
    assert not list(path.parent.glob(".turntable*"))


def test_refuses_nothing_to_show():
    with pytest.raises(ValueError, match="at least one mesh"):
        turntable_frames([], frames=4)
    with pytest.raises(ValueError, match="frames must be >= 1"):
        turntable_frames([(trimesh.creation.box(), OBJECT_RGB)], frames=0)
