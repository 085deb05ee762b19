"""The preceding model: encoder, soft-argmax, lifting, the symmetry-aware rotation loss, a tiny overfit."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from chord.geometry.rotations import axis_angle_to_matrix, random_rotations
from chord.models.backbone import BackboneConfig, ResNetBackbone
from chord.models.batches import PrecedingBatch
from chord.models.integral import VolumetricHead, heatmap_divergence, integrate, soft_argmax_3d
from chord.models.preceding import (
    PrecedingConfig,
    PrecedingModel,
    lift,
    normalise,
    preceding_loss,
    rotation_loss,
)
from chord.objects.categories import category_names


def test_backbone_stages_and_torchvision_equivalence():
    net = ResNetBackbone(BackboneConfig(depth=18, width=16))
    feats = net(torch.zeros(2, 3, 64, 96))
    assert [tuple(f.shape) for f in feats] == [(2, 16, 16, 24), (2, 32, 8, 12), (2, 64, 4, 6), (2, 128, 2, 3)]
    assert net.channels == [16, 32, 64, 128]
    from torchvision.models import resnet34

    full = ResNetBackbone(BackboneConfig(depth=34, width=64))
    tv = resnet34()
    assert sum(p.numel() for p in full.parameters()) == sum(p.numel() for p in tv.parameters()) - 512 * 1000 - 1000
    assert ResNetBackbone(BackboneConfig(depth=50, width=16)).channels[-1] == 16 * 8 * 4


def test_backbone_loads_a_local_torchvision_checkpoint(tmp_path):
    from torchvision.models import resnet18

    tv = resnet18()
    torch.save(tv.state_dict(), tmp_path / "r18.pth")
    net = ResNetBackbone(BackboneConfig(depth=18, width=64, weights=str(tmp_path / "r18.pth")))
    assert torch.equal(net.stages[3][1].conv2.weight, tv.layer4[1].conv2.weight)
    with pytest.raises(ValueError, match="needs backbone.width=64"):
        ResNetBackbone(BackboneConfig(depth=18, width=32, weights=str(tmp_path / "r18.pth")))
    (tmp_path / "bad.pth").write_bytes(b"nope")
    with pytest.raises(ValueError, match="bad.pth: not a readable torchvision checkpoint"):
        ResNetBackbone(BackboneConfig(depth=18, width=64, weights=str(tmp_path / "bad.pth")))


def test_soft_argmax_recovers_a_synthetic_peak():
    D, H, W = 8, 16, 12
    heat = torch.full((1, 2, D, H, W), -30.0)
    heat[0, 0, 5, 3, 7] = 30.0  # a sharp peak at (x=7, y=3, z=5)
    z, y, x = torch.meshgrid(torch.arange(D), torch.arange(H), torch.arange(W), indexing="ij")
    heat[0, 1] = -((x - 4.0) ** 2 + (y - 10.0) ** 2 + (z - 2.0) ** 2) / 2.0  # a Gaussian blob at voxel centres (4,10,2)
    out = soft_argmax_3d(heat)
    torch.testing.assert_close(out[0, 0], torch.tensor([7.5 / W, 3.5 / H, 5.5 / D]), atol=1e-5, rtol=0)
    torch.testing.assert_close(out[0, 1], torch.tensor([4.5 / W, 10.5 / H, 2.5 / D]), atol=2e-3, rtol=0)


def test_heatmap_divergence_is_zero_at_the_target_gaussian_and_grows_away_from_it():
    D, H, W = 8, 16, 12
    z, y, x = torch.meshgrid(torch.arange(D), torch.arange(H), torch.arange(W), indexing="ij")
    target = torch.tensor([[[4.5 / W, 10.5 / H, 2.5 / D]]])
    at = (-((x - 4.0) ** 2 + (y - 10.0) ** 2 + (z - 2.0) ** 2) / 2.0)[None, None]  # the sigma=1 Gaussian there
    off = (-((x - 8.0) ** 2 + (y - 3.0) ** 2 + (z - 6.0) ** 2) / 2.0)[None, None]
    _, p_xy, p_z = integrate(at)
    assert p_xy.shape == (1, 1, H, W) and p_z.shape == (1, 1, D)
    torch.testing.assert_close(p_xy.sum((-1, -2)), torch.ones(1, 1))
    assert heatmap_divergence(p_xy, p_z, target).item() < 1e-6
    uniform = integrate(torch.zeros(1, 1, D, H, W))
    far = integrate(off)
    d_uniform = heatmap_divergence(uniform[1], uniform[2], target).item()
    d_far = heatmap_divergence(far[1], far[2], target).item()
    assert 0.3 < d_uniform < d_far <= 2 * np.log(2) + 1e-6  # JS is bounded by log 2 per marginal


def test_cross_entropy_heatmap_loss_is_the_targets_entropy_at_the_target_and_keeps_a_gradient_on_flat_maps():
    D, H, W = 8, 16, 12
    target = torch.tensor([[[4.5 / W, 10.5 / H, 2.5 / D]]])
    z, y, x = torch.meshgrid(torch.arange(D), torch.arange(H), torch.arange(W), indexing="ij")
    _, p_xy, p_z = integrate((-((x - 4.0) ** 2 + (y - 10.0) ** 2 + (z - 2.0) ** 2) / 2.0)[None, None])
    q_xy, q_z = p_xy.flatten(), p_z.flatten()  # the sigma=1 Gaussians at the target are the targets
    entropy = -(q_xy * q_xy.log()).sum() - (q_z * q_z.log()).sum()
    ce = heatmap_divergence(p_xy, p_z, target, kind="ce")
    torch.testing.assert_close(ce, entropy[None], atol=1e-5, rtol=0)  # both marginals, mean over the one point
    # on a flat map JS's logit gradient scales with p (vanishing as the bins grow); CE's is p - q
    logits = torch.zeros(1, 1, D, H, W, requires_grad=True)
    grads = {}
    for kind in ("js", "ce"):
        _, p_xy, p_z = integrate(logits)
        (g,) = torch.autograd.grad(heatmap_divergence(p_xy, p_z, target, kind=kind).sum(), logits)
        grads[kind] = g.abs().max().item()
    assert grads["ce"] > 10 * grads["js"]  # measured: 15x on these 768 bins; the gap grows with the bins
    with pytest.raises(ValueError, match="'js' or 'ce'"):
        heatmap_divergence(p_xy, p_z, target, kind="kl")


def test_heatmap_scale_multiplies_the_logits_before_the_soft_argmax():
    torch.manual_seed(0)
    cfg = PrecedingConfig(backbone=BackboneConfig(depth=18, width=8), input_size=64, head_channels=16, depth_bins=4)
    plain, sharp = PrecedingModel(cfg).eval(), PrecedingModel(PrecedingConfig(**{**cfg.__dict__, "heatmap_scale": 5.0}))
    sharp.load_state_dict(plain.state_dict())
    sharp.eval()
    batch = PrecedingBatch(image=torch.rand(2, 3, 64, 64), category_index=torch.tensor([0, 3]),
                           K=torch.tensor([[200.0, 0, 32], [0, 200, 32], [0, 0, 1]]).expand(2, 3, 3))
    with torch.no_grad():
        logits = plain.volumes(plain.backbone.encode_image(batch.image, 64))
        torch.testing.assert_close(sharp(batch).uvz, integrate(5.0 * logits)[0])
        torch.testing.assert_close(plain(batch).uvz, integrate(logits)[0])


def test_pyramid_head_adds_the_finer_stages():
    head = VolumetricHead(64, points=3, depth_bins=4, channels=8, skip_channels=(32, 16, 8)).eval()  # BN: fixed statistics
    stages = [torch.randn(2, 8, 32, 32), torch.randn(2, 16, 16, 16), torch.randn(2, 32, 8, 8), torch.randn(2, 64, 4, 4)]
    out = head(stages)
    assert out.shape == (2, 3, 4, 32, 32)
    changed = [s.clone() for s in stages]
    changed[0][:, :, :8, :8] += 5.0  # only the stride-4 stage, top-left corner
    diff = (head(changed) - out).abs().sum((0, 1, 2))
    assert diff[:8, :8].min() > 0 and diff[16:, 16:].max() == 0  # a local effect through the skip


def test_lift_and_normalise_are_inverse():
    K = torch.tensor([[[300.0, 0, 60], [0, 310, 70], [0, 0, 1]]])
    pts = torch.tensor([[[0.02, -0.01, 0.5], [0.05, 0.03, 0.62]]])
    root = torch.tensor([0.55])
    uvz = normalise(pts, root, K, (128, 128), 0.5)
    torch.testing.assert_close(lift(uvz, root, K, (128, 128), 0.5), pts)
    # a point at the principal point and the root depth sits at the middle of the depth bins
    mid = normalise(torch.tensor([[[0.0, 0.0, 0.55]]]), root, K, (128, 128), 0.5)
    torch.testing.assert_close(mid[0, 0], torch.tensor([60 / 128, 70 / 128, 0.5]))


def test_rotation_loss_is_zero_at_every_symmetric_equivalent():
    names = category_names()
    R = random_rotations(1, torch.Generator().manual_seed(0))[0]

    def loss(R_pred, category):
        axes = torch.stack([R_pred[:, 1], R_pred[:, 0]])[None]  # (y, x) columns
        return rotation_loss(axes, R[None], torch.tensor([names.index(category)]))[0].item()

    flip = torch.diag(torch.tensor([-1.0, 1.0, -1.0]))  # 180 deg about y: in the box's group
    spin = axis_angle_to_matrix(torch.tensor([0.0, 1.1, 0.0]))  # any angle about y
    assert loss(R, "mug") == pytest.approx(0.0, abs=1e-6)
    assert loss(R @ flip, "box") == pytest.approx(0.0, abs=1e-6)
    assert loss(R @ spin, "bottle") == pytest.approx(0.0, abs=1e-6)
    assert loss(R @ spin, "mug") > 0.5  # the mug is not symmetric
    assert loss(R @ flip, "mug") > 1.0


@pytest.mark.slow
def test_model_outputs_and_a_tiny_overfit_on_four_samples():
    torch.manual_seed(0)
    cfg = PrecedingConfig(backbone=BackboneConfig(depth=18, width=8), input_size=64, head_channels=16, depth_bins=8)
    model = PrecedingModel(cfg)
    g = torch.Generator().manual_seed(1)
    B = 4
    K = torch.tensor([[250.0, 0, 64], [0, 250, 64], [0, 0, 1]]).expand(B, 3, 3).clone()
    joints = torch.tensor([0.0, 0.0, 0.5]) + 0.04 * torch.randn(B, 21, 3, generator=g)
    T = torch.eye(4).repeat(B, 1, 1)
    T[:, :3, :3] = random_rotations(B, g)
    T[:, :3, 3] = joints[:, 0] + torch.tensor([0.05, 0.0, 0.02])
    batch = PrecedingBatch(image=torch.rand(B, 3, 128, 128, generator=g), K=K, joints_cam=joints, T_cam_obj=T,
                           category_index=torch.tensor([0, 1, 2, 3]))
    out = model(batch)
    assert out.uvz.shape == (B, 22, 3) and out.joints_cam.shape == (B, 21, 3) and out.obj_centre_cam.shape == (B, 3)
    R = out.R_cam_obj
    torch.testing.assert_close(R.transpose(1, 2) @ R, torch.eye(3).expand(B, 3, 3), atol=1e-5, rtol=0)
    assert torch.allclose(torch.linalg.det(R), torch.ones(B), atol=1e-5)
    opt = torch.optim.Adam(model.parameters(), lr=3e-3)
    first = preceding_loss(model(batch), batch, cfg)
    for _ in range(60):
        opt.zero_grad()
        preceding_loss(model(batch), batch, cfg)["total"].backward()
        opt.step()
    last = preceding_loss(model(batch), batch, cfg)
    assert set(last) == {"uv", "depth", "root", "rotation", "heatmap", "total"}
    assert last["uv"].item() < first["uv"].item()
    assert last["total"].item() < 0.3 * first["total"].item()
    assert np.isfinite(last["total"].item())
