"""Pinhole projection, crops and the hand-centred box."""

from __future__ import annotations

import numpy as np
import pytest

from chord.data.sample import crop_image
from chord.geometry.camera import (
    crop_intrinsics,
    hand_centred_box,
    project,
    scale_intrinsics,
    unproject_depth,
)

K = np.array([[500.0, 0.0, 320.0], [0.0, 480.0, 240.0], [0.0, 0.0, 1.0]])


def test_project_unproject_round_trip():
    depth = np.zeros((4, 5), np.float32)
    depth[1, 2], depth[3, 4] = 0.5, 1.25
    pts, rc = unproject_depth(depth, K)
    assert rc.tolist() == [[1, 2], [3, 4]]
    assert np.allclose(pts[:, 2], [0.5, 1.25])
    assert np.allclose(project(pts, K), [[2.5, 1.5], [4.5, 3.5]])


def test_crop_intrinsics_moves_projections_like_the_crop():
    rng = np.random.default_rng(0)
    pts = rng.uniform([-0.2, -0.2, 0.4], [0.2, 0.2, 1.0], (50, 3))
    box = np.array([100.0, 50.0, 300.0, 250.0])
    Kc = crop_intrinsics(K, box, 128)
    expected = (project(pts, K) - box[:2]) * 128 / 200
    assert np.allclose(project(pts, Kc), expected)
    assert np.allclose(project(pts, scale_intrinsics(K, 2.0)), 2 * project(pts, K))
    with pytest.raises(ValueError, match="x1 > x0"):
        crop_intrinsics(K, [10, 10, 5, 20], 64)


def test_crop_image_samples_at_crop_pixel_centres():
    # an image whose value is a linear function of the continuous pixel coordinates
    H, W = 60, 80
    cols, rows = np.meshgrid(np.arange(W) + 0.5, np.arange(H) + 0.5)
    img = np.stack([cols / W, rows / H, np.full_like(cols, 0.5)], -1).astype(np.float32)
    box = np.array([10.0, 20.0, 42.0, 52.0])  # 32 px -> 16 px (scale 2: no prefilter)
    out, Kc = crop_image(img, K, box, 16)
    centres = 10 + (np.arange(16) + 0.5) * 2
    assert np.allclose(out[0, :, 0], centres / W, atol=1e-5)
    assert np.allclose(Kc, crop_intrinsics(K, box, 16))
    out2, _ = crop_image((img * 255).astype(np.uint8), K, [-20, -20, 12, 12], 16)
    assert out2[:5, :5].max() == 0  # outside the source is black


def test_hand_centred_box_centres_on_the_hand_and_holds_the_object():
    hand = np.array([[100.0, 100.0], [140.0, 120.0]])
    box = hand_centred_box(hand, hand_scale=1.5)
    assert np.allclose(box, [90, 80, 150, 140])  # centre (120,110), side 1.5*40
    obj = np.array([[20.0, 110.0], [130.0, 115.0]])
    box = hand_centred_box(hand, obj, hand_scale=1.5, object_margin=1.1)
    assert np.allclose(0.5 * (box[:2] + box[2:]), [120, 110])
    assert box[0] <= 20 and box[2] - box[0] == pytest.approx(2 * 1.1 * 100)
