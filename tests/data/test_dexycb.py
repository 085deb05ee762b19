"""DexYCB loader on a small tree in the official layout of NVlabs/dex-ycb-toolkit.

The fixture writes the real folder structure (10 subjects x 100 sequence folders, meta.yml,
per-camera color_%06d.jpg and labels_%06d.npz, pose.npz, calibration intrinsics and MANO
betas, models/<name>/textured_simple.obj) from known ground truth: 8 look-at cameras around
the origin, box / cylinder models, and a hand from the MANO look-alike fixture posed in PCA
space (3 root + 45 PCA, flat_hand_mean=False) in a world frame and re-expressed per camera.
Most sequences are fillers (left hand, banana) that the loader must skip without reading.
"""

from __future__ import annotations

import contextlib
import io
import re
import shutil
import warnings
from pathlib import Path

import numpy as np
import pytest
import trimesh
from PIL import Image
from scipy.spatial.transform import Rotation

from chord.data.dexycb import DexYCB, read_intrinsics, read_sequence_poses
from chord.geometry.camera import crop_intrinsics, hand_centred_box, project, unproject_depth
from tests.hand.conftest import mano_reference

SUBJECTS = [f"{d}-subject-{k:02d}" for k, d in enumerate(
    ["20200709", "20200813", "20200820", "20200903", "20200908", "20200918", "20200928", "20201002", "20201015",
     "20201022"], start=1)]
SERIALS = ["836212060125", "839512060362", "840412060917", "841412060263",
           "932122060857", "932122060861", "932122061900", "932122062010"]
# manopth: MANO joints + tips (thumb, index, middle, ring, little) -> the toolkit's joint order
MANOPTH_REORDER = [0, 13, 14, 15, 16, 1, 2, 3, 17, 4, 5, 6, 18, 10, 11, 12, 19, 7, 8, 9, 20]
TIP_VERTICES = [745, 317, 444, 556, 673]
BOX = (0.16, 0.21, 0.06)  # 003_cracker_box extents (m)
YCB_IDS = {"003_cracker_box": 2, "011_banana": 10, "021_bleach_cleanser": 12, "025_mug": 14}

# (subject index, sequence position, ycb names, grasp index, side, num_frames)
REAL = {
    "box": (0, 0, ["003_cracker_box", "011_banana"], 0, "right", 2),        # s0 train
    "mug": (0, 4, ["003_cracker_box", "025_mug"], 1, "right", 1),           # s0 val, grasped object second
    "left": (0, 9, ["025_mug"], 0, "left", 1),                              # s0 val, left hand
    "banana": (0, 14, ["011_banana"], 0, "right", 1),                       # s0 val, category "other"
    "bottle": (2, 39, ["021_bleach_cleanser"], 0, "right", 1),              # s0 test and s3 test
}
HAND_ABSENT = ("box", 3, 1)  # (sequence, camera index, frame): joint_3d all -1
OBJECT_ABSENT = ("box", 5, 0)  # grasped object's pose_y all 0
FILLER_FRAMES = 3


def intrinsics(c: int) -> tuple[float, float, float, float]:
    return 610.0 + c, 611.5 + c, 315.25 + c, 242.75 - c


def look_at(eye: np.ndarray) -> np.ndarray:
    """T_cam_world of an OpenCV camera at ``eye`` looking at the origin, world +y up."""
    z = -eye / np.linalg.norm(eye)
    up = np.array([0.0, 1.0, 0.0])
    y = -(up - up.dot(z) * z)
    y /= np.linalg.norm(y)
    x = np.cross(y, z)
    R = np.stack([x, y, z])  # rows: camera axes in world coordinates
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, -R @ eye
    return T


CAMERAS = [look_at(np.array([0.7 * np.sin(a), 0.25, -0.7 * np.cos(a)])) for a in np.arange(8) * np.pi / 4]


def models() -> dict[str, trimesh.Trimesh]:
    return {
        "003_cracker_box": trimesh.creation.box(extents=BOX),
        "011_banana": trimesh.creation.box(extents=(0.18, 0.04, 0.04)),
        "021_bleach_cleanser": trimesh.creation.cylinder(radius=0.05, height=0.25, sections=24),
        "025_mug": trimesh.creation.cylinder(radius=0.04, height=0.10, sections=24),
    }


def write_textured_obj(path: Path, mesh: trimesh.Trimesh, scale: float = 1.0) -> None:
    """textured_simple.obj style: mtllib, v / vn / vt, faces as v/vt/vn."""
    path.parent.mkdir(parents=True, exist_ok=True)
    lines = ["mtllib textured_simple.obj.mtl"]
    lines += [f"v {x:.7f} {y:.7f} {z:.7f}" for x, y, z in mesh.vertices * scale]
    lines += [f"vn {x:.6f} {y:.6f} {z:.6f}" for x, y, z in mesh.vertex_normals]
    lines += ["vt 0.5 0.5"] * len(mesh.vertices)
    lines += ["usemtl material_0"]
    lines += [f"f {a}/{a}/{a} {b}/{b}/{b} {c}/{c}/{c}" for a, b, c in mesh.faces + 1]
    path.write_text("\n".join(lines) + "\n")


def meta_text(names: list[str], grasp: int, side: str, calib: str, frames: int) -> str:
    serials = "".join(f"  - '{s}'\n" for s in SERIALS)
    ids = ", ".join(str(YCB_IDS[n]) for n in names)
    return (f"serials:\n{serials}num_frames: {frames}\nextrinsics: '20200702_151821'\nycb_ids: [{ids}]\n"
            f"ycb_grasp_ind: {grasp}\nmano_sides:\n  - '{side}'\nmano_calib:\n  - '{calib}'\n")


def world_hand(arrays: dict, rng: np.random.Generator, betas: np.ndarray):
    """A MANO hand (PCA pose) in the world frame, with its vertices and 21 toolkit-order joints."""
    root, pca = rng.normal(scale=0.4, size=3), rng.normal(scale=0.5, size=45)
    transl = np.array([-0.06, 0.0, 0.0]) + rng.normal(scale=0.005, size=3)
    full = np.concatenate([root, pca @ arrays["hands_components"] + arrays["hands_mean"]]).reshape(16, 3)
    verts, joints16 = mano_reference(arrays, full, betas, transl)
    joints = np.concatenate([joints16, verts[TIP_VERTICES]])[MANOPTH_REORDER]
    return root, pca, transl, verts, joints


def build_tree(root: Path, arrays: dict) -> dict:
    """Write the DexYCB tree; return the ground truth per sample id and per sequence."""
    rng = np.random.default_rng(7)
    j0_rest = {}
    truth: dict = {"samples": {}, "sequences": {}}
    for c, serial in enumerate(SERIALS):
        fx, fy, ppx, ppy = intrinsics(c)
        p = root / "calibration" / "intrinsics" / f"{serial}_640x480.yml"
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(f"color:\n  fx: {fx}\n  fy: {fy}\n  ppx: {ppx}\n  ppy: {ppy}\n"
                     f"depth:\n  fx: 385.1\n  fy: 385.1\n  ppx: 320.9\n  ppy: 238.2\n")
    betas_of = {}
    for k, subject in enumerate(SUBJECTS):
        calib = f"{subject[:8]}_140042_subject-{k + 1:02d}_right"
        betas = rng.normal(scale=0.5, size=10)
        betas_of[k] = (calib, betas)
        p = root / "calibration" / f"mano_{calib}" / "mano.yml"
        p.parent.mkdir(parents=True)
        p.write_text("betas: [" + ", ".join(repr(float(b)) for b in betas) + "]\n")
        v_shaped = arrays["v_template"] + arrays["shapedirs"] @ betas
        j0_rest[k] = (arrays["J_regressor"] @ v_shaped)[0]
    for name, mesh in models().items():
        write_textured_obj(root / "models" / name / "textured_simple.obj", mesh)

    real_at = {(v[0], v[1]): key for key, v in REAL.items()}
    for k, subject in enumerate(SUBJECTS):
        names = [f"{subject[:8]}_{100000 + 137 * i:06d}" for i in range(100)]
        calib, betas = betas_of[k]
        for i in rng.permutation(100):  # created out of order: the loader must sort the listing
            seq_dir = root / subject / names[i]
            seq_dir.mkdir(parents=True)
            key = real_at.get((k, i))
            if key is None:
                (seq_dir / "meta.yml").write_text(meta_text(["011_banana"], 0, "left", calib, FILLER_FRAMES))
                continue
            _, _, objs, grasp, side, frames = REAL[key]
            (seq_dir / "meta.yml").write_text(meta_text(objs, grasp, side, calib, frames))
            truth["sequences"][key] = f"{subject}/{names[i]}"
            pose_y_world = np.zeros((frames, len(objs), 7), np.float32)
            pose_m_world = np.zeros((frames, 1, 51), np.float32)
            for f in range(frames):
                root_w, pca, transl_w, verts_w, joints_w = world_hand(arrays, rng, betas)
                T_world_obj = []
                for o in range(len(objs)):
                    T = np.eye(4)
                    T[:3, :3] = Rotation.random(random_state=int(rng.integers(1 << 30))).as_matrix()
                    T[:3, 3] = [0.05, 0.0, 0.0] if o == grasp else [0.05, 0.12, 0.1]
                    T_world_obj.append(T)
                    pose_y_world[f, o] = np.concatenate([Rotation.from_matrix(T[:3, :3]).as_quat(), T[:3, 3]])
                pose_m_world[f, 0] = np.concatenate([root_w, pca, transl_w])
                for c, serial in enumerate(SERIALS):
                    T_cw = CAMERAS[c]
                    R, t = T_cw[:3, :3], T_cw[:3, 3]
                    fx, fy, ppx, ppy = intrinsics(c)
                    joints = joints_w @ R.T + t
                    uv = np.stack([fx * joints[:, 0] / joints[:, 2] + ppx, fy * joints[:, 1] / joints[:, 2] + ppy], 1)
                    root_c = (Rotation.from_matrix(R) * Rotation.from_rotvec(root_w)).as_rotvec()
                    transl_c = R @ (j0_rest[k] + transl_w) + t - j0_rest[k]
                    pose_m = np.concatenate([root_c, pca, transl_c])[None]
                    pose_y = np.stack([(T_cw @ T)[:3] for T in T_world_obj])
                    hand_absent = (key, c, f) == HAND_ABSENT
                    if hand_absent:
                        joint_3d, joint_2d, pose_m = -np.ones((1, 21, 3)), -np.ones((1, 21, 2)), np.zeros((1, 51))
                    else:
                        joint_3d, joint_2d = joints[None], uv[None]
                    if (key, c, f) == OBJECT_ABSENT:
                        pose_y[grasp] = 0.0
                    cam_dir = seq_dir / serial
                    cam_dir.mkdir(exist_ok=True)
                    np.savez_compressed(
                        cam_dir / f"labels_{f:06d}.npz",
                        seg=np.zeros((480, 640), np.uint8),
                        pose_y=pose_y.astype(np.float32),
                        pose_m=pose_m.astype(np.float32),
                        joint_3d=joint_3d.astype(np.float32),
                        joint_2d=joint_2d.astype(np.float32),
                    )
                    image = np.full((480, 640, 3), 90, np.uint8)
                    if not hand_absent:
                        for u, v in np.round(uv).astype(int):  # pixel whose (integer) centre is nearest
                            image[max(v - 4, 0) : v + 5, max(u - 4, 0) : u + 5] = (220, 30, 30)
                    Image.fromarray(image).save(cam_dir / f"color_{f:06d}.jpg", quality=95)
                    truth["samples"][f"{subject}/{names[i]}/{serial}/{f:06d}"] = dict(
                        joints=joints, uv=uv, T_cam_obj=T_cw @ T_world_obj[grasp],
                        T_cam_other=[T_cw @ T for T in T_world_obj], verts=verts_w @ R.T + t, root_c=root_c,
                        fingers=(pca @ arrays["hands_components"] + arrays["hands_mean"]).reshape(15, 3),
                        pose_m=pose_m[0], betas=betas, T_world_obj=T_world_obj[grasp], K_off=(fx, fy, ppx, ppy),
                    )
            np.savez(seq_dir / "pose.npz", pose_y=pose_y_world, pose_m=pose_m_world)
            truth["sequences"][key + "_pose_world"] = pose_y_world
    return truth


@pytest.fixture(scope="module")
def tree(tmp_path_factory, mano_fixture):
    root = tmp_path_factory.mktemp("dexycb")
    truth = build_tree(root, mano_fixture[1])
    return root, truth


def make(root, split="val", **kw) -> DexYCB:
    kw.setdefault("size", 64)
    kw.setdefault("sdf_points", 0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        return DexYCB(root, split, **kw)


def ids_of(ds: DexYCB) -> list[str]:
    return [ds.sample_id(i) for i in range(len(ds))]


@contextlib.contextmanager
def replaced(path: Path, content: bytes | None):
    """Temporarily replace (or with None, remove) a file of the shared tree."""
    backup = path.with_name(path.name + ".bak")
    path.rename(backup)
    try:
        if content is not None:
            path.write_bytes(content)
        yield path
    finally:
        if path.exists():
            path.unlink()
        backup.rename(path)


# ----------------------------------------------------------------------------- splits and index
def test_s0_splits_lengths_and_order(tree):
    root, truth = tree
    seq = truth["sequences"]
    train, val, test = make(root, "train"), make(root, "val"), make(root, "test")
    # train: the box sequence, 8 cameras x 2 frames minus the hand-absent and the object-absent frame
    assert len(train) == 14 and len(val) == 8 and len(test) == 8
    expected = [f"{seq['box']}/{s}/{f:06d}" for s in SERIALS for f in range(2)]
    expected.remove(f"{seq['box']}/{SERIALS[3]}/000001")
    expected.remove(f"{seq['box']}/{SERIALS[5]}/000000")
    assert ids_of(train) == expected  # toolkit order: camera-major, then frame
    assert ids_of(val) == [f"{seq['mug']}/{s}/000000" for s in SERIALS]
    assert ids_of(test) == [f"{seq['bottle']}/{s}/000000" for s in SERIALS]


@pytest.mark.parametrize(
    "setup,split,n", [("s1", "train", 30), ("s1", "val", 0), ("s1", "test", 0), ("s2", "val", 4), ("s2", "test", 4),
                      ("s3", "train", 22), ("s3", "test", 8)]
)
def test_other_setups(tree, setup, split, n):
    root, _ = tree
    assert len(make(root, split, setup=setup)) == n


def test_toolkit_ids_count_every_frame_of_the_split(tree):
    root, _ = tree
    # s0 test: subject 03's sequences at positions 4, 9, ..., 39: seven fillers of 8 cameras x 3 frames first
    np.testing.assert_array_equal(make(root, "test").toolkit_ids, 7 * 8 * FILLER_FRAMES + np.arange(8))
    train = make(root, "train")
    expected = [c * 2 + f for c in range(8) for f in range(2) if (c, f) not in ((3, 1), (5, 0))]
    np.testing.assert_array_equal(train.toolkit_ids, expected)
    # the banana sequence comes after the mug (1 frame) and the left-hand (1 frame) sequence
    every = make(root, "val", categories="all")
    np.testing.assert_array_equal(every.toolkit_ids, np.r_[np.arange(8), 16 + np.arange(8)])


def test_unknown_setup_or_split(tree):
    root, _ = tree
    with pytest.raises(ValueError, match="setup/split"):
        make(root, "val", setup="s9")
    with pytest.raises(ValueError, match="setup/split"):
        make(root, "validation")


# ----------------------------------------------------------------------------- sample content
def test_keys_shapes_dtypes_and_no_mano_warning(tree):
    root, _ = tree
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        ds = DexYCB(root, "val", size=48, sdf_points=32, sdf_pool=400, sdf_cache=root.parent / "sdf_a")
    mano_warnings = [w for w in caught if "MANO is not configured" in str(w.message)]
    assert len(mano_warnings) == 1 and "hand_pose_pca" in str(mano_warnings[0].message)
    assert "hand_verts_cam" in str(mano_warnings[0].message)
    s = ds[0]
    expected = {
        "image": ((3, 48, 48), "float32"), "K": ((3, 3), "float32"), "obj_depth": ((48, 48), "float32"),
        "obj_normal": ((3, 48, 48), "float32"), "obj_mask": ((48, 48), "bool"), "joints_cam": ((21, 3), "float32"),
        "T_cam_obj": ((4, 4), "float32"), "hand_shape": ((10,), "float32"), "hand_transl": ((3,), "float32"),
        "hand_pose_pca": ((48,), "float32"), "sdf_points_obj": ((32, 3), "float32"),
        "sdf_points_cam": ((32, 3), "float32"), "sdf": ((32,), "float32"),
    }
    strings = {"category", "instance_id", "sample_id"}
    assert set(s) == set(expected) | strings  # no hand_pose, no hand mesh keys without MANO
    for key, (shape, dtype) in expected.items():
        assert tuple(s[key].shape) == shape and str(s[key].dtype) == f"torch.{dtype}", key
    assert (s["category"], s["instance_id"]) == ("mug", "025_mug")
    assert s["obj_mask"].any() and float(s["image"].min()) >= 0 and float(s["image"].max()) <= 1


def test_joints_object_pose_and_hand_parameters_match_ground_truth(tree):
    root, truth = tree
    ds = make(root, "val")
    for i in range(len(ds)):
        s, gt = ds[i], truth["samples"][ds.sample_id(i)]
        np.testing.assert_allclose(s["joints_cam"].numpy(), gt["joints"], atol=2e-6)  # metres, camera frame
        # the grasped object is ycb_ids[ycb_grasp_ind] = the second object; its pose is pose_y[1]
        np.testing.assert_allclose(s["T_cam_obj"].numpy(), gt["T_cam_obj"], atol=2e-6)
        assert not np.allclose(s["T_cam_obj"].numpy(), gt["T_cam_other"][0], atol=1e-2)
        np.testing.assert_allclose(s["hand_pose_pca"].numpy(), gt["pose_m"][:48], atol=1e-6)
        np.testing.assert_allclose(s["hand_transl"].numpy(), gt["pose_m"][48:], atol=1e-6)
        np.testing.assert_allclose(s["hand_shape"].numpy(), gt["betas"], atol=1e-6)


def test_intrinsics_move_pixel_centres_by_half_a_pixel(tree):
    root, truth = tree
    K = read_intrinsics(root / "calibration" / "intrinsics" / f"{SERIALS[2]}_640x480.yml")
    fx, fy, ppx, ppy = intrinsics(2)
    np.testing.assert_allclose(K, [[fx, 0, ppx + 0.5], [0, fy, ppy + 0.5], [0, 0, 1]])
    ds = make(root, "val", size=128)
    mesh = ds.instance_mesh("025_mug")
    for i in (0, 5):
        s, gt = ds[i], truth["samples"][ds.sample_id(i)]
        fx, fy, ppx, ppy = gt["K_off"]
        K_full = np.array([[fx, 0, ppx + 0.5], [0, fy, ppy + 0.5], [0, 0, 1]])
        obj_cam = mesh.vertices @ gt["T_cam_obj"][:3, :3].T + gt["T_cam_obj"][:3, 3]
        box = hand_centred_box(project(gt["joints"], K_full), project(obj_cam, K_full))
        np.testing.assert_allclose(s["K"].numpy(), crop_intrinsics(K_full, box, 128), rtol=1e-5, atol=1e-3)
        # the official 2D joints (integer pixel centres) are the projections of the 3D joints, +0.5 in chord
        np.testing.assert_allclose(project(gt["joints"], K_full), gt["uv"] + 0.5, atol=1e-9)
        # the joints, projected with the crop's K, land on the red marks drawn at the official 2D joints
        uv = project(s["joints_cam"].numpy(), s["K"].numpy())
        cols, rows = np.floor(uv).astype(int).T
        img = s["image"].numpy()
        assert (img[0, rows, cols] > 0.6).all() and (img[1, rows, cols] < 0.35).all()


def test_image_content_follows_the_half_pixel_shift(tree, tmp_path):
    """A horizontal grey ramp: the crop must sample the source where chord's K says (centres at +0.5).

    The crop's K alone cannot show the shift (the crop box moves with the projections), the
    pixels can: forgetting it samples the ramp half a pixel to the left (-0.2 grey levels).
    """
    root, truth = tree
    ds = make(root, "val", size=96)
    i = 2
    sid = ds.sample_id(i)
    fx, fy, ppx, ppy = truth["samples"][sid]["K_off"]
    slope = 0.4  # grey levels per pixel: pixel column c holds round(0.4 c), its centre at c + 0.5
    ramp = np.round(slope * np.arange(640)).astype(np.uint8)
    Image.fromarray(np.repeat(np.tile(ramp, (480, 1))[..., None], 3, 2)).save(tmp_path / "r.jpg", quality=100, subsampling=0)
    with replaced(root / (sid.rsplit("/", 1)[0]) / f"color_{sid.rsplit('/', 1)[1]}.jpg", (tmp_path / "r.jpg").read_bytes()):
        s = ds[i]
    K = s["K"].numpy().astype(np.float64)
    scale = K[0, 0] / fx
    x0 = (ppx + 0.5) - K[0, 2] / scale  # crop box left edge in chord's full-image coordinates
    y0 = (ppy + 0.5) - K[1, 2] / (K[1, 1] / fy)
    xs = x0 + (np.arange(96) + 0.5) / scale
    ys = y0 + (np.arange(96) + 0.5) / scale
    inside = ((xs > 3) & (xs < 637))[None, :] & ((ys > 3) & (ys < 477))[:, None]
    assert inside.sum() > 2000
    expected = slope * (xs - 0.5) / 255.0
    residual = (s["image"][0].numpy() - expected[None, :])[inside]
    assert abs(residual.mean()) < 0.06 / 255.0, residual.mean() * 255


def test_object_depth_reprojects_onto_the_posed_box(tree):
    root, truth = tree
    ds = make(root, "train", size=64)
    s, gt = ds[2], truth["samples"][ds.sample_id(2)]
    pts_cam, _ = unproject_depth(s["obj_depth"].numpy(), s["K"].numpy())
    assert len(pts_cam) > 50
    T_obj_cam = np.linalg.inv(gt["T_cam_obj"])
    pts_obj = pts_cam @ T_obj_cam[:3, :3].T + T_obj_cam[:3, 3]
    # every point lies on the surface of the 0.16 x 0.21 x 0.06 m box
    np.testing.assert_allclose(np.abs(pts_obj / (np.array(BOX) / 2)).max(1), 1.0, atol=2e-3)


def test_absent_hand_and_absent_object_pose_frames_are_skipped(tree):
    root, truth = tree
    ids = ids_of(make(root, "train"))
    seq = truth["sequences"]["box"]
    assert f"{seq}/{SERIALS[3]}/000001" not in ids and f"{seq}/{SERIALS[3]}/000000" in ids
    assert f"{seq}/{SERIALS[5]}/000000" not in ids and f"{seq}/{SERIALS[5]}/000001" in ids
    # the skipped frames are really there, with joint_3d all -1 (the toolkit's "no hand")
    label = np.load(root / seq / SERIALS[3] / "labels_000001.npz")
    assert np.all(label["joint_3d"] == -1)


def test_left_hand_sequences_are_skipped(tree):
    root, truth = tree
    left = truth["sequences"]["left"]
    assert (root / left / SERIALS[0] / "labels_000000.npz").is_file()  # complete, but a left hand
    for cats in (None, "all"):
        assert not any(i.startswith(left) for i in ids_of(make(root, "val", categories=cats)))


def test_categories_filter_and_other(tree):
    root, truth = tree
    every = make(root, "val", categories="all")
    assert len(every) == 16
    banana = [every[i] for i in range(len(every)) if every.sample_id(i).startswith(truth["sequences"]["banana"])]
    assert len(banana) == 8 and {(s["category"], s["instance_id"]) for s in banana} == {("other", "011_banana")}
    assert len(make(root, "val", categories=["mug"])) == 8
    assert len(make(root, "val", categories=["bottle"])) == 0
    assert len(make(root, "test", categories="bottle")) == 8
    with pytest.raises(ValueError, match="unknown categories"):
        make(root, "val", categories=["spoon"])


def test_categories_argument_is_the_shared_one(tree):
    """Names are matched as chord.objects.categories does (case, '-'), "other" alone keeps the rest,
    and an unknown name is refused with the names and the choices in the message."""
    root, _ = tree
    mug = ids_of(make(root, "val", categories=["mug"]))
    assert ids_of(make(root, "val", categories="MUG")) == mug and len(mug) == 8
    assert ids_of(make(root, "val", categories=("Mug", "box"))) == mug  # the val split has no box frame
    every = ids_of(make(root, "val", categories="all"))
    assert every[:8] == mug and ids_of(make(root, "val", categories=["other"])) == every[8:]  # the banana
    with pytest.raises(ValueError, match=r"unknown categories \['spoon', 'bowl'\];.*'trigger_sprayer', 'other'"):
        make(root, "val", categories=["mug", "spoon", "bowl"])
    assert len(make(root, "val", categories=[])) == 0


def test_sequence_pose_npz_quaternions_are_xyzw_and_world_frame(tree):
    root, truth = tree
    seq = truth["sequences"]["mug"]
    T, valid, pose_m = read_sequence_poses(root / seq / "pose.npz")
    gt = truth["samples"][f"{seq}/{SERIALS[0]}/000000"]
    assert T.shape == (1, 2, 4, 4) and valid.all() and pose_m.shape == (1, 1, 51)
    np.testing.assert_allclose(T[0, 1], gt["T_world_obj"], atol=1e-6)
    # the loader's T_cam_obj comes from the camera-frame labels, not from these world poses
    s = make(root, "val")[0]
    assert not np.allclose(s["T_cam_obj"].numpy(), T[0, 1], atol=1e-2)


def test_pose_npz_absent_entries(tmp_path):
    q = Rotation.from_rotvec([0.3, -0.2, 0.9]).as_quat()  # scipy: (x, y, z, w)
    pose_y = np.array([[np.r_[q, 0.1, 0.2, 0.3], [0, 0, 0, 1, 0, 0, 0]]], np.float32)
    np.savez(tmp_path / "pose.npz", pose_y=pose_y, pose_m=np.zeros((1, 1, 51), np.float32))
    T, valid, _ = read_sequence_poses(tmp_path / "pose.npz")
    np.testing.assert_array_equal(valid, [[True, False]])
    np.testing.assert_allclose(T[0, 0, :3, :3], Rotation.from_rotvec([0.3, -0.2, 0.9]).as_matrix(), atol=1e-6)
    np.testing.assert_allclose(T[0, 0, :3, 3], [0.1, 0.2, 0.3], atol=1e-7)
    np.testing.assert_allclose(T[0, 1], np.eye(4))


def test_sdf_samples_are_deterministic_and_exact(tree):
    root, _ = tree
    kw = dict(sdf_points=64, sdf_pool=600, sdf_cache=root.parent / "sdf_b")
    a, b = make(root, "train", **kw), make(root, "train", **kw)
    s, t = a[1], b[1]
    np.testing.assert_array_equal(s["sdf_points_obj"].numpy(), t["sdf_points_obj"].numpy())
    assert not np.array_equal(s["sdf_points_obj"].numpy(), a[2]["sdf_points_obj"].numpy())
    T = s["T_cam_obj"].numpy().astype(np.float64)
    p = s["sdf_points_obj"].numpy().astype(np.float64)
    np.testing.assert_allclose(s["sdf_points_cam"].numpy(), p @ T[:3, :3].T + T[:3, 3], atol=1e-6)
    q = np.abs(p) - np.array(BOX) / 2  # analytic signed distance of the box
    box_sdf = np.linalg.norm(np.maximum(q, 0), axis=1) + np.minimum(q.max(1), 0)
    np.testing.assert_allclose(s["sdf"].numpy(), box_sdf, atol=1e-5)
    assert "sdf" not in make(root, "train", sdf_points=0)[1]


def test_with_mano_hand_pose_is_decoded_and_hand_maps_exist(tree, mano_fixture):
    root, truth = tree
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no MANO warning
        ds = DexYCB(root, "val", size=64, sdf_points=0, mano_path=mano_fixture[0])
    for i in (0, 3):
        s, gt = ds[i], truth["samples"][ds.sample_id(i)]
        pose = s["hand_pose"].numpy().astype(np.float64)
        assert pose.shape == (16, 3)
        np.testing.assert_allclose(Rotation.from_rotvec(pose[0]).as_matrix(),
                                   Rotation.from_rotvec(gt["root_c"]).as_matrix(), atol=1e-5)
        np.testing.assert_allclose(pose[1:], gt["fingers"], atol=1e-5)  # PCA decoded, hand mean added
        np.testing.assert_allclose(s["hand_verts_cam"].numpy(), gt["verts"], atol=2e-5)
        np.testing.assert_allclose(s["hand_pose_pca"].numpy(), gt["pose_m"][:48], atol=1e-6)
        assert s["hand_mask"].any() and (s["visible"] == 2).any() and s["hand_depth"].max() > 0
        assert tuple(s["hand_normal"].shape) == (3, 64, 64)


# ----------------------------------------------------------------------------- caches and errors
def test_index_cache_is_reused(tree, tmp_path):
    root, truth = tree
    seq = truth["sequences"]["mug"]
    assert len(make(root, "val", index_cache=tmp_path / "idx")) == 8
    label = root / seq / SERIALS[1] / "labels_000000.npz"
    data = dict(np.load(label))
    data["joint_3d"] = -np.ones((1, 21, 3), np.float32)
    buf = tmp_path / "absent.npz"
    np.savez(buf, **data)
    with replaced(label, buf.read_bytes()):
        assert len(make(root, "val", index_cache=tmp_path / "idx")) == 8  # cached
        assert len(make(root, "val", index_cache=tmp_path / "fresh")) == 7  # rescanned


def test_missing_root_subject_and_sequence_count(tmp_path, tree):
    root, _ = tree
    with pytest.raises(FileNotFoundError, match="nowhere"):
        make(tmp_path / "nowhere")
    partial = tmp_path / "partial"
    shutil.copytree(root / "calibration", partial / "calibration")
    with pytest.raises(FileNotFoundError, match=SUBJECTS[0]):
        make(partial, "val")
    (partial / SUBJECTS[0]).mkdir()
    for i in range(99):
        (partial / SUBJECTS[0] / f"20200709_{i:06d}").mkdir()
    with pytest.raises(ValueError, match=f"{SUBJECTS[0]}.*100 sequence folders"):
        make(partial, "val")


@pytest.mark.parametrize("what", ["meta", "intrinsics", "betas", "model", "label"])
def test_missing_files_are_named(tree, tmp_path, what):
    root, truth = tree
    seq = truth["sequences"]["mug"]
    path = {
        "meta": root / seq / "meta.yml",
        "intrinsics": root / "calibration" / "intrinsics" / f"{SERIALS[4]}_640x480.yml",
        "betas": next((root / "calibration").glob("mano_*subject-01*")) / "mano.yml",
        "model": root / "models" / "025_mug" / "textured_simple.obj",
        "label": root / seq / SERIALS[2] / "labels_000000.npz",
    }[what]
    with replaced(path, None), pytest.raises(FileNotFoundError, match=re.escape(str(path))):
        make(root, "val", index_cache=tmp_path / "idx")


def test_missing_or_corrupt_image_is_named(tree):
    root, truth = tree
    ds = make(root, "val")
    path = root / truth["sequences"]["mug"] / SERIALS[0] / "color_000000.jpg"
    with replaced(path, None), pytest.raises(FileNotFoundError, match=re.escape(str(path))):
        ds[0]
    with replaced(path, b"not a jpeg"), pytest.raises(ValueError, match=re.escape(str(path))):
        ds[0]
    buf = io.BytesIO()
    Image.fromarray(np.full((240, 320, 3), 90, np.uint8)).save(buf, format="JPEG")  # K holds for 640x480 only
    with replaced(path, buf.getvalue()), pytest.raises(ValueError, match=re.escape(str(path)) + ".*320x240, expected 640x480"):
        ds[0]
    assert ds[-8]["sample_id"] == ds[0]["sample_id"]  # negative indices count from the end
    with pytest.raises(IndexError, match="index 8 out of range for 8 DexYCB samples"):
        ds[8]


@pytest.mark.parametrize("kind", ["garbage", "shape", "key"])
def test_corrupt_label_is_named(tree, tmp_path, kind):
    root, truth = tree
    path = root / truth["sequences"]["mug"] / SERIALS[6] / "labels_000000.npz"
    data = dict(np.load(path))
    if kind == "shape":
        data["joint_3d"] = data["joint_3d"][..., :2]
    if kind == "key":
        del data["pose_m"]
    np.savez(tmp_path / "bad.npz", **data)
    content = b"\x00garbage" if kind == "garbage" else (tmp_path / "bad.npz").read_bytes()
    with replaced(path, content), pytest.raises(ValueError, match=re.escape(str(path))):
        make(root, "val", index_cache=tmp_path / "idx")


def test_corrupt_meta_and_millimetre_model_are_named(tree, tmp_path):
    root, truth = tree
    meta = root / truth["sequences"]["mug"] / "meta.yml"
    with replaced(meta, b"num_frames: 1\nycb_ids: [14]\n"), pytest.raises(ValueError, match=re.escape(str(meta))):
        make(root, "val")
    with replaced(meta, b"num_frames: [1\n"), pytest.raises(ValueError, match=re.escape(str(meta))):
        make(root, "val")
    obj = root / "models" / "025_mug" / "textured_simple.obj"
    write_textured_obj(tmp_path / "mm.obj", models()["025_mug"], scale=1000.0)
    with replaced(obj, (tmp_path / "mm.obj").read_bytes()):
        ds = make(root, "val")
        with pytest.raises(ValueError, match="millimetres"):
            ds[0]
