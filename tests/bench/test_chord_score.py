import pytest
import trimesh

from chord.bench.chord import METRICS, score


def test_a_mesh_scores_perfectly_against_itself_and_a_broken_one_is_counted():
    target = trimesh.creation.icosphere(4, 0.04)
    hand = trimesh.creation.box((0.02, 0.02, 0.02))
    hand.apply_translation([0.1, 0, 0])  # away from the object: no contact
    same = score(target, target, hand)
    assert set(same) == set(METRICS)
    assert same["cd_mm2"] < 0.5 and same["f5"] == pytest.approx(1.0) and same["nc"] > 0.999
    assert (same["components"], same["holes"], same["one_piece"]) == (1, 0, 1.0)
    assert same["pd_cm"] == 0 and same["pv_cm3"] == 0
    stray = trimesh.creation.box((0.005, 0.005, 0.005))
    stray.apply_translation([0, 0.06, 0])
    broken = score(trimesh.util.concatenate([target, stray]), target, hand)
    assert (broken["components"], broken["one_piece"]) == (2, 0.0)
    assert broken["cd_mm2"] > same["cd_mm2"]
