"""`chord train iknet`: the training hands, a run folder, loading the result (and refusing others)."""

from __future__ import annotations

import pytest
import torch

from chord.cli import main
from chord.hand import load_hand_model
from chord.hand.limits import joint_limits, limit_violation
from chord.io.weights import export_weights
from chord.models.batches import IKBatch
from chord.models.iknet import load_iknet
from chord.train.iknet import HandSamples, IKNetExperiment, data_poses, training_hands

TINY = ["train.epochs=2", "hands=64", "val_hands=16", "train.batch_size=32", "model.width=32", "model.layers=1",
        "data_copies=2"]


def test_training_hands_mix_random_and_data_poses_within_the_limits(tiny_dataset):
    hand = load_hand_model()
    base = data_poses(tiny_dataset)
    assert base.shape == (2, 16, 3)  # one grasp of each of the two train instances
    e = IKNetExperiment(hands=10, data_copies=3)
    pose, shape = training_hands(hand, e, tiny_dataset)
    assert pose.shape == (16, 16, 3) and shape.shape == (16, 10) and shape.abs().max() <= e.shape_clip
    assert limit_violation(pose, joint_limits(hand).to(dtype=pose.dtype)).abs().max() < 1e-6
    again, _ = training_hands(hand, e, tiny_dataset)
    assert torch.equal(pose, again)  # seeded
    ds = HandSamples(pose, shape, hand, noise_mm=6.0, seed=0, tagged=True)
    a, b = ds[3], ds[3 + len(ds)]  # hand 3 in epochs 0 and 1: same truth, fresh noise
    assert torch.equal(a.joints_true, b.joints_true) and not torch.equal(a.joints_cam, b.joints_cam)
    noise = (a.joints_cam - a.joints_true).std().item()
    assert 0 < noise < 0.006


def test_train_iknet_command_writes_a_run_that_loads(tiny_dataset, tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["train", "iknet", "--data", str(tiny_dataset), "--out", str(out), "--no-progress",
                 "--set", *TINY]) == 0
    assert f"last checkpoint {out}/checkpoints/last.ckpt" in capsys.readouterr().out
    hand = load_hand_model()
    net = load_iknet(out / "checkpoints" / "best.ckpt", hand)
    assert net.config.width == 32 and not net.training
    slim = export_weights(out / "checkpoints" / "best.ckpt", tmp_path / "iknet.pt", "iknet", storage="float16")
    small = load_iknet(slim, hand)
    x = IKBatch(joints_cam=torch.randn(4, 21, 3, generator=torch.Generator().manual_seed(0)) * 0.05)  # fixed: no flake
    torch.testing.assert_close(small(x).pose, net(x).pose, atol=5e-2, rtol=0)
    assert slim.stat().st_size < (out / "checkpoints" / "best.ckpt").stat().st_size
    # another network's checkpoint, and a missing file, are refused in one line
    torch.save({"chord_config": {"model": {}, "augment": {}}, "state_dict": {}}, tmp_path / "other.ckpt")
    with pytest.raises(ValueError, match="not a chord iknet checkpoint"):
        load_iknet(tmp_path / "other.ckpt", hand)
    with pytest.raises(FileNotFoundError, match="no such checkpoint"):
        load_iknet(tmp_path / "none.ckpt", hand)
    # weights that do not fit the recorded config
    ck = torch.load(slim, weights_only=True)
    ck["chord_config"]["model"]["width"] = 64
    torch.save(ck, tmp_path / "mismatch.pt")
    with pytest.raises(ValueError, match="the weights do not fit the checkpoint's IKNet config"):
        load_iknet(tmp_path / "mismatch.pt", hand)
