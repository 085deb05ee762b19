"""Anthropometric measurements of a hand model's hands."""

from __future__ import annotations

import torch

from chord.hand.joints import OPENPOSE_NAMES

_WRIST, _MIDDLE_TIP = OPENPOSE_NAMES.index("wrist"), OPENPOSE_NAMES.index("middle_tip")


def hand_length(hand, shape: torch.Tensor) -> torch.Tensor:
    """Hand length: wrist joint to middle fingertip of the flat (zero-pose) hand.

    Args:
        hand: a :class:`chord.hand.HandModel`.
        shape: (B,10) shape coefficients.
    Returns:
        (B,) lengths in metres (the open hand's mean shape: 0.185).
    """
    shape = torch.as_tensor(shape, dtype=hand.v_template.dtype)
    with torch.no_grad():
        joints = hand.articulate(torch.zeros(len(shape), 16, 3, dtype=shape.dtype), shape).joints
    return (joints[:, _MIDDLE_TIP] - joints[:, _WRIST]).norm(dim=-1)
