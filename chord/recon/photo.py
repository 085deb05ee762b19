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

The photo's camera (given, from its EXIF, or a default guess) is :mod:`chord.recon.camera`'s.

With several hands in the photo, :func:`choose_hand` picks the one reconstructed: by default
the largest in the image (the diagonal of its landmarks' box), which in a photo of a held
object is the holding hand, nearest the camera; or the one the caller names by its index
or its side.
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
from chord.hand.fit2d import fit_image_keypoints
from chord.io.validate import read_image
from chord.models.iknet import IKNet, keypoints_to_hand
from chord.recon.camera import default_intrinsics
from chord.recon.landmarks import (
    HandLandmarker,
    HandLandmarks,
    bone_length_sum,
    lift_landmarks,
    mirror_landmarks,
    to_chord_keypoints,
)
from chord.recon.loading import LoadedModels, networks_needed
from chord.recon.pipeline import Estimate, Reconstruction, Reconstructor, estimate_from_image, hand_estimate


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
    if config.landmarks_fit == "lift":
        fit = keypoints_to_hand(torch.from_numpy(joints)[None], hand, config.hand_pose, iknet)
    else:  # the landmarks' pixels and the lift's relative depths, the wrist near the lift's depth
        uv = to_chord_keypoints(landmarks.uv) if config.landmarks_offsets else landmarks.uv
        fit = fit_image_keypoints(hand, torch.from_numpy(np.asarray(K, np.float64)),
                                  torch.from_numpy(np.asarray(uv, np.float64))[None],
                                  torch.from_numpy(joints[:, 2] - joints[0, 2])[None], protocol="camera",
                                  iterations=config.hand_pose.iterations,
                                  wrist_depth_prior=torch.tensor([float(joints[0, 2])], dtype=torch.float64),
                                  wrist_depth_sigma=config.landmarks_depth_sigma)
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
    where the object pose came from (``object_pose_source``), timings, a ``message`` when no surface was found, and
    every hand the landmarker found (``hands``, most confident first; empty where the hand did not come from the
    landmarks) with the index of the one used (``hand_index``; None likewise)."""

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
    hands: list[HandLandmarks] = field(default_factory=list)
    hand_index: int | None = None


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


HAND_SIDES = ("left", "right")
"""The sides :func:`choose_hand` can be asked for (MediaPipe's handedness, in the image as given)."""


class HandChoiceError(ValueError):
    """The hand asked for is not among those the landmarker found."""


def describe_hands(hands: list[HandLandmarks]) -> str:
    """One line naming detected hands: ``#0 right (score 0.97, box 12,30-200,240 px), #1 ...``."""
    return ", ".join(f"#{i} {h.side} (score {h.score:.2f}, box {'{:.0f},{:.0f}-{:.0f},{:.0f}'.format(*h.box)} px)"
                     for i, h in enumerate(hands))


def choose_hand(hands: list[HandLandmarks], index: int | None = None, side: str | None = None) -> int:
    """The index into ``hands`` (as the landmarker returns them, most confident first) of the hand to reconstruct:
    ``index`` when given; else, of the hands on ``side`` (``"left"`` / ``"right"``; any side when None), the
    largest in the image (its landmarks' box diagonal; the holding hand is the one nearest the camera), the more
    confident of equal ones.

    Raises:
        NoHandError: no hands. HandChoiceError: no hand ``index``, or none on ``side`` (the message names the hands
        found). ValueError: both ``index`` and ``side``, or a side that is not one of :data:`HAND_SIDES`.
    """
    if index is not None and side is not None:
        raise ValueError("choose the hand by its index or by its side, not both")
    if side is not None and side not in HAND_SIDES:
        raise ValueError(f"a hand's side is {' or '.join(HAND_SIDES)}, not {side!r}")
    if not hands:
        raise NoHandError("no hand found in the photo (MediaPipe's hand landmarker saw none)")
    found = f"MediaPipe found {len(hands)} hand{'s' if len(hands) > 1 else ''}: {describe_hands(hands)}"
    if index is not None:
        if not 0 <= index < len(hands):
            raise HandChoiceError(f"no hand #{index}: {found}")
        return index
    candidates = [i for i, h in enumerate(hands) if side is None or h.side == side]
    if not candidates:
        raise HandChoiceError(f"no {side} hand: {found}")
    size = lambda i: float(np.linalg.norm(hands[i].box[2:] - hands[i].box[:2]))  # noqa: E731
    return max(candidates, key=lambda i: (size(i), hands[i].score, -i))


def _detect(rgb: np.ndarray, landmarker: HandLandmarker | str | Path | None, pad_retry: float) -> list[HandLandmarks]:
    """The hands MediaPipe finds, most confident first (a landmarker, or the path of its bundle, opened for this
    image only; ``pad_retry``: :meth:`HandLandmarker.detect`'s).

    Raises:
        FileNotFoundError / ImportError / ValueError: no bundle, no mediapipe, a bad bundle.
    """
    if isinstance(landmarker, HandLandmarker):
        return landmarker.detect(rgb, pad_retry)
    with HandLandmarker(landmarker) as opened:
        return opened.detect(rgb, pad_retry)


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
                      K: np.ndarray | None = None, landmarker: HandLandmarker | str | Path | None = None,
                      hand_index: int | None = None, hand_side: str | None = None) -> PhotoReconstruction:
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
        hand_index, hand_side: which of several detected hands (:func:`choose_hand`; default the largest).
    Raises:
        NoHandError: no hand in the photo. HandChoiceError: no hand of that index or side. ValueError: a category
        the weights do not know; an unknown source, or one whose network ``models`` lacks; a given pose with a left
        hand; a hand index or side without ``hand_from="landmarks"``.
    """
    if category not in reconstructor.models.priors:
        m = reconstructor.models
        raise ValueError(f"the weights know no {category!r} (they have {', '.join(m.categories)})")
    hand_source, object_source = source_names(hand_from, object_from)
    if (hand_index is not None or hand_side is not None) and hand_source != "landmarks":
        raise ValueError("a hand index or side chooses among MediaPipe's hands: it needs the hand from landmarks")
    config = reconstructor.config
    for name in sorted(networks_needed(hand_source, object_source, config.hand_pose.ik) - {"chord"}):
        if getattr(models, name.replace("-", "_")) is None:
            raise ValueError(f"the hand from {hand_source} and the object pose from {object_source} need the "
                             f"{name} network, which was not loaded")
    H, W = rgb.shape[:2]
    K = default_intrinsics(W, H) if K is None else np.asarray(K, np.float64)
    seconds, landmarks, hands, chosen, left, K_work = {}, None, [], None, False, K
    start = time.perf_counter()
    if hand_source == "landmarks":
        hands = _detect(rgb, landmarker, config.landmarks_pad_retry)
        chosen = choose_hand(hands, hand_index, hand_side)
        landmarks = work_landmarks = hands[chosen]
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
                               {**seconds, **rec.seconds}, rec.message, hands, chosen)
