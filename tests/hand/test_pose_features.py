import pytest
import torch

from chord.hand import joint_limits, load_hand_model, sample_plausible_poses
from chord.hand.pose_features import points_in_joint_frames


def test_points_in_joint_frames_matches_per_joint_inverse():
    hand = load_hand_model()
    g = torch.Generator().manual_seed(0)
    pose = sample_plausible_poses(2, joint_limits(hand), generator=g)
    out = hand(pose, torch.randn(2, 10, generator=g), torch.randn(2, 3, generator=g))
    pts = torch.randn(2, 50, 3, generator=g) * 0.1
    feat = points_in_joint_frames(pts, out.transforms)
    assert feat.shape == (2, 50, 48)
    for b in range(2):
        for k in range(16):
            T_inv = torch.linalg.inv(out.transforms[b, k].double())
            local = (torch.cat([pts[b].double(), torch.ones(50, 1, dtype=torch.float64)], 1) @ T_inv.T)[:, :3]
            torch.testing.assert_close(feat[b, :, 3 * k : 3 * k + 3].double(), local, atol=1e-5, rtol=0)
    # a joint's own position is the origin of its frame
    joints_mano = out.transforms[:, :, :3, 3]
    f = points_in_joint_frames(joints_mano, out.transforms)
    for k in range(16):
        torch.testing.assert_close(f[:, k, 3 * k : 3 * k + 3], torch.zeros(2, 3), atol=1e-6, rtol=0)


def test_points_in_joint_frames_bad_shapes():
    with pytest.raises(ValueError, match=r"points must be \(B,N,3\)"):
        points_in_joint_frames(torch.zeros(2, 5), torch.eye(4).expand(2, 16, 4, 4))
    with pytest.raises(ValueError, match="transforms must be"):
        points_in_joint_frames(torch.zeros(2, 5, 3), torch.eye(4).expand(3, 16, 4, 4))
