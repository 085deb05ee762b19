"""The training engine: overfitting, checkpoints, bit-for-bit resume, schedules, parameter groups, config
checks, DDP on 2 CPU processes."""

from __future__ import annotations

import json
import logging
import random
from dataclasses import dataclass, field, replace

import numpy as np
import pytest
import torch
from torch import nn
from torch.utils.data import Dataset

from chord.config import Config, ConfigError, to_dict
from chord.engine import DataModule, EpochLog, TaskModule, TrainConfig, fit
from chord.engine.config import lr_scale
from chord.engine.module import param_groups
from chord.engine.sampling import EpochShuffle
from chord.engine.trainer import _ConfigRecord


class Points(Dataset):
    """y = x . w + 0.3 on 32 fixed random points."""

    def __init__(self, n: int = 32, seed: int = 0):
        g = torch.Generator().manual_seed(seed)
        self.x = torch.randn(n, 3, generator=g)
        self.y = self.x @ torch.tensor([1.0, -2.0, 0.5]) + 0.3

    def __len__(self):
        return len(self.x)

    def __getitem__(self, i):
        return {"x": self.x[i], "y": self.y[i]}


class Linear(nn.Module):
    def __init__(self):
        super().__init__()
        self.fc = nn.Linear(3, 1)

    def forward(self, batch):
        return self.fc(batch["x"]).squeeze(-1)


def mse(out, batch):
    return {"total": (out - batch["y"]).pow(2).mean(), "abs": (out - batch["y"]).abs().mean()}


@dataclass(frozen=True)
class ToyConfig(Config):
    """A toy experiment."""

    width: int = 1
    """Unused: a model setting."""
    train: TrainConfig = field(default_factory=lambda: TrainConfig(epochs=4, batch_size=8, lr=0.05, lr_milestones=(3,),
                                                                   num_workers=0, log_every_steps=1))
    """The training."""


def _run(cfg: ToyConfig, out, resume=False, val=True):
    data = DataModule(Points(), Points(16, seed=1) if val else None, cfg.train)
    return fit(lambda: TaskModule(Linear(), mse, cfg.train), data, cfg, out, resume=resume, progress=False)


def _weights(path):
    return torch.load(path, map_location="cpu", weights_only=True)["state_dict"]


def test_fit_drives_the_loss_down_and_writes_the_run_folder(tmp_path):
    cfg = replace(ToyConfig(), train=replace(ToyConfig().train, epochs=25, lr=0.1, lr_milestones=(20,)))
    result = _run(cfg, tmp_path / "run")
    assert result.metrics["val/total"] < 0.01 * Points(16, seed=1).y.var().item()
    assert (tmp_path / "run" / "config.yaml").read_text().startswith("width: 1")
    from chord.io.version import code_version

    assert json.loads((tmp_path / "run" / "code.json").read_text()) == code_version()
    assert result.last.is_file() and result.best == tmp_path / "run" / "checkpoints" / "best.ckpt"
    ck = torch.load(result.last, map_location="cpu", weights_only=True)
    assert ck["chord_config"] == to_dict(cfg) and ck["epoch"] == 24
    csv = next((tmp_path / "run" / "logs").glob("version_*/metrics.csv")).read_text()
    assert "train/total_step" in csv and "val/total" in csv and "lr-Adam" in csv
    assert list((tmp_path / "run" / "tensorboard").glob("version_*/events.*"))


def test_resume_continues_the_same_run_bit_for_bit(tmp_path):
    cfg = ToyConfig()
    straight = _run(cfg, tmp_path / "straight")
    short = replace(cfg, train=replace(cfg.train, epochs=2))
    _run(short, tmp_path / "resumed")
    resumed = _run(cfg, tmp_path / "resumed", resume=True)  # train.epochs may grow on resume
    assert resumed.resumed_from_epoch == 2
    a, b = _weights(straight.last), _weights(resumed.last)
    assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)
    # the same seed gives the same run; another seed another one
    again = _run(cfg, tmp_path / "again")
    other = _run(replace(cfg, train=replace(cfg.train, seed=1)), tmp_path / "other")
    assert all(torch.equal(a[k], _weights(again.last)[k]) for k in a)
    assert not torch.equal(a["network.fc.weight"], _weights(other.last)["network.fc.weight"])


def test_a_run_folder_is_not_mixed_with_another_run(tmp_path):
    cfg = replace(ToyConfig(), train=replace(ToyConfig().train, epochs=1))
    _run(cfg, tmp_path / "run")
    with pytest.raises(ConfigError, match="already holds a run; pass --resume"):
        _run(cfg, tmp_path / "run")
    with pytest.raises(ConfigError, match=r"was made with a different config \(train.lr: 0.05 -> 0.1; width: 1 -> 2\)"):
        _run(replace(cfg, width=2, train=replace(cfg.train, lr=0.1)), tmp_path / "run", resume=True)


def test_a_checkpoint_of_another_config_is_refused():
    cfg = ToyConfig()
    record = _ConfigRecord(cfg, ("train.epochs",))
    record.on_load_checkpoint(None, None, {"chord_config": to_dict(replace(cfg, train=replace(cfg.train, epochs=9)))})
    with pytest.raises(ConfigError, match=r"the checkpoint was made with a different config \(train.batch_size: 4 -> 8\)"):
        record.on_load_checkpoint(None, None, {"chord_config": to_dict(replace(cfg, train=replace(cfg.train,
                                                                                                 batch_size=4)))})
    with pytest.raises(ValueError, match="holds no chord config"):
        record.on_load_checkpoint(None, None, {"state_dict": {}})


def test_without_validation_the_best_checkpoint_follows_the_training_loss(tmp_path):
    result = _run(replace(ToyConfig(), train=replace(ToyConfig().train, epochs=2)), tmp_path / "run", val=False)
    assert result.best.is_file() and "train/total_epoch" in result.metrics


def test_epoch_shuffle_is_seeded_per_epoch_and_splits_across_processes():
    a, b = EpochShuffle(10, seed=3), EpochShuffle(10, seed=3)
    a.set_epoch(2), b.set_epoch(2)
    assert list(a) == list(b) and sorted(a) == list(range(10))
    b.set_epoch(3)
    assert list(a) != list(b)
    ranks = [EpochShuffle(10, seed=3, rank=r, world=3) for r in range(3)]
    for r in ranks:
        r.set_epoch(2)
    parts = [list(r) for r in ranks]
    assert [len(p) for p in parts] == [4, 4, 4]  # padded to equal counts
    assert set().union(*parts) == set(range(10))
    assert list(EpochShuffle(5, shuffle=False)) == [0, 1, 2, 3, 4]
    with pytest.raises(ValueError, match="rank 3 is not in"):
        EpochShuffle(5, rank=3, world=3)


def test_train_config_rules():
    with pytest.raises(ConfigError, match=r"^strategy: 'auto' trains on one device; 2 devices x 1 nodes need strategy=ddp"):
        TrainConfig(devices=2)
    with pytest.raises(ConfigError, match=r"^lr_milestones: must be increasing"):
        TrainConfig(lr_milestones=(5, 3))
    with pytest.raises(ConfigError, match=r"^first_device: picks a GPU; accelerator='cpu' has no device index"):
        TrainConfig(first_device=1)
    from chord.engine.config import PAPER

    assert (PAPER.epochs, PAPER.batch_size, PAPER.lr, PAPER.lr_milestones, PAPER.lr * PAPER.lr_factor) == (
        100, 32, 1e-4, (70,), pytest.approx(1e-5))


def test_ddp_with_two_cpu_processes_equals_one_process_on_the_joined_batches(tmp_path):
    """Lightning's DDP (gloo) with 2 CPU processes of 8 samples a step averages their gradients: the same
    steps as one process on batches of 16 (process r takes every 2nd sample of the same seeded order)."""
    cfg = replace(ToyConfig(), train=replace(ToyConfig().train, epochs=3, devices=2, strategy="ddp_spawn"))
    result = _run(cfg, tmp_path / "ddp")
    ck = torch.load(result.last, map_location="cpu", weights_only=True)
    assert ck["epoch"] == 2 and ck["chord_config"]["train"]["devices"] == 2
    one = replace(cfg.train, devices=1, strategy="auto")
    joined = _run(replace(cfg, train=replace(one, batch_size=16)), tmp_path / "joined")
    half = _run(replace(cfg, train=one), tmp_path / "half")  # one process, 8 samples a step: other steps
    w_ddp, w_joined, w_half = (_weights(r.last) for r in (result, joined, half))
    assert all(torch.allclose(w_ddp[k], w_joined[k], rtol=0, atol=1e-6) for k in w_ddp)
    assert (w_ddp["network.fc.weight"] - w_half["network.fc.weight"]).abs().max() > 1e-2


def test_epoch_tagged_indices_decode_to_sample_and_epoch():
    from chord.engine.sampling import untag

    s = EpochShuffle(7, seed=1, tag_epoch=True)
    s.set_epoch(3)
    decoded = [untag(k, 7) for k in s]
    assert sorted(i for i, _ in decoded) == list(range(7)) and {e for _, e in decoded} == {3}
    plain = EpochShuffle(7, seed=1)
    plain.set_epoch(3)
    assert [i for i, _ in decoded] == list(plain)


def test_lr_scale_steps_at_milestones_and_every_n_epochs():
    c = TrainConfig(lr_milestones=(3,), lr_every=4, lr_factor=0.5)
    # epochs 0-2: 1; milestone 3: x0.5; epoch 4 also the first of lr_every: x0.25; 8: x0.125
    assert [lr_scale(c, e) for e in range(9)] == [1, 1, 1, 0.5, 0.25, 0.25, 0.25, 0.25, 0.125]
    assert lr_scale(TrainConfig(lr_milestones=()), 10**6) == 1.0


def test_parameter_groups_by_name_prefix():
    net = nn.Sequential()
    net.add_module("a", nn.Linear(2, 2))
    net.add_module("b", nn.Linear(2, 1))
    net.add_module("c", nn.Linear(1, 1))
    groups = param_groups(net, 1e-3, {"b": 5e-2, "a.weight": 2e-2})
    assert [(g["name"], g["lr"], len(g["params"])) for g in groups] == [
        ("b", 5e-2, 2), ("a.weight", 2e-2, 1), ("rest", 1e-3, 3)]
    assert groups[1]["params"][0] is net.a.weight
    with pytest.raises(ValueError, match=r"^learning rate of 'd': the network has no parameter d\[\.\*\]"):
        param_groups(net, 1e-3, {"d": 1.0})


def _clip(network: nn.Module) -> None:
    """Keeps the toy's weights in [-0.1, 0.1] (the fitted ones are 1, -2 and 0.5)."""
    network.fc.weight.clamp_(-0.1, 0.1)


def test_group_learning_rates_schedule_and_after_step_hook(tmp_path):
    cfg = replace(ToyConfig(), train=replace(ToyConfig().train, epochs=3, lr=0.05, lr_milestones=(), lr_every=2,
                                             lr_factor=0.5, monitor=""))
    data = DataModule(Points(), None, cfg.train)
    result = fit(lambda: TaskModule(Linear(), mse, cfg.train, lrs={"fc.bias": 0.2}, after_step=_clip), data, cfg,
                 tmp_path / "run", progress=False)
    assert result.best is None and not (tmp_path / "run" / "checkpoints" / "best.ckpt").exists()
    w = _weights(result.last)["network.fc.weight"]
    assert torch.equal(w[0, :2], torch.tensor([0.1, -0.1])) and w.abs().max() <= 0.1  # pinned at the bound
    ck = torch.load(result.last, map_location="cpu", weights_only=True)
    lrs = [g["lr"] for g in ck["optimizer_states"][0]["param_groups"]]
    assert lrs == [pytest.approx(0.2 * 0.5), pytest.approx(0.05 * 0.5)]  # epoch 2 runs at half the rates
    csv = next((tmp_path / "run" / "logs").glob("version_*/metrics.csv")).read_text()
    assert "lr-Adam/fc.bias" in csv and "lr-Adam/rest" in csv


class Noisy(Linear):
    """The toy with dropout on its input: a resumed run must draw the same masks."""

    def forward(self, batch):
        return self.fc(nn.functional.dropout(batch["x"], 0.3, self.training)).squeeze(-1)


def test_resume_with_dropout_across_a_learning_rate_step_is_bit_for_bit(tmp_path):
    cfg = replace(ToyConfig(), train=replace(ToyConfig().train, epochs=5, lr_milestones=(2,), checkpoint_every_epochs=2))

    def run(c, out, resume=False):
        return fit(lambda: TaskModule(Noisy(), mse, c.train), DataModule(Points(), None, c.train), c, out,
                   resume=resume, progress=False)

    straight = run(cfg, tmp_path / "straight")
    short = replace(cfg, train=replace(cfg.train, epochs=2))  # stops where the rate steps down
    run(short, tmp_path / "resumed")
    assert torch.load(tmp_path / "resumed" / "checkpoints" / "last.ckpt", weights_only=True)["epoch"] == 1
    resumed = run(cfg, tmp_path / "resumed", resume=True)
    assert resumed.resumed_from_epoch == 2
    a, b = _weights(straight.last), _weights(resumed.last)
    assert all(torch.equal(a[k], b[k]) for k in a)
    with pytest.raises(ConfigError, match=r"last.ckpt: the run has 5 epochs, more than the 4 asked"):
        run(replace(cfg, train=replace(cfg.train, epochs=4)), tmp_path / "resumed", resume=True)


def test_fit_keeps_the_callers_random_state_and_refuses_other_data(tmp_path):
    cfg = replace(ToyConfig(), train=replace(ToyConfig().train, epochs=1))
    torch.manual_seed(7), np.random.seed(7), random.seed(7)
    before = torch.get_rng_state(), np.random.get_state()[1].copy(), random.getstate()

    def run(data, out):
        return fit(lambda: TaskModule(Linear(), mse, cfg.train), DataModule(Points(), None, cfg.train), cfg, out,
                   resume=True, progress=False, data=data)

    run({"ids": ["a", "b"], "scale": 0.1}, tmp_path / "run")
    assert torch.equal(torch.get_rng_state(), before[0]) and np.array_equal(np.random.get_state()[1], before[1])
    assert random.getstate() == before[2]
    assert json.loads((tmp_path / "run" / "data.json").read_text()) == {"ids": ["a", "b"], "scale": 0.1}
    with pytest.raises(ConfigError, match=r"the run in .*run was trained on other data \(other ids\)"):
        run({"ids": ["a", "c"], "scale": 0.1}, tmp_path / "run")


def test_epoch_log_lines(tmp_path, caplog):
    cfg = replace(ToyConfig(), train=replace(ToyConfig().train, epochs=5))
    logger = logging.getLogger("test.engine.toy")
    with caplog.at_level(logging.INFO, logger="test.engine.toy"):
        fit(lambda: TaskModule(Linear(), mse, cfg.train), DataModule(Points(), None, cfg.train), cfg, tmp_path / "run",
            progress=False, callbacks=[EpochLog("toy", 2, logger)])
    lines = [r.getMessage() for r in caplog.records if r.name == "test.engine.toy"]
    assert [line.split(":")[0] for line in lines] == ["toy epoch 2/5", "toy epoch 4/5", "toy epoch 5/5"]
    assert lines[0].split(": ")[1].startswith("total ") and ", abs " in lines[0]
