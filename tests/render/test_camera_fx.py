"""The photo style's camera: exposure, depth of field, noise and JPEG, checked against independent sums."""

import numpy as np
import pytest

from chord.render.camera_fx import CameraEffects, apply_camera, sample_camera


def _srgb(x):
    x = np.clip(x, 0, 1)
    return np.where(x <= 0.0031308, 12.92 * x, 1.055 * x ** (1 / 2.4) - 0.055)


def _scene(h=32, w=32):
    rng = np.random.default_rng(0)
    img = rng.uniform(0.05, 0.8, (h, w, 3))
    depth = np.full((h, w), 0.5)
    depth[:, w // 2:] = 2.0
    return img, depth


def test_exposure_and_tone_curve_alone():
    img, depth = _scene()
    cam = CameraEffects(exposure=0.5, white=2.0, focus=0.5)
    out = apply_camera(img, depth, cam)
    lum = img @ np.array([0.2126, 0.7152, 0.0722])
    x = img * 0.18 * 2**0.5 / np.exp(np.log(lum).mean())
    want = _srgb(x * (1 + x / 4.0) / (1 + x))
    assert out.dtype == np.float32 and np.allclose(out, want, atol=1e-6)


def test_depth_of_field_blurs_only_what_is_out_of_focus():
    img, depth = _scene()
    sharp = apply_camera(img, depth, CameraEffects(focus=0.5))
    dof = apply_camera(img, depth, CameraEffects(focus=0.5, aperture=2.0))
    assert np.allclose(dof[:, :12], sharp[:, :12], atol=1e-6)  # in focus (away from the depth edge)
    far = slice(20, 32)
    assert dof[:, far].std() < 0.6 * sharp[:, far].std()  # sigma 1.5 px at 2 m


def test_noise_and_jpeg_are_seeded():
    img, depth = _scene()
    cam = CameraEffects(focus=0.5, shot_noise=1e-3, read_noise=1e-5, jpeg_quality=60, seed=4)
    a, b = apply_camera(img, depth, cam), apply_camera(img, depth, cam)
    assert np.array_equal(a, b)
    c = apply_camera(img, depth, CameraEffects(focus=0.5, shot_noise=1e-3, read_noise=1e-5, jpeg_quality=60, seed=5))
    assert not np.array_equal(a, c)
    assert np.allclose(np.round(a * 255), a * 255, atol=1e-3)  # JPEG decodes to 8-bit values


def test_sampled_cameras_and_validation():
    cams = [sample_camera(np.random.default_rng(s), 0.6) for s in range(100)]
    assert all(c.focus == 0.6 and -1.2 <= c.exposure <= 1.2 for c in cams)
    assert 0.6 < np.mean([c.jpeg_quality > 0 for c in cams]) < 0.9
    assert all(np.isclose(np.array(c.wb_gains) @ [0.2126, 0.7152, 0.0722], 1.0) for c in cams)
    with pytest.raises(ValueError, match="jpeg_quality"):
        CameraEffects(jpeg_quality=101)
    with pytest.raises(ValueError, match="out of range"):
        CameraEffects(focus=-1.0)
