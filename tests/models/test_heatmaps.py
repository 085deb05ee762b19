"""Gaussian heatmap targets and their sub-pixel decoding (argmax + DARK's Taylor step)."""

from __future__ import annotations

import pytest
import torch

from chord.models.heatmaps import decode_heatmaps, gaussian_targets


@pytest.mark.parametrize("sigma", [1.0, 1.5, 2.5])
def test_target_then_decode_recovers_sub_pixel_keypoints_anywhere_on_the_map_borders_included(sigma):
    g = torch.Generator().manual_seed(0)
    h, w = 24, 32
    inner = torch.rand(1, 200, 2, generator=g) * torch.tensor([w - 2.0, h - 2.0]) + 1.0
    # in the border pixels: within the first and the last pixel of each axis, and the four corners
    edge = torch.rand(1, 8, generator=g) * 0.98 + 0.01
    border = torch.stack([torch.stack([edge[0, :4], inner[0, :4, 1]], -1),  # left column
                          torch.stack([w - edge[0, 4:], inner[0, 4:8, 1]], -1),  # right column
                          torch.stack([inner[0, 8:12, 0], edge[0, :4]], -1),  # top row
                          torch.stack([inner[0, 12:16, 0], h - edge[0, 4:]], -1)]).reshape(1, 16, 2)
    corners = torch.tensor([[[0.2, 0.7], [w - 0.3, 0.1], [0.9, h - 0.6], [w - 0.05, h - 0.95]]])
    points = torch.cat([inner, border, corners], dim=1)
    assert (points != points.floor() + 0.5).all()  # not at pixel centres
    maps, visible = gaussian_targets(points, (h, w), sigma)
    assert maps.shape == (1, 220, h, w) and visible.eq(1).all()
    decoded, confidence = decode_heatmaps(maps)
    err = (decoded - points).norm(dim=-1)
    assert err.max().item() < 0.05  # measured about 1e-6 px
    assert confidence.max().item() <= 1.0 and confidence.min().item() > 0.6  # the peak value, < 1 off pixel centres


def test_pixel_centre_convention_pixel_i_covers_i_to_i_plus_one():
    # a keypoint at a pixel's centre (j + 0.5, i + 0.5) peaks at exactly 1 there, its neighbours symmetric
    maps, _ = gaussian_targets(torch.tensor([[[3.5, 2.5]]]), (6, 8), 1.0)
    m = maps[0, 0]
    assert m[2, 3].item() == 1.0 and m.argmax().item() == 2 * 8 + 3
    assert m[2, 2].item() == pytest.approx(m[2, 4].item()) == pytest.approx(m[1, 3].item())
    # a keypoint on the border between columns 3 and 4 weighs them equally
    maps, _ = gaussian_targets(torch.tensor([[[4.0, 2.5]]]), (6, 8), 1.0)
    assert maps[0, 0, 2, 3].item() == pytest.approx(maps[0, 0, 2, 4].item())
    # a single hot pixel (row 4, column 1) decodes to its centre (1.5, 4.5), not to its corner (1, 4)
    one_hot = torch.zeros(1, 1, 6, 8)
    one_hot[0, 0, 4, 1] = 0.8
    decoded, confidence = decode_heatmaps(one_hot)
    torch.testing.assert_close(decoded[0, 0], torch.tensor([1.5, 4.5]))
    assert confidence.item() == pytest.approx(0.8)


def test_keypoints_off_the_map_get_zero_maps_and_weight_zero():
    points = torch.tensor([[[-0.01, 5.0], [8.0, 3.0], [3.0, 6.0], [float("nan"), 1.0], [7.99, 5.99], [0.0, 0.0]]])
    maps, visible = gaussian_targets(points, (6, 8), 1.0)
    assert visible.tolist() == [[0.0, 0.0, 0.0, 0.0, 1.0, 1.0]]
    assert maps[0, :4].abs().sum().item() == 0.0 and torch.isfinite(maps).all()
    assert maps[0, 4, 5, 7].item() > 0.7 and maps[0, 5, 0, 0].item() > 0.7  # inside (u < w, v < h): kept


def test_refinement_beats_the_argmax_on_a_noisy_gaussian_and_falls_back_on_flat_maps():
    g = torch.Generator().manual_seed(1)
    points = torch.rand(1, 100, 2, generator=g) * 28 + 2
    maps, _ = gaussian_targets(points, (32, 32), 1.5)
    noisy = maps + 0.01 * torch.randn(maps.shape, generator=g)
    decoded, _ = decode_heatmaps(noisy)
    index = noisy.flatten(2).argmax(-1)
    argmax = torch.stack([index % 32 + 0.5, index // 32 + 0.5], -1).float()
    refined_err, argmax_err = (decoded - points).norm(dim=-1), (argmax - points).norm(dim=-1)
    assert refined_err.mean().item() < 0.1 < 0.3 < argmax_err.mean().item()
    # no peak in the 3x3 log-values (a diagonal ridge: the Hessian is not negative definite): the argmax
    # pixel's centre; a map of zeros gives a finite point on the map
    log_values = torch.tensor([[-0.1, -1.0, -10.0], [-1.0, 0.0, -1.0], [-10.0, -1.0, -0.1]])
    ridge = torch.zeros(1, 2, 5, 5)
    ridge[0, 0, 1:4, 2:5] = log_values.exp()
    decoded, _ = decode_heatmaps(ridge)
    torch.testing.assert_close(decoded[0, 0], torch.tensor([3.5, 2.5]))
    assert torch.isfinite(decoded).all() and (decoded[0, 1] >= 0).all() and (decoded[0, 1] <= 5).all()
    _, confidence = decode_heatmaps(-0.5 - torch.rand(1, 1, 5, 5, generator=g))  # no positive value: no evidence
    assert confidence.item() == 0.0

def test_bad_shapes_are_one_line_errors():
    with pytest.raises(ValueError, match=r"keypoints must be \(B,J,2\)"):
        gaussian_targets(torch.zeros(21, 2), (8, 8), 1.0)
    with pytest.raises(ValueError, match="sigma must be positive"):
        gaussian_targets(torch.zeros(1, 21, 2), (8, 8), 0.0)
    with pytest.raises(ValueError, match=r"h, w >= 3"):
        decode_heatmaps(torch.zeros(1, 21, 2, 8))
