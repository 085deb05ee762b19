from dataclasses import replace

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


def _sample(hand):
    """A dataset-like sample of a posed hand holding a box (camera frame), without an image."""
    import numpy as np
    import torch

    g = torch.Generator().manual_seed(1)
    T = np.eye(4)
    T[:3, 3] = [0.02, 0.01, 0.45]
    joints = hand(0.2 * torch.randn(1, 16, 3, generator=g), torch.zeros(1, hand.num_betas),
                  torch.tensor([[0.0, 0.0, 0.42]])).joints[0]
    return {"category": "box", "T_cam_obj": torch.from_numpy(T).float(), "hand_pose": 0.2 * torch.randn(16, 3, generator=g),
            "hand_shape": torch.zeros(hand.num_betas), "hand_transl": torch.tensor([0.0, 0.0, 0.42]),
            "joints_cam": joints.detach()}


def test_estimate_sources_combine_the_true_hand_with_the_grasp_prior_or_the_truth():
    import numpy as np

    from chord.bench.chord import ChordEvalConfig, estimated_poses
    from chord.hand import load_hand_model
    from chord.models.grasp_pose import GraspPose

    hand = load_hand_model()
    s = _sample(hand)
    offset = np.eye(4)
    offset[:3, 3] = [0.0, 0.05, 0.0]
    grasp = GraspPose({"box": offset}, {"box": 1})
    true = estimated_poses(s, hand, ChordEvalConfig(pose="est", hand_from="true", object_from="true"), None, None, None)
    np.testing.assert_allclose(true.T_cam_prior, s["T_cam_obj"].double().numpy(), atol=1e-6)
    est = estimated_poses(s, hand, ChordEvalConfig(pose="est", hand_from="true", object_from="grasp"), None, None, grasp)
    np.testing.assert_allclose(est.T_cam_prior, est.hand_transforms[0] @ offset, atol=1e-6)  # relative to the wrist
    np.testing.assert_allclose(est.joints_cam, true.joints_cam)


def test_refining_the_prior_pose_from_object_maps_recovers_it():
    from dataclasses import replace

    import numpy as np
    import torch
    import trimesh

    from chord.bench.chord import ChordEvalConfig, estimated_poses
    from chord.geometry import axis_angle_to_matrix
    from chord.hand import load_hand_model
    from chord.recon.objfit import PriorSDFs, refine_prior_pose
    from chord.render.maps import render_surface_maps

    hand = load_hand_model()
    s = _sample(hand)
    box = trimesh.creation.box(extents=[0.08, 0.12, 0.05])
    truth = estimated_poses(s, hand, ChordEvalConfig(pose="est", hand_from="true", object_from="true"), None, None, None)
    K = np.array([[300.0, 0, 64], [0, 300, 64], [0, 0, 1]])

    class MapsOfTheTruth:  # G_N stand-in: the box's true depth map, whatever the prior's pose
        def gn_maps(self, image, K_in, estimate):
            T = truth.T_cam_prior
            return render_surface_maps(box.vertices @ T[:3, :3].T + T[:3, 3], box.faces, K, 128, 128).depth, K

    start = truth.T_cam_prior.copy()
    turn = axis_angle_to_matrix(torch.tensor([[0.1, -0.15, 0.05]], dtype=torch.float64))[0].numpy()  # 10 deg
    start[:3, :3] = turn @ start[:3, :3]
    start[:3, 3] += [0.008, -0.01, 0.006]
    refined = refine_prior_pose(MapsOfTheTruth(), None, None, replace(truth, T_cam_prior=start), PriorSDFs({"box": box}), 2)
    np.testing.assert_allclose(refined.T_cam_prior, truth.T_cam_prior, atol=2e-3)
    assert np.abs(start - truth.T_cam_prior).max() > 0.05


def test_the_landmarks_source_fits_the_detected_hand_and_a_missing_hand_is_refused():
    import numpy as np
    import torch

    from chord.bench.chord import ChordEvalConfig, estimated_poses
    from chord.hand import load_hand_model
    from chord.recon.landmarks import HandLandmarks
    from chord.recon.photo import NoHandError
    from chord.recon.pipeline import ReconConfig

    hand = load_hand_model()
    s = _sample(hand)
    K = np.array([[500.0, 0, 128], [0, 500, 128], [0, 0, 1]])
    s.update(image=torch.zeros(3, 256, 256), K=torch.from_numpy(K).float())
    truth = estimated_poses(s, hand, ChordEvalConfig(pose="est", hand_from="true", object_from="true"), None, None, None)
    joints = truth.joints_cam.astype(np.float64)
    p = joints @ K.T

    class Detector:  # MediaPipe stand-in: the true keypoints' pixels, its world landmarks about the hand's middle
        def __init__(self, hands):
            self.hands = hands

        def detect(self, rgb, pad_retry=0.0):
            assert rgb.shape == (256, 256, 3) and rgb.dtype == np.uint8
            return self.hands

    found = Detector([HandLandmarks(p[:, :2] / p[:, 2:], joints - joints.mean(0), True, 0.9)])
    # its pixels are chord's keypoints already, not MediaPipe's: no move onto chord's definitions
    config = ChordEvalConfig(pose="est", hand_from="landmarks", object_from="true", protocol="camera",
                             recon=replace(ReconConfig(), landmarks_offsets=False))
    est = estimated_poses(s, hand, config, None, None, None, found)
    assert np.linalg.norm(est.joints_cam - joints, axis=1).mean() < 0.005  # metres
    np.testing.assert_allclose(est.T_cam_prior, truth.T_cam_prior)
    with pytest.raises(NoHandError):
        estimated_poses(s, hand, config, None, None, None, Detector([]))
