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


def test_surface_pose_features_against_a_ball_hand():
    import trimesh

    from chord.hand.pose_features import hand_surface, pose_feature

    ball = trimesh.creation.icosphere(subdivisions=1, radius=0.01)  # a 2 cm "hand", 42 vertices
    V = torch.tensor(ball.vertices, dtype=torch.float32)[None]
    pts, normals = hand_surface(V, torch.tensor(ball.faces))
    assert pts.shape == (1, 7, 3)  # every 6th of 42 vertices
    assert torch.allclose(normals, pts / 0.01, atol=0.02)  # outward, radial on a ball
    c0 = pts[0, 0]
    queries = torch.stack([c0 * 4.0, torch.zeros(3)])[None]  # 3 cm out along the first point's radius; the centre
    keypoints = torch.zeros(1, 21, 3)
    keypoints[0, 1] = torch.tensor([0.1, 0.0, 0.0])
    transforms = torch.eye(4).expand(1, 16, 4, 4)
    sdf = pose_feature("hand_sdf1", queries, transforms, keypoints, pts, normals, scale=0.01)
    assert sdf.shape == (1, 2, 1)
    assert sdf[0, 0, 0].item() == pytest.approx(3.0, abs=1e-4)  # 3 cm outside, in 1 cm units
    assert sdf[0, 1, 0].item() == pytest.approx(-1.0, abs=1e-4)  # the centre: 1 cm inside
    cp = pose_feature("contactpose23", queries, transforms, keypoints, pts, normals, scale=0.01)
    assert cp.shape == (1, 2, 23)
    assert cp[0, 1, 0].item() == pytest.approx(0.0) and cp[0, 1, 1].item() == pytest.approx(10.0)  # |0 - k_j|
    assert cp[0, 0, 21].item() == pytest.approx(3.0, abs=1e-4) and cp[0, 0, 22].item() == pytest.approx(3.0, abs=0.01)
    chord = pose_feature("chord48", queries, transforms, scale=0.01)
    assert torch.allclose(pose_feature("ihoi45", queries, transforms, scale=0.01), chord[..., 3:])
    with pytest.raises(ValueError, match="the hand_sdf1 pose feature needs the hand's surface"):
        pose_feature("hand_sdf1", queries, transforms)
    with pytest.raises(ValueError, match="unknown pose feature 'halo'"):
        pose_feature("halo", queries, transforms)
