"""The 2D hand estimator: shapes, crop-pixel outputs, its loss and errors, root-aligned lifting."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
import torch
from torch import nn

from chord.config import ConfigError
from chord.geometry.camera import project, scale_intrinsics
from chord.models.backbone import BackboneConfig
from chord.models.batches import PrecedingBatch
from chord.models.hand2d import (
    Hand2DConfig,
    Hand2DNet,
    Hand2DOutput,
    hand2d_errors,
    hand2d_loss,
    hand2d_targets,
    lift_root_aligned,
    project_keypoints,
)
from chord.models.heatmaps import decode_heatmaps

TINY = Hand2DConfig(backbone=BackboneConfig(width=8), input_size=64, head_channels=16, sigma=1.0)


def hand_batch(n: int = 2, size: int = 64, seed: int = 0) -> PrecedingBatch:
    """Hand-sized keypoint sets about 0.5 m in front of a camera whose ``size``^2 image they fill."""
    g = torch.Generator().manual_seed(seed)
    wrist = torch.tensor([0.0, 0.0, 0.5]) + 0.01 * torch.randn(n, 1, 3, generator=g)
    joints = wrist + 0.03 * torch.randn(n, 21, 3, generator=g).clamp(-2, 2)
    joints[:, 0] = wrist[:, 0]
    f = size * 0.5 / 0.2  # 0.2 m of width at 0.5 m fills the image
    K = torch.tensor([[f, 0.0, size / 2 + 0.3], [0.0, f, size / 2 - 0.7], [0.0, 0.0, 1.0]]).expand(n, 3, 3)
    return PrecedingBatch(image=torch.rand(n, 3, size, size, generator=g), K=K.clone(),
                          category_index=torch.zeros(n, dtype=torch.long), joints_cam=joints)


def perfect_output(batch: PrecedingBatch, config: Hand2DConfig) -> Hand2DOutput:
    """What a perfect network gives: the target heatmaps, each location map its keypoint's true relative depth."""
    h = config.heatmap_size
    maps, _, depth = hand2d_targets(batch, (h, h), config)
    joints = batch.joints_cam
    return Hand2DOutput(uv=project_keypoints(joints, batch.K), confidence=torch.ones(maps.shape[:2]),
                        rel_depth=joints[..., 2] - joints[:, :1, 2], heatmaps=maps,
                        depth_maps=depth[:, 1:, None, None].expand(-1, -1, h, h).clone())


def test_forward_shapes_and_heatmap_strides():
    net = Hand2DNet(TINY).eval()
    out = net(hand_batch(2))
    assert out.uv.shape == (2, 21, 2) and out.confidence.shape == (2, 21) and out.rel_depth.shape == (2, 21)
    assert out.heatmaps.shape == (2, 21, 16, 16) and out.depth_maps.shape == (2, 20, 16, 16)
    assert (out.rel_depth[:, 0] == 0).all()  # the wrist's depth relative to itself
    assert ((out.uv >= 0) & (out.uv <= 64)).all()
    coarse = Hand2DNet(Hand2DConfig(backbone=BackboneConfig(width=8), input_size=64, head_channels=16,
                                    heatmap_stride=16)).eval()
    assert coarse(hand_batch(1)).heatmaps.shape == (1, 21, 4, 4)
    assert Hand2DConfig().heatmap_size == 32  # the default: 1/4 of 128
    with pytest.raises(ConfigError, match="multiple of 32"):
        Hand2DConfig(input_size=100)


class _Fixed(nn.Module):
    """A head that outputs given maps (B,41,1,h,w), whatever the features."""

    def __init__(self, maps: torch.Tensor):
        super().__init__()
        self.maps = maps

    def forward(self, features):
        return self.maps


def test_forward_reads_keypoints_in_crop_pixels_and_depths_at_them():
    # an image of 128 px read by 32x32 heatmaps: the decoded keypoints come back in the image's pixels,
    # where chord.geometry.camera.project puts them, and the location maps are read there
    config = Hand2DConfig(backbone=BackboneConfig(width=8), head_channels=16)
    batch = hand_batch(2, size=128)
    maps, _, depth = hand2d_targets(batch, (32, 32), config)
    x = torch.linspace(-1, 1, 32)
    ramp = depth[:, 1:, None, None] + 0.5 * (x[None, :] + x[:, None])  # a depth map that varies over the map
    net = Hand2DNet(config).eval()
    net.head = _Fixed(torch.cat([maps, ramp], dim=1)[:, :, None])
    out = net(batch)
    truth = np.stack([project(j.numpy(), k.numpy()) for j, k in zip(batch.joints_cam, batch.K, strict=True)])
    assert np.abs(out.uv.numpy() - truth).max() < 0.01  # exact Gaussians decode exactly (float precision)
    # the heatmap pixels are the image's scaled by 1/4 with no half-pixel shift: scale_intrinsics(K, 1/4)
    K_heat = scale_intrinsics(batch.K[0].numpy(), 0.25)
    decoded, _ = decode_heatmaps(maps)
    assert np.abs(decoded[0].numpy() - project(batch.joints_cam[0].numpy(), K_heat)).max() < 0.005
    # the ramp's value at the keypoint's heatmap position, in metres
    read = depth[:, 1:] - 1 + (decoded[:, 1:].sum(-1) - 1) / 31  # pixel centre j + 0.5 holds x[j]
    torch.testing.assert_close(out.rel_depth[:, 1:], read * config.depth_scale, atol=1e-5, rtol=0)


def test_loss_is_zero_for_a_perfect_prediction_and_grows_with_each_error():
    batch = hand_batch(3)
    perfect = perfect_output(batch, TINY)
    terms = hand2d_loss(perfect, batch, TINY)
    assert set(terms) == {"total", "heatmap", "depth"}
    assert terms["total"].item() < 1e-10
    # all-zero heatmaps score about 1 (the Gaussians' energy is pi sigma^2 on the continuous plane)
    zeros = replace(perfect, heatmaps=torch.zeros_like(perfect.heatmaps))
    assert hand2d_loss(zeros, batch, TINY)["heatmap"].item() == pytest.approx(1.0, abs=0.05)
    # every location map 1 cm too deep: 0.1 in units of depth_scale = 0.1 m
    deeper = replace(perfect, depth_maps=perfect.depth_maps + 0.1)
    assert hand2d_loss(deeper, batch, TINY)["depth"].item() == pytest.approx(0.1, abs=1e-5)
    weighted = hand2d_loss(deeper, batch, replace(TINY, w_depth=3.0))
    assert weighted["total"].item() == pytest.approx(0.3, abs=1e-4)
    shifted = replace(perfect, heatmaps=perfect.heatmaps.roll(1, dims=-1))
    assert hand2d_loss(shifted, batch, TINY)["heatmap"].item() > 0.3


def test_keypoints_outside_the_crop_do_not_count():
    batch = hand_batch(1)
    perfect = perfect_output(batch, TINY)
    joints = batch.joints_cam.clone()
    joints[0, 7, 0] += 1.0  # far outside the crop
    moved = replace(batch, joints_cam=joints)
    maps, visible, _ = hand2d_targets(moved, (16, 16), TINY)
    assert visible[0, 7].item() == 0 and maps[0, 7].abs().sum().item() == 0 and visible.sum().item() == 20
    wrong = perfect.heatmaps.clone()
    wrong[0, 7] = 5.0  # whatever the network says about it
    out = replace(perfect, heatmaps=wrong, depth_maps=perfect.depth_maps.clone())
    out.depth_maps[0, 6] = 9.0
    assert hand2d_loss(out, moved, TINY)["heatmap"].item() < 1e-10
    assert hand2d_loss(out, moved, TINY)["depth"].item() < 1e-6


def test_lift_root_aligned_inverts_an_exact_projection():
    batch = hand_batch(4, size=128, seed=3)
    joints, K = batch.joints_cam.double(), batch.K.double()
    uv = torch.from_numpy(np.stack([project(j.numpy(), k.numpy()) for j, k in zip(joints, K, strict=True)]))
    lifted = lift_root_aligned(uv, joints[..., 2] - joints[:, :1, 2], joints[:, 0, 2], K)
    torch.testing.assert_close(lifted, joints, atol=1e-12, rtol=0)
    # a wrong wrist depth moves every keypoint along its ray: the lifting uses what it is given
    far = lift_root_aligned(uv, joints[..., 2] - joints[:, :1, 2], joints[:, 0, 2] + 0.1, K)
    torch.testing.assert_close(far[..., 2], joints[..., 2] + 0.1)


def test_errors_are_zero_for_a_perfect_estimate_and_measure_pixels_and_millimetres():
    batch = hand_batch(2)
    perfect = perfect_output(batch, TINY)
    errors = hand2d_errors(perfect, batch)
    assert errors["uv_px"].shape == (2,) and errors["uv_px"].abs().max().item() < 1e-4
    assert errors["mpjpe_rr_mm"].abs().max().item() < 1e-3
    off = replace(perfect, uv=perfect.uv + torch.tensor([3.0, 4.0]))
    torch.testing.assert_close(hand2d_errors(off, batch)["uv_px"], torch.full((2,), 5.0))
    deeper = replace(perfect, rel_depth=perfect.rel_depth + 0.01)
    deeper.rel_depth[:, 0] = 0.0
    rr = hand2d_errors(deeper, batch)["mpjpe_rr_mm"]  # 20 of 21 keypoints 1 cm deeper along their rays
    assert ((rr > 10.0 * 20 / 21) & (rr < 10.5 * 20 / 21)).all()
