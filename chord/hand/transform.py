"""Moving MANO-style hand parameters between frames.

The hand layer rotates the whole hand by ``pose[0]`` about the rest wrist joint ``j0``
(which depends on the shape) and then adds ``transl``:

    x_world = R_root (x_rest - j0) + j0 + transl

Re-expressing the hand in a new frame ``x_new = R x_world + t`` keeps the finger pose and
shape and changes only the root rotation and the translation:

    R_root' = R R_root,    transl' = R (j0 + transl) + t - j0

``j0`` is the rest wrist position of the model, or, without the model (e.g. a dataset
loader with no MANO file), the posed wrist keypoint minus ``transl``.
"""

from __future__ import annotations

import torch

from chord.geometry import axis_angle_to_matrix, matrix_to_axis_angle


def transform_hand_params(
    T_new_old: torch.Tensor, root_pose: torch.Tensor, transl: torch.Tensor, wrist_rest: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """Root axis-angle and translation of the same hand in a new frame.

    Args:
        T_new_old: (B,4,4) rigid transforms new-from-old.
        root_pose: (B,3) axis-angle of the hand's root (global) rotation in the old frame.
        transl: (B,3) translation in the old frame, metres.
        wrist_rest: (B,3) rest position of the root joint ``j0`` (model frame, before pose).
    Returns:
        root_pose (B,3) and transl (B,3) in the new frame.
    """
    R, t = T_new_old[:, :3, :3].to(root_pose.dtype), T_new_old[:, :3, 3].to(root_pose.dtype)
    R_root = R @ axis_angle_to_matrix(root_pose)
    new_transl = torch.einsum("bij,bj->bi", R, wrist_rest + transl) + t - wrist_rest
    return matrix_to_axis_angle(R_root), new_transl
