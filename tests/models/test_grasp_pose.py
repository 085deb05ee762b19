"""The object pose from the hand: medoid grasp per category, prediction, file round trip."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from chord.io.weights import shipped_weights
from chord.models.grasp_pose import GraspPose, fit_grasp_pose, load_grasp_pose, medoid_pose, rotation_angle


def _pose(rotvec, t) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = Rotation.from_rotvec(rotvec).as_matrix()
    T[:3, 3] = t
    return T


def test_rotation_angle_is_the_relative_angle():
    a, b = Rotation.from_rotvec([0, 0.3, 0]).as_matrix(), Rotation.from_rotvec([0, 0.3 + 0.5, 0]).as_matrix()
    assert rotation_angle(a, b) == pytest.approx(0.5)
    assert rotation_angle(a, a) == pytest.approx(0.0, abs=1e-7)


def test_the_medoid_is_the_grasp_nearest_the_others():
    poses = np.stack([_pose([0, 0, 0], [0.10, 0, 0]), _pose([0, 0, 0.1], [0.11, 0, 0]),
                      _pose([0, 0, 0.05], [0.105, 0, 0]), _pose([3.0, 0, 0], [-0.2, 0, 0])])
    assert medoid_pose(poses) == 2


def test_fit_keeps_the_wrist_frame_pose_and_predict_composes_it():
    T_wrist_obj = _pose([0.2, -0.4, 0.1], [-0.08, -0.07, 0.01])
    cams = [_pose(np.random.default_rng(i).normal(size=3), [0, 0, 0.5]) for i in range(3)]
    grasp = fit_grasp_pose([("mug", T_cam_wrist, T_cam_wrist @ T_wrist_obj) for T_cam_wrist in cams])
    assert grasp.grasps == {"mug": 3} and np.allclose(grasp.T_wrist_obj["mug"], T_wrist_obj)
    T_cam_wrist = _pose([0, 1.0, 0], [0.1, 0.0, 0.4])
    assert np.allclose(grasp.predict(T_cam_wrist, "mug"), T_cam_wrist @ T_wrist_obj)
    with pytest.raises(ValueError, match="no grasp pose for category 'knife'; have mug"):
        grasp.predict(T_cam_wrist, "knife")
    with pytest.raises(ValueError, match="no grasps"):
        fit_grasp_pose([])


def test_a_saved_grasp_pose_loads_back_and_a_wrong_file_is_refused(tmp_path):
    grasp = GraspPose({"box": _pose([0, 0, 1], [0.1, 0, 0]), "mug": _pose([1, 0, 0], [0, 0.1, 0])}, {"box": 4, "mug": 7})
    back = load_grasp_pose(grasp.save(tmp_path / "g.pt"))
    assert back.grasps == grasp.grasps and all(np.allclose(back.T_wrist_obj[c], grasp.T_wrist_obj[c]) for c in grasp.grasps)
    (tmp_path / "bad.pt").write_bytes(b"not a torch file")
    with pytest.raises(ValueError):
        load_grasp_pose(tmp_path / "bad.pt")


def test_the_shipped_grasp_pose_knows_every_category_with_rigid_poses():
    grasp = load_grasp_pose(shipped_weights("grasp-pose"))
    assert sorted(grasp.T_wrist_obj) == sorted(["mug", "bottle", "box", "knife", "camera", "trigger_sprayer"])
    for T in grasp.T_wrist_obj.values():
        assert np.allclose(T[:3, :3] @ T[:3, :3].T, np.eye(3), atol=1e-5) and 0.03 < np.linalg.norm(T[:3, 3]) < 0.3
