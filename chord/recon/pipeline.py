"""CHORD's image -> mesh pipeline: estimates, the maps they render, G_N, G_S, coarse-to-fine surface.

``Reconstructor(models, config).reconstruct(image, K, category, estimate)`` runs, for one
hand-centred image (camera frame, metres throughout):

1. the estimate: the hand (keypoints -> IK -> hand mesh and joint frames) and the prior's
   pose, from the preceding models (:func:`estimate_from_image`) or the ground truth
   (:func:`estimate_from_sample`, the paper's ``+GT.pose``);
2. the hand's and the prior's depth and normal maps rendered at the networks' resolution;
3. G_N: the object's depth and normal maps;
4. G_S on the cube around the posed prior: a ``coarse``^3 grid, finer levels only near the
   surface (:func:`chord.geometry.marching.extract_mesh_coarse_to_fine`), marching cubes.

An image where G_S finds no surface gives ``mesh=None`` (and says why in ``message``).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import torch
import torch.nn.functional as F
import trimesh

from chord.config import Config, setting
from chord.data.augment import hand_box, warp_image
from chord.geometry.marching import POINT_BATCH, CoarseToFine, extract_meshes_coarse_to_fine
from chord.geometry.mesh import bounding_sphere, drop_small_parts
from chord.hand import HandModel
from chord.hand.pose_features import hand_surface
from chord.io.validate import check_pose, require_finite
from chord.models.batches import gn_sample, gs_sample, preceding_sample
from chord.models.gs import stack_contexts
from chord.models.iknet import HandPoseConfig, IKNet, keypoints_to_hand
from chord.models.preceding import PrecedingModel
from chord.objects.categories import category_names
from chord.recon.inputs import PriorRenderer, downsample_maps, render_pose_maps
from chord.recon.models import ChordModels


@dataclass(frozen=True)
class ReconConfig(Config):
    """How a mesh is extracted and how the hand is fitted to estimated keypoints."""

    coarse: int = setting(32, ge=2, le=256)
    """Cells per axis of the first grid (the paper's 32^3)."""
    levels: int = setting(1, ge=0, le=4)
    """Refinements, each halving the step near the surface (1: the paper's 64^3)."""
    margin: float = setting(1.0, gt=0, le=100)
    """A cell is refined when a corner is within this many cell diagonals of the surface."""
    cube_scale: float = setting(1.3, ge=1.0, le=10.0)
    """The grid's cube: the posed prior's bounding sphere grown by this factor."""
    min_part: float = setting(0.0, ge=0, le=1)
    """Drop the mesh's edge-connected parts with less than this fraction of its area (floating bubbles and
    splinters; the largest part always stays; 0 keeps every part)."""
    crop_passes: int = setting(2, ge=1, le=10)
    """Preceding-model passes on an image without a given hand box: the first on the whole image, each
    next on the crop around the previous keypoints."""
    hand_pose: HandPoseConfig = setting(factory=HandPoseConfig)
    """The IK from estimated keypoints to the hand model."""
    landmarks_fit: str = setting("image", choices=("image", "lift"))
    """How a photo's MediaPipe landmarks become the hand: 'image' fits the hand model to their pixels and the
    relative depths of their PnP lift, the wrist kept within about 2 % of the lift's depth
    (:func:`chord.hand.fit2d.fit_image_keypoints`; on renders 30 / 16 mm median root-relative / PA-MPJPE against the
    lift's 33 / 18, docs/models.md); 'lift': the lift's 3D keypoints through ``hand_pose``'s IK."""
    landmarks_depth_sigma: float = setting(0.02, gt=0, le=1)
    """With ``landmarks_fit=image``: how far (relative) the fitted wrist's depth may leave the PnP lift's."""
    landmarks_pad_retry: float = setting(0.5, ge=0, le=4)
    """Where MediaPipe finds no hand in a photo, look again with a border of this fraction of its longer side
    (:meth:`chord.recon.landmarks.HandLandmarker.detect`; 0: no second look)."""
    landmarks_offsets: bool = setting(True)
    """With ``landmarks_fit=image``: move MediaPipe's landmark pixels onto chord's keypoint definitions first
    (:func:`chord.recon.landmarks.to_chord_keypoints`; MediaPipe's wrist lies a fifth of the palm towards the
    fingers from MANO's wrist joint)."""


PRESETS = {"default": ReconConfig()}
"""Named reconstruction settings (``chord config show recon.default``)."""


@dataclass
class Estimate:
    """The inputs of G_N and G_S for one image (camera frame, metres).

    Attributes: category; T_cam_prior (4,4); hand_vertices (V,3); hand_transforms (16,4,4)
    ``T_cam_joint``; joints_cam (21,3); hand_pose (16,3), hand_shape (10,), hand_transl (3,) the
    hand model's parameters; obj_maps: None, or the object's true depth (H,W) and normal (3,H,W)
    maps at the image's resolution, which G_S then takes instead of G_N's (``object_maps=gt``,
    the paper's Table E).
    """

    category: str
    T_cam_prior: np.ndarray
    hand_vertices: np.ndarray
    hand_transforms: np.ndarray
    joints_cam: np.ndarray
    hand_pose: np.ndarray
    hand_shape: np.ndarray
    hand_transl: np.ndarray
    obj_maps: tuple | None = None


def check_estimate(estimate: Estimate) -> None:
    """Refuse an estimate that cannot be reconstructed, naming the input (:mod:`chord.io.validate`): an
    object pose that is not rigid, not finite or not in front of the camera, or a hand with NaN or inf."""
    check_pose(estimate.T_cam_prior, "object pose T_cam_prior")
    for name in ("hand_pose", "hand_shape", "hand_transl", "joints_cam", "hand_vertices", "hand_transforms"):
        require_finite(f"hand estimate {name}", getattr(estimate, name))


def hand_estimate(hand: HandModel, pose, shape, transl) -> dict:
    """The :class:`Estimate` fields of a hand: its mesh, joint frames and keypoints from its parameters."""
    with torch.no_grad():
        out = hand(torch.as_tensor(pose, dtype=torch.float32).reshape(1, 16, 3),
                   torch.as_tensor(shape, dtype=torch.float32).reshape(1, -1),
                   torch.as_tensor(transl, dtype=torch.float32).reshape(1, 3))
    return {"hand_vertices": out.vertices[0].numpy(), "hand_transforms": out.transforms[0].numpy(),
            "joints_cam": out.joints[0].numpy(), "hand_pose": np.asarray(pose, np.float64).reshape(16, 3),
            "hand_shape": np.asarray(shape, np.float64).reshape(-1), "hand_transl": np.asarray(transl, np.float64)}


def estimate_from_sample(sample: dict, hand: HandModel) -> Estimate:
    """The ground-truth hand and object pose of a dataset sample (``+GT.pose``)."""
    return Estimate(category=sample["category"], T_cam_prior=sample["T_cam_obj"].double().numpy(),
                    **hand_estimate(hand, sample["hand_pose"], sample["hand_shape"], sample["hand_transl"]))


def estimate_from_image(preceding: PrecedingModel, image: torch.Tensor, K: torch.Tensor, category: str, hand: HandModel,
                        config: ReconConfig = ReconConfig(), iknet: IKNet | None = None,
                        box: np.ndarray | None = None) -> Estimate:
    """The preceding models' hand and prior pose for one (3,H,W) image with intrinsics K (3,3).

    The network takes the crop around the hand it was trained on: ``box`` (x0, y0, side) pixels
    when given (evaluation protocols give the hand's box), else ``config.crop_passes`` passes,
    the first on the whole image and each next on the box around the previous keypoints.
    """
    if category not in category_names():
        raise ValueError(f"unknown category {category!r}; choose one of {', '.join(category_names())}")
    c = preceding.config
    H, W = image.shape[-2:]
    boxes = [box] if box is not None else [np.array([0.0, 0.0, float(max(H, W))])]
    passes = 1 if box is not None else config.crop_passes
    out = None
    for p in range(passes):
        x0, y0, side = boxes[-1]
        s = c.input_size / side
        S = np.array([[s, 0, -s * x0], [0, s, -s * y0], [0, 0, 1.0]])
        crop = warp_image(image, S, (c.input_size, c.input_size))
        K_crop = torch.from_numpy(S @ K.double().numpy()).float()
        with torch.no_grad():
            out = preceding(preceding_sample(crop, K_crop, category).batched())
        if p + 1 < passes:
            boxes.append(hand_box(out.joints_cam[0], K.float(), c.crop_expand or 1.5))
    T = np.eye(4)
    T[:3, :3] = out.R_cam_obj[0].double().numpy()
    T[:3, 3] = out.obj_centre_cam[0].double().numpy()
    return estimate_from_keypoints(out.joints_cam[0], category, T, hand, config, iknet)


def estimate_from_keypoints(joints_cam, category: str, T_cam_prior: np.ndarray, hand: HandModel,
                            config: ReconConfig = ReconConfig(), iknet: IKNet | None = None) -> Estimate:
    """The hand fitted to 21 keypoints ``joints_cam`` (21,3) (camera frame, m; ``config.hand_pose``'s IK) and the
    prior at ``T_cam_prior`` (4,4): the estimate of the preceding models' outputs, or of a public dataset's true
    keypoints (whose hand parameters are MANO's, not the hand model's)."""
    fit = keypoints_to_hand(torch.as_tensor(joints_cam).double().reshape(1, 21, 3), hand, config.hand_pose, iknet)
    return Estimate(category=category, T_cam_prior=np.asarray(T_cam_prior, np.float64),
                    **hand_estimate(hand, fit.pose[0].detach(), fit.shape[0].detach(), fit.transl[0].detach()))


def resize_image(image: torch.Tensor, K: torch.Tensor, size: int) -> tuple[torch.Tensor, torch.Tensor]:
    """(3,H,W) square image and its K -> the ``size``^2 image (block average for integer factors, else
    antialiased bilinear) and its intrinsics (pixel centres map as ``u' = u size / W``)."""
    H, W = image.shape[-2:]
    if H != W:
        raise ValueError(f"the pipeline takes square hand-centred images, got {W}x{H}")
    K = K.clone().float()
    K[:2] *= size / W
    if W % size == 0:
        return F.avg_pool2d(image[None], W // size)[0], K
    return F.interpolate(image[None], size=(size, size), mode="bilinear", antialias=True, align_corners=False)[0], K


@dataclass
class Reconstruction:
    """One image's result: ``mesh`` (camera frame) or None, the maps G_N predicted (None without G_N), the
    estimate, SDF ``queries``, timings (s) and a ``message`` when no surface was found."""

    mesh: trimesh.Trimesh | None
    estimate: Estimate
    obj_depth: np.ndarray | None
    obj_normal: np.ndarray | None
    queries: int
    seconds: dict = field(default_factory=dict)
    message: str = ""


class Reconstructor:
    """Runs G_N and G_S of ``models`` on images with their estimates (see the module docstring), on
    ``device`` ("cpu", "cuda"); the SDF queries of each level go to the network in chunks of
    :data:`chord.geometry.marching.POINT_BATCH` points."""

    def __init__(self, models: ChordModels, hand: HandModel, config: ReconConfig = ReconConfig(), device: str = "cpu"):
        self.models, self.config, self.device = models, config, torch.device(device)
        if models.gn is not None:
            models.gn.to(self.device)
        models.gs.to(self.device)
        self.hand_faces = hand.faces.numpy()
        self.renderer = PriorRenderer(models.priors)

    def cube(self, estimate: Estimate, scale: np.ndarray | None = None,
             shift: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """The grid's cube (lo, hi) around the posed prior, camera frame; the prior scaled per canonical axis by
        ``scale`` (3,) and shifted by ``shift`` (3,) m when G_S scales it (:meth:`ChordSDF.prior_scaling`)."""
        centre_can, radius = bounding_sphere(self.models.priors[estimate.category].vertices)
        if scale is not None:
            centre_can, radius = centre_can * scale + shift, radius * float(np.max(scale))
        T = estimate.T_cam_prior
        centre = T[:3, :3] @ centre_can + T[:3, 3]
        half = radius * self.config.cube_scale
        return centre - half, centre + half

    def posed_prior(self, estimate: Estimate, scale: np.ndarray, shift: np.ndarray) -> trimesh.Trimesh:
        """The category prior's mesh scaled by ``scale`` (3,) and shifted by ``shift`` (3,) m along its canonical axes,
        at ``estimate``'s prior pose (camera frame)."""
        prior = self.models.priors[estimate.category]
        T = estimate.T_cam_prior
        v = (np.asarray(prior.vertices) * scale + shift) @ T[:3, :3].T + T[:3, 3]
        return trimesh.Trimesh(v, np.asarray(prior.faces), process=False)

    def encode(self, image: torch.Tensor, K: torch.Tensor, estimate: Estimate):
        """Steps 2-3 and G_S's per-image part: ``(G_S context, G_N output or None without G_N, seconds per step)``.

        Raises:
            ValueError: a category the networks have no prior of; models without G_N whose G_S reads object maps,
                for an estimate without the true ones.
        """
        m, seconds = self.models, {}
        if estimate.category not in m.priors:
            raise ValueError(f"the weights know no {estimate.category!r} (they have {', '.join(m.categories)})")
        if m.gn is None and m.gs.config.reads_object_maps and estimate.obj_maps is None:
            raise ValueError("these weights have no G_N, and their G_S reads object depth and normal maps: give the "
                             "true maps (Estimate.obj_maps) or load a G_N")
        start = time.perf_counter()
        img, K_s = resize_image(image, K, m.image_size)
        maps = render_pose_maps(estimate.hand_vertices, self.hand_faces, self.renderer, estimate.category,
                                estimate.T_cam_prior, K_s.double().numpy(), (m.image_size, m.image_size))
        seconds["render"] = time.perf_counter() - start
        start = time.perf_counter()
        gn = obj_depth = obj_normal = None
        if m.gn is not None:
            with torch.no_grad():
                gn = m.gn(gn_sample(img, maps.hand_depth, maps.hand_normal, maps.prior_depth, maps.prior_normal,
                                    estimate.T_cam_prior).batched().to(self.device))
            obj_depth, obj_normal = gn.obj_depth[0], gn.obj_normal[0]
        seconds["gn"] = time.perf_counter() - start
        start = time.perf_counter()
        if estimate.obj_maps is not None:
            factor = image.shape[-1] // m.image_size
            if factor * m.image_size != image.shape[-1]:
                raise ValueError(f"true object maps need an image side ({image.shape[-1]}) that is a multiple of "
                                 f"the networks' {m.image_size}")
            obj_depth, obj_normal = downsample_maps(*(torch.as_tensor(np.asarray(a, np.float32))
                                                      for a in estimate.obj_maps), factor)
        with torch.no_grad():
            surface, surface_normals = hand_surface(torch.as_tensor(estimate.hand_vertices).float()[None],
                                                    self.hand_faces)
            batch = gs_sample(img, K_s, estimate.T_cam_prior, estimate.hand_transforms, estimate.joints_cam,
                              surface[0], surface_normals[0], maps.hand_depth, maps.hand_normal, estimate.category,
                              obj_depth, obj_normal, prior_depth=maps.prior_depth, prior_normal=maps.prior_normal)
            ctx = m.gs.encode(batch.batched().to(self.device))
        seconds["gs_encode"] = time.perf_counter() - start
        return ctx, gn, seconds

    def gn_maps(self, image: torch.Tensor, K: torch.Tensor, estimate: Estimate) -> tuple[np.ndarray, np.ndarray]:
        """G_N's object depth (H,W) (m, 0 off the object) at the networks' resolution for one (3,H,W) image with
        intrinsics K (3,3), the hand and prior at ``estimate``'s poses, and that resolution's intrinsics (3,3).

        Raises:
            ValueError: weights without G_N.
        """
        if self.models.gn is None:
            raise ValueError("these weights have no G_N to predict the object's maps")
        gn = self.encode(image, K, estimate)[1]
        _, K_s = resize_image(image, K, self.models.image_size)
        return gn.obj_depth[0].double().cpu().numpy(), K_s.double().numpy()

    def sdf_function(self, ctx) -> Callable[[np.ndarray], np.ndarray]:
        """G_S of one encoded image: (N,3) camera-frame points -> (N,) signed distances (m), numpy."""
        def sdf(points: np.ndarray) -> np.ndarray:
            with torch.no_grad():
                x = torch.from_numpy(points).float().to(self.device)[None]
                return self.models.gs.query(ctx, x)[0].double().cpu().numpy()

        return sdf

    def reconstruct(self, image: torch.Tensor, K: torch.Tensor, estimate: Estimate) -> Reconstruction:
        """Reconstruct the object of one (3,H,W) image (intrinsics K (3,3)) from its ``estimate``.

        Raises:
            ValueError: a category the networks have no prior of.
        """
        return self.reconstruct_many([image], [K], [estimate])[0]

    def reconstruct_many(self, images: list[torch.Tensor], Ks: list[torch.Tensor],
                         estimates: list[Estimate]) -> list[Reconstruction]:
        """Several images at once: each level of every object's grid goes to G_S as one batch.

        Raises:
            ValueError: an estimate :func:`check_estimate` refuses, or see :meth:`encode`.
        """
        for est in estimates:
            check_estimate(est)
        encoded = [self.encode(im, K, est) for im, K, est in zip(images, Ks, estimates, strict=True)]
        start = time.perf_counter()
        ctx = stack_contexts([e[0] for e in encoded])

        def sdf_many(points: list[np.ndarray]) -> list[np.ndarray]:  # padded to one (B, N_max, 3) batch, chunked
            B, n = len(points), max(len(p) for p in points)
            x = np.zeros((B, n, 3), np.float32)
            for k, p in enumerate(points):
                x[k, : len(p)] = p
            chunk = max(1, POINT_BATCH // B)
            with torch.no_grad():
                y = [self.models.gs.query(ctx, torch.from_numpy(x[:, i : i + chunk]).to(self.device)).double().cpu().numpy()
                     for i in range(0, n, chunk)]
            y = np.concatenate(y, axis=1) if y else np.zeros((B, 0))
            return [y[k, : len(p)] for k, p in enumerate(points)]

        c = self.config
        scales, shifts = self.models.gs.prior_scaling(ctx)
        boxes = [self.cube(est, scale, shift) for est, scale, shift in zip(estimates, scales, shifts, strict=True)]
        if self.models.gs.decoder is None:  # G_S is the scaled prior: its own mesh, no grid to search
            found = [CoarseToFine(self.posed_prior(est, scale, shift), queries=0, cells=0, step=0.0)
                     for est, scale, shift in zip(estimates, scales, shifts, strict=True)]
        else:
            found = extract_meshes_coarse_to_fine(sdf_many, boxes, coarse=c.coarse, levels=c.levels, margin=c.margin)
        shared = (time.perf_counter() - start) / len(images)
        results = []
        for (_, gn, seconds), est, f, (lo, hi) in zip(encoded, estimates, found, boxes, strict=True):
            seconds["gs_mesh"] = shared
            if f.mesh is not None and c.min_part > 0:
                f.mesh = trimesh.Trimesh(*drop_small_parts(f.mesh.vertices, f.mesh.faces, c.min_part), process=False)
            message = "" if f.mesh is not None else (
                f"no object surface found: G_S predicts no zero crossing in the {(hi - lo).max() * 100:.0f} cm "
                "cube around the estimated prior")
            results.append(Reconstruction(f.mesh, est, None if gn is None else gn.obj_depth[0].cpu().numpy(),
                                          None if gn is None else gn.obj_normal[0].cpu().numpy(), f.queries, seconds,
                                          message))
        return results
