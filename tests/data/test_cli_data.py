"""`chord data generate / check / show` from the command line."""

from __future__ import annotations

import shutil

import numpy as np
from PIL import Image

from chord.cli import main


def test_check_reports_ok_and_problems(tiny_dataset, tmp_path, capsys):
    assert main(["data", "check", str(tiny_dataset)]) == 0
    out = capsys.readouterr().out
    assert out.startswith(f"ok: {tiny_dataset}: 6 instances, 6 grasps, 12 samples")
    broken = tmp_path / "broken"
    shutil.copytree(tiny_dataset, broken)
    victim = sorted((broken / "grasps").glob("*.npz"))[0]
    victim.unlink()
    assert main(["data", "check", str(broken), "--no-checksums"]) == 1
    captured = capsys.readouterr()
    assert f"problem: {victim}: missing file" in captured.out
    assert "has 1 problem(s)" in captured.err


def test_show_writes_a_contact_sheet(tiny_dataset, tmp_path, capsys):
    out = tmp_path / "sheet.png"
    assert main(["data", "show", str(tiny_dataset), "-n", "3", "--tile", "48", "--out", str(out)]) == 0
    sheet = np.asarray(Image.open(out))
    # 3 rows x 7 columns of 48 px tiles (+ 4 px padding, 14 px captions)
    assert sheet.shape == (4 + 3 * (48 + 14 + 4), 4 + 7 * (48 + 4), 3)
    assert main(["data", "show", str(tiny_dataset), "--split", "test", "-n", "99", "--out", str(out)]) == 0
    assert np.asarray(Image.open(out)).shape[0] == 4 + 4 * (128 + 14 + 4)  # the test split has 4 samples


def test_generate_rejects_bad_arguments_in_one_line(tmp_path, capsys):
    assert main(["data", "generate", "--out", str(tmp_path / "d"), "--categories", "mug,teapot"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("chord: error: unknown category 'teapot'") and "\n" not in err
    assert main(["data", "generate", "--out", str(tmp_path / "d"), "--views", "0"]) == 2
    assert "views must be at least 1" in capsys.readouterr().err
    assert main(["data", "check", str(tmp_path / "nothing")]) == 1
    assert "manifest.json: missing file" in capsys.readouterr().out
