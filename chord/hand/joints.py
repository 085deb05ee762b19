"""Joint and keypoint orders of the right hand.

Three orders appear in this project (see docs/conventions.md, "Hands"):

* ``MANO_JOINT_NAMES`` -- the 16 articulated joints in MANO order: wrist; index 1-3;
  middle 1-3; little (pinky) 1-3; ring 1-3; thumb 1-3.
* ``MANO_TIPS_NAMES`` -- "MANO+tips": the 16 MANO joints followed by the five fingertips
  in the order thumb, index, middle, ring, little (the manopth convention).
* ``OPENPOSE_NAMES`` -- the 21 keypoints in OpenPose / OakInk order: wrist; thumb
  CMC, MCP, IP, tip; index MCP, PIP, DIP, tip; middle; ring; little.

``MANO_TIPS_TO_OPENPOSE[i]`` is the MANO+tips index of OpenPose keypoint ``i``, so
``kp_openpose = kp_mano_tips[:, MANO_TIPS_TO_OPENPOSE]``; ``OPENPOSE_TO_MANO_TIPS`` is the
inverse permutation.
"""

from __future__ import annotations

import torch

MANO_JOINT_NAMES: tuple[str, ...] = (
    "wrist",
    "index1", "index2", "index3",
    "middle1", "middle2", "middle3",
    "pinky1", "pinky2", "pinky3",
    "ring1", "ring2", "ring3",
    "thumb1", "thumb2", "thumb3",
)

#: Parent of each MANO joint (-1 for the wrist, the root).
MANO_PARENTS: tuple[int, ...] = (-1, 0, 1, 2, 0, 4, 5, 0, 7, 8, 0, 10, 11, 0, 13, 14)

FINGERTIP_NAMES: tuple[str, ...] = ("thumb_tip", "index_tip", "middle_tip", "ring_tip", "pinky_tip")

MANO_TIPS_NAMES: tuple[str, ...] = MANO_JOINT_NAMES + FINGERTIP_NAMES

OPENPOSE_NAMES: tuple[str, ...] = (
    "wrist",
    "thumb_cmc", "thumb_mcp", "thumb_ip", "thumb_tip",
    "index_mcp", "index_pip", "index_dip", "index_tip",
    "middle_mcp", "middle_pip", "middle_dip", "middle_tip",
    "ring_mcp", "ring_pip", "ring_dip", "ring_tip",
    "pinky_mcp", "pinky_pip", "pinky_dip", "pinky_tip",
)

MANO_TIPS_TO_OPENPOSE: tuple[int, ...] = (
    0, 13, 14, 15, 16, 1, 2, 3, 17, 4, 5, 6, 18, 10, 11, 12, 19, 7, 8, 9, 20,
)
OPENPOSE_TO_MANO_TIPS: tuple[int, ...] = tuple(
    sorted(range(21), key=lambda i: MANO_TIPS_TO_OPENPOSE[i])
)

#: Parent of each OpenPose keypoint (-1 for the wrist): the 20 bones of the skeleton.
OPENPOSE_PARENTS: tuple[int, ...] = (
    -1, 0, 1, 2, 3, 0, 5, 6, 7, 0, 9, 10, 11, 0, 13, 14, 15, 0, 17, 18, 19,
)

#: Finger name -> MANO joint indices, proximal to distal (thumb first, as OpenPose).
FINGER_JOINTS: dict[str, tuple[int, int, int]] = {
    "thumb": (13, 14, 15),
    "index": (1, 2, 3),
    "middle": (4, 5, 6),
    "ring": (10, 11, 12),
    "pinky": (7, 8, 9),
}

#: MANO joint index -> index (into MANO+tips) of the keypoint its bone points to.
MANO_CHILD_KEYPOINT: tuple[int, ...] = (
    4, 2, 3, 17, 5, 6, 18, 8, 9, 20, 11, 12, 19, 14, 15, 16,
)


def mano_tips_to_openpose(keypoints: torch.Tensor) -> torch.Tensor:
    """Reorder keypoints from MANO+tips order to OpenPose order.

    Args:
        keypoints: (..., 21, D) in MANO+tips order.
    Returns:
        (..., 21, D) in OpenPose order.
    """
    return keypoints[..., list(MANO_TIPS_TO_OPENPOSE), :]


def openpose_to_mano_tips(keypoints: torch.Tensor) -> torch.Tensor:
    """Reorder keypoints from OpenPose order to MANO+tips order.

    Args:
        keypoints: (..., 21, D) in OpenPose order.
    Returns:
        (..., 21, D) in MANO+tips order.
    """
    return keypoints[..., list(OPENPOSE_TO_MANO_TIPS), :]
