import json
import math

import numpy as np
import pytest
import trimesh

from chord.grasp.quality import (
    FINGERS,
    PLAUSIBLE_MAX_INTERSECTION_CM3,
    PLAUSIBLE_MAX_PENETRATION_MM,
    PLAUSIBLE_MIN_CONTACT_FINGERS,
    grasp_quality,
    hand_part_labels,
    intersection_volume,
)
from chord.objects.sdf import MeshSDF


def lens_volume(r1: float, r2: float, d: float) -> float:
    """Exact volume of the intersection of two balls of radii r1, r2 with centres d apart."""
    return math.pi * (r1 + r2 - d) ** 2 * (d * d + 2 * d * r2 - 3 * r2 * r2 + 2 * d * r1 + 6 * r1 * r2
                                           - 3 * r1 * r1) / (12 * d)


def box_sdf(p: np.ndarray, half: np.ndarray) -> np.ndarray:
    q = np.abs(p) - half
    return np.linalg.norm(np.maximum(q, 0), axis=1) + np.minimum(q.max(1), 0)


@pytest.fixture(scope="module")
def ball():
    return trimesh.creation.icosphere(subdivisions=4, radius=0.04)


def test_lens_intersection_volume(ball):
    r1, r2, d = 0.03, 0.04, 0.05
    hand = trimesh.creation.icosphere(subdivisions=4, radius=r1)
    hand.apply_translation([d, 0, 0])
    exact = lens_volume(r1, r2, d)
    assert exact * 1e6 == pytest.approx(19.27, abs=0.01)  # cm^3, by hand
    v = intersection_volume(MeshSDF(hand), MeshSDF(ball), voxel=0.001)
    assert v == pytest.approx(exact, rel=0.02)
    labels = np.zeros(len(hand.vertices), np.int64)
    q = grasp_quality(hand.vertices, hand.faces, labels, ball, voxel=0.001)
    assert q.intersection_volume_cm3 == pytest.approx(exact * 1e6, rel=0.02)
    # deepest hand vertex: the ball's point nearest the object centre, depth r2 - (d - r1) = 2 cm
    assert q.penetration_depth_mm == pytest.approx(20.0, abs=0.2)
    # default 2 mm grid: coarser but within a few %
    q2 = grasp_quality(hand.vertices, hand.faces, labels, MeshSDF(ball))
    assert q2.intersection_volume_cm3 == pytest.approx(exact * 1e6, rel=0.04)


def test_penetration_depth_against_box():
    half = np.array([0.05, 0.03, 0.02])
    obj = trimesh.creation.box(extents=2 * half)
    hand = trimesh.creation.icosphere(subdivisions=2, radius=0.01)
    hand.apply_translation([0.01, 0.0, half[2] + 0.01 - 0.003])  # dips 3 mm into the top face
    labels = np.zeros(len(hand.vertices), np.int64)
    q = grasp_quality(hand.vertices, hand.faces, labels, obj, voxel=0.0005)
    expected = max(0.0, -box_sdf(hand.vertices, half).min()) * 1000
    assert 2.5 < expected <= 3.0
    assert q.penetration_depth_mm == pytest.approx(expected, abs=1e-9)
    # a single point set at a known depth: a tiny tetrahedron with one vertex 4 mm below the top
    tet = np.array([[0, 0, half[2] - 0.004], [0.001, 0, half[2] + 0.001], [0, 0.001, half[2] + 0.001],
                    [-0.001, -0.001, half[2] + 0.001]])
    faces = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])
    q = grasp_quality(tet, faces, np.zeros(4, np.int64), obj)
    assert q.penetration_depth_mm == pytest.approx(4.0, abs=1e-9)
    assert q.contact_parts == (0,) and q.palm_contact


def test_contact_parts_and_fingers_from_synthetic_labels(ball):
    hand = trimesh.creation.icosphere(subdivisions=3, radius=0.02)
    hand.apply_translation([0.061, 0.0, 0.0])  # 1 mm gap to the object surface
    v = hand.vertices
    # label by x: the near side (x < 0.044) -> thumb distal, then a band -> index middle, rest -> little proximal
    labels = np.full(len(v), 7, np.int64)
    labels[v[:, 0] < 0.05] = 2
    labels[v[:, 0] < 0.044] = 15
    sdf_exact = np.linalg.norm(v, axis=1) - 0.04
    expected_parts = tuple(sorted(set(labels[sdf_exact <= 0.002].tolist())))
    assert expected_parts == (15,)
    q = grasp_quality(v, hand.faces, labels, ball)
    assert q.contact_parts == expected_parts
    assert q.contact_fingers == ("thumb",) and q.fingertip_contacts == ("thumb",)
    assert q.n_contact_fingers == 1 and not q.palm_contact and not q.plausible
    assert q.penetration_depth_mm == 0.0 and q.intersection_volume_cm3 == 0.0

    # wider threshold reaches the index band too (nearest index vertex at x about 0.044)
    idx = labels == 2
    reach = (np.linalg.norm(v[idx], axis=1) - 0.04).min()
    q = grasp_quality(v, hand.faces, labels, ball, contact_threshold=reach + 5e-4)
    assert q.contact_parts == (2, 15)
    assert q.contact_fingers == ("thumb", "index") and q.fingertip_contacts == ("thumb",)

    # three fingers and palm in contact, no penetration, but all on one patch: the thumb opposes nothing
    labels3 = labels.copy()
    near = np.flatnonzero(sdf_exact <= 0.002)
    labels3[near] = np.resize([0, 3, 6, 13], len(near))
    q = grasp_quality(v, hand.faces, labels3, ball)
    assert q.contact_parts == (0, 3, 6, 13)
    assert q.contact_fingers == ("thumb", "index", "middle")
    assert q.fingertip_contacts == ("index", "middle")
    assert q.palm_contact and q.n_contact_fingers == 3 >= PLAUSIBLE_MIN_CONTACT_FINGERS
    assert q.opposition_deg < 10 and not q.plausible
    # the thumb's contacts moved to the far side of the ball: opposed, plausible
    far_side = v[near] * np.array([-1.0, 1.0, 1.0])  # mirrored through the ball's centre plane x = 0
    v4 = np.concatenate([v, far_side])
    labels4 = np.concatenate([np.where(labels3 == 13, 3, labels3), np.full(len(near), 13)])
    q = grasp_quality(v4, hand.faces, labels4, ball)
    assert q.opposition_deg > 150 and q.plausible
    d = json.loads(json.dumps(q.to_dict()))
    assert d["contact_fingers"] == ["thumb", "index", "middle"] and d["plausible"] is True


def test_no_overlap_gives_zeros(ball):
    hand = trimesh.creation.icosphere(subdivisions=2, radius=0.02)
    hand.apply_translation([0.2, 0, 0])
    q = grasp_quality(hand.vertices, hand.faces, np.zeros(len(hand.vertices), np.int64), ball)
    assert q.penetration_depth_mm == 0.0 and q.intersection_volume_cm3 == 0.0
    assert q.contact_parts == () and q.contact_fingers == () and q.fingertip_contacts == ()
    assert not q.palm_contact and not q.plausible


def test_deep_penetration_is_implausible(ball):
    hand = trimesh.creation.icosphere(subdivisions=3, radius=0.02)
    hand.apply_translation([0.05, 0, 0])
    labels = np.resize(np.arange(16), len(hand.vertices))
    q = grasp_quality(hand.vertices, hand.faces, labels, ball)
    assert q.n_contact_fingers == 5
    assert q.penetration_depth_mm > PLAUSIBLE_MAX_PENETRATION_MM
    assert q.intersection_volume_cm3 > PLAUSIBLE_MAX_INTERSECTION_CM3
    assert not q.plausible


def test_hand_part_labels_and_fingers():
    w = np.zeros((4, 16))
    w[0, 0] = 1
    w[1, [2, 3]] = [0.3, 0.7]
    w[2, [13, 14, 15]] = [0.2, 0.5, 0.3]
    w[3, [7, 9]] = 0.5  # tie -> lower joint
    assert hand_part_labels(w).tolist() == [0, 3, 14, 7]
    assert list(FINGERS) == ["thumb", "index", "middle", "ring", "little"]
    assert sorted(sum(FINGERS.values(), ())) == list(range(1, 16))
    with pytest.raises(ValueError, match=r"\(V,16\)"):
        hand_part_labels(np.zeros((4, 15)))


def test_bad_inputs(ball):
    v = ball.vertices
    with pytest.raises(ValueError, match="part_labels"):
        grasp_quality(v, ball.faces, np.zeros(3, np.int64), ball)
    with pytest.raises(ValueError, match="0..15"):
        grasp_quality(v, ball.faces, np.full(len(v), 16), ball)
    with pytest.raises(ValueError, match="voxel"):
        grasp_quality(v, ball.faces, np.zeros(len(v), np.int64), ball, voxel=0)
