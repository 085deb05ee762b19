"""``benchmarks/realism.py`` on the tiny dataset: MediaPipe's figures, the JSON and the contact sheet; its
error figure checked against an independent projection of the true keypoints."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from chord.data import comic_format as fmt
from chord.recon.landmarks import default_bundle
from tests.bench import BENCHMARKS, load_benchmark

SCRIPT = BENCHMARKS / "realism.py"
needs_landmarker = pytest.mark.skipif(
    not default_bundle().is_file(), reason="needs the hand landmarker: chord setup landmarker (and mediapipe)")


def _module():
    return load_benchmark("realism")


def test_samples_are_picked_evenly_and_the_report_adds_up(tiny_dataset):
    mod = _module()
    ids = mod.pick_samples(tiny_dataset, 5)
    every = sorted(p.stem for p in (tiny_dataset / "samples").glob("*.npz"))
    assert len(ids) == 5 and ids[0] == every[0] and ids[-1] == every[-1]
    assert mod.pick_samples(tiny_dataset, 100) == every
    results = [mod.ImageResult("a", "box", True, 4.0, True, error_px_mapped=3.0),
               mod.ImageResult("b", "box", True, 10.0, False, error_px_mapped=6.0), mod.ImageResult("c", "bottle", False)]
    rep = mod.report_of("x", results)
    assert rep.detection_rate == pytest.approx(2 / 3, abs=1e-3) and rep.error_px_mean == 7.0
    assert rep.error_px_mapped_mean == 4.5 and rep.error_px_mapped_median == 4.5
    assert rep.right_rate == 0.5 and rep.error_px_right == 4.0
    assert rep.per_category["bottle"]["detection_rate"] == 0.0


class _FakeLandmarker:
    """Returns the true keypoints shifted by (3, 4) px: the benchmark's error must be 5 px."""

    def __init__(self, root):
        self.root = root

    def detect(self, rgb):
        from chord.recon.landmarks import HandLandmarks

        for p in sorted((self.root / "samples").glob("*.npz")):
            z = fmt.read_npz(p, ("rgb", "joints_cam", "K"))
            if np.array_equal(z["rgb"], rgb):
                uv = z["joints_cam"] @ z["K"].T
                return [HandLandmarks(uv[:, :2] / uv[:, 2:] + [3.0, 4.0], np.zeros((21, 3)), True, 0.9)]
        return []


def test_error_is_the_mean_keypoint_distance(tiny_dataset):
    rep = _module().measure(tiny_dataset, 4, landmarker=_FakeLandmarker(tiny_dataset))
    assert rep.detection_rate == 1.0 and rep.error_px_mean == pytest.approx(5.0, abs=1e-6)
    from chord.recon.landmarks import to_chord_keypoints

    first = rep.results[0]
    true = np.array(first.true_uv)
    expected = np.linalg.norm(to_chord_keypoints(true + [3.0, 4.0]) - true, axis=1).mean()
    assert first.error_px_mapped == pytest.approx(expected, abs=0.05) and abs(expected - 5.0) > 0.1


@needs_landmarker
def test_the_script_runs_on_a_tiny_dataset(tiny_dataset, tmp_path):
    out = subprocess.run([sys.executable, str(SCRIPT), str(tiny_dataset), "-n", "4", "--json", str(tmp_path / "r.json"),
                          "--sheet", str(tmp_path / "s.png")], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    assert "images, hand found in" in out.stdout
    rec = json.loads((tmp_path / "r.json").read_text())[0]
    assert rec["images"] == 4 and 0 <= rec["detection_rate"] <= 1 and len(rec["results"]) == 4
    from PIL import Image

    assert Image.open(tmp_path / "s.png").size == (8 * 64, 64)
