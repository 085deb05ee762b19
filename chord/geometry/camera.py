"""Pinhole cameras (OpenCV: x right, y down, z forward) and image crops.

Pixel convention everywhere in chord: pixel ``(row i, column j)`` covers the continuous
image coordinates ``[j, j+1) x [i, i+1)`` and its centre is ``(j + 0.5, i + 0.5)``. A
point ``X_cam`` projects to ``u = fx X/Z + cx``, ``v = fy Y/Z + cy`` in those coordinates.
"""

from __future__ import annotations

import numpy as np


def project(points_cam: np.ndarray, K: np.ndarray) -> np.ndarray:
    """Project camera-frame points to continuous pixel coordinates.

    Args:
        points_cam: (N,3) camera frame, z > 0.
        K: (3,3) intrinsics.
    Returns:
        (N,2) pixel coordinates (u, v).
    """
    p = np.asarray(points_cam, dtype=np.float64) @ np.asarray(K, dtype=np.float64).T
    return p[:, :2] / p[:, 2:3]


def unproject_depth(depth: np.ndarray, K: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Camera-frame points of every pixel with depth > 0, sampled at pixel centres.

    Args:
        depth: (H,W) camera z in metres, 0 where empty.
        K: (3,3) intrinsics of the same image.
    Returns:
        points (N,3) camera frame, and pixel indices (N,2) as (row, column).
    """
    rows, cols = np.nonzero(depth > 0)
    z = depth[rows, cols].astype(np.float64)
    uv1 = np.stack([cols + 0.5, rows + 0.5, np.ones_like(z)], axis=1)
    rays = uv1 @ np.linalg.inv(np.asarray(K, dtype=np.float64)).T  # z component 1
    return rays * z[:, None], np.stack([rows, cols], axis=1)


def scale_intrinsics(K: np.ndarray, scale: float) -> np.ndarray:
    """Intrinsics of the same view rendered at ``scale`` times the resolution.

    With the pixel-centre convention above, scaling the image maps continuous coordinates
    ``u -> scale * u``, so ``K' = diag(scale, scale, 1) @ K`` (no half-pixel shift).
    """
    S = np.diag([scale, scale, 1.0])
    return S @ np.asarray(K, dtype=np.float64)


def crop_intrinsics(K: np.ndarray, box: np.ndarray, size: int | tuple[int, int]) -> np.ndarray:
    """Intrinsics of a crop ``box`` of an image, resized to ``size``.

    Args:
        K: (3,3) intrinsics of the full image.
        box: (4,) crop box ``(x0, y0, x1, y1)`` in continuous pixel coordinates of the
            full image (may extend past its border).
        size: output side (square) or ``(width, height)``.
    Returns:
        (3,3) intrinsics of the cropped and resized image: ``u' = (u - x0) * W / (x1 - x0)``.
    """
    width, height = (size, size) if np.isscalar(size) else size
    x0, y0, x1, y1 = (float(b) for b in box)
    if x1 <= x0 or y1 <= y0:
        raise ValueError(f"crop box must have x1 > x0 and y1 > y0, got {tuple(box)}")
    sx, sy = width / (x1 - x0), height / (y1 - y0)
    A = np.array([[sx, 0.0, -sx * x0], [0.0, sy, -sy * y0], [0.0, 0.0, 1.0]])
    return A @ np.asarray(K, dtype=np.float64)


def hand_centred_box(
    hand_uv: np.ndarray,
    object_uv: np.ndarray | None = None,
    hand_scale: float = 1.5,
    object_margin: float = 1.1,
) -> np.ndarray:
    """The square crop chord uses everywhere: centred on the hand, holding the object.

    CHORD reconstructs from an RGB image "cropped around the hand" (paper Sec. 3). We pin
    that down as: the centre is the centre of the hand's 2D bounding box; the side is the
    larger of ``hand_scale`` times the hand box's longer side and ``object_margin`` times
    the side that, around the same centre, contains the object's 2D bounding box, so the
    held object is fully in the crop whenever it is given.

    Args:
        hand_uv: (N,2) projected hand points (vertices or 21 keypoints), pixels.
        object_uv: optional (M,2) projected object points.
        hand_scale, object_margin: see above.
    Returns:
        (4,) box ``(x0, y0, x1, y1)`` in continuous pixel coordinates.
    """
    hand_uv = np.asarray(hand_uv, dtype=np.float64)
    lo, hi = hand_uv.min(0), hand_uv.max(0)
    centre = 0.5 * (lo + hi)
    half = 0.5 * hand_scale * float((hi - lo).max())
    if object_uv is not None and len(object_uv):
        object_uv = np.asarray(object_uv, dtype=np.float64)
        reach = np.abs(np.concatenate([object_uv.min(0), object_uv.max(0)]) - np.tile(centre, 2)).max()
        half = max(half, object_margin * float(reach))
    half = max(half, 1.0)
    return np.array([centre[0] - half, centre[1] - half, centre[0] + half, centre[1] + half])


def look_at(eye: np.ndarray, target: np.ndarray, up: np.ndarray | None = None) -> np.ndarray:
    """Camera-from-world rigid transform of an OpenCV camera at ``eye`` looking at ``target``.

    Args:
        eye, target: (3,) world points; up: (3,) world direction that appears upwards
            (default +y).
    Returns:
        (4,4) ``T_cam_world``.
    """
    up = np.array([0.0, 1.0, 0.0]) if up is None else np.asarray(up, dtype=float)
    z = target - eye
    z = z / np.linalg.norm(z)
    x = np.cross(z, up)
    if np.linalg.norm(x) < 1e-9:  # looking along up: pick any perpendicular
        x = np.cross(z, np.array([1.0, 0.0, 0.0]))
    x = x / np.linalg.norm(x)
    y = np.cross(z, x)
    T = np.eye(4)
    T[:3, :3] = np.stack([x, y, z])
    T[:3, 3] = -T[:3, :3] @ eye
    return T
