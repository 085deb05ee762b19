"""report.html: local files only, one 3D view per example with the meshes in millimetres."""

from __future__ import annotations

import json
import re

import numpy as np
import trimesh
from PIL import Image

from chord.viz.report import mesh_trace, write_report


def test_a_trace_is_the_mesh_in_millimetres_with_y_and_z_flipped():
    box = trimesh.creation.box(extents=[0.02, 0.04, 0.06])
    box.apply_translation([0.0, 0.0, 0.5])
    t = mesh_trace(box, "object", (1.0, 0.0, 0.5))
    v = np.stack([t["x"], t["y"], t["z"]], axis=1)
    assert np.allclose(v, box.vertices * 1000 * [1, -1, -1], atol=0.01)
    assert np.array_equal(np.stack([t["i"], t["j"], t["k"]], axis=1), box.faces)
    assert t["color"] == "rgb(255,0,128)" and t["type"] == "mesh3d"


def test_the_page_references_only_files_beside_it(tmp_path):
    Image.new("RGB", (8, 8)).save(tmp_path / "in.png")
    ball = trimesh.creation.icosphere(subdivisions=1, radius=0.03)
    examples = [{"name": "a <mug>", "image": tmp_path / "in.png", "overlay": "in.png", "metrics": {"cd_mm2": 12.345},
                 "reference": {"cd_mm2": 20.0}, "mesh": ball, "hand": ball, "target": None},
                {"name": "b", "image": "in.png", "overlay": "in.png", "metrics": {}, "reference": None, "mesh": None,
                 "hand": ball, "target": ball, "note": "no object surface found"}]
    page = write_report(tmp_path, examples, title="t").read_text()
    assert (tmp_path / "plotly.min.js").stat().st_size > 1_000_000
    assert re.findall(r'src="([^"]+)"', page) == ["plotly.min.js", "in.png", "in.png", "in.png", "in.png"]
    assert "a &lt;mug&gt;" in page and "12.35" in page and "20.00" in page and "no surface found" in page
    scenes = json.loads(re.search(r"const scenes = (\{.*?\});\n", page).group(1))
    assert [[t["name"] for t in s] for s in scenes.values()] == [["reconstruction", "hand"], ["hand", "ground truth"]]
    assert len(scenes["view0"][0]["x"]) == len(ball.vertices)
