import numpy as np
import pytest
import torch

from chord.bench.preceding import _centre_errors, _keypoint_errors, procrustes_aligned
from chord.geometry import axis_angle_to_matrix


def _keypoints(seed: int = 0) -> torch.Tensor:
    return torch.from_numpy(np.random.default_rng(seed).normal(scale=0.04, size=(21, 3)))


def test_procrustes_undoes_a_similarity_and_no_more():
    gt = _keypoints()
    R = axis_angle_to_matrix(torch.tensor([[0.3, -1.1, 0.4]], dtype=torch.float64))[0]
    moved = 1.7 * gt @ R.T + torch.tensor([0.1, -0.2, 0.5], dtype=torch.float64)
    torch.testing.assert_close(procrustes_aligned(moved, gt), gt, atol=1e-12, rtol=0)
    errors = _keypoint_errors(moved, gt)
    assert errors["pa_mpjpe_mm"] < 1e-9 and errors["mpjpe_mm"] > 100
    # a reflection is not a rotation: the mirrored hand keeps an error
    mirrored = gt * torch.tensor([-1.0, 1.0, 1.0], dtype=torch.float64)
    assert _keypoint_errors(mirrored, gt)["pa_mpjpe_mm"] > 5


def test_root_relative_error_ignores_a_common_shift_and_counts_the_rest():
    gt = _keypoints(1)
    shifted = gt + torch.tensor([0.05, 0.0, 0.0], dtype=torch.float64)
    e = _keypoint_errors(shifted, gt)
    assert e["mpjpe_mm"] == pytest.approx(50.0) and e["mpjpe_rr_mm"] == pytest.approx(0.0, abs=1e-9)


def test_centre_errors_absolute_and_relative_to_the_wrist():
    wrist, true_wrist = torch.tensor([0.0, 0.0, 0.5]), torch.tensor([0.01, 0.0, 0.5])
    centre, true_centre = torch.tensor([0.05, 0.0, 0.5]), torch.tensor([0.06, 0.02, 0.5])
    e = _centre_errors(centre, wrist, true_centre, true_wrist)
    assert e["transl_err_mm"] == pytest.approx(np.hypot(10, 20), rel=1e-5)
    assert e["transl_rel_wrist_mm"] == pytest.approx(20.0, rel=1e-5)  # the wrist's own 10 mm cancels
