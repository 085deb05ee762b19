"""Fixtures shared across the test tree."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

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
