"""The training engine: overfitting, checkpoints, bit-for-bit resume, config checks, DDP on 2 CPU processes."""

from __future__ import annotations

import json
from dataclasses import dataclass, field, replace

import pytest
import torch
from torch import nn
from torch.utils.data import Dataset

from chord.config import Config, ConfigError, to_dict
from chord.train import DataModule, TaskModule, TrainConfig, fit
from chord.train.engine import _ConfigRecord
from chord.train.sampling import EpochShuffle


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
    from chord.train.config import PAPER

    assert (PAPER.epochs, PAPER.batch_size, PAPER.lr, PAPER.lr_milestones, PAPER.lr * PAPER.lr_factor) == (
        100, 32, 1e-4, (70,), pytest.approx(1e-5))


def test_ddp_with_two_cpu_processes(tmp_path):
    """Lightning's DDP (gloo) with 2 CPU processes: each trains on its half of every epoch."""
    cfg = replace(ToyConfig(), train=replace(ToyConfig().train, epochs=3, devices=2, strategy="ddp_spawn"))
    result = _run(cfg, tmp_path / "ddp")
    ck = torch.load(result.last, map_location="cpu", weights_only=True)
    assert ck["epoch"] == 2 and ck["chord_config"]["train"]["devices"] == 2
    single = _run(replace(cfg, train=replace(cfg.train, devices=1, strategy="auto")), tmp_path / "single")
    # DDP averages the two processes' gradients of 4 samples each: not the single-process run,
    # but training all the same
    w_ddp, w_one = _weights(result.last)["network.fc.weight"], _weights(single.last)["network.fc.weight"]
    assert not torch.equal(w_ddp, w_one)
    assert torch.allclose(w_ddp, w_one, atol=0.5)


def test_epoch_tagged_indices_decode_to_sample_and_epoch():
    from chord.train.sampling import untag

    s = EpochShuffle(7, seed=1, tag_epoch=True)
    s.set_epoch(3)
    decoded = [untag(k, 7) for k in s]
    assert sorted(i for i, _ in decoded) == list(range(7)) and {e for _, e in decoded} == {3}
    plain = EpochShuffle(7, seed=1)
    plain.set_epoch(3)
    assert [i for i, _ in decoded] == list(plain)
