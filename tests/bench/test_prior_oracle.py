"""``benchmarks/prior_oracle.py``: the per-axis scale fit recovers a known stretch, and the script runs."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import trimesh

from chord.metrics.chamfer import surface_points
from tests.bench import BENCHMARKS, load_benchmark

SCRIPT = BENCHMARKS / "prior_oracle.py"


def _module():
    return load_benchmark("prior_oracle")


def test_the_axis_scale_fit_recovers_a_known_stretch_and_shift():
    prior = trimesh.creation.capsule(height=0.08, radius=0.03)  # no symmetry that swaps the axes
    s_true, t_true = np.array([1.3, 0.8, 1.1]), np.array([0.01, -0.005, 0.02])
    target = trimesh.Trimesh(np.asarray(prior.vertices) * s_true + t_true, prior.faces)
    s, t = _module().fit_axis_scale(surface_points(prior, 3000), surface_points(target, 3000, seed=1))
    assert np.abs(s - s_true).max() < 0.03 and np.abs(t - t_true).max() < 1e-3


def test_the_script_reports_the_prior_and_the_scaled_prior(tiny_dataset):
    out = subprocess.run([sys.executable, str(SCRIPT), str(tiny_dataset), "--per-category", "1", "--split", "train"],
                         capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    lines = {line.split()[0]: line.split() for line in out.stdout.splitlines()[1:]}
    assert "overall" in lines
    prior_cd, scaled_cd = float(lines["overall"][2]), float(lines["overall"][3])
    assert scaled_cd < prior_cd  # the tiny dataset's instances are stretched versions of their category
