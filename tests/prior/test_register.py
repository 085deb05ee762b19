"""The prior's pose on a mesh of another frame: the axis rotations and the fit."""

from __future__ import annotations

import numpy as np
import trimesh

from chord.prior.register import axis_rotations, prior_pose_on_mesh


def _l_shape() -> trimesh.Trimesh:
    """An L of two boxes: no rotation of the 24 other than the identity maps it onto itself."""
    a = trimesh.creation.box(extents=[0.12, 0.03, 0.02])
    b = trimesh.creation.box(extents=[0.03, 0.08, 0.02])
    b.apply_translation([0.045, 0.055, 0.0])
    return trimesh.util.concatenate([a, b])


def test_the_axis_rotations_are_the_24_proper_distinct_ones():
    R = axis_rotations()
    assert R.shape == (24, 3, 3)
    assert np.allclose(R @ R.transpose(0, 2, 1), np.eye(3)) and np.allclose(np.linalg.det(R), 1)
    assert len({r.astype(int).tobytes() for r in R}) == 24


def test_the_prior_pose_is_recovered_on_a_turned_moved_larger_copy():
    prior = _l_shape()
    for k in (0, 5, 13, 22):
        T_true = np.eye(4)
        T_true[:3, :3] = axis_rotations()[k]
        T_true[:3, 3] = [0.3, -0.1, 0.05]
        mesh = prior.copy().apply_scale(1.15).apply_transform(T_true)  # another instance: 15 % larger
        T = prior_pose_on_mesh(prior, mesh)
        assert np.allclose(T[:3, :3], T_true[:3, :3])
        # the prior's box centre lands on the mesh's
        assert np.allclose(T[:3, :3] @ prior.bounds.mean(0) + T[:3, 3], mesh.bounds.mean(0), atol=1e-9)
