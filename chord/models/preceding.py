"""The preceding model (CHORD Sec. 3.1, Appendix A): hand keypoints and the object prior's pose.

One shared ResNet encodes the hand-centred crop; two heads read it:

* hand pose estimation, Integral Pose Regression: a volumetric heatmap per keypoint over
  (image x, image y, depth relative to the wrist); their soft-argmax gives the 21
  keypoints' pixels and relative depths, and the wrist's absolute depth is regressed from
  the pooled feature as ``Z = k exp(delta)`` with ``k = f * root_extent / crop side`` (the
  depth at which ``root_extent`` metres fill the crop; RootNet's normalisation). Lifting
  with the crop's K gives ``joints_cam``;
* category-level object pose (C-OPE): the prior's translation is one more volumetric
  heatmap (AlignSDF's one-channel likelihood volume), the object's canonical origin relative
  to the wrist, lifted the same way; its rotation is FS-Net's decoupled representation, two
  axes regressed from the pooled feature and the category's embedding and turned into
  ``R_cam_obj`` by :func:`chord.geometry.rotations.rotation_from_axes` (``y``, the symmetry
  axis, first). One model serves the six categories; the category is an input.

Its input is a :class:`chord.models.batches.PrecedingBatch` (the crop, its K, the category; for the loss the
true keypoints and object pose; metres, OpenCV camera frame).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import nn

from chord.config import Config, ConfigError, setting
from chord.geometry.rotations import rotation_from_axes
from chord.models.backbone import BackboneConfig, ResNetBackbone
from chord.models.batches import PrecedingBatch
from chord.models.integral import VolumetricHead, heatmap_divergence, integrate
from chord.objects.categories import category_names, get_category

N_JOINTS = 21


@dataclass(frozen=True)
class PrecedingConfig(Config):
    """The preceding model: encoder, heads and loss weights."""

    backbone: BackboneConfig = setting(factory=BackboneConfig)
    """The shared image encoder."""
    input_size: int = setting(128, ge=32, le=1024)
    """Side the crop is resized to before the encoder (a multiple of 32)."""
    head_channels: int = setting(64, ge=8, le=2048)
    """Channels of the volumetric head's deconvolutions."""
    depth_bins: int = setting(32, ge=4, le=1024)
    """Heatmap bins along the depth relative to the wrist."""
    depth_range: float = setting(0.5, gt=0)
    """Metres the depth bins span, centred on the wrist."""
    root_extent: float = setting(0.3, gt=0)
    """Metres whose image fills the crop at the reference depth k of the wrist-depth regression."""
    category_embedding: int = setting(16, ge=1, le=1024)
    """Width of the learned category embedding fed to the rotation head."""
    w_uv: float = setting(10.0, ge=0)
    """Weight of the L1 on the keypoints' and object centre's normalised image coordinates (10: these
    terms are about 0.1 against the rotation term's 3, and localisation must drive the from-scratch encoder)."""
    w_depth: float = setting(10.0, ge=0)
    """Weight of the L1 on their normalised relative depths."""
    w_root: float = setting(1.0, ge=0)
    """Weight of the L1 on the wrist's log-depth."""
    crop_expand: float = setting(1.5, ge=0)
    """The input is the input_size^2 crop around the hand's keypoint box, this many times its side
    (chord.data.augment.hand_crop; CHORD's models take images cropped around the hand); 0: the whole image."""
    pyramid_head: bool = True
    """Add the backbone's stride-16/8/4 stages into the heatmap head's upsamplings (else IPR's plain deconvolutions)."""
    w_heatmap: float = setting(1.0, ge=0)
    """Weight of DSNT's Jensen-Shannon heatmap regulariser (Gaussians of heatmap_sigma bins at the targets)."""
    heatmap_sigma: float = setting(1.0, gt=0)
    """Width (bins) of the regulariser's target Gaussians."""
    heatmap_scale: float = setting(1.0, gt=0)
    """Factor on the heatmap logits before the softmax (an inverse temperature). A soft-argmax over
    depth_bins x 32^2 bins must move logits by about ln(bins) ~ 10 to localise; Adam changes a weight by
    about lr per step, so with 1 (IPR's plain softmax) a from-scratch head needs thousands of steps to
    get there. 8 (the cpu preset) cut a 64-image overfit's keypoint error after 100 steps from 26 to 20 px."""
    heatmap_loss: str = setting("js", choices=("js", "ce"))
    """The heatmap regulariser's divergence: 'js' (DSNT's Jensen-Shannon) or 'ce' (cross-entropy, whose
    gradient does not vanish on the near-uniform heatmaps of a network trained from scratch; measured no faster
    than js on comic6, docs/models.md)."""
    w_rotation: float = setting(1.0, ge=0)
    """Weight of the symmetry-aware L1 on the object's rotation axes."""

    def check(self) -> None:
        if self.input_size % 32:
            raise ConfigError("input_size", f"must be a multiple of 32, got {self.input_size}")


@dataclass
class PrecedingOutput:
    """What the preceding model estimates (camera frame, metres).

    Attributes:
        uvz: (B,22,3) normalised heatmap coordinates: 21 keypoints then the object centre.
        log_root_depth: (B,) log of the wrist's depth (m).
        joints_cam: (B,21,3) keypoints (OpenPose order). obj_centre_cam: (B,3) the prior's
            translation ``t_cam_obj``. axes: (B,2,3) raw (y, x) rotation axes. R_cam_obj: (B,3,3).
    """

    uvz: torch.Tensor
    log_root_depth: torch.Tensor
    joints_cam: torch.Tensor
    obj_centre_cam: torch.Tensor
    axes: torch.Tensor
    R_cam_obj: torch.Tensor
    p_xy: torch.Tensor | None = None
    """(B,22,H,W) the image-plane marginals of the heatmaps' softmax (for the heatmap loss)."""
    p_z: torch.Tensor | None = None
    """(B,22,D) their depth marginals."""


def reference_depth(K: torch.Tensor, size: tuple[int, int], extent: float) -> torch.Tensor:
    """(B,) depth at which ``extent`` metres span the crop: ``sqrt(fx fy) * extent / sqrt(W H)``."""
    H, W = size
    return torch.sqrt(K[:, 0, 0] * K[:, 1, 1]) * extent / (H * W) ** 0.5


def lift(uvz: torch.Tensor, root_depth: torch.Tensor, K: torch.Tensor, size: tuple[int, int],
         depth_range: float) -> torch.Tensor:
    """Normalised (x, y, relative z) -> camera-frame points: (B,P,3), (B,), (B,3,3) -> (B,P,3) m."""
    H, W = size
    u, v = uvz[..., 0] * W, uvz[..., 1] * H
    z = root_depth[:, None] + (uvz[..., 2] - 0.5) * depth_range
    fx, fy, cx, cy = K[:, 0, 0, None], K[:, 1, 1, None], K[:, 0, 2, None], K[:, 1, 2, None]
    return torch.stack([(u - cx) * z / fx, (v - cy) * z / fy, z], dim=-1)


def normalise(points_cam: torch.Tensor, root_depth: torch.Tensor, K: torch.Tensor, size: tuple[int, int],
              depth_range: float) -> torch.Tensor:
    """The inverse of :func:`lift`: (B,P,3) camera points -> (B,P,3) normalised coordinates."""
    H, W = size
    z = points_cam[..., 2]
    u = K[:, 0, 0, None] * points_cam[..., 0] / z + K[:, 0, 2, None]
    v = K[:, 1, 1, None] * points_cam[..., 1] / z + K[:, 1, 2, None]
    return torch.stack([u / W, v / H, (z - root_depth[:, None]) / depth_range + 0.5], dim=-1)


class PrecedingModel(nn.Module):
    """Hand keypoints and object prior pose from a hand-centred crop (see the module docstring)."""

    def __init__(self, config: PrecedingConfig = PrecedingConfig()):
        super().__init__()
        self.config = config
        self.backbone = ResNetBackbone(config.backbone)
        c5 = self.backbone.channels[-1]
        skips = tuple(self.backbone.channels[-2::-1]) if config.pyramid_head else ()
        self.volumes = VolumetricHead(c5, N_JOINTS + 1, config.depth_bins, config.head_channels, skip_channels=skips)
        self.root = nn.Sequential(nn.Linear(c5, 128), nn.ReLU(inplace=True), nn.Linear(128, 1))
        self.categories = nn.Embedding(len(category_names()), config.category_embedding)
        self.rotation = nn.Sequential(nn.Linear(c5 + config.category_embedding, 256), nn.ReLU(inplace=True),
                                      nn.Linear(256, 6))
        with torch.no_grad():  # start at the reference depth and the identity rotation
            self.root[-1].weight.mul_(0.01)
            self.root[-1].bias.zero_()
            self.rotation[-1].bias.copy_(torch.tensor([0.0, 1.0, 0.0, 1.0, 0.0, 0.0]))

    def forward(self, batch: PrecedingBatch) -> PrecedingOutput:
        image, K = batch.image, batch.K
        size = tuple(image.shape[-2:])
        stages = self.backbone.encode_image(image, self.config.input_size)
        c5 = stages[-1]
        uvz, p_xy, p_z = integrate(self.volumes(stages) * self.config.heatmap_scale)
        pooled = c5.mean(dim=(2, 3))
        log_root = torch.log(reference_depth(K, size, self.config.root_extent)) + self.root(pooled).squeeze(-1)
        points = lift(uvz, log_root.exp(), K, size, self.config.depth_range)
        axes = self.rotation(torch.cat([pooled, self.categories(batch.category_index)], dim=-1)).view(-1, 2, 3)
        return PrecedingOutput(uvz, log_root, points[:, :N_JOINTS], points[:, N_JOINTS],
                               axes, rotation_from_axes(axes[:, 0], axes[:, 1]), p_xy, p_z)


@functools.cache
def symmetry_tables(dtype=torch.float32) -> tuple[torch.Tensor, torch.Tensor]:
    """Per category (chord's order): (C,4,3,3) its rotation group padded with the identity, and
    (C,) whether the x axis counts (False for continuous symmetry about y)."""
    groups, use_x = [], []
    for name in category_names():
        sym = get_category(name).symmetry
        rots = torch.as_tensor(sym.rotation_set() if sym.kind == "discrete" else sym.rotation_set()[:1], dtype=dtype)
        groups.append(torch.cat([rots, torch.eye(3, dtype=dtype).expand(4 - len(rots), 3, 3)]))
        use_x.append(sym.kind != "continuous")
    return torch.stack(groups), torch.tensor(use_x)


def rotation_loss(axes: torch.Tensor, R_gt: torch.Tensor, category_index: torch.Tensor) -> torch.Tensor:
    """FS-Net's axis loss, the minimum over the category's symmetries: (B,2,3), (B,3,3), (B,) -> (B,).

    L1 between the predicted unit (y, x) axes and the true ones of ``R_gt @ S`` for each group
    rotation ``S``; the x term is dropped for continuously symmetric categories.
    """
    groups, use_x = symmetry_tables(axes.dtype)
    groups, use_x = groups.to(axes.device)[category_index], use_x.to(axes.device)[category_index]
    targets = R_gt[:, None] @ groups  # (B,4,3,3); columns: the object's axes
    y, x = F.normalize(axes[:, 0], dim=-1), F.normalize(axes[:, 1], dim=-1)
    err_y = (targets[..., 1] - y[:, None]).abs().sum(-1)
    err_x = (targets[..., 0] - x[:, None]).abs().sum(-1)
    return (err_y + use_x[:, None] * err_x).min(dim=1).values


def preceding_loss(out: PrecedingOutput, batch: PrecedingBatch, config: PrecedingConfig) -> dict[str, torch.Tensor]:
    """The weighted loss terms (``"total"`` and each term) of a batch."""
    what = "the preceding model's loss"
    K, joints, T = batch.K, batch.require("joints_cam", what), batch.require("T_cam_obj", what)
    size = tuple(batch.image.shape[-2:])
    root = joints[:, 0, 2]
    points = torch.cat([joints, T[:, None, :3, 3]], dim=1)
    target = normalise(points, root, K, size, config.depth_range).clamp(0.0, 1.0)
    terms = {
        "uv": (out.uvz[..., :2] - target[..., :2]).abs().mean(),
        "depth": (out.uvz[..., 2] - target[..., 2]).abs().mean(),
        "root": (out.log_root_depth - torch.log(root)).abs().mean(),
        "rotation": rotation_loss(out.axes, T[:, :3, :3], batch.category_index).mean(),
    }
    weights = {"uv": config.w_uv, "depth": config.w_depth, "root": config.w_root, "rotation": config.w_rotation}
    if config.w_heatmap > 0 and out.p_xy is not None:
        terms["heatmap"] = heatmap_divergence(out.p_xy, out.p_z, target, config.heatmap_sigma,
                                              config.heatmap_loss).mean()
        weights["heatmap"] = config.w_heatmap
    terms["total"] = sum(weights[k] * v for k, v in terms.items())
    return terms
