"""The MANO-compatible hand layer shared by every backend.

A :class:`HandModel` is a linear-blend-skinned right hand with MANO's parameterisation:

    v_shaped = v_template + shapedirs @ shape                        (V,3)
    joints   = joint_template + joint_shapedirs @ shape              (16,3)
    v_posed  = v_shaped + posedirs @ (R(pose[1:]) - I)               (MANO only)
    vertices = sum_j weights[:, j] * A_j(pose, joints) @ v_posed + transl

``A_j`` are the skinning transforms of the kinematic tree ``parents`` (MANO order). The
open hand and exact MANO differ only in the buffers they load (``chord.hand.open_hand`` and
``chord.hand.mano``); MANO's ``J_regressor`` is folded into ``joint_template`` and
``joint_shapedirs`` at load time, which is exact because the regressor is linear.

Frames: the model frame is the hand's canonical ("world") frame; ``transl`` is added to
every output point, so ``transforms[:, j]`` is ``T_world_joint`` of joint ``j``: a rotation
equal to the joint's accumulated rotation (joint frames are axis-aligned at rest, as in
MANO) and a translation equal to the posed joint position.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn

from chord.geometry import axis_angle_to_matrix
from chord.hand import joints as J


@dataclass
class HandOutput:
    """Result of a :class:`HandModel` forward pass (B = batch size).

    Attributes:
        vertices: (B, V, 3) posed mesh vertices, metres.
        joints: (B, 21, 3) keypoints in OpenPose / OakInk order.
        transforms: (B, 16, 4, 4) world-from-joint transforms of the 16 MANO-order joints.
        pose: (B, 16, 3) the full axis-angle pose that was applied (after PCA decoding
            and adding the hand mean, where the model has them).
        shape: (B, 10) shape coefficients.
    """

    vertices: torch.Tensor
    joints: torch.Tensor
    transforms: torch.Tensor
    pose: torch.Tensor
    shape: torch.Tensor


def forward_kinematics(
    rotations: torch.Tensor, joints_rest: torch.Tensor, parents: tuple[int, ...]
) -> torch.Tensor:
    """World-from-joint transforms of a kinematic tree.

    Args:
        rotations: (..., K, 3, 3) local joint rotations (root's is the global orientation).
        joints_rest: (..., K, 3) rest joint positions.
        parents: length-K parent indices, parents before children, -1 for the root.
    Returns:
        (..., K, 4, 4) ``T_world_joint``; rotation = accumulated rotation, translation =
        posed joint position.
    """
    Rs, ts = [], []
    for k, p in enumerate(parents):
        if p < 0:
            Rs.append(rotations[..., k, :, :])
            ts.append(joints_rest[..., k, :])
        else:
            offset = joints_rest[..., k, :] - joints_rest[..., p, :]
            Rs.append(Rs[p] @ rotations[..., k, :, :])
            ts.append(ts[p] + (Rs[p] @ offset.unsqueeze(-1)).squeeze(-1))
    R = torch.stack(Rs, dim=-3)
    t = torch.stack(ts, dim=-2)
    top = torch.cat([R, t.unsqueeze(-1)], dim=-1)
    bottom = torch.zeros_like(top[..., :1, :])
    bottom[..., 0, 3] = 1.0
    return torch.cat([top, bottom], dim=-2)


def skin_points(
    points_rest: torch.Tensor,
    weights: torch.Tensor,
    transforms: torch.Tensor,
    joints_rest: torch.Tensor,
) -> torch.Tensor:
    """Linear blend skinning.

    Args:
        points_rest: (..., N, 3) points in the rest pose (shaped and pose-corrected).
        weights: (N, K) skinning weights, rows sum to one.
        transforms: (..., K, 4, 4) world-from-joint transforms.
        joints_rest: (..., K, 3) rest joint positions.
    Returns:
        (..., N, 3) posed points.
    """
    R = transforms[..., :3, :3]
    # Skinning transform A_k = T_k @ [I | -j_k]: x -> R_k x + (t_k - R_k j_k).
    t = transforms[..., :3, 3] - (R @ joints_rest.unsqueeze(-1)).squeeze(-1)
    A = torch.cat([R.flatten(-2), t], dim=-1)  # (..., K, 12)
    blended = torch.einsum("nk,...kc->...nc", weights, A)  # (..., N, 12)
    Rb = blended[..., :9].unflatten(-1, (3, 3))
    return (Rb @ points_rest.unsqueeze(-1)).squeeze(-1) + blended[..., 9:]


class HandModel(nn.Module):
    """A MANO-like right hand: LBS with shape blend shapes and optional pose blend shapes.

    Build one with :func:`chord.hand.load_hand_model`. Call it with ``pose`` (B,16,3)
    axis-angle in MANO joint order, root first (or (B, 3 + n_pca) when built with PCA:
    root axis-angle then PCA coefficients), ``shape`` (B,10) and ``transl`` (B,3).

    Attributes:
        backend: ``"open"`` or ``"mano"``.
        faces: (F, 3) long, watertight (the wrist is closed).
        parents: MANO parent indices (16,).
        joint_names, keypoint_names: MANO (16) and OpenPose (21) names.
        mano_tips_to_openpose, openpose_to_mano_tips: the 21-keypoint permutations.
    """

    joint_names = J.MANO_JOINT_NAMES
    keypoint_names = J.OPENPOSE_NAMES
    mano_tips_to_openpose = J.MANO_TIPS_TO_OPENPOSE
    openpose_to_mano_tips = J.OPENPOSE_TO_MANO_TIPS

    def __init__(
        self,
        *,
        backend: str,
        v_template: torch.Tensor,
        faces: torch.Tensor,
        weights: torch.Tensor,
        shapedirs: torch.Tensor,
        joint_template: torch.Tensor,
        joint_shapedirs: torch.Tensor,
        tip_vertex_ids: torch.Tensor,
        posedirs: torch.Tensor | None = None,
        pca_components: torch.Tensor | None = None,
        hands_mean: torch.Tensor | None = None,
        flat_hand_mean: bool = True,
        shape_mode_names: tuple[str, ...] | None = None,
        metadata: dict | None = None,
    ) -> None:
        super().__init__()
        self.backend = backend
        self.parents = J.MANO_PARENTS
        self.shape_mode_names = shape_mode_names
        self.metadata = dict(metadata or {})
        f32 = torch.float32
        self.register_buffer("v_template", v_template.to(f32))
        self.register_buffer("faces", faces.long())
        self.register_buffer("weights", weights.to(f32))
        self.register_buffer("shapedirs", shapedirs.to(f32))
        self.register_buffer("joint_template", joint_template.to(f32))
        self.register_buffer("joint_shapedirs", joint_shapedirs.to(f32))
        self.register_buffer("tip_vertex_ids", tip_vertex_ids.long())
        # posedirs: (V*3, 135) acting on the flattened (R_j - I) of joints 1..15.
        self.register_buffer("posedirs", None if posedirs is None else posedirs.to(f32))
        self.register_buffer("pca_components", None if pca_components is None else pca_components.to(f32))
        mean = torch.zeros(45) if hands_mean is None or flat_hand_mean else hands_mean.reshape(45)
        self.register_buffer("pose_mean", mean.to(f32))
        self.flat_hand_mean = flat_hand_mean

    # ---------------------------------------------------------------- properties
    @property
    def num_vertices(self) -> int:
        """V, the number of mesh vertices."""
        return int(self.v_template.shape[0])

    @property
    def num_betas(self) -> int:
        """Number of shape coefficients (10)."""
        return int(self.shapedirs.shape[-1])

    @property
    def use_pca(self) -> bool:
        """True if ``pose`` takes PCA coefficients instead of 15 finger axis-angles."""
        return self.pca_components is not None

    @property
    def pose_dim(self) -> int:
        """Per-sample size of ``pose``: 48 (16x3 axis-angle) or 3 + number of PCA components."""
        return 3 + (int(self.pca_components.shape[0]) if self.use_pca else 45)

    # ---------------------------------------------------------------- pose decoding
    def full_pose(self, pose: torch.Tensor) -> torch.Tensor:
        """Decode the model's pose input into the full axis-angle pose.

        Args:
            pose: (B,16,3) or (B,48) axis-angle, or (B, 3+n_pca) when the model uses PCA.
        Returns:
            (B,16,3) axis-angle, hand mean added where ``flat_hand_mean`` is False.
        """
        B = pose.shape[0]
        flat = pose.reshape(B, -1)
        if flat.shape[1] != self.pose_dim:
            raise ValueError(
                f"pose has {flat.shape[1]} values per sample, this {self.backend} hand expects {self.pose_dim}"
                + (" (3 root + PCA coefficients)" if self.use_pca else " (16 joints x 3 axis-angle)")
            )
        root, fingers = flat[:, :3], flat[:, 3:]
        if self.use_pca:
            fingers = fingers @ self.pca_components.to(flat.dtype)
        fingers = fingers + self.pose_mean.to(flat.dtype)
        return torch.cat([root, fingers], dim=1).reshape(B, 16, 3)

    # ---------------------------------------------------------------- core
    def _prepare(self, pose, shape, transl):
        given = [t for t in (pose, shape, transl) if t is not None]
        B = given[0].shape[0] if given else 1
        dtype = given[0].dtype if given else torch.float32
        device = self.v_template.device
        if pose is None:
            pose = torch.zeros(B, self.pose_dim, dtype=dtype, device=device)
        if shape is None:
            shape = torch.zeros(B, self.num_betas, dtype=dtype, device=device)
        if transl is None:
            transl = torch.zeros(B, 3, dtype=dtype, device=device)
        if shape.shape != (B, self.num_betas):
            raise ValueError(f"shape must be (B,{self.num_betas}) with B={B}, got {tuple(shape.shape)}")
        if transl.shape != (B, 3):
            raise ValueError(f"transl must be (B,3) with B={B}, got {tuple(transl.shape)}")
        if pose.shape[0] != B:
            raise ValueError(f"pose batch size {pose.shape[0]} differs from B={B}")
        return self.full_pose(pose), shape, transl

    def _skin(self, R: torch.Tensor, shape: torch.Tensor, transl: torch.Tensor, vertex_ids=None):
        """Transforms (B,16,4,4) and posed vertices (B,N,3) from joint rotations R (B,16,3,3)."""
        dtype = R.dtype
        joints_rest = self.rest_joints(shape)
        T = forward_kinematics(R, joints_rest, self.parents)
        ids = slice(None) if vertex_ids is None else vertex_ids
        v = self.v_template[ids].to(dtype) + torch.einsum("vck,bk->bvc", self.shapedirs[ids].to(dtype), shape)
        if self.posedirs is not None:
            eye = torch.eye(3, dtype=dtype, device=R.device)
            pose_feature = (R[:, 1:] - eye).reshape(R.shape[0], -1)  # (B,135)
            pd = self.posedirs.to(dtype).reshape(self.num_vertices, 3, -1)[ids]
            v = v + torch.einsum("vcp,bp->bvc", pd, pose_feature)
        v = skin_points(v, self.weights[ids].to(dtype), T, joints_rest)
        offset = torch.zeros_like(T)
        offset[:, :, :3, 3] = transl[:, None, :]
        return T + offset, v + transl[:, None, :]

    def keypoints_from_rotations(self, R: torch.Tensor, shape: torch.Tensor, transl: torch.Tensor) -> torch.Tensor:
        """21 OpenPose-order keypoints (B,21,3) from joint rotation matrices.

        Skins only the five fingertip vertices, so it is cheap (used by IK).

        Args:
            R: (B,16,3,3) local joint rotations, MANO order, root first.
            shape: (B,10); transl: (B,3).
        """
        T, tips = self._skin(R, shape, transl, vertex_ids=self.tip_vertex_ids)
        return J.mano_tips_to_openpose(torch.cat([T[:, :, :3, 3], tips], dim=1))

    def articulate(
        self,
        full_pose: torch.Tensor,
        shape: torch.Tensor | None = None,
        transl: torch.Tensor | None = None,
    ) -> HandOutput:
        """Forward pass from a full axis-angle pose, bypassing PCA and the hand mean.

        Args:
            full_pose: (B,16,3) axis-angle, MANO order, root first.
            shape: (B,10) or None; transl: (B,3) or None.
        Returns:
            :class:`HandOutput` (shapes as :meth:`forward`).
        """
        B, dtype, device = full_pose.shape[0], full_pose.dtype, full_pose.device
        shape = torch.zeros(B, self.num_betas, dtype=dtype, device=device) if shape is None else shape
        transl = torch.zeros(B, 3, dtype=dtype, device=device) if transl is None else transl
        R = axis_angle_to_matrix(full_pose)
        T, vertices = self._skin(R, shape, transl)
        tips = vertices[:, self.tip_vertex_ids]
        joints = J.mano_tips_to_openpose(torch.cat([T[:, :, :3, 3], tips], dim=1))
        return HandOutput(vertices=vertices, joints=joints, transforms=T, pose=full_pose, shape=shape)

    def forward(
        self,
        pose: torch.Tensor | None = None,
        shape: torch.Tensor | None = None,
        transl: torch.Tensor | None = None,
    ) -> HandOutput:
        """Posed mesh, 21 keypoints and joint transforms.

        Args:
            pose: (B,16,3) axis-angle in MANO order, root first; (B,3+n_pca) with PCA.
                Zero (flat hand, or the hand mean if ``flat_hand_mean`` is False) if omitted.
            shape: (B,10) shape coefficients; zero (mean hand) if omitted.
            transl: (B,3) translation added to every output point, metres.
        Returns:
            :class:`HandOutput` with vertices (B,V,3), joints (B,21,3) OpenPose order,
            transforms (B,16,4,4) ``T_world_joint``, pose (B,16,3), shape (B,10).
        """
        full_pose, shape, transl = self._prepare(pose, shape, transl)
        return self.articulate(full_pose, shape, transl)

    def keypoints(
        self,
        pose: torch.Tensor | None = None,
        shape: torch.Tensor | None = None,
        transl: torch.Tensor | None = None,
    ) -> torch.Tensor:
        """The 21 OpenPose-order keypoints only (skins just the 5 tip vertices: fast).

        Args / shapes as :meth:`forward`. Returns (B,21,3).
        """
        full_pose, shape, transl = self._prepare(pose, shape, transl)
        return self.keypoints_from_rotations(axis_angle_to_matrix(full_pose), shape, transl)

    def rest_joints(self, shape: torch.Tensor | None = None) -> torch.Tensor:
        """Rest (zero-pose) joint positions (B,16,3) for shapes (B,10) (default: mean shape, B=1)."""
        if shape is None:
            shape = torch.zeros(1, self.num_betas, device=self.v_template.device)
        return self.joint_template.to(shape.dtype) + torch.einsum("jck,bk->bjc", self.joint_shapedirs.to(shape.dtype), shape)

    def extra_repr(self) -> str:
        return (
            f"backend={self.backend!r}, vertices={self.num_vertices}, faces={len(self.faces)}, "
            f"betas={self.num_betas}, pca={self.use_pca}, pose_blend_shapes={self.posedirs is not None}"
        )
