"""Marching cubes of SDF callables."""

from __future__ import annotations

import numpy as np
import pytest

from chord.geometry.marching import evaluate_grid, extract_mesh


def test_sphere_surface_volume_and_orientation():
    r = 0.04
    mesh = extract_mesh(lambda p: np.linalg.norm(p - [0.01, 0, 0], axis=1) - r, [-0.05] * 3, [0.06] * 3, 64)
    assert mesh.is_watertight and mesh.volume > 0  # outward faces
    assert mesh.volume == pytest.approx(4 / 3 * np.pi * r**3, rel=0.01)
    assert np.allclose(mesh.vertices.mean(0), [0.01, 0, 0], atol=5e-4)


def test_grid_values_and_no_surface_error():
    values, spacing = evaluate_grid(lambda p: p[:, 0], [0, 0, 0], [1, 1, 1], 5, batch=7)
    assert spacing == 0.25 and values.shape == (5, 5, 5)
    assert np.allclose(values[:, 0, 0], [0, 0.25, 0.5, 0.75, 1.0])  # x is the first axis
    with pytest.raises(ValueError, match="no 0.0 level set"):
        extract_mesh(lambda p: np.ones(len(p)), [0] * 3, [1] * 3, 8)


def _box_sdf(half: np.ndarray):
    def sdf(p: np.ndarray) -> np.ndarray:  # the exact SDF of an axis-aligned box centred at the origin
        q = np.abs(p) - half
        return np.linalg.norm(np.maximum(q, 0), axis=1) + np.minimum(q.max(1), 0)

    return sdf


def test_a_fitted_grid_resolves_a_blade_that_one_cubic_grid_steps_over():
    from chord.geometry.marching import extract_mesh_fitted

    half = np.array([0.1, 0.015, 0.001])  # 20 cm x 3 cm x 2 mm, like a knife blade, in a 24 cm cube
    with pytest.raises(ValueError, match="no 0.0 level set"):  # 3.8 mm steps: no grid point inside the blade
        extract_mesh(_box_sdf(half), [-0.12] * 3, [0.12] * 3, 64)
    mesh = extract_mesh_fitted(_box_sdf(half), [-0.12] * 3, [0.12] * 3, 64)
    assert mesh.is_watertight and mesh.volume == pytest.approx(8 * np.prod(half), rel=0.05)
    assert np.allclose(mesh.bounds, [-half, half], atol=[3.5e-3, 1.5e-3, 1e-4])
    sphere = extract_mesh_fitted(lambda p: np.linalg.norm(p, axis=1) - 0.04, [-0.05] * 3, [0.05] * 3, 64)
    assert sphere.volume == pytest.approx(4 / 3 * np.pi * 0.04**3, rel=0.01)
    with pytest.raises(ValueError, match="no 0.0 level set"):
        extract_mesh_fitted(lambda p: np.ones(len(p)), [0] * 3, [1] * 3, 8)


def _torus_sdf(R: float, r: float):
    def sdf(p: np.ndarray) -> np.ndarray:
        q = np.stack([np.linalg.norm(p[:, [0, 2]], axis=1) - R, p[:, 1]], 1)
        return np.linalg.norm(q, axis=1) - r

    return sdf


@pytest.mark.parametrize("name,sdf,lo,hi", [
    ("sphere", lambda p: np.linalg.norm(p - [0.01, 0, 0], axis=1) - 0.04, [-0.05] * 3, [0.06] * 3),
    ("torus", _torus_sdf(0.05, 0.012), [-0.07] * 3, [0.07] * 3),
    ("plate", _box_sdf(np.array([0.06, 0.004, 0.05])), [-0.08] * 3, [0.08] * 3),
])
def test_coarse_to_fine_equals_the_dense_grid_mesh(name, sdf, lo, hi):
    from chord.geometry.marching import extract_mesh_coarse_to_fine, mesh_from_grid

    calls = []
    counted = lambda p: calls.append(len(p)) or sdf(p)  # noqa: E731
    out = extract_mesh_coarse_to_fine(counted, lo, hi, coarse=16, levels=2, margin=0.5)
    assert out.cells == 64 and sum(calls) == out.queries
    step = (np.max(hi) - np.min(lo)) / 64
    assert out.step == pytest.approx(step)
    dense_values, _ = evaluate_grid(sdf, lo, np.asarray(lo) + 64 * step, 65)
    dense = mesh_from_grid(dense_values, np.asarray(lo, float), step)
    assert out.mesh is not None and len(out.mesh.vertices) == len(dense.vertices)
    assert np.allclose(np.sort(out.mesh.vertices, axis=0), np.sort(dense.vertices, axis=0), atol=1e-12)
    assert out.mesh.volume == pytest.approx(dense.volume, rel=1e-9)
    assert out.queries < out.dense_queries / 3  # the surface band only


def test_coarse_to_fine_without_a_surface_returns_no_mesh():
    from chord.geometry.marching import extract_mesh_coarse_to_fine, surface_cells

    out = extract_mesh_coarse_to_fine(lambda p: np.ones(len(p)), [0] * 3, [1] * 3, coarse=8, levels=1)
    assert out.mesh is None and out.queries == 9**3  # nothing near a surface: no refinement queries
    values = np.broadcast_to(np.arange(3.0)[:, None, None] - 0.5, (3, 3, 3))  # x - 0.5: crosses the first cells
    assert surface_cells(values, step=1.0, margin=0.0)[:, 0, 0].tolist() == [True, False]
    assert surface_cells(values, step=1.0, margin=0.5)[:, 0, 0].tolist() == [True, True]  # 0.5 <= 0.5 * sqrt(3)


def test_several_objects_extract_as_one_batch_per_level():
    from chord.geometry.marching import extract_mesh_coarse_to_fine, extract_meshes_coarse_to_fine

    sdfs = [lambda p: np.linalg.norm(p, axis=1) - 0.03, _torus_sdf(0.05, 0.012), lambda p: np.ones(len(p))]
    boxes = [([-0.05] * 3, [0.05] * 3), ([-0.07] * 3, [0.07] * 3), ([0] * 3, [1] * 3)]
    calls = []

    def many(points):
        calls.append([len(p) for p in points])
        return [f(p) for f, p in zip(sdfs, points, strict=True)]

    outs = extract_meshes_coarse_to_fine(many, boxes, coarse=16, levels=2)
    assert len(calls) == 3  # one call per level, every object in it
    for out, f, (lo, hi) in zip(outs[:2], sdfs[:2], boxes[:2], strict=True):
        one = extract_mesh_coarse_to_fine(f, lo, hi, coarse=16, levels=2)
        assert out.queries == one.queries and np.allclose(out.mesh.vertices, one.mesh.vertices)
    assert outs[2].mesh is None and outs[2].queries == 17**3
