"""Solid-modelling helpers: analytic volumes, positions and watertightness."""

import math

import numpy as np
import pytest
from manifold3d import Manifold

from chord.objects import build as B
from chord.objects.sdf import MeshSDF

N = B.SEGMENTS


def ngon_area(r: float, n: int = N) -> float:
    """Area of the regular n-gon inscribed in a circle of radius r."""
    return 0.5 * n * r * r * math.sin(2 * math.pi / n)


def test_lathe_rectangle_is_a_cylinder_along_y():
    r, y0, y1 = 0.03, 0.01, 0.05
    mesh = B.to_trimesh(B.lathe(np.array([[0.0, y0], [r, y0], [r, y1], [0.0, y1]])))
    assert mesh.is_watertight and mesh.volume > 0
    np.testing.assert_allclose(mesh.volume, ngon_area(r) * (y1 - y0), rtol=1e-6)
    assert mesh.volume < math.pi * r * r * (y1 - y0) * (1 - 1e-4)  # inscribed polygon, not the circle
    np.testing.assert_allclose(mesh.bounds, [[-r, y0, -r], [r, y1, r]], atol=1e-8)
    radial = np.hypot(mesh.vertices[:, 0], mesh.vertices[:, 2])
    assert np.all(np.isclose(radial, r, atol=1e-8) | np.isclose(radial, 0.0, atol=1e-8))
    rings = mesh.vertices[np.isclose(radial, r, atol=1e-8)]
    assert len(rings) == 2 * N
    np.testing.assert_allclose(np.unique(np.round(rings[:, 1], 7)), [y0, y1], atol=1e-8)  # axis is y


def test_lathe_profile_orientation_and_segments():
    profile = np.array([[0.0, 0.0], [0.02, 0.0], [0.01, 0.03], [0.0, 0.03]])
    cw = B.to_trimesh(B.lathe(profile[::-1], segments=16))
    ccw = B.to_trimesh(B.lathe(profile, segments=16))
    # a frustum from the inscribed 16-gons: h/3 (A1 + A2 + sqrt(A1 A2))
    a1, a2 = ngon_area(0.02, 16), ngon_area(0.01, 16)
    expected = 0.03 / 3 * (a1 + a2 + math.sqrt(a1 * a2))
    for mesh in (cw, ccw):
        assert mesh.is_watertight
        np.testing.assert_allclose(mesh.volume, expected, rtol=1e-6)
        np.testing.assert_allclose(mesh.bounds[:, 1], [0.0, 0.03], atol=1e-8)


def rounded_box_volume_bounds(extents, r):
    a, b, c = np.asarray(extents) - 2 * r
    core = a * b * c + 2 * r * (a * b + b * c + a * c)
    # upper: the true rounded box (quarter cylinders, eighth spheres); lower: the inner box
    # grown by an octahedron of radius r (the hull of each sphere's six poles)
    upper = core + math.pi * r * r * (a + b + c) + 4 / 3 * math.pi * r**3
    lower = core + 2 * r * r * (a + b + c) + 4 / 3 * r**3
    return lower, upper


@pytest.mark.parametrize("segments", [8, 16, 32])
def test_rounded_box_extents_and_volume(segments):
    e, r, c = np.array([0.05, 0.08, 0.03]), 0.006, np.array([0.01, 0.02, -0.03])
    mesh = B.to_trimesh(B.rounded_box(e, r, center=c, segments=segments))
    assert mesh.is_watertight
    np.testing.assert_allclose(mesh.extents, e, atol=1e-8)
    np.testing.assert_allclose(mesh.bounds.mean(0), c, atol=1e-8)
    lower, upper = rounded_box_volume_bounds(e, r)
    assert lower < mesh.volume < upper
    assert mesh.volume < e.prod() - 1e-6  # the edges really are rounded


def test_rounded_box_volume_converges_with_segments():
    e, r = np.array([0.05, 0.08, 0.03]), 0.01
    _, upper = rounded_box_volume_bounds(e, r)
    gaps = [upper - B.to_trimesh(B.rounded_box(e, r, segments=s)).volume for s in (8, 16, 48)]
    assert gaps[0] > gaps[1] > gaps[2] > 0
    assert gaps[2] / upper < 2e-3


def test_rounded_box_tiny_radius_is_a_sharp_box():
    e = np.array([0.04, 0.02, 0.01])
    mesh = B.to_trimesh(B.rounded_box(e, 1e-6, center=(0.0, 0.0, 0.1)))
    np.testing.assert_allclose(mesh.volume, e.prod(), rtol=1e-6)
    np.testing.assert_allclose(mesh.bounds, [-e / 2 + [0, 0, 0.1], e / 2 + [0, 0, 0.1]], atol=1e-8)


def test_rounded_box_radius_is_clamped_to_half_the_smallest_side():
    e = np.array([0.04, 0.03, 0.01])
    mesh = B.to_trimesh(B.rounded_box(e, 0.05))  # radius far too big
    assert mesh.is_watertight
    np.testing.assert_allclose(mesh.extents, e, atol=1e-8)


@pytest.mark.parametrize(
    "start,end",
    [
        ((0.01, -0.02, 0.03), (-0.04, 0.05, 0.0)),
        ((0.0, 0.0, 0.0), (0.05, 0.0, 0.0)),  # along x (the other helper-axis branch)
        ((0.0, 0.0, 0.0), (0.0, 0.0, -0.05)),
    ],
)
def test_cylinder_caps_are_centred_on_the_end_points(start, end):
    a, b = np.array(start), np.array(end)
    length = np.linalg.norm(b - a)
    axis = (b - a) / length
    r0, r1 = 0.01, 0.005
    mesh = B.to_trimesh(B.cylinder(a, b, r0, radius_end=r1))
    assert mesh.is_watertight
    t = (mesh.vertices - a) @ axis
    at_start, at_end = np.abs(t) < 1e-7, np.abs(t - length) < 1e-7
    assert at_start.sum() == N and at_end.sum() == N and np.all(at_start | at_end)
    np.testing.assert_allclose(mesh.vertices[at_start].mean(0), a, atol=1e-8)
    np.testing.assert_allclose(mesh.vertices[at_end].mean(0), b, atol=1e-8)
    radial = np.linalg.norm(mesh.vertices - a - np.outer(t, axis), axis=1)
    np.testing.assert_allclose(radial[at_start], r0, atol=1e-8)
    np.testing.assert_allclose(radial[at_end], r1, atol=1e-8)
    A0, A1 = ngon_area(r0), ngon_area(r1)
    np.testing.assert_allclose(mesh.volume, length / 3 * (A0 + A1 + math.sqrt(A0 * A1)), rtol=1e-6)


def test_cylinder_default_is_straight():
    mesh = B.to_trimesh(B.cylinder((0, 0.01, 0), (0, 0.05, 0), 0.02))
    np.testing.assert_allclose(mesh.volume, ngon_area(0.02) * 0.04, rtol=1e-6)
    np.testing.assert_allclose(mesh.bounds[:, 1], [0.01, 0.05], atol=1e-8)


PATH = np.array([[0.0, 0.0, 0.0], [0.03, 0.01, 0.0], [0.05, 0.04, 0.01], [0.05, 0.07, 0.03]])


@pytest.mark.parametrize("radius", [0.004, np.array([0.002, 0.003, 0.004, 0.005])])
def test_tube_is_watertight_and_runs_through_its_path(radius):
    mesh = B.to_trimesh(B.tube(PATH, radius))
    assert mesh.is_watertight and mesh.volume > 0
    assert len(mesh.split(only_watertight=False)) == 1
    r = np.broadcast_to(radius, (len(PATH),))
    msdf = MeshSDF(mesh)
    sd = msdf.signed_distance(PATH)
    # each path point is inside, about a radius deep (the spheres are 20-segment polyhedra)
    assert np.all(sd < -0.95 * r) and np.all(sd > -r - 1e-8)
    mids = (PATH[1:] + PATH[:-1]) / 2
    assert msdf.inside(mids).all()
    np.testing.assert_allclose(mesh.bounds, [(PATH - r[:, None]).min(0), (PATH + r[:, None]).max(0)], atol=1e-8)
    assert not msdf.inside(np.array([[0.05, 0.0, 0.0], [0.0, 0.07, 0.03]])).any()  # no filling between bends


def test_tube_volume_close_to_capsules():
    a, b, r = np.zeros(3), np.array([0.0, 0.05, 0.0]), 0.004
    mesh = B.to_trimesh(B.tube(np.stack([a, b]), r, segments=48))
    capsule = math.pi * r * r * 0.05 + 4 / 3 * math.pi * r**3
    assert 0.97 * capsule < mesh.volume < capsule


@pytest.mark.parametrize("reverse", [False, True])
def test_extrude_z_thickness_and_centre(reverse):
    tri = np.array([[0.0, 0.0], [0.03, 0.0], [0.02, 0.04]])
    pts = tri[::-1] if reverse else tri
    mesh = B.to_trimesh(B.extrude_z(pts, 0.004, z_center=0.01))
    assert mesh.is_watertight and mesh.volume > 0
    np.testing.assert_allclose(mesh.bounds, [[0.0, 0.0, 0.008], [0.03, 0.04, 0.012]], atol=1e-8)
    np.testing.assert_allclose(mesh.volume, 0.5 * 0.03 * 0.04 * 0.004, rtol=1e-6)
    default = B.to_trimesh(B.extrude_z(pts, 0.002))
    np.testing.assert_allclose(default.bounds[:, 2], [-0.001, 0.001], atol=1e-8)


def test_sphere_and_ellipsoid_placement():
    s = B.to_trimesh(B.sphere((0.01, 0.02, 0.03), 0.005))
    np.testing.assert_allclose(s.bounds, [[0.005, 0.015, 0.025], [0.015, 0.025, 0.035]], atol=1e-8)
    e = B.to_trimesh(B.ellipsoid((0.0, 0.0, 0.1), (0.01, 0.02, 0.005)))
    np.testing.assert_allclose(e.bounds, [[-0.01, -0.02, 0.095], [0.01, 0.02, 0.105]], atol=1e-8)
    assert e.volume < 4 / 3 * math.pi * 0.01 * 0.02 * 0.005


def test_smooth_polyline_passes_through_control_points():
    ctrl = np.array([[0.0, 0.0], [1.0, 2.0], [3.0, 1.0], [4.0, 4.0], [6.0, 3.0]])
    k = 7
    out = B.smooth_polyline(ctrl, k * (len(ctrl) - 1) + 1)  # control point j at sample k*j
    assert out.shape == (k * (len(ctrl) - 1) + 1, 2)
    np.testing.assert_allclose(out[::k], ctrl, atol=1e-12)
    assert not np.allclose(out[1], (ctrl[0] * (k - 1) + ctrl[1]) / k)  # curved, not a polyline
    # Catmull-Rom tangent at an interior control point, from both sides (C1 there):
    # (p[j+1] - p[j-1]) / 2 per unit parameter
    m = 4000
    dense = B.smooth_polyline(ctrl, m * (len(ctrl) - 1) + 1)
    j, tangent = 2 * m, (ctrl[3] - ctrl[1]) / 2
    np.testing.assert_allclose((dense[j] - dense[j - 1]) * m, tangent, atol=5e-3)
    np.testing.assert_allclose((dense[j + 1] - dense[j]) * m, tangent, atol=5e-3)


def test_smooth_polyline_reproduces_a_uniform_straight_line():
    ctrl = np.array([[0.0, 0.0, 0.0], [1.0, 2.0, -1.0], [2.0, 4.0, -2.0]])
    out = B.smooth_polyline(ctrl, 11)
    np.testing.assert_allclose(out, np.linspace(ctrl[0], ctrl[-1], 11), atol=1e-12)


def test_union_and_to_trimesh_give_a_watertight_float64_mesh():
    a = Manifold.cube((0.04, 0.02, 0.02), center=True)
    b = Manifold.cube((0.02, 0.04, 0.02), center=True).translate((0.01, 0.01, 0.0))
    mesh = B.to_trimesh(B.union(a, b, B.sphere((0.025, 0.0, 0.0), 0.01)))
    assert mesh.is_watertight and mesh.is_winding_consistent and mesh.volume > 0
    assert mesh.vertices.dtype == np.float64 and mesh.faces.dtype == np.int64
    assert len(mesh.split(only_watertight=False)) == 1
    two_boxes = B.to_trimesh(B.union(a, b))
    # inclusion-exclusion: 16 + 16 - overlap (x in [0, 0.02], y in [-0.01, 0.01]) = 16 + 16 - 8 (cm^3)
    np.testing.assert_allclose(two_boxes.volume, 24e-6, rtol=1e-6)
    np.testing.assert_allclose(two_boxes.bounds, [[-0.02, -0.01, -0.01], [0.02, 0.03, 0.01]], atol=1e-8)
    np.testing.assert_allclose(B.to_trimesh(a - b).volume, 8e-6, rtol=1e-6)
