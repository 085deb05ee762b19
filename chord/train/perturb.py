"""Perturbed ground-truth poses: the inputs G_N and G_S train on (CHORD Appendix A).

The paper trains both deformation networks on ground-truth hand and prior poses with
perturbations (it does not state their size). chord's defaults are of the size of a good
preceding model's errors: the prior turned about a random axis by an angle drawn from
N(0, rotation_deg^2) and moved by N(0, translation_mm^2) per axis; the hand's 16 joint
rotations (root included) offset by N(0, hand_pose_rad^2) per axis-angle component and the hand
moved by N(0, hand_translation_mm^2) per axis.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from chord.config import Config, setting
from chord.geometry.rotations import axis_angle_to_matrix


@dataclass(frozen=True)
class PerturbConfig(Config):
    """Sizes of the pose perturbations (standard deviations; 0 turns one off)."""

    rotation_deg: float = setting(5.0, ge=0)
    """Prior rotation: angle about a uniformly random axis, degrees."""
    translation_mm: float = setting(5.0, ge=0)
    """Prior translation, per axis, mm."""
    hand_pose_rad: float = setting(0.05, ge=0)
    """Hand joint rotations (root included), per axis-angle component, radians."""
    hand_translation_mm: float = setting(5.0, ge=0)
    """Hand translation, per axis, mm."""


def perturb_object(T_cam_obj: np.ndarray, rng: np.random.Generator, config: PerturbConfig) -> np.ndarray:
    """(4,4) -> (4,4) the pose turned about the object's own centre and moved (see the module docstring)."""
    axis = rng.normal(size=3)
    axis /= max(np.linalg.norm(axis), 1e-12)
    angle = np.deg2rad(rng.normal() * config.rotation_deg)
    T = np.array(T_cam_obj, dtype=np.float64)
    T[:3, :3] = axis_angle_to_matrix(torch.from_numpy(axis * angle)).numpy() @ T[:3, :3]
    T[:3, 3] += rng.normal(size=3) * config.translation_mm * 1e-3
    return T


def perturb_hand(pose: np.ndarray, transl: np.ndarray, rng: np.random.Generator,
                 config: PerturbConfig) -> tuple[np.ndarray, np.ndarray]:
    """(16,3) axis-angle pose, (3,) translation -> the perturbed pair."""
    pose = np.asarray(pose, np.float64) + rng.normal(size=(16, 3)) * config.hand_pose_rad
    return pose, np.asarray(transl, np.float64) + rng.normal(size=3) * config.hand_translation_mm * 1e-3
