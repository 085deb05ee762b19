"""The prior's size, read from the image: a per-axis scale and a shift of the category prior.

Why (measured, docs/chord.md "Surfaces"): on unseen instances of the large set, the category
prior stretched by the best per-axis scale and shifted in its canonical frame is 0.09 of the
unscaled prior's Chamfer distance (mug 47 -> 11 mm², box 344 -> 3): six numbers per object hold
most of what the shape of an instance adds to its category, and the smooth, watertight, one-piece
surface comes with the prior. (Learned from scratch on 2,880 images this head read little more than
one scale per category: docs/chord.md, "Surfaces".)

:class:`PriorScaleHead` sees, at the networks' resolution, the image, the hand's and the prior's
rendered depth and normal maps and the object's (G_N's) maps (15 channels; depths relative to the
prior's centre depth, as G_N's), encodes them by a small strided CNN, pools them globally and
joins the prior's rotation in the camera (9) and the category (one-hot): an MLP gives
``log_scale`` (3) and ``shift`` (3, metres) in the prior's canonical frame, bounded by tanh. Its
last layer starts at zero, so an untrained head returns the prior as it is.
:func:`scaled_canonical` maps a canonical point to the unscaled prior's frame:
``q = (x~ - shift) / exp(log_scale)``; the scaled prior's SDF at ``x~`` is about
``min(scale) * sdf_prior(q)`` (exact on the zero level; a lower bound of the distance elsewhere).
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from chord.models.gn import encode_depth

INPUT_CHANNELS = 15
"""RGB (3), hand depth + normals (4), prior depth + normals (4), object depth + normals (4)."""


class PriorScaleHead(nn.Module):
    """``forward(maps...) -> (log_scale (B,3), shift (B,3) m)``: see the module docstring.

    Args:
        categories: the number of categories (the one-hot's width).
        width: channels of the first convolution (doubled at each of the next three, capped at 8x).
        scale_bound: the largest |log scale| (0.5: scales 0.61-1.65).
        shift_bound: the largest shift per axis (m).
    """

    def __init__(self, categories: int, width: int = 24, scale_bound: float = 0.5, shift_bound: float = 0.05):
        super().__init__()
        chans = [INPUT_CHANNELS, width, 2 * width, 4 * width, 8 * width, 8 * width]
        layers = []
        for a, b in zip(chans[:-1], chans[1:], strict=True):
            layers += [nn.Conv2d(a, b, 3, stride=2, padding=1), nn.GroupNorm(4, b), nn.ReLU(inplace=True)]
        self.encoder = nn.Sequential(*layers)
        self.categories = categories
        self.mlp = nn.Sequential(nn.Linear(2 * chans[-1] + 9 + categories, 128), nn.ReLU(inplace=True),
                                 nn.Linear(128, 6))
        nn.init.zeros_(self.mlp[-1].weight)
        nn.init.zeros_(self.mlp[-1].bias)
        self.scale_bound, self.shift_bound = scale_bound, shift_bound

    def forward(self, image: torch.Tensor, hand_depth: torch.Tensor, hand_normal: torch.Tensor,
                prior_depth: torch.Tensor, prior_normal: torch.Tensor, obj_depth: torch.Tensor,
                obj_normal: torch.Tensor, T_cam_prior: torch.Tensor,
                category_index: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Images (B,3,H,W) in [0,1]; depth maps (B,H,W) m (0 empty); normal maps (B,3,H,W) camera frame;
        T_cam_prior (B,4,4); category_index (B,) long."""
        z_ref = T_cam_prior[:, 2, 3]
        x = torch.cat([image, encode_depth(hand_depth, z_ref), hand_normal, encode_depth(prior_depth, z_ref),
                       prior_normal, encode_depth(obj_depth, z_ref), obj_normal], dim=1)
        h = self.encoder(x)
        pooled = torch.cat([h.mean((2, 3)), h.amax((2, 3))], dim=1)
        onehot = F.one_hot(category_index, self.categories).to(pooled.dtype)
        out = self.mlp(torch.cat([pooled, T_cam_prior[:, :3, :3].reshape(-1, 9), onehot], dim=1))
        return self.scale_bound * torch.tanh(out[:, :3]), self.shift_bound * torch.tanh(out[:, 3:])


def scaled_canonical(points_can: torch.Tensor, log_scale: torch.Tensor, shift: torch.Tensor) -> torch.Tensor:
    """(B,N,3) canonical points of the scaled prior -> (B,N,3) the unscaled prior's points ``(x~ - shift) / scale``;
    ``log_scale``, ``shift``: (B,3)."""
    return (points_can - shift[:, None]) * torch.exp(-log_scale)[:, None]
