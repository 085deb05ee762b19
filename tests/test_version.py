"""The code version recorded with results: chord's version, and the checkout's commit and dirty flag as git
itself reports them."""

from __future__ import annotations

import json
import re
import shutil
import subprocess

import pytest

import chord
from chord.io.version import REPOSITORY, code_version


@pytest.mark.skipif(shutil.which("git") is None or not (REPOSITORY / ".git").exists(), reason="needs a git checkout")
def test_the_code_version_is_the_checkouts_commit_and_state():
    v = code_version()
    head = subprocess.run(["git", "-C", str(REPOSITORY), "rev-parse", "HEAD"], capture_output=True, text=True).stdout
    status = subprocess.run(["git", "-C", str(REPOSITORY), "diff", "--quiet", "HEAD"]).returncode
    assert v["chord"] == chord.__version__ and re.fullmatch(r"[0-9a-f]{40}", v["commit"])
    assert v["commit"] == head.strip() and v["dirty"] is (status != 0)


def test_a_dataset_manifest_records_the_code(tmp_path):
    from chord.data.generate import PRESETS, base_manifest

    manifest = base_manifest(PRESETS["fast"])
    assert manifest["code"] == code_version()
    assert json.loads(json.dumps(manifest))["code"] == code_version()  # JSON-ready
