"""Fixtures of the fault-injection suite: one tiny dataset (two box instances, one view each, 32 px),
made by two shard runs into one folder (so it has shard records as well as SHA256SUMS), copied for
every test that damages it; and the helpers that read what a command printed."""

from __future__ import annotations

import shutil
from dataclasses import replace
from pathlib import Path

import pytest

from chord.data.generate import PRESETS, GenerateConfig

FAULT = dict(categories=("box",), instances=2, grasps=1, views=1, res=32, sdf_points=200, seed=3, grasp_tries=1)


@pytest.fixture(scope="session")
def fault_config() -> GenerateConfig:
    return replace(PRESETS["fast"], **FAULT)


@pytest.fixture(scope="session")
def fault_config_file(tmp_path_factory, fault_config) -> Path:
    """The config as a YAML file: ``chord data generate --preset fast --config FILE`` remakes the dataset."""
    from chord.config import to_yaml

    path = tmp_path_factory.mktemp("faultcfg") / "data.yaml"
    path.write_text(to_yaml(fault_config))
    return path


@pytest.fixture(scope="session")
def fault_dataset(tmp_path_factory, fault_config) -> Path:
    """The pristine dataset (never modified: tests damage a :func:`copy_of` it)."""
    from chord.data.shards import Shard, generate_shard

    root = tmp_path_factory.mktemp("faultdata") / "comic"
    for k in (1, 2):
        generate_shard(root, fault_config, Shard(k, 2), progress=False, log=lambda *_: None)
    return root


@pytest.fixture
def dataset(fault_dataset, tmp_path) -> Path:
    """A fresh copy of the fault dataset to damage."""
    return copy_of(fault_dataset, tmp_path / "comic")


def copy_of(src: Path, dest: Path) -> Path:
    shutil.copytree(src, dest)
    return dest


def run(argv: list[str], capsys) -> tuple[int, str, str]:
    """``chord ARGV`` in this process: (exit status, stdout, stderr)."""
    from chord.cli import main

    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


def one_error(err: str, *expected: str) -> str:
    """The single ``chord: error:`` line of ``err`` (asserting there is exactly one, on one line, no traceback,
    holding every ``expected`` text); returns it."""
    assert "Traceback" not in err, err
    lines = [line for line in err.splitlines() if line.startswith("chord: error:")]
    assert len(lines) == 1, err
    for text in expected:
        assert text in lines[0], lines[0]
    return lines[0]


def data_files(root: Path) -> dict[str, bytes]:
    """Every data file of a dataset folder (instances, grasps, samples) by relative path, with its bytes."""
    return {str(p.relative_to(root)): p.read_bytes() for sub in ("instances", "grasps", "samples")
            for p in sorted((Path(root) / sub).glob("*.npz"))}
