"""Per-query-point features of G_S (CHORD Sec. 3.3): pixel-aligned samples of images and maps.

Every function takes query points in the camera frame (OpenCV, metres) and the intrinsics
of the image they are projected into. Pixel ``(u, v)`` follows chord's convention (pixel
``i`` spans ``[i, i+1)``, its centre at ``i + 0.5``), which is exactly
``grid_sample(..., align_corners=False)`` at ``2 u / W - 1``.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

DEPTH_SCALE = 0.1
"""Metres per unit of the appearance depth features (``(map depth - point z) / DEPTH_SCALE``)."""


def project_normalised(points_cam: torch.Tensor, K: torch.Tensor, size: tuple[int, int]) -> torch.Tensor:
    """(B,N,3) camera points, (B,3,3) K of an image of ``size`` (H, W) -> (B,N,2) grid_sample coordinates.

    Points behind the camera (z <= 1 mm) are sent outside the image (coordinate 2: sampled as 0).
    """
    H, W = size
    z = points_cam[..., 2]
    zc = z.clamp_min(1e-3)
    u = K[:, None, 0, 0] * points_cam[..., 0] / zc + K[:, None, 0, 2]
    v = K[:, None, 1, 1] * points_cam[..., 1] / zc + K[:, None, 1, 2]
    grid = torch.stack([2 * u / W - 1, 2 * v / H - 1], dim=-1)
    return torch.where((z > 1e-3)[..., None], grid, torch.full_like(grid, 2.0))


def sample_maps(maps: torch.Tensor, grid: torch.Tensor) -> torch.Tensor:
    """Bilinear samples of (B,C,H,W) maps at (B,N,2) grid coordinates -> (B,N,C); 0 outside the image."""
    out = F.grid_sample(maps, grid[:, :, None], mode="bilinear", padding_mode="zeros", align_corners=False)
    return out[..., 0].transpose(1, 2)


def map_pyramid(pyramid: list[torch.Tensor], weight: torch.Tensor) -> list[torch.Tensor]:
    """A linear map of the concatenated pyramid channels, (D, sum C_i), applied to each level before sampling:
    level i gets the 1x1 convolution by its block of columns -> (B,D,h_i,w_i).

    Bilinear sampling is linear, so ``sum_i sample_maps(mapped_i, grid)`` equals the sampled levels,
    concatenated, times ``weight.T``: the pixel-aligned image feature at D instead of sum C_i channels per query
    (16 vs 480 for G_S's cpu backbone: the image stream's per-query cost drops about 8x)."""
    if weight.shape[1] != sum(level.shape[1] for level in pyramid):
        raise ValueError(f"a map of {weight.shape[1]} channels for a pyramid of {sum(lv.shape[1] for lv in pyramid)}")
    out, start = [], 0
    for level in pyramid:
        out.append(torch.einsum("dc,bchw->bdhw", weight[:, start : start + level.shape[1]], level))
        start += level.shape[1]
    return out


APPEARANCE_MAPS = {"separate": 8, "joint": 4, "normals": 6, "depths": 2}
"""The appearance stream's variants (the paper's Table E) and their widths."""


def joint_maps(hand_depth: torch.Tensor, hand_normal: torch.Tensor, obj_depth: torch.Tensor,
               obj_normal: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Hand and object rendered together: per pixel the nearer of the two surfaces (a z-buffer of
    the separate maps, which is what one render of both gives). Returns ``(depth (B,H,W), normal (B,3,H,W))``."""
    hand_first = (hand_depth > 0) & ((obj_depth <= 0) | (hand_depth <= obj_depth))
    depth = torch.where(hand_first, hand_depth, obj_depth)
    normal = torch.where(hand_first[:, None], hand_normal, obj_normal) * (depth > 0)[:, None]
    return depth, normal


def appearance_features(points_cam: torch.Tensor, K: torch.Tensor, hand_depth: torch.Tensor, hand_normal: torch.Tensor,
                        obj_depth: torch.Tensor, obj_normal: torch.Tensor, maps: str = "separate") -> torch.Tensor:
    """CHORD's appearance-aware feature (Eq. 2): the hand's and the object's normal and depth maps at pi(x).

    Args:
        points_cam: (B,N,3); K: (B,3,3) of the maps' image.
        hand_depth, obj_depth: (B,H,W) camera z (m), 0 where empty.
        hand_normal, obj_normal: (B,3,H,W) unit camera-frame normals, 0 where empty.
        maps: ``"separate"`` (CHORD), ``"joint"`` (hand and object in one map pair, :func:`joint_maps`),
            ``"normals"`` or ``"depths"`` only (the paper's Table E).
    Returns:
        (B,N,W) with W from :data:`APPEARANCE_MAPS`: ``[n_hand (3), n_obj (3), d_hand, d_obj]``
        (separate), ``[n (3), d]`` (joint), the normals or the depths of the separate maps. A normal is
        the bilinear sample (0 off the surface). A depth feature is ``(D(pi(x)) - z) / DEPTH_SCALE``:
        where the point lies relative to the visible surface along its ray (positive: in front of it),
        with ``D`` the mean depth of the covered pixels around pi(x); 0 where the map is empty there.
    """
    if maps not in APPEARANCE_MAPS:
        raise ValueError(f"unknown appearance maps {maps!r}; choose one of {', '.join(APPEARANCE_MAPS)}")
    size = tuple(hand_depth.shape[-2:])
    grid = project_normalised(points_cam, K, size)
    z = points_cam[..., 2]

    def depth_feature(depth: torch.Tensor) -> torch.Tensor:
        covered = (depth > 0).to(depth.dtype)
        sampled = sample_maps(torch.stack([depth, covered], dim=1), grid)  # (B,N,2)
        weight = sampled[..., 1]
        mean_depth = sampled[..., 0] / weight.clamp_min(1e-6)
        return torch.where(weight > 0.5, (mean_depth - z) / DEPTH_SCALE, torch.zeros_like(z))[..., None]

    if maps == "joint":
        depth, normal = joint_maps(hand_depth, hand_normal, obj_depth, obj_normal)
        return torch.cat([sample_maps(normal, grid), depth_feature(depth)], dim=-1)
    parts = []
    if maps in ("separate", "normals"):
        parts.append(sample_maps(torch.cat([hand_normal, obj_normal], dim=1), grid))
    if maps in ("separate", "depths"):
        parts += [depth_feature(hand_depth), depth_feature(obj_depth)]
    return torch.cat(parts, dim=-1)
