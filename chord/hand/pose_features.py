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


POSE_FEATURES = {"chord48": 48, "ihoi45": 45, "contactpose23": 23, "hand_sdf1": 1}
"""The pose features of the paper's Table D and their widths: CHORD's points in the 16 joint frames; iHOI's
in the 15 finger-joint frames (the root left out); ContactPose-style distances to the 21 keypoints, the
distance to the nearest hand-surface point and the offset's dot product with its normal; a signed distance
to the hand's surface (in place of HALO's occupancy, which is not available)."""

HAND_SURFACE_STRIDE = 6
"""Every this-th hand vertex is a hand-surface point of :func:`hand_surface` (1609 -> 269 for the open hand)."""


def hand_surface(vertices: torch.Tensor, faces: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Points and outward unit normals of the hand's surface for the ContactPose and hand-SDF features.

    Args:
        vertices: (B,V,3) posed hand vertices; faces: (F,3) the hand's triangles.
    Returns:
        ((B,P,3) every :data:`HAND_SURFACE_STRIDE`-th vertex, (B,P,3) their area-weighted vertex normals).
    """
    faces = torch.as_tensor(faces, dtype=torch.long, device=vertices.device)
    tri = vertices[:, faces]  # (B,F,3,3)
    fn = torch.cross(tri[:, :, 1] - tri[:, :, 0], tri[:, :, 2] - tri[:, :, 0], dim=-1)  # twice the area
    normals = torch.zeros_like(vertices)
    for k in range(3):
        normals.index_add_(1, faces[:, k], fn)
    keep = torch.arange(0, vertices.shape[1], HAND_SURFACE_STRIDE, device=vertices.device)
    n = normals[:, keep]
    return vertices[:, keep], n / n.norm(dim=-1, keepdim=True).clamp_min(1e-12)


def pose_feature(kind: str, points: torch.Tensor, transforms: torch.Tensor, keypoints: torch.Tensor | None = None,
                 surface: torch.Tensor | None = None, normals: torch.Tensor | None = None,
                 scale: float = 0.1) -> torch.Tensor:
    """One of :data:`POSE_FEATURES` of query points, lengths divided by ``scale`` (m).

    Args:
        kind: a :data:`POSE_FEATURES` name. points: (B,N,3) queries, camera frame.
        transforms: (B,16,4,4) ``T_cam_joint``. keypoints: (B,21,3) the hand's keypoints (contactpose23).
        surface, normals: (B,P,3) of :func:`hand_surface` (contactpose23, hand_sdf1).
    Returns:
        (B,N,width): chord48 / ihoi45 the points in the joint frames (all 16; the 15 after the root);
        contactpose23 ``[|x - k_j| (21), |x - p|, (x - p) . n_p]`` with p the nearest surface point;
        hand_sdf1 ``sign((x - p) . n_p) |x - p|`` (negative inside the hand).
    """
    if kind not in POSE_FEATURES:
        raise ValueError(f"unknown pose feature {kind!r}; choose one of {', '.join(POSE_FEATURES)}")
    if kind in ("chord48", "ihoi45"):
        local = points_in_joint_frames(points, transforms) / scale
        return local if kind == "chord48" else local[..., 3:]
    if surface is None or normals is None or (kind == "contactpose23" and keypoints is None):
        raise ValueError(f"the {kind} pose feature needs the hand's surface points and normals"
                         + (" and keypoints" if kind == "contactpose23" else ""))
    d = torch.cdist(points, surface)  # (B,N,P)
    dist, idx = d.min(dim=-1)
    gather = idx[..., None].expand(-1, -1, 3)
    offset = points - torch.gather(surface, 1, gather)
    along = (offset * torch.gather(normals, 1, gather)).sum(-1)
    if kind == "hand_sdf1":
        return (torch.where(along < 0, -dist, dist) / scale)[..., None]
    joints = torch.cdist(points, keypoints) / scale  # (B,N,21)
    return torch.cat([joints, (dist / scale)[..., None], (along / scale)[..., None]], dim=-1)
