"""Photo hand keypoints: the landmarker bundle, lifting 2D + world landmarks to the camera frame, mirroring."""

from __future__ import annotations

import zipfile

import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from chord.geometry.camera import project
from chord.hand import load_hand_model
from chord.recon.landmarks import (
    BUNDLE_MEMBERS,
    HandLandmarker,
    HandLandmarks,
    bone_length_sum,
    build_bundle,
    calibrate_offsets,
    lift_landmarks,
    mirror_landmarks,
    palm_frame,
    to_chord_keypoints,
)


def test_the_bundle_holds_both_models_uncompressed(tmp_path):
    wheel = tmp_path / "mediapipe-0.10.21-cp311-none-any.whl"
    with zipfile.ZipFile(wheel, "w", compression=zipfile.ZIP_DEFLATED) as z:
        for i, member in enumerate(BUNDLE_MEMBERS.values()):
            z.writestr(member, bytes([i]) * 1000)
        z.writestr("mediapipe/__init__.py", "")
    task = build_bundle(wheel, tmp_path / "cache" / "hand_landmarker.task")
    with zipfile.ZipFile(task) as z:  # MediaPipe reads only stored (uncompressed) zips
        assert sorted(z.namelist()) == ["hand_detector.tflite", "hand_landmarks_detector.tflite"]
        assert all(info.compress_type == zipfile.ZIP_STORED for info in z.infolist())
        assert z.read("hand_landmarks_detector.tflite") == bytes([1]) * 1000
    (tmp_path / "other.whl").write_bytes(b"no zip")
    with pytest.raises(ValueError, match="not a mediapipe wheel with the hand models"):
        build_bundle(tmp_path / "other.whl", tmp_path / "x.task")
    assert not (tmp_path / "x.task").exists()


def _hand_keypoints(seed: int) -> np.ndarray:
    hand = load_hand_model()
    g = torch.Generator().manual_seed(seed)
    pose = 0.3 * torch.randn(1, 16, 3, generator=g)
    with torch.no_grad():
        out = hand(pose, torch.zeros(1, 10), torch.tensor([[0.03, -0.02, 0.45]]))
    return out.joints[0].double().numpy()


def test_lifting_recovers_the_camera_frame_keypoints_of_a_hand_of_known_size():
    joints = _hand_keypoints(0)
    K = np.array([[600.0, 0, 320], [0, 600.0, 240], [0, 0, 1]])
    # MediaPipe-like world landmarks: about the hand's centre, turned, at another scale
    R = Rotation.from_rotvec([0.4, -1.1, 0.3]).as_matrix()
    world = 0.8 * (joints - joints.mean(0)) @ R.T
    lifted = lift_landmarks(HandLandmarks(project(joints, K), world, True, 1.0), K, bone_length_sum(joints))
    assert np.abs(lifted - joints).max() < 1e-6


def test_a_mirrored_photo_gives_the_mirrored_keypoints():
    joints = _hand_keypoints(1)
    K = np.array([[500.0, 0, 300], [0, 500.0, 200], [0, 0, 1]])
    W = 640
    landmarks = HandLandmarks(project(joints, K), joints - joints.mean(0), True, 0.9)
    mirrored = mirror_landmarks(landmarks, W)
    assert not mirrored.right and np.allclose(mirrored.uv[:, 0], W - landmarks.uv[:, 0])
    K_m = K.copy()
    K_m[0, 2] = W - K[0, 2]
    lifted = lift_landmarks(mirrored, K_m, bone_length_sum(joints))
    assert np.abs(lifted - joints * np.array([-1, 1, 1])).max() < 1e-6


def test_a_bone_sum_is_the_sum_of_the_twenty_bones():
    k = np.zeros((21, 3))
    k[1:, 0] = np.arange(1, 21)  # every keypoint one further along x than the last
    from chord.hand.joints import OPENPOSE_PARENTS

    expected = sum(abs(k[i, 0] - k[p, 0]) for i, p in enumerate(OPENPOSE_PARENTS) if p >= 0)
    assert bone_length_sum(k) == pytest.approx(expected)


def _image_hands(n: int, seed: int) -> np.ndarray:
    """(n,21,2) pixel keypoints of hands at random places, scales and in-plane rotations."""
    rng = np.random.default_rng(seed)
    K = np.array([[500.0, 0, 128], [0, 500.0, 128], [0, 0, 1]])
    base = project(_hand_keypoints(2), K)
    out = []
    for _ in range(n):
        a = rng.uniform(-np.pi, np.pi)
        R = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
        out.append((base - base[0]) @ R.T * rng.uniform(0.5, 2.0) + rng.uniform(50, 200, 2))
    return np.stack(out)


def test_the_palm_frame_is_the_wrist_to_knuckle_axis_and_its_perpendicular():
    uv = np.zeros((21, 2))
    uv[9] = [0.0, -40.0]  # middle knuckle straight up from the wrist
    a, b, s = palm_frame(uv)
    assert s == pytest.approx(40.0) and np.allclose(a, [0, -1]) and np.allclose(b, [1, 0])
    assert np.allclose(palm_frame(uv, right=False)[1], [-1, 0])
    with pytest.raises(ValueError, match="coincide"):
        palm_frame(np.zeros((21, 2)))


def test_offsets_calibrated_on_pairs_map_detections_onto_the_true_keypoints():
    offsets = np.random.default_rng(0).normal(0, 0.1, (21, 2))
    detected = _image_hands(12, seed=1)
    # true keypoints ``offsets`` (in each detection's palm frame) away, written out independently
    true = []
    for d in detected:
        a = (d[9] - d[0]) / np.linalg.norm(d[9] - d[0])
        b = np.array([-a[1], a[0]])
        true.append(d + np.linalg.norm(d[9] - d[0]) * (np.outer(offsets[:, 0], a) + np.outer(offsets[:, 1], b)))
    true = np.stack(true)
    fitted = calibrate_offsets(detected, true, np.ones(12, bool))
    assert np.abs(fitted - offsets).max() < 1e-9
    assert np.abs(to_chord_keypoints(detected[5], offsets=fitted) - true[5]).max() < 1e-9
    assert np.abs(detected[5] - true[5]).max() > 1.0  # the map is not the identity


def test_the_offsets_of_a_mirrored_image_are_those_of_the_left_hand_frame():
    offsets = np.random.default_rng(3).normal(0, 0.1, (21, 2))
    detected = _image_hands(1, seed=4)[0]
    mirror = np.array([-1.0, 1.0])
    mapped = to_chord_keypoints(detected * mirror, right=False, offsets=offsets)
    assert np.abs(mapped * mirror - to_chord_keypoints(detected, offsets=offsets)).max() < 1e-9
    with pytest.raises(ValueError, match="no detections"):
        calibrate_offsets(np.zeros((0, 21, 2)), np.zeros((0, 21, 2)), np.zeros(0, bool))


class _CloseUpBlindLandmarker(HandLandmarker):
    """Finds one hand, at the centre of the image, only in images larger than 300 px (no MediaPipe needed)."""

    def __init__(self):
        self._landmarker = None

    def _detect(self, rgb):
        H, W = rgb.shape[:2]
        if max(H, W) <= 300:
            return []
        return [HandLandmarks(np.full((21, 2), [W / 2, H / 2]), np.zeros((21, 3)), True, 0.9)]


def test_a_missed_close_up_is_looked_at_again_with_a_border_and_mapped_back():
    lm = _CloseUpBlindLandmarker()
    rgb = np.zeros((200, 240, 3), np.uint8)
    assert lm.detect(rgb) == []
    found = lm.detect(rgb, pad_retry=0.5)  # a 120 px border: 480 x 440, the centre there is (240, 220)
    assert len(found) == 1 and np.allclose(found[0].uv, [120.0, 100.0])  # ... the image's own centre
