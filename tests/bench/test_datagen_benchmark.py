"""``benchmarks/datagen.py`` on a one-sample config: both measurements of this tree, and their counts."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

SCRIPT = Path(__file__).resolve().parents[2] / "benchmarks" / "datagen.py"


@pytest.mark.slow
def test_datagen_benchmark_measures_every_stage(tmp_path):
    out = tmp_path / "dg.json"
    run = subprocess.run([sys.executable, str(SCRIPT), "--no-baseline", "--categories", "box,knife", "--instances", "1",
                          "--grasps", "1", "--views", "2", "--res", "48", "--workers", "1", "--json", str(out)],
                         capture_output=True, text=True, timeout=600)
    assert run.returncode == 0, run.stderr[-2000:]
    assert "| this tree |" in run.stdout
    result = json.loads(out.read_text())["results"]["this tree"]
    assert result["total"]["samples"] == 2 * 1 * 1 * 2 and result["total"]["samples_per_s"] > 0
    stages = result["stages"]
    assert stages["instances"]["count"] == 2 and stages["grasps"]["count"] == 2 and stages["views"]["count"] == 4
    for s in stages.values():
        assert abs(s["per_s"] - s["count"] / s["seconds"]) <= 0.01 * s["per_s"] + 1e-3
