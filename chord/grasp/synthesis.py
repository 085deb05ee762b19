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
   the grid, and a stronger penetration weight.

Stages 1-2 use a 3 mm :class:`chord.objects.sdf_grid.SdfGrid` for speed. Angles are
projected onto the joint-limit box after every step.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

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


@dataclass
class GraspSettings:
    """Optimisation settings (iterations per stage, learning rates, loss weights)."""

    approach_iters: int = 40
    close_iters: int = 120
    settle_iters: int = 25
    lr_rot: float = 0.01
    lr_transl: float = 0.002
    lr_angles: float = 0.04
    w_penetration: float = 4.0
    w_settle_penetration: float = 20.0
    w_contact: float = 2.0
    w_palm: float = 0.5
    w_tip: float = 3.0
    w_prior: float = 10.0
    w_rotation: float = 2000.0
    w_object_penetration: float = 4.0
    n_object_points: int = 4000
    grid_spacing: float = 0.003


class HandGeometry:
    """What the optimiser needs to know about a hand model: part labels, the palm's
    contact region and its centre in the rest frame (fingers -x, back +y, thumb +z)."""

    def __init__(self, hand):
        self.hand = hand
        self.limits = joint_limits(hand)
        self.labels = hand_part_labels(hand.weights.detach().cpu().numpy())
        with torch.no_grad():
            rest = hand().vertices[0].double().cpu().numpy()
        faces = hand.faces.cpu().numpy()
        normals = np.zeros_like(rest)
        tri = rest[faces]
        fn = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        for k in range(3):
            np.add.at(normals, faces[:, k], fn)
        normals /= np.maximum(np.linalg.norm(normals, axis=1, keepdims=True), 1e-12)
        joints = hand.rest_joints()[0].double().cpu().numpy()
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


def synthesize_grasp(
    hand,
    instance: ObjectInstance,
    seed: int = 0,
    template: str | None = None,
    settings: GraspSettings | None = None,
    geometry: HandGeometry | None = None,
    grid: SdfGrid | None = None,
    exact: MeshSDF | None = None,
) -> GraspResult:
    """Synthesise one grasp of ``instance`` by ``hand`` (mean shape).

    Args:
        hand: a :class:`chord.hand.HandModel`.
        instance: the object (its category picks the templates; anchors place them).
        seed: picks the template and its random placement (same seed, same grasp).
        template: force a template by name (see :mod:`chord.grasp.templates`).
        settings: optimisation settings; geometry / grid / exact: precomputed helpers to
            reuse across grasps of the same hand / object.
    Returns:
        :class:`GraspResult` in the object's canonical frame.
    """
    get_category(instance.category)
    s = settings or GraspSettings()
    geo = geometry or HandGeometry(hand)
    keepout = instance.grasp_proxy if instance.grasp_proxy is not None else instance.mesh
    grid = grid or SdfGrid.from_mesh(keepout, spacing=s.grid_spacing)
    exact_keepout = MeshSDF(keepout)
    exact = exact or MeshSDF(instance.mesh)
    rng = np.random.default_rng([int(seed), 7])
    tpl = choose_template(instance, rng, template)

    R0 = torch.from_numpy(tpl.rotation()).float()
    t0 = torch.from_numpy(tpl.palm_target - tpl.approach * tpl.standoff).float() - R0 @ geo.palm_centre
    prior = _preshape(tpl, geo)
    fingers = prior[1:].clone().requires_grad_(True)  # the wrist row stays zero: omega turns the hand
    omega = torch.zeros(3, requires_grad=True)
    delta = torch.zeros(3, requires_grad=True)
    shape = torch.zeros(1, hand.num_betas)
    targets = {k: torch.as_tensor(v, dtype=torch.float32) for k, v in tpl.tip_targets.items()}
    contact_parts = [j for name in tpl.contact_fingers for j in FINGERS[name] if len(geo.part_ids[j])]

    surface = torch.from_numpy(
        sample_surface_points(np.asarray(keepout.vertices), np.asarray(keepout.faces), s.n_object_points, rng)
    ).float()

    def full_angles():
        return torch.cat([torch.zeros(1, 3), fingers])

    def posed():
        out = hand.articulate(anatomical_to_pose(full_angles()[None], geo.limits), shape)
        R = axis_angle_to_matrix(omega[None])[0] @ R0
        keypoints = torch.cat([out.transforms[0, :, :3, 3], out.vertices[0, hand.tip_vertex_ids]])
        return out.vertices[0] @ R.T + t0 + delta, keypoints @ R.T + t0 + delta

    def vertices():
        return posed()[0]

    def object_in_fingers(keypoints):
        """mm^2 penalty of object surface points inside the finger-bone capsules."""
        a, b = keypoints[1:16], keypoints[geo.bone_child]  # (15,3)
        ab = b - a
        t = (((surface[:, None] - a) * ab).sum(-1) / (ab * ab).sum(-1)).clamp(0, 1)  # (P,15)
        dist = (surface[:, None] - (a + t[..., None] * ab)).norm(dim=-1)
        return torch.relu((geo.bone_radius - dist) * 1000.0).pow(2).sum()

    def losses(sdf, w_pen, fingers_on):
        v, keypoints = posed()
        d = sdf(v) * 1000.0  # mm
        out = {"penetration": w_pen * torch.relu(-d).pow(2).sum(), "rotation": s.w_rotation * omega.pow(2).sum(),
               "object_in_hand": s.w_object_penetration * object_in_fingers(keypoints)}
        if fingers_on:
            con = torch.stack([torch.relu(d[geo.part_ids[j]].min()).pow(2) for j in contact_parts]).sum()
            out["contact"] = s.w_contact * con
            out["prior"] = s.w_prior * (fingers - prior[1:]).pow(2).sum()
        if tpl.palm_contact:
            out["palm"] = s.w_palm * torch.relu(d[geo.palm_ids].min()).pow(2)
        if targets:
            out["tips"] = s.w_tip * sum(
                ((v[geo.tip_ids[k]] - p) * 1000.0).pow(2).sum() for k, p in targets.items()
            )
        return out

    def run(iters, params, sdf, w_pen, fingers_on):
        opt = torch.optim.Adam(params)
        terms = {}
        for _ in range(iters):
            opt.zero_grad()
            terms = losses(sdf, w_pen, fingers_on)
            sum(terms.values()).backward()
            opt.step()
            with torch.no_grad():
                fingers.copy_(torch.maximum(torch.minimum(fingers, geo.limits.upper[1:]), geo.limits.lower[1:]))
        return {k: float(v.detach()) for k, v in terms.items()}

    rigid = [{"params": [omega], "lr": s.lr_rot}, {"params": [delta], "lr": s.lr_transl}]
    joints = [{"params": [fingers], "lr": s.lr_angles}]
    run(s.approach_iters, rigid, grid, s.w_penetration, False)
    run(s.close_iters, rigid + joints, grid, s.w_penetration, True)

    def exact_sdf(p):
        return sdf_torch(exact_keepout, p)

    final = run(s.settle_iters, rigid + joints, exact_sdf, s.w_settle_penetration, True)

    with torch.no_grad():
        v = vertices().double().numpy()
        R = axis_angle_to_matrix(omega[None])[0] @ R0
        pose = anatomical_to_pose(full_angles()[None], geo.limits)[0].clone()
        pose[0] = matrix_to_axis_angle(R[None])[0]
        J0 = hand.rest_joints(shape)[0, 0]
        transl = t0 + delta + R @ J0 - J0
    quality = grasp_quality(v, hand.faces.cpu().numpy(), geo.labels, exact)
    return GraspResult(pose.detach(), shape[0], transl.detach(), v, tpl.name, quality, int(seed), final)
