"""The pose-aware feature of CHORD (paper Sec. 3.3 C): query points in the 16 joint frames."""

from __future__ import annotations

import torch

from chord.geometry import invert_transform


def points_in_joint_frames(points: torch.Tensor, transforms: torch.Tensor) -> torch.Tensor:
    """Coordinates of query points in each of the hand's 16 joint frames.

    ``feature[b, n, 3*k : 3*k+3] = T_world_joint[b, k]^-1 @ points[b, n]``, for the joints
    k = 0..15 in MANO order (the wrist, i.e. the root frame, included: 48 values).

    Args:
        points: (B,N,3) query points in the frame of the transforms (e.g. camera).
        transforms: (B,16,4,4) world-from-joint transforms (``HandOutput.transforms``).
    Returns:
        (B,N,48) pose-aware features, metres.
    """
    if points.ndim != 3 or points.shape[-1] != 3:
        raise ValueError(f"points must be (B,N,3), got {tuple(points.shape)}")
    if transforms.ndim != 4 or transforms.shape[-2:] != (4, 4) or transforms.shape[0] != points.shape[0]:
        raise ValueError(f"transforms must be (B,K,4,4) with B={points.shape[0]}, got {tuple(transforms.shape)}")
    T_joint_world = invert_transform(transforms)  # (B,K,4,4)
    R, t = T_joint_world[..., :3, :3], T_joint_world[..., :3, 3]
    local = torch.einsum("bkij,bnj->bnki", R, points) + t[:, None]  # (B,N,K,3)
    return local.flatten(2)
