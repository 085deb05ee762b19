"""Rigid transforms as 4x4 homogeneous matrices, named target-from-source (``T_cam_obj``)."""

from __future__ import annotations

import torch


def make_transform(R: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
    """Stack a rotation and a translation into homogeneous matrices.

    Args:
        R: (..., 3, 3) rotations.
        t: (..., 3) translations.
    Returns:
        (..., 4, 4) transforms ``[[R, t], [0, 1]]``.
    """
    top = torch.cat([R, t.unsqueeze(-1)], dim=-1)
    bottom = torch.zeros(*R.shape[:-2], 1, 4, dtype=R.dtype, device=R.device)
    bottom[..., 0, 3] = 1.0
    return torch.cat([top, bottom], dim=-2)


def invert_transform(T: torch.Tensor) -> torch.Tensor:
    """Inverse of rigid transforms, exact (uses R^T, not a general inverse).

    Args:
        T: (..., 4, 4) rigid transforms target-from-source.
    Returns:
        (..., 4, 4) source-from-target.
    """
    R = T[..., :3, :3]
    t = T[..., :3, 3]
    Rt = R.transpose(-1, -2)
    return make_transform(Rt, -(Rt @ t.unsqueeze(-1)).squeeze(-1))


def transform_points(T: torch.Tensor, points: torch.Tensor) -> torch.Tensor:
    """Apply transforms to points.

    Args:
        T: (..., 4, 4) target-from-source.
        points: (..., N, 3) points in the source frame.
    Returns:
        (..., N, 3) points in the target frame.
    """
    return points @ T[..., :3, :3].transpose(-1, -2) + T[..., None, :3, 3]
