"""Grasp synthesis: a category template places and pre-shapes the hand, then an optimiser
over the hand's pose (within the joint limits) and its rigid placement brings the
template's fingers into contact with the object without penetrating it.

Stages (losses in mm^2 on signed distances, see :func:`synthesize_grasp`):

1. approach -- rigid motion only, fingers at the pre-shape: the palm (for power grasps)
   or the tip targets are pulled in, penetration pushed out;
2. close -- finger angles join: each contact finger's three phalanges are pulled onto the
   surface by their closest point, tip targets pulled to their points, penetration pushed
   out, a weak prior keeps the pose near the template;
3. settle -- the same with exact distances (:class:`chord.objects.sdf.MeshSDF`) instead of
   the grid near the surface, and a stronger penetration weight.

Stages 1-2 use a 3 mm :class:`chord.objects.sdf_grid.SdfGrid` for speed. Angles are
projected onto the joint-limit box after every step.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
import torch

from chord.config import Config, setting
from chord.geometry import axis_angle_to_matrix, matrix_to_axis_angle
from chord.grasp.quality import FINGERS, GraspQuality, grasp_quality, hand_part_labels
from chord.grasp.templates import GraspTemplate, choose_template
from chord.hand import joints as J
from chord.hand.limits import anatomical_to_pose, joint_limits
from chord.objects.categories import ObjectInstance, get_category
from chord.objects.sdf import MeshSDF, sample_surface_points, sdf_torch
from chord.objects.sdf_grid import SdfGrid


@dataclass
class GraspResult:
    """A synthesised grasp, in the object's canonical frame.

    Attributes:
        pose: (16,3) full axis-angle hand pose; ``pose[0]`` is the hand's orientation in the
            object frame.
        shape: (10,) hand shape; transl: (3,) translation such that
            ``hand.articulate(pose[None], shape[None], transl[None])`` gives the grasp.
        vertices: (V,3) posed hand vertices, object frame (m).
        template: the template's name; quality: :class:`GraspQuality` (exact distances).
        seed: the seed it came from; losses: final loss terms of the settle stage.
    """

    pose: torch.Tensor
    shape: torch.Tensor
    transl: torch.Tensor
    vertices: np.ndarray
    template: str
    quality: GraspQuality
    seed: int
    losses: dict[str, float]


@dataclass(frozen=True)
class GraspSettings(Config):
    """Optimisation settings of :func:`synthesize_grasp`: iterations per stage, learning rates, loss weights."""

    approach_iters: int = setting(40, ge=0, le=100_000)
    """Adam steps of stage 1 (rigid approach, fingers at the template's pre-shape)."""
    close_iters: int = setting(120, ge=0, le=100_000)
    """Adam steps of stage 2 (finger angles join; SDF grid)."""
    settle_iters: int = setting(25, ge=0, le=100_000)
    """Adam steps of stage 3 (exact distances, stronger penetration weight)."""
    lr_rot: float = setting(0.01, gt=0)
    """Learning rate of the hand's rotation (axis-angle, rad)."""
    lr_transl: float = setting(0.002, gt=0)
    """Learning rate of the hand's translation (m)."""
    lr_angles: float = setting(0.04, gt=0)
    """Learning rate of the finger angles (rad)."""
    w_penetration: float = setting(4.0, ge=0)
    """Weight of hand vertices inside the object (mm^2), stages 1-2."""
    w_settle_penetration: float = setting(20.0, ge=0)
    """Weight of hand vertices inside the object (mm^2), stage 3."""
    w_contact: float = setting(2.0, ge=0)
    """Weight pulling each contact phalanx onto the surface by its closest vertex (mm^2)."""
    w_palm: float = setting(0.5, ge=0)
    """Weight pulling the palm onto the surface in power grasps (mm^2)."""
    w_tip: float = setting(3.0, ge=0)
    """Weight pulling template fingertips to their target points (mm^2)."""
    w_prior: float = setting(10.0, ge=0)
    """Weight keeping finger angles near the template's pre-shape (rad^2)."""
    w_rotation: float = setting(2000.0, ge=0)
    """Weight keeping the hand's rotation near the template's (rad^2)."""
    w_object_penetration: float = setting(4.0, ge=0)
    """Weight of object surface points inside the finger-bone capsules (mm^2)."""
    n_object_points: int = setting(4000, ge=1, le=1_000_000)
    """Object surface points sampled for the capsule term."""
    grid_spacing: float = setting(0.003, ge=0.0005, le=0.05)
    """Spacing of the SDF grid of stages 1-2, metres."""


SETTLE_BAND_SPACINGS = 3.0
"""Stage 3 queries exact distances for the hand vertices the grid puts within this many grid spacings of
the surface (the grid's own error is below one spacing) and keeps the grid's value for the rest."""

FAST_GRASPS = replace(GraspSettings(), approach_iters=10, close_iters=30, settle_iters=5)
"""A short optimisation for tests and smoke runs (about 5x faster, grasps less settled)."""

PRESETS = {"default": GraspSettings(), "fast": FAST_GRASPS}
"""Named grasp settings (``chord config show grasp.fast``)."""


class HandGeometry:
    """What the optimiser needs to know about a hand of one shape: part labels, the palm's
    contact region and its centre in the rest frame (fingers -x, back +y, thumb +z), the
    finger bones' capsule radii.

    Args:
        hand: a :class:`chord.hand.HandModel`.
        shape: (10,) or (1,10) shape coefficients of the hand (default: the mean hand).
    """

    def __init__(self, hand, shape: torch.Tensor | None = None):
        self.hand = hand
        dtype = hand.v_template.dtype
        self.shape = (torch.zeros(1, hand.num_betas, dtype=dtype) if shape is None
                      else torch.as_tensor(shape, dtype=dtype).reshape(1, hand.num_betas).clone())
        self.limits = joint_limits(hand)
        self.labels = hand_part_labels(hand.weights.detach().cpu().numpy())
        with torch.no_grad():
            rest = hand.articulate(torch.zeros(1, 16, 3, dtype=dtype), self.shape).vertices[0].double().cpu().numpy()
        faces = hand.faces.cpu().numpy()
        normals = np.zeros_like(rest)
        tri = rest[faces]
        fn = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        for k in range(3):
            np.add.at(normals, faces[:, k], fn)
        normals /= np.maximum(np.linalg.norm(normals, axis=1, keepdims=True), 1e-12)
        joints = hand.rest_joints(self.shape)[0].double().cpu().numpy()
        mcp_x = joints[[1, 4, 7, 10], 0].mean()
        palmar = (self.labels == 0) & (normals[:, 1] < -0.6) & (rest[:, 0] < 0.25 * mcp_x) & (rest[:, 0] > 0.9 * mcp_x)
        self.palm_ids = torch.from_numpy(np.flatnonzero(palmar))
        self.palm_centre = torch.from_numpy(rest[palmar].mean(0)).float()
        self.part_ids = {j: torch.from_numpy(np.flatnonzero(self.labels == j)) for j in range(16)}
        self.tip_ids = {name: int(hand.tip_vertex_ids[k]) for k, name in enumerate(FINGERS)}
        # Finger bones as capsules (joint -> child keypoint), radius 80% of the median distance
        # of the bone's vertices to its axis: a conservative inside of the finger's flesh.
        keypoints = np.concatenate([joints, rest[hand.tip_vertex_ids.cpu().numpy()]])
        self.bone_child = torch.tensor(J.MANO_CHILD_KEYPOINT[1:])
        radii = []
        for j in range(1, 16):
            a, b = joints[j], keypoints[J.MANO_CHILD_KEYPOINT[j]]
            v = rest[self.labels == j]
            t = np.clip((v - a) @ (b - a) / ((b - a) @ (b - a)), 0, 1)
            radii.append(0.8 * np.median(np.linalg.norm(v - (a + t[:, None] * (b - a)), axis=1)))
        self.bone_radius = torch.tensor(radii, dtype=torch.float32)


def _preshape(template: GraspTemplate, geo: HandGeometry) -> torch.Tensor:
    """(16,3) anatomical angles of the template's pre-shape."""
    lo, hi = geo.limits.lower, geo.limits.upper
    angles = torch.zeros(16, 3)
    for name, chain in FINGERS.items():
        curl = template.curl.get(name, 0.25)
        for j in chain:
            angles[j, 0] = curl * hi[j, 0]
        if name == "thumb":
            angles[chain[0], 1] = template.thumb_abduction * hi[chain[0], 1]
    return torch.maximum(torch.minimum(angles, hi), torch.where(torch.isfinite(lo), lo, angles))


def grasp_sdfs(instance: ObjectInstance, settings: GraspSettings | None = None) -> tuple[SdfGrid, MeshSDF]:
    """The SDF grid (of the grasp proxy, or the mesh) and the exact SDF (of the mesh) that
    :func:`synthesize_grasp` uses, to build once for many grasps of one instance."""
    s = settings or GraspSettings()
    keepout = instance.grasp_proxy if instance.grasp_proxy is not None else instance.mesh
    return SdfGrid.from_mesh(keepout, spacing=s.grid_spacing), MeshSDF(instance.mesh)


def synthesize_grasp(
    hand,
    instance: ObjectInstance,
    seed: int = 0,
    template: str | None = None,
    settings: GraspSettings | None = None,
    geometry: HandGeometry | None = None,
    shape: torch.Tensor | None = None,
    grid: SdfGrid | None = None,
    exact: MeshSDF | None = None,
) -> GraspResult:
    """Synthesise one grasp of ``instance`` by ``hand`` of the given ``shape``.

    Args:
        hand: a :class:`chord.hand.HandModel`.
        instance: the object (its category picks the templates; anchors place them): an
            :class:`ObjectInstance`, or an :class:`~chord.objects.canonical.ImportedMesh`, whose
            anchors are then estimated from its geometry (:mod:`chord.objects.anchors`; where that
            fails, the generic wrap).
        seed: picks the template and its random placement (same seed, same grasp).
        template: force a template by name (see :mod:`chord.grasp.templates`).
        settings: optimisation settings; geometry / grid / exact: precomputed helpers to
            reuse across grasps of the same hand / object.
        shape: (10,) hand shape coefficients (default: ``geometry``'s shape, else the mean
            hand); the template is placed and the fingers closed for this hand.
    Returns:
        :class:`GraspResult` in the object's canonical frame.
    """
    if geometry is None or (shape is not None and not torch.equal(
            torch.as_tensor(shape, dtype=geometry.shape.dtype).reshape(geometry.shape.shape), geometry.shape)):
        geometry = HandGeometry(hand, shape)
    return synthesize_grasps(hand, instance, [seed], [geometry], template, settings, grid, exact)[0]


def synthesize_grasps(
    hand,
    instance: ObjectInstance,
    seeds: list[int],
    geometries: list[HandGeometry],
    template: str | None = None,
    settings: GraspSettings | None = None,
    grid: SdfGrid | None = None,
    exact: MeshSDF | None = None,
) -> list[GraspResult]:
    """Synthesise B grasps of one object at once: grasp ``b`` from ``seeds[b]`` by the hand of
    ``geometries[b]`` (its shape), each as :func:`synthesize_grasp` makes it.

    The B optimisations run as one batch: every loss term is a sum over the grasps of terms that
    depend on that grasp's parameters alone, and Adam updates each parameter from its own
    gradient, so a grasp comes out as it would alone (up to float rounding) while the per-step
    cost of the small tensor operations is shared. Generating B = 3 grasps so takes about the
    time of 1.2 single ones (``benchmarks/grasps.py --batch``).

    Returns:
        B :class:`GraspResult`, in the order of ``seeds``.
    """
    if not isinstance(instance, ObjectInstance):  # an ImportedMesh: anchors from its geometry
        from chord.objects.anchors import imported_instance

        instance = imported_instance(instance)
    get_category(instance.category)
    if len(seeds) != len(geometries) or not seeds:
        raise ValueError(f"synthesize_grasps needs one hand geometry per seed, got {len(geometries)} for {len(seeds)}")
    s = settings or GraspSettings()
    keepout = instance.grasp_proxy if instance.grasp_proxy is not None else instance.mesh
    grid = grid or SdfGrid.from_mesh(keepout, spacing=s.grid_spacing)
    exact = exact or MeshSDF(instance.mesh)
    exact_keepout = MeshSDF(keepout) if instance.grasp_proxy is not None else exact
    B, geo0 = len(seeds), geometries[0]
    V = len(hand.v_template)
    labels = torch.from_numpy(geo0.labels.astype(np.int64))  # part labels come from the skinning weights alone
    tip_ids = torch.tensor([geo0.tip_ids[name] for name in FINGERS])

    # Per grasp: its template and object surface points, drawn from its own generator as one grasp alone draws them.
    R0, t0, prior, surface, tip_target, tip_on, contact_on, palm_on = [], [], [], [], [], [], [], []
    palm_mask = torch.zeros(B, V, dtype=torch.bool)
    templates = []
    for b, (seed, geo) in enumerate(zip(seeds, geometries, strict=True)):
        rng = np.random.default_rng([int(seed), 7])
        tpl = choose_template(instance, rng, template)
        templates.append(tpl)
        R = torch.from_numpy(tpl.rotation()).float()
        R0.append(R)
        t0.append(torch.from_numpy(tpl.palm_target - tpl.approach * tpl.standoff).float() - R @ geo.palm_centre)
        prior.append(_preshape(tpl, geo)[1:])
        tip_target.append(torch.stack([torch.as_tensor(tpl.tip_targets.get(name, np.zeros(3)), dtype=torch.float32)
                                       for name in FINGERS]))
        tip_on.append(torch.tensor([name in tpl.tip_targets for name in FINGERS]))
        parts = {j for name in tpl.contact_fingers for j in FINGERS[name] if len(geo.part_ids[j])}
        contact_on.append(torch.tensor([j in parts for j in range(16)]))
        palm_on.append(bool(tpl.palm_contact))
        palm_mask[b, geo.palm_ids] = True
        surface.append(torch.from_numpy(
            sample_surface_points(np.asarray(keepout.vertices), np.asarray(keepout.faces), s.n_object_points, rng)
        ).float())
    R0, t0, prior, surface = torch.stack(R0), torch.stack(t0), torch.stack(prior), torch.stack(surface)
    tip_target, tip_on, contact_on = torch.stack(tip_target), torch.stack(tip_on), torch.stack(contact_on)
    palm_on = torch.tensor(palm_on, dtype=torch.float32)
    shape = torch.cat([geo.shape for geo in geometries]).float()
    bone_radius = torch.stack([geo.bone_radius for geo in geometries])  # (B,15)
    bone_child = geo0.bone_child
    limits = geo0.limits  # joint limits do not depend on the shape
    lo, hi = limits.lower[1:], limits.upper[1:]

    fingers = prior.clone().requires_grad_(True)  # (B,15,3); the wrist row stays zero: omega turns the hand
    omega = torch.zeros(B, 3, requires_grad=True)
    delta = torch.zeros(B, 3, requires_grad=True)

    def full_angles():
        return torch.cat([torch.zeros(B, 1, 3), fingers], dim=1)

    rigid_hand = None  # the articulated hand while the finger angles are held (stage 1): posed once

    def articulated():
        """Hand vertices (B,V,3) and the 16 joints and 5 tips (B,21,3) in the hand's own frame."""
        if rigid_hand is not None:
            return rigid_hand
        out = hand.articulate(anatomical_to_pose(full_angles(), limits), shape)
        return out.vertices, torch.cat([out.transforms[:, :, :3, 3], out.vertices[:, hand.tip_vertex_ids]], dim=1)

    def posed():
        vertices, keypoints = articulated()
        R = axis_angle_to_matrix(omega) @ R0
        shift = (t0 + delta)[:, None]
        return vertices @ R.transpose(1, 2) + shift, keypoints @ R.transpose(1, 2) + shift

    def capsule_distance(surface_pts, a, ab):
        """Distance of points (..., 3) to the segments ``a + [0,1] ab`` (..., 3)."""
        rel = surface_pts - a
        t = ((rel * ab).sum(-1) / (ab * ab).sum(-1)).clamp(0, 1)
        return (rel - t[..., None] * ab).norm(dim=-1)

    def object_in_fingers(keypoints):
        """(B,) mm^2 penalty of object surface points inside the finger-bone capsules.

        Only the (grasp, point, bone) triples inside a capsule add to it, so they are found first without
        gradients over all B x P x 15, and the differentiable term is evaluated on those alone (the same
        value and gradient: the others are zero in both)."""
        a, b = keypoints[:, 1:16], keypoints[:, bone_child]  # (B,15,3)
        ab = b - a
        with torch.no_grad():  # a point in a capsule is within half its length plus its radius of its middle
            reach = 0.5 * ab.norm(dim=-1) + bone_radius  # (B,15)
            near = torch.cdist(surface, a + 0.5 * ab) < reach[:, None]  # (B,P,15)
            gi, pi, ji = near.nonzero(as_tuple=True)
            inside = capsule_distance(surface[gi, pi], a[gi, ji], ab[gi, ji]) < bone_radius[gi, ji]
            gi, pi, ji = gi[inside], pi[inside], ji[inside]
        dist = capsule_distance(surface[gi, pi], a[gi, ji], ab[gi, ji])
        pen = torch.relu((bone_radius[gi, ji] - dist) * 1000.0).pow(2)
        return torch.zeros(B).index_add(0, gi, pen)

    def losses(sdf, w_pen, fingers_on):
        """Per-grasp loss terms, each (B,)."""
        v, keypoints = posed()
        d = sdf(v.reshape(-1, 3)).reshape(B, V) * 1000.0  # mm
        out = {"penetration": w_pen * torch.relu(-d).pow(2).sum(1), "rotation": s.w_rotation * omega.pow(2).sum(1),
               "object_in_hand": s.w_object_penetration * object_in_fingers(keypoints)}
        if fingers_on:
            part_min = torch.full((B, 16), torch.inf).scatter_reduce(1, labels.expand(B, V), d, "amin")
            part_min = torch.where(contact_on, part_min, torch.zeros(()))
            out["contact"] = s.w_contact * torch.relu(part_min).pow(2).sum(1)
            out["prior"] = s.w_prior * (fingers - prior).pow(2).sum((1, 2))
        if palm_on.any():
            palm_d = d.masked_fill(~palm_mask, torch.inf).min(1).values
            out["palm"] = s.w_palm * palm_on * torch.relu(palm_d).pow(2)
        if tip_on.any():
            err = ((v[:, tip_ids] - tip_target) * 1000.0).pow(2).sum(-1)  # (B,5)
            out["tips"] = s.w_tip * (err * tip_on).sum(1)
        return out

    def run(iters, params, sdf, w_pen, fingers_on):
        opt = torch.optim.Adam(params)
        terms = {}
        for _ in range(iters):
            opt.zero_grad()
            terms = losses(sdf, w_pen, fingers_on)
            sum(t.sum() for t in terms.values()).backward()
            opt.step()
            with torch.no_grad():
                fingers.copy_(torch.maximum(torch.minimum(fingers, hi), lo))
        return {k: v.detach() for k, v in terms.items()}

    rigid = [{"params": [omega], "lr": s.lr_rot}, {"params": [delta], "lr": s.lr_transl}]
    joints = [{"params": [fingers], "lr": s.lr_angles}]
    with torch.no_grad():  # stage 1 moves the hand rigidly: the same articulation at every step
        rigid_hand = articulated()
    run(s.approach_iters, rigid, grid, s.w_penetration, False)
    rigid_hand = None
    run(s.close_iters, rigid + joints, grid, s.w_penetration, True)

    band = SETTLE_BAND_SPACINGS * grid.spacing

    def settle_sdf(p):
        """Exact distances where the grid says the surface is near (every term that is not zero comes from
        there: penetration, the contacts' closest points, the palm), the grid's elsewhere."""
        d = grid(p)
        near = (d.detach().abs() < band).nonzero(as_tuple=True)[0]
        if len(near) == 0:
            return d
        return d.index_put((near,), sdf_torch(exact_keepout, p[near]))

    final = run(s.settle_iters, rigid + joints, settle_sdf, s.w_settle_penetration, True)

    results = []
    with torch.no_grad():
        v_all = posed()[0].double().numpy()
        R_all = axis_angle_to_matrix(omega) @ R0
        pose_all = anatomical_to_pose(full_angles(), limits)
        for b in range(B):
            pose = pose_all[b].clone()
            pose[0] = matrix_to_axis_angle(R_all[b][None])[0]
            J0 = hand.rest_joints(shape[b:b + 1])[0, 0]
            transl = t0[b] + delta[b] + R_all[b] @ J0 - J0
            quality = grasp_quality(v_all[b], hand.faces.cpu().numpy(), geo0.labels, exact)
            results.append(GraspResult(pose.detach(), shape[b], transl.detach(), v_all[b], templates[b].name, quality,
                                       int(seeds[b]), {k: float(t[b]) for k, t in final.items()}))
    return results
