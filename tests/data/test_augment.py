"""Augmentations: the labels follow the image exactly."""

from __future__ import annotations

import numpy as np
import torch

from chord.data.augment import AugmentConfig, augment


def _project(points: torch.Tensor, K: torch.Tensor) -> torch.Tensor:
    p = points @ K.T
    return p[:, :2] / p[:, 2:]


def _blob_image(uv: torch.Tensor, size: int = 96) -> torch.Tensor:
    ys, xs = torch.meshgrid(torch.arange(size) + 0.5, torch.arange(size) + 0.5, indexing="ij")
    img = torch.zeros(3, size, size)
    for u, v in uv:
        img += torch.exp(-((xs - u) ** 2 + (ys - v) ** 2) / (2 * 1.5**2))
    return img.clamp(0, 1)


def test_joints_and_object_follow_the_warped_image():
    K = torch.tensor([[180.0, 0, 40.0], [0, 180.0, 55.0], [0, 0, 1]])
    joints = torch.tensor([0.0, 0.0, 0.5]) + torch.tensor([[0.0, 0.0, 0.0], [0.05, 0.02, 0.01], [-0.04, 0.05, -0.02]])
    T = torch.eye(4)
    T[:3, 3] = torch.tensor([0.03, -0.04, 0.55])
    points = torch.cat([joints, T[None, :3, 3]])
    sample = {"image": _blob_image(_project(points, K)), "K": K, "joints_cam": joints, "T_cam_obj": T,
              "category": "mug", "hand_pose": torch.zeros(16, 3)}
    cfg = AugmentConfig(brightness=0, contrast=0, saturation=0, channel_gain=0, noise=0, scale=0.1, shift=0.05,
                        rotation_deg=25)
    for seed in range(4):
        out = augment(sample, np.random.default_rng(seed), cfg)
        assert "hand_pose" not in out and out["category"] == "mug"
        new_points = torch.cat([out["joints_cam"], out["T_cam_obj"][None, :3, 3]])
        # rigid: distances between the labels are kept; the object rotation stays a rotation
        torch.testing.assert_close(torch.cdist(new_points, new_points), torch.cdist(points, points), atol=1e-5,
                                   rtol=0)
        R = out["T_cam_obj"][:3, :3]
        torch.testing.assert_close(R @ R.T, torch.eye(3), atol=1e-5, rtol=0)
        for u, v in _project(new_points, out["K"]):  # each blob's peak is where its label projects
            x, y = int(u), int(v)
            patch = out["image"][0, y - 3 : y + 4, x - 3 : x + 4]
            iy, ix = divmod(int(patch.argmax()), patch.shape[1])
            assert abs(ix - 3) <= 1 and abs(iy - 3) <= 1 and patch.max() > 0.6


def test_colour_jitter_keeps_the_range_and_the_draws_are_seeded():
    sample = {"image": torch.rand(3, 32, 32, generator=torch.Generator().manual_seed(0)),
              "K": torch.tensor([[50.0, 0, 16], [0, 50, 16], [0, 0, 1]]), "joints_cam": torch.ones(21, 3),
              "T_cam_obj": torch.eye(4)}
    a = augment(sample, np.random.default_rng(3))
    b = augment(sample, np.random.default_rng(3))
    c = augment(sample, np.random.default_rng(4))
    assert torch.equal(a["image"], b["image"]) and not torch.equal(a["image"], c["image"])
    assert a["image"].min() >= 0 and a["image"].max() <= 1


def test_the_hand_crop_centres_the_keypoints_and_its_image_follows_them():
    from chord.data.augment import hand_box, hand_crop

    K = torch.tensor([[180.0, 0, 40.0], [0, 180.0, 55.0], [0, 0, 1]])
    joints = torch.tensor([0.0, 0.0, 0.5]) + torch.tensor([[0.0, 0.0, 0.0], [0.05, 0.02, 0.01], [-0.04, 0.05, -0.02]])
    uv = _project(joints, K)
    sample = {"image": _blob_image(uv), "K": K, "joints_cam": joints, "hand_mask": torch.zeros(96, 96),
              "sample_id": "s"}
    x0, y0, side = hand_box(joints, K, expand=1.5)
    span = (uv.max(0).values - uv.min(0).values).max().item()
    assert np.isclose(side, 1.5 * span) and np.isclose(x0 + side / 2, 0.5 * (uv[:, 0].min() + uv[:, 0].max()).item())
    crop = hand_crop(sample, size=64, expand=1.5)
    assert crop["image"].shape == (3, 64, 64) and "hand_mask" not in crop and crop["sample_id"] == "s"
    uv_crop = _project(joints, crop["K"])
    torch.testing.assert_close(uv_crop, (uv - torch.tensor([x0, y0], dtype=torch.float32)) * float(64 / side), atol=1e-3, rtol=0)
    lo, hi = uv_crop.min(0).values, uv_crop.max(0).values
    torch.testing.assert_close((lo + hi) / 2, torch.tensor([32.0, 32.0]), atol=1e-3, rtol=0)  # centred
    for u, v in uv_crop:  # each blob lands where K' projects its point
        assert crop["image"][0, int(v), int(u)] > 0.5
