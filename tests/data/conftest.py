"""Fixtures shared by the dataset tests: a tiny generated dataset, and the MANO look-alike
(re-exported from the hand tests)."""

from __future__ import annotations

import pytest

from chord.data.generate import GenerateConfig, generate
from tests.hand.conftest import mano_fixture  # noqa: F401  (re-exported pytest fixture)

# Two cheap categories, 3 instances each (so each has train, val and test instances).
TINY = dict(
    categories=("box", "bottle"), instances=3, grasps=1, views=2, res=64, sdf_points=1000, grasp_preset="fast", seed=5
)


@pytest.fixture(scope="session")
def tiny_config() -> GenerateConfig:
    return GenerateConfig(**TINY)


@pytest.fixture(scope="session")
def tiny_dataset(tmp_path_factory, tiny_config):
    """A complete dataset made in-process with one worker."""
    root = tmp_path_factory.mktemp("comic") / "tiny"
    generate(root, tiny_config, workers=1, progress=False, log=lambda *_: None)
    return root
