"""Moving hand parameters between frames keeps the hand."""

from __future__ import annotations

import torch

from chord.geometry import random_rotations
from chord.geometry.transforms import make_transform, transform_points
from chord.hand import joint_limits, load_hand_model, sample_plausible_poses
from chord.hand.transform import transform_hand_params


def test_transformed_parameters_give_the_transformed_hand():
    hand = load_hand_model()
    g = torch.Generator().manual_seed(0)
    B = 3
    pose = sample_plausible_poses(B, joint_limits(hand), generator=g).double()
    shape = torch.randn(B, 10, generator=g, dtype=torch.float64)
    transl = torch.randn(B, 3, generator=g, dtype=torch.float64) * 0.1
    hand = hand.double()
    out = hand.articulate(pose, shape, transl)
    T = make_transform(random_rotations(B, g, torch.float64), torch.randn(B, 3, generator=g, dtype=torch.float64))
    wrist_rest = hand.rest_joints(shape)[:, 0]
    root, tr = transform_hand_params(T, pose[:, 0], transl, wrist_rest)
    new_pose = pose.clone()
    new_pose[:, 0] = root
    moved = hand.articulate(new_pose, shape, tr)
    assert torch.allclose(moved.vertices, transform_points(T, out.vertices), atol=1e-9)
    # without the model: the wrist rest position from the posed wrist joint
    root2, tr2 = transform_hand_params(T, pose[:, 0], transl, out.joints[:, 0] - transl)
    assert torch.allclose(tr2, tr, atol=1e-9) and torch.allclose(root2, root, atol=1e-9)
