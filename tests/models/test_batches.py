"""The networks' typed inputs: built by one function each, stacked, moved, and refused when incomplete."""

from __future__ import annotations

import pytest
import torch
from pytorch_lightning.utilities import move_data_to_device

from chord.models.batches import GNBatch, GSBatch, IKBatch, PrecedingBatch, collate, gn_sample, preceding_sample
from chord.models.gn import GNConfig, NormalDepthNet, gn_loss
from chord.objects.categories import category_names


def _gn(seed: int, targets: bool = True) -> GNBatch:
    g = torch.Generator().manual_seed(seed)
    T = torch.eye(4, dtype=torch.float64)
    T[2, 3] = 0.4 + 0.01 * seed
    maps = [torch.rand(16, 16, generator=g), torch.randn(3, 16, 16, generator=g)]
    return gn_sample(torch.rand(3, 16, 16, generator=g), *maps, *maps, T,
                     *((maps[0].half(), maps[1].half()) if targets else ()))


def test_a_sample_builder_converts_and_names_every_field():
    s = _gn(0)
    assert s.z_ref.dtype == torch.float32 and s.z_ref.item() == pytest.approx(0.4)  # the prior's centre depth
    assert s.obj_depth.dtype == torch.float32 and s.image.shape == (3, 16, 16)
    p = preceding_sample(torch.rand(3, 8, 8), torch.eye(3), "box")
    assert p.category_index.item() == category_names().index("box") and p.joints_cam is None
    assert preceding_sample(torch.rand(3, 8, 8), torch.eye(3), 4).category_index.item() == 4
    with pytest.raises(ValueError, match="unknown category 'cup'"):
        preceding_sample(torch.rand(3, 8, 8), torch.eye(3), "cup")
    with pytest.raises(TypeError, match="unexpected keyword argument 'hand_depht'"):
        GNBatch(image=s.image, hand_depht=s.hand_depth)  # a misspelt input fails where the batch is made


def test_collate_stacks_samples_and_refuses_mixed_ones():
    a, b = _gn(0), _gn(1)
    batch = collate([a, b])
    assert isinstance(batch, GNBatch) and batch.batch_size == 2
    assert torch.equal(batch.hand_normal[1], b.hand_normal) and torch.equal(batch.z_ref, torch.stack([a.z_ref, b.z_ref]))
    assert a.batched().batch_size == 1 and torch.equal(a.batched().image[0], a.image)
    assert collate([_gn(0, targets=False)] * 3).obj_depth is None
    with pytest.raises(ValueError, match="GNBatch.obj_depth is set in some samples only"):
        collate([a, _gn(1, targets=False)])
    with pytest.raises(ValueError, match="cannot collate"):
        collate([a, IKBatch(joints_cam=torch.zeros(21, 3))])


def test_lightning_moves_a_batch_with_its_to_method():
    batch = collate([_gn(0), _gn(1)])
    moved = move_data_to_device(batch, torch.device("meta"))
    assert isinstance(moved, GNBatch) and moved.image.device.type == "meta" and moved.obj_normal.device.type == "meta"
    assert batch.image.device.type == "cpu"  # a new batch; the old one is untouched
    assert [t.shape for t in batch][:2] == [(2, 3, 16, 16), (2, 16, 16)]  # the fields in order: the engine's batch size


def test_a_loss_names_the_target_a_batch_lacks():
    net = NormalDepthNet(GNConfig(input_size=16, channels=4, downsamples=2, blocks=0))
    batch = collate([_gn(0, targets=False)])
    with pytest.raises(ValueError, match="G_N's loss needs the batch's obj_depth, which this GNBatch does not have"):
        gn_loss(net(batch), batch, net.config)
    assert {f for f in GSBatch.__dataclass_fields__} >= {"hand_surface", "hand_surface_normals", "hand_keypoints"}
    assert PrecedingBatch.__dataclass_fields__["T_cam_obj"].default is None
