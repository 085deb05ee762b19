"""Marching cubes of SDF callables."""

from __future__ import annotations

import numpy as np
import pytest

from chord.recon.marching import evaluate_grid, extract_mesh


def test_sphere_surface_volume_and_orientation():
    r = 0.04
    mesh = extract_mesh(lambda p: np.linalg.norm(p - [0.01, 0, 0], axis=1) - r, [-0.05] * 3, [0.06] * 3, 64)
    assert mesh.is_watertight and mesh.volume > 0  # outward faces
    assert mesh.volume == pytest.approx(4 / 3 * np.pi * r**3, rel=0.01)
    assert np.allclose(mesh.vertices.mean(0), [0.01, 0, 0], atol=5e-4)


def test_grid_values_and_no_surface_error():
    values, spacing = evaluate_grid(lambda p: p[:, 0], [0, 0, 0], [1, 1, 1], 5, batch=7)
    assert spacing == 0.25 and values.shape == (5, 5, 5)
    assert np.allclose(values[:, 0, 0], [0, 0.25, 0.5, 0.75, 1.0])  # x is the first axis
    with pytest.raises(ValueError, match="no 0.0 level set"):
        extract_mesh(lambda p: np.ones(len(p)), [0] * 3, [1] * 3, 8)
