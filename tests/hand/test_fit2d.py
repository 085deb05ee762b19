import pytest
import torch

from chord.hand import joint_limits, limit_penalty, load_hand_model, sample_plausible_poses
from chord.hand.fit2d import backproject_keypoints, fit_image_keypoints, wrist_depth_from_bones
from chord.hand.joints import OPENPOSE_PARENTS

K = torch.tensor([[600.0, 0, 320], [0, 600, 240], [0, 0, 1]], dtype=torch.float64)
EXACT = dict(pixel_sigma=0.05, depth_sigma=1e-4)  # exact input: trust the data far more than the priors


@pytest.fixture(scope="module")
def hand():
    return load_hand_model()


def _views(hand, n, seed, noise=False):
    """Random hands within the limits, random shape, wrist 0.3-0.7 m away in view: keypoints (n,21,3),
    their pixels (n,21,2) and relative depths (n,21), with 2 px / 5 mm Gaussian noise if ``noise``."""
    g = torch.Generator().manual_seed(seed)
    pose = sample_plausible_poses(n, joint_limits(hand), generator=g)
    shape = torch.randn(n, 10, generator=g).clamp(-2, 2)
    with torch.no_grad():
        kp = hand.keypoints(pose, shape, torch.zeros(n, 3)).double()
    depth = 0.3 + 0.4 * torch.rand(n, generator=g, dtype=torch.float64)
    lateral = (torch.rand(n, 2, generator=g, dtype=torch.float64) - 0.5) * 0.3 * depth[:, None]
    kp = kp - kp[:, :1] + torch.cat([lateral, depth[:, None]], 1)[:, None]
    p = kp @ K.T
    uv, dz = p[..., :2] / p[..., 2:], kp[..., 2] - kp[:, :1, 2]
    if noise:
        uv = uv + 2.0 * torch.randn(uv.shape, generator=g, dtype=torch.float64)
        dz[:, 1:] += 0.005 * torch.randn(n, 20, generator=g, dtype=torch.float64)
    return kp, uv, dz


def _errors(res, kp):
    """Mean keypoint error (mm), root-relative keypoint error (mm), relative wrist-depth error (%)."""
    err = (res.keypoints - kp).norm(dim=-1).mean(1) * 1000
    rel = ((res.keypoints - res.keypoints[:, :1]) - (kp - kp[:, :1])).norm(dim=-1).mean(1) * 1000
    z = (res.wrist_depth / kp[:, 0, 2] - 1).abs() * 100
    return err, rel, z


def test_backprojection_inverts_the_projection(hand):
    kp, uv, dz = _views(hand, 3, seed=0)
    torch.testing.assert_close(backproject_keypoints(K, uv, dz, kp[:, 0, 2]), kp)


def test_wrist_depth_from_the_true_bone_lengths_is_exact_and_ignores_unconfident_keypoints(hand):
    kp, uv, dz = _views(hand, 4, seed=1)
    bones = (kp[:, 1:] - kp[:, list(OPENPOSE_PARENTS[1:])]).norm(dim=-1)  # (B,20), this hand's shape
    torch.testing.assert_close(wrist_depth_from_bones(K, uv, dz, bones), kp[:, 0, 2])
    bad = dz.clone()
    bad[:, 8] += 0.05  # the index tip 5 cm off, at confidence 0
    conf = torch.ones_like(dz)
    conf[:, 8] = 0
    assert ((wrist_depth_from_bones(K, uv, bad, bones) / kp[:, 0, 2] - 1).abs() > 1e-3).any()
    torch.testing.assert_close(wrist_depth_from_bones(K, uv, bad, bones, conf), kp[:, 0, 2])


def test_camera_protocol_recovers_the_hand_and_its_depth_from_exact_input(hand):
    kp, uv, dz = _views(hand, 4, seed=2)
    res = fit_image_keypoints(hand, K, uv, dz, **EXACT)
    err, _, z = _errors(res, kp)
    # the mean-shape bone lengths alone leave the depth off by the hand's scale; the image fit removes it
    assert ((res.initial_wrist_depth / kp[:, 0, 2] - 1).abs() > 0.01).any()
    assert err.max() < 1.0 and z.max() < 1.0
    assert res.reprojection_px.max() < 0.05 and res.depth_error.max() < 1e-4
    assert limit_penalty(res.full_pose, joint_limits(hand)).max() < 1e-8
    # the returned parameters reproduce the keypoints through the model's forward
    torch.testing.assert_close(hand(res.pose, res.shape, res.transl).joints, res.keypoints, atol=1e-6, rtol=0)


def test_root_aligned_protocol_recovers_the_hand_from_exact_input(hand):
    kp, uv, dz = _views(hand, 4, seed=3)
    res = fit_image_keypoints(hand, K, uv, dz, protocol="root-aligned", wrist=kp[:, 0], **EXACT)
    err, _, z = _errors(res, kp)
    assert err.max() < 1.0 and z.max() < 1.0


def test_noisy_input_gives_bounded_errors(hand):
    # 2 px and 5 mm Gaussian noise; measured (seed 4, 8 hands): root-aligned mean 3.4 mm (max 4.4);
    # camera: root-relative 5.3 mm mean, wrist depth 3.9 % mean (max 8.8 %)
    kp, uv, dz = _views(hand, 8, seed=4, noise=True)
    err, _, _ = _errors(fit_image_keypoints(hand, K, uv, dz, protocol="root-aligned", wrist=kp[:, 0]), kp)
    assert err.mean() < 4.0 and err.max() < 5.0
    _, rel, z = _errors(fit_image_keypoints(hand, K, uv, dz), kp)
    assert rel.mean() < 7.0 and z.mean() < 6.0 and z.max() < 10.0


def test_a_wrist_depth_prior_holds_the_camera_protocol_depth(hand):
    # noisy input (2 px, 5 mm): without a prior the depth comes from the mean hand's bone lengths; a prior
    # at the true depth within 1 % keeps it there, one 10 % too far pulls it most of the way there
    kp, uv, dz = _views(hand, 4, seed=6, noise=True)
    true = kp[:, 0, 2]
    held = fit_image_keypoints(hand, K, uv, dz, wrist_depth_prior=true, wrist_depth_sigma=0.01)
    assert ((held.wrist_depth / true - 1).abs() < 0.02).all()
    assert torch.equal(held.initial_wrist_depth, true)
    far = fit_image_keypoints(hand, K, uv, dz, wrist_depth_prior=1.1 * true, wrist_depth_sigma=0.01)
    assert ((far.wrist_depth / true - 1) > 0.07).all()


def test_bad_input_is_refused(hand):
    kp, uv, dz = _views(hand, 2, seed=5)
    cases = [
        (dict(uv=uv[:, :20]), r"uv must be \(B,21,2\)"),
        (dict(rel_depth=dz[:1]), r"rel_depth must be \(2,21\)"),
        (dict(K=K[:2]), r"K must be \(3,3\)"),
        (dict(uv=torch.where(torch.arange(21)[:, None] == 3, float("nan"), uv)), "uv contains NaN"),
        (dict(K=-K), "positive focal lengths"),
        (dict(protocol="root-aligned"), "needs the wrist position"),
        (dict(wrist=kp[:, 0]), "camera protocol takes none"),
        (dict(protocol="metric"), "unknown protocol"),
        (dict(protocol="root-aligned", wrist=kp[:, 0] * torch.tensor([1.0, 1, -1])), "depth > 0"),
        (dict(protocol="root-aligned", wrist=kp[:, 0], rel_depth=dz - 1.0), "behind the camera"),
        (dict(confidence=-torch.ones(2, 21)), "non-negative"),
        (dict(pixel_sigma=0.0), "must be positive"),
        (dict(protocol="root-aligned", wrist=kp[:, 0], wrist_depth_prior=kp[:, 0, 2]), "belongs to the camera"),
        (dict(wrist_depth_prior=-kp[:, 0, 2]), "positive depths"),
    ]
    for change, message in cases:
        args = dict(K=K, uv=uv, rel_depth=dz) | change
        with pytest.raises(ValueError, match=message):
            fit_image_keypoints(hand, args.pop("K"), args.pop("uv"), args.pop("rel_depth"), **args)
