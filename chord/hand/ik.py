"""Inverse kinematics: fit pose, shape and translation of a hand model to 21 3D keypoints.

Method (batched, any device, any backend):

1. Initialisation. The global rotation and translation come from a Kabsch fit of the rest
   palm (wrist, thumb CMC and the four finger MCPs, which move with the wrist only) to the
   target palm. Each finger joint then gets, parent to child, the smallest rotation that
   points its rest bone at the target bone, projected onto the joint limits.
2. Refinement by projected Levenberg-Marquardt on all parameters at once:
   a root rotation increment (re-linearised on the rotation manifold at every step), the
   15 finger joints in anatomical coordinates (or the PCA coefficients of a PCA model),
   shape and translation. Residuals: keypoint errors (metres), plus small priors on shape
   (1e-4 m per unit) and on the finger angles (1e-4 m per radian, which fixes the twists
   that keypoints cannot see), plus the joint-limit excess (PCA models). Axis-angle models
   are projected onto the limit box after every step, so results always satisfy the limits.
   Jacobians are exact (forward-mode autodiff, ``torch.func.jvp`` vmapped over parameters).
"""

from __future__ import annotations

import warnings
from collections.abc import Callable
from dataclasses import dataclass

import torch
from torch.func import jvp, vmap

from chord.geometry import axis_angle_to_matrix, matrix_to_axis_angle
from chord.hand import joints as J
from chord.hand.limits import JointLimits, anatomical_to_pose, joint_limits


def _load_jvp_decompositions() -> None:
    """Load torch's forward-mode decompositions now, quietly: torch builds them with the deprecated
    ``torch.jit.script`` on the first ``jvp`` of a process and says so in a FutureWarning that is
    about torch's internals, not chord's code."""
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=r".*torch\.jit\.script.* is deprecated", category=FutureWarning)
        from torch.autograd.forward_ad import _maybe_load_decompositions

        _maybe_load_decompositions()


_load_jvp_decompositions()

# OpenPose indices of the points rigidly attached to the wrist: wrist, thumb CMC, MCPs.
_PALM_OPENPOSE = (0, 1, 5, 9, 13, 17)


@dataclass
class IKResult:
    """Output of :func:`fit_keypoints` (B = batch size).

    Attributes:
        pose: the model's pose input: (B,16,3) axis-angle, or (B,3+n_pca) for PCA models
            (hand mean removed where the model adds it).
        shape: (B,10).
        transl: (B,3), metres.
        full_pose: (B,16,3) the full axis-angle pose applied.
        residual: (B,) mean Euclidean keypoint error of the fit, metres.
        iterations: number of LM iterations run.
    """

    pose: torch.Tensor
    shape: torch.Tensor
    transl: torch.Tensor
    full_pose: torch.Tensor
    residual: torch.Tensor
    iterations: int


def kabsch(source: torch.Tensor, target: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Rigid fit ``target ~ R @ source + t`` per batch (least squares, proper rotation).

    Args:
        source, target: (B,N,3).
    Returns:
        R (B,3,3), t (B,3).
    """
    mu_s, mu_t = source.mean(1, keepdim=True), target.mean(1, keepdim=True)
    H = (source - mu_s).transpose(1, 2) @ (target - mu_t)
    U, _, Vt = torch.linalg.svd(H)
    d = torch.sign(torch.linalg.det(Vt.transpose(1, 2) @ U.transpose(1, 2)))
    D = torch.diag_embed(torch.stack([torch.ones_like(d), torch.ones_like(d), d], -1))
    R = Vt.transpose(1, 2) @ D @ U.transpose(1, 2)
    return R, (mu_t - mu_s @ R.transpose(1, 2)).squeeze(1)


def _rotation_between(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Smallest rotations taking directions a to b: (B,3),(B,3) -> (B,3) axis-angle."""
    a = a / a.norm(dim=-1, keepdim=True)
    b = b / b.norm(dim=-1, keepdim=True)
    axis = torch.linalg.cross(a, b)
    s = axis.norm(dim=-1, keepdim=True)
    c = (a * b).sum(-1, keepdim=True)
    angle = torch.atan2(s, c)
    return torch.where(s > 1e-9, axis / s.clamp_min(1e-12) * angle, torch.zeros_like(axis))


def rest_keypoints(hand, dtype: torch.dtype = torch.float64) -> torch.Tensor:
    """The 21 OpenPose-order keypoints (21,3) of the hand's zero pose and mean shape (rest frame, m)."""
    with torch.no_grad():
        eye = torch.eye(3, dtype=dtype, device=hand.v_template.device).expand(1, 16, 3, 3)
        zeros = torch.zeros(1, hand.num_betas, dtype=dtype, device=hand.v_template.device)
        return hand.keypoints_from_rotations(eye, zeros, zeros[:, :3])[0]


def initial_guess(rest: torch.Tensor, target: torch.Tensor, limits: JointLimits) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Analytic IK: root rotation (B,3,3), finger angles (B,15,3) and translation (B,3).

    Args:
        rest: (21,3) the model's rest keypoints (:func:`rest_keypoints`), OpenPose order.
        target: (B,21,3) target keypoints, OpenPose order.
        limits: the joint limits (frames and boxes of the finger angles).
    """
    B, dtype = target.shape[0], target.dtype
    rest_kp = rest.to(dtype).expand(B, 21, 3)
    R_root, transl = kabsch(rest_kp[:, list(_PALM_OPENPOSE)], target[:, list(_PALM_OPENPOSE)])
    wrist = rest_kp[:, 0]
    transl = transl - (wrist - (R_root @ wrist.unsqueeze(-1)).squeeze(-1))  # the root rotates about the wrist
    target_mt = J.openpose_to_mano_tips(target)  # MANO+tips order
    rest_mt = J.openpose_to_mano_tips(rest_kp)
    global_R = [R_root] + [None] * 15
    local = torch.zeros(B, 16, 3, dtype=dtype, device=target.device)
    lo, hi = limits.lower.to(dtype), limits.upper.to(dtype)
    for j in range(1, 16):
        p = J.MANO_PARENTS[j]
        c = J.MANO_CHILD_KEYPOINT[j]
        rest_dir = rest_mt[:, c] - rest_mt[:, j]
        tgt_dir = ((target_mt[:, c] - target_mt[:, j]).unsqueeze(1) @ global_R[p]).squeeze(1)  # parent frame
        aa = _rotation_between(rest_dir, tgt_dir)
        angles = torch.einsum("ab,Ba->Bb", limits.frames[j].to(dtype), aa)
        angles = torch.maximum(torch.minimum(angles, hi[j]), lo[j])
        local[:, j] = angles
        global_R[j] = global_R[p] @ axis_angle_to_matrix(torch.einsum("ab,Bb->Ba", limits.frames[j].to(dtype), angles))
    return R_root, local[:, 1:], transl


def fit_keypoints(
    hand,
    joints: torch.Tensor,
    *,
    limits: JointLimits | None = None,
    fit_shape: bool = True,
    iterations: int = 40,
    shape_prior: float = 1e-4,
    angle_prior: float = 1e-4,
    limit_weight: float = 1.0,
    tol: float = 1e-12,
    keypoint_residual: Callable[[torch.Tensor], torch.Tensor] | None = None,
) -> IKResult:
    """Fit a hand model to 3D keypoints.

    Args:
        hand: a :class:`chord.hand.HandModel` (open or MANO, with or without PCA).
        joints: (B,21,3) target keypoints, OpenPose order, metres, in the frame the model's
            output should be in.
        limits: joint limits (default: ``joint_limits(hand)``).
        fit_shape: also fit the 10 shape coefficients (else shape stays 0).
        iterations: maximum LM iterations.
        shape_prior, angle_prior: prior weights in metres per unit / per radian.
        limit_weight: weight (metres per radian) of the limit excess for PCA models.
        tol: stop when no sample's squared-residual sum improves by more than this.
        keypoint_residual: optional residuals of the model's keypoints, (B,21,3) -> (B,M) in
            metres (differentiable, batched), that LM minimises instead of ``kp - joints``;
            ``joints`` then only initialise the fit (e.g. :mod:`chord.hand.fit2d`'s image
            residuals).
    Returns:
        :class:`IKResult` with ``pose``, ``shape``, ``transl`` (the names the model takes),
        ``full_pose`` and per-sample ``residual`` (mean keypoint error, metres).
    """
    if joints.ndim != 3 or joints.shape[1:] != (21, 3):
        raise ValueError(f"joints must be (B,21,3) OpenPose-order keypoints, got {tuple(joints.shape)}")
    if not torch.isfinite(joints).all():
        raise ValueError("joints contain NaN or inf")
    device = hand.v_template.device
    out_dtype = joints.dtype if joints.is_floating_point() else torch.float32
    # float64 inside: the normal equations of LM are poorly conditioned in float32.
    target = joints.to(device=device, dtype=torch.float64)
    B = target.shape[0]
    limits = (limits or joint_limits(hand)).to(device=device, dtype=torch.float64)
    lo, hi = limits.lower[1:], limits.upper[1:]
    frames = limits.frames
    pose_mean = hand.pose_mean.double().reshape(15, 3)
    nb = hand.num_betas

    with torch.no_grad():
        R0, angles0, transl0 = initial_guess(rest_keypoints(hand), target, limits)
    if hand.use_pca:
        # least-squares PCA coefficients of the initial finger pose
        init_full = anatomical_to_pose(torch.cat([torch.zeros_like(angles0[:, :1]), angles0], 1), limits)[:, 1:]
        comps = hand.pca_components.double()
        finger0 = torch.linalg.lstsq(comps.T, (init_full.reshape(B, 45) - pose_mean.reshape(45)).T).solution.T
        n_f = comps.shape[0]
    else:
        finger0 = angles0.reshape(B, 45)
        n_f = 45
    # parameter layout: [root increment 3 | finger n_f | shape nb | transl 3]
    P = 3 + n_f + nb + 3
    zeros = torch.zeros(B, 3 + nb, dtype=torch.float64, device=device)
    x = torch.cat([zeros[:, :3], finger0, zeros[:, 3:], transl0], 1)

    def finger_pose(f: torch.Tensor) -> torch.Tensor:  # (B,n_f) -> full finger axis-angle (B,15,3)
        if hand.use_pca:
            return (f @ comps).reshape(-1, 15, 3) + pose_mean
        return torch.einsum("jab,Bjb->Bja", frames[1:], f.reshape(-1, 15, 3))

    def residuals(x: torch.Tensor, R0: torch.Tensor) -> torch.Tensor:
        d_root, f, beta, t = x.split([3, n_f, nb, 3], dim=1)
        beta = beta if fit_shape else beta * 0
        R_root = axis_angle_to_matrix(d_root) @ R0
        fp = finger_pose(f)
        R = torch.cat([R_root.unsqueeze(1), axis_angle_to_matrix(fp)], 1)
        kp = hand.keypoints_from_rotations(R, beta, t)
        data = (kp - target).reshape(-1, 63) if keypoint_residual is None else keypoint_residual(kp)
        parts = [data, shape_prior * beta]
        angles = f.reshape(-1, 15, 3) if not hand.use_pca else torch.einsum("jab,Bja->Bjb", frames[1:], fp)
        parts.append(angle_prior * angles.reshape(-1, 45))
        if hand.use_pca:
            excess = torch.relu(angles - hi) - torch.relu(lo - angles)
            parts.append(limit_weight * excess.reshape(-1, 45))
        return torch.cat(parts, 1)

    basis = torch.eye(P, dtype=torch.float64, device=device).unsqueeze(1).expand(P, B, P)

    def jacobian(x: torch.Tensor, R0: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Residuals (B,M) and their exact Jacobian (B,M,P): one jvp per parameter, vmapped."""

        def directional(v):
            return jvp(lambda y: residuals(y, R0), (x,), (v,))

        r, Jt = vmap(directional)(basis)  # (P,B,M) twice
        return r[0].detach(), Jt.permute(1, 2, 0).detach()

    def project(x: torch.Tensor) -> torch.Tensor:
        if hand.use_pca:
            return x
        d_root, f, beta, t = x.split([3, n_f, nb, 3], dim=1)
        f = torch.maximum(torch.minimum(f.reshape(-1, 15, 3), hi), lo).reshape(-1, 45)
        return torch.cat([d_root, f, beta if fit_shape else beta * 0, t], 1)

    def fold_root(x: torch.Tensor, R0: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        R0 = axis_angle_to_matrix(x[:, :3]) @ R0
        return torch.cat([torch.zeros_like(x[:, :3]), x[:, 3:]], 1), R0

    x = project(x)
    with torch.no_grad():
        cost = residuals(x, R0).pow(2).sum(1)
    mu = torch.full((B,), 1e-3, dtype=torch.float64, device=device)
    done, stalled = 0, 0
    for done in range(1, iterations + 1):  # noqa: B007 (reported as IKResult.iterations)
        r, Jm = jacobian(x, R0)
        JtJ = Jm.transpose(1, 2) @ Jm
        g = (Jm.transpose(1, 2) @ r.unsqueeze(-1)).squeeze(-1)
        diag = torch.diagonal(JtJ, dim1=1, dim2=2).clamp_min(1e-10)
        A = JtJ + torch.diag_embed(mu[:, None] * diag)
        step = torch.linalg.solve(A, -g.unsqueeze(-1)).squeeze(-1)
        x_new = project(x + step)
        with torch.no_grad():
            cost_new = residuals(x_new, R0).pow(2).sum(1)
        better = cost_new < cost
        improvement = torch.where(better, cost - cost_new, torch.zeros_like(cost))
        x = torch.where(better[:, None], x_new, x)
        cost = torch.where(better, cost_new, cost)
        mu = torch.where(better, mu * 0.3, mu * 4.0).clamp(1e-9, 1e6)
        x, R0 = fold_root(x, R0)
        stalled = stalled + 1 if improvement.max() < tol else 0
        if stalled >= 3:
            break

    with torch.no_grad():
        _, f, beta, t = x.split([3, n_f, nb, 3], dim=1)
        full = torch.cat([matrix_to_axis_angle(R0).unsqueeze(1), finger_pose(f)], 1)
        kp = hand.keypoints_from_rotations(axis_angle_to_matrix(full), beta, t)
        residual = (kp - target).norm(dim=-1).mean(1)
        if hand.use_pca:
            pose = torch.cat([full[:, 0], f], 1)
        else:
            pose = full.clone()
            pose[:, 1:] = pose[:, 1:] - pose_mean
    c = lambda v: v.to(out_dtype)  # noqa: E731
    return IKResult(pose=c(pose), shape=c(beta), transl=c(t), full_pose=c(full), residual=c(residual), iterations=done)
