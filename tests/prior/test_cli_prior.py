"""`chord prior build / show` from the command line."""

from __future__ import annotations

import numpy as np
from PIL import Image

from chord.cli import main
from chord.prior import load_prior


def test_build_from_a_dataset_train_split_and_show(tiny_dataset, tmp_path, capsys):
    out = tmp_path / "box.prior"
    settings = tmp_path / "voxel.yaml"
    settings.write_text("resolution: 20\nsurface_samples: 20000\n")
    assert main(["prior", "build", "--category", "box", "--method", "voxel", "--data", str(tiny_dataset),
                 "--out", str(out), "--config", str(settings), "--set", "resolution=24", "--seed", "3",
                 "--no-progress"]) == 0
    prior = load_prior(out)
    # the resolved config is stored: the file, then the flag, then --set
    assert prior.metadata["config"] == {"resolution": 24, "truncation_voxels": 4.0, "surface_samples": 20000, "seed": 3,
                                        "align": "extent"}
    import json

    splits = json.loads((tiny_dataset / "manifest.json").read_text())["splits"]
    assert prior.metadata["training_instances"] == [i for i in splits["train"] if i.startswith("box")]
    assert not set(prior.metadata["training_instances"]) & set(splits["test"])
    png = tmp_path / "p.png"
    assert main(["prior", "show", str(out), str(out), "--out", str(png), "--tile", "64"]) == 0
    assert np.asarray(Image.open(png)).shape[1] == 4 + 2 * (64 + 4)


def test_bad_settings_and_categories_are_one_line_errors(tiny_dataset, tmp_path, capsys):
    args = ["prior", "build", "--method", "voxel", "--data", str(tiny_dataset), "--out", str(tmp_path / "x.prior")]
    assert main(args + ["--category", "box", "--set", "resolutoin=3"]) == 2
    assert capsys.readouterr().err == ("chord: error: resolutoin: Key 'resolutoin' not in 'VoxelConfig'. "
                                       "Did you mean: 'resolution'? (from --set resolutoin=3)\n")
    assert main(args + ["--category", "box", "--set", "resolution=abc"]) == 2
    assert "resolution: Value 'abc' of type 'str' could not be converted to Integer" in capsys.readouterr().err
    assert main(args + ["--category", "box", "--set", "resolution=4"]) == 2
    assert capsys.readouterr().err == "chord: error: resolution: must be >= 8, got 4\n"
    assert main(args + ["--category", "box", "--preset", "paper"]) == 2
    assert "the voxel prior has the presets ['cpu']" in capsys.readouterr().err
    assert main(args + ["--category", "mug"]) == 2
    assert "no mug instances in the train split" in capsys.readouterr().err
    assert not (tmp_path / "x.prior").exists()


def test_training_log_lines_reach_stderr_without_progress_bars(tiny_dataset, tmp_path):
    import subprocess
    import sys

    sets = ["epochs=40", "width=32", "latent_size=4", "layers=3", "latent_in=1", "samples_per_shape=256",
            "mesh_resolution=24", "log_every=20"]
    cmd = [sys.executable, "-m", "chord.cli", "prior", "build", "--category", "box", "--method", "deepsdf", "--data",
           str(tiny_dataset), "--out", str(tmp_path / "b.prior"), "--no-progress", "--checkpoint-dir", str(tmp_path)]
    for s in sets:
        cmd += ["--set", s]
    run = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stderr
    lines = [line for line in run.stderr.splitlines() if line.startswith("deepsdf epoch")]
    assert [line.split(":")[0] for line in lines] == ["deepsdf epoch 20/40", "deepsdf epoch 40/40"]
    assert "wrote" in run.stdout and (tmp_path / "b.prior").is_file()
