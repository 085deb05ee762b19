"""Bar charts: drawn (bars in the series' colours, the size as documented), checked inputs."""

from __future__ import annotations

import numpy as np
import pytest
from PIL import Image

from chord.viz.charts import DPI, PANEL_HEIGHT, Bars, bar_chart, bar_charts, panel_width

C0, C1 = np.array([31, 119, 180]), np.array([255, 127, 14])  # matplotlib's first two series colours


def pixels_of(img: np.ndarray, rgb: np.ndarray) -> int:
    return int((np.abs(img.astype(int) - rgb).sum(-1) < 20).sum())


def test_bar_chart_draws_every_series(tmp_path):
    path = bar_chart(["mug", "bottle", "box"], {"dense": [0.9, 0.8, 1.0], "coarse-to-fine": [0.3, 0.2, float("nan")]},
                     "surface extraction", "seconds", tmp_path / "sub" / "bars.png",
                     labels={"coarse-to-fine": ["3.0x", "4.0x", "n/a"]})
    assert path == tmp_path / "sub" / "bars.png"
    img = np.asarray(Image.open(path).convert("RGB"))
    panel = Bars(["mug", "bottle", "box"], {"dense": [], "coarse-to-fine": []})
    assert img.shape[1] == round(panel_width(panel) * DPI)
    assert img.shape[0] == round(PANEL_HEIGHT * DPI)  # the title is the panel's, the legend in it
    assert img.std() > 20
    dense, c2f = pixels_of(img, C0), pixels_of(img, C1)
    assert dense > 1000 and c2f > 200
    assert 2 < dense / c2f < 8  # three bars of ~0.9 against two of ~0.25 (the NaN draws none)
    assert not list(path.parent.glob(".bars*"))


def test_log_bars_and_panels_side_by_side(tmp_path):
    panels = [Bars(["a", "b"], {"x": [1.0, 2.0], "y": [3.0, 4.0]}, "seconds", "s"),
              Bars(["a", "b"], {"x": [10.0, 1e5], "y": [20.0, 3e5]}, "queries", "points", log=True,
                   lines={"budget": 1e4})]
    img = np.asarray(Image.open(bar_charts(panels, tmp_path / "two.png", "title")).convert("RGB"))
    assert img.shape[1] == round(2 * panel_width(panels[0]) * DPI)
    assert pixels_of(img, C0) > 500 and pixels_of(img, C1) > 500


def test_mismatched_lengths_are_refused(tmp_path):
    with pytest.raises(ValueError, match="series 'dense' has 2 values for 3 groups"):
        bar_chart(["a", "b", "c"], {"dense": [1.0, 2.0]}, "t", "s", tmp_path / "x.png")
    with pytest.raises(ValueError, match="labels 'dense' has 1 values for 2 groups"):
        bar_chart(["a", "b"], {"dense": [1.0, 2.0]}, "t", "s", tmp_path / "x.png", labels={"dense": ["1"]})
    with pytest.raises(ValueError, match="not drawn"):
        bar_chart(["a"], {"dense": [1.0]}, "t", "s", tmp_path / "x.png", labels={"other": ["1"]})
    with pytest.raises(ValueError, match="at least one group"):
        bar_chart([], {}, "t", "s", tmp_path / "x.png")
    with pytest.raises(ValueError, match="at least one panel"):
        bar_charts([], tmp_path / "x.png")
    assert not (tmp_path / "x.png").exists()
