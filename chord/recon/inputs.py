"""The maps G_N takes, rendered with chord's exact ray caster from the hand and prior estimates.

CHORD renders the estimated hand mesh and the category prior at its estimated pose into
depth and normal maps (the paper uses PyTorch3D; chord's renderer is exact and
deterministic). Training renders the same maps from perturbed ground-truth poses.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
import torch.nn.functional as F
import trimesh

from chord.render.maps import MeshRenderer, render_surface_maps


@dataclass
class PoseMaps:
    """Depth (H,W) float32 metres (0 empty) and normal (3,H,W) float32 camera-frame maps of the hand
    and of the prior, each rendered alone."""

    hand_depth: np.ndarray
    hand_normal: np.ndarray
    prior_depth: np.ndarray
    prior_normal: np.ndarray


class PriorRenderer:
    """Renders the category priors (canonical-frame meshes) at any pose, one ray-casting scene per category."""

    def __init__(self, meshes: dict[str, trimesh.Trimesh]):
        self.meshes = meshes
        self._renderers: dict[str, MeshRenderer] = {}

    def render(self, category: str, T_cam_prior: np.ndarray, K: np.ndarray, size: tuple[int, int]):
        """:class:`chord.render.maps.SurfaceMaps` of the category's prior at ``T_cam_prior`` (4,4)."""
        if category not in self._renderers:
            if category not in self.meshes:
                raise ValueError(f"no prior for category {category!r}; have {sorted(self.meshes)}")
            m = self.meshes[category]
            self._renderers[category] = MeshRenderer(np.asarray(m.vertices), np.asarray(m.faces))
        return self._renderers[category].render(T_cam_prior, K, *size)


def render_pose_maps(hand_vertices_cam: np.ndarray, hand_faces: np.ndarray, priors: PriorRenderer, category: str,
                     T_cam_prior: np.ndarray, K: np.ndarray, size: tuple[int, int]) -> PoseMaps:
    """The hand's and the prior's maps (image of ``size`` (H, W) with intrinsics ``K`` (3,3)).

    Args:
        hand_vertices_cam: (V,3) the hand mesh in the camera frame (m); hand_faces: (F,3).
        T_cam_prior: (4,4) the prior's pose.
    """
    hand = render_surface_maps(np.asarray(hand_vertices_cam, np.float64), np.asarray(hand_faces), K, *size)
    prior = priors.render(category, T_cam_prior, K, size)
    chw = lambda n: np.ascontiguousarray(n.transpose(2, 0, 1), dtype=np.float32)  # noqa: E731
    return PoseMaps(hand.depth, chw(hand.normal), prior.depth, chw(prior.normal))


def downsample_maps(depth: torch.Tensor, normal: torch.Tensor, factor: int) -> tuple[torch.Tensor, torch.Tensor]:
    """Block averages of (H,W) depth and (3,H,W) normal maps over ``factor``^2 pixels, over the
    covered pixels only; a block at least half covered keeps the (renormalised) mean, others are empty."""
    if factor == 1:
        return depth, normal
    covered = (depth > 0).float()
    cover = F.avg_pool2d(covered[None, None], factor)[0, 0]
    d = F.avg_pool2d((depth * covered)[None, None], factor)[0, 0] / cover.clamp_min(1e-6)
    n = F.avg_pool2d(normal[None] * covered, factor)[0]
    n = n / n.norm(dim=0, keepdim=True).clamp_min(1e-6)
    keep = cover >= 0.5
    return torch.where(keep, d, torch.zeros_like(d)), torch.where(keep[None], n, torch.zeros_like(n))
