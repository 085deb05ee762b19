"""Chamfer distance and F-score against closed-form cases."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from chord.metrics.chamfer import chamfer_mm2, point_distances, surface_distances


def test_point_distances_match_a_direct_computation():
    rng = np.random.default_rng(0)
    a, b = rng.normal(size=(200, 3)) * 0.01, rng.normal(size=(150, 3)) * 0.01
    d = np.linalg.norm(a[:, None] - b[None], axis=-1)
    expected = (np.mean(d.min(1) ** 2) + np.mean(d.min(0) ** 2)) * 1e6
    got = point_distances(a, b)
    assert got.chamfer_mm2 == pytest.approx(expected, rel=1e-9)
    p, r = np.mean(d.min(1) < 0.005), np.mean(d.min(0) < 0.005)
    assert got.fscore_5mm == pytest.approx(2 * p * r / (p + r))


def test_concentric_spheres_give_twice_the_squared_gap():
    inner = trimesh.creation.icosphere(subdivisions=5, radius=0.050)
    outer = trimesh.creation.icosphere(subdivisions=5, radius=0.053)
    # every point is about 3 mm from the other surface: CD ~ 2 * 9 mm^2 plus the sampling floor
    cd = chamfer_mm2(inner, outer, n=30_000)
    assert 18.0 < cd < 19.5
    same = surface_distances(inner, inner)
    assert same.chamfer_mm2 < 1.0 and same.fscore_5mm == 1.0  # the 30k-sample floor, well under 1 mm^2
    far = surface_distances(inner, outer.copy().apply_translation([0.2, 0, 0]))
    assert far.fscore_10mm == 0.0
