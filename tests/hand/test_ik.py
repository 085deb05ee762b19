import pytest
import torch

from chord.geometry import random_rotations
from chord.hand import joint_limits, limit_penalty, load_hand_model, sample_plausible_poses
from chord.hand.ik import fit_keypoints, kabsch


@pytest.fixture(scope="module")
def hand():
    return load_hand_model()


def _targets(hand, n, seed):
    g = torch.Generator().manual_seed(seed)
    limits = joint_limits(hand)
    pose = sample_plausible_poses(n, limits, generator=g)
    shape = (torch.randn(n, 10, generator=g)).clamp(-2, 2)
    transl = torch.randn(n, 3, generator=g) * 0.1 + torch.tensor([0.0, 0.0, 0.6])
    with torch.no_grad():
        return hand.keypoints(pose, shape, transl), limits


def test_ik_recovers_keypoints_within_limits(hand):
    kp, limits = _targets(hand, 12, seed=5)
    res = fit_keypoints(hand, kp)
    assert res.pose.shape == (12, 16, 3) and res.shape.shape == (12, 10) and res.transl.shape == (12, 3)
    assert res.residual.shape == (12,)
    assert res.residual.mean() < 1e-4  # 0.1 mm
    # the returned parameters reproduce the keypoints through the model's forward
    fitted = hand(res.pose, res.shape, res.transl).joints
    err = (fitted - kp).norm(dim=-1).mean(1)
    torch.testing.assert_close(err, res.residual, atol=1e-6, rtol=0)
    assert limit_penalty(res.full_pose, limits).max() < 1e-8


def test_ik_without_shape_keeps_mean_shape(hand):
    kp, _ = _targets(hand, 4, seed=6)
    res = fit_keypoints(hand, kp, fit_shape=False, iterations=10)
    assert (res.shape == 0).all()
    assert res.residual.mean() < 0.01


def test_ik_rejects_bad_input(hand):
    with pytest.raises(ValueError, match=r"\(B,21,3\)"):
        fit_keypoints(hand, torch.zeros(2, 16, 3))
    bad = torch.zeros(1, 21, 3)
    bad[0, 3, 1] = float("nan")
    with pytest.raises(ValueError, match="NaN"):
        fit_keypoints(hand, bad)


def test_kabsch_recovers_a_rigid_motion():
    g = torch.Generator().manual_seed(0)
    R = random_rotations(3, generator=g, dtype=torch.float64)
    t = torch.randn(3, 3, generator=g, dtype=torch.float64)
    src = torch.randn(3, 6, 3, generator=g, dtype=torch.float64)
    R_est, t_est = kabsch(src, src @ R.transpose(1, 2) + t[:, None])
    torch.testing.assert_close(R_est, R)
    torch.testing.assert_close(t_est, t)


def test_ik_on_mano_with_pca(mano_fixture):
    path, _ = mano_fixture
    hand = load_hand_model("mano", path=path, use_pca=True, num_pca_comps=45, flat_hand_mean=False)
    g = torch.Generator().manual_seed(2)
    pose = torch.cat([torch.randn(3, 3, generator=g) * 0.5, torch.randn(3, 45, generator=g) * 0.05], 1)
    with torch.no_grad():
        kp = hand.keypoints(pose, torch.zeros(3, 10))
    res = fit_keypoints(hand, kp, limit_weight=0.0, angle_prior=0.0)
    assert res.pose.shape == (3, 48)
    assert res.residual.mean() < 5e-4
