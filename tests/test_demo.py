"""``chord demo`` on a tiny run: generated examples, reconstructions, metrics, report.html."""

from __future__ import annotations

import json
import re
import shutil

import pytest
import torch

from chord.cli import main
from chord.train.chord import train_chord
from tests.conftest import tiny_chord_experiment


@pytest.fixture(scope="module")
def prior_run(tiny_dataset, tiny_priors, tmp_path_factory):
    """A tiny G_N + residual G_S run whose decoder correction is zeroed: G_S returns the posed prior."""
    from dataclasses import replace

    e = tiny_chord_experiment(tiny_priors)
    e = replace(e, gs=replace(e.gs, model=replace(e.gs.model, prior_residual=True, prior_grid=24)))
    run = tmp_path_factory.mktemp("demorun") / "run"
    train_chord(tiny_dataset, run, e, progress=False)
    path = run / "gs" / "checkpoints" / "last.ckpt"
    ck = torch.load(path, map_location="cpu", weights_only=True)
    for k in [k for k in ck["state_dict"] if k.startswith("network.decoder.l5.")]:
        ck["state_dict"][k] = torch.zeros_like(ck["state_dict"][k])
    torch.save(ck, path)
    (run / "gs" / "checkpoints" / "best.ckpt").unlink(missing_ok=True)
    return run


@pytest.fixture(scope="module")
def demo(prior_run, tmp_path_factory):
    """One demo run (both tiny categories) and what it printed."""
    import contextlib
    import io
    import os

    here = tmp_path_factory.mktemp("demo")
    printed, cwd = io.StringIO(), os.getcwd()
    os.chdir(here)  # a relative --out, as a user types it
    try:
        with contextlib.redirect_stdout(printed):
            assert main(["demo", "--out", "demo", "--ckpt", str(prior_run), "--no-progress",
                         "--workers", "1", "--set", "res=64", "categories=box,bottle"]) == 0
    finally:
        os.chdir(cwd)
    return here / "demo", printed.getvalue()


def test_demo_writes_the_report_and_reconstructs_the_prior_of_a_zero_correction(demo):
    out, text = demo
    assert "report.html" in text and "| overall |" in text
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["model"]["samples"] == 2 and metrics["no_surface"] == 0 and metrics["config"]["pose"] == "gt"
    for c in ("box", "bottle"):  # the mesh is the posed prior (its 24^3 grid, marched at 64^3): the reference's CD
        got, ref = (metrics[k]["per_category"][c]["cd_mm2"]["mean"] for k in ("model", "reference"))
        assert got == pytest.approx(ref, rel=0.25, abs=5.0)
    page = (out / "report.html").read_text()
    assert page.count('class="view"') == 2 and '<script src="plotly.min.js">' in page and "http" not in page
    sources = re.findall(r'src="([^"]+)"', page)
    assert len(sources) == 5 and all((out / src).is_file() for src in sources)  # the script and 2 x 2 images
    assert (out / "plotly.min.js").stat().st_size > 1_000_000
    # written whole into a temporary folder, then moved into place (a rerun replaces it, a failed run leaves none)
    assert (out / ".chord-output").read_text() == "chord demo\n"
    assert not [p for p in out.parent.iterdir() if p.name.startswith(".demo.")]
    assert json.dumps(metrics).count(".partial") == 0
    for folder in [p for p in out.iterdir() if p.is_dir() and p.name not in ("examples", "meshes")]:
        assert {f.name for f in folder.iterdir()} >= {"input.png", "overlay.png", "two_views.png", "object.ply",
                                                       "object.obj", "hand.ply", "hand.obj"}


def test_demo_refuses_a_category_the_weights_do_not_know(prior_run, tmp_path, capsys):
    assert main(["demo", "--out", str(tmp_path / "d"), "--ckpt", str(prior_run), "--no-progress",
                 "--set", "categories=mug"]) == 2
    assert "the weights know no mug (they have bottle, box)" in capsys.readouterr().err


@pytest.mark.skipif(shutil.which("chromium") is None, reason="needs Debian's chromium")
def test_the_report_draws_its_3d_view_in_headless_chromium(demo, tmp_path):
    from tests.browser import load_page

    shot, errors = load_page(demo[0] / "report.html", tmp_path / "shot.png", size=(1200, 500))
    assert errors == []
    view = shot[120:480, 560:980]  # the 3D view's area: drawn meshes, not a blank page
    assert (view.std(axis=(0, 1)) > 10).any()


@pytest.mark.skipif(shutil.which("chromium") is None, reason="needs Debian's chromium")
def test_the_browser_check_sees_a_page_error(tmp_path):
    from tests.browser import load_page

    (tmp_path / "bad.html").write_text("<html><body><script>notDefined();</script></body></html>")
    _, errors = load_page(tmp_path / "bad.html", tmp_path / "bad.png", size=(200, 100))
    assert len(errors) == 1 and "Uncaught ReferenceError: notDefined is not defined" in errors[0]


def test_the_default_settings_copy_the_shipped_examples(tmp_path):
    from dataclasses import replace

    from chord.demo import DemoConfig, example_config, make_examples, shipped_examples
    from chord.objects.categories import category_names

    config = example_config(DemoConfig(), category_names())
    lines = []
    assert make_examples(tmp_path / "ex", config, log=lines.append) == "shipped"
    assert sorted(p.name for p in (tmp_path / "ex" / "samples").iterdir()) == [
        f"{c}-00000-g00-v00.npz" for c in sorted(category_names())]
    assert "6 shipped example images" in lines[0]
    assert shipped_examples(replace(config, seed=1)) is None  # other settings generate their own
    assert shipped_examples(example_config(DemoConfig(), ["mug"])) is None


def test_the_shipped_examples_are_what_the_generator_makes(tmp_path):
    """Regenerating one category gives the shipped sample (generation is per instance and seeded).

    Bit for bit only within one set of library versions: another numpy/scipy/torch build moves the grasp
    optimisation's floats by ~1e-5, which flips a handful of pixels by one grey level. A changed generator
    (another instance, grasp or view) moves them by orders of magnitude more than the tolerances here.
    """
    import numpy as np

    from chord.data.generate import generate
    from chord.demo import SHIPPED_EXAMPLES, DemoConfig, example_config

    generate(tmp_path / "knife", example_config(DemoConfig(), ["knife"]), workers=1, progress=False, log=lambda _: None)
    name = "knife-00000-g00-v00.npz"
    made, shipped = np.load(tmp_path / "knife" / "samples" / name), np.load(SHIPPED_EXAMPLES / "samples" / name)
    rgb_diff = np.abs(made["rgb"].astype(int) - shipped["rgb"].astype(int))
    assert rgb_diff.max() <= 1 and (rgb_diff > 0).mean() < 1e-3
    assert np.array_equal(made["hand_shape"], shipped["hand_shape"])
    for key, atol in (("obj_depth", 1e-4), ("hand_pose", 1e-4), ("hand_transl", 1e-5), ("T_cam_obj", 1e-5), ("K", 1e-2)):
        np.testing.assert_allclose(made[key], shipped[key], rtol=0, atol=atol, err_msg=key)
