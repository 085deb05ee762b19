"""Pose errors: MPJPE and the symmetry-aware rotation error."""

from __future__ import annotations

import math

import pytest
import torch

from chord.geometry.rotations import axis_angle_to_matrix, random_rotations
from chord.metrics.pose import mpjpe_mm, rotation_error_deg
from chord.objects.symmetry import CUBOID, NO_SYMMETRY, REVOLUTION_Y


def test_mpjpe_is_the_mean_joint_distance_in_mm():
    gt = torch.zeros(2, 21, 3)
    pred = gt.clone()
    pred[0, :, 0] = 0.003  # 3 mm on every joint
    pred[1, 0] = torch.tensor([0.0, 0.0, 0.021])  # 21 mm on one joint of 21
    torch.testing.assert_close(mpjpe_mm(pred, gt), torch.tensor([3.0, 1.0]))


def test_rotation_error_is_zero_about_a_symmetry_axis_and_the_angle_otherwise():
    R = random_rotations(3, torch.Generator().manual_seed(2))
    about_y = axis_angle_to_matrix(torch.tensor([[0.0, 0.7, 0.0]])).expand(3, 3, 3)
    about_x = axis_angle_to_matrix(torch.tensor([[0.3, 0.0, 0.0]])).expand(3, 3, 3)
    torch.testing.assert_close(rotation_error_deg(R @ about_y, R, REVOLUTION_Y), torch.zeros(3), atol=1e-3, rtol=0)
    torch.testing.assert_close(rotation_error_deg(R @ about_y, R, NO_SYMMETRY), torch.full((3,), math.degrees(0.7)),
                               atol=1e-3, rtol=0)
    torch.testing.assert_close(rotation_error_deg(R @ about_x, R, REVOLUTION_Y), torch.full((3,), math.degrees(0.3)),
                               atol=1e-3, rtol=0)
    flip = torch.diag(torch.tensor([1.0, -1.0, -1.0])).expand(3, 3, 3)  # in the cuboid's group
    torch.testing.assert_close(rotation_error_deg(R @ flip, R, CUBOID), torch.zeros(3), atol=1e-3, rtol=0)
    assert rotation_error_deg(R @ flip, R, NO_SYMMETRY)[0].item() == pytest.approx(180.0, abs=1e-2)
