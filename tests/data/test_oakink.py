"""OakInkImage on a small fixture tree in the official OakInk-Image layout and encoding.

The fixture follows oakink/OakInk ``oikit/oi_image/oi_image.py`` and ``docs/datasets.md``:
split JSON lists of ``[seq/ts, sbj_flag, frame, cam_id]``, per-sample pickles named
``<seq>__<ts>__<sbj>__<frame>__<cam>.pkl`` (numpy ``cam_intr`` / ``hand_j`` / ``hand_v`` /
``obj_transf`` in the camera frame, metres; ``general_info`` a dict of torch tensors with
world-frame (w,x,y,z) MANO quaternions, ``hand_tsl`` the world wrist and ``cam_extr`` =
T_c_w), object meshes not centred on their bounding box, and PNG images named
``<cam_name>_<frame>.png``. Ground truth comes from a known hand (the open hand or the MANO
look-alike), known cameras and rigid transforms; rotations are encoded with scipy.
"""

from __future__ import annotations

import json
import os
import pickle
import shutil
import warnings

import numpy as np
import pytest
import torch
import trimesh
from PIL import Image
from scipy.spatial.transform import Rotation

from chord.data.oakink import (
    CAMERA_NAMES,
    OakInkImage,
    category_table,
    chord_category,
    info_string,
)
from chord.data.sample import HAND_KEYS
from chord.geometry.camera import project, unproject_depth
from chord.hand import load_hand_model
from chord.io.safe_pickle import UnsafePickleError

W, H = 848, 480
S1 = "A10001_0001_0000/2021-09-26-19-59-58"  # mug (code 10), .obj
S2 = "A16002_0004_0001_0003/2021-10-01-10-00-00"  # bottle (code 16), .ply, two-person handover
S3 = "A11003_0002_0002/2021-10-02-11-00-00"  # cup (code 11): not a chord category
ITEMS = [[S1, 0, 10, 0], [S1, 0, 11, 1], [S2, 0, 5, 2], [S2, 1, 5, 2], [S3, 0, 3, 3]]
SPLITS = {
    "seq_all.json": [0, 1, 2, 3, 4],
    "split/split0/seq_train.json": [0, 1, 2, 4],
    "split/split0/seq_test.json": [3],
    "split_train_val/split0/example_split_train.json": [0, 2, 4],
    "split_train_val/split0/example_split_val.json": [1],
    "split/split2/seq_train.json": [0, 1],
    "split/split2/seq_test.json": [2, 3, 4],
    "split_train_val/split2/example_split_train.json": [0],
    "split_train_val/split2/example_split_val.json": [1],
}
BOX_EXTENTS = np.array([0.08, 0.10, 0.06])
OFFSETS = {"A10001": np.array([0.31, -0.17, 0.42]), "A16002": np.array([-0.1, 0.2, 0.05]), "A11003": np.array([0.0, 0.5, 0.0])}


def _dump(path, obj):
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "wb") as f:
        pickle.dump(obj, f)


def _rigid(rng, t):
    T = np.eye(4)
    T[:3, :3] = Rotation.random(random_state=rng.integers(1 << 31)).as_matrix()
    T[:3, 3] = t
    return T


def _wxyz(rotvecs):
    return np.roll(Rotation.from_rotvec(rotvecs).as_quat(), 1, axis=-1)  # scipy is (x,y,z,w)


def _box_sdf(p, half):
    q = np.abs(p) - half
    return np.linalg.norm(np.maximum(q, 0), axis=-1) + np.minimum(q.max(-1), 0)


def _toolkit_project(points, K):
    """oikit.oi_image.utils.persp_project: K @ X, divided by depth (OakInk pixel coordinates)."""
    h = points @ K.T
    return h[:, :2] / h[:, 2:]


def make_oakink(root, hand) -> dict:
    """Write the fixture tree under ``root`` with ``hand`` (a chord HandModel); return the ground truth."""
    img_dir = root / "image"
    anno = img_dir / "anno"
    meshes = {
        "A10001": trimesh.creation.box(extents=BOX_EXTENTS),
        "A16002": trimesh.creation.cylinder(radius=0.03, height=0.12),
        "A11003": trimesh.creation.box(extents=[0.05, 0.05, 0.09]),
    }
    (img_dir / "obj").mkdir(parents=True)
    for oid, m in meshes.items():
        shifted = trimesh.Trimesh(m.vertices + OFFSETS[oid], m.faces, process=False)
        shifted.export(img_dir / "obj" / (f"{oid}.ply" if oid == "A16002" else f"{oid}.obj"))
    for rel, idx in SPLITS.items():
        (anno / rel).parent.mkdir(parents=True, exist_ok=True)
        (anno / rel).write_text(json.dumps([ITEMS[k] for k in idx]))
    (anno / "seq_status.json").write_text(json.dumps({s: "v1.0.0" for s in (S1, S2, S3)}))

    truth = {}
    for k, item in enumerate(ITEMS):
        # the two hands of a handover share the image, camera and object pose; each has its own files
        scene = np.random.default_rng((item[2], item[3]))
        rng = np.random.default_rng(100 + k)
        info = info_string(tuple(item))
        c = item[3]
        K = np.array([[600.0 + 10 * c, 0, 424.3 - c], [0, 605.0 + 10 * c, 240.7 + c], [0, 0, 1]])
        T_cw = _rigid(scene, scene.uniform(-0.3, 0.3, 3) + [0, 0, 1.0])
        T_co = _rigid(scene, [0.04, 0.01, 0.55])
        wrist_cam = np.array([0.01 * k - 0.1 * item[1], -0.01, 0.5])
        root_cam = Rotation.random(random_state=rng.integers(1 << 31)).as_rotvec()
        local = rng.uniform(-0.3, 0.3, (15, 3))
        shape = rng.normal(scale=0.5, size=10)
        pose_cam = np.concatenate([root_cam[None], local])
        shape_t = torch.tensor(shape)[None]
        transl_cam = wrist_cam - hand.rest_joints(shape_t)[0, 0].double().numpy()
        with torch.no_grad():
            out = hand(torch.tensor(pose_cam)[None], shape_t, torch.tensor(transl_cam)[None])
        joints, verts = out.joints[0].double().numpy(), out.vertices[0].double().numpy()
        # world-frame MANO parameters, as in general_info
        R_w = T_cw[:3, :3].T @ Rotation.from_rotvec(root_cam).as_matrix()
        pose_world = np.concatenate([Rotation.from_matrix(R_w).as_rotvec()[None], local])
        T_wc = np.linalg.inv(T_cw)
        quats = _wxyz(pose_world).astype(np.float32)
        general = {
            "hand_anno": {
                "hand_pose": torch.from_numpy(quats.reshape(64) if k == 1 else quats),  # both encodings occur
                "hand_shape": torch.from_numpy(shape.astype(np.float32)),
                "hand_tsl": torch.from_numpy((T_wc[:3, :3] @ wrist_cam + T_wc[:3, 3]).astype(np.float32)),
            },
            "cam_extr": torch.from_numpy(T_cw.astype(np.float32)),
            "cam_intr": torch.from_numpy(K.astype(np.float32)),
            "obj_anno": torch.from_numpy((T_wc @ T_co).astype(np.float32)),
        }
        _dump(anno / "general_info" / f"{info}.pkl", general)
        _dump(anno / "cam_intr" / f"{info}.pkl", K.astype(np.float32))
        _dump(anno / "hand_j" / f"{info}.pkl", joints.astype(np.float32))
        _dump(anno / "hand_v" / f"{info}.pkl", verts.astype(np.float32))
        _dump(anno / "obj_transf" / f"{info}.pkl", T_co.astype(np.float32))
        # image: grey, a red disk centred on the wrist in OakInk's (integer-centre) pixel coordinates
        uv = _toolkit_project(joints.astype(np.float32).astype(np.float64), K.astype(np.float32).astype(np.float64))[0]
        cols, rows = np.meshgrid(np.arange(W), np.arange(H))
        path = img_dir / "stream_release_v2" / item[0] / f"{CAMERA_NAMES[item[3]]}_{item[2]}.png"
        path.parent.mkdir(parents=True, exist_ok=True)
        img = np.array(Image.open(path)) if path.exists() else np.full((H, W, 3), 90, np.uint8)
        img[(cols - uv[0]) ** 2 + (rows - uv[1]) ** 2 <= 36] = (255, 0, 0)
        Image.fromarray(img).save(path)
        truth[info] = dict(
            K=K, joints=joints, verts=verts, T_co=T_co, T_cw=T_cw, pose_cam=pose_cam, shape=shape, wrist_uv=uv,
            quats=quats, local=local,
        )
    return truth


@pytest.fixture(autouse=True)
def _no_mano_env(monkeypatch):
    monkeypatch.delenv("CHORD_MANO_PATH", raising=False)


@pytest.fixture(scope="module")
def oak(tmp_path_factory):
    root = tmp_path_factory.mktemp("oak") / "OakInk"
    truth = make_oakink(root, load_hand_model())
    return root, truth


@pytest.fixture
def oak_copy(oak, tmp_path):
    root, truth = oak
    dst = tmp_path / "OakInk"
    shutil.copytree(root, dst, ignore=shutil.ignore_patterns(".chord_sdf_cache"))
    return dst, truth


def _ds(root, split="train", **kw):
    kw.setdefault("size", 64)
    kw.setdefault("sdf_points", 0)
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message="OakInkImage: MANO is not configured")
        return OakInkImage(root, split, **kw)


# ----------------------------------------------------------------------------- index, splits


@pytest.mark.parametrize(
    ("split", "mode", "expected"),
    [
        ("train", "default", [0, 2]),
        ("val", "default", [1]),
        ("test", "default", [3]),
        ("train+val", "default", [0, 1, 2]),
        ("all", "default", [0, 1, 2, 3]),
        ("train", "object", [0]),
        ("test", "object", [2, 3]),
    ],
)
def test_splits_follow_the_official_files(oak, split, mode, expected):
    root, _ = oak
    ds = _ds(root, split, mode_split=mode)
    assert len(ds) == len(expected)
    assert [list(it) for it in ds.items] == [ITEMS[k] for k in expected]


def test_category_filter_and_mapping(oak):
    root, _ = oak
    assert _ds(root, "all").categories == ["mug", "mug", "bottle", "bottle"]
    ds_all = _ds(root, "all", categories="all")
    assert len(ds_all) == 5 and ds_all.categories[-1] == "other"
    assert ds_all[4]["category"] == "other" and ds_all[4]["instance_id"] == "A11003"
    assert [list(it) for it in _ds(root, "all", categories=["bottle"]).items] == ITEMS[2:4]
    with pytest.raises(ValueError, match="unknown categories"):
        _ds(root, categories=["spoon"])
    with pytest.raises(ValueError, match="categories must be"):
        _ds(root, categories="mugs")
    for oid, cat in [("A01001", "trigger_sprayer"), ("A10001", "mug"), ("S16001", "bottle"), ("C15002", "bottle"),
                     ("A20003", "knife"), ("O50001", "camera"), ("A11001", "other"), ("A13001", "other")]:
        assert chord_category(oid) == cat, oid


def test_category_metadata_file_is_read_when_present(oak_copy):
    root, _ = oak_copy
    meta = root / "shape" / "metaV2" / "yodaobject_cat.json"
    meta.parent.mkdir(parents=True)
    meta.write_text(json.dumps({"10": "mug", "16": "bottle", "11": "mug"}))  # pretend cups were mugs
    assert category_table(root)["11"] == "mug"
    assert _ds(root, "all").categories == ["mug", "mug", "bottle", "bottle", "mug"]
    meta.write_text("[1, 2")
    with pytest.raises(ValueError, match="yodaobject_cat.json"):
        _ds(root, "all")


# ----------------------------------------------------------------------------- sample contents


def test_sample_keys_shapes_dtypes_and_no_mano_warning(oak):
    root, truth = oak
    with pytest.warns(UserWarning, match="MANO is not configured") as rec:
        ds = OakInkImage(root, "train", size=64, sdf_points=32, sdf_pool=500)
    mano_warnings = [w for w in rec if "MANO is not configured" in str(w.message)]
    assert len(mano_warnings) == 1
    assert all(k in str(mano_warnings[0].message) for k in ("hand_transl", *HAND_KEYS))
    assert str(mano_warnings[0].message).startswith("OakInkImage: MANO is not configured")
    assert mano_warnings[0].filename == __file__  # points at the caller, not at the loader
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no further warning per sample
        s = ds[1]
    expected = {
        "image": ((3, 64, 64), torch.float32), "K": ((3, 3), torch.float32),
        "obj_depth": ((64, 64), torch.float32), "obj_normal": ((3, 64, 64), torch.float32),
        "obj_mask": ((64, 64), torch.bool), "joints_cam": ((21, 3), torch.float32),
        "T_cam_obj": ((4, 4), torch.float32), "hand_pose": ((16, 3), torch.float32),
        "hand_shape": ((10,), torch.float32), "sdf_points_obj": ((32, 3), torch.float32),
        "sdf_points_cam": ((32, 3), torch.float32), "sdf": ((32,), torch.float32),
    }  # fmt: skip
    assert set(s) == set(expected) | {"category", "instance_id", "sample_id"}
    for key, (shape, dtype) in expected.items():
        assert tuple(s[key].shape) == shape and s[key].dtype == dtype, key
    assert s["category"] == "bottle" and s["instance_id"] == "A16002"
    assert s["sample_id"] == "A16002_0004_0001_0003__2021-10-01-10-00-00__0__5__2"
    assert s["sample_id"] in truth
    assert s["obj_mask"].any() and 0.3 < s["obj_depth"][s["obj_mask"]].mean() < 0.8


def test_joints_and_camera_match_ground_truth(oak):
    """hand_j is already camera frame (cam_extr is not applied to it) and projects onto the known pixels."""
    root, truth = oak
    ds = _ds(root, "all")
    for i in range(len(ds)):
        gt = truth[info_string(ds.items[i])]
        ann = ds.annotation(i)
        np.testing.assert_allclose(ann["joints_cam"], gt["joints"], atol=1e-6)
        np.testing.assert_allclose(ann["T_cam_obj"], gt["T_co"], atol=1e-6)
        np.testing.assert_allclose(ann["T_cam_world"], gt["T_cw"], atol=1e-6)
        # chord pixel coordinates = OakInk (integer-centre) coordinates + 0.5
        np.testing.assert_allclose(project(ann["joints_cam"], ann["K"]), _toolkit_project(gt["joints"], gt["K"]) + 0.5, atol=1e-3)
        s = ds[i]
        np.testing.assert_allclose(s["joints_cam"].numpy(), gt["joints"], atol=1e-6)
        np.testing.assert_allclose(s["T_cam_obj"].numpy(), gt["T_co"], atol=1e-6)


def test_trap_quaternions_are_wxyz_and_root_goes_to_camera(oak):
    root, truth = oak
    ds = _ds(root, "all")
    for i in range(len(ds)):
        gt = truth[info_string(ds.items[i])]
        s = ds[i]
        pose = s["hand_pose"].double().numpy()
        # root: same rotation as R_c_w R_root_world (compare matrices: axis-angle is not unique at pi)
        np.testing.assert_allclose(Rotation.from_rotvec(pose[0]).as_matrix(), Rotation.from_rotvec(gt["pose_cam"][0]).as_matrix(), atol=1e-5)
        np.testing.assert_allclose(Rotation.from_rotvec(pose[1:]).as_matrix(), Rotation.from_rotvec(gt["local"]).as_matrix(), atol=1e-5)
        np.testing.assert_allclose(s["hand_shape"].numpy(), gt["shape"], atol=1e-6)
        # reading the stored quaternions as (x,y,z,w) would give other rotations
        xyzw_reading = Rotation.from_quat(gt["quats"][1:]).as_matrix()
        assert np.abs(xyzw_reading - Rotation.from_rotvec(gt["local"]).as_matrix()).max() > 0.05


def test_trap_object_mesh_is_bbox_centred(oak):
    """obj_transf maps the bbox-centred mesh: the object depth re-projects onto T_c_o (centred box)."""
    root, truth = oak
    ds = _ds(root, "all", size=96)
    mesh = ds.instance_mesh("A10001")
    np.testing.assert_allclose(mesh.bounds, [-BOX_EXTENTS / 2, BOX_EXTENTS / 2], atol=1e-6)
    raw = trimesh.load(root / "image" / "obj" / "A10001.obj", process=False, force="mesh")
    np.testing.assert_allclose(mesh.vertices, raw.vertices - OFFSETS["A10001"], atol=1e-6)
    np.testing.assert_allclose(ds.instance_mesh("A16002").bounds, [[-0.03, -0.03, -0.06], [0.03, 0.03, 0.06]], atol=1e-3)
    s = ds[0]
    gt = truth[s["sample_id"]]
    pts_cam, _ = unproject_depth(s["obj_depth"].numpy(), s["K"].numpy())
    assert len(pts_cam) > 100
    T_oc = np.linalg.inv(gt["T_co"])
    pts_obj = pts_cam @ T_oc[:3, :3].T + T_oc[:3, 3]
    assert np.abs(_box_sdf(pts_obj, BOX_EXTENTS / 2)).max() < 2e-4
    # the uncentred file's vertices, mapped by T_c_o, are 0.5 m away: the trap is real
    assert np.linalg.norm(OFFSETS["A10001"]) > 0.5


def test_image_crop_keeps_the_half_pixel_convention(oak):
    """The red disk drawn at the wrist (OakInk pixel coordinates) lands where joints_cam[0] projects in the crop."""
    root, truth = oak
    ds = _ds(root, "all", size=256)
    for i in (0, 1):  # single-hand images (a handover image holds two disks)
        s = ds[i]
        img = s["image"].numpy()
        w = np.clip(img[0] - img[1], 0, None)  # red minus green: the disk
        w = np.where(w > 0.05, w, 0)
        rows, cols = np.nonzero(w)
        centroid = np.array([(cols + 0.5) @ w[rows, cols], (rows + 0.5) @ w[rows, cols]]) / w.sum()
        wrist = project(s["joints_cam"][:1].double().numpy(), s["K"].double().numpy())[0]
        scale = s["K"][0, 0].item() / truth[s["sample_id"]]["K"][0, 0]
        assert scale > 0.5  # a missed half-pixel shift would be > 0.25 crop pixels off
        np.testing.assert_allclose(centroid, wrist, atol=0.08)


def test_sdf_samples_are_exact_deterministic_and_cached(oak_copy):
    root, _ = oak_copy
    ds = _ds(root, "all", sdf_points=200, sdf_pool=1500, seed=3)
    s = ds[0]
    pts = s["sdf_points_obj"].double().numpy()
    np.testing.assert_allclose(s["sdf"].numpy(), _box_sdf(pts, BOX_EXTENTS / 2), atol=1e-5)
    T = s["T_cam_obj"].double().numpy()
    np.testing.assert_allclose(s["sdf_points_cam"].numpy(), pts @ T[:3, :3].T + T[:3, 3], atol=1e-5)
    assert (s["sdf"] < 0).any() and (s["sdf"] > 0).any()
    assert len(list((root / ".chord_sdf_cache").glob("sdf_*.npz"))) == 1
    again = _ds(root, "all", sdf_points=200, sdf_pool=1500, seed=3)[0]
    torch.testing.assert_close(again["sdf_points_obj"], s["sdf_points_obj"])
    assert not torch.equal(ds[1]["sdf_points_obj"], s["sdf_points_obj"])  # same instance, other index
    other = _ds(root, "all", sdf_points=200, sdf_pool=1500, seed=4)[0]
    assert not torch.equal(other["sdf_points_obj"], s["sdf_points_obj"])
    custom = root / "my_cache"
    _ds(root, "all", sdf_points=10, sdf_pool=300, sdf_cache=custom)[2]
    assert len(list(custom.glob("sdf_*.npz"))) == 1
    assert not any(k.startswith("sdf") for k in _ds(root, "all")[0])


# ----------------------------------------------------------------------------- traps: pickles, units


def test_trap_general_info_holds_torch_tensors_read_safely(oak_copy):
    root, truth = oak_copy
    ds = _ds(root, "train")
    path = root / "image" / "anno" / "general_info" / f"{info_string(ds.items[0])}.pkl"
    raw = path.read_bytes()
    assert b"torch._utils" in raw and b"_rebuild_tensor_v2" in raw  # the fixture is faithful
    np.testing.assert_allclose(ds[0]["hand_shape"].numpy(), truth[info_string(ds.items[0])]["shape"], atol=1e-6)
    # a general_info naming any other global is refused, with the file named
    with open(path, "wb") as f:
        pickle.dump({"hand_anno": {"hand_pose": os.getcwd}}, f)
    with pytest.raises(UnsafePickleError, match="general_info.*os|posix"):
        ds[0]


def test_annotations_of_another_layout_are_rejected(oak_copy):
    """Flat or length-1-padded arrays are read (both hand_pose encodings occur); a transposed one is refused."""
    root, truth = oak_copy
    ds = _ds(root, "train")
    info = info_string(ds.items[0])
    hand_j = root / "image" / "anno" / "hand_j" / f"{info}.pkl"
    _dump(hand_j, truth[info]["joints"].reshape(1, 63).astype(np.float32))
    np.testing.assert_allclose(ds.annotation(0)["joints_cam"], truth[info]["joints"], atol=1e-6)
    _dump(hand_j, truth[info]["joints"].T.copy().astype(np.float32))  # (3,21): same size, other layout
    with pytest.raises(ValueError, match=rf"hand_j/{info}\.pkl: the array has shape \(3, 21\), expected \(21, 3\)"):
        ds.annotation(0)
    _dump(hand_j, np.full((21, 3), np.nan, np.float32))
    with pytest.raises(ValueError, match=rf"hand_j/{info}\.pkl: the array has NaN"):
        ds.annotation(0)


def test_negative_and_out_of_range_indices(oak):
    root, _ = oak
    ds = _ds(root, "test")
    assert len(ds) == 1 and ds[-1]["sample_id"] == info_string(ds.items[0])
    with pytest.raises(IndexError, match="index 1 out of range for 1 OakInk samples"):
        ds[1]
    with pytest.raises(IndexError, match="index -2 out of range"):
        ds[-2]


def test_trap_millimetre_annotations_are_rejected(oak_copy):
    root, truth = oak_copy
    ds = _ds(root, "train")
    info = info_string(ds.items[0])
    hand_j = root / "image" / "anno" / "hand_j" / f"{info}.pkl"
    _dump(hand_j, (truth[info]["joints"] * 1000).astype(np.float32))
    with pytest.raises(ValueError, match=rf"{hand_j.name}.*expected metres"):
        ds[0]
    _dump(hand_j, truth[info]["joints"].astype(np.float32))
    T = truth[info]["T_co"].copy()
    T[:3, 3] *= 1000
    obj_transf = root / "image" / "anno" / "obj_transf" / f"{info}.pkl"
    _dump(obj_transf, T.astype(np.float32))
    with pytest.raises(ValueError, match=rf"obj_transf.*{obj_transf.name}.*expected metres"):
        ds[0]


# ----------------------------------------------------------------------------- bad input


def test_missing_root_split_and_mesh_name_the_file(oak_copy, tmp_path):
    root, _ = oak_copy
    with pytest.raises(FileNotFoundError, match="nowhere"):
        OakInkImage(tmp_path / "nowhere")
    (root / "image" / "anno" / "split_train_val" / "split0" / "example_split_val.json").unlink()
    with pytest.raises(FileNotFoundError, match=r"split0/example_split_val\.json"):
        _ds(root, "val")
    with pytest.raises(ValueError, match="unknown OakInk split"):
        _ds(root, "training")
    with pytest.raises(ValueError, match="unknown OakInk mode_split"):
        _ds(root, "train", mode_split="views")
    (root / "image" / "anno" / "seq_all.json").write_text(json.dumps([[S1, 0, 10, 7]]))
    with pytest.raises(ValueError, match=r"seq_all\.json: bad entry"):
        _ds(root, "all")
    (root / "image" / "obj" / "A10001.obj").unlink()
    with pytest.raises(FileNotFoundError, match=r"A10001\.obj"):
        _ds(root, "train")


def test_missing_or_corrupt_sample_files_name_the_file(oak_copy):
    root, truth = oak_copy
    ds = _ds(root, "train")
    info = info_string(ds.items[0])
    anno = root / "image" / "anno"
    ds.image_path(0).unlink()
    with pytest.raises(FileNotFoundError, match=CAMERA_NAMES[0] + "_10.png"):
        ds[0]
    ds.image_path(1).write_bytes(b"not a png")
    with pytest.raises(ValueError, match=CAMERA_NAMES[2] + "_5.png"):
        ds[1]
    (anno / "obj_transf" / f"{info}.pkl").unlink()
    with pytest.raises(FileNotFoundError, match=rf"obj_transf/{info}\.pkl"):
        ds.annotation(0)
    (anno / "cam_intr" / f"{info}.pkl").write_bytes(b"\x80\x04garbage")
    with pytest.raises(ValueError, match=rf"cam_intr/{info}\.pkl"):
        ds.annotation(0)
    _dump(anno / "cam_intr" / f"{info}.pkl", np.eye(4))
    with pytest.raises(ValueError, match=rf"cam_intr/{info}\.pkl.*shape"):
        ds.annotation(0)
    info1 = info_string(ds.items[1])
    _dump(anno / "general_info" / f"{info1}.pkl", {"hand_anno": {}, "cam_extr": torch.eye(4)})
    with pytest.raises(ValueError, match=rf"general_info/{info1}\.pkl: missing key 'hand_pose'"):
        ds.annotation(1)
    (root / "image" / "obj" / "A16002.ply").write_bytes(b"ply\nformat garbage\n")
    with pytest.raises(ValueError, match=r"A16002\.ply"):
        _ds(root, "train").instance_mesh("A16002")  # a fresh dataset: meshes are cached once loaded


# ----------------------------------------------------------------------------- with MANO


@pytest.fixture(scope="module")
def oak_mano(tmp_path_factory, mano_fixture):
    path, _ = mano_fixture
    root = tmp_path_factory.mktemp("oak_mano") / "OakInk"
    truth = make_oakink(root, load_hand_model("mano", path=path, flat_hand_mean=True))
    return root, truth, path


def test_with_mano_hand_vertices_transl_and_maps(oak_mano, recwarn, monkeypatch):
    root, truth, mano_path = oak_mano
    ds = OakInkImage(root, "all", size=64, sdf_points=0, mano_path=mano_path)
    assert not [w for w in recwarn if "MANO" in str(w.message)]
    hand = load_hand_model("mano", path=mano_path, flat_hand_mean=True)
    for i in (0, 1, 3):
        s = ds[i]
        gt = truth[s["sample_id"]]
        assert set(HAND_KEYS) | {"hand_transl"} <= set(s)
        np.testing.assert_allclose(s["hand_verts_cam"].numpy(), gt["verts"], atol=1e-6)
        with torch.no_grad():
            out = hand(s["hand_pose"].double()[None], s["hand_shape"].double()[None], s["hand_transl"].double()[None])
        np.testing.assert_allclose(out.vertices[0].numpy(), gt["verts"], atol=2e-5)  # params reproduce hand_v
        np.testing.assert_allclose(out.joints[0].numpy(), gt["joints"], atol=2e-5)
        assert s["hand_mask"].any() and s["hand_depth"][s["hand_mask"]].min() > 0.3
        assert set(np.unique(s["visible"].numpy())) <= {0, 1, 2} and (s["visible"] == 2).any()
    # the environment variable is the default
    monkeypatch.setenv("CHORD_MANO_PATH", str(mano_path))
    assert "hand_verts_cam" in OakInkImage(root, "test", size=32, sdf_points=0)[0]
