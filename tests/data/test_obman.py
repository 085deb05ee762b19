"""chord.data.ObMan on a small fixture tree in the official ObMan layout.

The fixture is generated from known ground truth: a right hand from the MANO look-alike
(``mano_fixture``) posed by a GraspIt-style grasp (48-d axis-angle ``hand_pose`` and
``hand_trans`` in the grasp frame), ShapeNet-style ``model_normalized.obj`` boxes scaled by
``obj_scale``, and one rigid grasp -> Blender camera transform per sample, written the way
``obman_render/blender_grasps.py`` writes them: OpenGL camera coordinates in metres,
``affine_transform = rigid @ scale``, ``coords_2d = K @ cam_extr @ coords_3d``, lists for
the grasp entries, a protocol-3 pickle whose numpy globals are ``numpy.core.multiarray``.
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

from chord.data import ObMan
from chord.data.obman import SYNSET_TO_CATEGORY
from chord.data.sample import HAND_KEYS
from chord.geometry import axis_angle_to_matrix
from chord.geometry.camera import project, unproject_depth
from chord.hand import load_hand_model
from chord.io.safe_pickle import UnsafePickleError

FLIP = np.diag([1.0, -1.0, -1.0])  # the toolkits' cam_extr rotation
# the toolkits' cam_intr (obman/obman.py), = camutils.get_calib_matrix: 60 mm lens, 32 mm sensor, 256 px
OBMAN_K = np.array([[60 * 256 / 32, 0.0, 256 / 2], [0.0, 60 * 256 / 32, 256 / 2], [0.0, 0.0, 1.0]])
HALF_RAW = np.array([0.2, 0.4, 0.15])  # box half extents of the "normalised" ShapeNet model
AUTHORS_SHAPENET = "/sequoia/data2/dataset/shapenet/ShapeNetCore.v2"
SPECS = {  # split -> [(prefix, synset, model id, obj_scale, seed)]
    "train": [
        (0, "02876657", "bottle0a", 0.15, 1),
        (3, "02946921", "can00b", 0.12, 2),
        (7, "02880940", "bowl0c", 0.14, 3),
        (12, "03797390", "mug00d", 0.125, 4),
    ],
    "val": [(5, "03624134", "knife0e", 0.2, 5)],
}
BASE_SAMPLE_KEYS = {
    "image", "K", "obj_depth", "obj_normal", "obj_mask", "hand_pose", "hand_shape", "hand_transl",
    "joints_cam", "T_cam_obj", "category", "instance_id", "sample_id",
}
SDF_KEYS = {"sdf_points_obj", "sdf_points_cam", "sdf"}


# ---------------------------------------------------------------------- fixture writers
def rotvec(rng, angle=None) -> np.ndarray:
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    return axis * (rng.uniform(0.3, 2.5) if angle is None else angle)


def rotation(r: np.ndarray) -> np.ndarray:
    return axis_angle_to_matrix(torch.from_numpy(r)[None])[0].numpy()


def box_sdf(p: np.ndarray, half: np.ndarray) -> np.ndarray:
    """Exact signed distance to an axis-aligned box centred at the origin."""
    q = np.abs(p) - half
    return np.linalg.norm(np.maximum(q, 0), axis=1) + np.minimum(q.max(1), 0)


def write_shapenet_obj(path, mesh: trimesh.Trimesh) -> None:
    """A ShapeNetCore.v2-style OBJ: mtllib, groups, vt/vn, ``f v/vt/vn`` corners."""
    path.parent.mkdir(parents=True, exist_ok=True)
    lines = ["# ShapeNetCore.v2 style", "mtllib model_normalized.mtl", "g mesh0", "usemtl material_0"]
    lines += [f"v {x:.9f} {y:.9f} {z:.9f}" for x, y, z in mesh.vertices]
    lines += ["vt 0.5 0.5"] + [f"vn {x:.6f} {y:.6f} {z:.6f}" for x, y, z in mesh.vertex_normals]
    lines += ["f " + " ".join(f"{i + 1}/1/{i + 1}" for i in face) for face in mesh.faces]
    path.write_text("\n".join(lines) + "\n")


def dump_meta(path, meta: dict) -> None:
    """Protocol 3 (Blender's Python 3.5) with numpy 1.x global names, as the real files."""
    data = pickle.dumps(meta, protocol=3)
    assert b"cnumpy._core.multiarray\n" in data
    path.write_bytes(data.replace(b"cnumpy._core.multiarray\n", b"cnumpy.core.multiarray\n"))


def make_sample(hand, arrays, synset, model_id, scale, seed) -> tuple[dict, dict]:
    """(meta pickle dict, ground truth) of one ObMan-style sample."""
    rng = np.random.default_rng(seed)
    pose48 = np.concatenate([rotvec(rng), rng.normal(scale=0.25, size=45)])
    trans = np.array([0.0, 0.06, 0.01]) + rng.normal(scale=0.01, size=3)
    out = hand(torch.from_numpy(pose48)[None], torch.zeros(1, 10, dtype=torch.float64), torch.from_numpy(trans)[None])
    verts_g, joints_g = out.vertices[0].double().numpy(), out.joints[0].double().numpy()
    R = rotation(rotvec(rng))
    t = np.array([rng.uniform(-0.03, 0.03), rng.uniform(-0.03, 0.03), -rng.uniform(0.55, 0.7)])
    to_gl = lambda p: p @ R.T + t  # noqa: E731  grasp frame -> Blender (OpenGL) camera
    affine = np.eye(4)
    affine[:3, :3], affine[:3, 3] = scale * R, t
    joints_gl, verts_gl = to_gl(joints_g), to_gl(verts_g)
    coords_2d = project(joints_gl @ FLIP.T, OBMAN_K)
    pca_pose = pose48[3:] @ np.linalg.inv(arrays["hands_components"])
    meta = {
        "side": "right",
        "coords_2d": coords_2d.astype(np.float32),
        "coords_3d": joints_gl.astype(np.float32),
        "verts_3d": verts_gl.astype(np.float32),
        "affine_transform": affine.astype(np.float32),
        "obj_texture": "/sequoia/data3/textures/tex.jpg",
        "obj_path": f"{AUTHORS_SHAPENET}/{synset}/{model_id}/models/model_normalized.obj",
        "obj_scale": float(scale),
        "sample_id": model_id,
        "class_id": synset,
        "pca_pose": pca_pose,
        "grasp_quality": 0.7,
        "grasp_epsilon": 0.1,
        "grasp_volume": 0.02,
        "hand_trans": trans.tolist(),
        "hand_global_rot": pose48[:3].tolist(),
        "hand_pose": pose48.tolist(),
        "z": 0.6,
        "trans": np.zeros(3, np.float32),
        "pose": np.zeros(156, np.float32),
        "shape": np.zeros(16, np.float32),
        "mano_pose": pca_pose.astype(np.float32),
        "depth_min": np.float64(0.5),
        "depth_max": np.float64(0.8),
        "hand_depth_min": np.float64(0.5),
        "hand_depth_max": np.float64(0.7),
        "obj_depth_min": np.float64(0.5),
        "obj_depth_max": np.float64(0.7),
        "bg_path": "/sequoia/lsun/bg.jpg",
        "sh_coeffs": rng.normal(size=9),
        "body_tex": "/sequoia/textures/body.jpg",
        "obj_visibility_ratio": 0.8,
    }
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = FLIP @ R, FLIP @ t
    truth = {
        "pose48": pose48,
        "pca_pose": pca_pose,
        "joints_cam": joints_gl @ FLIP.T,
        "verts_cam": verts_gl @ FLIP.T,
        "T_cam_obj": T,
        "coords_2d": coords_2d,
        "scale": scale,
    }
    return meta, truth


def marker_joint(coords_2d) -> int:
    """The keypoint farthest from the principal point (the most sensitive to a wrong K)."""
    return int(np.argmax(np.linalg.norm(coords_2d - OBMAN_K[:2, 2], axis=1)))


def write_image(path, coords_2d, size=(256, 256)) -> None:
    """Black render with a Gaussian blob (sigma 1.5 px) centred on one keypoint's coords_2d.

    Sampled at pixel centres (integer + 0.5), saved as JPEG like ``rgb/*.jpg``.
    """
    c = coords_2d[marker_joint(coords_2d)]
    u, v = np.meshgrid(np.arange(size[0]) + 0.5, np.arange(size[1]) + 0.5)
    blob = np.exp(-((u - c[0]) ** 2 + (v - c[1]) ** 2) / (2 * 1.5**2))
    img = np.repeat((255 * blob).round().astype(np.uint8)[..., None], 3, axis=2)
    path.parent.mkdir(parents=True, exist_ok=True)
    Image.fromarray(img).save(path, quality=95)


def write_obman(base, hand, arrays, specs=SPECS) -> tuple:
    """Write ``base/obman`` and ``base/ShapeNetCore.v2``; return (root, shapenet_root, truth)."""
    root, shapenet = base / "obman", base / "ShapeNetCore.v2"
    truth = {}
    for split, rows in specs.items():
        for prefix, synset, model_id, scale, seed in rows:
            meta, gt = make_sample(hand, arrays, synset, model_id, scale, seed)
            name = f"{prefix:08d}"
            (root / split / "meta").mkdir(parents=True, exist_ok=True)
            dump_meta(root / split / "meta" / f"{name}.pkl", meta)
            write_image(root / split / "rgb" / f"{name}.jpg", gt["coords_2d"])
            mesh_path = shapenet / synset / model_id / "models" / "model_normalized.obj"
            if not mesh_path.exists():
                write_shapenet_obj(mesh_path, trimesh.creation.box(extents=2 * HALF_RAW))
            truth[(split, name)] = gt
    return root, shapenet, truth


@pytest.fixture(scope="module")
def mano_hand(mano_fixture):
    path, arrays = mano_fixture
    return load_hand_model("mano", path=path, flat_hand_mean=True).double(), arrays


@pytest.fixture(scope="module")
def tree(tmp_path_factory, mano_hand):
    hand, arrays = mano_hand
    return write_obman(tmp_path_factory.mktemp("obman_tree"), hand, arrays)


@pytest.fixture(autouse=True)
def _no_mano_env(monkeypatch):
    monkeypatch.delenv("CHORD_MANO_PATH", raising=False)


def open_ds(tree, split="train", **kw) -> ObMan:
    root, shapenet, _ = tree
    kw.setdefault("sdf_points", 0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        return ObMan(root, split, shapenet_root=shapenet, **kw)


def copy_tree(tree, tmp_path):
    """A private copy of the fixture tree (for tests that corrupt files)."""
    import shutil

    root, shapenet, truth = tree
    shutil.copytree(root, tmp_path / "obman")
    return tmp_path / "obman", shapenet, truth


# ---------------------------------------------------------------------- index, splits, categories
def test_splits_lengths_and_category_mapping(tree):
    ds = open_ds(tree)
    assert len(ds) == 3  # the bowl (02880940) is "other" and skipped
    assert [ds[i]["sample_id"] for i in range(3)] == ["train/00000000", "train/00000003", "train/00000012"]
    assert [ds[i]["category"] for i in range(3)] == ["bottle", "bottle", "mug"]  # can -> bottle
    assert ds.instance_ids == ("02876657/bottle0a/s0.15", "02946921/can00b/s0.12", "03797390/mug00d/s0.125")
    all_ds = open_ds(tree, categories="all")
    assert len(all_ds) == 4 and all_ds[2]["category"] == "other"
    assert len(open_ds(tree, categories=["mug"])) == 1
    assert len(open_ds(tree, "val")) == 1 and open_ds(tree, "val")[0]["category"] == "knife"
    assert SYNSET_TO_CATEGORY["02946921"] == "bottle" and "02880940" not in SYNSET_TO_CATEGORY
    with pytest.raises(ValueError, match="unknown categories"):
        open_ds(tree, categories=["bowl"])
    with pytest.raises(ValueError, match="unknown ObMan split"):
        open_ds(tree, "training")


def test_keys_shapes_dtypes_and_no_mano_warning(tree, tmp_path):
    root, shapenet, _ = tree
    with pytest.warns(UserWarning, match="MANO is not configured") as record:
        ds = ObMan(
            root, "train", shapenet_root=shapenet, size=64, sdf_points=50, sdf_cache=tmp_path,
            sdf_pool=500,
        )
    assert sum("MANO is not configured" in str(w.message) for w in record) == 1
    mano = next(w for w in record if "MANO is not configured" in str(w.message))
    message = str(mano.message)
    assert message.startswith("ObMan: MANO is not configured") and all(k in message for k in HAND_KEYS)
    assert "annotated wrist" in message and mano.filename == __file__  # points at the caller
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no further warning per item
        s = ds[0]
    assert set(s) == BASE_SAMPLE_KEYS | SDF_KEYS and not set(HAND_KEYS) & set(s)
    shapes = {
        "image": (3, 64, 64), "K": (3, 3), "obj_depth": (64, 64), "obj_normal": (3, 64, 64), "obj_mask": (64, 64),
        "hand_pose": (16, 3), "hand_shape": (10,), "hand_transl": (3,), "joints_cam": (21, 3), "T_cam_obj": (4, 4),
        "sdf_points_obj": (50, 3), "sdf_points_cam": (50, 3), "sdf": (50,),
    }
    for key, shape in shapes.items():
        assert tuple(s[key].shape) == shape, key
        assert s[key].dtype == (torch.bool if key == "obj_mask" else torch.float32), key
    assert all(isinstance(s[k], str) for k in ("category", "instance_id", "sample_id"))
    assert 0.0 <= float(s["image"].min()) and float(s["image"].max()) <= 1.0


# ---------------------------------------------------------------------- trap: OpenGL camera, units, K
def test_joints_are_opencv_metres_and_project_onto_coords_2d(tree):
    ds = open_ds(tree)
    _, _, truth = tree
    for i, name in enumerate(["00000000", "00000003", "00000012"]):
        gt = truth[("train", name)]
        joints = ds[i]["joints_cam"].double().numpy()
        np.testing.assert_allclose(joints, gt["joints_cam"], atol=1e-6)
        assert (joints[:, 2] > 0.4).all() and (joints[:, 2] < 0.9).all()  # OpenCV z forward, metres
        np.testing.assert_allclose(project(joints, OBMAN_K), gt["coords_2d"], atol=1e-3)  # the stored 2D


def test_fixed_intrinsics_align_crop_with_image(tree):
    ds = open_ds(tree, size=256)
    _, _, truth = tree
    for i, name in [(0, "00000000"), (1, "00000003"), (2, "00000012")]:
        s, gt = ds[i], truth[("train", name)]
        K = s["K"].double().numpy()
        assert K[0, 0] == pytest.approx(K[1, 1]) and K[0, 1] == 0
        k = marker_joint(gt["coords_2d"])
        u, v = project(s["joints_cam"].double().numpy()[k : k + 1], K)[0]
        assert 16 <= u < 240 and 16 <= v < 240
        # centroid of the blob drawn on the stored coords_2d, in the crop (pixel centres at +0.5)
        img = s["image"].numpy().mean(0)
        r0, c0 = int(v) - 15, int(u) - 15
        win = np.clip(img[r0 : r0 + 31, c0 : c0 + 31] - 0.05, 0, None)
        rows, cols = np.mgrid[r0 : r0 + 31, c0 : c0 + 31] + 0.5
        assert win.sum() > 5
        centroid = np.array([(win * cols).sum(), (win * rows).sum()]) / win.sum()
        np.testing.assert_allclose(centroid, [u, v], atol=0.4)


def test_image_of_other_size_is_refused(tree, tmp_path):
    root, shapenet, truth = copy_tree(tree, tmp_path)
    bad = root / "train" / "rgb" / "00000000.jpg"
    write_image(bad, truth[("train", "00000000")]["coords_2d"], size=(320, 240))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        ds = ObMan(root, "train", shapenet_root=shapenet, sdf_points=0)
    with pytest.raises(ValueError, match=r"00000000\.jpg.*256x256"):
        ds[0]


# ---------------------------------------------------------------------- trap: object pose, scale, mesh path
def test_object_pose_is_rigid_and_mesh_carries_obj_scale(tree):
    ds = open_ds(tree, size=96)
    _, _, truth = tree
    gt = truth[("train", "00000003")]
    s = ds[1]
    T = s["T_cam_obj"].double().numpy()
    np.testing.assert_allclose(T, gt["T_cam_obj"], atol=1e-5)
    np.testing.assert_allclose(T[:3, :3] @ T[:3, :3].T, np.eye(3), atol=1e-5)
    mesh = ds.instance_mesh(s["instance_id"])
    np.testing.assert_allclose(mesh.extents, 2 * HALF_RAW * gt["scale"], atol=1e-7)
    # the object depth map re-projects onto the ground-truth camera-frame object
    pts, _ = unproject_depth(s["obj_depth"].double().numpy(), s["K"].double().numpy())
    assert len(pts) > 200
    R, t = gt["T_cam_obj"][:3, :3], gt["T_cam_obj"][:3, 3]
    d = box_sdf((pts - t) @ R, HALF_RAW * gt["scale"])
    assert np.abs(d).max() < 1e-4


def test_affine_scale_disagreeing_with_obj_scale_is_refused(tree, tmp_path):
    root, shapenet, _ = copy_tree(tree, tmp_path)
    path = root / "train" / "meta" / "00000003.pkl"
    meta = pickle.loads(path.read_bytes())
    meta["obj_scale"] = 1.0  # affine_transform holds 0.12
    dump_meta(path, meta)
    with pytest.raises(ValueError, match=r"00000003\.pkl.*obj_scale"):
        open_ds((root, shapenet, None))


def test_mesh_path_is_remapped_from_the_authors_disk(tree):
    root, shapenet, _ = tree
    ds = open_ds(tree)
    assert str(ds._instances[ds.instance_ids[0]].mesh).startswith(str(shapenet))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        with pytest.raises(FileNotFoundError, match=r"/sequoia/data2/.*model_normalized\.obj.*shapenet_root"):
            ObMan(root, "train")  # obj_path as stored does not exist here


# ---------------------------------------------------------------------- trap: hand parameters
def test_hand_parameters_move_to_the_camera_without_mano(tree, mano_hand):
    hand, _ = mano_hand
    ds = open_ds(tree)
    _, _, truth = tree
    for i, name in [(0, "00000000"), (2, "00000012")]:
        gt, s = truth[("train", name)], ds[i]
        pose = s["hand_pose"].double()
        # fingers: hand_pose[3:] as is (full axis-angle, flat hand mean), not the PCA coefficients
        np.testing.assert_allclose(pose[1:].reshape(-1).numpy(), gt["pose48"][3:], atol=1e-6)
        assert np.abs(gt["pca_pose"] - gt["pose48"][3:]).max() > 0.1
        assert torch.equal(s["hand_shape"], torch.zeros(10))
        out = hand(pose[None], s["hand_shape"].double()[None], s["hand_transl"].double()[None])
        np.testing.assert_allclose(out.joints[0].numpy(), gt["joints_cam"], atol=2e-5)
        np.testing.assert_allclose(out.vertices[0].numpy(), gt["verts_cam"], atol=2e-5)


def test_with_mano_hand_vertices_and_maps(tree, mano_fixture, mano_hand):
    root, shapenet, truth = tree
    hand, _ = mano_hand
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # MANO configured: no warning
        ds = ObMan(root, "train", shapenet_root=shapenet, mano_path=mano_fixture[0], size=96, sdf_points=0)
    assert ds.has_hand_mesh
    s = ds[2]
    gt = truth[("train", "00000012")]
    assert set(HAND_KEYS) <= set(s)
    np.testing.assert_allclose(s["hand_verts_cam"].double().numpy(), gt["verts_cam"], atol=1e-6)
    out = hand(s["hand_pose"].double()[None], s["hand_shape"].double()[None], s["hand_transl"].double()[None])
    np.testing.assert_allclose(out.vertices[0].numpy(), gt["verts_cam"], atol=2e-5)
    mask = s["hand_mask"].numpy()
    assert mask.sum() > 50 and (s["visible"].numpy() == 2).sum() > 0
    uv = project(gt["verts_cam"], s["K"].double().numpy())
    inside = (uv >= 0).all(1) & (uv < 96).all(1)
    hits = mask[uv[inside, 1].astype(int), uv[inside, 0].astype(int)]
    assert hits.mean() > 0.6  # projected hand vertices fall on the rendered hand
    pts, _ = unproject_depth(s["hand_depth"].double().numpy(), s["K"].double().numpy())
    d = np.linalg.norm(pts[:, None] - gt["verts_cam"][None], axis=2).min(1)
    assert np.median(d) < 0.01


def test_environment_variable_configures_mano(tree, mano_fixture, monkeypatch):
    root, shapenet, _ = tree
    monkeypatch.setenv("CHORD_MANO_PATH", str(mano_fixture[0]))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        ds = ObMan(root, "train", shapenet_root=shapenet, sdf_points=0, size=32)
    assert ds.has_hand_mesh and "hand_verts_cam" in ds[0]


def test_left_hand_is_rejected(tree, tmp_path):
    root, shapenet, _ = copy_tree(tree, tmp_path)
    path = root / "train" / "meta" / "00000012.pkl"
    meta = pickle.loads(path.read_bytes())
    meta["side"] = "left"
    dump_meta(path, meta)
    with pytest.raises(ValueError, match=r"00000012\.pkl.*right hands only"):
        open_ds((root, shapenet, None))


# ---------------------------------------------------------------------- SDF
def test_sdf_samples_are_deterministic_and_exact(tree, tmp_path):
    root, shapenet, truth = tree
    kw = dict(sdf_points=300, sdf_cache=tmp_path / "cache", sdf_pool=2000, size=32)
    ds = open_ds(tree, **kw)
    a, b, c = ds[0], ds[0], ds[1]
    assert torch.equal(a["sdf_points_obj"], b["sdf_points_obj"]) and not torch.equal(a["sdf"], c["sdf"][:300])
    assert len(list((tmp_path / "cache").glob("sdf_*.npz"))) == 2
    gt = truth[("train", "00000000")]
    pts = a["sdf_points_obj"].double().numpy()
    np.testing.assert_allclose(a["sdf"].double().numpy(), box_sdf(pts, HALF_RAW * gt["scale"]), atol=2e-6)
    T = gt["T_cam_obj"]
    np.testing.assert_allclose(a["sdf_points_cam"].double().numpy(), pts @ T[:3, :3].T + T[:3, 3], atol=1e-5)
    fresh = open_ds(tree, **kw)  # another dataset object: same points from the disk cache
    assert torch.equal(fresh[0]["sdf_points_obj"], a["sdf_points_obj"])
    assert not SDF_KEYS & set(open_ds(tree, sdf_points=0, size=32)[0])


def test_default_sdf_cache_lives_under_the_root(tree, tmp_path):
    root, shapenet, _ = copy_tree(tree, tmp_path)
    assert not (root / ".chord_sdf_cache").exists()
    ds = open_ds((root, shapenet, None), sdf_points=10, sdf_pool=200, size=32)
    ds[0]
    files = list((root / ".chord_sdf_cache").glob("sdf_*.npz"))
    assert len(files) == 1
    with np.load(files[0]) as z:
        assert z["points"].shape == (200, 3) and z["sdf"].shape == (200,)  # the pool is sdf_pool samples


def test_sdf_cache_falls_back_to_the_temporary_folder(tree, tmp_path, monkeypatch):
    """A root where .chord_sdf_cache cannot be made (here a file is in the way) caches under <tmp>/chord_sdf_cache."""
    import tempfile

    root, shapenet, _ = copy_tree(tree, tmp_path)
    (root / ".chord_sdf_cache").write_text("not a folder")
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path / "tmp"))
    (tmp_path / "tmp").mkdir()
    a = open_ds((root, shapenet, None), sdf_points=10, sdf_pool=200, size=32)[0]
    assert len(list((tmp_path / "tmp" / "chord_sdf_cache").glob("sdf_*.npz"))) == 1
    b = open_ds((root, shapenet, None), sdf_points=10, sdf_pool=200, size=32)[0]  # read back from that cache
    assert torch.equal(a["sdf_points_obj"], b["sdf_points_obj"]) and torch.equal(a["sdf"], b["sdf"])


def test_instance_cache_keeps_the_most_recently_used():
    from chord.data.public import LruCache

    made = []
    cache = LruCache(2)
    get = lambda k: cache.get(k, lambda: made.append(k) or k.upper())  # noqa: E731
    assert [get("a"), get("b"), get("a"), get("c")] == ["A", "B", "A", "C"]  # "c" pushes out "b", not "a"
    assert "a" in cache and "b" not in cache and len(cache) == 2
    get("b")
    assert made == ["a", "b", "c", "b"]
    with pytest.raises(ValueError, match="capacity"):
        LruCache(0)


# ---------------------------------------------------------------------- bad input
def test_missing_files_name_the_file(tree, tmp_path):
    root, shapenet, _ = copy_tree(tree, tmp_path)
    with pytest.raises(FileNotFoundError, match="nowhere"):
        open_ds((tmp_path / "nowhere", shapenet, None))
    with pytest.raises(FileNotFoundError, match=r"test/meta"):
        open_ds((root, shapenet, None), "test")
    os.remove(root / "train" / "rgb" / "00000003.jpg")
    with pytest.raises(FileNotFoundError, match=r"rgb/00000003\.jpg"):
        open_ds((root, shapenet, None))
    os.remove(root / "train" / "meta" / "00000003.pkl")
    empty_shapenet = tmp_path / "ShapeNetEmpty"
    empty_shapenet.mkdir()
    with pytest.raises(FileNotFoundError, match=r"ShapeNetEmpty/02876657/bottle0a/models/model_normalized\.obj"):
        open_ds((root, empty_shapenet, None))


def test_corrupt_incomplete_and_unsafe_meta(tree, tmp_path):
    root, shapenet, _ = copy_tree(tree, tmp_path)
    path = root / "train" / "meta" / "00000007.pkl"
    meta = pickle.loads(path.read_bytes())
    path.write_bytes(b"\x80\x03garbage")
    with pytest.raises(ValueError, match=r"00000007\.pkl"):
        open_ds((root, shapenet, None))
    del meta["affine_transform"]
    dump_meta(path, meta)
    with pytest.raises(ValueError, match=r"00000007\.pkl.*affine_transform"):
        open_ds((root, shapenet, None))

    class Evil:
        def __reduce__(self):
            return (os.system, ("echo unsafe",))

    path.write_bytes(pickle.dumps({"side": Evil()}, protocol=3))
    with pytest.raises(UnsafePickleError, match=r"00000007\.pkl.*system"):
        open_ds((root, shapenet, None))


def test_bad_mesh_file_names_the_file(tree, tmp_path):
    import shutil

    root, shapenet, _ = tree
    bad_shapenet = tmp_path / "ShapeNetCore.v2"
    shutil.copytree(shapenet, bad_shapenet)
    mesh = bad_shapenet / "02876657" / "bottle0a" / "models" / "model_normalized.obj"
    mesh.write_text("v 0 0 zero\n")
    ds = open_ds((root, bad_shapenet, None))
    with pytest.raises(ValueError, match=r"bottle0a/models/model_normalized\.obj"):
        ds[0]
