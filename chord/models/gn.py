"""G_N, CHORD's object-prior guided 2D deformation (Sec. 3.2, Appendix A).

An image-to-image network after pix2pixHD's global generator (as PIFuHD and ICON use it): a
7x7 convolution, ``downsamples`` strided convolutions, ``blocks`` residual blocks,
``downsamples`` transposed convolutions and a 7x7 output convolution. It maps the image and
the four maps rendered from the estimated (in training: perturbed) hand and prior,

    (I, D_H, N_H, D_P, N_P) -> (D_O, N_O),

to the depth and normal maps of the object instance. Depths are encoded relative to the
prior's centre depth ``z_ref``, ``(D - z_ref) / DEPTH_SCALE`` on covered pixels and 0 elsewhere; normals are
unit camera-frame vectors, 0 off the surface. The predicted normal's length is the object
mask (pixels where it is under 0.5 decode to empty), so the network needs no extra channel.

Loss: L1 on both maps plus ``w_perceptual`` (the paper's 0.5) times a perceptual loss
(Johnson et al.; pix2pixHD's VGG-19 layer weights). No pretrained VGG exists offline: the
perceptual network is read from a local torchvision ``vgg19`` state dict named by
``perceptual_weights`` (``torch.load(..., weights_only=True)``) and is off when none is named.

Its input is a :class:`chord.models.batches.GNBatch` (the image, the hand's and the prior's maps, ``z_ref``;
for the loss the object's true maps).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import nn

from chord.config import Config, ConfigError, setting
from chord.io.torch_file import read_torch_file
from chord.models.batches import GNBatch
from chord.models.features import DEPTH_SCALE

IN_CHANNELS = 3 + 4 + 4
"""RGB, then the hand's and the prior's encoded depth (1) and normal (3) maps."""


@dataclass(frozen=True)
class GNConfig(Config):
    """G_N: the generator's size and the loss weights."""

    input_size: int = setting(128, ge=16, le=1024)
    """Side the image and maps are resized to (a multiple of 2^downsamples)."""
    channels: int = setting(16, ge=4, le=1024)
    """Channels of the first convolution (pix2pixHD's ngf: 64); each downsampling doubles them."""
    downsamples: int = setting(3, ge=1, le=6)
    """Strided convolutions (pix2pixHD's global generator: 4)."""
    blocks: int = setting(4, ge=0, le=64)
    """Residual blocks at the lowest resolution (pix2pixHD: 9)."""
    norm: str = setting("instance", choices=("instance", "batch"))
    """Normalisation layers (pix2pixHD: instance)."""
    w_depth: float = setting(1.0, ge=0)
    """Weight of the L1 on the encoded object depth."""
    w_normal: float = setting(1.0, ge=0)
    """Weight of the L1 on the object normals."""
    w_perceptual: float = setting(0.5, ge=0)
    """Weight of the perceptual loss (the paper's lambda_VGG); used only with perceptual_weights."""
    perceptual_weights: str = ""
    """A local torchvision vgg19 state dict for the perceptual loss; '' turns the loss off (nothing is downloaded)."""

    def check(self) -> None:
        if self.input_size % 2**self.downsamples:
            raise ConfigError("input_size", f"must be a multiple of 2^downsamples = {2**self.downsamples}, "
                                            f"got {self.input_size}")


def encode_depth(depth: torch.Tensor, z_ref: torch.Tensor) -> torch.Tensor:
    """(B,H,W) metres (0 empty), (B,) reference depths -> (B,1,H,W) ``(D - z_ref) / DEPTH_SCALE``, 0 where empty."""
    rel = (depth - z_ref[:, None, None]) / DEPTH_SCALE
    return torch.where(depth > 0, rel, torch.zeros_like(rel))[:, None]


def _norm(kind: str, channels: int) -> nn.Module:
    return nn.InstanceNorm2d(channels, affine=True) if kind == "instance" else nn.BatchNorm2d(channels)


class _ResBlock(nn.Module):
    def __init__(self, c: int, norm: str):
        super().__init__()
        self.body = nn.Sequential(nn.ReflectionPad2d(1), nn.Conv2d(c, c, 3), _norm(norm, c), nn.ReLU(inplace=True),
                                  nn.ReflectionPad2d(1), nn.Conv2d(c, c, 3), _norm(norm, c))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return x + self.body(x)


@dataclass
class GNOutput:
    """G_N's estimate in the image frame: ``raw`` (B,4,H,W) encoded depth then normal; ``obj_depth``
    (B,H,W) metres (0 empty) and ``obj_normal`` (B,3,H,W) unit (0 empty), decoded."""

    raw: torch.Tensor
    obj_depth: torch.Tensor
    obj_normal: torch.Tensor


class GlobalGenerator(nn.Module):
    """pix2pixHD's global generator: (B,in,H,W) -> (B,out,H,W), H and W multiples of 2^downsamples."""

    def __init__(self, in_channels: int, out_channels: int, channels: int, downsamples: int, blocks: int, norm: str):
        super().__init__()
        layers: list[nn.Module] = [nn.ReflectionPad2d(3), nn.Conv2d(in_channels, channels, 7), _norm(norm, channels),
                                   nn.ReLU(inplace=True)]
        c = channels
        for _ in range(downsamples):
            layers += [nn.Conv2d(c, 2 * c, 3, stride=2, padding=1), _norm(norm, 2 * c), nn.ReLU(inplace=True)]
            c *= 2
        layers += [_ResBlock(c, norm) for _ in range(blocks)]
        for _ in range(downsamples):
            layers += [nn.ConvTranspose2d(c, c // 2, 3, stride=2, padding=1, output_padding=1), _norm(norm, c // 2),
                       nn.ReLU(inplace=True)]
            c //= 2
        layers += [nn.ReflectionPad2d(3), nn.Conv2d(c, out_channels, 7)]
        self.net = nn.Sequential(*layers)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.net(x)


class NormalDepthNet(nn.Module):
    """G_N (see the module docstring). ``forward(batch: GNBatch) -> GNOutput`` at the batch's image size."""

    def __init__(self, config: GNConfig = GNConfig()):
        super().__init__()
        self.config = config
        self.generator = GlobalGenerator(IN_CHANNELS, 4, config.channels, config.downsamples, config.blocks,
                                         config.norm)

    def inputs(self, batch: GNBatch) -> torch.Tensor:
        """(B,11,s,s) the network's input at ``input_size`` s."""
        z = batch.z_ref
        x = torch.cat([batch.image, encode_depth(batch.hand_depth, z), batch.hand_normal,
                       encode_depth(batch.prior_depth, z), batch.prior_normal], dim=1)
        s = self.config.input_size
        return x if x.shape[-1] == s and x.shape[-2] == s else F.interpolate(x, size=(s, s), mode="nearest")

    def forward(self, batch: GNBatch) -> GNOutput:
        H, W = batch.image.shape[-2:]
        raw = self.generator(self.inputs(batch))
        if raw.shape[-2:] != (H, W):
            raw = F.interpolate(raw, size=(H, W), mode="bilinear", align_corners=False)
        normal = raw[:, 1:]
        length = normal.norm(dim=1)
        mask = length > 0.5
        depth = torch.where(mask, batch.z_ref[:, None, None] + raw[:, 0] * DEPTH_SCALE, torch.zeros_like(length))
        unit = torch.where(mask[:, None], normal / length.clamp_min(1e-6)[:, None], torch.zeros_like(normal))
        return GNOutput(raw, depth, unit)


_VGG_LAYERS = (1, 6, 11, 20, 29)  # relu1_1, relu2_1, relu3_1, relu4_1, relu5_1 of torchvision's vgg19.features
_VGG_WEIGHTS = (1 / 32, 1 / 16, 1 / 8, 1 / 4, 1.0)  # pix2pixHD's VGGLoss


class PerceptualLoss(nn.Module):
    """Perceptual loss on VGG-19 features (pix2pixHD's layers and weights), from a local checkpoint.

    ``forward(pred (B,3,H,W), target (B,3,H,W))`` with maps in [-1,1] (normals; depths repeated
    on three channels) -> scalar. The VGG is frozen.

    Raises:
        ValueError: the file is missing, unreadable, or not a torchvision vgg19 state dict.
    """

    def __init__(self, weights: str):
        super().__init__()
        from torchvision.models import vgg

        features_net = vgg.make_layers(vgg.cfgs["E"])  # vgg19's convolutions (its classifier is not needed)
        state = read_torch_file(weights, "perceptual VGG-19 checkpoint")
        features = {k[len("features."):]: v for k, v in state.items() if k.startswith("features.")}
        try:
            features_net.load_state_dict(features)
        except RuntimeError as e:
            raise ValueError(f"{weights}: not a torchvision vgg19 state dict ({str(e).splitlines()[0]})") from None
        self.features = features_net[: _VGG_LAYERS[-1] + 1].eval().requires_grad_(False)
        self.register_buffer("mean", torch.tensor([0.485, 0.456, 0.406]).view(1, 3, 1, 1), persistent=False)
        self.register_buffer("std", torch.tensor([0.229, 0.224, 0.225]).view(1, 3, 1, 1), persistent=False)

    def train(self, mode: bool = True):  # the VGG stays in eval mode
        super().train(mode)
        self.features.eval()
        return self

    def forward(self, pred: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
        x, y = [((m + 1) / 2 - self.mean) / self.std for m in (pred, target)]
        loss = pred.new_zeros(())
        k = 0
        for i, layer in enumerate(self.features):
            x, y = layer(x), layer(y)
            if i == _VGG_LAYERS[k]:
                loss = loss + _VGG_WEIGHTS[k] * (x - y.detach()).abs().mean()
                k += 1
        return loss


def gn_targets(batch: GNBatch) -> torch.Tensor:
    """(B,4,H,W) the encoded ground-truth object depth and normal maps."""
    return torch.cat([encode_depth(batch.require("obj_depth", "G_N's loss"), batch.z_ref),
                      batch.require("obj_normal", "G_N's loss")], dim=1)


def gn_loss(out: GNOutput, batch: GNBatch, config: GNConfig, perceptual: PerceptualLoss | None = None) -> dict[str, torch.Tensor]:
    """The weighted terms (``"total"``, ``"depth"``, ``"normal"``, and ``"perceptual"`` when a VGG is given)."""
    target = gn_targets(batch)
    terms = {"depth": (out.raw[:, :1] - target[:, :1]).abs().mean(), "normal": (out.raw[:, 1:] - target[:, 1:]).abs().mean()}
    total = config.w_depth * terms["depth"] + config.w_normal * terms["normal"]
    if perceptual is not None and config.w_perceptual > 0:
        terms["perceptual"] = perceptual(out.raw[:, 1:], target[:, 1:]) + perceptual(
            out.raw[:, :1].expand(-1, 3, -1, -1), target[:, :1].expand(-1, 3, -1, -1))
        total = total + config.w_perceptual * terms["perceptual"]
    terms["total"] = total
    return terms
