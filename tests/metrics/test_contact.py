"""Penetration depth and intersection volume on hand-computed cases."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from chord.metrics.contact import intersection_volume_cm3, penetration_depth_cm


def test_penetration_depth_of_points_inside_a_box():
    box = trimesh.creation.box(extents=[0.1, 0.1, 0.1])  # faces 5 cm from the centre
    pts = np.array([[0.0, 0.0, 0.04], [0.2, 0, 0], [0.0, 0.03, 0.0]])  # 1 cm and 2 cm deep, one outside
    assert penetration_depth_cm(pts, box) == pytest.approx(2.0, abs=1e-6)
    assert penetration_depth_cm(np.array([[0.2, 0, 0]]), box) == 0.0


def test_intersection_volume_of_two_overlapping_boxes():
    a = trimesh.creation.box(extents=[0.04, 0.04, 0.04])
    b = trimesh.creation.box(extents=[0.04, 0.04, 0.04])
    b.apply_translation([0.02, 0.0, 0.0])  # overlap: 2 x 4 x 4 cm = 32 cm^3
    assert intersection_volume_cm3(a, b) == pytest.approx(32.0, rel=1e-6)
    assert intersection_volume_cm3(a, b, voxel_cm=0.25) == pytest.approx(32.0, rel=1e-6)
    far = b.copy()
    far.apply_translation([0.1, 0, 0])
    assert intersection_volume_cm3(a, far) == 0.0
    sphere = trimesh.creation.icosphere(subdivisions=4, radius=0.03)
    inner = trimesh.creation.box(extents=[0.02, 0.02, 0.02])  # inside the sphere: its whole volume, 8 cm^3
    assert intersection_volume_cm3(sphere, inner, voxel_cm=0.1) == pytest.approx(8.0, rel=1e-6)


def test_intersection_volume_of_a_sphere_and_a_half_space_is_a_hemisphere():
    sphere = trimesh.creation.icosphere(subdivisions=5, radius=0.03)
    half = trimesh.creation.box(extents=[0.1, 0.1, 0.1])
    half.apply_translation([0.05, 0, 0])  # x > 0
    assert intersection_volume_cm3(sphere, half, voxel_cm=0.1) == pytest.approx(2 / 3 * np.pi * 3.0**3, rel=0.01)
