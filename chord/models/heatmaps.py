"""2D keypoint heatmaps: Gaussian targets and their sub-pixel decoding.

Pixel convention (the project's, :mod:`chord.geometry.camera`): heatmap pixel ``(row i, column j)``
covers the continuous coordinates ``[j, j+1) x [i, i+1)`` and its centre is ``(j + 0.5, i + 0.5)``;
a keypoint ``(u, v)`` is in those continuous coordinates. An image of side ``S`` read by a
heatmap of side ``s`` maps ``u_image = u_heatmap * S / s`` (no half-pixel shift), the same rule
as :func:`chord.geometry.camera.scale_intrinsics`.

Decoding: the argmax, then DARK's refinement (Zhang et al., CVPR 2020): the second-order Taylor
expansion of the log-heatmap about the maximum, ``offset = -H^-1 grad`` with the gradient ``grad``
and Hessian ``H`` from central differences of the 3x3 log-values. The log of a Gaussian is a
quadratic, whose central differences are exact, so a noise-free Gaussian is recovered exactly
(to float precision) wherever it sits. At the map's border the 3x3 window is moved inwards by
one pixel (its centre clamped to ``[1, n-2]``): the quadratic through those values is still the
same, so keypoints in the border pixels are recovered exactly too. A local soft-argmax in a
small window was the alternative; it is biased towards the window's centre whenever the window
cuts the Gaussian's tails (always, for a window of a few pixels, and more so at the borders),
so it needs the bias-free window of DARK's fit anyway. Where the 3x3 log-values are not a
peak (a Hessian that is not negative definite, or a fitted vertex more than a pixel from the
argmax: flat or multi-modal predictions) the argmax pixel's centre is kept.
"""

from __future__ import annotations

import torch

LOG_FLOOR = 1e-6
"""Heatmap values are clamped to at least this before the log of DARK's refinement (network outputs
can be zero or negative)."""


def gaussian_targets(points: torch.Tensor, size: tuple[int, int], sigma: float) -> tuple[torch.Tensor, torch.Tensor]:
    """Gaussian heatmaps of keypoints and which keypoints lie on the map.

    Args:
        points: (B,J,2) keypoints ``(u, v)`` in heatmap pixels (continuous, the module's convention).
        size: ``(h, w)`` of the heatmaps. sigma: the Gaussians' standard deviation, heatmap pixels.
    Returns:
        maps (B,J,h,w): ``exp(-|c - p|^2 / (2 sigma^2))`` at each pixel centre ``c`` (unnormalised,
        peak 1 at the keypoint), all zero for a keypoint off the map; visible (B,J) float: 1 where
        ``0 <= u < w`` and ``0 <= v < h`` (finite), else 0.
    Raises:
        ValueError: points not (B,J,2), or sigma not positive.
    """
    if points.ndim != 3 or points.shape[-1] != 2:
        raise ValueError(f"keypoints must be (B,J,2) heatmap pixels, got shape {tuple(points.shape)}")
    if not sigma > 0:
        raise ValueError(f"the heatmap Gaussians' sigma must be positive, got {sigma}")
    h, w = size
    u, v = points[..., 0], points[..., 1]
    visible = torch.isfinite(points).all(-1) & (u >= 0) & (u < w) & (v >= 0) & (v < h)
    u, v = torch.where(visible, u, 0.0), torch.where(visible, v, 0.0)
    xs = torch.arange(w, device=points.device, dtype=points.dtype) + 0.5
    ys = torch.arange(h, device=points.device, dtype=points.dtype) + 0.5
    gx = torch.exp(-((xs - u[..., None]) ** 2) / (2 * sigma**2))  # (B,J,w)
    gy = torch.exp(-((ys - v[..., None]) ** 2) / (2 * sigma**2))  # (B,J,h)
    maps = gy[..., :, None] * gx[..., None, :] * visible[..., None, None]
    return maps, visible.to(points.dtype)


def decode_heatmaps(heatmaps: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Sub-pixel keypoints of heatmaps: the argmax refined by DARK's Taylor step (module docstring).

    Args:
        heatmaps: (B,J,h,w), ``h, w >= 3``; higher is likelier (any scale; not differentiated).
    Returns:
        points (B,J,2): ``(u, v)`` in heatmap pixels (continuous, the module's convention), inside
        ``[0, w] x [0, h]``; confidence (B,J): each map's peak value, at least 0 (a map with no positive
        value is no evidence; fits weight keypoints by it).
    Raises:
        ValueError: not (B,J,h,w), or a side under 3 pixels.
    """
    if heatmaps.ndim != 4 or min(heatmaps.shape[-2:]) < 3:
        raise ValueError(f"heatmaps must be (B,J,h,w) with h, w >= 3, got shape {tuple(heatmaps.shape)}")
    B, J, h, w = heatmaps.shape
    hm = heatmaps.detach()
    flat = hm.reshape(B, J, h * w)
    peak_value, index = flat.max(dim=-1)
    iy, ix = index // w, index % w
    cy, cx = iy.clamp(1, h - 2), ix.clamp(1, w - 2)  # the 3x3 window's centre, inside the map
    d = torch.arange(-1, 2, device=hm.device)
    window = (cy[..., None, None] + d[:, None]) * w + (cx[..., None, None] + d[None, :])  # (B,J,3,3)
    L = torch.log(torch.gather(flat, 2, window.reshape(B, J, 9)).clamp_min(LOG_FLOOR)).reshape(B, J, 3, 3)
    gx, gy = (L[..., 1, 2] - L[..., 1, 0]) / 2, (L[..., 2, 1] - L[..., 0, 1]) / 2
    hxx = L[..., 1, 2] - 2 * L[..., 1, 1] + L[..., 1, 0]
    hyy = L[..., 2, 1] - 2 * L[..., 1, 1] + L[..., 0, 1]
    hxy = (L[..., 2, 2] - L[..., 2, 0] - L[..., 0, 2] + L[..., 0, 0]) / 4
    det = hxx * hyy - hxy**2
    peak = (hxx < 0) & (det > 0)
    safe = torch.where(peak, det, torch.ones_like(det))
    x = cx + (hxy * gy - hyy * gx) / safe  # the vertex c - H^-1 grad, in pixel indices
    y = cy + (hxy * gx - hxx * gy) / safe
    ok = peak & ((x - ix).abs() <= 1) & ((y - iy).abs() <= 1)
    x, y = torch.where(ok, x, ix.to(x.dtype)), torch.where(ok, y, iy.to(y.dtype))
    points = torch.stack([(x + 0.5).clamp(0, w), (y + 0.5).clamp(0, h)], dim=-1)
    return points, peak_value.clamp_min(0.0)
