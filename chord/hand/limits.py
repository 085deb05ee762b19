"""Anatomical joint limits of the hand: frames, ranges, sampling and a differentiable penalty.

Each of the 15 finger joints gets an anatomical frame built from the rest skeleton
(columns, in the hand's rest frame):

* ``flex``  -- flexion axis; a positive angle bends the bone towards the palm;
* ``abd``   -- abduction axis; a positive angle swings the bone towards the thumb side;
* ``twist`` -- the bone's own axis (joint -> child keypoint).

A joint's MANO axis-angle ``pose[j]`` (expressed in the rest frame, as MANO's joint frames
are axis-aligned at rest) maps to anatomical coordinates by ``angles = F_j^T pose[j]``; the
rotation ``R = F_j exp([angles]) F_j^T`` is the same rotation written in the anatomical
frame, so this map is linear and exact. Limits are boxes on these (flexion, abduction,
twist) rotation-vector components, in radians. The wrist (global orientation) is free.

The thumb's "palm normal" is taken halfway between the back of the hand and the thumb
side, so that thumb flexion sweeps the tip across the palm towards the little finger.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch

from chord.hand import joints as J

# (flex, abd, twist) lower / upper bounds in radians, per joint kind.
_FINGER_MCP = ((-0.40, 1.60), None, (-0.20, 0.20))  # abduction per finger below
_FINGER_PIP = ((-0.10, 1.90), (-0.10, 0.10), (-0.15, 0.15))
_FINGER_DIP = ((-0.20, 1.50), (-0.10, 0.10), (-0.15, 0.15))
_MCP_ABDUCTION = {"index": (-0.25, 0.35), "middle": (-0.25, 0.25), "ring": (-0.30, 0.20), "pinky": (-0.50, 0.20)}
_THUMB = (
    ((-0.30, 0.80), (-0.40, 0.50), (-0.40, 0.40)),  # CMC
    ((-0.30, 1.00), (-0.20, 0.30), (-0.30, 0.30)),  # MCP
    ((-0.30, 1.40), (-0.10, 0.10), (-0.15, 0.15)),  # IP
)


@dataclass
class JointLimits:
    """Anatomical frames and box limits of the 16 MANO-order joints.

    Attributes:
        frames: (16,3,3) columns = flexion, abduction, twist axes in the rest frame
            (identity for the wrist).
        lower, upper: (16,3) bounds on (flexion, abduction, twist) in radians; the wrist row
            is -inf / +inf.
    """

    frames: torch.Tensor
    lower: torch.Tensor
    upper: torch.Tensor

    def to(self, *args, **kwargs) -> JointLimits:
        """Same limits with every tensor moved/cast like ``Tensor.to``."""
        return JointLimits(self.frames.to(*args, **kwargs), self.lower.to(*args, **kwargs), self.upper.to(*args, **kwargs))


def _unit(v: torch.Tensor) -> torch.Tensor:
    return v / v.norm(dim=-1, keepdim=True)


def anatomical_frames(joints_rest: torch.Tensor, tips_rest: torch.Tensor) -> torch.Tensor:
    """Anatomical frames from a rest skeleton.

    Args:
        joints_rest: (16,3) rest joints, MANO order.
        tips_rest: (5,3) rest fingertips, order thumb, index, middle, ring, little.
    Returns:
        (16,3,3) frames, columns (flex, abd, twist).
    """
    kp = torch.cat([joints_rest, tips_rest], 0)  # MANO+tips order
    forward = _unit(kp[4] - kp[0])  # wrist -> middle MCP
    lateral = _unit(kp[1] - kp[7])  # little MCP -> index MCP: towards the thumb
    dorsal = _unit(torch.linalg.cross(forward, lateral))  # right hand: back of the hand
    thumb_dorsal = _unit(dorsal + lateral)
    frames = [torch.eye(3, dtype=kp.dtype)]
    for j in range(1, 16):
        twist = _unit(kp[J.MANO_CHILD_KEYPOINT[j]] - kp[j])
        d = thumb_dorsal if j >= 13 else dorsal
        flex = _unit(torch.linalg.cross(d, twist))
        abd = torch.linalg.cross(twist, flex)
        frames.append(torch.stack([flex, abd, twist], dim=1))
    return torch.stack(frames)


def default_ranges() -> tuple[torch.Tensor, torch.Tensor]:
    """Lower and upper (16,3) bounds on (flexion, abduction, twist), radians."""
    lower = torch.full((16, 3), -math.inf, dtype=torch.float64)
    upper = torch.full((16, 3), math.inf, dtype=torch.float64)
    for finger, chain in J.FINGER_JOINTS.items():
        if finger == "thumb":
            kinds = _THUMB
        else:
            kinds = ((_FINGER_MCP[0], _MCP_ABDUCTION[finger], _FINGER_MCP[2]), _FINGER_PIP, _FINGER_DIP)
        for j, ranges in zip(chain, kinds, strict=True):
            for axis, (lo, hi) in enumerate(ranges):
                lower[j, axis], upper[j, axis] = lo, hi
    return lower, upper


def joint_limits(hand) -> JointLimits:
    """The anatomical limits of a hand model, with frames from its mean-shape rest skeleton.

    Args:
        hand: a :class:`chord.hand.HandModel`.
    Returns:
        :class:`JointLimits` (float32, on the model's device).
    """
    with torch.no_grad():
        rest = hand.rest_joints()[0].double()
        tips = hand.v_template[hand.tip_vertex_ids].double()
    frames = anatomical_frames(rest, tips)
    lower, upper = default_ranges()
    device = hand.v_template.device
    return JointLimits(frames.float().to(device), lower.float().to(device), upper.float().to(device))


def pose_to_anatomical(pose: torch.Tensor, limits: JointLimits) -> torch.Tensor:
    """Full axis-angle pose (B,16,3) -> (flexion, abduction, twist) angles (B,16,3)."""
    return torch.einsum("jab,Bja->Bjb", limits.frames.to(pose.dtype), pose)


def anatomical_to_pose(angles: torch.Tensor, limits: JointLimits) -> torch.Tensor:
    """(flexion, abduction, twist) angles (B,16,3) -> full axis-angle pose (B,16,3)."""
    return torch.einsum("jab,Bjb->Bja", limits.frames.to(angles.dtype), angles)


def limit_violation(pose: torch.Tensor, limits: JointLimits) -> torch.Tensor:
    """Signed excess beyond the limits, zero inside: (B,16,3) radians (differentiable).

    Args:
        pose: (B,16,3) full axis-angle pose.
    """
    a = pose_to_anatomical(pose, limits)
    lo, hi = limits.lower.to(a.dtype), limits.upper.to(a.dtype)
    return torch.relu(a - hi) - torch.relu(lo - a)


def limit_penalty(pose: torch.Tensor, limits: JointLimits) -> torch.Tensor:
    """Differentiable penalty: sum of squared excesses beyond the limits (rad^2).

    Args:
        pose: (B,16,3) full axis-angle pose.
    Returns:
        (B,) penalty, exactly zero for poses within the limits.
    """
    return limit_violation(pose, limits).pow(2).sum((1, 2))


def clamp_to_limits(pose: torch.Tensor, limits: JointLimits) -> torch.Tensor:
    """Project a full pose (B,16,3) onto the limit box in anatomical coordinates."""
    a = pose_to_anatomical(pose, limits)
    a = torch.maximum(torch.minimum(a, limits.upper.to(a.dtype)), limits.lower.to(a.dtype))
    out = anatomical_to_pose(a, limits)
    return torch.cat([pose[:, :1], out[:, 1:]], dim=1)


def sample_plausible_poses(
    n: int,
    limits: JointLimits,
    generator: torch.Generator | None = None,
    random_root: bool = True,
) -> torch.Tensor:
    """Random plausible hand poses within the limits.

    Each finger gets a curl in [0,1] that mixes a hand-wide grip factor with its own;
    flexion of its three joints follows the curl with jitter (the DIP is coupled to the
    PIP, as tendons do), abduction is uniform over the middle 60% of its range and twist
    is small. The thumb's CMC is uniform over 80% of its box. Everything is clamped to the
    limits.

    Args:
        n: number of poses.
        limits: :class:`JointLimits` of the hand.
        generator: torch generator (determinism).
        random_root: uniformly random global orientation if True, identity otherwise.
    Returns:
        (n,16,3) full axis-angle poses.
    """
    from chord.geometry import matrix_to_axis_angle, random_rotations

    g = generator
    lo, hi = limits.lower.double().cpu(), limits.upper.double().cpu()

    def U(*shape):
        return torch.rand(*shape, generator=g, dtype=torch.float64)

    def N(*shape):
        return torch.randn(*shape, generator=g, dtype=torch.float64)

    angles = torch.zeros(n, 16, 3, dtype=torch.float64)
    grip = U(n, 1)
    for finger, chain in J.FINGER_JOINTS.items():
        curl = (0.6 * grip + 0.4 * U(n, 1)).clamp(0, 1)
        for k, j in enumerate(chain):
            if finger == "thumb" and k == 0:
                angles[:, j] = lo[j] + (hi[j] - lo[j]) * (0.1 + 0.8 * U(n, 3))
                continue
            c = (curl[:, 0] + 0.15 * N(n)).clamp(-0.1, 1.0)
            if k == 2:  # DIP/IP follows the middle joint
                c = (0.7 * ((angles[:, chain[1], 0] / hi[chain[1], 0]).clamp(0, 1)) + 0.1 * N(n)).clamp(-0.1, 1.0)
            angles[:, j, 0] = torch.where(c >= 0, c * hi[j, 0], -c * lo[j, 0])
            mid, half = 0.5 * (lo[j, 1] + hi[j, 1]), 0.5 * (hi[j, 1] - lo[j, 1])
            angles[:, j, 1] = mid + 0.6 * half * (2 * U(n) - 1)
            angles[:, j, 2] = 0.3 * hi[j, 2] * N(n)
    angles[:, 1:] = torch.maximum(torch.minimum(angles[:, 1:], hi[1:]), lo[1:])
    pose = anatomical_to_pose(angles, JointLimits(limits.frames.double().cpu(), lo, hi))
    if random_root:
        pose[:, 0] = matrix_to_axis_angle(random_rotations(n, generator=g, dtype=torch.float64))
    else:
        pose[:, 0] = 0
    return pose.to(limits.frames.dtype).to(limits.frames.device)
