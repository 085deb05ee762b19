import pytest
import torch

from chord.hand import (
    clamp_to_limits,
    joint_limits,
    limit_penalty,
    load_hand_model,
    openpose_to_mano_tips,
    sample_plausible_poses,
)
from chord.hand.limits import anatomical_to_pose, limit_violation, pose_to_anatomical


@pytest.fixture(scope="module")
def hand():
    return load_hand_model()


@pytest.fixture(scope="module")
def limits(hand):
    return joint_limits(hand)


def test_frames_are_rotations(limits):
    F = limits.frames.double()
    torch.testing.assert_close(F @ F.transpose(1, 2), torch.eye(3, dtype=torch.float64).expand(16, 3, 3), atol=1e-6, rtol=0)
    torch.testing.assert_close(torch.linalg.det(F), torch.ones(16, dtype=torch.float64), atol=1e-6, rtol=0)
    assert torch.isinf(limits.lower[0]).all() and (limits.lower[1:] < limits.upper[1:]).all()


def test_anatomical_round_trip(limits):
    pose = torch.randn(8, 16, 3)
    torch.testing.assert_close(anatomical_to_pose(pose_to_anatomical(pose, limits), limits), pose, atol=1e-6, rtol=0)


def test_positive_flexion_bends_towards_the_palm(hand, limits):
    angles = torch.zeros(1, 16, 3)
    angles[0, 1, 0] = 1.0  # index MCP flexion
    out = hand.articulate(anatomical_to_pose(angles, limits))
    tip_rest = openpose_to_mano_tips(hand().joints)[0, 17]
    tip = openpose_to_mano_tips(out.joints)[0, 17]
    assert tip[1] < tip_rest[1] - 0.03  # the palm faces -y
    angles[0, 1] = torch.tensor([0.0, 0.3, 0.0])  # abduction: towards the thumb (+z)
    tip = openpose_to_mano_tips(hand.articulate(anatomical_to_pose(angles, limits)).joints)[0, 17]
    assert tip[2] > tip_rest[2] + 0.01


def test_sampled_poses_are_within_limits_and_deterministic(limits):
    a = sample_plausible_poses(500, limits, generator=torch.Generator().manual_seed(3))
    b = sample_plausible_poses(500, limits, generator=torch.Generator().manual_seed(3))
    torch.testing.assert_close(a, b)
    assert limit_penalty(a, limits).max() < 1e-10
    angles = pose_to_anatomical(a, limits)[:, 1:]
    # they are varied: flexion covers much of its range
    assert angles[..., 0].std() > 0.3
    c = sample_plausible_poses(10, limits, generator=torch.Generator().manual_seed(3), random_root=False)
    assert (c[:, 0] == 0).all()


def test_penalty_outside_limits_and_gradient(limits):
    angles = torch.zeros(1, 16, 3)
    angles[0, 2, 0] = limits.upper[2, 0] + 0.5  # index PIP flexed 0.5 rad too far
    angles[0, 4, 1] = limits.lower[4, 1] - 0.2  # middle MCP abducted 0.2 rad too far
    pose = anatomical_to_pose(angles, limits).requires_grad_(True)
    pen = limit_penalty(pose, limits)
    assert pen.item() == pytest.approx(0.5**2 + 0.2**2, rel=1e-4)
    pen.sum().backward()
    step = pose - 0.1 * pose.grad
    assert limit_penalty(step.detach(), limits).item() < pen.item()
    v = limit_violation(pose.detach(), limits)
    assert v[0, 2, 0].item() == pytest.approx(0.5, rel=1e-4) and v[0, 4, 1].item() == pytest.approx(-0.2, rel=1e-4)
    clamped = clamp_to_limits(pose.detach(), limits)
    assert limit_penalty(clamped, limits).item() < 1e-10
