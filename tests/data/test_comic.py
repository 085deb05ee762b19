"""ComicDataset: what it returns agrees with the stored meshes, the hand model and itself."""

from __future__ import annotations

import igl
import numpy as np
import pytest
import torch

from chord.data import ComicDataset
from chord.data import comic_format as fmt
from chord.geometry.camera import project, unproject_depth
from chord.hand import load_hand_model
from chord.objects.sdf import MeshSDF


@pytest.fixture(scope="module")
def train(tiny_dataset):
    return ComicDataset(tiny_dataset, "train", sdf_points=256)


def test_lengths_and_splits(tiny_dataset):
    sizes = {s: len(ComicDataset(tiny_dataset, s)) for s in fmt.SPLITS}
    assert sizes == {"train": 4, "val": 4, "test": 4}  # 2 categories x 1 instance x 1 grasp x 2 views
    ids = {s: {ComicDataset(tiny_dataset, s)[i]["instance_id"] for i in range(4)} for s in fmt.SPLITS}
    assert not (ids["train"] & ids["test"]) and not (ids["train"] & ids["val"])
    only_box = ComicDataset(tiny_dataset, "train", categories=["box"])
    assert len(only_box) == 2 and only_box[0]["category"] == "box"


def test_sample_keys_shapes_and_ranges(train):
    s = train[0]
    assert s["image"].shape == (3, 64, 64) and s["image"].dtype == torch.float32
    assert 0 <= s["image"].min() and s["image"].max() <= 1 and s["image"].std() > 0.02
    for k in ("obj_depth", "hand_depth", "obj_mask", "hand_mask", "visible"):
        assert s[k].shape == (64, 64), k
    for k in ("obj_normal", "hand_normal"):
        n = s[k]
        assert n.shape == (3, 64, 64)
        norms = n.norm(dim=0)[s[k.replace("normal", "mask")]]
        assert torch.allclose(norms, torch.ones_like(norms), atol=2e-3)  # float16 storage
    assert s["hand_pose"].shape == (16, 3) and s["hand_shape"].shape == (10,) and s["joints_cam"].shape == (21, 3)
    assert s["T_cam_obj"].shape == (4, 4) and s["K"].shape == (3, 3)
    assert s["sdf_points_obj"].shape == (256, 3) and s["sdf"].shape == (256,)
    assert torch.equal(s["obj_mask"], s["obj_depth"] > 0) and torch.equal(s["hand_mask"], s["hand_depth"] > 0)


def test_depth_reprojects_onto_the_stored_meshes(train):
    hand = load_hand_model()
    for i in range(len(train)):
        s = train[i]
        mesh = train.instance_mesh(s["instance_id"])
        T = s["T_cam_obj"].double().numpy()
        V = mesh.vertices @ T[:3, :3].T + T[:3, 3]
        K = s["K"].double().numpy()
        pts, _ = unproject_depth(s["obj_depth"].numpy(), K)
        d2, _, _ = igl.point_mesh_squared_distance(pts, V, mesh.faces)
        assert np.sqrt(d2).max() < 1e-3  # within 1 mm (measured: micrometres)
        pts, _ = unproject_depth(s["hand_depth"].numpy(), K)
        Vh = s["hand_verts_cam"].double().numpy()
        d2, _, _ = igl.point_mesh_squared_distance(pts, Vh, hand.faces.numpy().astype(np.int64))
        assert np.sqrt(d2).max() < 1e-3


def test_hand_parameters_reproduce_the_stored_hand(train):
    hand = load_hand_model().double()
    s = train[1]
    out = hand.articulate(s["hand_pose"].double()[None], s["hand_shape"].double()[None], s["hand_transl"].double()[None])
    assert torch.allclose(out.vertices[0].float(), s["hand_verts_cam"], atol=2e-5)
    assert torch.allclose(out.joints[0].float(), s["joints_cam"], atol=2e-5)
    # the keypoints project into the crop, which is centred on the hand
    uv = project(s["joints_cam"].double().numpy(), s["K"].double().numpy())
    assert ((uv > 0) & (uv < 64)).all()


def test_sdf_samples_are_in_both_frames_and_signed(train):
    s = train[2]
    T = s["T_cam_obj"]
    cam = s["sdf_points_obj"] @ T[:3, :3].T + T[:3, 3]
    assert torch.allclose(cam, s["sdf_points_cam"], atol=1e-6)
    mesh = train.instance_mesh(s["instance_id"])
    exact = MeshSDF(mesh).signed_distance(s["sdf_points_obj"].double().numpy())
    assert np.abs(exact - s["sdf"].double().numpy()).max() < 1e-5
    again = train[2]
    assert torch.equal(again["sdf_points_obj"], s["sdf_points_obj"])  # same index, same points


def test_visible_mask_matches_the_depth_order(train):
    s = train[3]
    o, h = s["obj_depth"], s["hand_depth"]
    both = (o > 0) & (h > 0)
    hand_front = both & (h < o)
    assert torch.equal(s["visible"][hand_front], torch.full_like(s["visible"][hand_front], 2))
    assert torch.equal(s["visible"] == 1, (o > 0) & ~((h > 0) & (h < o)))


def test_bad_roots_and_splits_give_clear_errors(tiny_dataset, tmp_path):
    with pytest.raises(FileNotFoundError, match="no such dataset folder"):
        ComicDataset(tmp_path / "nope", "train")
    with pytest.raises(ValueError, match="unknown split 'dev'"):
        ComicDataset(tiny_dataset, "dev")
    (tmp_path / "manifest.json").write_text('{"format": "chord-comic", "version": 99}')
    with pytest.raises(ValueError, match="version 99 is newer"):
        ComicDataset(tmp_path, "train")
    ds = ComicDataset(tiny_dataset, "train")
    path = fmt.sample_path(tiny_dataset, ds.sample_ids[0])
    backup = path.read_bytes()
    try:
        path.write_bytes(backup[:100])
        with pytest.raises(ValueError, match=f"corrupt sample {path.stem} \\({path}: not a readable npz"):
            ds[0]
    finally:
        path.write_bytes(backup)
