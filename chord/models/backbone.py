"""Image encoders: torchvision ResNets of any width, trained from scratch.

No pretrained weights exist offline; ``weights`` may name a local torchvision ResNet
checkpoint (a state dict, read with ``weights_only=True``) of the same depth at width 64.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import torch
import torch.nn.functional as F
from torch import nn
from torchvision.models import resnet

from chord.config import Config, setting
from chord.io.torch_file import read_torch_file

IMAGE_MEAN = (0.485, 0.456, 0.406)
IMAGE_STD = (0.229, 0.224, 0.225)
"""Per-channel normalisation of [0,1] RGB before the encoder (torchvision's, kept for local checkpoints)."""

_SPECS = {18: (resnet.BasicBlock, [2, 2, 2, 2]), 34: (resnet.BasicBlock, [3, 4, 6, 3]),
          50: (resnet.Bottleneck, [3, 4, 6, 3])}


@dataclass(frozen=True)
class BackboneConfig(Config):
    """A ResNet encoder."""

    depth: int = setting(18, choices=(18, 34, 50))
    """ResNet depth: 18, 34 or 50."""
    width: int = setting(32, ge=8, le=1024)
    """Channels of the first stage (torchvision's ResNets: 64); later stages double it."""
    weights: str = ""
    """Optional local torchvision checkpoint to start from (width 64 only); '' trains from scratch."""


class ResNetBackbone(nn.Module):
    """A ResNet without its classifier, returning its four stages.

    ``forward(image (B,3,H,W)) -> [C2, C3, C4, C5]`` at strides 4, 8, 16, 32 with
    ``channels[i]`` channels each. With ``width=64`` it is exactly torchvision's ``resnet{depth}``.
    """

    def __init__(self, config: BackboneConfig = BackboneConfig()):
        super().__init__()
        block, layers = _SPECS[config.depth]
        net = resnet.ResNet(block, layers)
        w = config.width
        if w != 64:  # rebuild the stages at the asked width, with torchvision's own layer builder
            net.inplanes = w
            net.conv1 = nn.Conv2d(3, w, kernel_size=7, stride=2, padding=3, bias=False)
            net.bn1 = nn.BatchNorm2d(w)
            net.layer1 = net._make_layer(block, w, layers[0])
            net.layer2 = net._make_layer(block, 2 * w, layers[1], stride=2)
            net.layer3 = net._make_layer(block, 4 * w, layers[2], stride=2)
            net.layer4 = net._make_layer(block, 8 * w, layers[3], stride=2)
            for m in net.modules():  # torchvision's initialisation
                if isinstance(m, nn.Conv2d):
                    nn.init.kaiming_normal_(m.weight, mode="fan_out", nonlinearity="relu")
                elif isinstance(m, nn.BatchNorm2d):
                    nn.init.ones_(m.weight)
                    nn.init.zeros_(m.bias)
        self.stem = nn.Sequential(net.conv1, net.bn1, net.relu, net.maxpool)
        self.stages = nn.ModuleList([net.layer1, net.layer2, net.layer3, net.layer4])
        self.channels = [w * 2**i * block.expansion for i in range(4)]
        self.register_buffer("mean", torch.tensor(IMAGE_MEAN).view(1, 3, 1, 1), persistent=False)
        self.register_buffer("std", torch.tensor(IMAGE_STD).view(1, 3, 1, 1), persistent=False)
        if config.weights:
            self.load_torchvision(config.weights, config)

    def load_torchvision(self, path: str | Path, config: BackboneConfig) -> None:
        """Load a torchvision ResNet state dict (its ``fc`` is ignored).

        Raises:
            ValueError: width other than 64, unreadable file, or mismatching tensors.
        """
        if config.width != 64:
            raise ValueError(f"backbone.weights needs backbone.width=64 (torchvision's), got {config.width}")
        state = read_torch_file(path, "torchvision checkpoint")
        names = {"conv1": "stem.0", "bn1": "stem.1", "layer1": "stages.0", "layer2": "stages.1", "layer3": "stages.2",
                 "layer4": "stages.3"}
        mapped = {}
        for k, v in state.items():
            head, _, rest = k.partition(".")
            if head in names:
                mapped[f"{names[head]}.{rest}"] = v
        missing, unexpected = self.load_state_dict(mapped, strict=False)
        if missing or unexpected:
            raise ValueError(f"{path}: not a resnet{config.depth} checkpoint (missing {missing[:3]}, "
                             f"unexpected {unexpected[:3]})")

    def encode_image(self, image: torch.Tensor, size: int) -> list[torch.Tensor]:
        """(B,3,H,W) RGB in [0,1], resized to ``size``^2 (antialiased) and normalised -> the four stages."""
        x = F.interpolate(image, size=(size, size), mode="bilinear", antialias=True, align_corners=False)
        return self((x - self.mean) / self.std)

    def forward(self, image: torch.Tensor) -> list[torch.Tensor]:
        x = self.stem(image)
        out = []
        for stage in self.stages:
            x = stage(x)
            out.append(x)
        return out
