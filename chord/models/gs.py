"""G_S, CHORD's object-prior guided 3D deformation (Sec. 3.3, Appendix A): an implicit network.

For a query point x (camera frame) it concatenates the enabled feature streams

=============== ===== ==============================================================
stream          width what
=============== ===== ==============================================================
points          6     x relative to the prior's centre (camera axes) and x~, x in the
                      prior's canonical frame (``inv(T_cam_prior) x``), both / point_scale
image           16    the backbone's four pyramid levels sampled at pi(x), mapped to 16
appearance      8     hand and object normal and depth maps at pi(x) (features.py; the
                      variants of ``appearance_maps``: joint 4, normals 6, depths 2)
shape           16    the prior-anchored latent codes' diffused volume at x~ (shape_codes.py)
pose            48    x in the hand's 16 joint frames, / point_scale (the variants of
                      ``pose_feature``: ihoi45, contactpose23, hand_sdf1)
=============== ===== ==============================================================

and a DeepSDF-style decoder (5 fully connected layers, the input concatenated again before
the third) predicts the signed distance to the object (metres, negative inside). A stream
switched off is absent: the decoder's input is the sum of the enabled widths (94 with all
on). AlignSDF_C is points + image, iHOI_C adds pose, CHORD adds appearance and shape (the
presets in :data:`VARIANTS`).

Its input is a :class:`chord.models.batches.GSBatch` (the image, its K, the estimated prior pose and hand,
the hand and object maps, the category, the query points; camera frame, metres).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
import torch
import torch.nn.functional as F
import trimesh
from torch import nn

from chord.config import Config, setting
from chord.geometry import invert_transform
from chord.hand.pose_features import POSE_FEATURES, pose_feature
from chord.models.backbone import BackboneConfig, ResNetBackbone
from chord.models.batches import GSBatch
from chord.models.features import APPEARANCE_MAPS, appearance_features, map_pyramid, project_normalised, sample_maps
from chord.models.prior_scale import PriorScaleHead, scaled_canonical
from chord.models.shape_codes import ShapeCodeVolume
from chord.objects.categories import category_names
from chord.objects.sdf import MeshSDF, sdf_torch

STREAM_WIDTHS = {"points": 6}
"""Fixed widths of the streams that are not learned mappings (image and shape widths are settings; the
appearance and pose widths are :data:`chord.models.features.APPEARANCE_MAPS` of ``appearance_maps`` and
:data:`chord.hand.pose_features.POSE_FEATURES` of ``pose_feature``)."""


@dataclass(frozen=True)
class GSConfig(Config):
    """G_S: the feature streams, their switches, the decoder and the loss."""

    use_points: bool = True
    """The points stream: x (relative to the prior's centre) and x in the prior's canonical frame (6)."""
    use_image: bool = True
    """The image stream: pixel-aligned backbone features."""
    use_appearance: bool = True
    """The appearance stream: hand and object depth and normal maps at pi(x) (8)."""
    appearance_maps: str = setting("separate", choices=tuple(APPEARANCE_MAPS))
    """Which maps the appearance stream samples (the paper's Table E): 'separate' hand and object normals and
    depths (8, CHORD), 'joint' one normal and depth map of hand and object rendered together (4), 'normals' (6) or
    'depths' (2) of the separate maps only."""
    use_shape: bool = True
    """The shape stream: the prior-anchored latent codes' volume at canonical x."""
    use_pose: bool = True
    """The pose stream: x in the hand's 16 joint frames (48)."""
    pose_feature: str = setting("chord48", choices=tuple(POSE_FEATURES))
    """Which pose feature (the paper's Table D): 'chord48' x in the 16 joint frames (CHORD), 'ihoi45' in the 15
    finger-joint frames (iHOI), 'contactpose23' distances to the 21 keypoints and to the nearest hand-surface
    point with the offset's dot product with its normal (ContactPose), 'hand_sdf1' the signed distance to the
    hand (for HALO's occupancy)."""
    backbone: BackboneConfig = setting(factory=lambda: BackboneConfig(depth=18, width=16))
    """The image encoder of the image stream (the paper: ResNet-34/50)."""
    input_size: int = setting(128, ge=32, le=1024)
    """Side the image is resized to before the encoder (a multiple of 32)."""
    image_dim: int = setting(16, ge=1, le=1024)
    """Width the sampled pyramid features are mapped to (the paper's 16)."""
    shape_dim: int = setting(16, ge=1, le=1024)
    """Width of the shape feature (the paper's 16)."""
    code_dim: int = setting(16, ge=1, le=1024)
    """Width of each anchored latent code."""
    anchors: int = setting(1024, ge=4, le=65_536)
    """Latent codes per category, on points spread over the prior's surface."""
    shape_resolution: int = setting(32, ge=4, le=256)
    """Voxels per axis of the shape volume (even)."""
    shape_channels: int = setting(16, ge=4, le=1024)
    """Width of the 3D convolution network that diffuses the codes."""
    shape_conv: str = setting("dense", choices=("dense", "sparse"))
    """The diffusion network: dense Conv3d over the grid, or sparse convolutions from the anchors' voxels (spconv)."""
    cube_margin: float = setting(1.3, ge=1.0)
    """The shape volume's cube is the prior's bounding cube grown by this factor."""
    width: int = setting(256, ge=8, le=8192)
    """Width of the decoder's hidden layers (the paper's DeepSDF decoder: 512)."""
    prior_residual: bool = True
    """The decoder predicts a correction to the prior's own SDF at canonical x (a grid stored with the weights),
    so an untrained decoder already returns the prior at its pose; off: the SDF alone (the paper's form)."""
    prior_grid: int = setting(48, ge=4, le=256)
    """Points per axis of that prior-SDF grid over the shape volume's cube."""
    prior_scale: bool = False
    """Scale the prior per axis and shift it (its canonical frame) by six numbers a small CNN reads from the image and
    the hand, prior and object maps (:mod:`chord.models.prior_scale`) before the decoder corrects it (needs
    ``prior_residual``). The paper has no such step: a measured choice for a CPU (docs/chord.md, "Surfaces")."""
    scale_width: int = setting(24, ge=4, le=512)
    """Channels of the scale head's first convolution."""
    decoder: bool = True
    """The per-point decoder and its feature streams; off (with ``prior_residual``): the SDF is the (scaled) posed
    prior's alone, and the reconstruction is the prior's own mesh, scaled and posed: smooth, watertight, of the
    prior's topology (no marching cubes)."""
    prior_sdf: str = setting("grid", choices=("grid", "mesh"))
    """How the prior's SDF is evaluated: 'grid' trilinearly in the ``prior_grid`` grid (fast, differentiable in
    the points; parts thinner than its cells are lost: at 48 points a knife's blade), 'mesh' exactly from the
    prior's mesh (:func:`chord.objects.sdf.sdf_torch`, on the CPU)."""
    point_scale: float = setting(0.1, gt=0)
    """Metres per unit of the point and pose streams' coordinates."""
    clamp: float = setting(0.02, gt=0)
    """Clamp (m) of the clamped L1 loss (DeepSDF's delta); predictions are metres."""

    @property
    def reads_object_maps(self) -> bool:
        """Whether G_S reads the object's depth and normal maps (its appearance stream, or the prior scale head)."""
        return self.use_appearance or self.prior_scale

    def input_width(self) -> int:
        """The decoder's input width: the sum of the enabled streams' widths."""
        return (STREAM_WIDTHS["points"] * self.use_points + self.image_dim * self.use_image
                + APPEARANCE_MAPS[self.appearance_maps] * self.use_appearance + self.shape_dim * self.use_shape
                + POSE_FEATURES[self.pose_feature] * self.use_pose)

    def check(self) -> None:
        from chord.config import ConfigError

        if self.decoder and self.input_width() == 0:
            raise ConfigError("use_points", "every feature stream is off; G_S needs at least one")
        if not self.prior_residual and (self.prior_scale or not self.decoder):
            raise ConfigError("prior_residual", "prior_scale and decoder=false act on the prior's SDF: "
                                                "they need prior_residual=true")
        if self.input_size % 32:
            raise ConfigError("input_size", f"must be a multiple of 32, got {self.input_size}")
        if self.shape_resolution % 2:
            raise ConfigError("shape_resolution", f"must be even, got {self.shape_resolution}")


_STREAMS_OFF = dict(use_points=True, use_image=True, use_appearance=False, use_shape=False, use_pose=False)
VARIANTS = {
    "chord": GSConfig(),
    "alignsdf_c": replace(GSConfig(), **_STREAMS_OFF),
    "ihoi_c": replace(GSConfig(), **{**_STREAMS_OFF, "use_pose": True}),
}
"""The paper's rows as configurations of this one model (supplementary Sec. B.1)."""


@dataclass
class PriorFrames:
    """What G_S keeps of the category priors: per category (chord's order) anchor points on the
    prior surface and the cube of its shape volume, canonical frame, metres.

    Attributes: anchors (C,A,3); cube_lo (C,3); cube_side (C,); known (C,) bool: the categories
    that had a prior (the others hold placeholders and cannot be reconstructed); vertices (C,V,3)
    float32 and faces (C,F,3) int32 the prior meshes, padded, with counts (C,2) (vertices, faces):
    the weights carry the priors they were trained with (the pipeline renders them).
    """

    anchors: torch.Tensor
    cube_lo: torch.Tensor
    cube_side: torch.Tensor
    known: torch.Tensor
    vertices: torch.Tensor
    faces: torch.Tensor
    counts: torch.Tensor
    sdf_grids: torch.Tensor | None = None
    """(C,G,G,G) the priors' signed distances (m) at the voxel centres of their cubes, (ix, iy, iz) order."""


def prior_frames(meshes: dict[str, trimesh.Trimesh], anchors: int, margin: float, seed: int = 0,
                 grid: int = 48) -> PriorFrames:
    """Anchor points (``anchors`` per category, spread evenly over the surface) and volume cubes of
    the given priors, in the order of :func:`chord.objects.categories.category_names`.

    Raises:
        ValueError: no prior at all, or a name that is no category.
    """
    names = category_names()
    unknown = sorted(set(meshes) - set(names))
    if unknown or not meshes:
        raise ValueError(f"G_S needs priors of chord's categories {names}; got {sorted(meshes)}")
    pts, lo, side = [], [], []
    for i, name in enumerate(names):
        if name not in meshes:
            pts.append(np.zeros((anchors, 3)))
            lo.append(-np.ones(3) / 2)
            side.append(1.0)
            continue
        mesh = meshes[name]
        p, _ = trimesh.sample.sample_surface_even(mesh, anchors, seed=seed + i)
        if len(p) < anchors:  # even sampling may return fewer: top up with plain area sampling
            extra, _ = trimesh.sample.sample_surface(mesh, anchors - len(p), seed=seed + i)
            p = np.concatenate([p, extra])
        bounds = np.asarray(mesh.bounds, float)
        centre, half = bounds.mean(0), (bounds[1] - bounds[0]).max() / 2 * margin
        pts.append(p[:anchors])
        lo.append(centre - half)
        side.append(2 * half)
    f32 = lambda x: torch.tensor(np.asarray(x), dtype=torch.float32)  # noqa: E731
    counts = torch.tensor([(len(meshes[n].vertices), len(meshes[n].faces)) if n in meshes else (0, 0) for n in names])
    V, Fc = int(counts[:, 0].max()), int(counts[:, 1].max())
    vertices, faces = torch.zeros(len(names), V, 3), torch.zeros(len(names), Fc, 3, dtype=torch.int32)
    for i, n in enumerate(names):
        if n in meshes:
            vertices[i, : counts[i, 0]] = f32(meshes[n].vertices)
            faces[i, : counts[i, 1]] = torch.as_tensor(np.asarray(meshes[n].faces), dtype=torch.int32)
    sdf_grids = torch.ones(len(names), grid, grid, grid) * 0.1
    centres = (np.arange(grid) + 0.5) / grid
    unit = np.stack(np.meshgrid(centres, centres, centres, indexing="ij"), -1).reshape(-1, 3)
    for i, n in enumerate(names):
        if n in meshes:
            d = MeshSDF(meshes[n]).signed_distance(lo[i] + unit * side[i])
            sdf_grids[i] = torch.as_tensor(d, dtype=torch.float32).reshape(grid, grid, grid)
    return PriorFrames(f32(np.stack(pts)), f32(np.stack(lo)), f32(side), torch.tensor([n in meshes for n in names]),
                       vertices, faces, counts, sdf_grids)


def placeholder_frames(anchors: int, vertices: int, faces: int, grid: int) -> PriorFrames:
    """Frames of the right shapes to load G_S weights into (every category unknown)."""
    C = len(category_names())
    return PriorFrames(torch.zeros(C, anchors, 3), torch.zeros(C, 3), torch.ones(C), torch.zeros(C, dtype=torch.bool),
                       torch.zeros(C, vertices, 3), torch.zeros(C, faces, 3, dtype=torch.int32),
                       torch.zeros(C, 2, dtype=torch.long), torch.zeros(C, grid, grid, grid))


class SDFDecoder(nn.Module):
    """DeepSDF's decoder shape: 5 fully connected layers, the input joined again before the third.

    ``forward(x (...,in)) -> (...,)``; ReLU between layers, a linear output.
    """

    def __init__(self, in_dim: int, width: int):
        super().__init__()
        self.l1, self.l2 = nn.Linear(in_dim, width), nn.Linear(width, width)
        self.l3, self.l4 = nn.Linear(width + in_dim, width), nn.Linear(width, width)
        self.l5 = nn.Linear(width, 1)
        self.in_dim = in_dim

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        h = torch.relu(self.l2(torch.relu(self.l1(x))))
        h = torch.relu(self.l4(torch.relu(self.l3(torch.cat([h, x], dim=-1)))))
        return self.l5(h).squeeze(-1)


@dataclass
class GSContext:
    """Everything about one batch of images that does not depend on the query points."""

    K: torch.Tensor
    size: tuple[int, int]
    T_prior_cam: torch.Tensor
    prior_centre: torch.Tensor
    category_index: torch.Tensor
    pyramid: list[torch.Tensor] | None = None
    """The backbone's levels after the image stream's linear map (:func:`~chord.models.features.map_pyramid`)."""
    hand_transforms: torch.Tensor | None = None
    hand_keypoints: torch.Tensor | None = None
    hand_surface: tuple[torch.Tensor, torch.Tensor] | None = None
    """(points, normals) of :func:`chord.hand.pose_features.hand_surface`, for the surface pose features."""
    maps: tuple[torch.Tensor, ...] | None = None
    volumes: torch.Tensor | None = None
    prior_log_scale: torch.Tensor | None = None
    """(B,3) the prior's log scale per canonical axis (``prior_scale``), and prior_shift (B,3) m its shift."""
    prior_shift: torch.Tensor | None = None


def stack_contexts(contexts: list[GSContext]) -> GSContext:
    """One batch context of several images' contexts (same image size), in order."""
    first = contexts[0]
    if any(c.size != first.size for c in contexts):
        raise ValueError("contexts of different image sizes cannot be stacked")
    cat = lambda xs: None if xs[0] is None else torch.cat(xs)  # noqa: E731
    return GSContext(
        K=cat([c.K for c in contexts]), size=first.size, T_prior_cam=cat([c.T_prior_cam for c in contexts]),
        prior_centre=cat([c.prior_centre for c in contexts]), category_index=cat([c.category_index for c in contexts]),
        pyramid=None if first.pyramid is None else [torch.cat(lv) for lv in zip(*[c.pyramid for c in contexts], strict=True)],
        hand_transforms=cat([c.hand_transforms for c in contexts]),
        hand_keypoints=cat([c.hand_keypoints for c in contexts]),
        hand_surface=None if first.hand_surface is None else tuple(
            torch.cat(s) for s in zip(*[c.hand_surface for c in contexts], strict=True)),
        maps=None if first.maps is None else tuple(torch.cat(m) for m in zip(*[c.maps for c in contexts], strict=True)),
        volumes=cat([c.volumes for c in contexts]), prior_log_scale=cat([c.prior_log_scale for c in contexts]),
        prior_shift=cat([c.prior_shift for c in contexts]))


class ChordSDF(nn.Module):
    """G_S (see the module docstring). ``forward(batch: GSBatch) -> (B,N)`` signed distances (m)."""

    def __init__(self, config: GSConfig, frames: PriorFrames):
        super().__init__()
        self.config = config
        c = config
        if c.decoder and c.use_image:
            self.backbone = ResNetBackbone(c.backbone)
            self.image_map = nn.Linear(sum(self.backbone.channels), c.image_dim)
        if c.decoder and c.use_shape:
            self.shape = ShapeCodeVolume(frames.anchors, frames.cube_lo, frames.cube_side, c.code_dim, c.shape_dim,
                                         c.shape_resolution, c.shape_channels, c.shape_conv)
        if c.prior_scale:
            self.scale_head = PriorScaleHead(len(category_names()), c.scale_width)
        self.decoder = SDFDecoder(c.input_width(), c.width) if c.decoder else None
        self.register_buffer("known_categories", frames.known.clone())
        self.register_buffer("prior_vertices", frames.vertices.clone())
        self.register_buffer("prior_faces", frames.faces.clone())
        self.register_buffer("prior_counts", frames.counts.clone())
        if c.prior_residual:  # the correction starts at zero: an untrained G_S returns the posed prior exactly
            if self.decoder is not None:
                nn.init.zeros_(self.decoder.l5.weight)
                nn.init.zeros_(self.decoder.l5.bias)
            self.register_buffer("prior_sdf", frames.sdf_grids.clone())
            self.register_buffer("prior_cube_lo", frames.cube_lo.clone())
            self.register_buffer("prior_cube_side", frames.cube_side.clone())

    def _prior_mesh_sdf(self, index: int) -> MeshSDF:
        """The exact SDF of category ``index``'s prior mesh (built once)."""
        cache = self.__dict__.setdefault("_mesh_sdfs", {})
        if index not in cache:
            cache[index] = MeshSDF(self.prior_meshes()[category_names()[index]])
        return cache[index]

    def prior_meshes(self) -> dict[str, trimesh.Trimesh]:
        """The priors the network was trained with (canonical frames, metres), by category."""
        out = {}
        for i, (name, known) in enumerate(zip(category_names(), self.known_categories.tolist(), strict=True)):
            if known:
                nv, nf = self.prior_counts[i].tolist()
                out[name] = trimesh.Trimesh(self.prior_vertices[i, :nv].double().numpy(),
                                            self.prior_faces[i, :nf].long().numpy(), process=False)
        return out

    def encode(self, batch: GSBatch) -> GSContext:
        """The per-image part: pyramid features, shape volumes, frames (call once, query many points; the batch's
        ``points_cam`` are not read)."""
        c, K, image = self.config, batch.K, batch.image
        T_cam_prior = batch.T_cam_prior
        ctx = GSContext(K=K, size=tuple(image.shape[-2:]), T_prior_cam=invert_transform(T_cam_prior),
                        prior_centre=T_cam_prior[:, :3, 3], category_index=batch.category_index)
        if c.prior_scale:
            ctx.prior_log_scale, ctx.prior_shift = self.scale_head(
                image, batch.hand_depth, batch.hand_normal, batch.require("prior_depth", "G_S's prior scale"),
                batch.require("prior_normal", "G_S's prior scale"), batch.require("obj_depth", "G_S's prior scale"),
                batch.require("obj_normal", "G_S's prior scale"), T_cam_prior, batch.category_index)
        if not c.decoder:
            return ctx
        if c.use_image:
            ctx.pyramid = map_pyramid(self.backbone.encode_image(image, c.input_size), self.image_map.weight)
        if c.use_pose:
            ctx.hand_transforms = batch.hand_transforms
            if c.pose_feature in ("contactpose23", "hand_sdf1"):
                ctx.hand_keypoints = batch.hand_keypoints
                ctx.hand_surface = (batch.hand_surface, batch.hand_surface_normals)
        if c.use_appearance:
            ctx.maps = (batch.hand_depth, batch.hand_normal, batch.require("obj_depth", "G_S's appearance stream"),
                        batch.require("obj_normal", "G_S's appearance stream"))
        if c.use_shape:
            present, inverse = torch.unique(ctx.category_index, return_inverse=True)
            ctx.volumes = self.shape.volumes(present)[inverse]
        return ctx

    def features(self, ctx: GSContext, points_cam: torch.Tensor) -> torch.Tensor:
        """(B,N,3) camera-frame queries -> (B,N,input_width) the enabled streams, in the table's order."""
        c = self.config
        R, t = ctx.T_prior_cam[:, None, :3, :3], ctx.T_prior_cam[:, None, :3, 3]
        points_can = (R @ points_cam[..., None]).squeeze(-1) + t
        parts = []
        if c.use_points:
            parts += [(points_cam - ctx.prior_centre[:, None]) / c.point_scale, points_can / c.point_scale]
        if c.use_image:
            grid = project_normalised(points_cam, ctx.K, ctx.size)
            parts.append(sum(sample_maps(level, grid) for level in ctx.pyramid) + self.image_map.bias)
        if c.use_appearance:
            parts.append(appearance_features(points_cam, ctx.K, *ctx.maps, maps=c.appearance_maps))
        if c.use_shape:
            parts.append(self.shape.sample(ctx.volumes, points_can, ctx.category_index))
        if c.use_pose:
            surface = ctx.hand_surface or (None, None)
            parts.append(pose_feature(c.pose_feature, points_cam, ctx.hand_transforms, ctx.hand_keypoints, *surface,
                                      scale=c.point_scale))
        return torch.cat(parts, dim=-1)

    def prior_distance(self, ctx: GSContext, points_cam: torch.Tensor) -> torch.Tensor:
        """(B,N,3) camera-frame queries -> (B,N) the posed prior's SDF (m): its grid, trilinear, at canonical x
        (beyond the grid, the value at its border: positive, away from the prior)."""
        R, t = ctx.T_prior_cam[:, None, :3, :3], ctx.T_prior_cam[:, None, :3, 3]
        points_can = (R @ points_cam[..., None]).squeeze(-1) + t
        if ctx.prior_log_scale is not None:
            points_can = scaled_canonical(points_can, ctx.prior_log_scale, ctx.prior_shift)
        k = ctx.category_index
        if self.config.prior_sdf == "mesh":
            out = torch.empty(points_can.shape[:2], dtype=points_can.dtype, device=points_can.device)
            for c in torch.unique(k).tolist():
                out[k == c] = sdf_torch(self._prior_mesh_sdf(c), points_can[k == c])
        else:
            rel = (points_can - self.prior_cube_lo[k][:, None]) / self.prior_cube_side[k][:, None, None]
            grid = (2 * rel - 1).flip(-1)[:, :, None, None]  # (x->W, y->H, z->D); the grid is (ix, iy, iz)
            out = F.grid_sample(self.prior_sdf[k][:, None], grid, mode="bilinear", padding_mode="border",
                                align_corners=False)[:, 0, :, 0, 0]
        if ctx.prior_log_scale is not None:  # distances of the unscaled frame, shrunk to a lower bound
            out = out * torch.exp(ctx.prior_log_scale.min(dim=1).values)[:, None]
        return out

    @staticmethod
    def prior_scaling(ctx: GSContext) -> tuple[np.ndarray, np.ndarray]:
        """``(scale (B,3), shift (B,3) m)``: how the prior was scaled and shifted in its canonical frame
        (``x~ -> scale * x~ + shift``; ones and zeros without ``prior_scale``)."""
        if ctx.prior_log_scale is None:
            B = len(ctx.category_index)
            return np.ones((B, 3)), np.zeros((B, 3))
        return (torch.exp(ctx.prior_log_scale).detach().double().cpu().numpy(),
                ctx.prior_shift.detach().double().cpu().numpy())

    def query(self, ctx: GSContext, points_cam: torch.Tensor) -> torch.Tensor:
        """(B,N,3) camera-frame queries -> (B,N) signed distances (m)."""
        if self.decoder is None:
            return self.prior_distance(ctx, points_cam)
        out = self.decoder(self.features(ctx, points_cam)) * self.config.point_scale
        return out + self.prior_distance(ctx, points_cam) if self.config.prior_residual else out

    def forward(self, batch: GSBatch) -> torch.Tensor:
        """(B,N) signed distances (m) at the batch's ``points_cam``."""
        return self.query(self.encode(batch), batch.require("points_cam", "G_S's forward"))


def gs_loss(pred: torch.Tensor, batch: GSBatch, config: GSConfig) -> dict[str, torch.Tensor]:
    """DeepSDF's clamped L1, in units of the clamp: ``mean |clamp(pred) - clamp(sdf)| / clamp`` (``"total"``, ``"sdf"``)."""
    d = config.clamp
    loss = (pred.clamp(-d, d) - batch.require("sdf", "G_S's loss").clamp(-d, d)).abs().mean() / d
    return {"total": loss, "sdf": loss}
