import numpy as np
import pytest
import trimesh

from chord.metrics.surface import mesh_topology, normal_consistency


def test_a_sphere_agrees_with_itself_and_with_a_finer_sphere():
    coarse, fine = trimesh.creation.icosphere(3, 0.05), trimesh.creation.icosphere(5, 0.05)
    assert normal_consistency(fine, fine) > 0.999
    assert normal_consistency(coarse, fine) > 0.99  # facets of a 642-vertex sphere: about 0.997


def test_winding_does_not_matter_and_a_bumpy_surface_scores_lower():
    sphere = trimesh.creation.icosphere(4, 0.05)
    flipped = trimesh.Trimesh(sphere.vertices, sphere.faces[:, ::-1], process=False)
    assert normal_consistency(flipped, sphere) > 0.999  # (without the absolute value: about -1)
    v = sphere.vertices.copy()
    r = np.linalg.norm(v, axis=1, keepdims=True)
    bumpy = trimesh.Trimesh(v / r * (r + 0.004 * np.random.default_rng(0).standard_normal((len(v), 1))), sphere.faces)
    assert normal_consistency(bumpy, sphere) < 0.9


def test_a_plane_against_a_perpendicular_plane_scores_zero():
    a = trimesh.Trimesh([[0, 0, 0], [1, 0, 0], [0, 1, 0]], [[0, 1, 2]])  # normal z
    b = trimesh.Trimesh([[0, 0, 0], [1, 0, 0], [0, 0, 1]], [[0, 1, 2]])  # normal y
    assert normal_consistency(a, b, n=2000) == pytest.approx(0.0, abs=1e-9)


def test_two_disjoint_cubes_are_two_watertight_components():
    a = trimesh.creation.box((0.02, 0.02, 0.02))
    b = a.copy()
    b.apply_translation([0.05, 0, 0])
    topo = mesh_topology(trimesh.util.concatenate([a, b]))
    assert (topo.components, topo.holes, topo.watertight) == (2, 0, True)
    assert not topo.one_watertight_component
    assert mesh_topology(a).one_watertight_component


def test_a_cube_with_two_faces_removed_has_two_holes():
    box = trimesh.creation.box((0.02, 0.02, 0.02))  # 12 triangles, two per side
    up = np.flatnonzero(box.face_normals[:, 2] > 0.9)
    down = np.flatnonzero(box.face_normals[:, 2] < -0.9)
    keep = np.setdiff1d(np.arange(12), np.concatenate([up, down]))
    topo = mesh_topology(trimesh.Trimesh(box.vertices, box.faces[keep]))  # a tube open at both ends
    assert (topo.components, topo.holes, topo.watertight) == (1, 2, False)
    one_side = np.setdiff1d(np.arange(12), up)
    assert mesh_topology(trimesh.Trimesh(box.vertices, box.faces[one_side])).holes == 1


def test_an_empty_mesh_is_no_component():
    assert mesh_topology(trimesh.Trimesh()).components == 0


def test_zero_area_slivers_are_no_component_and_no_hole():
    box = trimesh.creation.box((0.02, 0.02, 0.02))
    v = np.vstack([box.vertices, [[0.05, 0, 0], [0.06, 0, 0], [0.07, 0, 0]]])  # three points on a line
    sliver = trimesh.Trimesh(v, np.vstack([box.faces, [[8, 9, 10]]]), process=False)
    assert mesh_topology(sliver).one_watertight_component
