"""The photo style: photo-like cameras around the arm, the forearm keeping out of the object, old
datasets read as the classic style."""

import json

import numpy as np
import pytest

from chord.data import comic_format as fmt
from chord.data.generate import GenerateConfig, config_of_manifest
from chord.data.views import ViewSettings, photo_direction, propose_view


def test_photo_directions_keep_clear_of_the_arm_and_the_arm_never_points_up():
    settings = ViewSettings()
    rng = np.random.default_rng(0)
    for _ in range(300):
        elbow = rng.normal(size=3)
        elbow /= np.linalg.norm(elbow)
        palm = np.cross(elbow, rng.normal(size=3))
        palm /= np.linalg.norm(palm)
        up, d = photo_direction(rng, elbow, settings, palm)
        assert np.isclose(np.linalg.norm(up), 1) and np.isclose(np.linalg.norm(d), 1)
        assert up @ elbow <= 0.3 + 1e-9
        assert np.degrees(np.arccos(np.clip(d @ elbow, -1, 1))) >= settings.arm_clearance - 1e-6
        elev = np.degrees(np.arcsin(np.clip(d @ up, -1, 1)))
        assert settings.elevation_range[0] - 1e-6 <= elev <= settings.elevation_range[1] + 1e-6


def test_photo_views_are_near_upright():
    """World up projects upwards in the image (camera -y) within the roll's spread."""
    rng = np.random.default_rng(1)
    hand = rng.normal(0, 0.03, (200, 3))
    obj = rng.normal(0, 0.03, (200, 3)) + [0.0, 0.0, 0.05]
    rolls = []
    for _ in range(200):
        view = propose_view(hand, obj, 64, rng, ViewSettings(), elbow=np.array([1.0, 0.0, 0.0]))
        if view is None:
            continue
        up_cam = view.T_cam_obj[:3, :3] @ view.up
        rolls.append(np.degrees(np.arctan2(up_cam[0], -up_cam[1])))
    rolls = np.array(rolls)
    assert len(rolls) > 50 and np.abs(rolls).max() < 3 * ViewSettings().roll_sigma + 25
    assert 5 < np.std(rolls) < 30


def test_photo_style_samples_show_an_arm_and_keep_the_maps_exact(tiny_dataset, tiny_config):
    assert tiny_config.style == "photo"
    sid = fmt.read_manifest(tiny_dataset)["splits"]["train"][0] + "-g00-v00"
    z = fmt.read_npz(fmt.sample_path(tiny_dataset, sid))
    look = json.loads(str(z["look"]))
    assert "camera" in look and look["ambient_occlusion"] > 0
    assert len(look["materials"]) >= 3  # object, hand and arm, then the surroundings
    # the maps: hand and object alone, as in the classic style (exactness is what `data check` tests)
    assert np.array_equal(z["obj_mask"], z["obj_depth"] > 0) and np.array_equal(z["hand_mask"], z["hand_depth"] > 0)


def test_manifests_from_before_the_photo_style_read_as_classic():
    old = {"format": fmt.FORMAT_NAME, "version": fmt.FORMAT_VERSION, "config": {"categories": ["mug"]}}
    assert config_of_manifest(old).style == "classic"
    assert GenerateConfig().style == "photo"
    with pytest.raises(ValueError, match="style"):
        GenerateConfig(style="cartoon")


def test_occlusion_marks_the_pixels_a_nearer_mesh_hides():
    """A square at depth 0.5 in front of the left half of a surface at depth 1: occluded exactly there
    (pixel centres against the square's edge); behind the surface or where it is empty, never."""
    from chord.data.photo_style import occlusion

    res, f = 32, 32.0
    K = np.array([[f, 0, res / 2], [0, f, res / 2], [0, 0, 1.0]])
    depth = np.ones((res, res))
    depth[:, -4:] = 0  # nothing there
    z = 0.5  # square x in [-1, 0] at depth z covers pixel columns whose centre has x/z*f + 16 < 16
    front = (np.array([[-1, -1, z], [0, -1, z], [0, 1, z], [-1, 1, z]]), np.array([[0, 1, 2], [0, 2, 3]]))
    behind = (front[0] + [1.5, 0, 1.0], front[1])  # at depth 1.5, right half
    occ = occlusion(depth, [front, behind], np.eye(4), K, res)
    cols = np.arange(res) + 0.5
    expect = np.broadcast_to(cols < res / 2, (res, res)) & (depth > 0)
    expect = expect & (np.abs((np.arange(res)[:, None] + 0.5 - 16) / f * z) <= 1)
    assert np.array_equal(occ, expect) and occ.sum() == res * 16


def test_enlarged_background_is_bilinear_with_aligned_centres_and_clamped_edges():
    from chord.data.photo_style import _enlarged

    img = np.random.default_rng(3).random((4, 3, 2))
    out = _enlarged(img, 8)
    assert out.shape == (8, 8, 2)

    def sample(y, x):  # bilinear at continuous input coordinates (pixel centres at integers), clamped
        y, x = np.clip(y, 0, 3), np.clip(x, 0, 2)
        y0, x0 = min(int(y), 2), min(int(x), 1)
        fy, fx = y - y0, x - x0
        top = img[y0, x0] * (1 - fx) + img[y0, x0 + 1] * fx
        bottom = img[y0 + 1, x0] * (1 - fx) + img[y0 + 1, x0 + 1] * fx
        return top * (1 - fy) + bottom * fy

    expected = np.array([[sample((i + 0.5) * 4 / 8 - 0.5, (j + 0.5) * 3 / 8 - 0.5) for j in range(8)] for i in range(8)])
    np.testing.assert_allclose(out, expected, atol=1e-12)
