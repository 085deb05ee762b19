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

from chord.config import Config, ConfigError, setting
from chord.geometry.camera import crop_intrinsics, hand_centred_box, look_at, project


@dataclass(frozen=True)
class ViewSettings(Config):
    """Camera sampling ranges (metres, pixels) and the visibility thresholds."""

    sensor: tuple[int, int] = setting((640, 480), ge=1, le=16_384)
    """Full-frame sensor (width, height) in pixels; the stored crop is cut from it."""
    focal_range: tuple[float, float] = setting((480.0, 720.0), gt=0)
    """Range of the focal length in pixels (uniform)."""
    principal_jitter: float = setting(10.0, ge=0)
    """Principal point offset from the sensor centre, uniform in +-this many pixels per axis."""
    distance_range: tuple[float, float] = setting((0.35, 0.75), gt=0)
    """Range of the camera's distance to the hand-object centre, metres (uniform)."""
    target_jitter: float = setting(0.02, ge=0)
    """The camera looks at the hand-object centre moved by up to +-this many metres per axis."""
    min_depth: float = setting(0.1, gt=0)
    """Every hand and object vertex lies at least this far in front of the camera, metres."""
    min_object_visible: float = setting(0.1, ge=0, le=1)
    """Smallest visible fraction of the object's silhouette."""
    min_object_area: float = setting(0.01, ge=0, le=1)
    """Smallest fraction of the crop the visible object covers."""
    min_hand_visible: float = setting(0.1, ge=0, le=1)
    """Smallest visible fraction of the hand's silhouette."""
    max_tries: int = setting(30, ge=1, le=10_000)
    """Camera draws per view; where none of them passes the rule, up to ``chord.data.generate.VIEW_RESCUE`` times as many
    are drawn (the same stream continued) before the generator gives up with an error."""
    elevation_range: tuple[float, float] = setting((-10.0, 65.0), ge=-90, le=90)
    """Photo style: the camera's elevation above the horizontal plane through the hand, degrees (uniform)."""
    arm_clearance: float = setting(35.0, ge=0, le=180)
    """Photo style: smallest angle, degrees, between the camera's direction (seen from the hand) and the
    forearm's (so the camera never looks along the arm into the back of the hand)."""
    roll_sigma: float = setting(12.0, ge=0)
    """Photo style: std of the camera's roll about its axis away from upright, degrees (clipped at 3 sigma)."""
    upright_fraction: float = setting(0.6, ge=0, le=1)
    """Photo style: share of views in which the object is held near upright (world up within 30 degrees
    of the object's +y); the others draw world up at random (the forearm never points upwards)."""
    palm_view_fraction: float = setting(0.0, ge=0, le=1)
    """Photo style: share of the camera directions that see the palm side (more than 17 degrees from
    side-on) that are kept: the object sits in the palm and hides it, and photos of a held object
    mostly show the back or the side of the hand."""
    side_view_fraction: float = setting(0.25, ge=0, le=1)
    """Photo style: share of the side-on camera directions (within 17 degrees of the palm's plane) that
    are kept; the rest of the draws see the back of the hand, whose knuckles and nails show which hand
    it is."""
    photo_min_hand_visible: float = setting(0.95, ge=0, le=1)
    """Photo style: smallest visible fraction of the hand's silhouette, counting occlusion by the object,
    the forearm and occluders (a detector cannot find a hand it cannot see)."""

    def check(self) -> None:
        for name in ("focal_range", "distance_range"):
            lo, hi = getattr(self, name)
            if lo > hi:
                raise ConfigError(name, f"must be (low, high) with low <= high, got {(lo, hi)}")


@dataclass
class View:
    """One camera view.

    Attributes:
        T_cam_obj: (4,4) object (canonical) frame -> camera frame.
        K_full: (3,3) intrinsics of the full sensor frame.
        crop_box: (4,) the hand-centred crop ``(x0, y0, x1, y1)`` in full-frame pixels.
        K: (3,3) intrinsics of the stored crop image (``size`` x ``size``).
        size: crop side in pixels.
        up: (3,) world up (against gravity) in the object frame, photo-style views only.
    """

    T_cam_obj: np.ndarray
    K_full: np.ndarray
    crop_box: np.ndarray
    K: np.ndarray
    size: int
    up: np.ndarray | None = None


def _random_unit(rng: np.random.Generator) -> np.ndarray:
    v = rng.normal(size=3)
    return v / np.linalg.norm(v)


def _tilted(rng: np.random.Generator, axis: np.ndarray, max_angle: float) -> np.ndarray:
    """A unit vector within ``max_angle`` (rad) of ``axis``, uniform in angle and azimuth."""
    perp = np.cross(axis, _random_unit(rng))
    perp /= max(np.linalg.norm(perp), 1e-12)
    ang = rng.uniform(0.0, max_angle)
    return np.cos(ang) * axis + np.sin(ang) * perp


def photo_direction(rng: np.random.Generator, elbow: np.ndarray, settings: ViewSettings,
                    palm: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """World up and the camera's direction (seen from the hand) of a photo-like view, object frame.

    World up is the object's +y within 30 degrees in ``settings.upright_fraction`` of views, else
    uniform; either way the forearm (``elbow``: unit direction from the wrist to the elbow) points
    at most 17 degrees above the horizontal. The camera looks from an elevation in
    ``settings.elevation_range`` above the horizontal plane, at a uniform azimuth, at least
    ``settings.arm_clearance`` degrees away from the forearm; a direction that sees the palm (``palm``: its
    unit outward normal) is kept in ``settings.palm_view_fraction`` of the draws, a side-on one in
    ``settings.side_view_fraction``.

    Returns:
        (up (3,), direction (3,)) unit vectors.
    """
    up = None
    for _ in range(50):
        u = _tilted(rng, np.array([0.0, 1.0, 0.0]), np.radians(30)) if rng.random() < settings.upright_fraction \
            else _random_unit(rng)
        if np.dot(u, elbow) <= 0.3:
            up = u
            break
    if up is None:  # the arm points along every draw: world up across it
        up = np.cross(elbow, _random_unit(rng))
        up /= np.linalg.norm(up)
    h1 = np.cross(up, _random_unit(rng))
    h1 /= np.linalg.norm(h1)
    h2 = np.cross(up, h1)
    lo, hi = np.radians(settings.elevation_range)
    direction = None
    for _ in range(50):
        e, phi = rng.uniform(lo, hi), rng.uniform(0.0, 2 * np.pi)
        d = np.cos(e) * (np.cos(phi) * h1 + np.sin(phi) * h2) + np.sin(e) * up
        if np.degrees(np.arccos(np.clip(np.dot(d, elbow), -1, 1))) < settings.arm_clearance:
            continue
        if palm is not None:
            facing = np.dot(d, palm)
            if facing > 0.3 and rng.random() >= settings.palm_view_fraction:
                continue
            if -0.3 <= facing <= 0.3 and settings.side_view_fraction < 1 and rng.random() >= settings.side_view_fraction:
                continue
        direction = d
        break
    if direction is None:
        direction = -elbow
    return up, direction


def propose_view(
    hand_obj: np.ndarray, object_obj: np.ndarray, size: int, rng: np.random.Generator, settings: ViewSettings,
    elbow: np.ndarray | None = None, palm: np.ndarray | None = None,
) -> View | None:
    """Draw one camera; ``None`` if the geometric part of the visibility rule fails.

    Without ``elbow`` the camera's direction is uniform on the sphere with a uniform roll; with it
    (the photo style: ``elbow`` is the unit direction from the wrist towards the forearm's elbow,
    ``palm`` the palm's outward normal, object frame) the view is photo-like: :func:`photo_direction`, near upright
    (``settings.roll_sigma``), and :attr:`View.up` records world up.

    Args:
        hand_obj: (V,3) hand vertices, object frame; object_obj: (M,3) object vertices.
        size: crop side; rng: the view's generator; settings: ranges.
    """
    centre = 0.5 * (hand_obj.mean(0) + 0.5 * (object_obj.min(0) + object_obj.max(0)))
    world_up = None
    if elbow is None:
        direction = _random_unit(rng)
    else:
        world_up, direction = photo_direction(rng, np.asarray(elbow, dtype=np.float64), settings, palm)
    distance = rng.uniform(*settings.distance_range)
    target = centre + rng.uniform(-settings.target_jitter, settings.target_jitter, 3)
    if world_up is None:
        up = _random_unit(rng)  # random roll about the optical axis
    else:
        roll = np.radians(np.clip(rng.normal(0.0, settings.roll_sigma), -3 * settings.roll_sigma, 3 * settings.roll_sigma))
        side = np.cross(direction, world_up)
        side /= max(np.linalg.norm(side), 1e-12)
        up = np.cos(roll) * world_up + np.sin(roll) * side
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
    return View(T_cam_obj, K_full, box, crop_intrinsics(K_full, box, size), size, world_up)


def visibility_ok(obj_mask: np.ndarray, hand_mask: np.ndarray, visible: np.ndarray, settings: ViewSettings,
                  occluded: np.ndarray | None = None) -> bool:
    """The pixel part of the visibility rule.

    Args:
        obj_mask, hand_mask: (H,W) full silhouettes; visible: (H,W) label map
            (1 object, 2 hand).
        occluded: photo style: (H,W) bool, something else (forearm, occluder) lies in front of the
            hand or object there; those pixels are not visible, and the hand's threshold is
            ``settings.photo_min_hand_visible``.
    """
    n_obj, n_hand = obj_mask.sum(), hand_mask.sum()
    if n_obj == 0 or n_hand == 0:
        return False
    min_hand = settings.min_hand_visible
    if occluded is not None:
        visible = np.where(occluded, 0, visible)
        min_hand = max(min_hand, settings.photo_min_hand_visible)
    obj_vis, hand_vis = (visible == 1).sum(), (visible == 2).sum()
    return bool(
        obj_vis >= settings.min_object_visible * n_obj
        and obj_vis >= settings.min_object_area * visible.size
        and hand_vis >= min_hand * n_hand
    )
