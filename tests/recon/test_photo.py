"""``chord reconstruct`` on photos: MediaPipe's hand, the grasp pose, the crop, mirrored left hands, bad photos.

The "photos" are chord's own renders (the shipped demo examples): MediaPipe finds the hand in
the bottle example. These tests need mediapipe and the landmarker bundle (``chord setup
landmarker``; ``.ci/run`` makes it) and skip without them.
"""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from PIL import Image

from chord.cli import main
from chord.demo import SHIPPED_EXAMPLES
from chord.recon.landmarks import default_bundle
from chord.recon.photo import default_intrinsics, mirror_intrinsics, mirror_mesh

needs_landmarker = pytest.mark.skipif(
    not default_bundle().is_file(), reason="needs the hand landmarker: chord setup landmarker (and mediapipe)")


def test_mirroring_the_camera_and_the_mesh_mirrors_the_picture():
    K, W = default_intrinsics(640, 480), 640
    assert K[0, 0] == pytest.approx(0.9 * 640) and K[0, 2] == 320 and K[1, 2] == 240
    K = np.array([[500.0, 0, 300], [0, 500, 200], [0, 0, 1]])
    mesh = trimesh.creation.box(extents=[0.05, 0.08, 0.03])
    mesh.apply_translation([0.04, -0.02, 0.5])
    mirrored = mirror_mesh(mesh)
    uv = lambda v, K: (v @ K.T)[:, :2] / (v @ K.T)[:, 2:]  # noqa: E731
    assert np.allclose(uv(mirrored.vertices, mirror_intrinsics(K, W))[:, 0], W - uv(mesh.vertices, K)[:, 0])
    assert mirrored.is_winding_consistent and mirrored.volume == pytest.approx(mesh.volume)  # still outward


def _example(tmp_path, mirror: bool = False):
    d = np.load(SHIPPED_EXAMPLES / "samples" / "bottle-00000-g00-v00.npz")
    rgb, K, hand = d["rgb"], d["K"].copy(), d["hand_verts_cam"].astype(np.float64)
    if mirror:
        rgb, K[0, 2], hand = rgb[:, ::-1], rgb.shape[1] - K[0, 2], hand * np.array([-1, 1, 1])
    path = tmp_path / ("mirrored.png" if mirror else "bottle.png")
    Image.fromarray(np.ascontiguousarray(rgb)).save(path)
    return path, f"{K[0, 0]},{K[1, 1]},{K[0, 2]},{K[1, 2]}", hand


@needs_landmarker
@pytest.mark.parametrize("mirror", [False, True], ids=["right hand", "left hand"])
def test_a_photo_reconstructs_from_the_landmarks_and_the_grasp_pose(tmp_path, capsys, mirror):
    image, K, true_hand = _example(tmp_path, mirror)
    out = tmp_path / "out"
    args = ["reconstruct", str(image), "--category", "bottle", "--K", K, "--out", str(out)]
    assert main(args + (["--turntable"] if not mirror else [])) == 0
    printed = capsys.readouterr().out
    assert "object pose: grasp pose" in printed and ("left hand, mirrored" in printed) == mirror
    names = {"object.ply", "object.obj", "hand.ply", "hand.obj", "overlay.png", "two_views.png", "weights.json",
             ".chord-output"}
    assert {p.name for p in out.iterdir()} == names | (set() if mirror else {"turntable.gif"})
    hand = trimesh.load(out / "hand.ply", process=False)
    # MediaPipe's keypoints, lifted and fitted: within 4 cm of the true hand (2.2 cm measured), same side
    assert np.linalg.norm(hand.vertices - true_hand, axis=1).mean() < 0.04
    obj = trimesh.load(out / "object.ply", process=False)
    assert len(obj.faces) > 100 and 0.15 < obj.vertices[:, 2].mean() < 1.0
    assert Image.open(out / "overlay.png").size == Image.open(image).size


@needs_landmarker
def test_a_photo_without_a_hand_is_a_one_line_error(tmp_path, capsys):
    Image.new("RGB", (320, 240), (200, 180, 160)).save(tmp_path / "wall.jpg")
    assert main(["reconstruct", str(tmp_path / "wall.jpg"), "--category", "mug", "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "no hand found in the photo" in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "o").exists()


def test_a_missing_landmarker_says_how_to_set_it_up(tmp_path, capsys):
    image, K, _ = _example(tmp_path)
    assert main(["reconstruct", str(image), "--category", "bottle", "--landmarker", str(tmp_path / "none.task"),
                 "--out", str(tmp_path / "o")]) == 2
    assert "run `chord setup landmarker` once" in capsys.readouterr().err


def test_unknown_categories_and_unreadable_files_exit_2(tmp_path, capsys):
    (tmp_path / "x.jpg").write_bytes(b"not an image")
    assert main(["reconstruct", str(tmp_path / "x.jpg"), "--category", "mug", "--out", str(tmp_path / "o")]) == 2
    assert "not a readable image" in capsys.readouterr().err
    image, _, _ = _example(tmp_path)
    assert main(["reconstruct", str(image), "--category", "teapot", "--out", str(tmp_path / "o")]) == 2
    assert "unknown category 'teapot'" in capsys.readouterr().err


def test_malformed_intrinsics_are_a_one_line_error(tmp_path, capsys):
    image, _, _ = _example(tmp_path)
    assert main(["reconstruct", str(image), "--category", "bottle", "--K", "500,500,128", "--out", str(tmp_path / "o")]) == 2
    assert "--K: Intrinsics must be four numbers fx,fy,cx,cy (pixels), got '500,500,128'." in capsys.readouterr().err
