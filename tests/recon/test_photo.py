"""``chord reconstruct`` on photos: MediaPipe's hand, the grasp pose, the crop, mirrored left hands, bad photos.

The "photos" are chord's own renders (the shipped demo examples): MediaPipe finds the hand in
the bottle example. These tests need mediapipe and the landmarker bundle (``chord setup
landmarker``; ``.ci/run`` makes it) and skip without them.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
import trimesh
from PIL import Image

from chord.cli import main
from chord.demo import SHIPPED_EXAMPLES
from chord.recon.camera import default_intrinsics
from chord.recon.landmarks import HandLandmarks, default_bundle
from chord.recon.photo import HandChoiceError, NoHandError, choose_hand, mirror_intrinsics, mirror_mesh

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
    assert f"camera: fx={float(K.split(',')[0]):.1f} " in printed and "px (--K)" in printed
    camera = json.loads((out / "camera.json").read_text())
    assert camera["source"] == "--K" and np.allclose(camera["K"][0][0], float(K.split(",")[0]))
    names = {"object.ply", "object.obj", "hand.ply", "hand.obj", "overlay.png", "two_views.png", "weights.json",
             "camera.json", ".chord-output"}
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


def _detection(x0: float, y0: float, side: float, right: bool, score: float):
    """A synthetic detection: 21 landmarks spread over the square box (x0, y0) - (x0 + side, y0 + side)."""
    t = np.linspace(0.0, 1.0, 21)
    uv = np.stack([x0 + side * t, y0 + side * t[::-1]], axis=1)
    return HandLandmarks(uv, np.zeros((21, 3)), right, score)


def test_the_largest_hand_is_chosen_unless_an_index_or_a_side_names_another():
    # most confident first, as the landmarker returns them: a small confident right hand, a large left one
    hands = [_detection(10, 10, 40, True, 0.98), _detection(100, 50, 150, False, 0.90),
             _detection(300, 20, 80, False, 0.95)]
    assert choose_hand(hands) == 1  # the largest (the holding hand, nearest the camera), not the most confident
    assert choose_hand(hands, side="right") == 0 and choose_hand(hands, side="left") == 1
    assert choose_hand(hands, index=2) == 2
    equal = [_detection(0, 0, 50, True, 0.7), _detection(100, 0, 50, True, 0.9)]
    assert choose_hand(equal) == 1  # equal sizes: the more confident
    assert np.allclose(hands[1].box, [100, 50, 250, 200]) and hands[1].side == "left"
    with pytest.raises(HandChoiceError) as e:
        choose_hand(hands, index=3)
    assert str(e.value) == ("no hand #3: MediaPipe found 3 hands: #0 right (score 0.98, box 10,10-50,50 px), "
                            "#1 left (score 0.90, box 100,50-250,200 px), #2 left (score 0.95, box 300,20-380,100 px)")
    with pytest.raises(HandChoiceError, match=r"^no right hand: MediaPipe found 1 hand: #0 left"):
        choose_hand(hands[1:2], side="right")
    with pytest.raises(HandChoiceError, match="no hand #-1"):
        choose_hand(hands, index=-1)
    with pytest.raises(NoHandError):
        choose_hand([], side="left")
    with pytest.raises(ValueError, match="by its index or by its side, not both"):
        choose_hand(hands, index=0, side="left")


@needs_landmarker
def test_with_two_hands_found_the_command_names_them_and_refuses_a_hand_not_there(tmp_path, capsys, monkeypatch):
    from chord.recon.landmarks import HandLandmarker

    real_detect = HandLandmarker.detect

    def two_hands(self, rgb, pad_retry=0.0):  # MediaPipe's hand, and a small, more confident left hand in a corner
        return [_detection(2, 2, 30, False, 0.99), *real_detect(self, rgb, pad_retry)]

    monkeypatch.setattr(HandLandmarker, "detect", two_hands)
    image, K, true_hand = _example(tmp_path)
    out = tmp_path / "out"
    assert main(["reconstruct", str(image), "--category", "bottle", "--K", K, "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "2 hands found: #0 left (score 0.99, box 2,2-32,32 px), #1 right (score" in printed
    assert "; reconstructed #1" in printed and "left hand, mirrored" not in printed
    hand = trimesh.load(out / "hand.ply", process=False)
    assert np.linalg.norm(hand.vertices - true_hand, axis=1).mean() < 0.04  # MediaPipe's hand, not the corner one
    for flags, expected in ((["--hand-index", "2"], "no hand #2: MediaPipe found 2 hands: #0 left"),
                            (["--hand-side", "right", "--hand-from", "preceding"], "they need --hand-from landmarks")):
        assert main(["reconstruct", str(image), "--category", "bottle", *flags, "--out", str(tmp_path / "o")]) == 2
        err = capsys.readouterr().err
        assert expected in err and len(err.strip().splitlines()) == 1 and err.startswith("chord: error:")
    monkeypatch.setattr(HandLandmarker, "detect", lambda self, rgb, pad_retry=0.0: real_detect(self, rgb, pad_retry)[:1])  # one right hand
    assert main(["reconstruct", str(image), "--category", "bottle", "--hand-side", "left", "--out", str(out)]) == 2
    assert f"{image}: no left hand: MediaPipe found 1 hand: #0 right" in capsys.readouterr().err
