"""CHORD on a photo: hand landmarks -> hand model -> object pose -> the hand-centred crop -> G_N, G_S.

:func:`reconstruct_image` runs, for one RGB photo of a hand holding an object of a known
category (camera frame of the photo, metres):

1. the hand: MediaPipe's landmarks lifted to camera-frame keypoints and fitted by the IK
   (:mod:`chord.recon.landmarks`; a left hand is handled in the mirrored photo, chord's hand
   model being a right hand, and its meshes mirrored back at the end), or the preceding
   network's keypoints fitted by the IK, or given hand parameters (:class:`GivenHand`);
2. the object's pose: given, the preceding network's, or the category's typical grasp relative
   to the fitted wrist (:class:`chord.models.grasp_pose.GraspPose`);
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
from pathlib import Path

import numpy as np
import torch
import trimesh

from chord.data.augment import warp_image
from chord.geometry.camera import crop_intrinsics, hand_centred_box, project
from chord.hand import HandModel
from chord.io.validate import check_intrinsics, read_image
from chord.models.iknet import IKNet, keypoints_to_hand
from chord.recon.landmarks import HandLandmarker, HandLandmarks, bone_length_sum, lift_landmarks, mirror_landmarks
from chord.recon.loading import LoadedModels, networks_needed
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


@dataclass(frozen=True)
class GivenHand:
    """Hand model parameters the caller knows: ``pose`` (16,3) axis-angle, ``shape`` (num_betas,), ``transl``
    (3,) metres, camera frame (as :func:`chord.recon.pipeline.hand_estimate` takes them)."""

    pose: np.ndarray
    shape: np.ndarray
    transl: np.ndarray


HAND_SOURCES = ("landmarks", "preceding")
"""Where :func:`reconstruct_image` takes the hand from, when no :class:`GivenHand` is given."""
OBJECT_SOURCES = ("grasp", "preceding")
"""Where :func:`reconstruct_image` takes the object's pose from, when no (4,4) pose is given."""
GRASP_SOURCE = "grasp pose (the category's typical grasp relative to the fitted hand)"
_HAND_FIELDS = ("hand_vertices", "hand_transforms", "joints_cam", "hand_pose", "hand_shape", "hand_transl")


@dataclass
class PhotoReconstruction:
    """One image's result, camera frame of the image as given: ``mesh`` (None when no surface was found),
    ``hand_mesh``, ``K`` (3,3), the ``landmarks`` used (None where the hand did not come from them), whether the
    hand was ``left`` (mirrored), the crop ``box`` (x0, y0, x1, y1) in the (mirrored, for a left hand) image,
    where the object pose came from (``object_pose_source``), timings and a ``message`` when no surface was found."""

    mesh: trimesh.Trimesh | None
    hand_mesh: trimesh.Trimesh
    K: np.ndarray
    landmarks: HandLandmarks | None
    left: bool
    box: np.ndarray
    object_pose_source: str
    estimate: Estimate
    seconds: dict = field(default_factory=dict)
    message: str = ""


def source_names(hand_from: str | GivenHand, object_from: str | np.ndarray) -> tuple[str, str]:
    """``(hand source, object source)`` as :func:`chord.recon.loading.networks_needed` names them (``"given"``
    for given parameters or a given pose).

    Raises:
        ValueError: a source that is neither given nor one of :data:`HAND_SOURCES` / :data:`OBJECT_SOURCES`.
    """
    hand = "given" if isinstance(hand_from, GivenHand) else hand_from
    obj = object_from if isinstance(object_from, str) else "given"
    if hand not in ("given", *HAND_SOURCES):
        raise ValueError(f"the hand comes from {' or '.join(HAND_SOURCES)} or given parameters, not {hand!r}")
    if obj not in ("given", *OBJECT_SOURCES):
        raise ValueError(f"the object pose comes from {' or '.join(OBJECT_SOURCES)} or a given pose, not {obj!r}")
    return hand, obj


def _detect(rgb: np.ndarray, landmarker: HandLandmarker | str | Path | None) -> HandLandmarks:
    """The first hand MediaPipe finds (a landmarker, or the path of its bundle, opened for this image only).

    Raises:
        NoHandError: no hand. FileNotFoundError / ImportError / ValueError: no bundle, no mediapipe, a bad bundle.
    """
    if isinstance(landmarker, HandLandmarker):
        hands = landmarker.detect(rgb)
    else:
        with HandLandmarker(landmarker) as opened:
            hands = opened.detect(rgb)
    if not hands:
        raise NoHandError("no hand found in the photo (MediaPipe's hand landmarker saw none)")
    return hands[0]


def _preceding_estimate(models: LoadedModels, image: torch.Tensor, K: np.ndarray, category: str,
                        config) -> Estimate:
    """The preceding network's estimate on the (3,H,W) image padded to a square (its crops are square)."""
    H, W = image.shape[-2:]
    side = max(H, W)
    square = torch.zeros(3, side, side)
    square[:, :H, :W] = image
    return estimate_from_image(models.preceding, square, torch.from_numpy(K).float(), category, models.hand, config,
                               models.iknet)


def reconstruct_image(rgb: np.ndarray, category: str, reconstructor: Reconstructor, models: LoadedModels,
                      hand_from: str | GivenHand = "landmarks", object_from: str | np.ndarray = "grasp",
                      K: np.ndarray | None = None,
                      landmarker: HandLandmarker | str | Path | None = None) -> PhotoReconstruction:
    """Reconstruct the held object of an (H,W,3) uint8 RGB image (see the module docstring).

    Args:
        reconstructor: G_N and G_S with the extraction and IK settings (``reconstructor.config``).
        models: the hand model and the networks the sources need (:func:`chord.recon.loading.load_models`,
            :func:`chord.recon.loading.networks_needed`).
        hand_from: ``"landmarks"`` (MediaPipe's, fitted by the IK; a left hand is reconstructed mirrored),
            ``"preceding"`` (the preceding network's keypoints) or a :class:`GivenHand`.
        object_from: ``"grasp"`` (the category's typical grasp relative to the hand), ``"preceding"`` or a given
            (4,4) ``T_cam_obj`` (right hands only).
        K: (3,3) intrinsics (default :func:`default_intrinsics`).
        landmarker: for ``hand_from="landmarks"``: an open :class:`HandLandmarker`, or its bundle's path (None:
            the default bundle), opened for this image.
    Raises:
        NoHandError: no hand in the photo. ValueError: a category the weights do not know; an unknown source, or
        one whose network ``models`` lacks; a given pose with a left hand.
    """
    if category not in reconstructor.models.priors:
        m = reconstructor.models
        raise ValueError(f"the weights know no {category!r} (they have {', '.join(m.categories)})")
    hand_source, object_source = source_names(hand_from, object_from)
    config = reconstructor.config
    for name in sorted(networks_needed(hand_source, object_source, config.hand_pose.ik) - {"chord"}):
        if getattr(models, name.replace("-", "_")) is None:
            raise ValueError(f"the hand from {hand_source} and the object pose from {object_source} need the "
                             f"{name} network, which was not loaded")
    H, W = rgb.shape[:2]
    K = default_intrinsics(W, H) if K is None else np.asarray(K, np.float64)
    seconds, landmarks, left, K_work = {}, None, False, K
    start = time.perf_counter()
    if hand_source == "landmarks":
        landmarks = work_landmarks = _detect(rgb, landmarker)
        seconds["landmarks"] = time.perf_counter() - start
        left = not landmarks.right
        if left and object_source == "given":
            raise ValueError("a given object pose needs a right hand in the photo (a left one is reconstructed mirrored)")
        if left:
            rgb, K_work, work_landmarks = rgb[:, ::-1], mirror_intrinsics(K, W), mirror_landmarks(landmarks, W)
    image = image_tensor(rgb)
    start = time.perf_counter()
    preceding = None
    if hand_source == "landmarks":
        fields = hand_from_landmarks(work_landmarks, K_work, models.hand, config, models.iknet)
    elif hand_source == "preceding":
        preceding = _preceding_estimate(models, image, K_work, category, config)
        fields = {k: getattr(preceding, k) for k in _HAND_FIELDS}
    else:
        fields = hand_estimate(models.hand, hand_from.pose, hand_from.shape, hand_from.transl)
    if object_source == "given":
        T, source = np.asarray(object_from, np.float64), "given"
    elif object_source == "preceding":
        if preceding is None:
            preceding = _preceding_estimate(models, image, K_work, category, config)
        T = preceding.T_cam_prior
        source = "preceding network"
    else:
        T, source = models.grasp_pose.predict(fields["hand_transforms"][0], category), GRASP_SOURCE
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
