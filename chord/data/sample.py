"""The sample structure every chord dataset returns, and the builder the loaders share.

A sample is a dict of torch tensors and strings (H = W = the crop size):

============== =============== =====================================================
key            shape / type    meaning
============== =============== =====================================================
image          (3,H,W) float   RGB in [0,1], the hand-centred crop
K              (3,3) float     intrinsics of ``image`` (OpenCV, pixel centres +0.5)
obj_depth      (H,W) float     object alone: camera z in metres, 0 where empty
obj_normal     (3,H,W) float   object alone: unit camera-frame normals, 0 where empty
obj_mask       (H,W) bool      object silhouette (occlusion by the hand ignored)
hand_depth     (H,W) float     hand alone (needs hand vertices, see below)
hand_normal    (3,H,W) float   hand alone
hand_mask      (H,W) bool      hand silhouette
visible        (H,W) uint8     nearest surface: 0 background, 1 object, 2 hand
hand_pose      (16,3) float    axis-angle, MANO order, root rotation in the camera frame
hand_shape     (10,) float     shape coefficients
hand_transl    (3,) float      translation (camera frame): hand(pose, shape, transl)
                               gives the hand in the camera frame
joints_cam     (21,3) float    OpenPose/OakInk-order keypoints, camera frame, metres
hand_verts_cam (V,3) float     hand vertices, camera frame (needs the hand model)
T_cam_obj      (4,4) float     object frame -> camera frame
sdf_points_obj (N,3) float     SDF sample points, object frame
sdf_points_cam (N,3) float     the same points, camera frame
sdf            (N,) float      signed distance (metres, negative inside): rigid
                               transforms keep it, so it holds in both frames
category       str             category name
instance_id    str             object instance
sample_id      str             this sample
============== =============== =====================================================

Loaders may add keys of their own, documented in their modules: ``grasp_id`` (chord's
data), ``hand_pose_pca`` (DexYCB's raw 48 PCA pose values, always present), ``hand_root_cam``
and ``hand_box`` (HO3D's evaluation split, which has no joints).

The object frame is the dataset's object-model frame: for chord's own data the category's
canonical frame (``chord.objects.categories``); for the public datasets the frame of
their object meshes. A loader without hand vertices (a public dataset whose hand is MANO,
when no MANO file is configured) leaves out ``hand_verts_cam``, ``hand_depth``,
``hand_normal``, ``hand_mask`` and ``visible`` and says so once, in a warning.
"""

from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F

from chord.geometry.camera import crop_intrinsics, hand_centred_box, project
from chord.render.maps import render_scene_maps

HAND_KEYS = ("hand_verts_cam", "hand_depth", "hand_normal", "hand_mask", "visible")


def crop_image(image: np.ndarray, K: np.ndarray, box: np.ndarray, size: int) -> tuple[np.ndarray, np.ndarray]:
    """Crop a square ``box`` out of an image, resample it to ``size`` and return its intrinsics.

    Bilinear, sampling the source at the continuous positions of the crop's pixel
    centres (so the result agrees with :func:`chord.geometry.camera.crop_intrinsics`);
    outside the source image is black.

    Args:
        image: (H,W,3) uint8 or float in [0,1].
        K: (3,3) intrinsics of ``image``.
        box: (4,) ``(x0, y0, x1, y1)`` continuous pixel coordinates.
        size: output side.
    Returns:
        (size,size,3) float32 in [0,1] and its (3,3) intrinsics.
    """
    img = np.asarray(image)
    img = img.astype(np.float32) / 255.0 if img.dtype == np.uint8 else img.astype(np.float32)
    H, W = img.shape[:2]
    x0, y0, x1, y1 = (float(b) for b in box)
    centres = (np.arange(size) + 0.5) / size
    xs = x0 + centres * (x1 - x0)
    ys = y0 + centres * (y1 - y0)
    gx, gy = np.meshgrid(2 * xs / W - 1, 2 * ys / H - 1)  # align_corners=False normalisation
    grid = torch.from_numpy(np.stack([gx, gy], -1)[None].astype(np.float32))
    src = torch.from_numpy(np.ascontiguousarray(img.transpose(2, 0, 1)))[None]
    # antialias strong downscaling: blur by the scale factor before sampling
    scale = (x1 - x0) / size
    if scale > 1.5:
        k = int(2 * round(scale / 2) + 1)
        src = F.avg_pool2d(src, k, stride=1, padding=k // 2, count_include_pad=False)
    out = F.grid_sample(src, grid, mode="bilinear", padding_mode="zeros", align_corners=False)
    return out[0].numpy().transpose(1, 2, 0), crop_intrinsics(K, box, size)


def build_sample(
    image: np.ndarray,
    K: np.ndarray,
    *,
    joints_cam: np.ndarray,
    obj_vertices: np.ndarray,
    obj_faces: np.ndarray,
    T_cam_obj: np.ndarray,
    category: str,
    instance_id: str,
    sample_id: str,
    hand_pose: np.ndarray | None = None,
    hand_shape: np.ndarray | None = None,
    hand_transl: np.ndarray | None = None,
    hand_verts_cam: np.ndarray | None = None,
    hand_faces: np.ndarray | None = None,
    sdf_points: np.ndarray | None = None,
    sdf_values: np.ndarray | None = None,
    size: int = 256,
) -> dict:
    """Assemble a sample from a full image and its annotations (all camera frame, metres).

    Crops around the hand (:func:`chord.geometry.camera.hand_centred_box` of the hand
    vertices, or the 21 joints without them, holding the object's projection), renders
    the object (and the hand, given its vertices) at the crop's intrinsics, and moves the
    object's SDF samples into the camera frame.

    Args:
        image: (H,W,3) full image, uint8 or float in [0,1]; K: (3,3) its intrinsics.
        joints_cam: (21,3) OpenPose order.
        hand_pose (16,3) camera-frame root, hand_shape (10,), hand_transl (3,): optional
            (left out of the sample when None, e.g. PCA poses without the MANO file).
        obj_vertices, obj_faces: the object mesh in its model frame; T_cam_obj (4,4).
        hand_verts_cam, hand_faces: optional hand mesh, camera frame.
        sdf_points (N,3) object frame and sdf_values (N,): optional SDF samples.
        size: crop side in pixels.
    Returns:
        The sample dict described in this module's docstring.
    """
    T_cam_obj = np.asarray(T_cam_obj, dtype=np.float64)
    obj_cam = np.asarray(obj_vertices, dtype=np.float64) @ T_cam_obj[:3, :3].T + T_cam_obj[:3, 3]
    hand_pts = joints_cam if hand_verts_cam is None else hand_verts_cam
    box = hand_centred_box(project(hand_pts, K), project(obj_cam, K))
    crop, K_crop = crop_image(image, K, box, size)
    meshes = {"object": (obj_cam, obj_faces)}
    if hand_verts_cam is not None:
        meshes["hand"] = (np.asarray(hand_verts_cam, dtype=np.float64), hand_faces)
    maps = render_scene_maps(meshes, K_crop, size, size)
    f32 = lambda a: torch.as_tensor(np.asarray(a, dtype=np.float32))  # noqa: E731
    obj = maps.layers["object"]
    sample = {
        "image": f32(crop.transpose(2, 0, 1)),
        "K": f32(K_crop),
        "obj_depth": f32(obj.depth),
        "obj_normal": f32(obj.normal.transpose(2, 0, 1)),
        "obj_mask": torch.from_numpy(obj.mask.copy()),
        "joints_cam": f32(joints_cam),
        "T_cam_obj": f32(T_cam_obj),
        "category": category,
        "instance_id": instance_id,
        "sample_id": sample_id,
    }
    for key, value in (("hand_pose", hand_pose), ("hand_shape", hand_shape), ("hand_transl", hand_transl)):
        if value is not None:
            sample[key] = f32(value).reshape(16, 3) if key == "hand_pose" else f32(value)
    if hand_verts_cam is not None:
        hand = maps.layers["hand"]
        sample.update(
            hand_verts_cam=f32(hand_verts_cam),
            hand_depth=f32(hand.depth),
            hand_normal=f32(hand.normal.transpose(2, 0, 1)),
            hand_mask=torch.from_numpy(hand.mask.copy()),
            visible=torch.from_numpy(maps.visible.copy()),  # 1 object, 2 hand (mesh order)
        )
    if sdf_points is not None:
        pts = np.asarray(sdf_points, dtype=np.float64)
        sample.update(
            sdf_points_obj=f32(pts),
            sdf_points_cam=f32(pts @ T_cam_obj[:3, :3].T + T_cam_obj[:3, 3]),
            sdf=f32(sdf_values),
        )
    return sample


def subsample_sdf(points: np.ndarray, sdf: np.ndarray, n: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """``n`` of an instance's SDF samples, drawn without replacement (with, if fewer).

    Args:
        points: (M,3); sdf: (M,); n: how many; rng: the generator (seed it per sample for
            deterministic datasets).
    Returns:
        points (n,3) and sdf (n,).
    """
    idx = rng.choice(len(points), size=n, replace=len(points) < n)
    return points[idx], sdf[idx]
