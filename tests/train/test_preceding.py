"""`chord train preceding` on the tiny dataset: a run folder, augmented epoch-tagged samples."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from chord.cli import main
from chord.config import to_dict
from chord.hand import load_hand_model
from chord.models.batches import PrecedingBatch
from chord.models.iknet import IKNet, IKNetConfig
from chord.train.iknet import IKNetExperiment
from chord.train.preceding import PRESETS, PrecedingSamples

TINY = ["train.epochs=2", "train.batch_size=4", "train.num_workers=0", "model.backbone.width=8", "model.input_size=64",
        "model.head_channels=16", "model.depth_bins=8"]


def test_samples_are_augmented_per_epoch_and_keep_the_model_inputs(tiny_dataset):
    ds = PrecedingSamples(tiny_dataset, "train", augment=PRESETS["cpu"].augment, seed=0)
    a, b, again = ds[0], ds[len(ds)], ds[0]  # sample 0 in epochs 0 and 1
    assert isinstance(a, PrecedingBatch) and a.joints_cam.shape == (21, 3) and a.T_cam_obj.shape == (4, 4)
    assert torch.equal(a.category_index, b.category_index) and torch.equal(a.image, again.image)
    assert not torch.equal(a.image, b.image)
    cached = PrecedingSamples(tiny_dataset, "train", augment=PRESETS["cpu"].augment, seed=0, cache=True)
    for (key, value), (_, want) in zip(cached[len(ds)].tensors(), b.tensors(), strict=True):
        assert torch.equal(value, want), key  # the in-memory copy gives the same samples
    plain = PrecedingSamples(tiny_dataset, "val")
    assert plain[0].category_index.item() in (1, 2)  # box or bottle in chord's order
    assert np.isclose(torch.linalg.det(plain[0].T_cam_obj[:3, :3]).item(), 1.0, atol=1e-5)


def test_train_preceding_command_writes_a_run_and_resumes(tiny_dataset, tmp_path, capsys, monkeypatch):
    out = tmp_path / "run"
    args = ["train", "preceding", "--data", str(tiny_dataset), "--out", str(out), "--no-progress", "--set", *TINY]
    assert main(args) == 0
    text = capsys.readouterr().out
    assert f"last checkpoint {out}/checkpoints/last.ckpt" in text and "val/total" in text
    ck = torch.load(out / "checkpoints" / "last.ckpt", map_location="cpu", weights_only=True)
    assert ck["epoch"] == 1 and ck["chord_config"]["model"]["backbone"]["width"] == 8
    assert main(args) == 2  # the folder holds a run
    assert "pass --resume" in capsys.readouterr().err
    assert main(args[:-len(TINY)] + [*TINY[1:], "train.epochs=3", "--resume"]) == 0
    assert torch.load(out / "checkpoints" / "last.ckpt", map_location="cpu", weights_only=True)["epoch"] == 2
    assert main([*args, "model.depth_bins=4", "--resume"]) == 2
    assert "model.depth_bins: 8 -> 4" in capsys.readouterr().err
    # evaluate the checkpoint: metrics per category and overall, references, samples, CDFs
    report = tmp_path / "eval"
    assert main(["eval", "preceding", "--data", str(tiny_dataset), "--ckpt", str(out / "checkpoints" / "last.ckpt"),
                 "--out", str(report), "--no-progress", "--set", "hand_pose.iterations=5"]) == 0
    import json

    metrics = json.loads((report / "metrics.json").read_text())
    assert metrics["model"]["samples"] == 4 and set(metrics["model"]["per_category"]) == {"box", "bottle"}
    assert set(metrics["model"]["overall"]) == {"mpjpe_mm", "mpjpe_rr_mm", "pa_mpjpe_mm", "wrist_depth_err_pct",
                                                "hand_v2v_mm", "rot_err_deg", "transl_err_mm", "transl_rel_wrist_mm"}
    assert "hand_v2v_mm" not in metrics["reference"]["overall"] and metrics["reference"]["samples"] == 4
    # root-aligned (the default): the true wrist is given, so the keypoint error is the root-relative one
    model = metrics["model"]["overall"]
    assert metrics["protocol"] == "root_aligned"
    assert model["mpjpe_mm"]["mean"] == pytest.approx(model["mpjpe_rr_mm"]["mean"], rel=1e-5)
    assert model["pa_mpjpe_mm"]["mean"] <= model["mpjpe_rr_mm"]["mean"] + 1e-6
    assert main(["eval", "preceding", "--data", str(tiny_dataset), "--ckpt", str(out / "checkpoints" / "last.ckpt"),
                 "--out", str(tmp_path / "eval-camera"), "--no-progress", "--preset", "camera",
                 "--set", "hand_pose.iterations=5"]) == 0
    camera = json.loads((tmp_path / "eval-camera" / "metrics.json").read_text())
    assert camera["protocol"] == "camera"
    cam = camera["model"]["overall"]
    for same in ("mpjpe_rr_mm", "pa_mpjpe_mm", "wrist_depth_err_pct", "rot_err_deg", "transl_rel_wrist_mm"):
        assert cam[same]["mean"] == pytest.approx(model[same]["mean"], rel=1e-5), same
    assert cam["transl_err_mm"]["mean"] != pytest.approx(model["transl_err_mm"]["mean"], rel=1e-3)
    assert len((report / "samples.csv").read_text().splitlines()) == 5
    assert (report / "cdf.png").stat().st_size > 10_000
    assert metrics["ik"] == "optim" and metrics["ik_ms_per_hand"] > 0
    assert metrics["config"]["hand_pose"] == {"ik": "optim", "iterations": 5}
    # the same with IKNet as the IK (an untrained one: the analytic IK it starts from)
    iknet = tmp_path / "iknet.pt"
    experiment = IKNetExperiment(model=IKNetConfig(width=16, layers=1))
    torch.save({"kind": "iknet", "chord_config": to_dict(experiment),
                "state_dict": IKNet(experiment.model, load_hand_model()).state_dict()}, iknet)
    assert main(["eval", "preceding", "--data", str(tiny_dataset), "--ckpt", str(out / "checkpoints" / "last.ckpt"),
                 "--out", str(tmp_path / "eval-iknet"), "--no-progress", "--iknet", str(iknet),
                 "--set", "hand_pose.ik=iknet"]) == 0
    with_iknet = json.loads((tmp_path / "eval-iknet" / "metrics.json").read_text())
    assert with_iknet["ik"] == "iknet" and with_iknet["iknet"] == str(iknet)
    # the keypoints are the same; only the IK hand differs
    assert with_iknet["model"]["overall"]["mpjpe_mm"] == metrics["model"]["overall"]["mpjpe_mm"]
    assert with_iknet["model"]["overall"]["hand_v2v_mm"] != metrics["model"]["overall"]["hand_v2v_mm"]
    assert main(["eval", "preceding", "--data", str(tiny_dataset), "--out", str(report),
                 "--ckpt", str(iknet)]) == 2
    assert "not a chord preceding checkpoint" in capsys.readouterr().err
    monkeypatch.setattr("chord.io.weights.WEIGHTS_DIR", tmp_path / "no-weights")
    assert main(["eval", "preceding", "--data", str(tiny_dataset), "--out", str(report)]) == 2
    assert "ships no 'preceding' weights" in capsys.readouterr().err
