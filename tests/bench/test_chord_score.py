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


def test_the_root_aligned_estimate_is_the_hand_model_at_the_shifted_translation():
    import numpy as np
    import torch

    from chord.bench.chord import with_wrist_at
    from chord.hand import load_hand_model
    from chord.recon.pipeline import Estimate, hand_estimate

    hand = load_hand_model()
    g = torch.Generator().manual_seed(0)
    pose, shape = 0.2 * torch.randn(16, 3, generator=g), torch.randn(hand.num_betas, generator=g)
    T = np.eye(4)
    T[:3, 3] = [0.05, -0.02, 0.45]
    est = Estimate("mug", T, **hand_estimate(hand, pose, shape, np.array([0.01, 0.02, 0.4])))
    wrist = np.array([-0.03, 0.04, 0.52])
    moved = with_wrist_at(est, wrist)
    np.testing.assert_allclose(moved.joints_cam[0], wrist, atol=1e-6)
    again = hand_estimate(hand, pose, shape, moved.hand_transl)  # the hand model itself at the new translation
    for key in ("hand_vertices", "hand_transforms", "joints_cam"):
        np.testing.assert_allclose(getattr(moved, key), again[key], atol=2e-6, err_msg=key)
    np.testing.assert_allclose(moved.T_cam_prior[:3, 3] - T[:3, 3], wrist - est.joints_cam[0], atol=1e-6)
    np.testing.assert_array_equal(moved.T_cam_prior[:3, :3], T[:3, :3])


def test_the_report_names_the_protocol_at_its_top(tmp_path):
    import json

    from chord.bench.chord import PRESETS, write_chord_report

    row = {"sample_id": "s0", "split": "test", "category": "mug", "surface": True, "queries": 10, "mpjpe_mm": 0.0,
           **dict.fromkeys(METRICS, 1.0)}
    ref = {"sample_id": "s0", "split": "test", "category": "mug", **dict.fromkeys(METRICS, 2.0)}
    for name, protocol in (("est", "root_aligned"), ("est_camera", "camera")):
        metrics = write_chord_report([row], [ref], tmp_path / name, PRESETS[name], {"data": "d"})
        stored = json.loads((tmp_path / name / "metrics.json").read_text())
        assert list(stored)[0] == "protocol" and stored["protocol"] == protocol == metrics["protocol"]
        assert stored["config"]["pose"] == "est" and stored["model"]["overall"]["nc"]["mean"] == 1.0
