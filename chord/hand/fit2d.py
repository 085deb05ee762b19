"""Fit the hand model to 21 image keypoints and their depths relative to the wrist.

The input is what a 2D-heatmap network gives: pixels ``(u_k, v_k)`` and relative depths
``dz_k = z_k - z_wrist`` (metres) of the 21 OpenPose-order keypoints, with optional
per-keypoint confidences. Two protocols: *root-aligned*, where the wrist's camera position
is given (the true one, as the benchmarks' root-relative protocol has it), and *camera*,
where nothing fixes the wrist's depth ``Z`` but the hand's size. Method (batched):

1. Wrist depth (camera protocol). A keypoint back-projects to
   ``X_k(Z) = (Z + dz_k) K^-1 [u_k, v_k, 1]``, linear in ``Z``, so each of the 20 bones is
   ``d_b(Z) = Z a_b + c_b``. ``Z`` is the positive root of the quadratic
   ``sum_b w_b |d_b(Z)|^2 = sum_b w_b L_b^2``, which gives the back-projected skeleton the
   summed squared bone lengths ``L_b`` of the model's mean shape (``w_b``: the smaller of the
   two keypoints' confidences). A larger or smaller hand than the mean is then off in depth
   by its scale (about 6 % per shape standard deviation); step 3 removes that.
2. 3D initialisation: the existing IK's analytic start (:func:`chord.hand.ik.initial_guess`,
   Kabsch on the palm and bone directions) on the back-projected keypoints ``X_k(Z)``.
3. Refinement by the IK's projected Levenberg-Marquardt (:func:`chord.hand.ik.fit_keypoints`,
   same parametrisation, exact Jacobians, joint limits and priors) on image residuals instead
   of 3D ones: the reprojection errors over ``pixel_sigma`` and the relative-depth errors
   ``(z_k - z_0) - dz_k`` over ``depth_sigma``, times the square roots of the confidences;
   in the root-aligned protocol the model's wrist is tied to the given one (within 0.1 mm).
   Residuals are in units of 1 mm per sigma, so the IK's shape prior of 1e-3 per unit makes
   the shape coefficients standard normal: the sigmas set how far the data may pull the
   hand's size from the mean. The translation is free in all three axes, so the wrist depth
   is refined too: in a perspective image a hand's lateral extent scales with its depth
   while its relative depths do not, which fixes ``Z`` together with the shape.

Measured (open hand, random poses within the limits, random shapes, wrist 0.3-0.7 m away,
f = 600 px; ``tests/hand/test_fit2d.py``'s seeds). Exact input (sigmas 0.05 px, 0.1 mm): camera
protocol, step 1 leaves the wrist depth 1.2-8.5 % off, step 3 ends within 0.04 mm (keypoints) and
0.008 % (depth); root-aligned within 0.005 mm. With 2 px / 5 mm Gaussian noise and the default
sigmas (8 hands): root-aligned 3.4 mm mean keypoint error against 4.5 mm for the 3D IK on the
back-projected keypoints (steps 1-2); camera protocol 5.3 mm root-relative error (8.9 mm after
steps 1-2) and a wrist depth 3.9 % off on average (step 1: 10.3 %). See docs/models.md,
"Geometric fits".
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from chord.geometry import axis_angle_to_matrix
from chord.hand.ik import IKResult, fit_keypoints, rest_keypoints
from chord.hand.joints import OPENPOSE_PARENTS
from chord.hand.limits import JointLimits

PROTOCOLS = ("camera", "root-aligned")
"""Camera: nothing about the wrist is known; root-aligned: the wrist's camera position is given."""
_UNIT = 1e-3  # metres: the IK's residuals are errors over their noise level times this
_WRIST_SIGMA = 1e-4  # metres: a given wrist (root-aligned protocol) is all but exact
_CHILD = list(range(1, 21))
_PARENT = [OPENPOSE_PARENTS[i] for i in _CHILD]


@dataclass
class Fit2DResult(IKResult):
    """Output of :func:`fit_image_keypoints` (B = batch size); the hand-model fields as :class:`IKResult`.

    Attributes:
        keypoints: (B,21,3) the fitted model's keypoints, camera frame, metres.
        wrist_depth: (B,) the fitted wrist's camera depth, metres.
        initial_wrist_depth: (B,) the depth the fit started from (step 1, or the given wrist's).
        reprojection_px: (B,) confidence-weighted mean reprojection error, pixels.
        depth_error: (B,) confidence-weighted mean error of the relative depths, metres.

    ``residual`` is the mean distance (m) between the fitted keypoints and the back-projection of
    ``(uv, rel_depth)`` at the fitted wrist depth.
    """

    keypoints: torch.Tensor
    wrist_depth: torch.Tensor
    initial_wrist_depth: torch.Tensor
    reprojection_px: torch.Tensor
    depth_error: torch.Tensor


def keypoint_rays(K: torch.Tensor, uv: torch.Tensor) -> torch.Tensor:
    """Rays ``K^-1 [u, v, 1]`` (z component 1) of pixels: K (3,3) or (B,3,3), uv (B,N,2) -> (B,N,3)."""
    uv1 = torch.cat([uv, torch.ones_like(uv[..., :1])], -1)
    return uv1 @ torch.linalg.inv(K).transpose(-1, -2).expand(uv.shape[0], 3, 3)


def backproject_keypoints(K: torch.Tensor, uv: torch.Tensor, rel_depth: torch.Tensor, wrist_depth: torch.Tensor) -> torch.Tensor:
    """Camera-frame keypoints ``X_k = (Z + dz_k) K^-1 [u_k, v_k, 1]``.

    Args:
        K: (3,3) or (B,3,3) intrinsics; uv: (B,21,2) pixels; rel_depth: (B,21) ``z_k - z_wrist`` (m);
        wrist_depth: (B,) the wrist's camera depth ``Z`` (m).
    Returns:
        (B,21,3) camera frame, metres.
    """
    return (wrist_depth[:, None, None] + rel_depth[..., None]) * keypoint_rays(K, uv)


def wrist_depth_from_bones(K: torch.Tensor, uv: torch.Tensor, rel_depth: torch.Tensor, bone_lengths: torch.Tensor,
                           confidence: torch.Tensor | None = None, min_depth: float = 0.05) -> torch.Tensor:
    """The wrist depth that gives the back-projected skeleton the given bone lengths (step 1 of the module's method).

    Args:
        K: (3,3) or (B,3,3); uv: (B,21,2) pixels; rel_depth: (B,21) metres;
        bone_lengths: (20,) or (B,20) lengths (m) of the OpenPose bones, child keypoints 1..20 in order.
        confidence: optional (B,21) keypoint weights.
        min_depth: every keypoint is kept at least this far (m) in front of the camera.
    Returns:
        (B,) wrist depth Z, metres: the positive root of ``sum_b w_b |Z a_b + c_b|^2 = sum_b w_b L_b^2``
        (the least-squares ``Z`` where the relative depths alone are longer than the bones).
    """
    rays = keypoint_rays(K, uv)
    a = rays[:, _CHILD] - rays[:, _PARENT]
    c = rel_depth[:, _CHILD, None] * rays[:, _CHILD] - rel_depth[:, _PARENT, None] * rays[:, _PARENT]
    w = torch.ones_like(a[..., 0]) if confidence is None else torch.minimum(confidence[:, _CHILD], confidence[:, _PARENT])
    A = (w * a.pow(2).sum(-1)).sum(1)
    Bh = (w * (a * c).sum(-1)).sum(1)
    C = (w * (c.pow(2).sum(-1) - bone_lengths.expand_as(w).pow(2))).sum(1)
    disc = (Bh.pow(2) - A * C).clamp_min(0)
    Z = (-Bh + disc.sqrt()) / A
    return torch.maximum(Z, min_depth - rel_depth.min(1).values)


def _check(name: str, x: torch.Tensor, shape: tuple) -> None:
    if x.ndim != len(shape) or any(s is not None and x.shape[i] != s for i, s in enumerate(shape)):
        want = ",".join("B" if s is None else str(s) for s in shape)
        raise ValueError(f"{name} must be ({want}), got {tuple(x.shape)}")
    if not torch.isfinite(x).all():
        raise ValueError(f"{name} contains NaN or inf")


def fit_image_keypoints(
    hand,
    K: torch.Tensor,
    uv: torch.Tensor,
    rel_depth: torch.Tensor,
    *,
    protocol: str = "camera",
    confidence: torch.Tensor | None = None,
    wrist: torch.Tensor | None = None,
    limits: JointLimits | None = None,
    fit_shape: bool = True,
    iterations: int = 40,
    pixel_sigma: float = 2.0,
    depth_sigma: float = 0.005,
    shape_prior: float = _UNIT,
    angle_prior: float = 1e-4,
    wrist_depth_prior: torch.Tensor | None = None,
    wrist_depth_sigma: float = 0.05,
) -> Fit2DResult:
    """Fit pose, shape and translation of a hand model to image keypoints and relative depths.

    Args:
        hand: a :class:`chord.hand.HandModel`.
        K: (3,3) or (B,3,3) intrinsics of the image the pixels are in.
        uv: (B,21,2) keypoint pixels (u right, v down; OpenPose order, :mod:`chord.hand.joints`).
        rel_depth: (B,21) camera depths relative to the wrist, ``z_k - z_wrist`` (m); column 0
            (the wrist's own) is ignored: it is 0 by definition.
        protocol: ``"camera"`` (the wrist's depth is estimated, see the module docstring) or
            ``"root-aligned"`` (``wrist`` gives the wrist's camera position).
        confidence: optional (B,21) non-negative keypoint weights (each sample needs a positive one).
        wrist: (B,3) the wrist's camera position, metres: required by, and only by, ``"root-aligned"``.
        limits, fit_shape, iterations: as :func:`chord.hand.ik.fit_keypoints`.
        pixel_sigma, depth_sigma: the inputs' expected noise, pixels and metres: the data
            residuals are errors over these (times 1 mm, the unit of the IK's residuals).
        shape_prior, angle_prior: the priors' weights in the same units: 1e-3 per shape unit
            makes the shape coefficients standard normal; 1e-4 per radian only fixes the
            twists that keypoints cannot see.
        wrist_depth_prior: camera protocol only: optional (B,) depths (m) of the wrist from another
            estimate (e.g. the PnP lift of MediaPipe's world landmarks, whose depth is the better one on
            renders: docs/models.md). The fit then starts at that depth instead of step 1's and keeps the
            wrist near it, a residual of its relative error over ``wrist_depth_sigma`` (0.05: 5 %).
    Returns:
        :class:`Fit2DResult`, camera frame; dtype that of ``uv``.

    Raises:
        ValueError: an unknown protocol, a wrist missing (root-aligned) or given (camera), wrong
            shapes, NaN or inf, non-positive focal lengths or sigmas, a given wrist at depth <= 0
            or keypoints behind the camera, negative or all-zero confidences.
    """
    if protocol not in PROTOCOLS:
        raise ValueError(f"unknown protocol {protocol!r}; choose one of {PROTOCOLS}")
    if (protocol == "root-aligned") != (wrist is not None):
        raise ValueError("the root-aligned protocol needs the wrist position (wrist=); the camera protocol takes none")
    if not (pixel_sigma > 0 and depth_sigma > 0):
        raise ValueError(f"pixel_sigma and depth_sigma must be positive, got {pixel_sigma} and {depth_sigma}")
    _check("uv", uv, (None, 21, 2))
    B = uv.shape[0]
    _check("rel_depth", rel_depth, (B, 21))
    if K.shape not in ((3, 3), (B, 3, 3)):
        raise ValueError(f"K must be (3,3) or (B,3,3) with B={B}, got {tuple(K.shape)}")
    _check("K", K, tuple(K.shape))
    if (K[..., 0, 0] <= 0).any() or (K[..., 1, 1] <= 0).any():
        raise ValueError("K must have positive focal lengths")
    if confidence is not None:
        _check("confidence", confidence, (B, 21))
        if (confidence < 0).any() or (confidence.sum(1) <= 0).any():
            raise ValueError("confidence must be non-negative with a positive value in every sample")
    if wrist_depth_prior is not None:
        if wrist is not None:
            raise ValueError("wrist_depth_prior belongs to the camera protocol (the root-aligned one gives the wrist)")
        _check("wrist_depth_prior", wrist_depth_prior, (B,))
        if (wrist_depth_prior <= 0).any() or not wrist_depth_sigma > 0:
            raise ValueError("wrist_depth_prior must be positive depths and wrist_depth_sigma positive")
    if wrist is not None:
        _check("wrist", wrist, (B, 3))
        if (wrist[:, 2] <= 0).any():
            raise ValueError("the wrist must be in front of the camera (depth > 0)")
    out_dtype = uv.dtype if uv.is_floating_point() else torch.float32
    f64 = lambda x: None if x is None else x.to(device=hand.v_template.device, dtype=torch.float64)  # noqa: E731
    K, uv, rel_depth, conf, wrist = f64(K), f64(uv), f64(rel_depth), f64(confidence), f64(wrist)
    depth_prior = f64(wrist_depth_prior)
    dz = torch.cat([torch.zeros_like(rel_depth[:, :1]), rel_depth[:, 1:]], 1)
    w = torch.ones_like(dz) if conf is None else conf / conf.amax(1, keepdim=True)

    if wrist is None:
        rest = rest_keypoints(hand)
        bones = (rest[_CHILD] - rest[_PARENT]).norm(dim=-1)
        Z0 = wrist_depth_from_bones(K, uv, dz, bones, w) if depth_prior is None else depth_prior
    else:
        Z0 = wrist[:, 2]
        if (Z0[:, None] + dz <= 0).any():
            raise ValueError("rel_depth puts keypoints behind the camera (depth <= 0) at the given wrist depth")
    X0 = backproject_keypoints(K, uv, dz, Z0)

    Kb = K.expand(B, 3, 3)
    sw = w.sqrt()

    def image_residual(kp: torch.Tensor) -> torch.Tensor:
        p = kp @ Kb.transpose(1, 2)
        reproj = (p[..., :2] / p[..., 2:] - uv) * (_UNIT / pixel_sigma) * sw[..., None]
        depth = (kp[..., 2] - kp[:, :1, 2] - dz) * (_UNIT / depth_sigma) * sw
        parts = [reproj.reshape(B, 42), depth]
        if wrist is not None:
            parts.append((kp[:, 0] - wrist) * (_UNIT / _WRIST_SIGMA))
        if depth_prior is not None:
            parts.append(((kp[:, 0, 2] - depth_prior) / depth_prior * (_UNIT / wrist_depth_sigma))[:, None])
        return torch.cat(parts, 1)

    ik = fit_keypoints(hand, X0, limits=limits, fit_shape=fit_shape, iterations=iterations,
                       shape_prior=shape_prior, angle_prior=angle_prior, keypoint_residual=image_residual)
    with torch.no_grad():
        kp = hand.keypoints_from_rotations(axis_angle_to_matrix(ik.full_pose), ik.shape, ik.transl)
        p = kp @ Kb.transpose(1, 2)
        reproj = ((p[..., :2] / p[..., 2:] - uv).norm(dim=-1) * w).sum(1) / w.sum(1)
        depth_err = ((kp[..., 2] - kp[:, :1, 2] - dz).abs() * w).sum(1) / w.sum(1)
        Z = kp[:, 0, 2]
        residual = (kp - backproject_keypoints(K, uv, dz, Z)).norm(dim=-1).mean(1)
    c = lambda v: v.to(out_dtype)  # noqa: E731
    return Fit2DResult(pose=c(ik.pose), shape=c(ik.shape), transl=c(ik.transl), full_pose=c(ik.full_pose), residual=c(residual),
                       iterations=ik.iterations, keypoints=c(kp), wrist_depth=c(Z), initial_wrist_depth=c(Z0),
                       reprojection_px=c(reproj), depth_error=c(depth_err))
