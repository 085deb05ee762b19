"""Fixtures shared across the test tree."""

from __future__ import annotations

import os
from dataclasses import replace
from pathlib import Path

import pytest

from chord.data.generate import PRESETS, GenerateConfig, generate

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="session")
def bpy_python() -> Path:
    """The Python with bpy for the Cycles tests: ``$CHORD_BLENDER_PYTHON``, else the repo's
    ``.venv-blender`` (made by ``scripts/setup_blender.sh``); the tests skip without one."""
    from chord.render import blender

    candidate = os.environ.get(blender.ENV_VAR) or REPO / ".venv-blender" / "bin" / "python"
    if not Path(candidate).is_file():
        pytest.skip(f"no Blender Python: set {blender.ENV_VAR} or run scripts/setup_blender.sh to run the Cycles tests")
    try:
        return blender.blender_python(candidate)
    except (FileNotFoundError, ValueError) as e:
        pytest.skip(f"Blender Python unusable: {e}")


# A tiny generated dataset: two cheap categories, 3 instances each (train, val and test),
# one grasp each (each with its own hand shape), short grasp optimisations, one grasp try (the fast
# optimisation's grasps rarely pass the full plausibility test: more tries would only cost time).
TINY = dict(categories=("box", "bottle"), instances=3, grasps=1, views=2, res=64, sdf_points=1000, seed=5, grasp_tries=1)


@pytest.fixture(scope="session")
def tiny_config() -> GenerateConfig:
    return replace(PRESETS["fast"], **TINY)


@pytest.fixture(scope="session")
def tiny_dataset(tmp_path_factory, tiny_config):
    """A complete dataset made in-process with one worker."""
    root = tmp_path_factory.mktemp("comic") / "tiny"
    generate(root, tiny_config, workers=1, progress=False, log=lambda *_: None)
    return root


@pytest.fixture(scope="session")
def tiny_priors(tmp_path_factory):
    """Hand-made 'priors' of the tiny dataset's categories (a box and a cylinder), as DIT prior files."""
    import trimesh

    from chord.prior.base import save_prior

    folder = tmp_path_factory.mktemp("priors")
    save_prior(folder / "box_dit.prior", "dit", "box", trimesh.creation.box(extents=[0.08, 0.12, 0.05]), {}, {})
    save_prior(folder / "bottle_dit.prior", "dit", "bottle", trimesh.creation.cylinder(radius=0.03, height=0.2), {}, {})
    return folder


def tiny_chord_experiment(priors, epochs: int = 1):
    """CHORD's cpu experiment shrunk to seconds: 32^2 images, tiny G_N and G_S, batch 2. G_S has the shipped
    form: its decoder predicts a correction to the posed prior's SDF (``prior_residual``; a 24^3 prior grid)."""
    from chord.train.chord import PRESETS, ChordExperiment

    e = PRESETS["cpu"]
    t = replace(e.gn.train, epochs=epochs, batch_size=2, num_workers=0)
    return ChordExperiment(
        data=replace(e.data, priors=str(priors), image_size=32, sdf_points=64),
        gn=replace(e.gn, model=replace(e.gn.model, input_size=32, channels=4, downsamples=2, blocks=1), train=t),
        gs=replace(e.gs, model=replace(e.gs.model, input_size=32, width=16, anchors=16, shape_resolution=8,
                                       shape_channels=4, prior_residual=True, prior_grid=24), train=t))
