"""IKNet: the analytic start, learning from synthetic hands, both IKs behind one call, loading."""

from __future__ import annotations

import pytest
import torch

from chord.hand import load_hand_model
from chord.models.iknet import (
    HandPoseConfig,
    IKNet,
    IKNetConfig,
    check_hand,
    iknet_loss,
    keypoints_to_hand,
    normalise_keypoints,
    synthetic_hands,
)


def test_normalised_keypoints_are_scale_free():
    hand = load_hand_model()
    batch = synthetic_hands(hand, 4, torch.Generator().manual_seed(0))
    rel, scale = normalise_keypoints(batch.joints_cam)
    rel2, scale2 = normalise_keypoints(batch.joints_cam * 1.3 + torch.tensor([0.1, 0.0, 0.5]))
    torch.testing.assert_close(rel, rel2, atol=1e-5, rtol=0)
    torch.testing.assert_close(scale2, scale * 1.3)
    assert torch.allclose(rel[:, 9].norm(dim=-1), torch.ones(4))  # the middle MCP at unit distance


def test_iknet_starts_at_the_analytic_ik_and_learns_from_synthetic_hands():
    torch.manual_seed(0)
    hand = load_hand_model()
    cfg = IKNetConfig(width=128, layers=2)
    net = IKNet(cfg, hand)
    test = synthetic_hands(hand, 128, torch.Generator().manual_seed(2))
    net.eval()
    with torch.no_grad():
        out = net(test)
        before = iknet_loss(out, test, hand, cfg)
    assert out.pose.shape == (128, 16, 3) and out.rotations.shape == (128, 16, 3, 3) and out.shape.shape == (128, 10)
    assert out.angles.shape == (128, 15, 3)
    # the start is the closed-form IK (palm Kabsch + bone alignment): a few mm, not a flat hand's ~100 mm
    assert 0.002 < before["keypoints"].item() < 0.012
    # rotation matrices are proper, finger angles within the limits
    eye = torch.eye(3).expand(128, 16, 3, 3)
    torch.testing.assert_close(out.rotations @ out.rotations.transpose(-1, -2), eye, atol=1e-4, rtol=0)
    assert (out.angles >= net.lower[1:] - 1e-6).all() and (out.angles <= net.upper[1:] + 1e-6).all()
    opt = torch.optim.Adam(net.parameters(), lr=1e-3)
    g = torch.Generator().manual_seed(1)
    for _ in range(60):
        batch = synthetic_hands(hand, 128, g)
        net.train()
        opt.zero_grad()
        iknet_loss(net(batch), batch, hand, cfg)["total"].backward()
        opt.step()
    with torch.no_grad():  # batch statistics: the running ones lag this early in training
        after = iknet_loss(net(test), test, hand, cfg)["keypoints"].item()
    assert after < 0.8 * before["keypoints"].item()  # measured: 6.2 -> 3.9 mm


def test_keypoints_to_hand_runs_either_ik_in_the_camera_frame():
    hand = load_hand_model()
    batch = synthetic_hands(hand, 6, torch.Generator().manual_seed(4))
    joints = batch.joints_cam.double() + torch.tensor([0.05, -0.02, 0.6], dtype=torch.float64)
    optim = keypoints_to_hand(joints, hand, HandPoseConfig(ik="optim", iterations=30))
    assert optim.residual.max().item() < 1e-3 and optim.iterations > 0
    net = IKNet(IKNetConfig(width=32, layers=1), hand).eval()
    fit = keypoints_to_hand(joints, hand, HandPoseConfig(ik="iknet"), net)
    assert fit.iterations == 0 and fit.pose.dtype == torch.float64 and fit.transl.shape == (6, 3)
    posed = hand(fit.pose, fit.shape, fit.transl).joints
    torch.testing.assert_close(posed[:, 0], joints[:, 0], atol=1e-5, rtol=0)  # the wrist lands on the target's
    err = (posed - joints).norm(dim=-1).mean(1)
    torch.testing.assert_close(err, fit.residual, atol=1e-5, rtol=0)
    assert err.mean().item() < 0.015  # the untrained net is the analytic IK: mm, not cm
    with pytest.raises(ValueError, match="hand_pose.ik=iknet needs an IKNet"):
        keypoints_to_hand(joints, hand, HandPoseConfig(ik="iknet"))


def test_an_iknet_of_another_hand_model_is_refused():
    hand = load_hand_model()
    net = IKNet(IKNetConfig(width=32, layers=1), hand)
    check_hand(net, hand)
    net.rest_keypoints[8, 0] += 0.004
    with pytest.raises(ValueError, match=r"trained for another hand model \(rest keypoints 4.0 mm apart\)"):
        check_hand(net, hand)
