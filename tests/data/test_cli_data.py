"""`chord data generate / check / show` from the command line."""

from __future__ import annotations

import shutil

import numpy as np
from PIL import Image

from chord.cli import main


def test_check_reports_ok_and_problems(tiny_dataset, tmp_path, capsys):
    assert main(["data", "check", str(tiny_dataset)]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].startswith(f"ok: {tiny_dataset}: 6 instances, 6 grasps, 12 samples")
    # the spread of the hand shapes: 6 grasps, each with its own hand
    assert lines[1].startswith("hand shapes: 6 grasps, coefficient SD ")
    assert 0.5 < float(lines[1].split("coefficient SD ")[1].split()[0]) < 1.5
    assert lines[2].startswith("hand lengths (wrist to middle fingertip): mean ")
    assert float(lines[2].split(" SD ")[1].split()[0]) > 1.0  # mm: the hands differ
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
    out = str(tmp_path / "d")
    assert main(["data", "generate", "--out", out, "--categories", "mug,teapot"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("chord: error: categories: unknown category 'teapot'") and "\n" not in err
    assert main(["data", "generate", "--out", out, "--views", "0"]) == 2
    assert capsys.readouterr().err == "chord: error: views: must be >= 1, got 0\n"
    assert main(["data", "generate", "--out", out, "--set", "view.max_tries=0"]) == 2
    assert capsys.readouterr().err == "chord: error: view.max_tries: must be >= 1, got 0\n"
    assert main(["data", "generate", "--out", out, "--set", "grasp.colour=3"]) == 2
    assert capsys.readouterr().err.startswith("chord: error: grasp.colour: Key 'colour' not in 'GraspSettings'")
    assert main(["data", "generate", "--out", out, "--set", "renderer=opengl"]) == 2
    assert capsys.readouterr().err == "chord: error: renderer: must be one of ['fast', 'blender'], got 'opengl'\n"
    assert main(["data", "generate", "--out", out, "--config", str(tmp_path / "none.yaml")]) == 2
    assert "none.yaml: no such config file" in capsys.readouterr().err
    assert not (tmp_path / "d").exists()
    assert main(["data", "check", str(tmp_path / "nothing")]) == 2  # bad input: one line, status 2
    assert capsys.readouterr().err == f"chord: error: {tmp_path / 'nothing'}: no such dataset folder\n"
    (tmp_path / "empty").mkdir()
    assert main(["data", "check", str(tmp_path / "empty")]) == 1  # a folder that is no dataset: its problems
    assert "manifest.json: missing file" in capsys.readouterr().out


def test_generate_takes_a_config_file_flags_and_overrides_in_order(tmp_path, capsys):
    from chord.config import to_dict
    from chord.data import comic_format as fmt

    settings = tmp_path / "tiny.yaml"
    settings.write_text("categories: [box]\ninstances: 2\nres: 48\nsdf_points: 500\nviews: 3\n"
                        "grasp:\n  close_iters: 20\n")
    out = tmp_path / "d"
    assert main(["data", "generate", "--out", str(out), "--preset", "fast", "--config", str(settings), "--views", "1",
                 "--grasps", "1", "--set", "grasp.settle_iters=2", "hand_shape_clip=1.5", "--workers", "1",
                 "--no-progress"]) == 0
    config = fmt.read_manifest(out)["config"]
    assert (config["categories"], config["instances"], config["res"], config["views"]) == (["box"], 2, 48, 1)
    assert config["grasp"] == {**config["grasp"], "approach_iters": 10, "close_iters": 20, "settle_iters": 2}
    assert config["hand_shape_clip"] == 1.5
    # resuming with other settings is refused, naming the fields
    assert main(["data", "generate", "--out", str(out), "--preset", "fast", "--config", str(settings)]) == 2
    err = capsys.readouterr().err
    assert "was made with a different config (grasp.settle_iters: 2 -> 5; grasps: 1 -> 2; hand_shape_clip: 1.5 -> 2.5; views: 1 -> 3)" in err
    assert to_dict  # the manifest holds plain values


def test_config_list_and_show(capsys, tmp_path):
    assert main(["config", "list"]) == 0
    names = [line.split()[0] for line in capsys.readouterr().out.splitlines()]
    assert {"data.default", "data.fast", "grasp.fast", "prior.deepsdf.paper", "prior.dit.cpu"} <= set(names)
    assert main(["config", "show", "prior.dit.paper"]) == 0
    text = capsys.readouterr().out
    assert "latent: 256  # Code length." in text and 'device: "cuda"' in text
    assert main(["config", "show", "data.fast", "--set", "view.max_tries=9", "--no-comments"]) == 0
    text = capsys.readouterr().out
    assert "  max_tries: 9\n" in text and "#" not in text and "  close_iters: 30\n" in text
    assert main(["config", "show", "data.nope"]) == 2
    assert "unknown preset 'data.nope'" in capsys.readouterr().err


def test_generate_flags_come_from_the_config_fields(capsys):
    import pytest

    from chord.config import field_docs
    from chord.data.generate import GenerateConfig

    with pytest.raises(SystemExit) as e:
        main(["data", "generate", "--help"])
    assert e.value.code == 0
    text = " ".join(capsys.readouterr().out.split())
    for name in ("instances", "grasps", "views", "res", "seed", "sdf_points"):
        doc = field_docs(GenerateConfig)[name]
        default = getattr(GenerateConfig(), name)
        assert f"--{name.replace('_', '-')}" in text and f"{doc} (config field {name}; default: {default})" in text
    assert "--preset {default,fast}" in text and "--config FILE.yaml" in text and "--set KEY=VALUE" in text
