import numpy as np
import pytest
import trimesh

from chord.grasp.physics import SimSettings, convex_parts, simulate_grasp
from chord.grasp.quality import FINGERS, thumb_opposition_deg
from chord.objects.sdf import MeshSDF

BOX = trimesh.creation.box(extents=(0.06, 0.04, 0.06))  # 6 x 4 x 6 cm, centred: bottom face at y = -0.02


def plate(y_top: float) -> np.ndarray:
    """Corner points of a 20 x 1 x 20 cm slab whose top face is at ``y_top``: a 'hand' of one part."""
    g = np.array([[x, y, z] for x in (-0.1, 0.1) for y in (y_top - 0.01, y_top) for z in (-0.1, 0.1)])
    return g


def test_an_unsupported_object_falls_freely():
    s = SimSettings(duration_s=0.5, hand_squeeze=0.0)
    far = plate(-3.0)  # 3 m below: never reached in 0.5 s
    res = simulate_grasp(far, np.zeros(len(far), int), BOX.vertices, BOX.faces, s)
    assert res.displacement_cm == pytest.approx(100 * 0.5 * 9.81 * 0.5**2, rel=0.02)  # 1/2 g t^2 = 122.6 cm
    assert not res.stable and res.rotation_deg < 1.0


def test_an_object_resting_on_the_hand_stays():
    floor = plate(-0.0205)  # 0.5 mm under the box: it lands and stays
    res = simulate_grasp(floor, np.zeros(len(floor), int), BOX.vertices, BOX.faces, SimSettings(hand_squeeze=0.0))
    assert res.stable and res.displacement_cm < 0.2 and res.rotation_deg < 2.0
    assert res.object_parts == 1  # a box is convex: CoACD keeps it whole


def test_convex_parts_of_a_concave_object_are_several_and_cover_it():
    ring = trimesh.creation.annulus(r_min=0.03, r_max=0.04, height=0.05, sections=48)
    parts = convex_parts(ring.vertices, ring.faces)
    assert len(parts) >= 3
    hull_union = [trimesh.convex.convex_hull(p) for p in parts]
    samples = trimesh.sample.sample_surface(ring, 500, seed=0)[0]
    covered = np.zeros(len(samples), bool)
    for h in hull_union:
        covered |= MeshSDF(h).signed_distance(samples) < 0.003
    assert covered.mean() > 0.97
    hole = np.array([[0.0, 0.0, 0.0]])  # the ring's hole is not filled
    assert not any(MeshSDF(h).inside(hole)[0] for h in hull_union)


def test_thumb_opposition_angle():
    obj = MeshSDF(BOX)
    thumb_part, index_part = FINGERS["thumb"][2], FINGERS["index"][2]
    pts = np.array([[0.031, 0.0, 0.0], [0.031, 0.005, 0.0], [-0.031, 0.0, 0.0], [-0.031, 0.0, 0.01]])
    labels = np.array([thumb_part, thumb_part, index_part, index_part])
    contact = np.ones(4, bool)
    assert thumb_opposition_deg(contact, labels, obj, pts) == pytest.approx(180.0)  # opposite faces
    side = np.array([[0.031, 0.0, 0.0], [0.031, 0.005, 0.0], [0.0, 0.0, 0.031], [0.0, 0.01, 0.031]])
    assert thumb_opposition_deg(contact, labels, obj, side) == pytest.approx(90.0)  # adjacent faces
    assert thumb_opposition_deg(np.array([1, 1, 0, 0], bool), labels, obj, pts) == 0.0  # nothing opposes the thumb
