"""The bench harness's prepared training samples: one explicit cache for every row of a table (and of the tables
one process runs), passed down to the training, never a module-global; a record missing its validation loss says
why."""

from __future__ import annotations

from pathlib import Path

from chord.bench import harness
from chord.bench.tables import TABLES
from chord.train.chord import SampleCache


def test_every_row_of_a_table_trains_with_the_one_cache_passed_in(tiny_dataset, tiny_priors, tmp_path, monkeypatch):
    seen = []

    def run_row(table, row, plan, data, record_path, preset, config, data_sha, progress, log, eval_data, cache):
        seen.append((row.name, cache))
        return {"row": row.name}

    monkeypatch.setattr(harness, "run_row", run_row)
    monkeypatch.setattr(harness, "write_table", lambda *args, **kwargs: None)
    priors = tmp_path / "priors"  # Table B's rows read DIT priors; the tiny ones stand in
    priors.mkdir()
    for f in Path(tiny_priors).glob("*_dit.prior"):
        (priors / f.name).symlink_to(f)
    mine = SampleCache()
    records = harness.run_table(TABLES["B"], tiny_dataset, tmp_path / "out", "tiny", priors, progress=False,
                                log=lambda _: None, rows=["I", "I+A+S+P"], cache=mine)
    assert [r["row"] for r in records] == ["I", "I+A+S+P"]
    assert sorted(name for name, _ in seen) == ["I", "I+A+S+P"] and all(c is mine for _, c in seen)
    seen.clear()
    harness.run_table(TABLES["B"], tiny_dataset, tmp_path / "out", "tiny", priors, progress=False, log=lambda _: None,
                      rows=["I", "I+S"])
    (_, a), (_, b) = seen
    assert a is b and a is not mine and isinstance(a, SampleCache)  # none given: a fresh one, shared by its rows


def test_a_cache_prepares_once_per_key_and_holds_one_set():
    cache, made = SampleCache(), []

    def prepare(name):
        return lambda: made.append(name) or (name, None)

    assert cache.get("a", prepare("a")) == ("a", None) and cache.get("a", prepare("again")) == ("a", None)
    assert cache.get("b", prepare("b")) == ("b", None) and made == ["a", "b"]
    assert cache.get("a", prepare("a2")) == ("a2", None)  # one set at a time: "a" was replaced by "b"


def test_a_record_without_a_validation_loss_says_why(tmp_path):
    import math

    lines = []
    assert math.isnan(harness.final_val_loss(tmp_path / "gs", lines.append))
    (line,) = lines
    assert line.startswith("  warning: no validation loss for the record:") and "has no training logs" in line
    logs = tmp_path / "gs" / "logs" / "version_0"
    logs.mkdir(parents=True)
    (logs / "metrics.csv").write_text("epoch,step,train/total_epoch\n0,3,0.5\n")
    assert math.isnan(harness.final_val_loss(tmp_path / "gs", lines.append))
    assert "logged no val/total" in lines[1]
    (logs / "metrics.csv").write_text("epoch,step,train/total_epoch,val/total\n0,3,0.5,\n0,3,,0.25\n")
    assert harness.final_val_loss(tmp_path / "gs", lines.append) == 0.25 and len(lines) == 2
