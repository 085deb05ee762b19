"""Outputs: --out is checked before any work, results are moved into place whole, a failed run leaves nothing
and an earlier output survives it."""

from __future__ import annotations

import numpy as np
import pytest

from .conftest import one_error, run


@pytest.mark.parametrize("command", [
    ["data", "generate", "--preset", "fast", "--categories", "box", "--instances", "1"],
    ["eval", "chord", "--data", "DATA"],
    ["reconstruct", "IMAGE", "--category", "box"],
    ["demo"],
    ["train", "chord", "--data", "DATA"],
], ids=["data generate", "eval chord", "reconstruct", "demo", "train chord"])
def test_an_out_that_is_a_file_or_under_one_is_refused_first(tmp_path, fault_dataset, capsys, command):
    (tmp_path / "IMAGE").write_bytes(b"")
    command = [str(fault_dataset) if c == "DATA" else tmp_path / "IMAGE" if c == "IMAGE" else c for c in command]
    blocker = tmp_path / "a-file"
    blocker.write_text("keep me\n")
    code, out, err = run([*command, "--out", blocker], capsys)
    assert code == 2 and out == ""
    one_error(err, f"--out {blocker}: exists and is not a folder")
    code, out, err = run([*command, "--out", blocker / "sub"], capsys)
    assert code == 2 and out == ""
    one_error(err, f"{blocker} is a file, not a folder")
    assert blocker.read_text() == "keep me\n"


def test_a_folder_of_other_files_is_never_replaced(tmp_path, fault_dataset, capsys):
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "thesis.tex").write_text("precious\n")
    code, _, err = run(["eval", "chord", "--data", fault_dataset, "--out", mine, "--no-progress"], capsys)
    assert code == 2
    one_error(err, "a folder of other files (not an earlier chord output)")
    assert (mine / "thesis.tex").read_text() == "precious\n"


def test_a_failed_eval_leaves_no_partial_output_and_keeps_the_earlier_one(tmp_path, fault_dataset, capsys):
    from chord.io.atomic import OUTPUT_MARKER

    from .conftest import copy_of

    data = copy_of(fault_dataset, tmp_path / "data")
    out = tmp_path / "eval"
    out.mkdir()
    (out / OUTPUT_MARKER).write_text("chord eval chord\n")
    (out / "metrics.json").write_text("{}\n")  # an earlier run's result
    sample = data / "samples" / "box-00001-g00-v00.npz"
    d = dict(np.load(sample))
    d["K"] = d["K"] * np.nan
    np.savez_compressed(sample, **d)
    code, _, err = run(["eval", "chord", "--data", data, "--out", out, "--no-progress"], capsys)
    assert code == 2
    one_error(err, "corrupt sample box-00001-g00-v00", "K: 9 of 9 values are NaN or inf")
    assert (out / "metrics.json").read_text() == "{}\n" and not (out / "meshes").exists()
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".eval.")]
