"""A photo's camera from its EXIF: the 35 mm equivalent on the diagonal, focal length + sensor resolution,
none (the default), turned photos (EXIF orientation 6) and given intrinsics over all of them."""

from __future__ import annotations

import numpy as np
import pytest
from PIL import ExifTags, Image

from chord.io.validate import read_image
from chord.recon.camera import (
    SOURCE_DEFAULT,
    SOURCE_EXIF_35MM,
    SOURCE_EXIF_SENSOR,
    SOURCE_GIVEN,
    exif_intrinsics,
    photo_camera,
)


def _jpeg(path, size=(64, 48), orientation: int | None = None, **exif_tags) -> str:
    """A JPEG of ``size`` (width, height, as stored) with the given Exif-IFD tags (by number) and orientation."""
    exif = Image.Exif()
    if orientation is not None:
        exif[ExifTags.Base.Orientation] = orientation
    ifd = exif.get_ifd(ExifTags.IFD.Exif)
    for name, value in exif_tags.items():
        ifd[int(name.removeprefix("t"))] = value
    Image.new("RGB", size, (90, 120, 150)).save(path, exif=exif)
    return str(path)


def _upright_camera(path):
    rgb = read_image(path)
    return photo_camera(path, rgb.shape[1], rgb.shape[0]), rgb.shape


def test_the_35mm_equivalent_is_measured_on_the_diagonal(tmp_path):
    camera, shape = _upright_camera(_jpeg(tmp_path / "a.jpg", t41989=26))
    f = 26 / 43.2666 * 80.0  # the 64 x 48 image's diagonal is 80 px
    assert camera.source == SOURCE_EXIF_35MM and shape == (48, 64, 3)
    assert np.allclose(camera.K, [[f, 0, 32], [0, f, 24], [0, 0, 1]], atol=1e-3)
    assert camera.to_json()["source"] == "EXIF 35 mm equivalent" and camera.to_json()["width"] == 64


def test_focal_length_and_sensor_resolution_give_each_axis_its_own_focal_length(tmp_path):
    # 4 mm lens, 200 px/cm across and 250 px/cm down the sensor: fx = 4 mm * 20 px/mm = 80 px, fy = 100 px
    camera, _ = _upright_camera(_jpeg(tmp_path / "s.jpg", t37386=4.0, t41486=200.0, t41487=250.0, t41488=3))
    assert camera.source == SOURCE_EXIF_SENSOR
    assert np.allclose(camera.K, [[80, 0, 32], [0, 100, 24], [0, 0, 1]])
    # no unit: EXIF's default, the inch (508 px/inch = 20 px/mm); no Y resolution: the X one
    camera, _ = _upright_camera(_jpeg(tmp_path / "i.jpg", t37386=4.0, t41486=508.0))
    assert np.allclose(np.diag(camera.K)[:2], [80, 80])
    # the 35 mm equivalent wins over the sensor; 0 ("unknown") does not count
    assert _upright_camera(_jpeg(tmp_path / "b.jpg", t41989=26, t37386=4.0, t41486=200.0, t41488=3))[0].source == \
        SOURCE_EXIF_35MM
    assert _upright_camera(_jpeg(tmp_path / "z.jpg", t41989=0, t37386=4.0, t41486=200.0, t41488=3))[0].source == \
        SOURCE_EXIF_SENSOR


def test_no_exif_or_absurd_tags_give_the_default_and_given_intrinsics_win(tmp_path):
    plain = tmp_path / "plain.png"
    Image.new("RGB", (64, 48)).save(plain)
    camera, _ = _upright_camera(plain)
    assert camera.source == SOURCE_DEFAULT == "default 0.9 x longer side"
    assert np.allclose(camera.K, [[0.9 * 64, 0, 32], [0, 0.9 * 64, 24], [0, 0, 1]])
    assert exif_intrinsics(_jpeg(tmp_path / "far.jpg", t41989=60000)) is None  # 1.1e5 px: beyond 100 x 64 px
    assert exif_intrinsics(_jpeg(tmp_path / "unit.jpg", t37386=4.0, t41486=200.0, t41488=9)) is None  # no such unit
    assert exif_intrinsics(tmp_path / "missing.jpg") is None
    given = photo_camera(_jpeg(tmp_path / "a.jpg", t41989=26), 64, 48, "50,51,30,20")
    assert given.source == SOURCE_GIVEN and np.allclose(given.K, [[50, 0, 30], [0, 51, 20], [0, 0, 1]])
    with pytest.raises(ValueError, match="four numbers"):
        photo_camera(plain, 64, 48, "50,51")


def test_a_photo_turned_by_its_exif_orientation_gets_the_upright_size_and_swapped_axes(tmp_path):
    # stored 64 wide x 48 high, orientation 6 (turn 90 degrees clockwise to view): upright 48 wide x 64 high
    camera, shape = _upright_camera(_jpeg(tmp_path / "t.jpg", orientation=6, t41989=26))
    f = 26 / 43.2666 * 80.0  # the diagonal does not turn
    assert shape == (64, 48, 3) and (camera.width, camera.height) == (48, 64)
    assert np.allclose(camera.K, [[f, 0, 24], [0, f, 32], [0, 0, 1]], atol=1e-3)
    camera, _ = _upright_camera(_jpeg(tmp_path / "ts.jpg", orientation=6, t37386=4.0, t41486=200.0, t41487=250.0,
                                      t41488=3))
    assert np.allclose(camera.K, [[100, 0, 24], [0, 80, 32], [0, 0, 1]])  # the sensor's y is the upright x
    # orientation 3 (a half turn) keeps the size and the axes
    camera, shape = _upright_camera(_jpeg(tmp_path / "h.jpg", orientation=3, t37386=4.0, t41486=200.0, t41487=250.0,
                                          t41488=3))
    assert shape == (48, 64, 3) and np.allclose(camera.K, [[80, 0, 32], [0, 100, 24], [0, 0, 1]])
