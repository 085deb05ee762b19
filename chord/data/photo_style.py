"""The generator's photo style: a grasp seen as in a photo of a hand holding an object.

Against the classic look (a floating hand over procedural wallpaper, seen from anywhere), a
photo-style view adds (``GenerateConfig.style = "photo"``, the default):

- a forearm (bare skin or a sleeve) attached to the wrist, per grasp (:mod:`chord.hand.forearm`),
  bent so that it does not pass through the object;
- a camera that looks as people take photos (:func:`chord.data.views.photo_direction`): world up
  near the image's up, the arm hanging or horizontal, never seen end-on;
- the surroundings (:mod:`chord.render.scene`): a table under the hand, a wall or a room corner,
  clutter on the table, sometimes an occluder; the hand's visible share counts those occlusions;
- photo materials (printed labels, glass-like, cardboard, wood; skin with wrap-around diffuse),
  soft shadows from sized lights, ambient occlusion, and a camera (exposure, white balance,
  depth of field, shake, vignetting, sensor noise, JPEG: :mod:`chord.render.camera_fx`).

The stored maps are those of the classic style, exactly: the hand and the object each rendered
alone, ``visible`` the nearer of the two; the forearm and the surroundings are in the RGB only.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from chord.hand.forearm import (
    ForearmSpec,
    attach_forearm,
    elbow_direction,
    sample_forearm,
    sleeve_mesh,
    wrist_opening,
    wrist_radii,
)

ARM_TRIES = 8
"""Forearm draws per grasp until one keeps out of the object (else the least penetrating is kept)."""
ARM_FREE_FROM = 0.03
"""Arm vertices nearer the wrist than this (m) may touch the object (the hand holds it there)."""


@dataclass
class Arm:
    """A grasp's forearm, object frame: the spec; ``skin`` the hand and arm as one mesh (the hand's
    vertices first, :func:`chord.hand.forearm.attach_forearm`); the optional sleeve; the wrist and the
    unit direction from it to the elbow."""

    spec: ForearmSpec
    skin: tuple[np.ndarray, np.ndarray]
    sleeve: tuple[np.ndarray, np.ndarray] | None
    wrist: np.ndarray
    elbow: np.ndarray


def build_arm(hand, shape: torch.Tensor, hand_vertices: np.ndarray, T_obj_wrist: np.ndarray,
              obj_vertices: np.ndarray, obj_faces: np.ndarray, seed: int) -> Arm:
    """The forearm of one grasp (object frame), drawn from ``seed`` until it keeps out of the object.

    Args:
        hand: the hand model; shape: (1,10) the grasp's shape; hand_vertices: (V,3) the posed hand and
            T_obj_wrist: (4,4) its root transform, object frame; obj_vertices, obj_faces: the object mesh.
    Raises:
        ValueError: the hand model's wrist is not closed by a fan (no opening to attach an arm to).
    """
    import igl

    opening = wrist_opening(hand)
    if opening is None:
        raise ValueError("the hand model's wrist has no single closing fan: the photo style cannot attach an arm")
    rng = np.random.default_rng(seed)
    radii = wrist_radii(hand, shape)
    V = np.ascontiguousarray(obj_vertices, dtype=np.float64)
    F = np.ascontiguousarray(obj_faces, dtype=np.int64)
    n_hand = len(hand_vertices)
    best, best_inside = None, np.inf
    for _ in range(ARM_TRIES):
        spec = sample_forearm(rng, radii)
        skin = attach_forearm(spec, hand_vertices, hand.faces.cpu().numpy(), opening, T_obj_wrist)
        sleeve = sleeve_mesh(spec, T_obj_wrist, phase=float(rng.uniform(0, 2 * np.pi)))
        pts = np.concatenate([skin[0][n_hand:]] + ([sleeve[0]] if sleeve is not None else []))
        far = pts[np.linalg.norm(pts - T_obj_wrist[:3, 3], axis=1) > ARM_FREE_FROM]
        inside = int((igl.fast_winding_number(V, F, np.ascontiguousarray(far)) > 0.5).sum()) if len(far) else 0
        if inside < best_inside:
            best, best_inside = (spec, skin, sleeve), inside
        if inside == 0:
            break
    spec, skin, sleeve = best
    return Arm(spec, skin, sleeve, T_obj_wrist[:3, 3].copy(), elbow_direction(spec, T_obj_wrist))


_BACKGROUND_RES = 32


def _enlarged(image: np.ndarray, res: int) -> np.ndarray:
    """(res,res,C) bilinear enlargement of a small (h,w,C) image, pixel centres aligned, edges clamped."""

    def weights(n: int) -> np.ndarray:  # (res, n): each output pixel's two input neighbours
        x = np.clip((np.arange(res) + 0.5) * n / res - 0.5, 0, n - 1)
        i = np.minimum(x.astype(int), n - 2)
        w = np.zeros((res, n))
        w[np.arange(res), i] = 1 - (x - i)
        w[np.arange(res), i + 1] += x - i
        return w

    h, w, c = image.shape
    rows = (weights(h) @ image.reshape(h, w * c)).reshape(res, w, c)  # along y first: (res, w, c)
    return np.matmul(weights(w), rows)  # then along x, one (res, w) @ (w, c) per output row: (res, res, c)


def _arm_faces(faces: np.ndarray, n_hand: int) -> np.ndarray:
    """The faces of a hand-and-arm mesh that use an arm vertex (index >= ``n_hand``)."""
    return faces[(faces >= n_hand).any(1)]


def occlusion(maps_hand_obj_depth: np.ndarray, others: list, T_cam_obj: np.ndarray, K: np.ndarray, res: int) -> np.ndarray:
    """(H,W) bool: one of ``others`` (``(vertices, faces)`` in the camera frame) lies in front of the hand
    or object surface whose depth is ``maps_hand_obj_depth`` (0 where empty).

    One any-hit query per hand or object pixel centre, from the camera to just short of the surface
    (camera rays have z = 1, so the ray parameter is the depth)."""
    from chord.render.raycast import RayScene, camera_rays

    depth = maps_hand_obj_depth.reshape(-1)
    pixels = np.flatnonzero(depth > 0)
    out = np.zeros(res * res, dtype=bool)
    if len(pixels) and others:
        rays = camera_rays(K, res, res, pixels)
        out[pixels] = RayScene(others).occluded(np.zeros_like(rays), rays, depth[pixels] * (1 - 1e-6))
    return out.reshape(res, res)


def arm_occluders(arm: Arm, T_cam_obj: np.ndarray, n_hand: int) -> list:
    """The ``(vertices, faces)`` (camera frame) of the grasp's forearm skin and sleeve: what hides the hand
    in every view of the grasp, whatever the surroundings."""
    R, t = T_cam_obj[:3, :3], T_cam_obj[:3, 3]
    out = [(arm.skin[0] @ R.T + t, _arm_faces(arm.skin[1], n_hand))]
    if arm.sleeve is not None:
        out.append((arm.sleeve[0] @ R.T + t, arm.sleeve[1]))
    return out


def photo_meshes_and_look(rng: np.random.Generator, arm: Arm, T_cam_obj: np.ndarray, up_obj: np.ndarray,
                          obj_cam: np.ndarray, obj_faces: np.ndarray, hand_cam: np.ndarray, res: int, regions=None):
    """Everything a photo-style RGB render of one view needs, camera frame.

    Args:
        arm: the grasp's :class:`Arm`; T_cam_obj: (4,4) the view; up_obj: (3,) world up, object frame;
        obj_cam, obj_faces: the object, camera frame; hand_cam: (V,3) the posed hand, camera frame;
        res: image side; regions: the hand model's :class:`chord.hand.skin_regions.SkinRegions`
            (tints palms, nails and creases).
    Returns:
        ``(meshes, look, occluders)``: the :class:`chord.render.rgb.RenderMesh` list (object, hand
        and arm as one mesh, [sleeve], surroundings), its :class:`chord.render.appearance.Look`, and
        the ``(vertices, faces)`` of the surroundings, which can hide the hand or object (the forearm and
        sleeve, which can too, are :func:`arm_occluders`).
    """
    from chord.hand.skin_regions import skin_tint
    from chord.render.appearance import (
        Look,
        sample_background,
        sample_object_material,
        sample_photo_lights,
        sample_photo_object_material,
        sample_photo_skin_material,
    )
    from chord.render.camera_fx import sample_camera
    from chord.render.rgb import RenderMesh
    from chord.render.scene import sample_surroundings

    R, t = T_cam_obj[:3, :3], T_cam_obj[:3, 3]
    T_obj_cam = np.linalg.inv(T_cam_obj)
    skin_cam = arm.skin[0] @ R.T + t  # the hand's vertices, then the arm's
    sleeve_cam = (arm.sleeve[0] @ R.T + t, arm.sleeve[1]) if arm.sleeve is not None else None
    up = R @ up_obj
    centre = 0.5 * (obj_cam.mean(0) + hand_cam.mean(0))
    wrist_cam, elbow_cam = R @ arm.wrist + t, R @ (arm.wrist + arm.spec.length * arm.elbow) + t
    arm_cam = skin_cam[len(hand_cam):]
    near_arm = arm_cam[np.linalg.norm(arm_cam - wrist_cam, axis=1) < 0.12]
    items = sample_surroundings(rng, up, centre, np.concatenate([obj_cam, hand_cam, near_arm]),
                                arm=(wrist_cam, elbow_cam))
    skin = sample_photo_skin_material(rng)
    materials = [sample_photo_object_material(rng), skin]
    tint = np.ones((len(skin_cam), 3))
    if regions is not None:
        tint[: len(hand_cam)] = skin_tint(regions, skin.base_color, rng)
    meshes = [RenderMesh(obj_cam, obj_faces, T_obj_cam),
              RenderMesh(skin_cam, arm.skin[1], T_obj_cam, vertex_tint=tint, crease_degrees=180.0)]
    occluders = []  # the surroundings' meshes; the forearm's are arm_occluders'
    if sleeve_cam is not None:
        cloth = sample_object_material(rng)
        cloth.roughness, cloth.specular = float(rng.uniform(0.7, 1.0)), 0.25
        materials.append(cloth)
        meshes.append(RenderMesh(*sleeve_cam, T_obj_cam, crease_degrees=180.0))
    for item in items:
        materials.append(item.material)
        meshes.append(RenderMesh(item.vertices, item.faces, item.T_local_cam))
        occluders.append((item.vertices, item.faces))  # a distractor or the table can hide the hand too
    lights, ambient = sample_photo_lights(rng, up, centre)
    # Walls and table fill nearly every pixel, so the smooth gradient behind them is drawn small and enlarged.
    background = _enlarged(sample_background(rng, _BACKGROUND_RES, _BACKGROUND_RES, "gradient"), res)
    look = Look(materials, lights, ambient, background, noise_seed=int(rng.integers(1 << 31)),
                ambient_occlusion=float(rng.uniform(0.6, 1.0)),
                camera=sample_camera(rng, focus=float(centre[2])), sky_up=up, sky_gradient=float(rng.uniform(0.3, 0.7)))
    return meshes, look, occluders
