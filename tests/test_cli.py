import subprocess
import sys

import numpy as np
import pytest
from PIL import Image

from chord.cli import main
from chord.geometry.mesh import is_watertight
from chord.io.mesh import read_obj, write_obj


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


def test_objects_sample_writes_meshes_params_and_sheet(tmp_path, capsys):
    import json

    out = tmp_path / "boxes"
    assert main(["objects", "sample", "--category", "box", "-n", "3", "--seed", "4", "--out", str(out), "--tile", "48"]) == 0
    meta = json.loads((out / "instances.json").read_text())
    assert meta["category"] == "box" and meta["symmetry"] == "discrete"
    assert [r["seed"] for r in meta["instances"]] == [4, 5, 6]
    for rec in meta["instances"]:
        v, f = read_obj(out / rec["file"])
        assert is_watertight(f)
        np.testing.assert_allclose(v.max(0) - v.min(0), rec["extents_m"], atol=2e-6)
    sheet = np.asarray(Image.open(out / "contact_sheet.png"))
    assert sheet.shape[1] == 3 * (48 + 4) + 4 and sheet.std() > 10


def test_objects_and_grasp_reject_unknown_category(tmp_path, capsys):
    assert main(["objects", "sample", "--category", "cup", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "unknown category 'cup'" in err and "trigger_sprayer" in err
    assert main(["grasp", "--category", "spoon", "--out", str(tmp_path)]) == 2
    assert list(tmp_path.iterdir()) == []


def test_grasp_writes_hand_object_and_figures(tmp_path, capsys):
    import json

    out = tmp_path / "g"
    assert main(["grasp", "--category", "knife", "-n", "1", "--seed", "1", "--out", str(out)]) == 0
    rec = json.loads((out / "grasps.json").read_text())["grasps"][0]
    hand_v, _ = read_obj(out / rec["hand"])
    assert hand_v.shape == (1609, 3) and np.asarray(rec["pose"]).shape == (16, 3)
    assert rec["quality"]["penetration_depth_mm"] <= 5.0 and rec["quality"]["n_contact_fingers"] >= 3
    assert (out / "contact_sheet.png").exists()
    assert rec["simulation"]["object_parts"] >= 1 and rec["plausible"] == (
        rec["quality"]["plausible"] and rec["simulation"]["displacement_cm"] <= 2.0)


def test_grasp_of_an_imported_mesh_uses_its_category_template(tmp_path, capsys):
    import json

    from chord.objects.example_meshes import chef_knife

    knife = chef_knife()
    turned = knife.vertices @ np.array([[0, 0, 1.0], [0, 1, 0], [-1, 0, 0]]).T * 1000  # handle along +z, in mm
    write_obj(tmp_path / "chef.obj", turned, knife.faces)
    out = tmp_path / "g"
    assert main(["grasp", "--category", "knife", "--mesh", str(tmp_path / "chef.obj"), "-n", "1", "--preset", "fast",
                 "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "chef.obj: knife: handle 11." in printed and "simulation displacement" in printed
    data = json.loads((out / "grasps.json").read_text())
    assert data["mesh"]["anchor_notes"][0].startswith("knife: handle 11.")
    rec = data["grasps"][0]
    assert rec["template"] == "knife handle power grasp" and rec["object"] == "chef_object.obj"
    obj_v, _ = read_obj(out / rec["object"])
    hand_v, _ = read_obj(out / rec["hand"])
    assert np.ptp(obj_v[:, 0]) == pytest.approx(0.30, abs=1e-3)  # canonical x: the knife's length
    assert hand_v[:, 0].mean() < 0  # the hand is on the handle (-x), not the blade
    assert main(["grasp", "--category", "knife", "--mesh", str(tmp_path / "none.obj"), "--out", str(out)]) == 2
    assert "mesh file not found" in capsys.readouterr().err
    assert main(["grasp", "--category", "knife", "--up", "+z", "--out", str(out)]) == 2
    assert "--up, --front and --units apply to --mesh only" in capsys.readouterr().err
