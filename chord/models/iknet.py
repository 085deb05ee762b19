"""IKNet (Zhou et al., CVPR 2020): 21 keypoints -> hand-model pose and shape in one pass.

The input is scale-free: the keypoints relative to the wrist, divided by the wrist-to-middle
MCP length, plus that length (m) itself so that the shape can be read off. The output is a
6-D rotation per joint (Zhou et al.'s continuous representation: two vectors made
orthonormal by :func:`chord.geometry.rotations.rotation_from_axes`; the root rotation in the
keypoints' frame) and the 10 shape coefficients. The loss (:func:`iknet_loss`) poses the
hand model with the prediction and compares its keypoints with the input (metres), plus a
light penalty on the shape. Training data (:func:`synthetic_hands`) are poses drawn within
the joint limits with random shapes; data poses can be mixed in.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn

from chord.config import Config, setting
from chord.geometry.rotations import matrix_to_axis_angle, rotation_from_axes
from chord.hand.joints import OPENPOSE_NAMES

_WRIST, _MIDDLE_MCP = OPENPOSE_NAMES.index("wrist"), OPENPOSE_NAMES.index("middle_mcp")


@dataclass(frozen=True)
class IKNetConfig(Config):
    """The IKNet MLP and its loss."""

    width: int = setting(512, ge=16)
    """Width of the hidden layers."""
    layers: int = setting(4, ge=1)
    """Hidden layers (each Linear, BatchNorm, ReLU)."""
    w_keypoints: float = setting(1.0, ge=0)
    """Weight of the mean keypoint distance (m) of the posed hand to the input."""
    w_shape: float = setting(1e-4, ge=0)
    """Weight of the squared shape coefficients (keeps the shape near the mean)."""


@dataclass
class IKOutput:
    """IKNet's estimate. pose: (B,16,3) axis-angle (root first, in the keypoints' frame);
    rotations: (B,16,3,3); shape: (B,10)."""

    pose: torch.Tensor
    rotations: torch.Tensor
    shape: torch.Tensor


def normalise_keypoints(joints: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """(B,21,3) keypoints -> ((B,21,3) wrist-relative keypoints / scale, (B,) scale = wrist-to-middle-MCP, m)."""
    rel = joints - joints[:, _WRIST : _WRIST + 1]
    scale = rel[:, _MIDDLE_MCP].norm(dim=-1).clamp_min(1e-4)
    return rel / scale[:, None, None], scale


class IKNet(nn.Module):
    """``forward(batch with "joints_cam" (B,21,3)) -> IKOutput`` (see the module docstring)."""

    def __init__(self, config: IKNetConfig = IKNetConfig(), num_betas: int = 10):
        super().__init__()
        self.config = config
        dims = [21 * 3 + 1] + [config.width] * config.layers
        blocks = []
        for a, b in zip(dims[:-1], dims[1:], strict=True):
            blocks += [nn.Linear(a, b), nn.BatchNorm1d(b), nn.ReLU(inplace=True)]
        self.mlp = nn.Sequential(*blocks)
        self.out = nn.Linear(config.width, 16 * 6 + num_betas)
        self.num_betas = num_betas
        with torch.no_grad():  # start at the flat identity pose and the mean shape
            self.out.weight.mul_(0.01)
            self.out.bias.zero_()
            self.out.bias[: 16 * 6].view(16, 6).copy_(torch.tensor([0.0, 1.0, 0.0, 1.0, 0.0, 0.0]))

    def forward(self, batch: dict) -> IKOutput:
        rel, scale = normalise_keypoints(batch["joints_cam"])
        h = self.mlp(torch.cat([rel.flatten(1), scale[:, None] * 10.0], dim=1))
        out = self.out(h)
        six = out[:, : 16 * 6].view(-1, 16, 2, 3)
        R = rotation_from_axes(six[:, :, 0], six[:, :, 1])
        return IKOutput(matrix_to_axis_angle(R), R, out[:, 16 * 6 :])


def iknet_loss(out: IKOutput, batch: dict, hand, config: IKNetConfig) -> dict[str, torch.Tensor]:
    """Keypoint distance (m) of the hand posed by ``out`` to ``batch["joints_cam"]`` (both wrist-relative)."""
    hand = hand.to(out.pose.device)
    posed = hand.articulate(out.pose.to(hand.v_template.dtype), out.shape.to(hand.v_template.dtype)).joints
    target = batch["joints_cam"]
    pred = posed - posed[:, _WRIST : _WRIST + 1]
    rel = target - target[:, _WRIST : _WRIST + 1]
    terms = {"keypoints": (pred.to(rel.dtype) - rel).norm(dim=-1).mean(), "shape": out.shape.pow(2).mean()}
    terms["total"] = config.w_keypoints * terms["keypoints"] + config.w_shape * terms["shape"]
    return terms


def synthetic_hands(hand, n: int, generator: torch.Generator, shape_clip: float = 2.5) -> dict[str, torch.Tensor]:
    """``n`` random hands within the joint limits: ``{"joints_cam", "pose", "shape"}`` (wrist at the origin)."""
    from chord.hand.limits import joint_limits, sample_plausible_poses

    pose = sample_plausible_poses(n, joint_limits(hand), generator=generator).to(hand.v_template.dtype)
    shape = torch.randn(n, hand.num_betas, generator=generator, dtype=pose.dtype).clamp(-shape_clip, shape_clip)
    with torch.no_grad():
        joints = hand.articulate(pose, shape).joints
    return {"joints_cam": (joints - joints[:, :1]).float(), "pose": pose.float(), "shape": shape.float()}
