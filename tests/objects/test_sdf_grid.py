"""SdfGrid: trilinear accuracy near a sphere, the outside-the-grid bound, gradients, shapes."""

import numpy as np
import pytest
import torch
import trimesh

from chord.objects.sdf import MeshSDF
from chord.objects.sdf_grid import SdfGrid

R = 0.05
SPACING = 0.003
# off the origin, so that a mix-up of the grid's axes would show
CENTRE = np.array([0.012, -0.007, 0.004])


@pytest.fixture(scope="module")
def sphere():
    mesh = trimesh.creation.icosphere(subdivisions=4, radius=R)
    mesh.apply_translation(CENTRE)
    return mesh


@pytest.fixture(scope="module")
def grid(sphere):
    return SdfGrid.from_mesh(sphere, spacing=SPACING)


def exact(p: np.ndarray) -> np.ndarray:
    return np.linalg.norm(p - CENTRE, axis=-1) - R


def facet_error(mesh) -> float:
    # the facetted sphere lies between its faces' inscribed radius and R
    return R - np.linalg.norm(mesh.triangles_center - CENTRE, axis=1).min()


def near_surface_points(n: int, band: float, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    d = rng.standard_normal((n, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    return CENTRE + d * (R + rng.uniform(-band, band, (n, 1)))


def test_grid_layout(grid, sphere):
    margin = 0.03
    lo = sphere.vertices.min(0) - margin
    np.testing.assert_allclose(grid.origin.numpy(), lo, atol=1e-7)
    assert grid.values.dtype == torch.float32 and grid.spacing == SPACING
    n = np.ceil((sphere.vertices.max(0) + margin - lo) / SPACING).astype(int) + 1
    assert tuple(grid.values.shape) == tuple(n)
    assert np.all(grid.upper.numpy() >= sphere.vertices.max(0) + margin - 1e-6)
    np.testing.assert_allclose(grid.upper.numpy(), grid.origin.numpy() + SPACING * (n - 1), atol=1e-6)


def test_values_at_grid_nodes_are_the_exact_samples(grid, sphere):
    rng = np.random.default_rng(1)
    idx = rng.integers(0, np.array(grid.values.shape), (200, 3))
    pts = grid.origin.double().numpy() + SPACING * idx
    got = grid(torch.from_numpy(pts)).numpy()
    stored = grid.values[idx[:, 0], idx[:, 1], idx[:, 2]].double().numpy()
    np.testing.assert_allclose(got, stored, atol=2e-6)  # x, y, z index the values' dims 0, 1, 2
    np.testing.assert_allclose(stored, MeshSDF(sphere).signed_distance(pts), atol=1e-6)


def test_trilinear_values_near_the_surface(grid, sphere):
    assert facet_error(sphere) < 1e-4
    p = near_surface_points(4000, 0.01)
    got = grid(torch.from_numpy(p).float()).double().numpy()
    err = np.abs(got - exact(p))
    assert err.max() < 2e-4, err.max()
    assert np.median(err) < 1e-4
    # sign right wherever the point is clear of the facetting
    clear = np.abs(exact(p)) > 5e-4
    assert np.all(np.sign(got[clear]) == np.sign(exact(p)[clear]))


def test_far_inside_values(grid):
    p = CENTRE + np.array([[0.02, 0.0, 0.0], [0.0, -0.03, 0.01], [-0.015, 0.01, 0.02]])
    got = grid(torch.from_numpy(p)).numpy()
    # deep inside (but away from the kink at the centre) trilinear interpolation stays close
    np.testing.assert_allclose(got, exact(p), atol=5e-4)
    assert np.all(got < -0.015)


def test_outside_the_grid_is_a_positive_upper_bound(grid):
    lo, hi = grid.origin.double().numpy(), grid.upper.double().numpy()
    rng = np.random.default_rng(2)
    d = rng.standard_normal((500, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    p = CENTRE + d * rng.uniform(0.12, 0.4, (500, 1))
    p = p[np.any((p < lo) | (p > hi), axis=1)]
    assert len(p) > 400
    got = grid(torch.from_numpy(p)).numpy()
    assert np.all(got > 0)
    assert np.all(got >= exact(p) - 2e-4)
    # the bound: value at the clamped point plus the distance to the box
    q = np.clip(p, lo, hi)
    np.testing.assert_allclose(got, exact(q) + np.linalg.norm(p - q, axis=1), atol=2e-4)


def test_outside_the_grid_on_an_axis_through_the_centre_is_exact(grid):
    hi = grid.upper.double().numpy()
    # the clamped point lies on the ray from the centre, so the bound is the true distance
    p = np.array([[hi[0] + 0.1, CENTRE[1], CENTRE[2]], [CENTRE[0], CENTRE[1], hi[2] + 0.25]])
    np.testing.assert_allclose(grid(torch.from_numpy(p)).numpy(), exact(p), atol=2e-4)


def test_gradient_is_radial_near_the_surface(grid):
    p = torch.from_numpy(near_surface_points(1000, 0.01, seed=3)).float().requires_grad_(True)
    grid(p).sum().backward()
    g = p.grad.double().numpy()
    radial = p.detach().double().numpy() - CENTRE
    radial /= np.linalg.norm(radial, axis=1, keepdims=True)
    cos = np.sum(g * radial, axis=1) / np.linalg.norm(g, axis=1)
    assert cos.min() > 0.99, cos.min()
    np.testing.assert_allclose(np.linalg.norm(g, axis=1), 1.0, atol=0.05)  # a distance field


def test_gradient_outside_the_grid_points_away(grid):
    hi = grid.upper
    p = torch.tensor([[hi[0].item() + 0.05, CENTRE[1], CENTRE[2]]], requires_grad=True)
    grid(p).sum().backward()
    np.testing.assert_allclose(p.grad.numpy()[0], [1.0, 0.0, 0.0], atol=0.02)


@pytest.mark.parametrize("shape", [(3,), (7, 3), (2, 5, 3), (2, 1, 4, 3)])
def test_shapes_preserved(grid, shape):
    pts = torch.from_numpy(near_surface_points(int(np.prod(shape[:-1])), 0.01, seed=4).reshape(shape))
    out = grid(pts)
    assert out.shape == shape[:-1]
    assert out.dtype == torch.float64
    flat = grid(pts.reshape(-1, 3).float())
    assert flat.dtype == torch.float32
    np.testing.assert_allclose(out.reshape(-1).numpy(), flat.double().numpy(), atol=1e-6)


def test_from_mesh_accepts_a_mesh_sdf_and_an_asymmetric_box():
    # a box off the origin with unequal sides: planar faces are interpolated exactly
    half = np.array([0.03, 0.015, 0.01])
    box = trimesh.creation.box(extents=2 * half)
    box.apply_translation([0.05, -0.02, 0.01])
    g = SdfGrid.from_mesh(MeshSDF(box), spacing=0.004, margin=0.012)
    assert g.values.shape[0] > g.values.shape[1] > g.values.shape[2]
    rng = np.random.default_rng(5)
    # points outside the face centres, more than a voxel off (so every voxel corner is
    # too, off the edges): the field is the offset along the normal, linear in the voxel
    for axis in range(3):
        for sign in (-1, 1):
            p = np.tile([0.05, -0.02, 0.01], (20, 1)).astype(float)
            others = [a for a in range(3) if a != axis]
            for a in others:
                p[:, a] += rng.uniform(-0.4, 0.4, 20) * half[a]
            off = rng.uniform(0.0041, 0.011, 20)
            p[:, axis] += sign * (half[axis] + off)
            got = g(torch.from_numpy(p)).numpy()
            np.testing.assert_allclose(got, off, atol=1e-5, err_msg=f"axis {axis} sign {sign}")
