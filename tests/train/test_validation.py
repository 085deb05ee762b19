"""A run's validation samples: made when the val split has some, a warning naming the reason when not, and no other
error taken for a missing split."""

from __future__ import annotations

import json
import logging

import pytest

from chord.train.validation import validation_samples


def _dataset(tmp_path, tiny_dataset, val: list[str]):
    root = tmp_path / "data"
    root.mkdir()
    manifest = json.loads((tiny_dataset / "manifest.json").read_text())
    manifest["splits"]["val"] = val
    (root / "manifest.json").write_text(json.dumps(manifest))
    return root


def test_an_empty_val_split_warns_with_its_reason_and_any_other_error_is_raised(tiny_dataset, tmp_path, caplog):
    manifest = json.loads((tiny_dataset / "manifest.json").read_text())
    val = manifest["splits"]["val"]
    assert {i.rsplit("-", 1)[0] for i in val} == {"box", "bottle"}
    assert validation_samples(tiny_dataset, ["box"], "G_S", lambda: "made") == "made"
    assert validation_samples(tiny_dataset, [], "G_S", lambda: "made") == "made"  # no categories: any
    only_bottles = _dataset(tmp_path, tiny_dataset, [i for i in val if i.startswith("bottle")])
    with caplog.at_level(logging.WARNING, logger="chord.train.validation"):
        assert validation_samples(only_bottles, ["box"], "stage gs", lambda: "made") is None
    (record,) = caplog.records
    assert "no validation for stage gs: the dataset's val split has no instances of box" in record.getMessage()

    def broken():
        raise ValueError("the dataset's 64^2 images cannot be reduced to 48^2 by an integer factor")

    with pytest.raises(ValueError, match="cannot be reduced"):  # a real error is not a missing split
        validation_samples(tiny_dataset, ["box"], "G_S", broken)
