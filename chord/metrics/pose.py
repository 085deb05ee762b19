"""Pose errors: keypoints (MPJPE) and symmetry-aware object rotations (docs/conventions.md)."""

from __future__ import annotations

import math

import torch

from chord.geometry.rotations import geodesic_angle
from chord.objects.symmetry import Symmetry


def mpjpe_mm(joints_pred: torch.Tensor, joints_gt: torch.Tensor) -> torch.Tensor:
    """Mean per-joint position error in mm: (B,J,3), (B,J,3) metres -> (B,)."""
    return (joints_pred - joints_gt).norm(dim=-1).mean(-1) * 1000.0


def rotation_error_deg(R_pred: torch.Tensor, R_gt: torch.Tensor, symmetry: Symmetry) -> torch.Tensor:
    """The rotation error (degrees) up to the object's symmetry: (B,3,3), (B,3,3) -> (B,).

    ``none``: the geodesic angle; ``continuous``: the angle between the predicted and true
    symmetry axes (every rotation about the axis looks the same); ``discrete``: the smallest
    geodesic angle to ``R_gt @ S`` over the group's rotations ``S``. The rotations map the
    canonical object frame to the camera frame (``R_cam_obj``).
    """
    if symmetry.kind == "continuous":
        axis = torch.as_tensor(symmetry.axis, dtype=R_pred.dtype, device=R_pred.device)
        a, b = R_pred @ axis, R_gt @ axis
        return torch.rad2deg(torch.atan2(torch.linalg.cross(a, b, dim=-1).norm(dim=-1), (a * b).sum(-1)))
    group = torch.as_tensor(symmetry.rotation_set(), dtype=R_pred.dtype, device=R_pred.device)  # (K,3,3)
    angles = geodesic_angle(R_pred[:, None], R_gt[:, None] @ group[None])  # (B,K)
    return angles.min(dim=1).values * (180.0 / math.pi)
