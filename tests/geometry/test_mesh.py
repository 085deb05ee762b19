import numpy as np
import pytest

from chord.geometry.mesh import boundary_loops, bounding_sphere, close_holes, is_watertight, signed_volume

CUBE_V = np.array([[x, y, z] for x in (0, 1) for y in (0, 1) for z in (0, 1)], dtype=float)
# outward-facing triangles of the unit cube
CUBE_F = np.array(
    [[0, 1, 3], [0, 3, 2], [4, 6, 7], [4, 7, 5], [0, 4, 5], [0, 5, 1],
     [2, 3, 7], [2, 7, 6], [0, 2, 6], [0, 6, 4], [1, 5, 7], [1, 7, 3]]
)


def test_cube_volume_and_watertight():
    assert signed_volume(CUBE_V, CUBE_F) == pytest.approx(1.0)
    assert signed_volume(CUBE_V * 2, CUBE_F[:, ::-1]) == pytest.approx(-8.0)
    assert is_watertight(CUBE_F)
    assert boundary_loops(CUBE_F) == []


def test_close_holes_restores_a_removed_face_pair():
    open_faces = CUBE_F[2:]  # remove the two triangles of the x=0 face
    assert not is_watertight(open_faces)
    loops = boundary_loops(open_faces)
    assert len(loops) == 1 and sorted(loops[0].tolist()) == [0, 1, 2, 3]
    closed = close_holes(open_faces)
    assert len(closed) == 12 and is_watertight(closed)
    assert signed_volume(CUBE_V, closed) == pytest.approx(1.0)


def test_inconsistent_orientation_is_not_watertight():
    bad = CUBE_F.copy()
    bad[0] = bad[0][::-1]
    assert not is_watertight(bad)


def test_bounding_sphere_is_centred_on_the_box_and_reaches_the_farthest_vertex():
    box = np.array([[x, y, z] for x in (0.0, 0.2) for y in (0.1, 0.2) for z in (-0.05, 0.05)])
    points = np.concatenate([box, [[0.1, 0.15, 0.0]] * 5])  # extra points at the centre do not move it
    centre, radius = bounding_sphere(points)
    assert np.allclose(centre, [0.1, 0.15, 0.0])
    assert radius == pytest.approx(np.sqrt(0.1**2 + 0.05**2 + 0.05**2))


def test_small_parts_are_dropped_and_the_rest_kept_as_it_was():
    import trimesh

    from chord.geometry.mesh import drop_small_parts, face_parts

    big = trimesh.creation.icosphere(3, 0.05)
    small = trimesh.creation.icosphere(1, 0.005)
    small.apply_translation([0.2, 0, 0])
    both = trimesh.util.concatenate([small, big])  # the small one first: vertex indices shift when it goes
    assert len(np.unique(face_parts(both.faces))) == 2
    v, f = drop_small_parts(both.vertices, both.faces, 0.05)
    np.testing.assert_allclose(v, big.vertices)
    np.testing.assert_array_equal(f, big.faces)
    v0, f0 = drop_small_parts(both.vertices, both.faces, 0.0)
    assert len(f0) == len(both.faces)
    # the largest part stays even when every part is below the fraction
    v1, f1 = drop_small_parts(both.vertices, both.faces, 1.0)
    assert len(f1) == len(big.faces)
