import numpy as np
import pytest
import torch
import trimesh

import chord.objects.sdf as sdf_mod
from chord.objects.sdf import (
    MeshSDF,
    cached_sdf_samples,
    sample_sdf,
    sample_surface_points,
    sdf_cache_key,
    sdf_torch,
)

R = 0.05
HALF = np.array([0.05, 0.03, 0.02])  # box half extents (m)


@pytest.fixture(scope="module")
def sphere():
    return trimesh.creation.icosphere(subdivisions=5, radius=R)


@pytest.fixture(scope="module")
def sphere_sdf(sphere):
    return MeshSDF(sphere)


@pytest.fixture(scope="module")
def box_sdf():
    return MeshSDF(trimesh.creation.box(extents=2 * HALF))


def box_sdf_analytic(p: np.ndarray, b: np.ndarray) -> np.ndarray:
    q = np.abs(p) - b
    return np.linalg.norm(np.maximum(q, 0), axis=1) + np.minimum(q.max(1), 0)


def sphere_tolerance(sphere) -> float:
    # the facetted sphere lies between the inscribed radius of its faces and r
    centroid_r = np.linalg.norm(sphere.triangles_center, axis=1).min()
    return R - centroid_r + 1e-9


def test_sphere_sdf_matches_analytic(sphere, sphere_sdf):
    p = np.random.default_rng(0).uniform(-0.1, 0.1, (3000, 3))
    sdf, grad = sphere_sdf.query(p)
    exact = np.linalg.norm(p, axis=1) - R
    tol = sphere_tolerance(sphere)
    assert tol < 1e-4
    assert np.abs(sdf - exact).max() <= tol
    away = np.abs(exact) > 5 * tol
    assert np.all(np.sign(sdf[away]) == np.sign(exact[away]))
    cos = np.einsum("ij,ij->i", grad[away], p[away] / np.linalg.norm(p[away], axis=1, keepdims=True))
    assert cos.min() > 0.999
    np.testing.assert_allclose(np.linalg.norm(grad, axis=1), 1.0, atol=1e-9)


def test_box_sdf_and_gradient_match_analytic(box_sdf):
    p = np.random.default_rng(1).uniform(-0.08, 0.08, (3000, 3))
    sdf, grad = box_sdf.query(p)
    np.testing.assert_allclose(sdf, box_sdf_analytic(p, HALF), atol=1e-12)
    q = np.abs(p) - HALF
    inside = q.max(1) < 0
    # outside: gradient points from the closest point; inside: along the nearest face's axis
    clamp = np.sign(p) * np.maximum(q, 0)
    out_grad = clamp[~inside] / np.linalg.norm(clamp[~inside], axis=1, keepdims=True)
    np.testing.assert_allclose(grad[~inside], out_grad, atol=1e-9)
    qs = np.sort(q[inside], axis=1)
    clear = qs[:, 2] - qs[:, 1] > 1e-4  # away from the interior medial surfaces
    axis = np.argmax(q[inside], axis=1)
    in_grad = np.zeros((inside.sum(), 3))
    in_grad[np.arange(len(axis)), axis] = np.sign(p[inside][np.arange(len(axis)), axis])
    np.testing.assert_allclose(grad[inside][clear], in_grad[clear], atol=1e-9)


def test_point_on_surface_uses_face_normal(box_sdf):
    sdf, grad = box_sdf.query(np.array([[HALF[0], 0.001, 0.002], [0.01, -HALF[1], 0.0]]))
    np.testing.assert_allclose(sdf, 0.0, atol=1e-12)
    np.testing.assert_allclose(grad, [[1, 0, 0], [0, -1, 0]], atol=1e-12)


def test_open_mesh_signs_away_from_hole(sphere):
    near_pole = np.flatnonzero(sphere.triangles_center[:, 2] > 0.996 * R)
    assert 5 <= len(near_pole) <= 60
    open_sphere = MeshSDF(sphere.vertices, np.delete(sphere.faces, near_pole, axis=0))
    p = np.random.default_rng(2).uniform(-0.1, 0.1, (4000, 3))
    exact = np.linalg.norm(p, axis=1) - R
    keep = (p[:, 2] < 0.5 * R) & (np.abs(exact) > 0.002)
    sdf = open_sphere.signed_distance(p[keep])
    assert np.all(np.sign(sdf) == np.sign(exact[keep]))


def test_bad_input_raises(sphere_sdf):
    with pytest.raises(ValueError, match=r"\(N,3\)"):
        sphere_sdf.query(np.zeros((4, 2)))
    with pytest.raises(ValueError, match="face indices"):
        MeshSDF(np.zeros((3, 3)), np.array([[0, 1, 3]]))
    with pytest.raises(ValueError, match="faces are required"):
        MeshSDF(np.zeros((3, 3)))


def test_sample_sdf_counts_kinds_scales_and_determinism(sphere_sdf):
    s = sample_sdf(sphere_sdf, n_points=20_000, seed=3)
    assert s.points.shape == (20_000, 3) and s.points.dtype == np.float32
    assert s.sdf.dtype == np.float32 and s.kind.dtype == np.uint8
    assert np.bincount(s.kind).tolist() == [9200, 9200, 1600]
    r = np.linalg.norm(sphere_sdf.vertices, axis=1).max()
    # for a locally flat surface the SDF of a point moved by isotropic N(0, sigma^2) noise is N(0, sigma^2)
    for kind, sigma in ((0, np.sqrt(0.0025) * r), (1, np.sqrt(0.00025) * r)):
        rms = np.sqrt(np.mean(s.sdf[s.kind == kind].astype(float) ** 2))
        assert rms == pytest.approx(sigma, rel=0.05)
    uni = s.points[s.kind == 2]
    assert np.abs(uni).max() <= 1.1 * r
    assert np.abs(uni).max() > 1.0 * r  # they fill the cube
    np.testing.assert_allclose(s.sdf, sphere_sdf.signed_distance(s.points), atol=1e-7)
    exact = np.linalg.norm(s.points.astype(float), axis=1) - R
    assert np.abs(s.sdf - exact).max() < 1e-4
    again = sample_sdf(sphere_sdf, n_points=20_000, seed=3)
    for a, b in ((s.points, again.points), (s.sdf, again.sdf), (s.kind, again.kind)):
        np.testing.assert_array_equal(a, b)
    other = sample_sdf(sphere_sdf, n_points=20_000, seed=4)
    assert not np.array_equal(s.points, other.points)


def test_sample_sdf_custom_counts_and_scales(sphere_sdf):
    s = sample_sdf(sphere_sdf, n_points=1000, seed=0, uniform_fraction=0.2, fine_fraction=0.25,
                   sigma_coarse=0.0, sigma_fine=0.0, cube_half=0.2)
    assert np.bincount(s.kind).tolist() == [600, 200, 200]
    assert np.abs(s.sdf[s.kind < 2]).max() < 1e-6  # zero noise: on the surface
    assert np.abs(s.points[s.kind == 2]).max() > 0.11
    with pytest.raises(ValueError, match="n_points"):
        sample_sdf(sphere_sdf, n_points=0)


def test_sdf_torch_gradcheck_and_dtypes(box_sdf):
    rng = np.random.default_rng(5)
    p = rng.uniform(-0.08, 0.08, (200, 3))
    q = np.sort(np.abs(p) - HALF, axis=1)
    p = p[(np.abs(box_sdf_analytic(p, HALF)) > 1e-3) & (q[:, 2] - q[:, 1] > 1e-3)][:12]
    x = torch.tensor(p, dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(lambda t: sdf_torch(box_sdf, t), (x,), eps=1e-6, atol=1e-6)
    x32 = torch.tensor(p.reshape(3, 4, 3), dtype=torch.float32, requires_grad=True)
    d = sdf_torch(box_sdf, x32)
    assert d.shape == (3, 4) and d.dtype == torch.float32
    np.testing.assert_allclose(d.detach().numpy().ravel(), box_sdf_analytic(p, HALF), atol=1e-6)
    (d**2).sum().backward()
    _, g = box_sdf.query(x32.detach().double().reshape(-1, 3).numpy())
    expected = 2 * d.detach().double().reshape(-1, 1).numpy() * g
    np.testing.assert_allclose(x32.grad.reshape(-1, 3).numpy(), expected, atol=1e-6)
    with pytest.raises(ValueError, match=r"\(\.\.\., 3\)"):
        sdf_torch(box_sdf, torch.zeros(4, 2))


def test_cache_hit_miss_and_corrupt_file(sphere, tmp_path, monkeypatch):
    args = dict(n_points=2000, seed=1)
    first = cached_sdf_samples(sphere, tmp_path, **args)
    files = list(tmp_path.glob("sdf_*.npz"))
    assert len(files) == 1 and sdf_cache_key(sphere, **args)[:32] in files[0].name

    def fail(*a, **k):
        raise AssertionError("recomputed despite a cache hit")

    with monkeypatch.context() as m:
        m.setattr(sdf_mod, "sample_sdf", fail)
        hit = cached_sdf_samples(sphere, tmp_path, **args)
    for a, b in ((first.points, hit.points), (first.sdf, hit.sdf), (first.kind, hit.kind)):
        np.testing.assert_array_equal(a, b)

    # defaults filled in: explicit default arguments hit the same file; others miss
    assert sdf_cache_key(sphere, n_points=2000, seed=1, uniform_fraction=0.08) == sdf_cache_key(sphere, **args)
    assert sdf_cache_key(sphere, n_points=2000, seed=2) != sdf_cache_key(sphere, **args)
    cached_sdf_samples(sphere, tmp_path, n_points=2000, seed=2)
    assert len(list(tmp_path.glob("sdf_*.npz"))) == 2

    files[0].write_bytes(b"not a zip file")
    with pytest.warns(RuntimeWarning, match=files[0].name):
        again = cached_sdf_samples(sphere, tmp_path, **args)
    np.testing.assert_array_equal(again.sdf, first.sdf)
    with monkeypatch.context() as m:
        m.setattr(sdf_mod, "sample_sdf", fail)
        cached_sdf_samples(sphere, tmp_path, **args)  # the rewritten file reads back
    with pytest.raises(ValueError, match="bad sample_sdf arguments"):
        cached_sdf_samples(sphere, tmp_path, n_pts=5)


def test_closed_mesh_sign_from_pseudonormals_matches_exact_winding_number():
    import igl

    from chord.objects.categories import sample_instance

    mesh = sample_instance("mug", 1).mesh  # handle and cavity, and a few near-degenerate slivers
    msdf = MeshSDF(mesh)
    assert msdf._pseudo is not None and msdf._pseudo.unsure.any()
    rng = np.random.default_rng(3)
    surface = sample_surface_points(msdf.vertices, msdf.faces, 4000, rng)
    sliver_centres = mesh.triangles_center[msdf._pseudo.unsure]
    p = np.concatenate([surface + rng.normal(0, 0.002, surface.shape),
                        np.repeat(sliver_centres, 20, 0) + rng.normal(0, 0.002, (20 * len(sliver_centres), 3))])
    exact = igl.winding_number(msdf.vertices, msdf.faces, p) > 0.5
    np.testing.assert_array_equal(msdf.inside(p), exact)
    sdf = msdf.signed_distance(p)
    np.testing.assert_array_equal(sdf < 0, exact & (sdf != 0))


def test_open_mesh_takes_the_winding_number(sphere):
    open_faces = np.delete(sphere.faces, [0, 1], axis=0)
    assert MeshSDF(sphere)._pseudo is not None
    assert MeshSDF(sphere.vertices, open_faces)._pseudo is None
    flipped = sphere.faces.copy()
    flipped[0] = flipped[0, ::-1]  # one face against its neighbours: not consistently oriented
    assert MeshSDF(sphere.vertices, flipped)._pseudo is None
