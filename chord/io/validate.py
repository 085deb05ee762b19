"""The one validation layer for what comes from outside: intrinsics, poses, images.

Every check raises ``ValueError`` with one line that starts with the name of the input it
was given (``--K: ...``, ``samples/x.npz: T_cam_obj ...``), so the command line, the web app,
the dataset checker and the library report the same problem in the same words. Nothing here
repairs an input: a value is accepted as it is or refused.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

MAX_IMAGE_PIXELS = 64_000_000
"""Largest image read (width x height): a 64-megapixel photo; larger ones are refused before decoding."""
MAX_FOCAL_FACTOR = 100.0
"""A focal length above this many times the image's longer side is refused (a 1000x telephoto)."""
PRINCIPAL_MARGIN = 0.5
"""A photo's principal point may lie outside the image by at most this fraction of its size per axis."""
ROTATION_TOL = 1e-4
"""Largest ``|R R^T - I|`` and ``|det R - 1|`` of a rotation accepted as proper."""


def require_finite(name: str, value: object) -> np.ndarray:
    """``value`` as a float64 array; refused when it holds NaN or inf (naming how many)."""
    a = np.asarray(value, dtype=np.float64)
    bad = ~np.isfinite(a)
    if bad.any():
        raise ValueError(f"{name}: {int(bad.sum())} of {a.size} values are NaN or inf")
    return a


def check_intrinsics(K: object, width: int, height: int, name: str = "K", margin: float = PRINCIPAL_MARGIN) -> np.ndarray:
    """A pinhole ``K`` (3,3) of a ``width`` x ``height`` image, checked; returns it as float64.

    Refused: another shape, NaN or inf, a focal length that is not positive or above
    :data:`MAX_FOCAL_FACTOR` times the longer side, a last row other than ``(0, 0, 1)``, and a
    principal point further than ``margin`` times the image size outside the image
    (``margin=0``: inside it).
    """
    K = np.asarray(K, dtype=np.float64)
    if K.shape != (3, 3):
        raise ValueError(f"{name}: intrinsics must be a 3x3 matrix, got shape {list(K.shape)}")
    require_finite(name, K)
    fx, fy, cx, cy = K[0, 0], K[1, 1], K[0, 2], K[1, 2]
    if not (fx > 0 and fy > 0):
        raise ValueError(f"{name}: the focal lengths must be positive, got fx={fx:g}, fy={fy:g}")
    limit = MAX_FOCAL_FACTOR * max(width, height)
    if fx > limit or fy > limit:
        raise ValueError(f"{name}: focal length fx={fx:g}, fy={fy:g} is beyond {limit:g} px "
                         f"({MAX_FOCAL_FACTOR:g} x the image's longer side, {max(width, height)} px)")
    if not np.allclose(K[2], [0.0, 0.0, 1.0]) or K[1, 0] != 0:
        raise ValueError(f"{name}: not a pinhole matrix (its last row must be 0,0,1 and K[1,0] 0), got {K.tolist()}")
    lo_x, hi_x = -margin * width, (1 + margin) * width
    lo_y, hi_y = -margin * height, (1 + margin) * height
    if not (lo_x <= cx <= hi_x and lo_y <= cy <= hi_y):
        where = "inside the image" if margin == 0 else f"within {margin:g} x the image size of it"
        raise ValueError(f"{name}: principal point ({cx:g}, {cy:g}) is not {where} ({width}x{height} px)")
    return K


def check_rotation(R: object, name: str = "R", tol: float = ROTATION_TOL) -> np.ndarray:
    """A proper rotation (3,3): finite, orthonormal, determinant +1; returns it as float64."""
    R = np.asarray(R, dtype=np.float64)
    if R.shape != (3, 3):
        raise ValueError(f"{name}: a rotation must be 3x3, got shape {list(R.shape)}")
    require_finite(name, R)
    err = np.abs(R @ R.T - np.eye(3)).max()
    det = float(np.linalg.det(R))
    if err > tol or abs(det - 1.0) > tol:
        raise ValueError(f"{name}: not a proper rotation (|R R^T - I| = {err:.3g}, det = {det:.3g})")
    return R


def check_pose(T: object, name: str = "T_cam_obj", min_depth: float | None = 0.0) -> np.ndarray:
    """A rigid camera-from-object transform (4,4): finite, a proper rotation, last row
    ``(0, 0, 0, 1)`` and, unless ``min_depth`` is None, its origin at least ``min_depth``
    metres in front of the camera (``z > min_depth``); returns it as float64."""
    T = np.asarray(T, dtype=np.float64)
    if T.shape != (4, 4):
        raise ValueError(f"{name}: a pose must be a 4x4 matrix, got shape {list(T.shape)}")
    require_finite(name, T)
    if not np.allclose(T[3], [0.0, 0.0, 0.0, 1.0]):
        raise ValueError(f"{name}: not a rigid transform (last row {T[3].tolist()}, expected [0, 0, 0, 1])")
    check_rotation(T[:3, :3], f"{name} rotation")
    if min_depth is not None and not T[2, 3] > min_depth:
        raise ValueError(f"{name}: the object is not in front of the camera (z = {T[2, 3]:g} m)")
    return T


def check_image(rgb: object, name: str = "image", max_pixels: int = MAX_IMAGE_PIXELS) -> np.ndarray:
    """An (H,W,3) uint8 RGB array, checked for its type, shape and size."""
    a = np.asarray(rgb)
    if a.dtype != np.uint8 or a.ndim != 3 or a.shape[2] != 3:
        raise ValueError(f"{name}: expected an (H,W,3) uint8 RGB image, got {a.dtype}{list(a.shape)}")
    if a.shape[0] < 1 or a.shape[1] < 1:
        raise ValueError(f"{name}: the image is empty ({a.shape[1]}x{a.shape[0]})")
    if a.shape[0] * a.shape[1] > max_pixels:
        raise ValueError(f"{name}: {a.shape[1]}x{a.shape[0]} px is over the limit of {max_pixels:,} pixels")
    return a


class _Refused(ValueError):
    """A readable image that :func:`read_image` refuses (its size or mode)."""


# the modes Pillow gives 16- and 32-bit integer images (PNG, TIFF), with the largest value of their depth
_WIDE_MODES = {"I;16": 65535, "I;16L": 65535, "I;16B": 65535, "I;16N": 65535, "I": 65535}


def read_image(path: str | Path, max_pixels: int = MAX_IMAGE_PIXELS) -> np.ndarray:
    """(H,W,3) uint8 RGB of an image file, upright as its EXIF orientation says.

    8-bit images of any mode are converted to RGB (alpha dropped); 16-bit greyscale images
    are scaled to 8 bits (``v * 255 / 65535``), not clipped; floating-point and 32-bit
    integer images beyond 16 bits are refused. The size is checked from the header before
    anything is decoded.

    Raises:
        ValueError: ``not a readable image (<why>)``, an unsupported mode, or an image over
        ``max_pixels``; one line, without the path (the caller names the input).
    """
    import warnings

    from PIL import Image, ImageOps

    try:
        with warnings.catch_warnings():  # Pillow's own bomb warning: the size is refused below in one line
            warnings.simplefilter("ignore", Image.DecompressionBombWarning)
            opened = Image.open(path)
        with opened as im:
            w, h = im.size
            if w * h > max_pixels:
                raise _Refused(f"{w}x{h} px is over the limit of {max_pixels:,} pixels")
            im = ImageOps.exif_transpose(im)
            mode = im.mode
            if mode in _WIDE_MODES:
                a = np.asarray(im).astype(np.float64)
                if a.size and (a.min() < 0 or a.max() > _WIDE_MODES[mode]):
                    raise _Refused(f"a {mode} image with values outside 0-65535 (32-bit) is not supported")
                grey = np.round(a * (255.0 / _WIDE_MODES[mode])).astype(np.uint8)
                return np.repeat(grey[..., None], 3, axis=2)
            if mode == "F" or mode.startswith("I;32") or mode.startswith("F;"):
                raise _Refused(f"a floating-point or 32-bit image (mode {mode}) is not supported: use 8 or 16 bits")
            return np.asarray(im.convert("RGB"))
    except _Refused as e:
        raise ValueError(str(e)) from None
    except Image.DecompressionBombError as e:
        raise ValueError(f"over Pillow's size limit ({str(e).split('.')[0]})") from None
    except (OSError, ValueError, TypeError, SyntaxError) as e:  # PIL's UnidentifiedImageError is an OSError
        raise ValueError(f"not a readable image ({type(e).__name__})") from None


def check_output_path(path: str | Path, kind: str = "folder", name: str = "--out") -> Path:
    """Refuse an output path before any work is done: a ``kind="folder"`` that exists as a file, a
    ``kind="file"`` that exists as a folder, a path below a file, or a place this process cannot write
    (tried with a temporary file, so it holds for root and read-only mounts alike).

    Raises:
        ValueError: one line, ``NAME PATH: why``.
    """
    import tempfile

    path = Path(path)
    if kind == "folder" and path.exists() and not path.is_dir():
        raise ValueError(f"{name} {path}: exists and is not a folder")
    if kind == "file" and path.is_dir():
        raise ValueError(f"{name} {path}: is a folder, expected a file name")
    base = path if (kind == "folder" and path.is_dir()) else path.parent
    while not base.exists():
        base = base.parent
    if not base.is_dir():
        raise ValueError(f"{name} {path}: {base} is a file, not a folder")
    try:
        with tempfile.TemporaryFile(dir=base):
            pass
    except OSError as e:
        raise ValueError(f"{name} {path}: cannot write in {base} ({e.strerror or type(e).__name__})") from None
    return path
