"""`chord train hand2d` on the tiny dataset: a run that learns, resumes, evaluates, and refuses bad checkpoints."""

from __future__ import annotations

import json
from dataclasses import replace

import pytest
import torch

from chord.cli import main
from chord.config import to_dict
from chord.engine.curves import read_metrics
from chord.models.backbone import BackboneConfig
from chord.models.hand2d import Hand2DNet, load_hand2d
from chord.train.hand2d import PRESETS, train_hand2d
from chord.train.preceding import PRESETS as PRECEDING_PRESETS


def test_a_few_steps_on_the_tiny_dataset_lower_the_loss(tiny_dataset, tmp_path):
    tiny = PRESETS["tiny"]
    experiment = replace(tiny, train=replace(tiny.train, epochs=12))  # 4 training samples: one step an epoch
    train_hand2d(tiny_dataset, tmp_path / "run", experiment, progress=False)
    metrics, _ = read_metrics(tmp_path / "run")
    _, total = metrics["train/total_step"]
    _, heatmap = metrics["train/heatmap_step"]
    _, uv = metrics["train/uv_px_step"]
    assert len(total) == 12
    assert (total[1:] < total[:-1]).all() and total[-1] < 0.9 * total[0]  # measured 1.42 -> 1.11
    # the heatmaps start near zero (a loss of about 1) and grow peaks at the keypoints: 1.01 -> 0.86,
    # and the keypoints come closer: 28 -> 16 px (means of the first and last three steps)
    assert heatmap[0] == pytest.approx(1.0, abs=0.05) and heatmap[-1] < 0.93
    assert uv[-3:].mean() < 0.8 * uv[:3].mean()
    for key in ("train/uv_px_step", "train/mpjpe_rr_mm_step", "val/uv_px", "val/mpjpe_rr_mm", "val/depth"):
        assert key in metrics, key  # the errors are on the training curves


def test_train_hand2d_command_writes_a_run_resumes_and_evaluates(tiny_dataset, tmp_path, capsys):
    out = tmp_path / "run"
    args = ["train", "hand2d", "--data", str(tiny_dataset), "--out", str(out), "--preset", "tiny", "--no-progress"]
    assert main(args) == 0
    text = capsys.readouterr().out
    assert f"last checkpoint {out}/checkpoints/last.ckpt" in text and "val/uv_px" in text and "val/mpjpe_rr_mm" in text
    ck = torch.load(out / "checkpoints" / "last.ckpt", map_location="cpu", weights_only=True)
    assert ck["epoch"] == 1 and ck["chord_config"]["model"]["input_size"] == 64
    assert main(args) == 2  # the folder holds a run
    assert "pass --resume" in capsys.readouterr().err
    assert main([*args, "--set", "model.sigma=2", "--resume"]) == 2
    assert "model.sigma: 1.0 -> 2.0" in capsys.readouterr().err
    assert main([*args, "--set", "train.epochs=3", "--resume", "--evaluate", "test"]) == 0
    text = capsys.readouterr().out
    assert torch.load(out / "checkpoints" / "last.ckpt", map_location="cpu", weights_only=True)["epoch"] == 2
    report = json.loads((out / "eval_test.json").read_text())
    assert report["split"] == "test" and report["samples"] == 4 and report["checkpoint"].endswith("best.ckpt")
    uv, rr = report["uv_px"], report["mpjpe_rr_mm"]
    assert 0 < uv["mean"] < 64 and 0 < rr["mean"] < 1000  # an untrained net: inside the 64 px crop, under 1 m
    assert f"test split, 4 samples, best.ckpt: 2D error {uv['mean']:.2f} px mean" in text
    # a damaged resume point: one line naming it
    (out / "checkpoints" / "last.ckpt").write_bytes(b"not a checkpoint")
    assert main([*args, "--set", "train.epochs=4", "--resume"]) == 2
    err = capsys.readouterr().err.strip()
    assert "last.ckpt" in err and len(err.splitlines()) == 1


def test_a_corrupt_or_mismatched_checkpoint_is_one_clear_error(tmp_path):
    tiny = PRESETS["tiny"]
    state = {f"network.{k}": v for k, v in Hand2DNet(tiny.model).state_dict().items()}
    good = tmp_path / "good.ckpt"
    torch.save({"chord_config": to_dict(tiny), "state_dict": state}, good)
    assert load_hand2d(good).config == tiny.model and not load_hand2d(good).training
    cases = {
        "garbage.ckpt": (b"\x00 not a torch file", "garbage.ckpt: not a readable hand2d checkpoint"),
        "preceding.ckpt": ({"chord_config": to_dict(PRECEDING_PRESETS["cpu"]), "state_dict": state},
                           "preceding.ckpt: not a chord hand2d checkpoint"),
        "iknet.pt": ({"kind": "iknet", "chord_config": to_dict(tiny), "state_dict": state},
                     "iknet.pt: not a chord hand2d checkpoint"),
        "wider.ckpt": ({"chord_config": to_dict(replace(tiny, model=replace(tiny.model, backbone=BackboneConfig(
                        width=16)))), "state_dict": state}, "wider.ckpt: the weights do not fit"),
    }
    for name, (content, message) in cases.items():
        path = tmp_path / name
        if isinstance(content, bytes):
            path.write_bytes(content)
        else:
            torch.save(content, path)
        with pytest.raises(ValueError, match=message) as e:
            load_hand2d(path)
        assert "\n" not in str(e.value), name
    with pytest.raises(FileNotFoundError, match="no such checkpoint"):
        load_hand2d(tmp_path / "missing.ckpt")
