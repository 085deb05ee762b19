import math

import torch

from chord.geometry import (
    axis_angle_to_matrix,
    invert_transform,
    make_transform,
    matrix_to_axis_angle,
    matrix_to_quaternion,
    quaternion_to_matrix,
    random_rotations,
    skew,
    transform_points,
)


def test_axis_angle_matches_matrix_exponential():
    g = torch.Generator().manual_seed(0)
    v = torch.randn(64, 3, generator=g, dtype=torch.float64) * 1.5
    v[0] = 0.0
    v[1] = torch.tensor([1e-9, 0, 0], dtype=torch.float64)
    expected = torch.linalg.matrix_exp(skew(v))
    torch.testing.assert_close(axis_angle_to_matrix(v), expected, atol=1e-12, rtol=0)


def test_axis_angle_round_trip_all_angles():
    g = torch.Generator().manual_seed(1)
    axis = torch.nn.functional.normalize(torch.randn(200, 3, generator=g, dtype=torch.float64), dim=-1)
    angle = torch.linspace(0, math.pi - 1e-6, 200, dtype=torch.float64)[:, None]
    v = axis * angle
    back = matrix_to_axis_angle(axis_angle_to_matrix(v))
    torch.testing.assert_close(back, v, atol=1e-6, rtol=0)


def test_quaternion_round_trip_and_rotation_properties():
    R = random_rotations(100, generator=torch.Generator().manual_seed(2), dtype=torch.float64)
    eye = torch.eye(3, dtype=torch.float64).expand(100, 3, 3)
    torch.testing.assert_close(R @ R.transpose(1, 2), eye, atol=1e-12, rtol=0)
    torch.testing.assert_close(torch.linalg.det(R), torch.ones(100, dtype=torch.float64))
    torch.testing.assert_close(quaternion_to_matrix(matrix_to_quaternion(R)), R, atol=1e-12, rtol=0)
    # rotation by 90 degrees about z maps x to y
    Rz = axis_angle_to_matrix(torch.tensor([0.0, 0.0, math.pi / 2]))
    torch.testing.assert_close(Rz @ torch.tensor([1.0, 0, 0]), torch.tensor([0.0, 1.0, 0]), atol=1e-6, rtol=0)


def test_transform_inverse_and_points():
    R = random_rotations(5, generator=torch.Generator().manual_seed(3), dtype=torch.float64)
    t = torch.randn(5, 3, dtype=torch.float64)
    T = make_transform(R, t)
    torch.testing.assert_close(T @ invert_transform(T), torch.eye(4, dtype=torch.float64).expand(5, 4, 4), atol=1e-12, rtol=0)
    p = torch.randn(5, 7, 3, dtype=torch.float64)
    expected = torch.einsum("bij,bnj->bni", R, p) + t[:, None]
    torch.testing.assert_close(transform_points(T, p), expected)


def test_rotation_from_axes_is_proper_and_keeps_the_y_axis():
    from chord.geometry.rotations import rotation_from_axes

    g = torch.Generator().manual_seed(4)
    y, x = torch.randn(50, 3, generator=g), torch.randn(50, 3, generator=g)
    R = rotation_from_axes(y, x)
    torch.testing.assert_close(R.transpose(-1, -2) @ R, torch.eye(3).expand(50, 3, 3), atol=1e-5, rtol=0)
    torch.testing.assert_close(torch.linalg.det(R), torch.ones(50), atol=1e-5, rtol=0)
    torch.testing.assert_close(R[..., 1], torch.nn.functional.normalize(y, dim=-1), atol=1e-6, rtol=0)
    # x stays in the plane of (y, x): its component orthogonal to y
    assert ((R[..., 0] * x).sum(-1) > 0).all()
    Q = random_rotations(5, g)
    torch.testing.assert_close(rotation_from_axes(Q[..., 1], Q[..., 0]), Q, atol=1e-5, rtol=0)


def test_geodesic_angle():
    from chord.geometry.rotations import geodesic_angle

    R = axis_angle_to_matrix(torch.tensor([[0.0, 0.0, 0.4], [1.2, 0.0, 0.0]]))
    torch.testing.assert_close(geodesic_angle(torch.eye(3).expand(2, 3, 3), R), torch.tensor([0.4, 1.2]), atol=1e-5,
                               rtol=0)
