"""The open hand's calibration: adult dimensions, right-handed MANO-like frame, shape modes."""

import numpy as np
import pytest
import torch

from chord.geometry.mesh import signed_volume
from chord.hand import load_hand_model, openpose_to_mano_tips


@pytest.fixture(scope="module")
def hand():
    return load_hand_model()


def _lengths(kp_mt):
    chains = {"thumb": (13, 14, 15, 16), "index": (1, 2, 3, 17), "middle": (4, 5, 6, 18), "ring": (10, 11, 12, 19), "pinky": (7, 8, 9, 20)}
    return {k: [float((kp_mt[c[i + 1]] - kp_mt[c[i]]).norm()) for i in range(3)] for k, c in chains.items()}


def test_bone_lengths_are_adult_means(hand):
    kp = openpose_to_mano_tips(hand().joints)[0]
    L = _lengths(kp)
    assert L["index"][0] == pytest.approx(0.0398, abs=5e-4)  # index proximal phalanx ~40 mm
    assert L["middle"] == pytest.approx([0.0446, 0.0263, 0.0214], abs=5e-4)
    hand_length = float(kp[18].norm())  # wrist (origin) to middle fingertip
    assert 0.18 <= hand_length <= 0.19


def test_frame_is_mano_like_and_right_handed(hand):
    kp = openpose_to_mano_tips(hand().joints)[0]
    assert torch.allclose(kp[0], torch.zeros(3), atol=1e-6)  # wrist at origin
    assert (kp[16:, 0] < -0.05).all()  # fingertips towards -x
    assert kp[13:16, 2].min() > 0 and kp[7, 2] < 0  # thumb on +z, little finger on -z
    assert kp[16, 2] > kp[17, 2] > kp[18, 2] > kp[19, 2] > kp[20, 2]


def test_volume_is_plausible(hand):
    v = hand().vertices[0].double().numpy()
    volume_cm3 = signed_volume(v, hand.faces.numpy()) * 1e6
    assert 220 < volume_cm3 < 450


def test_overall_scale_mode_scales_about_the_wrist(hand):
    shape = torch.zeros(1, 10)
    shape[0, 0] = 1.0
    scaled, rest = hand(shape=shape).vertices[0], hand().vertices[0]
    ratio = scaled.norm(dim=1)[rest.norm(dim=1) > 0.02] / rest.norm(dim=1)[rest.norm(dim=1) > 0.02]
    np.testing.assert_allclose(ratio.numpy(), 1.055, atol=1e-4)
    assert hand.shape_mode_names[0] == "overall_scale" and len(hand.shape_mode_names) == 10


def test_finger_length_mode_changes_fingers_not_palm(hand):
    shape = torch.zeros(1, 10)
    shape[0, hand.shape_mode_names.index("finger_length")] = 1.0
    a = openpose_to_mano_tips(hand().joints)[0]
    b = openpose_to_mano_tips(hand(shape=shape).joints)[0]
    torch.testing.assert_close(a[[0, 1, 4, 7, 10, 13]], b[[0, 1, 4, 7, 10, 13]])  # wrist, MCPs, CMC
    La, Lb = _lengths(a), _lengths(b)
    for finger in La:
        np.testing.assert_allclose(np.array(Lb[finger]) / np.array(La[finger]), 1.04, atol=2e-3)


def test_metadata_credits_the_source(hand):
    notes = hand.metadata["notes"]
    assert "CC0" in notes["source"] and "anny" in notes["source"]
