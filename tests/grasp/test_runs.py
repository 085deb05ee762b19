import pytest

from chord.grasp.runs import grasp_instances, plausible_rule
from chord.grasp.synthesis import GraspSettings
from chord.hand import load_hand_model

FAST = GraspSettings(approach_iters=5, close_iters=10, settle_iters=2)


def test_one_grasp_per_generated_instance_named_by_its_seed():
    hand = load_hand_model()
    outcomes = list(grasp_instances(hand, "box", 2, seed=3, settings=FAST, simulate=False))
    assert [o.name for o in outcomes] == ["box_00003", "box_00004"]
    assert [o.record["seed"] for o in outcomes] == [3, 4] and all(o.sim is None for o in outcomes)
    assert outcomes[0].instance.params != outcomes[1].instance.params  # two instances
    assert outcomes[0].record["plausible"] == outcomes[0].grasp.quality.plausible
    assert outcomes[0].object_file == "box_00003_object.obj" and outcomes[0].record["hand"] == "box_00003_hand.obj"


def test_no_grasp_asked_is_an_error_and_the_rule_names_the_simulation_only_with_it():
    with pytest.raises(ValueError, match="at least 1"):
        next(grasp_instances(load_hand_model(), "box", 0))
    assert "simulation" in plausible_rule(True) and "simulation" not in plausible_rule(False)
