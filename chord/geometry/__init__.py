"""Rotations, rigid transforms and frames shared by every part of chord."""

from chord.geometry.rotations import (
    axis_angle_to_matrix,
    matrix_to_axis_angle,
    matrix_to_quaternion,
    quaternion_to_axis_angle,
    quaternion_to_matrix,
    random_rotations,
    skew,
)
from chord.geometry.transforms import invert_transform, make_transform, transform_points

__all__ = [
    "axis_angle_to_matrix",
    "invert_transform",
    "make_transform",
    "matrix_to_axis_angle",
    "matrix_to_quaternion",
    "quaternion_to_axis_angle",
    "quaternion_to_matrix",
    "random_rotations",
    "skew",
    "transform_points",
]
