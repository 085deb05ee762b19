"""HO-3D loader on small fixture trees written in the official layout (shreyashampali/ho3d).

The fixture writes ``train.txt`` / ``evaluation.txt``, ``<split>/<seq>/rgb/<id>.png|jpg`` and
``meta/<id>.pkl`` pickles of dicts with the official keys, dtypes and shapes, in HO-3D's OpenGL
camera frame (v2 as Python-2 protocol-2 pickles, v3 as Python-3 pickles), plus YCB-style
``models/<objName>/textured_simple.obj`` meshes (v/vt/f a/b lines) in metres, off-centre in
their model frame. Ground truth is kept in the OpenCV frame and compared with what the loader
returns.
"""

from __future__ import annotations

import os
import pickle
import warnings

import numpy as np
import pytest
import torch
import trimesh
from PIL import Image
from scipy.spatial.transform import Rotation

from chord.data.ho3d import HO3D
from chord.data.public import YCB_TO_CATEGORY, ycb_category
from chord.data.sample import HAND_KEYS
from chord.geometry.camera import project, unproject_depth
from chord.hand import load_hand_model
from chord.hand.joints import OPENPOSE_TO_MANO_TIPS
from chord.io.safe_pickle import UnsafePickleError
from chord.objects.sdf import MeshSDF
from tests.hand.conftest import Py2Pickler, mano_reference

CAM = np.array([[610.0, 0.0, 318.0], [0.0, 605.0, 242.0], [0.0, 0.0, 1.0]])  # camMat, integer-centred pixels
FLIP = np.array([1.0, -1.0, -1.0])
BACKGROUND = (200, 30, 10)  # RGB: red-dominant, so a BGR read would show up
OBJECTS = {  # objName: (box extents, offset of the box centre from the model origin), metres
    "006_mustard_bottle": ((0.05, 0.16, 0.07), (0.01, 0.02, -0.005)),
    "003_cracker_box": ((0.06, 0.2, 0.15), (-0.01, 0.015, 0.01)),
    "011_banana": ((0.04, 0.03, 0.18), (0.0, 0.0, 0.0)),
    "010_potted_meat_can": ((0.1, 0.08, 0.05), (0.005, -0.01, 0.0)),
    "019_pitcher_base": ((0.12, 0.2, 0.12), (0.0, 0.01, 0.0)),
}
TRAIN = [("SM1", "0000", "006_mustard_bottle"), ("SM1", "0001", "006_mustard_bottle"), ("MC2", "0000", "003_cracker_box"), ("BB10", "0000", "011_banana")]
EVAL = [("MPM10", "0000", "010_potted_meat_can"), ("AP10", "0000", "019_pitcher_base")]
WRIST_PIXEL = (300, 200)  # integer pixel (HO-3D convention) the wrist projects onto exactly


def box_mesh(name: str) -> trimesh.Trimesh:
    extents, offset = OBJECTS[name]
    mesh = trimesh.creation.box(extents=extents)
    mesh.apply_translation(offset)
    return mesh


def write_ycb_obj(path, mesh: trimesh.Trimesh) -> None:
    """A textured_simple.obj look-alike: mtllib, v, vt, usemtl, f v/vt."""
    path.parent.mkdir(parents=True, exist_ok=True)
    lines = ["# fixture YCB model", "mtllib textured_simple.obj.mtl"]
    lines += [f"v {x:.9f} {y:.9f} {z:.9f}" for x, y, z in mesh.vertices]
    lines += [f"vt {0.1 * (i % 7):.4f} {0.1 * (i % 5):.4f}" for i in range(len(mesh.vertices))]
    lines += ["usemtl material_0"]
    lines += ["f " + " ".join(f"{k + 1}/{k + 1}" for k in face) for face in mesh.faces]
    path.write_text("\n".join(lines) + "\n")


def write_pickle(path, data: dict, version: str) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "wb") as f:
        if version == "v2":
            Py2Pickler(f, protocol=2).dump(data)
        else:
            pickle.dump(data, f, protocol=4)


def make_hand(hand, rng, z: float):
    """A posed hand in the OpenGL frame whose wrist projects exactly onto WRIST_PIXEL at depth z."""
    pose = rng.normal(scale=0.2, size=(16, 3))
    pose[0] = Rotation.random(random_state=int(rng.integers(1 << 30))).as_rotvec()
    shape = rng.normal(scale=0.5, size=10)
    out = hand(torch.as_tensor(pose)[None], torch.as_tensor(shape)[None], torch.zeros(1, 3, dtype=torch.float64))
    u, v = WRIST_PIXEL
    wrist_cv = np.array([(u - CAM[0, 2]) / CAM[0, 0] * z, (v - CAM[1, 2]) / CAM[1, 1] * z, z])
    transl_gl = wrist_cv * FLIP - out.joints[0, 0].numpy()
    joints_gl = out.joints[0].numpy() + transl_gl  # OpenPose order
    verts_gl = out.vertices[0].numpy() + transl_gl
    return pose, shape, transl_gl, joints_gl, verts_gl


def toolkit_project(points_gl: np.ndarray) -> np.ndarray:
    """utils/vis_utils.py: project_3D_points(camMat, pts, is_OpenGL_coords=True)."""
    p = (points_gl * FLIP) @ CAM.T
    return p[:, :2] / p[:, 2:]


def write_tree(root, version: str = "v3", hand=None, seed: int = 0, rgb_ext: str | None = None) -> dict:
    """Write the fixture tree; return ground truth per (split, seq, fid) in the OpenCV frame."""
    hand = hand if hand is not None else load_hand_model()
    rng = np.random.default_rng(seed)
    ext = rgb_ext or {"v2": ".png", "v3": ".jpg"}[version]
    fdtype = np.float32 if version == "v2" else np.float64
    for name in OBJECTS:
        write_ycb_obj(root / "models" / name / "textured_simple.obj", box_mesh(name))
    truth = {}
    for split, frames in (("train", TRAIN), ("evaluation", EVAL)):
        (root / f"{split}.txt").write_text("".join(f"{s}/{f}\n" for s, f, _ in frames))
        for seq, fid, obj in frames:
            z = 0.55 + 0.05 * rng.random()
            pose, shape, transl_gl, joints_gl, verts_gl = make_hand(hand, rng, z)
            rotvec = Rotation.random(random_state=int(rng.integers(1 << 30))).as_rotvec()
            t_gl = joints_gl[9] + rng.normal(scale=0.01, size=3)  # near the middle-finger base
            T_gl_obj = np.eye(4)
            T_gl_obj[:3, :3] = Rotation.from_rotvec(rotvec).as_matrix()
            T_gl_obj[:3, 3] = t_gl
            meta = {
                "camMat": CAM.copy(),
                "objName": obj,
                "objLabel": np.array(7),
                "objRot": rotvec.reshape(3, 1),  # cv2.Rodrigues shape
                "objTrans": t_gl.astype(fdtype),
            }
            uv = toolkit_project(joints_gl)
            box = np.concatenate([uv.min(0) - 10, uv.max(0) + 10]).astype(np.float32)
            if split == "train":
                meta.update(
                    handJoints3D=joints_gl[list(OPENPOSE_TO_MANO_TIPS)].astype(fdtype),  # MANO + tips order
                    handPose=pose.reshape(48).astype(fdtype),
                    handTrans=transl_gl.astype(fdtype),
                    handBeta=shape.astype(fdtype),
                    objCorners3DRest=np.zeros((8, 3)),
                )
            else:
                meta.update(handJoints3D=joints_gl[0].astype(fdtype), handBoundingBox=box)
            write_pickle(root / split / seq / "meta" / f"{fid}.pkl", meta, version)
            img = np.empty((480, 640, 3), np.uint8)
            img[:] = BACKGROUND
            u, v = WRIST_PIXEL
            img[v - 1 : v + 2, u - 1 : u + 2] = 255
            (root / split / seq / "rgb").mkdir(parents=True, exist_ok=True)
            Image.fromarray(img).save(root / split / seq / "rgb" / f"{fid}{ext}", quality=98)
            truth[(split, seq, fid)] = dict(
                joints_cv=joints_gl * FLIP,
                verts_cv=verts_gl * FLIP,
                pose_gl=pose,
                shape=shape,
                transl_gl=transl_gl,
                T_cam_obj=np.diag([1.0, -1.0, -1.0, 1.0]) @ T_gl_obj,
                box=box,
                obj=obj,
            )
    # an unannotated frame on disk but not in train.txt (the toolkit's ``anno['objRot'] is None``)
    write_pickle(root / "train" / "SM1" / "meta" / "0002.pkl", {"camMat": CAM, "objName": "006_mustard_bottle", "objRot": None, "objTrans": None, "handJoints3D": None, "handPose": None, "handTrans": None, "handBeta": None}, version)
    Image.fromarray(np.zeros((480, 640, 3), np.uint8)).save(root / "train" / "SM1" / "rgb" / f"0002{ext}")
    return truth


def quiet(*args, **kwargs) -> HO3D:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return HO3D(*args, **kwargs)


@pytest.fixture(scope="module")
def tree(tmp_path_factory):
    root = tmp_path_factory.mktemp("HO3D_v3")
    return root, write_tree(root, "v3")


@pytest.fixture(scope="module")
def tree_v2(tmp_path_factory):
    root = tmp_path_factory.mktemp("HO3D_v2")
    return root, write_tree(root, "v2", seed=1)


# ---------------------------------------------------------------------------- index


def test_category_mapping_follows_the_paper():
    assert {k for k, v in YCB_TO_CATEGORY.items() if v == "bottle"} == {
        "002_master_chef_can", "005_tomato_soup_can", "006_mustard_bottle", "007_tuna_fish_can", "021_bleach_cleanser"
    }
    assert {k for k, v in YCB_TO_CATEGORY.items() if v == "box"} == {
        "003_cracker_box", "004_sugar_box", "008_pudding_box", "009_gelatin_box", "010_potted_meat_can", "036_wood_block", "061_foam_brick"
    }
    assert ycb_category("025_mug") == "mug" and ycb_category("011_banana") == "other"


def test_lengths_splits_and_categories(tree):
    root, _ = tree
    ds = quiet(root, sdf_points=0)
    assert ds.frames == [("SM1", "0000"), ("SM1", "0001"), ("MC2", "0000")]  # banana skipped
    assert len(quiet(root, categories="all", sdf_points=0)) == 4
    assert quiet(root, categories=["box"], sdf_points=0).frames == [("MC2", "0000")]
    assert quiet(root, categories=["other"], sdf_points=0).frames == [("BB10", "0000")]
    ev = HO3D(root, "evaluation", sdf_points=0)
    assert ev.frames == [("MPM10", "0000")]  # the pitcher is "other"
    assert len(HO3D(root, "evaluation", categories="all", sdf_points=0)) == 2
    assert quiet(root, categories="all", sdf_points=0)[3]["category"] == "other"
    with pytest.raises(ValueError, match="unknown categories"):
        HO3D(root, categories=["banana"])
    with pytest.raises(ValueError, match="split"):
        HO3D(root, "test")
    with pytest.raises(ValueError, match="version"):
        HO3D(root, version="v4")


# ---------------------------------------------------------------------------- samples


def test_sample_keys_shapes_and_dtypes_without_mano(tree, monkeypatch, tmp_path):
    root, _ = tree
    monkeypatch.delenv("CHORD_MANO_PATH", raising=False)
    with pytest.warns(UserWarning, match="MANO is not configured") as record:
        ds = HO3D(root, size=64, sdf_points=50, sdf_pool=400, sdf_cache=tmp_path)
    assert len([w for w in record if "MANO" in str(w.message)]) == 1
    assert str(record[0].message).startswith("HO3D: MANO is not configured") and record[0].filename == __file__
    assert all(k in str(record[0].message) for k in HAND_KEYS)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        s = ds[0]
    expected = {
        "image": ((3, 64, 64), torch.float32), "K": ((3, 3), torch.float32),
        "obj_depth": ((64, 64), torch.float32), "obj_normal": ((3, 64, 64), torch.float32),
        "obj_mask": ((64, 64), torch.bool), "joints_cam": ((21, 3), torch.float32),
        "hand_pose": ((16, 3), torch.float32), "hand_shape": ((10,), torch.float32),
        "hand_transl": ((3,), torch.float32), "T_cam_obj": ((4, 4), torch.float32),
        "sdf_points_obj": ((50, 3), torch.float32), "sdf_points_cam": ((50, 3), torch.float32),
        "sdf": ((50,), torch.float32),
    }
    assert set(s) == set(expected) | {"category", "instance_id", "sample_id"}
    for key, (shape, dtype) in expected.items():
        assert tuple(s[key].shape) == shape and s[key].dtype == dtype, key
    assert (s["category"], s["instance_id"], s["sample_id"]) == ("bottle", "006_mustard_bottle", "v3/train/SM1/0000")
    assert not any(k in s for k in HAND_KEYS)
    assert 0.0 <= float(s["image"].min()) and float(s["image"].max()) <= 1.0


def test_joints_and_object_pose_in_opencv_frame(tree):
    root, truth = tree
    ds = quiet(root, size=96, sdf_points=0)
    for i, (seq, fid) in enumerate(ds.frames):
        s, gt = ds[i], truth[("train", seq, fid)]
        # flip and MANO+tips -> OpenPose reorder: every keypoint matches the OpenCV ground truth
        np.testing.assert_allclose(s["joints_cam"].numpy(), gt["joints_cv"], atol=1e-6)
        assert (s["joints_cam"][:, 2] > 0).all()
        np.testing.assert_allclose(s["T_cam_obj"].numpy(), gt["T_cam_obj"], atol=1e-6)


def test_joint_order_trap(tree):
    """handJoints3D index 16 is the thumb tip (MANO + tips); OpenPose puts it at 4."""
    root, truth = tree
    s = quiet(root, sdf_points=0)[0]
    stored = truth[("train", "SM1", "0000")]["joints_cv"][list(OPENPOSE_TO_MANO_TIPS)]
    np.testing.assert_allclose(s["joints_cam"][4].numpy(), stored[16], atol=1e-6)
    np.testing.assert_allclose(s["joints_cam"][20].numpy(), stored[20], atol=1e-6)  # pinky tip
    np.testing.assert_allclose(s["joints_cam"][5].numpy(), stored[1], atol=1e-6)  # index MCP


def test_hand_parameters_reproduce_the_hand_in_opencv_frame(tmp_path, mano_fixture, monkeypatch):
    """Without MANO the flipped root rotation / translation (wrist_rest = posed wrist - handTrans)
    re-pose the annotated hand in the OpenCV frame. The fixture hands come from the MANO look-alike,
    whose rest wrist is far from its origin, so a wrong wrist_rest shows."""
    mano = load_hand_model("mano", path=mano_fixture[0], use_pca=False, flat_hand_mean=True)
    assert float(mano.rest_joints()[0, 0].norm()) > 0.005  # (F - I) j0 would then be ~1 cm
    root = tmp_path / "ho3d"
    truth = write_tree(root, hand=mano, seed=5)
    monkeypatch.delenv("CHORD_MANO_PATH", raising=False)
    ds = quiet(root, sdf_points=0)
    for i, (seq, fid) in enumerate(ds.frames):
        s, gt = ds[i], truth[("train", seq, fid)]
        assert "hand_verts_cam" not in s
        np.testing.assert_allclose(s["hand_pose"][1:].numpy(), gt["pose_gl"][1:], atol=1e-6)  # fingers unchanged
        out = mano(s["hand_pose"].double()[None], s["hand_shape"].double()[None], s["hand_transl"].double()[None])
        np.testing.assert_allclose(out.joints[0].numpy(), gt["joints_cv"], atol=2e-5)
        np.testing.assert_allclose(out.vertices[0].numpy(), gt["verts_cv"], atol=2e-5)


def test_object_depth_reprojects_onto_the_posed_ycb_mesh(tree):
    """Metres and the YCB model frame as is (the fixture boxes are off-centre in it)."""
    root, truth = tree
    ds = quiet(root, size=96, sdf_points=0)
    for i, (seq, fid) in enumerate(ds.frames):
        s, gt = ds[i], truth[("train", seq, fid)]
        mesh = ds.instance_mesh(gt["obj"])
        np.testing.assert_allclose(mesh.vertices, box_mesh(gt["obj"]).vertices, atol=1e-8)
        pts, _ = unproject_depth(s["obj_depth"].double().numpy(), s["K"].double().numpy())
        assert len(pts) > 200 and s["obj_mask"].sum() == len(pts)
        assert 0.3 < np.median(pts[:, 2]) < 0.9  # metres, in front of the camera
        T = gt["T_cam_obj"]
        dist = MeshSDF(mesh.vertices @ T[:3, :3].T + T[:3, 3], mesh.faces).signed_distance(pts)
        assert np.abs(dist).max() < 2e-4


def test_pixel_centre_shift_and_rgb_order(tree_v2):
    """The wrist projects exactly onto pixel WRIST_PIXEL (HO-3D convention); in chord's crop the
    marker drawn on that pixel must be centred on project(joints_cam[0], K)."""
    root, truth = tree_v2
    ds = quiet(root, version="v2", size=256, sdf_points=0)
    gt = truth[("train", "SM1", "0000")]
    np.testing.assert_allclose(toolkit_project(gt["joints_cv"][:1] * FLIP)[0], WRIST_PIXEL, atol=1e-6)
    s = ds[0]
    img = s["image"].numpy()
    expected = project(s["joints_cam"][:1].double().numpy(), s["K"].double().numpy())[0]
    signal = np.clip(img[1] - BACKGROUND[1] / 255.0, 0, None)  # green: 30 background, 255 marker
    cx, cy = np.round(expected).astype(int)
    win = np.zeros_like(signal)
    win[cy - 12 : cy + 13, cx - 12 : cx + 13] = signal[cy - 12 : cy + 13, cx - 12 : cx + 13]
    rows, cols = np.mgrid[: win.shape[0], : win.shape[1]]
    centroid = np.array([(win * (cols + 0.5)).sum(), (win * (rows + 0.5)).sum()]) / win.sum()
    scale = float(s["K"][0, 0]) / CAM[0, 0]  # crop pixels per source pixel
    assert scale > 0.5  # so an unshifted camMat would be off by > 0.25 crop pixels
    np.testing.assert_allclose(centroid, expected, atol=0.1)
    # RGB, not BGR: the background stays red-dominant
    corner = img[:, :8, :8].reshape(3, -1).mean(1)
    np.testing.assert_allclose(corner, np.array(BACKGROUND) / 255.0, atol=0.02)


def test_v2_and_v3_image_extensions(tree, tree_v2, tmp_path):
    assert len(quiet(tree_v2[0], version="v2", sdf_points=0)) == 3
    with pytest.raises(FileNotFoundError, match=r"SM1/rgb/0000\.jpg"):
        quiet(tree_v2[0], version="v3", sdf_points=0)  # v2 tree has png only
    with pytest.raises(FileNotFoundError, match=r"SM1/rgb/0000\.png"):
        quiet(tree[0], version="v2", sdf_points=0)


def test_v2_python2_pickles_give_the_same_geometry(tree_v2):
    root, truth = tree_v2
    ds = quiet(root, version="v2", size=64, sdf_points=0)
    s = ds[2]
    gt = truth[("train", "MC2", "0000")]
    np.testing.assert_allclose(s["joints_cam"].numpy(), gt["joints_cv"], atol=1e-5)  # float32 in the file
    np.testing.assert_allclose(s["T_cam_obj"].numpy(), gt["T_cam_obj"], atol=1e-5)
    assert s["sample_id"] == "v2/train/MC2/0000" and s["category"] == "box"


def test_sdf_samples_deterministic_and_consistent(tree, tmp_path):
    root, truth = tree
    ds = quiet(root, size=32, sdf_points=64, sdf_pool=300, sdf_cache=tmp_path / "cache")
    a, b, c = ds[0], ds[0], ds[1]
    assert torch.equal(a["sdf_points_obj"], b["sdf_points_obj"]) and not torch.equal(a["sdf_points_obj"], c["sdf_points_obj"])
    assert list((tmp_path / "cache").glob("sdf_*.npz"))
    T = truth[("train", "SM1", "0000")]["T_cam_obj"]
    p = a["sdf_points_obj"].double().numpy()
    np.testing.assert_allclose(a["sdf_points_cam"].numpy(), p @ T[:3, :3].T + T[:3, 3], atol=1e-5)
    mesh = box_mesh("006_mustard_bottle")
    np.testing.assert_allclose(a["sdf"].numpy(), MeshSDF(mesh).signed_distance(p), atol=1e-5)


def test_default_sdf_cache_under_root(tree):
    root, _ = tree
    quiet(root, size=32, sdf_points=8, sdf_pool=100)[2]
    assert list((root / ".chord_sdf_cache").glob("sdf_*.npz"))


# ---------------------------------------------------------------------------- evaluation split


def test_evaluation_split_gives_object_only_samples(tree):
    root, truth = tree
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no MANO warning: this split has no hand pose
        ds = HO3D(root, "evaluation", size=128, sdf_points=16, sdf_pool=200, mano_path=None)
    assert ds.hand is None
    s = ds[0]
    gt = truth[("evaluation", "MPM10", "0000")]
    assert "joints_cam" not in s and not any(k in s for k in HAND_KEYS)
    assert not any(k in s for k in ("hand_pose", "hand_shape", "hand_transl"))
    np.testing.assert_allclose(s["hand_root_cam"].numpy(), gt["joints_cv"][0], atol=1e-6)
    np.testing.assert_allclose(s["T_cam_obj"].numpy(), gt["T_cam_obj"], atol=1e-6)
    # the crop is centred on the official hand box (+0.5: chord pixel centres)
    K_full = CAM.copy()
    K_full[:2, 2] += 0.5
    A = s["K"].double().numpy() @ np.linalg.inv(K_full)
    corners = np.array([[gt["box"][0], gt["box"][1], 1.0], [gt["box"][2], gt["box"][3], 1.0]]) + [0.5, 0.5, 0.0]
    mapped = (corners @ A.T)[:, :2]
    np.testing.assert_allclose(s["hand_box"].numpy(), mapped.ravel(), atol=1e-3)
    np.testing.assert_allclose(mapped.mean(0), [64.0, 64.0], atol=1e-3)
    pts, _ = unproject_depth(s["obj_depth"].double().numpy(), s["K"].double().numpy())
    mesh = box_mesh(gt["obj"])
    T = gt["T_cam_obj"]
    assert len(pts) > 100
    assert np.abs(MeshSDF(mesh.vertices @ T[:3, :3].T + T[:3, 3], mesh.faces).signed_distance(pts)).max() < 2e-4
    assert s["sample_id"] == "v3/evaluation/MPM10/0000" and s["category"] == "box"


def test_evaluation_without_object_pose_names_the_file(tmp_path):
    root = tmp_path / "ho3d"
    write_tree(root)
    meta_path = root / "evaluation" / "MPM10" / "meta" / "0000.pkl"
    with open(meta_path, "rb") as f:
        meta = pickle.load(f)
    meta["objRot"] = None
    write_pickle(meta_path, meta, "v3")
    with pytest.raises(ValueError, match=r"MPM10/meta/0000\.pkl.*objRot"):
        HO3D(root, "evaluation", sdf_points=0)[0]


# ---------------------------------------------------------------------------- MANO


def test_mano_gives_hand_vertices_and_maps(tmp_path, mano_fixture, monkeypatch):
    mano_path, arrays = mano_fixture
    mano = load_hand_model("mano", path=mano_path, use_pca=False, flat_hand_mean=True)
    root = tmp_path / "ho3d"
    truth = write_tree(root, hand=mano, seed=3)
    monkeypatch.setenv("CHORD_MANO_PATH", str(mano_path))  # the default lookup
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        ds = HO3D(root, size=96, sdf_points=0)
    for i in (0, 2):
        seq, fid = ds.frames[i]
        s, gt = ds[i], truth[("train", seq, fid)]
        verts_gl, _ = mano_reference(arrays, gt["pose_gl"], gt["shape"], gt["transl_gl"])  # independent numpy MANO
        np.testing.assert_allclose(s["hand_verts_cam"].numpy(), verts_gl * FLIP, atol=2e-5)
        assert s["hand_verts_cam"].shape == (778, 3)
        assert s["hand_mask"].any() and (s["visible"] == 2).any() and (s["visible"] == 1).any()
        assert (s["hand_depth"][s["hand_mask"]] > 0.3).all()
        assert s["hand_normal"].shape == (3, 96, 96)
        np.testing.assert_allclose(s["joints_cam"].numpy(), gt["joints_cv"], atol=1e-6)


# ---------------------------------------------------------------------------- traps and bad input


def test_unannotated_frame_raises_naming_the_meta_file(tmp_path):
    root = tmp_path / "ho3d"
    write_tree(root)
    with open(root / "train.txt", "a") as f:
        f.write("SM1/0002\n")  # on disk with objRot None, as unannotated frames are
    ds = quiet(root, sdf_points=0)
    assert len(ds) == 4
    with pytest.raises(ValueError, match=r"SM1/meta/0002\.pkl.*objRot"):
        ds[3]


def test_meta_is_read_through_the_safe_unpickler(tmp_path):
    root = tmp_path / "ho3d"
    write_tree(root)
    marker = tmp_path / "pwned"

    class Evil:
        def __reduce__(self):
            return os.system, (f"touch {marker}",)

    with open(root / "train" / "SM1" / "meta" / "0001.pkl", "wb") as f:
        pickle.dump({"objName": "006_mustard_bottle", "camMat": Evil()}, f, protocol=2)
    ds = quiet(root, sdf_points=0)  # the index reads only the first frame of each sequence
    with pytest.raises(UnsafePickleError, match=r"SM1/meta/0001\.pkl.*system"):
        ds[1]
    assert not marker.exists()


def test_object_name_changing_inside_a_sequence_is_an_error(tmp_path):
    root = tmp_path / "ho3d"
    write_tree(root)
    path = root / "train" / "SM1" / "meta" / "0001.pkl"
    with open(path, "rb") as f:
        meta = pickle.load(f)
    meta["objName"] = "025_mug"
    write_pickle(path, meta, "v3")
    with pytest.raises(ValueError, match=r"SM1/meta/0001\.pkl.*025_mug"):
        quiet(root, sdf_points=0)[1]


def test_missing_and_corrupt_files_are_named(tmp_path):
    root = tmp_path / "ho3d"
    write_tree(root)
    with pytest.raises(FileNotFoundError, match="nowhere"):
        HO3D(tmp_path / "nowhere")
    (root / "evaluation.txt").unlink()
    with pytest.raises(FileNotFoundError, match=r"evaluation\.txt"):
        HO3D(root, "evaluation")
    # a listed image: at construction, or (check_files=False) when the item is read
    (root / "train" / "MC2" / "rgb" / "0000.jpg").rename(root / "moved.jpg")
    with pytest.raises(FileNotFoundError, match=r"MC2/rgb/0000\.jpg"):
        quiet(root)
    ds = quiet(root, sdf_points=0, check_files=False)
    with pytest.raises(FileNotFoundError, match=r"MC2/rgb/0000\.jpg"):
        ds[2]
    (root / "moved.jpg").rename(root / "train" / "MC2" / "rgb" / "0000.jpg")
    # corrupt image
    (root / "train" / "SM1" / "rgb" / "0001.jpg").write_bytes(b"not a jpeg")
    with pytest.raises(ValueError, match=r"SM1/rgb/0001\.jpg"):
        quiet(root, sdf_points=0)[1]
    # missing / corrupt meta
    (root / "train" / "MC2" / "meta" / "0000.pkl").unlink()
    with pytest.raises(FileNotFoundError, match=r"MC2/meta/0000\.pkl"):
        quiet(root)
    (root / "train" / "MC2" / "meta" / "0000.pkl").write_bytes(b"\x80\x02garbage")
    with pytest.raises(ValueError, match=r"MC2/meta/0000\.pkl"):
        quiet(root)
    write_tree(root)
    # missing mesh
    (root / "models" / "003_cracker_box" / "textured_simple.obj").unlink()
    with pytest.raises(FileNotFoundError, match=r"003_cracker_box/textured_simple\.obj"):
        quiet(root)
    assert len(quiet(root, categories=["bottle"], sdf_points=0)) == 2  # not needed there
    (root / "models" / "003_cracker_box" / "textured_simple.obj").write_text("# empty\n")
    with pytest.raises(ValueError, match=r"003_cracker_box/textured_simple\.obj"):
        quiet(root, sdf_points=0)[2]
    # a model in millimetres (YCB models are metres)
    big = box_mesh("003_cracker_box")
    big.apply_scale(1000.0)
    write_ycb_obj(root / "models" / "003_cracker_box" / "textured_simple.obj", big)
    with pytest.raises(ValueError, match=r"003_cracker_box/textured_simple\.obj: 200 units across.*millimetres"):
        quiet(root, sdf_points=0)[2]
    # malformed split line
    (root / "train.txt").write_text("SM1/0000\nSM1-0001\n")
    with pytest.raises(ValueError, match=r"train\.txt:2"):
        quiet(root)
