"""The 2D hand estimator: keypoint heatmaps with Gaussian targets plus relative depths, from a hand crop.

The network the preceding model's Integral Pose Regression is too slow to train from scratch on a CPU
(docs/models.md): the shared ResNet (:class:`chord.models.backbone.ResNetBackbone`) encodes the
hand-centred crop, and the preceding model's feature-pyramid deconvolution head
(:class:`chord.models.integral.VolumetricHead`, one depth bin) upsamples its stride-32 stage to
``1/heatmap_stride`` of the input (32x32 for a 128^2 crop), where one 1x1 convolution gives

* 21 keypoint heatmaps (OpenPose order, :data:`chord.hand.joints.OPENPOSE_NAMES`), trained by MSE to
  Gaussians of ``sigma`` heatmap pixels at the true keypoints (SimpleBaselines; a dense target at
  every pixel, which a from-scratch network learns far faster than a soft-argmax's single expected
  value) and decoded by argmax plus DARK's sub-pixel step (:mod:`chord.models.heatmaps`);
* 20 location maps (VNect's, Mehta et al. 2017): map ``k`` holds, at every pixel, the depth of
  keypoint ``k`` relative to the wrist divided by ``depth_scale`` metres; it is trained where the
  keypoint's target Gaussian is (L1 weighted by it) and read at the decoded keypoint (bilinear).
  The depths thus come from the same local features as the heatmaps: a dense, local signal too,
  where a regression from pooled features must learn a global mapping first. The wrist's own
  relative depth is 0 by definition and is not predicted.

The keypoints' 3D positions need the wrist's absolute depth, which this network does not estimate:
:func:`lift_root_aligned` places them given the true wrist (the root-aligned protocol) and a fit of
the hand model does it otherwise. Input: a :class:`chord.models.batches.PrecedingBatch` (the crop,
its K; the true ``joints_cam`` for the loss); frames and units: the OpenCV camera frame, metres,
crop pixels in the convention of :mod:`chord.geometry.camera`.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import torch
import torch.nn.functional as F
from torch import nn

from chord.config import Config, ConfigError, from_dict, setting
from chord.hand.fit2d import backproject_keypoints
from chord.hand.joints import OPENPOSE_NAMES
from chord.metrics.pose import mpjpe_mm
from chord.models.backbone import BackboneConfig, ResNetBackbone
from chord.models.batches import PrecedingBatch
from chord.models.heatmaps import decode_heatmaps, gaussian_targets
from chord.models.integral import VolumetricHead

N_KEYPOINTS = len(OPENPOSE_NAMES)
"""21 keypoints, the wrist (index 0) first."""


@dataclass(frozen=True)
class Hand2DConfig(Config):
    """The 2D hand estimator: encoder, heatmap head and loss weights."""

    backbone: BackboneConfig = setting(factory=BackboneConfig)
    """The image encoder (trained from scratch unless backbone.weights names a checkpoint)."""
    input_size: int = setting(128, ge=32, le=1024)
    """Side the crop is resized to before the encoder (a multiple of 32)."""
    crop_expand: float = setting(1.5, ge=0)
    """The input is the input_size^2 crop around the hand's keypoint box, this many times its side
    (chord.data.augment.hand_crop, as the preceding model's); 0: the whole image."""
    heatmap_stride: int = setting(4, choices=(4, 8, 16))
    """Input pixels per heatmap pixel: 4 gives 32x32 heatmaps for a 128^2 input (three x2 upsamplings of
    the stride-32 stage), 8 and 16 fewer upsamplings (coarser, cheaper)."""
    head_channels: int = setting(64, ge=8, le=2048)
    """Channels of the head's upsamplings."""
    pyramid_head: bool = True
    """Add the backbone's finer stages into the head's upsamplings (a feature pyramid; else plain deconvolutions)."""
    sigma: float = setting(1.5, gt=0, le=16)
    """Standard deviation (heatmap pixels) of the target Gaussians: 1.5 is 6 px of a 128^2 crop."""
    depth_scale: float = setting(0.1, gt=0)
    """Metres of one unit of the location maps (the relative depths are predicted divided by it)."""
    w_heatmap: float = setting(1.0, ge=0)
    """Weight of the heatmaps' MSE (normalised so that all-zero heatmaps score about 1)."""
    w_depth: float = setting(1.0, ge=0)
    """Weight of the L1 on the relative depths (units of depth_scale) where the target Gaussians are."""

    def check(self) -> None:
        if self.input_size % 32:
            raise ConfigError("input_size", f"must be a multiple of 32, got {self.input_size}")

    @property
    def heatmap_size(self) -> int:
        """Side of the heatmaps (input_size / heatmap_stride)."""
        return self.input_size // self.heatmap_stride


@dataclass
class Hand2DOutput:
    """What the 2D hand estimator gives (crop pixels, metres).

    Attributes:
        uv: (B,21,2) keypoints in pixels of the input crop (OpenPose order).
        confidence: (B,21) each heatmap's peak value, at least 0 (about 1 where the network is sure).
        rel_depth: (B,21) each keypoint's depth minus the wrist's, m (0 for the wrist).
        heatmaps: (B,21,h,w) the raw heatmaps; depth_maps: (B,20,h,w) the location maps of keypoints 1-20
            (units of ``depth_scale``), for the loss.
    """

    uv: torch.Tensor
    confidence: torch.Tensor
    rel_depth: torch.Tensor
    heatmaps: torch.Tensor
    depth_maps: torch.Tensor


def image_to_heatmap_scale(image_size: tuple[int, int], heatmap_size: tuple[int, int]) -> torch.Tensor:
    """(2,) heatmap pixels per image pixel along (u, v): ``(w / W, h / H)`` for sizes ``(H, W)`` and ``(h, w)``."""
    (H, W), (h, w) = image_size, heatmap_size
    return torch.tensor([w / W, h / H])


def read_maps(maps: torch.Tensor, points: torch.Tensor) -> torch.Tensor:
    """Bilinear values of (B,K,h,w) maps at (B,K,2) heatmap-pixel points, map ``k`` at point ``k``: -> (B,K)."""
    h, w = maps.shape[-2:]
    scale = torch.tensor([2.0 / w, 2.0 / h], device=points.device, dtype=points.dtype)
    grid = (points * scale - 1.0).reshape(-1, 1, 1, 2)  # align_corners=False: pixel centres at +0.5
    B, K = points.shape[:2]
    values = F.grid_sample(maps.reshape(B * K, 1, h, w), grid, mode="bilinear", padding_mode="border",
                           align_corners=False)
    return values.reshape(B, K)


class Hand2DNet(nn.Module):
    """Keypoint heatmaps and relative depths from a hand-centred crop (see the module docstring)."""

    def __init__(self, config: Hand2DConfig = Hand2DConfig()):
        super().__init__()
        self.config = config
        self.backbone = ResNetBackbone(config.backbone)
        layers = {4: 3, 8: 2, 16: 1}[config.heatmap_stride]
        skips = tuple(self.backbone.channels[-2::-1]) if config.pyramid_head else ()
        self.head = VolumetricHead(self.backbone.channels[-1], 2 * N_KEYPOINTS - 1, 1, config.head_channels,
                                   layers=layers, skip_channels=skips)
        with torch.no_grad():  # SimpleBaselines' start: near-zero maps (the all-zero heatmaps' loss, about 1)
            nn.init.normal_(self.head.out.weight, std=1e-3)
            nn.init.zeros_(self.head.out.bias)

    def forward(self, batch: PrecedingBatch) -> Hand2DOutput:
        maps = self.head(self.backbone.encode_image(batch.image, self.config.input_size))[:, :, 0]
        heatmaps, depth_maps = maps[:, :N_KEYPOINTS], maps[:, N_KEYPOINTS:]
        points, confidence = decode_heatmaps(heatmaps)
        rel = read_maps(depth_maps, points[:, 1:]) * self.config.depth_scale
        rel_depth = torch.cat([torch.zeros_like(rel[:, :1]), rel], dim=1)
        scale = image_to_heatmap_scale(tuple(batch.image.shape[-2:]), tuple(heatmaps.shape[-2:])).to(points)
        return Hand2DOutput(points / scale, confidence, rel_depth, heatmaps, depth_maps)


def project_keypoints(joints_cam: torch.Tensor, K: torch.Tensor) -> torch.Tensor:
    """(B,J,3) camera-frame points and (B,3,3) intrinsics -> (B,J,2) pixels (:func:`chord.geometry.camera.project`)."""
    p = joints_cam @ K.transpose(1, 2)
    return p[..., :2] / p[..., 2:]


def lift_root_aligned(uv: torch.Tensor, rel_depth: torch.Tensor, wrist_depth: torch.Tensor,
                      K: torch.Tensor) -> torch.Tensor:
    """Keypoints in the camera frame from their pixels and relative depths, given the wrist's depth.

    ``X_k = (z_wrist + dz_k) K^-1 [u_k, v_k, 1]`` (:func:`chord.hand.fit2d.backproject_keypoints`): the
    root-aligned protocol's lifting (the true wrist depth and K are given); the exact inverse of projecting
    ``X_k`` with K.

    Args:
        uv: (B,J,2) pixels of the image K belongs to. rel_depth: (B,J) depths minus the wrist's, m.
        wrist_depth: (B,) the wrist's depth z, m. K: (B,3,3) intrinsics.
    Returns:
        (B,J,3) camera-frame points, m.
    """
    return backproject_keypoints(K, uv, rel_depth, wrist_depth)


def hand2d_targets(batch: PrecedingBatch, size: tuple[int, int], config: Hand2DConfig
                   ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """The training targets of a batch on ``(h, w)`` heatmaps: Gaussian maps (B,21,h,w), visibility (B,21)
    and the relative depths (B,21) in units of ``config.depth_scale``."""
    joints = batch.require("joints_cam", "the 2D hand estimator's loss")
    scale = image_to_heatmap_scale(tuple(batch.image.shape[-2:]), size).to(joints)
    maps, visible = gaussian_targets(project_keypoints(joints, batch.K) * scale, size, config.sigma)
    return maps, visible, (joints[..., 2] - joints[:, :1, 2]) / config.depth_scale


def hand2d_loss(out: Hand2DOutput, batch: PrecedingBatch, config: Hand2DConfig) -> dict[str, torch.Tensor]:
    """The weighted loss terms (``"total"``, ``"heatmap"``, ``"depth"``) of a batch.

    ``heatmap``: the squared error of the heatmaps to the Gaussian targets summed over pixels, divided by
    the target's own energy ``pi sigma^2`` (all-zero heatmaps score about 1), mean over the keypoints on
    the map. ``depth``: each location map's L1 to its keypoint's relative depth (units of depth_scale),
    weighted by the keypoint's target Gaussian, mean over the keypoints on the map.
    """
    size = tuple(out.heatmaps.shape[-2:])
    target, visible, depth = hand2d_targets(batch, size, config)
    energy = torch.pi * config.sigma**2
    per_map = (out.heatmaps - target).pow(2).sum((-1, -2)) / energy
    heatmap = (per_map * visible).sum() / visible.sum().clamp_min(1.0)
    weights = target[:, 1:]
    l1 = ((out.depth_maps - depth[:, 1:, None, None]).abs() * weights).sum((-1, -2))
    l1 = l1 / weights.sum((-1, -2)).clamp_min(1e-6)
    depth_term = (l1 * visible[:, 1:]).sum() / visible[:, 1:].sum().clamp_min(1.0)
    return {"total": config.w_heatmap * heatmap + config.w_depth * depth_term, "heatmap": heatmap,
            "depth": depth_term}


def hand2d_errors(out: Hand2DOutput, batch: PrecedingBatch) -> dict[str, torch.Tensor]:
    """Per-sample errors of the estimate, (B,) each: ``uv_px``, the mean 2D keypoint error in crop pixels
    (over the keypoints inside the crop), and ``mpjpe_rr_mm``, the root-relative MPJPE (mm, 21 keypoints)
    after :func:`lift_root_aligned` with the true wrist depth and K."""
    joints = batch.require("joints_cam", "the 2D hand estimator's errors")
    with torch.no_grad():
        uv = project_keypoints(joints, batch.K)
        H, W = batch.image.shape[-2:]
        inside = ((uv[..., 0] >= 0) & (uv[..., 0] < W) & (uv[..., 1] >= 0) & (uv[..., 1] < H)).to(uv.dtype)
        err = (out.uv - uv).norm(dim=-1)
        lifted = lift_root_aligned(out.uv, out.rel_depth, joints[:, 0, 2], batch.K)
        rr = mpjpe_mm(lifted - lifted[:, :1], joints - joints[:, :1])
    return {"uv_px": (err * inside).sum(-1) / inside.sum(-1).clamp_min(1.0), "mpjpe_rr_mm": rr}


def load_hand2d(path: str | Path) -> Hand2DNet:
    """The network of a ``chord train hand2d`` checkpoint (or exported weights), in eval mode.

    Raises:
        FileNotFoundError: no such file. ValueError: one line naming the file: unreadable or damaged, not a
        hand2d checkpoint (another network's), or weights that do not fit its config.
    """
    from chord.io.torch_file import require_finite_network
    from chord.io.weights import read_checkpoint

    config, state = read_checkpoint(path, "hand2d", required=("model", "augment", "train"))
    try:
        net = Hand2DNet(from_dict(Hand2DConfig, config["model"]))
    except (ConfigError, TypeError) as e:
        raise ValueError(f"{path}: not a chord hand2d checkpoint ({str(e).splitlines()[0]})") from None
    try:
        net.load_state_dict(state)
    except RuntimeError as e:
        raise ValueError(f"{path}: the weights do not fit the checkpoint's hand2d config "
                         f"({str(e).splitlines()[0]})") from None
    return require_finite_network(net, path).eval()
