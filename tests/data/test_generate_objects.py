"""chord data generate --objects: imported meshes (OBJ, PLY, STL) beside procedural instances."""

import json
import shutil
from dataclasses import replace

import numpy as np
import pytest
import trimesh

from chord.data import comic_format as fmt
from chord.data.check import check_dataset
from chord.data.generate import PRESETS, generate
from chord.objects.example_meshes import write_example_meshes


@pytest.fixture(scope="module")
def library(tmp_path_factory):
    """The example library's boxes (OBJ with a missing face, STL in mm), a PLY box in cm, and a
    broken file: the test's own folder of meshes."""
    examples = tmp_path_factory.mktemp("examples")
    write_example_meshes(examples)
    root = tmp_path_factory.mktemp("library")
    shutil.copytree(examples / "box", root / "box")  # tea.obj (a face missing, m), cereal.stl (mm)
    trimesh.creation.box(extents=(6.0, 16.0, 4.0)).export(root / "box" / "soap.ply")
    (root / "box" / "zz_broken.stl").write_bytes(b"solid nothing\nendsolid nothing\n")
    return root


def config(library, **kw):
    return replace(PRESETS["fast"], **{"categories": ("box",), "instances": 1, "grasps": 1, "views": 1, "res": 32,
                                       "sdf_points": 500, "grasp_tries": 1, "objects": str(library), **kw})


def test_imported_meshes_are_split_grasped_and_rendered_beside_procedural_ones(library, tmp_path):
    log = []
    manifest = generate(tmp_path / "d", config(library), workers=1, progress=False, log=log.append)
    assert "chord data generate: skipped box/zz_broken.stl (box): " in "\n".join(log)
    assert [r["file"] for r in manifest["skipped_objects"]] == ["box/zz_broken.stl"]
    objects = manifest["objects"]
    assert {iid: o["file"] for iid, o in objects.items()} == {
        "box-00001": "box/cereal.stl", "box-00002": "box/soap.ply", "box-00003": "box/tea.obj"}
    assert objects["box-00001"]["units"] == "mm" and objects["box-00002"]["units"] == "cm"
    assert "filled 1 of 1 holes with 1 faces" in objects["box-00003"]["report"]
    assert any("wider than a hand spans" in n for n in objects["box-00001"]["anchor_notes"])
    splits = manifest["splits"]
    assert sorted(sum(splits.values(), [])) == [f"box-0000{i}" for i in range(4)]  # procedural 0, imported 1-3
    assert len(splits["test"]) == 1 and len(splits["val"]) == 1
    # the imported instance file holds the imported mesh, in the canonical frame (y longest, z shortest)
    soap = fmt.read_npz(tmp_path / "d" / "instances" / "box-00002.npz", fmt.INSTANCE_ARRAYS)
    np.testing.assert_allclose(np.ptp(soap["vertices"], axis=0), [0.06, 0.16, 0.04], atol=1e-6)
    grasp = fmt.read_npz(tmp_path / "d" / "grasps" / "box-00002-g00.npz", ("template",))
    assert str(grasp["template"]) == "box side grasp"  # the category's template, from the estimated sizes
    report = check_dataset(tmp_path / "d")
    assert report.ok, report.problems
    assert json.loads((tmp_path / "d" / "manifest.json").read_text())["status"] == "complete"

    # a mesh changed on disk: the dataset is not resumed with it
    trimesh.creation.box(extents=(6.0, 15.0, 4.0)).export(library / "box" / "soap.ply")
    with pytest.raises(ValueError, match=r"meshes in .* changed since .*box-00002"):
        generate(tmp_path / "d", config(library), workers=1, progress=False, log=lambda *_: None)


def test_no_instances_at_all_is_refused(tmp_path):
    (tmp_path / "lib" / "box").mkdir(parents=True)
    (tmp_path / "lib" / "box" / "bad.obj").write_text("v 0 0 0\nv 1 0 0\nv 2 0 0\nf 1 2 3\n")
    with pytest.raises(ValueError, match="no box instances: instances=0 and .* holds no usable box mesh"):
        generate(tmp_path / "d", config(tmp_path / "lib", instances=0), workers=1, progress=False, log=lambda *_: None)
    assert not (tmp_path / "d").exists()  # refused before anything was written
