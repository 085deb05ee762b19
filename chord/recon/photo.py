"""CHORD on a photo: hand landmarks -> hand model -> object pose -> the hand-centred crop -> G_N, G_S.

:func:`reconstruct_photo` runs, for one RGB photo of a hand holding an object of a known
category (camera frame of the photo, metres):

1. the hand: MediaPipe's landmarks lifted to camera-frame keypoints and fitted by the IK
   (:mod:`chord.recon.landmarks`); a left hand is handled in the mirrored photo (chord's hand
   model is a right hand) and its meshes mirrored back at the end;
2. the object's pose: the preceding network's when one is given, else the category's typical
   grasp relative to the fitted wrist (:class:`chord.models.grasp_pose.GraspPose`);
3. the crop the networks were trained on: the square around the hand that holds the posed
   prior (:func:`chord.geometry.camera.hand_centred_box`), resampled to their image size;
4. G_N and G_S on the crop (:class:`chord.recon.pipeline.Reconstructor`).

Without intrinsics the camera has focal length :data:`DEFAULT_FOCAL` times the photo's longer
side and its principal point at the centre (a 32 mm lens in 35 mm-film terms; the training
renders' cameras span 0.75-1.1, phones' main cameras are about 0.75): CHORD's meshes are
only as metric as that guess, so give ``K`` when it is known.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
import torch
import trimesh

from chord.data.augment import warp_image
from chord.geometry.camera import crop_intrinsics, hand_centred_box, project
from chord.hand import HandModel
from chord.io.validate import check_intrinsics, read_image
from chord.models.grasp_pose import GraspPose
from chord.models.iknet import IKNet, keypoints_to_hand
from chord.models.preceding import PrecedingModel
from chord.recon.landmarks import HandLandmarker, HandLandmarks, bone_length_sum, lift_landmarks, mirror_landmarks
from chord.recon.pipeline import Estimate, Reconstruction, Reconstructor, estimate_from_image, hand_estimate

DEFAULT_FOCAL = 0.9
"""Focal length of a photo of unknown intrinsics, in units of its longer side."""


class NoHandError(ValueError):
    """The landmarker found no hand in the photo."""


def read_photo(path) -> np.ndarray:
    """(H,W,3) uint8 RGB of an image file, turned upright as its EXIF orientation says (phone photos);
    16-bit images are scaled to 8 bits, images over :data:`chord.io.validate.MAX_IMAGE_PIXELS` refused
    (:func:`chord.io.validate.read_image`).

    Raises:
        ValueError: ``not a readable image (<why>)``: missing, not an image, or corrupt; or a mode or size
        that is refused.
    """
    return read_image(path)


def default_intrinsics(width: int, height: int, focal: float = DEFAULT_FOCAL) -> np.ndarray:
    """(3,3) K of a ``width`` x ``height`` photo: ``f = focal * max(width, height)``, centred principal point."""
    f = focal * max(width, height)
    return np.array([[f, 0.0, width / 2], [0.0, f, height / 2], [0.0, 0.0, 1.0]])


def parse_intrinsics(text: str | None, width: int, height: int) -> np.ndarray:
    """(3,3) K from ``"fx,fy,cx,cy"`` (pixels); empty: :func:`default_intrinsics`.

    Raises:
        ValueError: not four numbers, or intrinsics :func:`chord.io.validate.check_intrinsics` refuses
        (NaN or inf, a focal length not positive or absurdly long, a principal point far outside the image).
    """
    if not (text or "").strip():
        return default_intrinsics(width, height)
    try:
        fx, fy, cx, cy = (float(v) for v in text.replace(" ", "").split(","))
    except ValueError:
        raise ValueError(f"Intrinsics must be four numbers fx,fy,cx,cy (pixels), got {text!r}.") from None
    K = np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])
    try:
        return check_intrinsics(K, width, height, name="Intrinsics")
    except ValueError as e:
        raise ValueError(f"{e} (got {text!r}).") from None


def mirror_intrinsics(K: np.ndarray, width: int) -> np.ndarray:
    """K of the horizontally mirrored image: ``u' = width - u`` for the point mirrored ``x -> -x``."""
    M = np.asarray(K, np.float64).copy()
    M[0, 2] = width - M[0, 2]
    return M


def mirror_mesh(mesh: trimesh.Trimesh) -> trimesh.Trimesh:
    """The mesh mirrored ``x -> -x`` (camera frame), faces re-wound so normals stay outward."""
    v = np.asarray(mesh.vertices) * np.array([-1.0, 1.0, 1.0])
    return trimesh.Trimesh(v, np.asarray(mesh.faces)[:, ::-1], process=False)


def hand_from_landmarks(landmarks: HandLandmarks, K: np.ndarray, hand: HandModel, config,
                        iknet: IKNet | None = None) -> dict:
    """The hand model fitted to right-hand landmarks of an image with intrinsics K (3,3): the hand fields of
    :class:`chord.recon.pipeline.Estimate` (:func:`chord.recon.pipeline.hand_estimate`). ``config``: a ReconConfig."""
    with torch.no_grad():
        mean = hand(torch.zeros(1, 16, 3), torch.zeros(1, hand.num_betas), torch.zeros(1, 3))
    joints = lift_landmarks(landmarks, K, bone_length_sum(mean.joints[0].double().numpy()))
    fit = keypoints_to_hand(torch.from_numpy(joints)[None], hand, config.hand_pose, iknet)
    return hand_estimate(hand, fit.pose[0].detach(), fit.shape[0].detach(), fit.transl[0].detach())


def crop_box(estimate: Estimate, K: np.ndarray, prior: trimesh.Trimesh) -> np.ndarray:
    """(4,) the training crop ``(x0, y0, x1, y1)`` (pixels) around the estimated hand, holding the posed prior."""
    T = estimate.T_cam_prior
    prior_cam = np.asarray(prior.vertices) @ T[:3, :3].T + T[:3, 3]
    return hand_centred_box(project(estimate.hand_vertices, K), project(prior_cam, K))


def image_tensor(rgb: np.ndarray) -> torch.Tensor:
    """(H,W,3) uint8 RGB -> (3,H,W) float in [0,1]."""
    return torch.from_numpy(np.array(rgb, dtype=np.uint8)).permute(2, 0, 1).float() / 255.0


def reconstruct_crop(reconstructor: Reconstructor, image: torch.Tensor, K: np.ndarray,
                     estimate: Estimate) -> tuple[Reconstruction, np.ndarray]:
    """G_N and G_S on the training crop of a (3,H,W) image with intrinsics K (3,3) around ``estimate``:
    the reconstruction (camera frame, which a crop does not change) and the crop box (x0, y0, x1, y1)."""
    box = crop_box(estimate, K, reconstructor.models.priors[estimate.category])
    size = reconstructor.models.image_size
    K_crop = crop_intrinsics(K, box, size)
    crop = warp_image(image, K_crop @ np.linalg.inv(K), (size, size))
    return reconstructor.reconstruct(crop, torch.from_numpy(K_crop).float(), estimate), box


@dataclass
class PhotoReconstruction:
    """One photo's result, camera frame of the photo as given: ``mesh`` (None when no surface was found),
    ``hand_mesh``, ``K`` (3,3), the ``landmarks`` used, whether the hand was ``left`` (mirrored), the crop
    ``box`` (x0, y0, x1, y1) in the (mirrored, for a left hand) photo, where the object pose came from
    (``object_pose_source``), timings and a ``message`` when no surface was found."""

    mesh: trimesh.Trimesh | None
    hand_mesh: trimesh.Trimesh
    K: np.ndarray
    landmarks: HandLandmarks
    left: bool
    box: np.ndarray
    object_pose_source: str
    estimate: Estimate
    seconds: dict = field(default_factory=dict)
    message: str = ""


def reconstruct_photo(rgb: np.ndarray, category: str, reconstructor: Reconstructor, hand: HandModel,
                      landmarker: HandLandmarker, object_pose: GraspPose | None = None,
                      preceding: PrecedingModel | None = None, K: np.ndarray | None = None,
                      iknet: IKNet | None = None, T_cam_obj: np.ndarray | None = None) -> PhotoReconstruction:
    """Reconstruct the held object of an (H,W,3) uint8 RGB photo (see the module docstring).

    Args:
        object_pose / preceding / T_cam_obj: where the object's pose comes from: the given (4,4) pose (right
            hands only), else the preceding network when given, else the grasp pose (one is required).
        K: (3,3) intrinsics (default :func:`default_intrinsics`).
    Raises:
        NoHandError: no hand in the photo. ValueError: a category the weights do not know; no pose source.
    """
    models = reconstructor.models
    if category not in models.priors:
        raise ValueError(f"the weights know no {category!r} (they have {', '.join(models.categories)})")
    if preceding is None and object_pose is None and T_cam_obj is None:
        raise ValueError("reconstruct_photo needs an object pose source: a GraspPose or a preceding network")
    H, W = rgb.shape[:2]
    K = default_intrinsics(W, H) if K is None else np.asarray(K, np.float64)
    start = time.perf_counter()
    hands = landmarker.detect(rgb)
    if not hands:
        raise NoHandError("no hand found in the photo (MediaPipe's hand landmarker saw none)")
    seconds = {"landmarks": time.perf_counter() - start}
    landmarks, left = hands[0], not hands[0].right
    if left:
        rgb, K_work, work_landmarks = rgb[:, ::-1], mirror_intrinsics(K, W), mirror_landmarks(landmarks, W)
    else:
        K_work, work_landmarks = K, landmarks
    image = image_tensor(rgb)
    start = time.perf_counter()
    config = reconstructor.config
    fields = hand_from_landmarks(work_landmarks, K_work, hand, config, iknet)
    if T_cam_obj is not None:
        if left:
            raise ValueError("a given object pose needs a right hand in the photo (a left one is reconstructed mirrored)")
        T, source = np.asarray(T_cam_obj, np.float64), "given"
    elif preceding is not None:
        side = max(H, W)
        square = torch.zeros(3, side, side)
        square[:, :H, :W] = image
        T = estimate_from_image(preceding, square, torch.from_numpy(K_work).float(), category, hand, config,
                                iknet).T_cam_prior
        source = "preceding network"
    else:
        T = object_pose.predict(fields["hand_transforms"][0], category)
        source = "grasp pose (the category's typical grasp relative to the fitted hand)"
    estimate = Estimate(category=category, T_cam_prior=T, **fields)
    seconds["estimate"] = time.perf_counter() - start
    rec, box = reconstruct_crop(reconstructor, image, K_work, estimate)
    hand_mesh = trimesh.Trimesh(estimate.hand_vertices, reconstructor.hand_faces, process=False)
    mesh = rec.mesh
    if left:
        hand_mesh = mirror_mesh(hand_mesh)
        mesh = mirror_mesh(mesh) if mesh is not None else None
    return PhotoReconstruction(mesh, hand_mesh, K, landmarks, left, box, source, estimate,
                               {**seconds, **rec.seconds}, rec.message)
