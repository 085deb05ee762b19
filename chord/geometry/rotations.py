"""Rotation conversions (batched, differentiable, float32/float64).

All functions broadcast over leading batch dimensions ``(...)``.
"""

from __future__ import annotations

import torch


def skew(v: torch.Tensor) -> torch.Tensor:
    """Cross-product matrices.

    Args:
        v: (..., 3) vectors.
    Returns:
        (..., 3, 3) matrices ``S`` with ``S @ u == cross(v, u)``.
    """
    x, y, z = v.unbind(-1)
    o = torch.zeros_like(x)
    return torch.stack([o, -z, y, z, o, -x, -y, x, o], dim=-1).reshape(*v.shape[:-1], 3, 3)


def axis_angle_to_matrix(rotvec: torch.Tensor) -> torch.Tensor:
    """Rodrigues' formula, exact and smooth at zero angle.

    Args:
        rotvec: (..., 3) axis-angle vectors (axis * angle, radians).
    Returns:
        (..., 3, 3) rotation matrices.
    """
    theta2 = (rotvec * rotvec).sum(-1, keepdim=True).unsqueeze(-1)  # (...,1,1)
    small = theta2 < 1e-8
    theta2_safe = torch.where(small, torch.ones_like(theta2), theta2)
    theta = theta2_safe.sqrt()
    # sin(t)/t and (1-cos(t))/t^2 with Taylor expansions near zero.
    a = torch.where(small, 1.0 - theta2 / 6.0, torch.sin(theta) / theta)
    b = torch.where(small, 0.5 - theta2 / 24.0, (1.0 - torch.cos(theta)) / theta2_safe)
    k = skew(rotvec)
    eye = torch.eye(3, dtype=rotvec.dtype, device=rotvec.device).expand(k.shape)
    return eye + a * k + b * (k @ k)


def matrix_to_axis_angle(R: torch.Tensor) -> torch.Tensor:
    """Inverse of :func:`axis_angle_to_matrix`, angle in [0, pi].

    Goes through a unit quaternion, which is numerically stable for all angles.

    Args:
        R: (..., 3, 3) rotation matrices.
    Returns:
        (..., 3) axis-angle vectors.
    """
    return quaternion_to_axis_angle(matrix_to_quaternion(R))


def matrix_to_quaternion(R: torch.Tensor) -> torch.Tensor:
    """Rotation matrices to unit quaternions (w, x, y, z) with w >= 0.

    Args:
        R: (..., 3, 3).
    Returns:
        (..., 4).
    """
    m = R
    t = torch.stack(
        [
            1 + m[..., 0, 0] + m[..., 1, 1] + m[..., 2, 2],
            1 + m[..., 0, 0] - m[..., 1, 1] - m[..., 2, 2],
            1 - m[..., 0, 0] + m[..., 1, 1] - m[..., 2, 2],
            1 - m[..., 0, 0] - m[..., 1, 1] + m[..., 2, 2],
        ],
        dim=-1,
    )
    # Four candidate quaternions; pick the one with the largest (best conditioned) pivot.
    q_all = torch.stack(
        [
            torch.stack([t[..., 0], m[..., 2, 1] - m[..., 1, 2], m[..., 0, 2] - m[..., 2, 0], m[..., 1, 0] - m[..., 0, 1]], -1),
            torch.stack([m[..., 2, 1] - m[..., 1, 2], t[..., 1], m[..., 1, 0] + m[..., 0, 1], m[..., 0, 2] + m[..., 2, 0]], -1),
            torch.stack([m[..., 0, 2] - m[..., 2, 0], m[..., 1, 0] + m[..., 0, 1], t[..., 2], m[..., 2, 1] + m[..., 1, 2]], -1),
            torch.stack([m[..., 1, 0] - m[..., 0, 1], m[..., 0, 2] + m[..., 2, 0], m[..., 2, 1] + m[..., 1, 2], t[..., 3]], -1),
        ],
        dim=-2,
    )  # (..., 4 candidates, 4)
    best = t.argmax(-1, keepdim=True)  # (..., 1)
    q = torch.gather(q_all, -2, best.unsqueeze(-1).expand(*best.shape, 4)).squeeze(-2)
    q = q / q.norm(dim=-1, keepdim=True)
    return torch.where(q[..., :1] < 0, -q, q)


def quaternion_to_axis_angle(q: torch.Tensor) -> torch.Tensor:
    """Unit quaternions (w, x, y, z) to axis-angle, angle in [0, pi].

    Args:
        q: (..., 4).
    Returns:
        (..., 3).
    """
    q = torch.where(q[..., :1] < 0, -q, q)
    xyz = q[..., 1:]
    s = xyz.norm(dim=-1, keepdim=True)
    angle = 2.0 * torch.atan2(s, q[..., :1])
    small = s < 1e-7
    scale = torch.where(small, 2.0 / q[..., :1].clamp_min(1e-12), angle / torch.where(small, torch.ones_like(s), s))
    return xyz * scale


def random_rotations(n: int, generator: torch.Generator | None = None, dtype: torch.dtype = torch.float32) -> torch.Tensor:
    """Uniformly distributed random rotations (normalised Gaussian quaternions).

    Args:
        n: number of rotations.
        generator: optional torch generator for determinism.
    Returns:
        (n, 3, 3) rotation matrices.
    """
    q = torch.randn(n, 4, generator=generator, dtype=torch.float64)
    q = q / q.norm(dim=-1, keepdim=True)
    return quaternion_to_matrix(q).to(dtype)


def quaternion_to_matrix(q: torch.Tensor) -> torch.Tensor:
    """Unit quaternions (w, x, y, z) to rotation matrices.

    Args:
        q: (..., 4).
    Returns:
        (..., 3, 3).
    """
    w, x, y, z = (q / q.norm(dim=-1, keepdim=True)).unbind(-1)
    return torch.stack(
        [
            1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y),
            2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
            2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y),
        ],
        dim=-1,
    ).reshape(*q.shape[:-1], 3, 3)


def rotation_from_axes(y_axis: torch.Tensor, x_axis: torch.Tensor) -> torch.Tensor:
    """A proper rotation from two predicted axes (FS-Net's decoupled rotation), ``y`` first.

    ``y`` is normalised and kept; ``x`` is made orthogonal to it (Gram-Schmidt) and
    normalised; ``z = x cross y``. The columns of the result are the object's x, y, z axes in
    the target frame, i.e. ``R_cam_obj`` when the axes are camera-frame vectors.

    Args:
        y_axis, x_axis: (...,3), not necessarily unit, not parallel.
    Returns:
        (...,3,3) rotation matrices (orthonormal, determinant +1).
    """
    y = torch.nn.functional.normalize(y_axis, dim=-1)
    x = x_axis - (x_axis * y).sum(-1, keepdim=True) * y
    x = torch.nn.functional.normalize(x, dim=-1)
    z = torch.linalg.cross(x, y, dim=-1)
    return torch.stack([x, y, z], dim=-1)


def geodesic_angle(R_a: torch.Tensor, R_b: torch.Tensor) -> torch.Tensor:
    """The angle (radians) of ``R_a^T R_b``: (...,3,3), (...,3,3) -> (...).

    ``atan2(sin, cos)`` of the relative rotation (its skew part and its trace), precise near 0
    and near pi alike (``arccos`` of the trace alone loses ~0.02 degrees to float32 near 0).
    """
    R = R_a.transpose(-1, -2) @ R_b
    cos = (R.diagonal(dim1=-2, dim2=-1).sum(-1) - 1) / 2
    skew_part = torch.stack([R[..., 2, 1] - R[..., 1, 2], R[..., 0, 2] - R[..., 2, 0], R[..., 1, 0] - R[..., 0, 1]], -1)
    return torch.atan2(skew_part.norm(dim=-1) / 2, cos)
