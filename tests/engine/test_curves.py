"""Training curves: the CSV logs of a resumed run joined in order, the PNG drawn, the engine's callback."""

from __future__ import annotations

import csv
import logging
from dataclasses import replace
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from PIL import Image

from chord.engine.curves import (
    CURVES_FILE,
    TrainingCurves,
    figure_size,
    loss_groups,
    plot_training_curves,
    read_metrics,
    smooth,
)

COLUMNS = ["epoch", "lr-Adam", "step", "train/depth_epoch", "train/depth_step", "train/total_epoch",
           "train/total_step", "val/depth", "val/total"]


def write_version(run: Path, k: int, steps: range, epoch_of, rng) -> None:
    """A metrics.csv as Lightning's CSVLogger writes it: step rows every 2 steps, then per epoch
    a val row and a train-epoch row at its last step, the lr at its first step."""
    path = run / "logs" / f"version_{k}" / "metrics.csv"
    path.parent.mkdir(parents=True)
    rows = []
    for s in steps:
        e = epoch_of(s)
        if s == steps.start or epoch_of(s - 1) != e:
            rows.append({"epoch": "", "lr-Adam": 1e-3 if e < 6 else 1e-4, "step": s})
        if s % 2 == 1:
            depth = 0.5 * np.exp(-s / 20) + 0.002 * rng.random()  # spans decades: a log axis
            rows.append({"epoch": e, "step": s, "train/depth_step": depth, "train/total_step": depth + 0.1})
        if s + 1 not in steps or epoch_of(s + 1) != e:
            rows.append({"epoch": e, "step": s, "val/depth": 0.4 * np.exp(-s / 20), "val/total": 0.4 * np.exp(-s / 20) + 0.1})
            rows.append({"epoch": e, "step": s, "train/depth_epoch": 0.5 * np.exp(-s / 20),
                         "train/total_epoch": 0.5 * np.exp(-s / 20) + 0.1})
    with path.open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=COLUMNS)
        w.writeheader()
        w.writerows(rows)


@pytest.fixture
def run(tmp_path) -> Path:
    """Ten epochs of ten steps in two starts: the second resumed from the end of epoch 3 (step 40),
    after the first had run on into epoch 4 (steps 40-47, to be dropped)."""
    rng = np.random.default_rng(0)
    write_version(tmp_path, 0, range(0, 48), lambda s: s // 10, rng)
    write_version(tmp_path, 1, range(40, 100), lambda s: s // 10, rng)
    return tmp_path


def test_versions_are_joined_in_order_and_rerun_steps_dropped(run):
    metrics, epoch_ends = read_metrics(run)
    steps, values = metrics["train/total_step"]
    assert steps.tolist() == list(range(1, 100, 2))  # once each, in order: 41..47 of version_0 dropped
    assert values[0] == pytest.approx(0.5 * np.exp(-1 / 20) + 0.1, abs=0.003)
    assert epoch_ends == {e: 10 * e + 9 for e in range(10)}
    assert metrics["val/total"][0].tolist() == [10 * e + 9 for e in range(10)]
    assert metrics["lr-Adam"][0].tolist() == [0, 10, 20, 30, 40, 50, 60, 70, 80, 90]  # 40: version_1's own
    assert metrics["lr-Adam"][1][-1] == pytest.approx(1e-4)


def test_version_10_comes_after_version_2(tmp_path):
    rng = np.random.default_rng(0)
    write_version(tmp_path, 2, range(0, 10), lambda s: 0, rng)
    write_version(tmp_path, 10, range(10, 20), lambda s: 1, rng)
    steps, _ = read_metrics(tmp_path)[0]["train/total_step"]
    assert steps.tolist() == list(range(1, 20, 2))  # sorted as text, version_10 would be dropped whole


def test_loss_groups_total_first_lr_left_out():
    groups = loss_groups(["lr-Adam", "train/uv_step", "train/total_step", "val/uv", "train/total_epoch", "val/total",
                          "train/uv_epoch", "grad_norm"])
    assert list(groups) == ["total", "grad_norm", "uv"]
    assert groups["uv"] == {"step": "train/uv_step", "val": "val/uv", "epoch": "train/uv_epoch"}
    assert groups["grad_norm"] == {"other": "grad_norm"}


def test_smooth_is_a_centred_moving_average():
    assert smooth(np.full(50, 3.0), 10).tolist() == pytest.approx([3.0] * 50)  # no pull towards 0 at the ends
    x = np.random.default_rng(1).normal(size=200)
    assert smooth(x, 1).tolist() == pytest.approx(x.tolist())
    assert smooth(x, 5)[10] == pytest.approx(x[8:13].mean())
    assert smooth(x, 5)[0] == pytest.approx(x[:3].mean())
    ramp = np.arange(100.0)
    assert smooth(ramp, 21)[10:90].tolist() == pytest.approx(ramp[10:90].tolist())  # no lag
    assert smooth(x, 20)[50:].std() < 0.5 * x.std()
    assert smooth(x[:3], 11).tolist() == pytest.approx([x[:2].mean(), x[:3].mean(), x[1:3].mean()])  # short logs
    assert smooth(np.zeros(0), 5).shape == (0,)


def test_curves_png_has_the_size_and_is_drawn(run):
    path = plot_training_curves(run)
    assert path == run / "logs" / CURVES_FILE
    img = np.asarray(Image.open(path).convert("RGB")).astype(float)
    assert figure_size(2, True) == (960, 530)  # two loss panels side by side, the lr below
    assert img.shape == (530, 960, 3)
    assert img.std() > 20  # not blank
    blue = (np.abs(img - [31, 119, 180]).sum(-1) < 30).sum()  # the smoothed train lines (matplotlib's C0)
    red = (np.abs(img - [214, 39, 40]).sum(-1) < 30).sum()  # the val markers (C3)
    assert blue > 300 and red > 100
    assert not list(path.parent.glob(".curves*"))  # no temporary file left


def test_a_run_without_logs_is_a_clear_error(tmp_path):
    with pytest.raises(ValueError, match="has no training logs"):
        plot_training_curves(tmp_path)
    (tmp_path / "logs" / "version_0").mkdir(parents=True)
    (tmp_path / "logs" / "version_0" / "metrics.csv").write_text("epoch,step,train/total_step\n")
    with pytest.raises(ValueError, match="has no training logs"):
        plot_training_curves(tmp_path)


def test_the_callback_draws_on_rank_0_only_and_never_raises(tmp_path, run, caplog):
    rank1 = SimpleNamespace(is_global_zero=False, loggers=[])
    assert TrainingCurves(run).draw(rank1, force=True) is None
    assert not (run / "logs" / CURVES_FILE).exists()
    rank0 = SimpleNamespace(is_global_zero=True, loggers=[])
    cb = TrainingCurves(run, min_interval_s=3600)
    assert cb.draw(rank0) == run / "logs" / CURVES_FILE
    assert cb.draw(rank0) is None  # too early again
    with caplog.at_level(logging.WARNING, logger="chord.engine.curves"):
        assert TrainingCurves(tmp_path / "nothing").draw(rank0, force=True) is None
    assert "not drawn: ValueError" in caplog.text


def test_every_fit_leaves_curves_of_all_its_starts(tmp_path):
    from tests.engine.test_engine import ToyConfig, _run

    cfg = ToyConfig()
    _run(cfg, tmp_path)
    first = (tmp_path / "logs" / CURVES_FILE).stat().st_mtime_ns
    _run(replace(cfg, train=replace(cfg.train, epochs=6)), tmp_path, resume=True)
    assert (tmp_path / "logs" / CURVES_FILE).stat().st_mtime_ns > first
    _, epoch_ends = read_metrics(tmp_path)
    assert sorted(epoch_ends) == list(range(6))  # both starts: 4 epochs, then 2 more
