"""Symmetry declarations: validation, rotation sets, and that each category's declaration holds."""

import functools
import math

import numpy as np
import pytest

from chord.objects.build import SEGMENTS
from chord.objects.categories import CATEGORIES, sample_instance
from chord.objects.sdf import MeshSDF
from chord.objects.symmetry import CUBOID, KINDS, NO_SYMMETRY, REVOLUTION_Y, Symmetry, rotation_about

Y = np.array([0.0, 1.0, 0.0])


@functools.cache
def instance_and_sdf(name: str, seed: int):
    inst = sample_instance(name, seed)
    return inst, MeshSDF(inst.mesh)


def surface_distance(msdf: MeshSDF, points: np.ndarray) -> np.ndarray:
    return np.sqrt(np.maximum(msdf.closest(points)[0], 0.0))


def assert_proper_rotations(Rs: np.ndarray):
    eye = np.broadcast_to(np.eye(3), Rs.shape)
    np.testing.assert_allclose(np.swapaxes(Rs, 1, 2) @ Rs, eye, atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(Rs), 1.0, atol=1e-12)


# --- validation -----------------------------------------------------------------------------------


def test_kinds():
    assert KINDS == ("none", "continuous", "discrete")


@pytest.mark.parametrize("kind", ["", "mirror", "None", "cyclic"])
def test_bad_kind_raises(kind):
    with pytest.raises(ValueError, match="unknown symmetry kind"):
        Symmetry(kind)


def test_discrete_without_rotations_raises():
    with pytest.raises(ValueError, match="rotations"):
        Symmetry("discrete")
    with pytest.raises(ValueError, match="rotations"):
        Symmetry("discrete", rotations=())


# --- rotation sets ----------------------------------------------------------------------------------


def test_rotation_about_known_rotations():
    np.testing.assert_allclose(rotation_about([0, 0, 1], math.pi / 2) @ [1, 0, 0], [0, 1, 0], atol=1e-15)
    np.testing.assert_allclose(rotation_about([0, 2, 0], math.pi / 2) @ [0, 0, 1], [1, 0, 0], atol=1e-15)  # not unit
    np.testing.assert_allclose(rotation_about([1, 1, 1], 2 * math.pi / 3) @ [1, 0, 0], [0, 1, 0], atol=1e-15)
    np.testing.assert_allclose(rotation_about([0.3, -0.2, 0.9], 0.0), np.eye(3), atol=1e-15)


def test_none_rotation_set_is_identity():
    Rs = NO_SYMMETRY.rotation_set()
    assert Rs.shape == (1, 3, 3)
    np.testing.assert_array_equal(Rs[0], np.eye(3))


@pytest.mark.parametrize("n", [1, 7, 36, 64])
def test_continuous_rotation_set(n):
    Rs = REVOLUTION_Y.rotation_set(n)
    assert Rs.shape == (n, 3, 3)
    np.testing.assert_allclose(Rs[0], np.eye(3), atol=1e-15)
    assert_proper_rotations(Rs)
    np.testing.assert_allclose(Rs @ Y, np.broadcast_to(Y, (n, 3)), atol=1e-15)  # the axis stays put
    # equally spaced: R_k = R_1^k, angles 2 pi k / n
    angles = np.arctan2(Rs[:, 0, 2], Rs[:, 0, 0])  # about y, R maps z to (sin a, 0, cos a)
    np.testing.assert_allclose(np.mod(angles, 2 * math.pi), 2 * math.pi * np.arange(n) / n, atol=1e-12)
    if n > 1:
        np.testing.assert_allclose(np.linalg.matrix_power(Rs[1], n - 1), Rs[-1], atol=1e-12)


def test_default_continuous_set_has_36_and_other_axes_work():
    assert REVOLUTION_Y.rotation_set().shape == (36, 3, 3)
    axis = np.array([1.0, 2.0, -2.0]) / 3
    Rs = Symmetry("continuous", axis=tuple(axis)).rotation_set(5)
    assert_proper_rotations(Rs)
    np.testing.assert_allclose(Rs @ axis, np.broadcast_to(axis, (5, 3)), atol=1e-15)
    assert not np.allclose(Rs[1] @ Y, Y)


def test_cuboid_rotation_set_is_the_klein_group():
    Rs = CUBOID.rotation_set()
    assert Rs.shape == (4, 3, 3)
    np.testing.assert_array_equal(Rs[0], np.eye(3))
    assert_proper_rotations(Rs)
    # closed under products (and so under inverses: each element is its own inverse)
    keys = {tuple(np.round(R, 12).ravel()) for R in Rs}
    assert len(keys) == 4
    for A in Rs:
        np.testing.assert_allclose(A @ A, np.eye(3), atol=1e-15)
        for B in Rs:
            assert tuple(np.round(A @ B, 12).ravel()) in keys


# --- the declarations hold (and are not too weak) ----------------------------------------------------


def test_declared_kinds_per_category():
    kinds = {name: cat.symmetry.kind for name, cat in CATEGORIES.items()}
    assert kinds == {
        "mug": "none",
        "bottle": "continuous",
        "box": "discrete",
        "knife": "none",
        "camera": "none",
        "trigger_sprayer": "none",
    }
    np.testing.assert_array_equal(CATEGORIES["bottle"].symmetry.axis, Y)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_bottle_is_symmetric_about_y(seed):
    inst, msdf = instance_and_sdf("bottle", seed)
    v = inst.mesh.vertices
    # a rotated vertex lies on a circle whose inscribed 64-gon is on the surface
    tol = np.hypot(v[:, 0], v[:, 2]).max() * (1 - math.cos(math.pi / SEGMENTS)) + 1e-8  # float32 vertices
    assert tol < 1e-3
    rng = np.random.default_rng(seed)
    for angle in [*rng.uniform(0, 2 * math.pi, 3), math.pi / SEGMENTS]:
        d = surface_distance(msdf, v @ rotation_about(Y, angle).T)
        assert d.max() < tol, (angle, d.max(), tol)
    for R in CATEGORIES["bottle"].symmetry.rotation_set(12):
        assert surface_distance(msdf, v @ R.T).max() < tol
    # control: a quarter turn about x does move it off itself (it is taller than wide)
    d = surface_distance(msdf, v @ rotation_about([1.0, 0, 0], math.pi / 2).T)
    assert d.max() > 0.01


@pytest.mark.parametrize("seed", range(6))
def test_box_is_mapped_onto_itself_by_its_group(seed):
    inst, msdf = instance_and_sdf("box", seed)
    v = inst.mesh.vertices
    Rs = CATEGORIES["box"].symmetry.rotation_set()
    assert len(Rs) == 4
    for R in Rs:
        assert surface_distance(msdf, v @ R.T).max() < 1e-6
    # control: a quarter turn about z is not a symmetry (y is the longest side, x the middle)
    p = inst.params
    d = surface_distance(msdf, v @ rotation_about([0, 0, 1.0], math.pi / 2).T)
    assert d.max() > (p["size_y"] - p["size_x"]) / 2 - 1e-3 > 0.005


@pytest.mark.parametrize("name", ["mug", "knife", "camera", "trigger_sprayer"])
def test_asymmetric_categories_are_not_half_turn_symmetric(name):
    R = rotation_about(Y, math.pi)
    for seed in (0, 1):
        inst, msdf = instance_and_sdf(name, seed)
        assert CATEGORIES[name].symmetry.kind == "none"
        d = surface_distance(msdf, inst.mesh.vertices @ R.T)
        assert d.max() > 0.01, (seed, d.max())
        assert np.mean(d > 0.002) > 0.05  # a substantial part of the surface, not one stray vertex
