"""The networks a run loads (given files or the shipped ones, each recorded) and one image reconstructed from
the sources the caller names."""

from __future__ import annotations

import shutil

import numpy as np
import pytest

from chord.demo import SHIPPED_EXAMPLES
from chord.io.weights import read_manifest, shipped_weights
from chord.recon.loading import evaluation_networks, load_models, networks_needed
from chord.recon.photo import GivenHand, reconstruct_image
from chord.recon.pipeline import Reconstructor


def test_the_networks_needed_follow_where_the_hand_and_the_pose_come_from():
    assert networks_needed("given", "given", "iknet") == {"chord"}  # nothing is estimated or fitted
    assert networks_needed("landmarks", "grasp", "optim") == {"chord", "grasp-pose"}
    assert networks_needed("landmarks", "grasp", "iknet") == {"chord", "grasp-pose", "iknet"}
    assert networks_needed("given", "grasp", "iknet") == {"chord", "grasp-pose"}  # no keypoints to fit
    assert networks_needed("given", "preceding", "iknet") == {"chord", "preceding", "iknet"}
    assert networks_needed("preceding", "grasp", "optim") == {"chord", "preceding", "grasp-pose"}
    assert evaluation_networks("gt", "iknet") == {"chord"}
    assert evaluation_networks("est", "optim") == {"chord", "preceding"}


def test_every_file_loaded_is_recorded_and_a_given_one_announced_by_its_digest(tmp_path):
    given = shutil.copyfile(shipped_weights("grasp-pose"), tmp_path / "grasp.pt")
    lines = []
    models = load_models({"grasp-pose", "iknet"}, grasp_pose=given, note=lines.append)
    assert models.chord is None and models.preceding is None
    assert models.iknet is not None and models.grasp_pose is not None
    digest = {e["name"]: e["sha256"] for e in read_manifest()}
    assert [(e["name"], e["file"], e["sha256"], e["shipped"]) for e in models.weights.entries] == [
        ("iknet", str(shipped_weights("iknet")), digest["iknet"], True),
        ("grasp-pose", str(given), digest["grasp-pose"], False)]  # a copy: the shipped file's digest
    assert lines == [f"--grasp-pose {given}: sha256 {digest['grasp-pose']}"]
    with pytest.raises(ValueError, match=r"unknown network\(s\) \['gn'\]"):
        load_models({"gn"})


def test_without_shipped_weights_the_error_says_how_to_give_them(monkeypatch):
    import chord.io.weights as weights

    def none_shipped(name):
        raise FileNotFoundError(f"this chord ships no {name!r} weights (shipped: none)")

    monkeypatch.setattr(weights, "shipped_weights", none_shipped)
    with pytest.raises(FileNotFoundError, match=r"ships no 'preceding' weights \(shipped: none\); pass --ckpt FILE$"):
        load_models({"preceding"}, hints={"preceding": "--ckpt FILE"})


@pytest.fixture(scope="module")
def shipped():
    models = load_models({"chord"})
    return models, Reconstructor(models.chord, models.hand)


def test_an_image_reconstructs_from_a_given_hand_and_pose(shipped):
    models, reconstructor = shipped
    d = np.load(SHIPPED_EXAMPLES / "samples" / "bottle-00000-g00-v00.npz")
    hand = GivenHand(d["hand_pose"], d["hand_shape"], d["hand_transl"])
    r = reconstruct_image(d["rgb"], "bottle", reconstructor, models, hand, d["T_cam_obj"], K=d["K"])
    assert r.object_pose_source == "given" and r.landmarks is None and not r.left
    np.testing.assert_allclose(r.hand_mesh.vertices, d["hand_verts_cam"], atol=1e-5)  # the given hand, posed
    inst = np.load(SHIPPED_EXAMPLES / "instances" / "bottle-00000.npz")
    T = d["T_cam_obj"]
    target = inst["vertices"] @ T[:3, :3].T + T[:3, 3]
    # the shipped networks on the true poses: the bottle where it is (9 mm off measured), its size within 3 cm
    assert np.linalg.norm(r.mesh.bounds.mean(0) - (target.max(0) + target.min(0)) / 2) < 0.02
    np.testing.assert_allclose(r.mesh.extents, np.ptp(target, axis=0), atol=0.03)


def test_a_source_whose_network_is_not_loaded_is_refused(shipped):
    models, reconstructor = shipped
    d = np.load(SHIPPED_EXAMPLES / "samples" / "bottle-00000-g00-v00.npz")
    hand = GivenHand(d["hand_pose"], d["hand_shape"], d["hand_transl"])
    with pytest.raises(ValueError, match="the object pose from grasp need the grasp-pose network, which was not loaded"):
        reconstruct_image(d["rgb"], "bottle", reconstructor, models, hand, "grasp", K=d["K"])
    with pytest.raises(ValueError, match="the object pose comes from grasp or preceding or a given pose, not 'typical'"):
        reconstruct_image(d["rgb"], "bottle", reconstructor, models, hand, "typical", K=d["K"])
    with pytest.raises(ValueError, match=r"the weights know no 'teapot' \(they have "):
        reconstruct_image(d["rgb"], "teapot", reconstructor, models, hand, d["T_cam_obj"], K=d["K"])
