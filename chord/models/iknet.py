"""IKNet: 21 keypoints -> hand-model pose and shape in one pass (after Zhou et al., CVPR 2020).

The network refines the analytic IK of :func:`chord.hand.ik.initial_guess` rather than
starting from nothing, which is what makes a small MLP accurate:

1. The palm (wrist, thumb CMC, four MCPs) of the rest hand is Kabsch-fitted to the input
   palm; that rotation ``R_palm`` is the root's first guess, and every finger joint gets the
   smallest rotation pointing its rest bone along the input bone (projected onto the joint
   limits). Both are closed-form and batched.
2. The input is made pose-free and scale-free: the wrist-relative keypoints in the palm
   frame (``R_palm^T p``), divided by the wrist-to-middle-MCP length, plus that length (m;
   it carries the hand's size) and the analytic finger angles.
3. The MLP outputs a root correction (a 6-D rotation, Zhou et al.'s continuous form, applied
   in the palm frame), a correction of each finger joint's (flexion, abduction, twist)
   angles, and the 10 shape coefficients. Finger angles are clamped to the joint limits, so
   every output is a plausible hand.

:func:`iknet_loss` poses the hand model with the prediction and compares its wrist-relative
keypoints with the TRUE ones (``batch.joints_true`` when the input is noisy), plus an
optional supervision of the anatomical angles (which fixes the bone twists keypoints cannot
see) and a light shape prior. :func:`keypoints_to_hand` is the one entry point that turns
estimated keypoints into hand parameters with either IK (``hand_pose.ik=optim|iknet``).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn

from chord.config import Config, setting
from chord.geometry.rotations import axis_angle_to_matrix, matrix_to_axis_angle, rotation_from_axes
from chord.hand.ik import IKResult, fit_keypoints, initial_guess, rest_keypoints
from chord.hand.joints import OPENPOSE_NAMES
from chord.hand.limits import JointLimits, anatomical_to_pose, joint_limits, pose_to_anatomical
from chord.models.batches import IKBatch

_WRIST, _MIDDLE_MCP = OPENPOSE_NAMES.index("wrist"), OPENPOSE_NAMES.index("middle_mcp")


@dataclass(frozen=True)
class IKNetConfig(Config):
    """The IKNet MLP and its loss."""

    width: int = setting(512, ge=16, le=8192)
    """Width of the hidden layers."""
    layers: int = setting(4, ge=1, le=64)
    """Hidden layers (each Linear, BatchNorm, ReLU)."""
    w_keypoints: float = setting(1.0, ge=0)
    """Weight of the mean keypoint distance (m) of the posed hand to the true keypoints."""
    w_angles: float = setting(1e-3, ge=0)
    """Weight of the squared error of the finger angles (rad^2) where the batch has the true pose."""
    w_shape: float = setting(1e-5, ge=0)
    """Weight of the squared shape coefficients (keeps the shape near the mean)."""


@dataclass(frozen=True)
class HandPoseConfig(Config):
    """How estimated keypoints become a hand (the ``hand_pose`` part of an evaluation or pipeline config)."""

    ik: str = setting("optim", choices=("optim", "iknet"))
    """'optim': Levenberg-Marquardt fit (chord.hand.ik.fit_keypoints); 'iknet': the learned IKNet, one pass."""
    iterations: int = setting(40, ge=1, le=100_000)
    """LM iterations of the 'optim' fit."""


@dataclass
class IKOutput:
    """IKNet's estimate, in the keypoints' frame. pose: (B,16,3) full axis-angle (root first);
    rotations: (B,16,3,3); angles: (B,15,3) finger (flexion, abduction, twist), rad; shape: (B,10)."""

    pose: torch.Tensor
    rotations: torch.Tensor
    angles: torch.Tensor
    shape: torch.Tensor


def normalise_keypoints(joints: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """(B,21,3) keypoints -> ((B,21,3) wrist-relative keypoints / scale, (B,) scale = wrist-to-middle-MCP, m)."""
    rel = joints - joints[:, _WRIST : _WRIST + 1]
    scale = rel[:, _MIDDLE_MCP].norm(dim=-1).clamp_min(1e-4)
    return rel / scale[:, None, None], scale


class IKNet(nn.Module):
    """``forward(batch: IKBatch) -> IKOutput`` from its ``joints_cam`` (B,21,3) (see the module docstring).

    Args:
        config: widths and loss weights.
        hand: the hand model it is trained for; its rest keypoints and joint limits become
            buffers (saved with the weights, checked by :func:`check_hand`).
    """

    def __init__(self, config: IKNetConfig, hand):
        super().__init__()
        self.config = config
        limits = joint_limits(hand)
        self.register_buffer("rest_keypoints", rest_keypoints(hand, torch.float32))
        self.register_buffer("frames", limits.frames.float().cpu())
        self.register_buffer("lower", limits.lower.float().cpu())
        self.register_buffer("upper", limits.upper.float().cpu())
        self.num_betas = hand.num_betas
        dims = [21 * 3 + 1 + 45] + [config.width] * config.layers
        blocks = []
        for a, b in zip(dims[:-1], dims[1:], strict=True):
            blocks += [nn.Linear(a, b), nn.BatchNorm1d(b), nn.ReLU(inplace=True)]
        self.mlp = nn.Sequential(*blocks)
        self.out = nn.Linear(config.width, 6 + 45 + self.num_betas)
        with torch.no_grad():  # start at the analytic IK and the mean shape
            self.out.weight.zero_()
            self.out.bias.zero_()
            self.out.bias[:6].copy_(torch.tensor([0.0, 1.0, 0.0, 1.0, 0.0, 0.0]))

    @property
    def limits(self) -> JointLimits:
        return JointLimits(self.frames, self.lower, self.upper)

    def forward(self, batch: IKBatch) -> IKOutput:
        joints = batch.joints_cam.float()
        rel = joints - joints[:, _WRIST : _WRIST + 1]
        limits = self.limits
        with torch.no_grad():
            R_palm, angles0, _ = initial_guess(self.rest_keypoints, rel, limits)
        canon = rel @ R_palm  # rows p -> R_palm^T p: the palm frame
        canon, scale = normalise_keypoints(canon)
        h = self.mlp(torch.cat([canon.flatten(1), scale[:, None] * 10.0, angles0.flatten(1)], dim=1))
        out = self.out(h)
        six = out[:, :6].view(-1, 2, 3)
        R_root = R_palm @ rotation_from_axes(six[:, 0], six[:, 1])
        angles = angles0 + out[:, 6:51].view(-1, 15, 3)
        angles = torch.maximum(torch.minimum(angles, self.upper[1:]), self.lower[1:])
        finger_pose = anatomical_to_pose(torch.cat([torch.zeros_like(angles[:, :1]), angles], 1), limits)[:, 1:]
        R = torch.cat([R_root[:, None], axis_angle_to_matrix(finger_pose)], 1)
        pose = torch.cat([matrix_to_axis_angle(R_root)[:, None], finger_pose], 1)
        return IKOutput(pose, R, angles, out[:, 51:])


def posed_keypoints(hand, rotations: torch.Tensor, shape: torch.Tensor) -> torch.Tensor:
    """The hand's 21 keypoints (B,21,3) for joint rotations (B,16,3,3) and shapes (B,10), no translation."""
    dtype = hand.v_template.dtype
    zeros = torch.zeros(len(shape), 3, dtype=dtype, device=shape.device)
    return hand.keypoints_from_rotations(rotations.to(dtype), shape.to(dtype), zeros)


def check_hand(net: IKNet, hand) -> None:
    """Raise ValueError unless ``hand`` is the model ``net`` was trained for (same rest keypoints, full pose)."""
    if hand.use_pca:
        raise ValueError("IKNet outputs full poses; load the hand model without PCA (or use hand_pose.ik=optim)")
    rest = rest_keypoints(hand, torch.float32).to(net.rest_keypoints.device)
    gap = (rest - net.rest_keypoints).norm(dim=-1).max().item() * 1000.0
    if gap > 0.1:
        raise ValueError(f"this IKNet was trained for another hand model (rest keypoints {gap:.1f} mm apart); "
                         "train one for this hand (chord train iknet) or use hand_pose.ik=optim")


def iknet_loss(out: IKOutput, batch: IKBatch, hand, config: IKNetConfig) -> dict[str, torch.Tensor]:
    """Keypoint distance (m) of the hand posed by ``out`` to the true keypoints (both wrist-relative).

    The truth is ``batch.joints_true`` if set (noisy inputs), else ``batch.joints_cam``;
    with ``batch.pose`` (B,16,3) the finger angles are supervised too.
    """
    hand = hand.to(out.pose.device)
    posed = posed_keypoints(hand, out.rotations, out.shape)
    target = batch.joints_true if batch.joints_true is not None else batch.joints_cam
    pred = posed - posed[:, _WRIST : _WRIST + 1]
    rel = target - target[:, _WRIST : _WRIST + 1]
    terms = {"keypoints": (pred.to(rel.dtype) - rel).norm(dim=-1).mean(), "shape": out.shape.pow(2).mean()}
    total = config.w_keypoints * terms["keypoints"] + config.w_shape * terms["shape"]
    if batch.pose is not None and config.w_angles > 0:
        limits = joint_limits(hand).to(out.angles.device)
        true_angles = pose_to_anatomical(batch.pose.to(out.angles.dtype), limits)[:, 1:]
        terms["angles"] = (out.angles - true_angles).pow(2).mean()
        total = total + config.w_angles * terms["angles"]
    terms["total"] = total
    return terms


def keypoints_to_hand(joints: torch.Tensor, hand, config: HandPoseConfig = HandPoseConfig(),
                      iknet: IKNet | None = None) -> IKResult:
    """Hand-model parameters for estimated keypoints, by the IK ``config.ik`` names.

    Args:
        joints: (B,21,3) keypoints, OpenPose order, metres (camera frame).
        hand: the hand model to fit (for 'iknet', the one ``iknet`` was trained for).
        config: which IK ('optim' or 'iknet') and the LM iterations.
        iknet: the network, required for ``ik='iknet'``.
    Returns:
        :class:`chord.hand.ik.IKResult` in the camera frame (``iterations`` is 0 for IKNet).
    """
    if config.ik == "optim":
        return fit_keypoints(hand, joints, iterations=config.iterations)
    if iknet is None:
        raise ValueError("hand_pose.ik=iknet needs an IKNet (chord train iknet, or the shipped one)")
    check_hand(iknet, hand)
    with torch.no_grad():
        out = iknet(IKBatch(joints_cam=joints.float()))
        dtype = hand.v_template.dtype
        shape = out.shape.to(dtype)
        posed = posed_keypoints(hand, out.rotations, shape)
        transl = joints[:, _WRIST].to(dtype) - posed[:, _WRIST]
        kp = posed + transl[:, None]
        residual = (kp - joints.to(dtype)).norm(dim=-1).mean(1)
    full = out.pose.to(dtype)
    pose = full.clone()
    pose[:, 1:] = pose[:, 1:] - hand.pose_mean.to(dtype).reshape(15, 3)
    c = lambda v: v.to(joints.dtype)  # noqa: E731
    return IKResult(pose=c(pose), shape=c(shape), transl=c(transl), full_pose=c(full), residual=c(residual), iterations=0)


def synthetic_hands(hand, n: int, generator: torch.Generator, shape_clip: float = 2.5) -> IKBatch:
    """``n`` random hands within the joint limits: their keypoints (wrist at the origin), poses and shapes."""
    from chord.hand.limits import sample_plausible_poses

    pose = sample_plausible_poses(n, joint_limits(hand), generator=generator).to(hand.v_template.dtype)
    shape = torch.randn(n, hand.num_betas, generator=generator, dtype=pose.dtype).clamp(-shape_clip, shape_clip)
    return IKBatch(joints_cam=hand_keypoints(hand, pose, shape), pose=pose.float(), shape=shape.float())


def hand_keypoints(hand, pose: torch.Tensor, shape: torch.Tensor) -> torch.Tensor:
    """(N,21,3) float32 wrist-relative keypoints of full poses (N,16,3) and shapes (N,10), in chunks."""
    out = []
    with torch.no_grad():
        for i in range(0, len(pose), 4096):
            kp = posed_keypoints(hand, axis_angle_to_matrix(pose[i : i + 4096]), shape[i : i + 4096])
            out.append(kp - kp[:, :1])
    return torch.cat(out).float()


def load_iknet(path, hand) -> IKNet:
    """The IKNet of a ``chord train iknet`` checkpoint (or exported weights), in eval mode, for ``hand``.

    Raises:
        FileNotFoundError: no such file. ValueError: not an IKNet checkpoint, weights that do
        not fit its config, or trained for another hand model (:func:`check_hand`).
    """
    from chord.config import from_dict
    from chord.io.torch_file import require_finite_network
    from chord.io.weights import read_checkpoint

    config, state = read_checkpoint(path, "iknet", required=("model", "hands"))
    net = IKNet(from_dict(IKNetConfig, config["model"]), hand)
    try:
        net.load_state_dict(state)
    except RuntimeError as e:
        raise ValueError(f"{path}: the weights do not fit the checkpoint's IKNet config "
                         f"({str(e).splitlines()[0]})") from None
    check_hand(net, hand)
    return require_finite_network(net, path).eval()
