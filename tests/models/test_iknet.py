"""IKNet: shapes, the identity start, and learning from synthetic hands."""

from __future__ import annotations

import torch

from chord.hand import load_hand_model
from chord.models.iknet import IKNet, IKNetConfig, iknet_loss, normalise_keypoints, synthetic_hands


def test_normalised_keypoints_are_scale_free():
    hand = load_hand_model()
    batch = synthetic_hands(hand, 4, torch.Generator().manual_seed(0))
    rel, scale = normalise_keypoints(batch["joints_cam"])
    rel2, scale2 = normalise_keypoints(batch["joints_cam"] * 1.3 + torch.tensor([0.1, 0.0, 0.5]))
    torch.testing.assert_close(rel, rel2, atol=1e-5, rtol=0)
    torch.testing.assert_close(scale2, scale * 1.3)
    assert torch.allclose(rel[:, 9].norm(dim=-1), torch.ones(4))  # the middle MCP at unit distance


def test_iknet_starts_flat_and_learns_from_synthetic_hands():
    torch.manual_seed(0)
    hand = load_hand_model()
    cfg = IKNetConfig(width=128, layers=2)
    net = IKNet(cfg)
    g = torch.Generator().manual_seed(1)
    test = synthetic_hands(hand, 128, torch.Generator().manual_seed(2))
    net.eval()
    out = net(test)
    assert out.pose.shape == (128, 16, 3) and out.rotations.shape == (128, 16, 3, 3) and out.shape.shape == (128, 10)
    assert out.pose.abs().max() < 0.1  # the identity (flat hand) start
    with torch.no_grad():
        before = iknet_loss(out, test, hand, cfg)["keypoints"].item()
    opt = torch.optim.Adam(net.parameters(), lr=2e-3)
    for _ in range(40):
        batch = synthetic_hands(hand, 64, g)
        net.train()
        opt.zero_grad()
        iknet_loss(net(batch), batch, hand, cfg)["total"].backward()
        opt.step()
    net.eval()
    with torch.no_grad():
        after = iknet_loss(net(test), test, hand, cfg)["keypoints"].item()
    assert after < 0.5 * before  # measured: about 150 mm -> 40-50 mm mean keypoint error
