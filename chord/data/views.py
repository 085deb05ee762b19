"""Camera views of a grasp for the COMIC-style generator.

A view is a virtual full-frame camera (a ``sensor`` of 640x480 pixels by default, focal
length and principal point jittered) placed around the hand-object centre at a random
direction (uniform on the sphere), distance and roll, looking at the centre (jittered).
The image chord stores is the paper's hand-centred crop of that frame
(:func:`chord.geometry.camera.hand_centred_box`), rendered directly at the crop's
intrinsics, so no pixels are resampled.

Visibility rule (checked after rendering the maps; a view that fails is re-drawn):
every hand and object vertex projects inside the full frame, in front of the camera by
at least ``min_depth``; the visible part of the object is at least
``min_object_visible`` of its silhouette and covers at least ``min_object_area`` of the
crop; the visible part of the hand is at least ``min_hand_visible`` of its silhouette.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from chord.geometry.camera import crop_intrinsics, hand_centred_box, project
from chord.viz.raster import look_at


@dataclass(frozen=True)
class ViewSettings:
    """Camera sampling ranges (metres, pixels) and the visibility thresholds."""

    sensor: tuple[int, int] = (640, 480)
    focal_range: tuple[float, float] = (480.0, 720.0)
    principal_jitter: float = 10.0
    distance_range: tuple[float, float] = (0.35, 0.75)
    target_jitter: float = 0.02
    min_depth: float = 0.1
    min_object_visible: float = 0.1
    min_object_area: float = 0.01
    min_hand_visible: float = 0.1
    max_tries: int = 30


@dataclass
class View:
    """One camera view.

    Attributes:
        T_cam_obj: (4,4) object (canonical) frame -> camera frame.
        K_full: (3,3) intrinsics of the full sensor frame.
        crop_box: (4,) the hand-centred crop ``(x0, y0, x1, y1)`` in full-frame pixels.
        K: (3,3) intrinsics of the stored crop image (``size`` x ``size``).
        size: crop side in pixels.
    """

    T_cam_obj: np.ndarray
    K_full: np.ndarray
    crop_box: np.ndarray
    K: np.ndarray
    size: int


def _random_unit(rng: np.random.Generator) -> np.ndarray:
    v = rng.normal(size=3)
    return v / np.linalg.norm(v)


def propose_view(
    hand_obj: np.ndarray, object_obj: np.ndarray, size: int, rng: np.random.Generator, settings: ViewSettings
) -> View | None:
    """Draw one camera; ``None`` if the geometric part of the visibility rule fails.

    Args:
        hand_obj: (V,3) hand vertices, object frame; object_obj: (M,3) object vertices.
        size: crop side; rng: the view's generator; settings: ranges.
    """
    centre = 0.5 * (hand_obj.mean(0) + 0.5 * (object_obj.min(0) + object_obj.max(0)))
    direction = _random_unit(rng)
    distance = rng.uniform(*settings.distance_range)
    target = centre + rng.uniform(-settings.target_jitter, settings.target_jitter, 3)
    up = _random_unit(rng)  # random roll about the optical axis
    eye = target + distance * direction
    if abs(np.dot(up, direction)) > 0.95:
        up = np.cross(direction, [1.0, 0.0, 0.0])
    T_cam_obj = look_at(eye, target, up)
    W, H = settings.sensor
    f = rng.uniform(*settings.focal_range)
    cx, cy = np.array([W, H]) / 2 + rng.uniform(-settings.principal_jitter, settings.principal_jitter, 2)
    K_full = np.array([[f, 0.0, cx], [0.0, f, cy], [0.0, 0.0, 1.0]])
    hand_cam = hand_obj @ T_cam_obj[:3, :3].T + T_cam_obj[:3, 3]
    obj_cam = object_obj @ T_cam_obj[:3, :3].T + T_cam_obj[:3, 3]
    if min(hand_cam[:, 2].min(), obj_cam[:, 2].min()) < settings.min_depth:
        return None
    hand_uv, obj_uv = project(hand_cam, K_full), project(obj_cam, K_full)
    both = np.concatenate([hand_uv, obj_uv])
    if both.min() < 0 or (both[:, 0] > W).any() or (both[:, 1] > H).any():
        return None
    box = hand_centred_box(hand_uv, obj_uv)
    return View(T_cam_obj, K_full, box, crop_intrinsics(K_full, box, size), size)


def visibility_ok(obj_mask: np.ndarray, hand_mask: np.ndarray, visible: np.ndarray, settings: ViewSettings) -> bool:
    """The pixel part of the visibility rule.

    Args:
        obj_mask, hand_mask: (H,W) full silhouettes; visible: (H,W) label map
            (1 object, 2 hand).
    """
    n_obj, n_hand = obj_mask.sum(), hand_mask.sum()
    if n_obj == 0 or n_hand == 0:
        return False
    obj_vis, hand_vis = (visible == 1).sum(), (visible == 2).sum()
    return bool(
        obj_vis >= settings.min_object_visible * n_obj
        and obj_vis >= settings.min_object_area * visible.size
        and hand_vis >= settings.min_hand_visible * n_hand
    )
