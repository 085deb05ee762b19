"""G_N: shapes, the depth encoding, decoding of the mask, a tiny overfit, the local-only perceptual loss."""

from __future__ import annotations

from dataclasses import replace

import pytest
import torch

from chord.models.batches import GNBatch
from chord.models.gn import GNConfig, NormalDepthNet, PerceptualLoss, encode_depth, gn_loss, gn_targets


def _batch(B: int = 2, H: int = 32) -> GNBatch:
    g = torch.Generator().manual_seed(0)
    obj_depth = torch.zeros(B, H, H)
    obj_depth[:, 8:20, 10:24] = 0.42
    obj_normal = torch.zeros(B, 3, H, H)
    obj_normal[:, 2, 8:20, 10:24] = -1.0
    return GNBatch(image=torch.rand(B, 3, H, H, generator=g), hand_depth=torch.rand(B, H, H, generator=g) * 0.5,
                   hand_normal=torch.randn(B, 3, H, H, generator=g), prior_depth=obj_depth.roll(2, dims=-1),
                   prior_normal=obj_normal.roll(2, dims=-1), z_ref=torch.full((B,), 0.4), obj_depth=obj_depth,
                   obj_normal=obj_normal)


def test_depth_encoding_is_relative_and_zero_where_empty():
    d = torch.tensor([[[0.0, 0.45, 0.35]]])
    assert torch.allclose(encode_depth(d, torch.tensor([0.4])), torch.tensor([[[[0.0, 0.5, -0.5]]]]))


def test_shapes_and_decoding():
    config = GNConfig(input_size=32, channels=8, downsamples=2, blocks=1)
    net = NormalDepthNet(config)
    batch = _batch()
    out = net(batch)
    assert out.raw.shape == (2, 4, 32, 32) and out.obj_depth.shape == (2, 32, 32) and out.obj_normal.shape == (2, 3, 32, 32)
    covered = out.obj_normal.norm(dim=1) > 0
    assert torch.allclose(out.obj_normal.norm(dim=1)[covered], torch.ones(int(covered.sum())), atol=1e-5)
    assert torch.equal(covered, out.obj_depth > 0)
    big = _batch(H=64)  # other image sizes: resized to input_size and back
    assert net(big).raw.shape == (2, 4, 64, 64)
    with pytest.raises(ValueError, match="multiple of 2\\^downsamples = 8"):
        GNConfig(input_size=36, downsamples=3)


def test_tiny_overfit_recovers_the_object_maps():
    torch.manual_seed(0)
    config = GNConfig(input_size=32, channels=8, downsamples=2, blocks=1)
    net = NormalDepthNet(config)
    batch = _batch()
    opt = torch.optim.Adam(net.parameters(), lr=3e-3)
    first = None
    for _ in range(150):
        terms = gn_loss(net(batch), batch, config)
        first = first if first is not None else terms["total"].item()
        opt.zero_grad()
        terms["total"].backward()
        opt.step()
    assert terms["total"].item() < 0.1 * first
    with torch.no_grad():
        out = net(batch)
    mask = batch.obj_depth > 0
    assert ((out.obj_depth > 0) == mask).float().mean() > 0.97  # the mask decoded from the normal's length
    assert (out.obj_depth[mask] - 0.42).abs().mean() < 0.01


def test_perceptual_loss_reads_a_local_vgg19_and_refuses_other_files(tmp_path):
    from torchvision.models import vgg

    torch.manual_seed(0)
    path = tmp_path / "vgg19.pth"  # vgg19's convolutions under torchvision's key names (the classifier is ignored)
    torch.save({f"features.{k}": v for k, v in vgg.make_layers(vgg.cfgs["E"]).state_dict().items()}, path)
    loss = PerceptualLoss(str(path))
    a = torch.rand(1, 3, 32, 32) * 2 - 1
    assert loss(a, a).item() == 0.0 and loss(a, -a).item() > 0
    assert not any(p.requires_grad for p in loss.parameters())
    batch = _batch()
    config = GNConfig(input_size=32, channels=8, downsamples=2, blocks=1, perceptual_weights=str(path))
    terms = gn_loss(NormalDepthNet(config)(batch), batch, config, loss)
    assert "perceptual" in terms and terms["total"] > terms["depth"] + terms["normal"]
    assert "perceptual" not in gn_loss(NormalDepthNet(config)(batch), batch, replace(config, perceptual_weights=""))
    bad = tmp_path / "resnet.pth"
    torch.save({"features.0.weight": torch.zeros(3)}, bad)
    with pytest.raises(ValueError, match="not a torchvision vgg19 state dict"):
        PerceptualLoss(str(bad))
    with pytest.raises(ValueError, match="not a readable perceptual VGG-19 checkpoint"):
        PerceptualLoss(str(tmp_path / "missing.pth"))
    assert gn_targets(batch).shape == (2, 4, 32, 32)
