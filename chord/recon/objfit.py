"""Refine the object prior's pose by fitting its SDF to observed object points.

The points are the object's visible surface in the camera frame, in use back-projected from
G_N's predicted object depth where its object mask is on (:func:`object_points`). The fit
(:func:`fit_object_pose`) moves ``T_cam_obj`` so that the points, mapped into the prior's
canonical frame, lie on the prior's zero level set:

    min over (w, t) of  sum_i rho( sdf( Exp(w)^T (T_cam_obj^-1 p_i - t) ) )

with ``rho`` Huber's loss (quadratic within ``huber`` metres, linear beyond: points of the hand
or of the background that the mask lets through pull with a bounded force) and the increment
``(w, t)`` in the object frame, ``T_cam_obj <- T_cam_obj [Exp(w), t]``. Method: Levenberg-Marquardt
on iteratively reweighted least squares. The Jacobian is exact and cheap: with ``q`` a canonical
point and ``g`` the SDF's gradient there (one autograd pass of the SDF), ``d sdf / d w = g x q`` and
``d sdf / d t = -g``; six parameters, so each step solves a 6x6 system. Gauss-Newton's quadratic
convergence suits a fit that starts near its answer (the grasp prior's pose); a first-order
method (Adam) needs tens of steps more for the same millimetre.

Symmetric categories: for a prior symmetric about a canonical axis ``a`` (bottle: ``y``), a rotation
about ``a`` changes no point's SDF, so that direction is left out of the increment (``w`` is
confined to the plane normal to ``a``): the fit is then exactly equivariant under a start turned
about ``a`` and leaves that rotation to the initial pose (the evaluation's rotation error ignores it,
:func:`chord.metrics.pose.rotation_error_deg`). Composed small steps still turn about ``a`` a little
(second order in their size), so the result's rotation relative to the start is reduced to its swing
at the end (its twist about ``a`` removed): the fitted pose is the start carried by the smallest
rotation that takes its axis to the fitted axis. Discrete symmetries need nothing: the fit is local.

The SDF is any differentiable function of canonical points, e.g. a
:class:`chord.objects.sdf_grid.SdfGrid` of the prior mesh (:attr:`chord.recon.models.ChordModels.priors`),
the fast choice on a CPU, or a :class:`chord.prior.base.Prior`'s ``sdf_fn``. No scale is fitted:
the priors are a category's mean size and the visible side of an object fixes its size poorly.
See docs/models.md, "Geometric fits".
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import torch

from chord.geometry import (
    axis_angle_to_matrix,
    invert_transform,
    make_transform,
    matrix_to_quaternion,
    quaternion_to_matrix,
    transform_points,
)
from chord.geometry.camera import unproject_depth
from chord.objects.symmetry import NO_SYMMETRY, Symmetry


@dataclass
class ObjectFit:
    """Output of :func:`fit_object_pose`.

    Attributes:
        T_cam_obj: (4,4) float64 refined pose, canonical object frame -> camera frame.
        rms_sdf: RMS signed distance (m) of the points within ``huber`` of the fitted surface.
        inlier_fraction: the fraction of points within ``huber`` of it.
        iterations: the LM steps taken.
    """

    T_cam_obj: np.ndarray
    rms_sdf: float
    inlier_fraction: float
    iterations: int


def object_points(depth, mask, K, max_points: int = 2000) -> np.ndarray:
    """The camera-frame points of a depth map where a mask is on, at most ``max_points`` of them.

    Args:
        depth: (H,W) camera depth z (m), e.g. G_N's object depth; pixels with depth <= 0 are skipped.
        mask: (H,W) bool (or 0/1) object mask.
        K: (3,3) intrinsics of the same image (pixel centres, :mod:`chord.geometry.camera`).
        max_points: above this many, an evenly spaced subset (in row-major pixel order) is kept.
    Returns:
        (N,3) float64 points, camera frame, metres (N may be 0).

    Raises:
        ValueError: shapes that disagree, a non-finite depth under the mask or K, max_points < 1.
    """
    depth, mask, K = (np.asarray(x.detach().cpu() if isinstance(x, torch.Tensor) else x) for x in (depth, mask, K))
    if depth.ndim != 2 or mask.shape != depth.shape:
        raise ValueError(f"depth and mask must be (H,W) of the same size, got {depth.shape} and {mask.shape}")
    if K.shape != (3, 3) or not np.isfinite(K).all():
        raise ValueError(f"K must be a finite (3,3) matrix, got shape {K.shape}")
    if max_points < 1:
        raise ValueError(f"max_points must be at least 1, got {max_points}")
    on = mask.astype(bool)
    if not np.isfinite(depth[on]).all():
        raise ValueError("depth contains NaN or inf under the mask")
    points, _ = unproject_depth(np.where(on, depth, 0.0), K)
    if len(points) > max_points:
        points = points[np.linspace(0, len(points) - 1, max_points).round().astype(int)]
    return points


def _rotation_basis(symmetry: Symmetry) -> torch.Tensor:
    """(3,k) orthonormal directions the rotation increment may take: all three, or the two normal
    to a continuous symmetry's axis."""
    if symmetry.kind != "continuous":
        return torch.eye(3, dtype=torch.float64)
    a = torch.tensor(symmetry.axis, dtype=torch.float64)
    a = a / a.norm()
    helper = torch.eye(3, dtype=torch.float64)[int(torch.argmin(a.abs()))]
    u = torch.linalg.cross(a, helper)
    u = u / u.norm()
    return torch.stack([u, torch.linalg.cross(a, u)], 1)


def _twist(T_rel: torch.Tensor, basis: torch.Tensor) -> torch.Tensor:
    """(3,3) the twist of a relative pose's rotation about the axis normal to ``basis`` (3,2):
    ``R = swing @ twist`` with the swing about an axis in the plane of ``basis``."""
    q = matrix_to_quaternion(T_rel[:3, :3])
    axis = torch.linalg.cross(basis[:, 0], basis[:, 1])
    twist = torch.cat([q[:1], (q[1:] @ axis) * axis])
    if twist.norm() < 1e-9:  # a half turn about an axis normal to a: no twist to take out
        return torch.eye(3, dtype=torch.float64)
    return quaternion_to_matrix(twist / twist.norm())


def fit_object_pose(
    points_cam,
    sdf: Callable[[torch.Tensor], torch.Tensor],
    T_cam_obj,
    *,
    symmetry: Symmetry = NO_SYMMETRY,
    huber: float = 0.005,
    iterations: int = 20,
    tol: float = 1e-6,
) -> ObjectFit:
    """Refine an object pose so that observed points lie on the prior's surface (see the module docstring).

    Args:
        points_cam: (N,3) observed object surface points, camera frame, metres (numpy or torch), N >= 6.
        sdf: differentiable signed distance of (M,3) float32 canonical-frame torch points -> (M,) metres.
        T_cam_obj: (4,4) initial pose, canonical object frame -> camera frame (rigid).
        symmetry: the category's symmetry (:attr:`chord.objects.categories.Category.symmetry`):
            a continuous one removes the rotation about its axis from the fit.
        huber: Huber threshold (m): residuals beyond it count linearly.
        iterations: maximum LM steps.
        tol: stop once a step moves no point by more than this (m).
    Returns:
        :class:`ObjectFit` with the refined ``T_cam_obj``.

    Raises:
        ValueError: points not (N,3) with N >= 6, non-finite points or pose, a pose that is not
            rigid, a non-positive ``huber``.
    """
    p = torch.as_tensor(np.asarray(points_cam.detach().cpu() if isinstance(points_cam, torch.Tensor) else points_cam),
                        dtype=torch.float64)
    T = torch.as_tensor(np.asarray(T_cam_obj.detach().cpu() if isinstance(T_cam_obj, torch.Tensor) else T_cam_obj),
                        dtype=torch.float64)
    if p.ndim != 2 or p.shape[1] != 3 or p.shape[0] < 6:
        raise ValueError(f"points_cam must be (N,3) with N >= 6, got {tuple(p.shape)}")
    if not torch.isfinite(p).all():
        raise ValueError("points_cam contains NaN or inf")
    if T.shape != (4, 4) or not torch.isfinite(T).all():
        raise ValueError(f"T_cam_obj must be a finite (4,4) matrix, got shape {tuple(T.shape)}")
    R = T[:3, :3]
    if not (torch.allclose(R.T @ R, torch.eye(3, dtype=torch.float64), atol=1e-5) and torch.linalg.det(R) > 0):
        raise ValueError("T_cam_obj's rotation is not a proper rotation")
    if not huber > 0:
        raise ValueError(f"huber must be positive, got {huber}")
    basis = _rotation_basis(symmetry)
    k = basis.shape[1]

    def evaluate(T: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """SDF values (N,), their gradients (N,3) and the canonical points (N,3) at pose T."""
        q = transform_points(invert_transform(T), p)
        q32 = q.float().requires_grad_(True)  # SDFs are float32 (an SdfGrid is 100x slower in float64)
        with torch.enable_grad():
            r = sdf(q32)
            g = torch.autograd.grad(r.sum(), q32)[0].double()
        return r.detach().double(), g, q

    def robust(r: torch.Tensor) -> torch.Tensor:
        a = r.abs()
        return torch.where(a <= huber, 0.5 * r.pow(2), huber * (a - 0.5 * huber)).sum()

    def apply(T: torch.Tensor, step: torch.Tensor) -> torch.Tensor:
        return T @ make_transform(axis_angle_to_matrix(basis @ step[:k]), step[k:])

    T0 = T
    r, g, q = evaluate(T)
    cost, mu, done = robust(r), 1e-3, 0
    for done in range(1, iterations + 1):  # noqa: B007 (reported as ObjectFit.iterations)
        w = torch.where(r.abs() <= huber, 1.0, huber / r.abs().clamp_min(1e-12))  # IRLS weights of Huber's loss
        J = torch.cat([torch.linalg.cross(g, q) @ basis, -g], 1)  # (N,k+3)
        H = J.T @ (w[:, None] * J)
        b = J.T @ (w * r)
        step = torch.linalg.solve(H + mu * torch.diag(torch.diagonal(H).clamp_min(1e-12)), -b)
        T_new = apply(T, step)
        r_new, g_new, q_new = evaluate(T_new)
        cost_new = robust(r_new)
        if cost_new < cost:
            T, r, g, q, cost, mu = T_new, r_new, g_new, q_new, cost_new, max(mu * 0.3, 1e-9)
            if step[:k].norm() * q.norm(dim=1).max() + step[k:].norm() < tol:  # the largest point move
                break
        else:
            mu *= 10.0
            if mu > 1e6:
                break
    if symmetry.kind == "continuous":
        T = T @ make_transform(_twist(invert_transform(T0) @ T, basis).T, torch.zeros(3, dtype=torch.float64))
    inliers = r.abs() <= huber
    rms = float(r[inliers].pow(2).mean().sqrt()) if inliers.any() else float("nan")
    return ObjectFit(T_cam_obj=T.numpy(), rms_sdf=rms, inlier_fraction=float(inliers.double().mean()), iterations=done)


class PriorSDFs:
    """The priors' SDFs for :func:`fit_object_pose`: an :class:`~chord.objects.sdf_grid.SdfGrid` (2 mm, 3 cm margin)
    of each prior mesh (canonical frame, m), built on first use (0.4-1.5 s each on a CPU) and kept."""

    SPACING = 0.002
    MARGIN = 0.03

    def __init__(self, priors: dict):
        self.priors, self.grids = priors, {}

    def __getitem__(self, category: str):
        if category not in self.grids:
            from chord.objects.sdf_grid import SdfGrid

            self.grids[category] = SdfGrid.from_mesh(self.priors[category], spacing=self.SPACING, margin=self.MARGIN)
        return self.grids[category]


def refine_prior_pose(reconstructor, image: torch.Tensor, K: torch.Tensor, estimate, sdfs: PriorSDFs,
                      rounds: int = 1):
    """``estimate`` (a :class:`chord.recon.pipeline.Estimate`) with its prior pose refined: ``rounds`` times, G_N
    runs with the prior at the current pose (:meth:`chord.recon.pipeline.Reconstructor.gn_maps`), and
    :func:`fit_object_pose_turns` fits the prior's SDF to the points of G_N's object depth (its mask: depth > 0), the
    category's symmetry left to the start, from its ``pose_fit_turns`` starts. A round whose maps hold fewer than 6 points leaves the pose.

    Args:
        image: (3,H,W) in [0,1]; K: (3,3) its intrinsics; sdfs: the priors' SDFs (:class:`PriorSDFs`).
    """
    from dataclasses import replace

    from chord.objects.categories import get_category

    category = get_category(estimate.category)
    symmetry = category.symmetry
    for _ in range(rounds):
        depth, K_maps = reconstructor.gn_maps(image, K, estimate)
        points = object_points(depth, depth > 0, K_maps)
        if len(points) < 6:
            break
        fit = fit_object_pose_turns(points, sdfs[estimate.category], estimate.T_cam_prior, symmetry=symmetry,
                                    turns=category.pose_fit_turns)
        estimate = replace(estimate, T_cam_prior=fit.T_cam_obj)
    return estimate


def fit_object_pose_turns(points_cam, sdf: Callable[[torch.Tensor], torch.Tensor], T_cam_obj, *, turns: int = 1,
                          symmetry: Symmetry = NO_SYMMETRY, **fit_args) -> ObjectFit:
    """:func:`fit_object_pose` from ``turns`` starts: ``T_cam_obj`` turned about the canonical y axis by multiples of
    360 / ``turns`` degrees (a mug's handle, whose side a grasp does not fix); the fit with the most inliers, then
    the least RMS, is kept. ``turns=1`` is :func:`fit_object_pose` itself.

    Raises:
        ValueError: ``turns < 1``, or what :func:`fit_object_pose` refuses.
    """
    if turns < 1:
        raise ValueError(f"turns must be at least 1, got {turns}")
    T = np.asarray(T_cam_obj.detach().cpu() if isinstance(T_cam_obj, torch.Tensor) else T_cam_obj, np.float64)
    fits = []
    for j in range(turns):
        a = 2.0 * np.pi * j / turns
        turn = np.eye(4)
        turn[[0, 0, 2, 2], [0, 2, 0, 2]] = [np.cos(a), np.sin(a), -np.sin(a), np.cos(a)]
        fits.append(fit_object_pose(points_cam, sdf, T @ turn, symmetry=symmetry, **fit_args))
    return max(fits, key=lambda f: (round(f.inlier_fraction, 3), -f.rms_sdf))
