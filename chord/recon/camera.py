"""A photo's camera: intrinsics given, read from its EXIF, or the default guess.

:func:`photo_camera` picks, in this order:

1. the intrinsics given (``--K``, the app's intrinsics box): ``"fx,fy,cx,cy"`` in pixels;
2. the EXIF tag FocalLengthIn35mmFilm (41989), the focal length a 36 x 24 mm frame would need
   for the same field of view. Measured along the diagonal, the usual definition (CIPA
   DC-008; the 35 mm frame's diagonal is 43.27 mm): ``f_px = f35 / 43.27 * sqrt(W^2 + H^2)``.
   The diagonal is the same for any crop ratio and any orientation, so this needs no sensor
   size and survives a photo resized after it was taken;
3. the EXIF FocalLength (37386, mm) with the sensor's resolution FocalPlaneXResolution /
   FocalPlaneYResolution (41486 / 41487, pixels per FocalPlaneResolutionUnit, 41488: 2 inch,
   the EXIF default, 3 cm, 4 mm, 5 um): ``fx = f_mm * x_res / unit_mm`` along the stored image's
   width (``fy`` likewise from the Y resolution, or the X one without it). The resolution is the
   one of the image as recorded: a photo resized later with these tags kept gets a wrong focal
   length (give ``--K``);
4. the default, :data:`DEFAULT_FOCAL` times the longer side (:func:`default_intrinsics`).

The principal point is the centre of the upright image. The EXIF is read from the file as
stored, before :func:`chord.io.validate.read_image` turns it upright: for an EXIF orientation
that turns the picture by 90 or 270 degrees (values 5-8) the upright width and height are the
stored height and width, and the stored x and y focal lengths swap.

Without intrinsics the default is a 32 mm lens in 35 mm-film terms (the training renders'
cameras span 0.75-1.1 times the longer side, phones' main cameras are about 0.75): CHORD's
meshes are only as metric as that guess, so give K when it is known.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from chord.io.validate import check_intrinsics

DEFAULT_FOCAL = 0.9
"""Focal length of a photo of unknown intrinsics, in units of its longer side."""
FRAME_35MM_DIAGONAL_MM = math.hypot(36.0, 24.0)
"""The diagonal of the 36 x 24 mm film frame (43.27 mm) that 35 mm-equivalent focal lengths refer to."""
SOURCE_GIVEN = "--K"
SOURCE_EXIF_35MM = "EXIF 35 mm equivalent"
SOURCE_EXIF_SENSOR = "EXIF focal length + sensor"
SOURCE_DEFAULT = f"default {DEFAULT_FOCAL:g} x longer side"

TAG_ORIENTATION = 0x0112
TAG_EXIF_IFD = 0x8769
TAG_FOCAL_LENGTH = 37386
TAG_FOCAL_35MM = 41989
TAG_FOCAL_PLANE_X_RES = 41486
TAG_FOCAL_PLANE_Y_RES = 41487
TAG_FOCAL_PLANE_UNIT = 41488
RESOLUTION_UNIT_MM = {2: 25.4, 3: 10.0, 4: 1.0, 5: 0.001}
"""FocalPlaneResolutionUnit -> millimetres (2: inch, the EXIF default; 3: cm; 4: mm; 5: um)."""
TURNED_ORIENTATIONS = (5, 6, 7, 8)
"""EXIF orientations whose upright picture is the stored one turned by 90 or 270 degrees (width and height swap)."""


@dataclass(frozen=True)
class PhotoCamera:
    """A photo's intrinsics ``K`` (3,3, pixels, for the upright ``width`` x ``height`` image) and where they came
    from (``source``: one of :data:`SOURCE_GIVEN`, :data:`SOURCE_EXIF_35MM`, :data:`SOURCE_EXIF_SENSOR`,
    :data:`SOURCE_DEFAULT`)."""

    K: np.ndarray
    source: str
    width: int
    height: int

    def to_json(self) -> dict:
        """``camera.json``'s content: K, its source and the image size."""
        return {"K": np.asarray(self.K, np.float64).tolist(), "source": self.source, "width": self.width,
                "height": self.height}

    def describe(self) -> str:
        """One line: ``fx=... fy=... cx=... cy=... px (source)``."""
        K = self.K
        return f"fx={K[0, 0]:.1f} fy={K[1, 1]:.1f} cx={K[0, 2]:.1f} cy={K[1, 2]:.1f} px ({self.source})"


def default_intrinsics(width: int, height: int, focal: float = DEFAULT_FOCAL) -> np.ndarray:
    """(3,3) K of a ``width`` x ``height`` photo: ``f = focal * max(width, height)``, centred principal point."""
    f = focal * max(width, height)
    return np.array([[f, 0.0, width / 2], [0.0, f, height / 2], [0.0, 0.0, 1.0]])


def parse_intrinsics(text: str | None, width: int, height: int) -> np.ndarray:
    """(3,3) K from ``"fx,fy,cx,cy"`` (pixels); empty: :func:`default_intrinsics`.

    Raises:
        ValueError: not four numbers, or intrinsics :func:`chord.io.validate.check_intrinsics` refuses
        (NaN or inf, a focal length not positive or absurdly long, a principal point far outside the image).
    """
    if not (text or "").strip():
        return default_intrinsics(width, height)
    try:
        fx, fy, cx, cy = (float(v) for v in text.replace(" ", "").split(","))
    except ValueError:
        raise ValueError(f"Intrinsics must be four numbers fx,fy,cx,cy (pixels), got {text!r}.") from None
    K = np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])
    try:
        return check_intrinsics(K, width, height, name="Intrinsics")
    except ValueError as e:
        raise ValueError(f"{e} (got {text!r}).") from None


def _positive(value) -> float | None:
    """An EXIF number (int, float or rational) as a positive finite float, else None (absent, 0 = unknown, bad)."""
    try:
        v = float(value)
    except (TypeError, ValueError, ZeroDivisionError):
        return None
    return v if math.isfinite(v) and v > 0 else None


def exif_intrinsics(path: str | Path) -> PhotoCamera | None:
    """(3,3) K of the upright image of a photo file from its EXIF (see the module docstring), or None when the
    file has no usable focal length (no EXIF, no such tags, zero or absurd values, not an image)."""
    from PIL import Image

    try:
        with Image.open(path) as im:
            stored_w, stored_h = im.size
            exif = im.getexif()
            tags = {**exif, **exif.get_ifd(TAG_EXIF_IFD)}
    except (OSError, ValueError, SyntaxError):
        return None
    turned = tags.get(TAG_ORIENTATION) in TURNED_ORIENTATIONS
    width, height = (stored_h, stored_w) if turned else (stored_w, stored_h)
    f35, f_mm = _positive(tags.get(TAG_FOCAL_35MM)), _positive(tags.get(TAG_FOCAL_LENGTH))
    x_res = _positive(tags.get(TAG_FOCAL_PLANE_X_RES))
    unit_mm = RESOLUTION_UNIT_MM.get(tags.get(TAG_FOCAL_PLANE_UNIT, 2))
    candidates = []
    if f35 is not None:
        f = f35 / FRAME_35MM_DIAGONAL_MM * math.hypot(width, height)
        candidates.append(((f, f), SOURCE_EXIF_35MM))
    if f_mm is not None and x_res is not None and unit_mm is not None:
        y_res = _positive(tags.get(TAG_FOCAL_PLANE_Y_RES)) or x_res
        fx, fy = f_mm * x_res / unit_mm, f_mm * y_res / unit_mm  # along the stored image's width and height
        candidates.append(((fy, fx) if turned else (fx, fy), SOURCE_EXIF_SENSOR))
    for (fx, fy), source in candidates:
        K = np.array([[fx, 0.0, width / 2], [0.0, fy, height / 2], [0.0, 0.0, 1.0]])
        try:
            return PhotoCamera(check_intrinsics(K, width, height), source, width, height)
        except ValueError:  # an absurd tag value: try the next source
            continue
    return None


def photo_camera(path: str | Path, width: int, height: int, given: str | None = None,
                 given_source: str = SOURCE_GIVEN) -> PhotoCamera:
    """The camera of the photo at ``path`` whose upright image is ``width`` x ``height`` pixels: the ``given``
    ``"fx,fy,cx,cy"`` when not empty (recorded as ``given_source``), else :func:`exif_intrinsics`, else
    :func:`default_intrinsics`.

    Raises:
        ValueError: given intrinsics :func:`parse_intrinsics` refuses.
    """
    if (given or "").strip():
        return PhotoCamera(parse_intrinsics(given, width, height), given_source, width, height)
    found = exif_intrinsics(path)
    if found is not None and (found.width, found.height) == (width, height):
        return found
    return PhotoCamera(default_intrinsics(width, height), SOURCE_DEFAULT, width, height)
