import subprocess
import sys

import numpy as np
from PIL import Image

from chord.cli import main
from chord.geometry.mesh import is_watertight
from chord.io.mesh import read_obj


def test_help_and_info(capsys):
    assert main([]) == 0
    assert "info" in capsys.readouterr().out
    assert main(["info"]) == 0
    out = capsys.readouterr().out
    assert "torch" in out and "hand model   open" in out and "gpu" in out


def test_console_script_help():
    r = subprocess.run([sys.executable, "-m", "chord.cli", "hand", "sheet", "--help"], capture_output=True, text=True)
    assert r.returncode == 0 and "--seed" in r.stdout and "--out" in r.stdout


def test_hand_sheet_writes_png(tmp_path, capsys):
    out = tmp_path / "sheet.png"
    assert main(["hand", "sheet", "--out", str(out), "--poses", "2", "--tile", "64"]) == 0
    img = Image.open(out)
    assert img.size[0] == 6 * (64 + 4) + 4
    assert np.asarray(img).std() > 10  # not blank


def test_hand_export_and_errors(tmp_path, capsys):
    out = tmp_path / "hand.obj"
    assert main(["hand", "export", "--out", str(out), "--pose", "random", "--shape", "1,0,-1"]) == 0
    v, f = read_obj(out)
    assert v.shape == (1609, 3) and is_watertight(f)
    capsys.readouterr()
    assert main(["hand", "sheet", "--out", str(tmp_path / "x.jpg")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("chord: error:") and len(err.strip().splitlines()) == 1
    assert main(["info", "--hand", "mano"]) == 0  # reports the backend as unavailable
    assert main(["hand", "export", "--hand", "mano", "--out", str(out)]) == 2
    assert "--mano-path" in capsys.readouterr().err
