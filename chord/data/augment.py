"""Training augmentations of hand-centred crops whose labels follow exactly.

* colour: brightness, contrast, saturation and per-channel gains, and pixel noise (labels
  unchanged);
* crop jitter: the crop window is scaled and shifted, which changes the intrinsics only,
  ``K' = S K`` with ``S`` the pixel-space similarity (camera-frame labels unchanged);
* in-plane rotation: the camera turns by ``theta`` about the viewing ray through the crop's
  centre, so the image rotates (nearly) in-plane about its centre; the image warp is the
  exact homography ``K R K^-1`` of a rotating camera, and every camera-frame label turns with
  it (``joints' = R joints``, ``T_cam_obj' = R T_cam_obj``).

The image is resampled once, by the composed homography ``S K R K^-1`` (bilinear, black
outside). Labels that cannot follow cheaply (hand pose and translation parameters, the depth
and normal maps, masks, hand vertices, SDF points) are dropped from an augmented sample.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch
import torch.nn.functional as F

from chord.config import Config, setting
from chord.objects.symmetry import rotation_about

PIXEL_MAPS = ("obj_depth", "hand_depth", "obj_normal", "hand_normal", "obj_mask", "hand_mask", "visible")
"""A sample's per-pixel maps besides the image (stale after a crop)."""
KEPT = ("image", "K", "joints_cam", "T_cam_obj", "category", "instance_id", "grasp_id", "sample_id")
"""The sample keys an augmented sample keeps (the others would be stale)."""


@dataclass(frozen=True)
class AugmentConfig(Config):
    """Augmentation strengths (0 turns one off)."""

    brightness: float = setting(0.2, ge=0, le=1)
    """Brightness factor drawn from 1 +- this."""
    contrast: float = setting(0.2, ge=0, le=1)
    """Contrast factor drawn from 1 +- this (about the image mean)."""
    saturation: float = setting(0.2, ge=0, le=1)
    """Saturation factor drawn from 1 +- this (about the grey value)."""
    channel_gain: float = setting(0.05, ge=0, le=1)
    """Per-channel gains drawn from 1 +- this (white balance)."""
    noise: float = setting(0.01, ge=0, le=0.5)
    """Standard deviation of Gaussian pixel noise (image in [0,1])."""
    scale: float = setting(0.1, ge=0, lt=1)
    """Crop zoom drawn from 1 +- this."""
    shift: float = setting(0.05, ge=0, lt=1)
    """Crop shift drawn from +- this fraction of the crop side, per axis."""
    rotation_deg: float = setting(15.0, ge=0, le=180)
    """In-plane rotation drawn from +- this many degrees."""


def draw_warp(K: np.ndarray, size: tuple[int, int], rng: np.random.Generator, config: AugmentConfig):
    """A random crop jitter and camera roll: (R (3,3), S (3,3)) with ``K' = S K``.

    ``R`` turns the camera about the ray through the crop centre (camera frame); ``S`` scales
    about the crop centre and shifts, in pixels.
    """
    H, W = size
    centre = np.array([W / 2, H / 2])
    theta = math.radians(rng.uniform(-config.rotation_deg, config.rotation_deg))
    ray = np.linalg.solve(K, np.array([centre[0], centre[1], 1.0]))
    R = rotation_about(ray, theta)
    s = 1 + rng.uniform(-config.scale, config.scale)
    t = rng.uniform(-config.shift, config.shift, 2) * np.array([W, H])
    S = np.array([[s, 0, (1 - s) * centre[0] + t[0]], [0, s, (1 - s) * centre[1] + t[1]], [0, 0, 1.0]])
    return R, S


def warp_image(image: torch.Tensor, H_new_old: np.ndarray, out_size: tuple[int, int] | None = None) -> torch.Tensor:
    """Resample (C,H,W) so that old pixel ``p`` lands at ``H_new_old p`` (homogeneous pixel
    coordinates, pixel centres at +0.5); bilinear, zeros outside; output (C, *out_size) (default (H,W))."""
    C, Hh, Ww = image.shape
    oh, ow = out_size or (Hh, Ww)
    inv = np.linalg.inv(H_new_old)
    ys, xs = np.meshgrid(np.arange(oh) + 0.5, np.arange(ow) + 0.5, indexing="ij")
    p = np.stack([xs, ys, np.ones_like(xs)], -1) @ inv.T
    src = p[..., :2] / p[..., 2:]
    grid = torch.from_numpy(np.stack([src[..., 0] / Ww * 2 - 1, src[..., 1] / Hh * 2 - 1], -1)).float()
    return F.grid_sample(image[None], grid[None], mode="bilinear", padding_mode="zeros", align_corners=False)[0]


def hand_box(joints_cam: torch.Tensor, K: torch.Tensor, expand: float, min_side: float = 32.0) -> np.ndarray:
    """The square crop box around the hand: ``(x0, y0, side)`` pixels, centred on the box of the
    21 projected keypoints, ``expand`` times its longer side (at least ``min_side``)."""
    uvw = joints_cam.double().numpy() @ K.double().numpy().T
    uv = uvw[:, :2] / uvw[:, 2:]
    lo, hi = uv.min(0), uv.max(0)
    side = max(expand * float((hi - lo).max()), min_side)
    centre = 0.5 * (lo + hi)
    return np.array([centre[0] - side / 2, centre[1] - side / 2, side])


def hand_crop(sample: dict, size: int, expand: float) -> dict:
    """A copy of ``sample`` whose image is the ``size``^2 crop around the hand (:func:`hand_box`).

    Only the intrinsics change, ``K' = S K`` with ``S`` the crop's scale and shift, so every
    camera-frame label stays valid; the other pixel maps (depth, normals, masks) are dropped.
    The box comes from the true keypoints, as evaluation protocols give the hand's box.
    """
    x0, y0, side = hand_box(sample["joints_cam"], sample["K"], expand)
    s = size / side
    S = np.array([[s, 0, -s * x0], [0, s, -s * y0], [0, 0, 1.0]])
    out = {k: v for k, v in sample.items() if k not in PIXEL_MAPS}
    out["image"] = warp_image(sample["image"], S, (size, size))
    out["K"] = torch.from_numpy(S @ sample["K"].double().numpy()).float()
    return out


def colour_jitter(image: torch.Tensor, rng: np.random.Generator, config: AugmentConfig) -> torch.Tensor:
    """Brightness, contrast, saturation, channel gains and noise on a (3,H,W) image in [0,1]."""
    x = image * (1 + rng.uniform(-config.brightness, config.brightness))
    x = (x - x.mean()) * (1 + rng.uniform(-config.contrast, config.contrast)) + x.mean()
    grey = x.mean(0, keepdim=True)
    x = (x - grey) * (1 + rng.uniform(-config.saturation, config.saturation)) + grey
    x = x * torch.from_numpy(1 + rng.uniform(-config.channel_gain, config.channel_gain, (3, 1, 1))).float()
    if config.noise > 0:
        x = x + torch.from_numpy(rng.normal(0.0, config.noise, x.shape)).float()
    return x.clamp(0.0, 1.0)


def augment(sample: dict, rng: np.random.Generator, config: AugmentConfig = AugmentConfig()) -> dict:
    """An augmented copy of a :class:`chord.data.ComicDataset` sample (only :data:`KEPT` keys).

    ``image`` (3,H,W) in [0,1], ``K`` (3,3), ``joints_cam`` (21,3) and ``T_cam_obj`` (4,4) follow
    the warp; the draws come from ``rng``.
    """
    image, K = sample["image"], sample["K"].double().numpy()
    R, S = draw_warp(K, tuple(image.shape[-2:]), rng, config)
    K_new = S @ K
    out = {k: sample[k] for k in KEPT if k in sample}
    out["image"] = colour_jitter(warp_image(image, K_new @ R @ np.linalg.inv(K)), rng, config)
    out["K"] = torch.from_numpy(K_new).float()
    Rt = torch.from_numpy(R).float()
    out["joints_cam"] = sample["joints_cam"] @ Rt.T
    T = sample["T_cam_obj"].clone()
    T[:3] = Rt @ T[:3]
    out["T_cam_obj"] = T
    return out
