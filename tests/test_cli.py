import ast
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from chord.cli import main
from chord.geometry.mesh import is_watertight
from chord.io.mesh import read_obj, write_obj


def test_help_and_info(capsys, monkeypatch):
    import torch

    assert main([]) == 0
    assert "info" in capsys.readouterr().out
    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    assert main(["info"]) == 0
    out = capsys.readouterr().out
    assert f"torch        {torch.__version__}" in out and "hand model   open (1609 vertices" in out
    assert "gpu          none visible (CPU only)" in out
    # a visible GPU is named (what `chord info` is for: is the GPU the run will use seen at all?)
    monkeypatch.setattr(torch.cuda, "is_available", lambda: True)
    monkeypatch.setattr(torch.cuda, "device_count", lambda: 2)
    monkeypatch.setattr(torch.cuda, "get_device_name", lambda i: f"Test GPU {i}")
    assert main(["info"]) == 0
    assert "gpu          yes: Test GPU 0, Test GPU 1" in capsys.readouterr().out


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
    # this grasp holds: it passes the quality rule and the simulation leaves the knife in the hand
    assert rec["simulation"]["object_parts"] >= 1 and rec["simulation"]["displacement_cm"] < 2.0
    assert rec["quality"]["plausible"] is True and rec["plausible"] is True


@pytest.mark.parametrize("quality, stable, plausible", [
    (True, True, True), (True, False, False), (False, True, False), (True, None, True), (False, None, False)],
    ids=["both", "falls out", "bad contact", "no sim, good", "no sim, bad"])
def test_a_grasp_is_plausible_only_when_its_quality_and_its_simulation_pass(quality, stable, plausible):
    from types import SimpleNamespace

    from chord.grasp.runs import grasp_record

    q = SimpleNamespace(plausible=quality, penetration_depth_mm=1.0, intersection_volume_cm3=0.5,
                        contact_fingers=("thumb", "index"), opposition_deg=120.0, to_dict=lambda: {})
    grasp = SimpleNamespace(quality=q, template="t", pose=np.zeros((16, 3)), shape=np.zeros(10), transl=np.zeros(3))
    sim = None if stable is None else SimpleNamespace(displacement_cm=0.5 if stable else 9.0, rotation_deg=1.0,
                                                      stable=stable, object_parts=1)
    record, line, _ = grasp_record(grasp, SimpleNamespace(backend="open"), 0, "k", "k_object.obj", sim)
    assert record["plausible"] is plausible and line.endswith(f"plausible {plausible}")
    assert ("simulation" in record) == (stable is not None)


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
    # the handle found from the geometry is the one chef_knife() builds: 11 cm (its rounded box), within a bin
    found = re.search(r"^chef\.obj: knife: handle (\d+\.\d) cm long", printed, re.MULTILINE)
    assert found and float(found.group(1)) == pytest.approx(11.0, abs=0.5) and "simulation displacement" in printed
    data = json.loads((out / "grasps.json").read_text())
    note = data["mesh"]["anchor_notes"][0]
    assert note.startswith(f"knife: handle {found.group(1)} cm long") and f"chef.obj: {note}\n" in printed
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


# ----------------------------------------------------------------------------- the command table


CLI_DIR = Path(__file__).resolve().parents[1] / "chord" / "cli"
MAX_MODULE_LINES = 500
MAX_FUNCTION_LINES = 80


def oversized(source: str, name: str = "<source>") -> list[str]:
    """A module over :data:`MAX_MODULE_LINES` lines and every function (or method) over
    :data:`MAX_FUNCTION_LINES` lines, decorators included, as ``"NAME: N lines"``."""
    found = []
    lines = len(source.splitlines())
    if lines > MAX_MODULE_LINES:
        found.append(f"{name}: {lines} lines")
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            start = min([node.lineno, *(d.lineno for d in node.decorator_list)])
            if node.end_lineno - start + 1 > MAX_FUNCTION_LINES:
                found.append(f"{name}:{node.name}: {node.end_lineno - start + 1} lines")
    return found


def test_the_cli_modules_and_their_functions_are_small():
    modules = sorted(CLI_DIR.glob("*.py"))
    assert len(modules) >= 8
    assert [p for m in modules for p in oversized(m.read_text(), m.name)] == []


def test_the_size_check_sees_a_long_function_and_a_long_module():
    body = "\n".join(f"    x{i} = {i}" for i in range(MAX_FUNCTION_LINES - 1))
    assert oversized(f"def fits():\n{body}\n") == []  # 80 lines
    assert oversized(f"@decorated\ndef too_long():\n{body}\n") == ["<source>:too_long: 81 lines"]
    nested = "class C:\n    def method(self):\n" + "\n".join("    " + line for line in body.splitlines()) + "\n        y = 0\n"
    assert oversized(nested) == ["<source>:method: 81 lines"]
    assert oversized("x = 1\n" * (MAX_MODULE_LINES + 1), "m.py") == ["m.py: 501 lines"]


def _subparsers(parser):
    import argparse

    return next((a for a in parser._actions if isinstance(a, argparse._SubParsersAction)), None)


def _leaf_parsers(parser, path=()):
    """(words, parser) of every command of the full parser."""
    sub = _subparsers(parser)
    if sub is None:
        yield path, parser
        return
    for name, child in sub.choices.items():
        yield from _leaf_parsers(child, (*path, name))


def test_every_command_is_registered_once_and_explains_every_flag(capsys):
    from chord.cli.registry import build_parser, load_commands

    commands = load_commands()
    paths = [c.path for c in commands]
    assert len(paths) == len(set(paths)) == 25
    leaves = dict(_leaf_parsers(build_parser()))
    assert set(leaves) == set(paths)  # every command of the parser is one registered command, and back
    for path, parser in leaves.items():
        for action in parser._actions:
            if action.option_strings and action.dest != "help":
                assert (action.help or "").strip(), f"chord {' '.join(path)} {action.option_strings[0]} has no help"
    for path in paths:  # and each `chord CMD --help` builds and prints
        with pytest.raises(SystemExit) as e:
            main([*path, "--help"])
        assert e.value.code == 0 and f"usage: chord {' '.join(path)}" in capsys.readouterr().out


def test_a_command_registered_in_one_place_gets_its_parser_handler_and_presets(monkeypatch, capsys):
    from dataclasses import dataclass

    from chord.cli import registry
    from chord.config import Config, setting

    @dataclass(frozen=True)
    class Knobs(Config):
        """Test settings."""

        turns: int = setting(1, ge=0, le=9)
        """How many turns."""

    monkeypatch.setattr(registry, "COMMANDS", list(registry.load_commands()))
    monkeypatch.setitem(registry.GROUPS, "toy", "a test group")  # registry.group("toy", ...), undone after the test
    seen = []
    registry.command("toy spin", help="spin a toy", arguments=lambda p: p.add_argument("--fast", action="store_true",
                                                                                       help="faster"),
                     settings=registry.Settings(lambda: {"slow": Knobs(), "quick": Knobs(turns=5)}, "slow", "toy",
                                                flags=("turns",)))(
        lambda args: seen.append((args.fast, registry.resolve_config(args))) or 0)
    assert main(["toy", "spin", "--preset", "quick", "--fast"]) == 0
    assert main(["toy", "spin", "--turns", "7"]) == 0
    assert seen == [(True, Knobs(turns=5)), (False, Knobs(turns=7))]
    assert {k: v for k, v in registry.all_presets().items() if k.startswith("toy.")} == {
        "toy.slow": Knobs(), "toy.quick": Knobs(turns=5)}
    capsys.readouterr()
    with pytest.raises(SystemExit) as e:  # a group alone shows its help
        main(["toy"])
    assert e.value.code == 0 and "spin       spin a toy" in capsys.readouterr().out


def test_bench_presets_are_named_configs_and_bench_takes_set(tmp_path, monkeypatch, capsys):
    import chord.bench.harness as harness

    assert main(["config", "list"]) == 0
    listed = capsys.readouterr().out
    assert all(re.search(rf"^bench\.{p} +BenchPreset ", listed, re.MULTILINE) for p in ("tiny", "cpu", "paper"))
    assert main(["config", "show", "bench.tiny", "--no-comments"]) == 0
    assert "limit: 2" in capsys.readouterr().out
    given = []

    def run_table(table, data, out, preset, *args, **kwargs):
        given.append(preset)
        raise ValueError("stopped by the test")

    monkeypatch.setattr(harness, "run_table", run_table)
    base = ["bench", "--table", "B", "--data", str(tmp_path), "--out", str(tmp_path / "b"), "--preset", "tiny"]
    assert main(base) == 2 and main([*base, "--set", "eval.limit=5", "experiment.gs.train.epochs=3"]) == 2
    assert given[0] == "tiny"  # unchanged: run by its name
    assert given[1].eval.limit == 5 and given[1].experiment.gs.train.epochs == 3
    assert given[1].experiment.gn == harness.PRESETS["tiny"].experiment.gn  # the rest is the tiny preset's


def test_the_hand_json_of_reconstruct_is_not_the_hand_backend(tmp_path, capsys):
    with pytest.raises(SystemExit) as e:  # --hand is a backend elsewhere; here it names nothing
        main(["reconstruct", "x.png", "--category", "box", "--hand", "h.json", "--out", str(tmp_path / "o")])
    assert e.value.code == 2 and "--hand-json" in capsys.readouterr().err
    (tmp_path / "h.json").write_text('{"hand_pose": [0, 1]}')
    Image.new("RGB", (32, 32)).save(tmp_path / "x.png")
    assert main(["reconstruct", str(tmp_path / "x.png"), "--category", "box", "--hand-json", str(tmp_path / "h.json"),
                 "--object-pose", str(tmp_path / "h.json"), "--out", str(tmp_path / "o")]) == 2
    assert "h.json: 'hand_pose' must have shape [16, 3], got [2]" in capsys.readouterr().err
