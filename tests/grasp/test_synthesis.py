import numpy as np
import pytest
import torch

from chord.grasp.quality import FINGERS
from chord.grasp.synthesis import GraspSettings, HandGeometry, synthesize_grasp
from chord.grasp.templates import TEMPLATES, choose_template
from chord.hand import load_hand_model
from chord.hand.limits import joint_limits, pose_to_anatomical
from chord.objects import category_names, sample_instance


@pytest.fixture(scope="module")
def hand():
    return load_hand_model()


@pytest.fixture(scope="module")
def box_grasp(hand):
    inst = sample_instance("box", 3)
    return inst, synthesize_grasp(hand, inst, seed=3)


def test_grasp_reproduces_its_mesh_and_respects_limits(hand, box_grasp):
    inst, g = box_grasp
    with torch.no_grad():
        out = hand.articulate(g.pose[None], g.shape[None], g.transl[None]).vertices[0].numpy()
    np.testing.assert_allclose(out, g.vertices, atol=1e-5)
    limits = joint_limits(hand)
    angles = pose_to_anatomical(g.pose[None], limits)[0, 1:]
    assert (angles >= limits.lower[1:] - 1e-5).all() and (angles <= limits.upper[1:] + 1e-5).all()


def test_grasp_quality_is_a_real_grasp(box_grasp):
    _, g = box_grasp
    q = g.quality
    assert q.penetration_depth_mm <= 5.0
    assert q.intersection_volume_cm3 <= 2.0
    assert q.n_contact_fingers >= 3
    assert set(q.contact_fingers) <= set(FINGERS)


def test_same_seed_same_grasp(hand):
    inst = sample_instance("knife", 1)
    fast = GraspSettings(approach_iters=10, close_iters=20, settle_iters=3)
    a = synthesize_grasp(hand, inst, seed=5, settings=fast)
    b = synthesize_grasp(hand, inst, seed=5, settings=fast)
    assert torch.equal(a.pose, b.pose) and torch.equal(a.transl, b.transl)


def test_hand_geometry_palm_region(hand):
    geo = HandGeometry(hand)
    # palm centre on the palmar side (-y) of the rest hand, between wrist and knuckles (-x)
    assert geo.palm_centre[1] < 0 and geo.palm_centre[0] < 0
    assert len(geo.palm_ids) > 20
    assert (geo.labels[geo.palm_ids.numpy()] == 0).all()


def test_a_grasp_is_synthesised_for_the_given_hand_shape(hand):
    from chord.grasp.synthesis import FAST_GRASPS

    big = torch.zeros(10)
    big[0] = 2.0  # coefficient 0: overall scale, +2 SD
    geo_big, geo_mean = HandGeometry(hand, big), HandGeometry(hand)
    # the palm centre and the finger capsules follow the hand's size
    assert geo_big.palm_centre.norm() > 1.05 * geo_mean.palm_centre.norm()
    assert (geo_big.bone_radius > geo_mean.bone_radius).all()
    inst = sample_instance("bottle", 4)
    g = synthesize_grasp(hand, inst, seed=2, settings=FAST_GRASPS, shape=big)
    assert torch.equal(g.shape, big)
    with torch.no_grad():
        out = hand.articulate(g.pose[None], g.shape[None], g.transl[None]).vertices[0].numpy()
    np.testing.assert_allclose(out, g.vertices, atol=1e-5)
    # a geometry of another shape is not silently reused
    again = synthesize_grasp(hand, inst, seed=2, settings=FAST_GRASPS, geometry=geo_mean, shape=big)
    assert torch.equal(again.pose, g.pose) and torch.equal(again.shape, big)
    assert g.quality.penetration_depth_mm <= 5.0


@pytest.mark.parametrize("category", category_names())
def test_templates_give_orthonormal_right_handed_rotations(category):
    inst = sample_instance(category, 0)
    rng = np.random.default_rng(0)
    for tpl in TEMPLATES[category](inst, rng):
        R = tpl.rotation()
        np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-9)
        assert np.linalg.det(R) == pytest.approx(1.0)
        # the hand's palm normal (-y in its rest frame) points along the approach
        np.testing.assert_allclose(R @ np.array([0, -1.0, 0]), tpl.approach / np.linalg.norm(tpl.approach), atol=1e-9)
        for finger in tpl.contact_fingers + tuple(tpl.tip_targets):
            assert finger in FINGERS


def test_wrap_puts_the_thumb_side_along_the_axis():
    inst = sample_instance("bottle", 2)
    tpl = choose_template(inst, np.random.default_rng(0), "bottle wrap")
    thumb_side = tpl.rotation() @ np.array([0, 0, 1.0])
    np.testing.assert_allclose(thumb_side, [0, 1, 0], atol=1e-9)


def test_unknown_template_name_lists_the_options():
    inst = sample_instance("mug", 0)
    with pytest.raises(ValueError, match="mug body wrap, mug handle grasp"):
        choose_template(inst, np.random.default_rng(0), "mug lid grasp")


def test_batched_grasps_match_one_by_one(hand):
    """Grasps optimised as one batch (different seeds, templates and hand shapes) come out as each does
    alone: the same template, vertices within a fraction of a millimetre, the same quality figures."""
    from chord.grasp.synthesis import FAST_GRASPS, grasp_sdfs, synthesize_grasps

    inst = sample_instance("trigger_sprayer", 2)  # tip targets and a power grasp's palm: every loss term
    grid, exact = grasp_sdfs(inst, FAST_GRASPS)
    shapes = [torch.zeros(10), torch.linspace(-1.5, 1.5, 10)]
    geos = [HandGeometry(hand, s) for s in shapes]
    seeds = [4, 9]
    batch = synthesize_grasps(hand, inst, seeds, geos, settings=FAST_GRASPS, grid=grid, exact=exact)
    for seed, geo, b in zip(seeds, geos, batch, strict=True):
        one = synthesize_grasp(hand, inst, seed=seed, settings=FAST_GRASPS, geometry=geo, grid=grid, exact=exact)
        assert b.template == one.template and b.seed == seed
        assert np.abs(b.vertices - one.vertices).max() < 2e-4
        torch.testing.assert_close(b.shape, one.shape)
        assert abs(b.quality.penetration_depth_mm - one.quality.penetration_depth_mm) < 0.2
        assert b.quality.contact_fingers == one.quality.contact_fingers
    assert np.abs(batch[0].vertices - batch[1].vertices).max() > 0.005  # two different grasps


def test_batched_grasps_need_one_hand_per_seed(hand):
    from chord.grasp.synthesis import synthesize_grasps

    with pytest.raises(ValueError, match="one hand geometry per seed"):
        synthesize_grasps(hand, sample_instance("box", 0), [1, 2], [HandGeometry(hand)])


def test_a_wraps_thumb_target_opposes_the_curling_fingers():
    """On a mug's body the thumb goes round the other way from the fingers: its target lies on the body's
    surface, on the side the fingers do not curl to."""
    inst = sample_instance("mug", 1)
    tpl = choose_template(inst, np.random.default_rng(0), "mug body wrap")
    axis = inst.anchors["body_axis_top"]
    rel = tpl.tip_targets["thumb"] - tpl.palm_target
    fingers_side = np.cross(tpl.approach, [0, 1.0, 0])  # n x a: where the fingers curl
    assert rel @ fingers_side < -0.03  # well to the other side
    radial = (tpl.tip_targets["thumb"] - axis)[[0, 2]]
    assert np.linalg.norm(radial) == pytest.approx(inst.params["body_radius_max"], rel=1e-6)


def test_box_grasps_clamp_across_the_thinnest_side():
    """A box's side grasp puts the thumb on the wide face opposite the one the fingers wrap to (+z vs -z);
    a box too thick to reach round is taken from above, thumb and middle finger on the two wide faces."""
    from chord.grasp.templates import THICK_BOX_M

    thin = next(sample_instance("box", i) for i in range(20) if sample_instance("box", i).params["size_z"] < 0.06)
    tpl = choose_template(thin, np.random.default_rng(1))
    assert tpl.name == "box side grasp"
    assert tpl.tip_targets["thumb"][2] == pytest.approx(thin.params["size_z"] / 2)
    fingers = tpl.rotation() @ np.array([-1.0, 0, 0])
    np.testing.assert_allclose(fingers, [0, 0, -1], atol=1e-9)
    thick = next(sample_instance("box", i) for i in range(200)
                 if sample_instance("box", i).params["size_z"] >= THICK_BOX_M)
    top = choose_template(thick, np.random.default_rng(1))
    assert top.name == "box top clamp"
    np.testing.assert_allclose(top.approach, [0, -1, 0])
    z = thick.params["size_z"] / 2
    assert top.tip_targets["thumb"][2] == pytest.approx(z) and top.tip_targets["middle"][2] == pytest.approx(-z)


def test_a_thick_box_taken_from_above_is_held_between_thumb_and_fingers(hand):
    thick = next(sample_instance("box", i) for i in range(200) if sample_instance("box", i).params["size_z"] >= 0.09)
    g = synthesize_grasp(hand, thick, seed=1)
    assert g.template == "box top clamp"
    assert g.quality.opposition_deg >= 90 and g.quality.n_contact_fingers >= 3
    assert g.quality.penetration_depth_mm <= 3.0
