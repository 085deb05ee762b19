"""Hand keypoints on photos: MediaPipe's hand landmarker, lifted to the camera frame.

The landmarker's models come from the mediapipe 0.10.21 wheel on the package registry (newer
wheels ship none; nothing is fetched from a model hub): :func:`install_landmarker` runs
``pip download --no-deps mediapipe==0.10.21`` and packs its palm detector and full landmark
model into the uncompressed ``.task`` zip the Tasks API reads (``chord setup landmarker``).

Lifting (:func:`lift_landmarks`): MediaPipe returns 21 keypoints in the OpenPose order
chord uses, as pixels and as "world" coordinates (metres, about the hand's centre, only
roughly metric). chord scales the world keypoints so that their 20 bones add up to the hand
model's mean hand (a photo cannot tell a small near hand from a large far one), then finds
their rigid pose in the camera by PnP against the pixels (``cv2.solvePnP``, SQPnP) with the
given intrinsics; the IK then fits the hand model to those camera-frame keypoints.

chord's hand is a right hand: a left hand is reconstructed in the mirrored image and mirrored
back (:mod:`chord.recon.photo`). MediaPipe's handedness label names the hand as seen in the
image as given (checked on chord's renders: a right hand is "Right", its mirror image "Left").
"""

from __future__ import annotations

import contextlib
import os
import subprocess
import sys
import tempfile
import zipfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from chord.hand.joints import OPENPOSE_PARENTS

MODELS_WHEEL = "mediapipe==0.10.21"
"""The wheel the landmarker's models are taken from."""
BUNDLE_MEMBERS = {
    "hand_detector.tflite": "mediapipe/modules/palm_detection/palm_detection_full.tflite",
    "hand_landmarks_detector.tflite": "mediapipe/modules/hand_landmark/hand_landmark_full.tflite",
}
"""Name inside the ``.task`` bundle -> path inside the wheel."""


def default_bundle() -> Path:
    """Where the landmarker bundle lives: ``$CHORD_HAND_LANDMARKER``, else ``$XDG_CACHE_HOME/chord`` (default
    ``~/.cache/chord``) ``/hand_landmarker.task``."""
    if os.environ.get("CHORD_HAND_LANDMARKER"):
        return Path(os.environ["CHORD_HAND_LANDMARKER"])
    cache = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
    return cache / "chord" / "hand_landmarker.task"


def build_bundle(wheel: str | Path, out: str | Path) -> Path:
    """Pack the two models of a mediapipe wheel into the ``.task`` bundle ``out`` (stored, not deflated), atomically.

    Raises:
        ValueError: the file is not a wheel holding both models.
    """
    from chord.io.atomic import atomic_path

    out = Path(out)
    try:
        with zipfile.ZipFile(wheel) as whl:
            blobs = {name: whl.read(member) for name, member in BUNDLE_MEMBERS.items()}
    except (zipfile.BadZipFile, KeyError, OSError) as e:
        raise ValueError(f"{wheel}: not a mediapipe wheel with the hand models ({type(e).__name__}: {e})") from None
    out.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(out) as tmp, zipfile.ZipFile(tmp, "w", compression=zipfile.ZIP_STORED) as task:
        for name, blob in blobs.items():
            task.writestr(name, blob)
    return out


def install_landmarker(out: str | Path | None = None, log=print) -> Path:
    """Download :data:`MODELS_WHEEL` from the package registry (pip) and build the bundle at ``out``
    (default :func:`default_bundle`). Raises RuntimeError when pip cannot fetch it."""
    out = Path(out) if out is not None else default_bundle()
    with tempfile.TemporaryDirectory() as tmp:
        log(f"chord setup: pip download --no-deps {MODELS_WHEEL} (35 MB; only its two hand models are kept)")
        run = subprocess.run([sys.executable, "-m", "pip", "download", "--no-deps", "-q", "-d", tmp, MODELS_WHEEL],
                             capture_output=True, text=True)
        wheels = sorted(Path(tmp).glob("mediapipe-*.whl"))
        if run.returncode != 0 or not wheels:
            raise RuntimeError(f"pip could not download {MODELS_WHEEL}: {(run.stderr or run.stdout).strip()[-300:]}")
        build_bundle(wheels[0], out)
    log(f"chord setup: wrote {out} ({out.stat().st_size / 2**20:.1f} MB)")
    return out


@contextlib.contextmanager
def native_stderr_silenced():
    """Send what native code writes to file descriptor 2 (LiteRT's and glog's start-up lines) to
    ``/dev/null`` while the block runs; Python's own ``sys.stderr`` writes are flushed first."""
    sys.stderr.flush()
    saved = os.dup(2)
    with open(os.devnull, "wb") as null:
        os.dup2(null.fileno(), 2)
    try:
        yield
    finally:
        os.dup2(saved, 2)
        os.close(saved)


def ignore_stray_profiling_signals() -> None:
    """Ignore SIGPROF when nothing handles it (from the main thread; elsewhere a no-op).

    mediapipe 1.4's native library carries Google's CPU profiler (per-thread SIGPROF timers); once,
    in a long test process that had opened and closed several landmarkers, a SIGPROF arrived with no
    handler and its default action ended the process ("Profiling timer expired"). chord runs no
    profiler, so an unhandled SIGPROF can only be such a stray one.
    """
    import signal
    import threading

    if threading.current_thread() is threading.main_thread() and signal.getsignal(signal.SIGPROF) == signal.SIG_DFL:
        signal.signal(signal.SIGPROF, signal.SIG_IGN)


@dataclass
class HandLandmarks:
    """One detected hand: ``uv`` (21,2) pixels and ``world`` (21,3) metres (MediaPipe's, about the hand's
    centre), OpenPose order; ``right`` whether it is a right hand in the image as given; ``score`` (0-1)."""

    uv: np.ndarray
    world: np.ndarray
    right: bool
    score: float

    @property
    def box(self) -> np.ndarray:
        """(4,) the landmarks' box ``(x0, y0, x1, y1)`` in pixels."""
        return np.concatenate([self.uv.min(0), self.uv.max(0)])

    @property
    def side(self) -> str:
        """``"right"`` or ``"left"``: the hand as seen in the image as given."""
        return "right" if self.right else "left"


class HandLandmarker:
    """MediaPipe's hand landmarker on RGB images (use as a context manager, or call :meth:`close`).

    Raises:
        FileNotFoundError: no bundle (the message says to run ``chord setup landmarker``).
        ImportError: mediapipe is not installed. ValueError: the bundle is corrupt (one line naming it).
    """

    def __init__(self, bundle: str | Path | None = None, max_hands: int = 2, min_confidence: float = 0.3):
        bundle = Path(bundle) if bundle is not None else default_bundle()
        if not bundle.is_file():
            raise FileNotFoundError(f"no hand landmarker model at {bundle}: run `chord setup landmarker` once "
                                    "(it takes the models from the mediapipe 0.10.21 wheel on the package registry)")
        try:
            from mediapipe.tasks.python import BaseOptions, vision
        except ImportError:
            raise ImportError("photos need mediapipe: pip install -e '.[photo]' (or pip install mediapipe)") from None

        options = vision.HandLandmarkerOptions(base_options=BaseOptions(model_asset_path=str(bundle)),
                                               num_hands=max_hands, min_hand_detection_confidence=min_confidence,
                                               min_hand_presence_confidence=min_confidence)
        ignore_stray_profiling_signals()
        try:
            with native_stderr_silenced():
                self._landmarker = vision.HandLandmarker.create_from_options(options)
        except (RuntimeError, ValueError) as e:  # a truncated or foreign file
            raise ValueError(f"{bundle}: not a usable hand landmarker bundle ({' '.join(str(e).split())}); "
                             "run `chord setup landmarker` again") from None

    def detect(self, rgb: np.ndarray, pad_retry: float = 0.0) -> list[HandLandmarks]:
        """The hands in an (H,W,3) uint8 RGB image, most confident first (empty when none).

        ``pad_retry`` > 0: where none is found, look again in the image grown on every side by that fraction of its
        longer side, its border pixels repeated (the landmarks moved back into the image's pixels). MediaPipe's palm
        detector misses hands that fill a close-up; on the gallery's close-ups a 0.5 border found 4 of 5 that it
        missed (the README's real-photo gallery)."""
        hands = self._detect(rgb)
        if hands or pad_retry <= 0:
            return hands
        p = int(round(max(rgb.shape[:2]) * pad_retry))
        grown = np.pad(np.asarray(rgb), ((p, p), (p, p), (0, 0)), mode="edge")
        return [HandLandmarks(h.uv - p, h.world, h.right, h.score) for h in self._detect(grown)]

    def _detect(self, rgb: np.ndarray) -> list[HandLandmarks]:
        import mediapipe as mp

        H, W = rgb.shape[:2]
        with native_stderr_silenced():
            result = self._landmarker.detect(mp.Image(image_format=mp.ImageFormat.SRGB,
                                                      data=np.ascontiguousarray(rgb, dtype=np.uint8)))
        hands = []
        for image_pts, world_pts, label in zip(result.hand_landmarks, result.hand_world_landmarks, result.handedness,
                                               strict=True):
            uv = np.array([[p.x * W, p.y * H] for p in image_pts], np.float64)
            world = np.array([[p.x, p.y, p.z] for p in world_pts], np.float64)
            hands.append(HandLandmarks(uv, world, label[0].category_name == "Right", float(label[0].score)))
        return sorted(hands, key=lambda h: -h.score)

    def close(self) -> None:
        if self._landmarker is not None:
            with native_stderr_silenced():
                self._landmarker.close()
            self._landmarker = None

    def __enter__(self) -> HandLandmarker:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def bone_length_sum(keypoints: np.ndarray) -> float:
    """Sum of the 20 bone lengths of (21,3) OpenPose-order keypoints."""
    k = np.asarray(keypoints, np.float64)
    return float(sum(np.linalg.norm(k[i] - k[p]) for i, p in enumerate(OPENPOSE_PARENTS) if p >= 0))


def lift_landmarks(landmarks: HandLandmarks, K: np.ndarray, bone_sum: float) -> np.ndarray:
    """(21,3) camera-frame keypoints (m) of detected landmarks (see the module docstring).

    Args:
        K: (3,3) intrinsics of the image the landmarks are in (pixels).
        bone_sum: the hand model's :func:`bone_length_sum` (m), which fixes the scale.
    Raises:
        ValueError: PnP fails or puts the hand behind the camera.
    """
    import cv2

    world = landmarks.world * (bone_sum / bone_length_sum(landmarks.world))
    ok, rvec, tvec = cv2.solvePnP(world, landmarks.uv.astype(np.float64), np.asarray(K, np.float64), None,
                                  flags=cv2.SOLVEPNP_SQPNP)
    if ok:
        ok, rvec, tvec = cv2.solvePnP(world, landmarks.uv.astype(np.float64), np.asarray(K, np.float64), None,
                                      rvec, tvec, useExtrinsicGuess=True, flags=cv2.SOLVEPNP_ITERATIVE)
    joints = world @ cv2.Rodrigues(rvec)[0].T + tvec.reshape(1, 3) if ok else None
    if joints is None or (joints[:, 2] <= 0).any():
        raise ValueError("the detected hand keypoints have no pose in front of the camera (PnP failed)")
    return joints


def palm_frame(uv: np.ndarray, right: bool = True) -> tuple[np.ndarray, np.ndarray, float]:
    """The 2D frame of a hand in an image: ``a`` (2,) the unit vector from the wrist (keypoint 0) to the
    middle finger's MCP (keypoint 9), ``b`` (2,) its perpendicular (towards the thumb's side of a right
    hand's back, the other way for a left hand, so that one offset fits both), and ``s`` their distance
    (pixels). ``uv``: (21,2) pixels, OpenPose order."""
    uv = np.asarray(uv, np.float64)
    a = uv[9] - uv[0]
    s = float(np.linalg.norm(a))
    if s < 1e-9:
        raise ValueError("the hand's wrist and middle-finger knuckle coincide in the image")
    a = a / s
    b = np.array([-a[1], a[0]]) * (1.0 if right else -1.0)
    return a, b, s


MEDIAPIPE_OFFSETS = np.array([
    [-0.1736, -0.0383], [0.0309, 0.0876], [0.0480, -0.0908], [0.0329, -0.1074], [0.0771, 0.0876],
    [0.1200, -0.0219], [0.1414, -0.0300], [0.0898, -0.0287], [-0.0278, -0.0058], [0.0739, 0.0072],
    [0.1153, 0.0373], [0.0724, 0.0230], [-0.0007, 0.0071], [0.0504, 0.0103], [0.0886, 0.0467],
    [0.1174, 0.0245], [0.0420, -0.0298], [0.0484, 0.0389], [0.0808, 0.0356], [0.0702, 0.0217],
    [0.0275, -0.0047]])
"""(21,2) where chord's keypoints (MANO's definitions) lie relative to MediaPipe's landmarks of the same
hand, in :func:`palm_frame` units (along ``a``, along ``b``, as fractions of ``s``): the median over
correctly labelled detections on renders, where both are known. MediaPipe's wrist landmark sits about
a fifth of the wrist-to-knuckle length towards the fingers from MANO's wrist joint (the centre of the
wrist), its fingertips short of the mesh's tip vertices. Calibrated by ``benchmarks/realism.py
--calibrate`` (docs/data_format.md, "How real the renders look") on training-split renders only: 1,162
right-labelled finds in 1,500 images of the large set's train split."""


def to_chord_keypoints(uv: np.ndarray, right: bool = True, offsets: np.ndarray = MEDIAPIPE_OFFSETS) -> np.ndarray:
    """(21,2) pixels: MediaPipe landmarks ``uv`` (21,2) moved onto chord's keypoint definitions by ``offsets``
    (:data:`MEDIAPIPE_OFFSETS`); ``right`` whether the hand is read as a right hand in this image."""
    a, b, s = palm_frame(uv, right)
    offsets = np.asarray(offsets, np.float64)
    return np.asarray(uv, np.float64) + s * (offsets[:, :1] * a + offsets[:, 1:] * b)


def calibrate_offsets(detected: np.ndarray, true: np.ndarray, right: np.ndarray) -> np.ndarray:
    """(21,2) the :data:`MEDIAPIPE_OFFSETS` of paired detections: the per-keypoint median, in each detection's
    :func:`palm_frame`, of ``true - detected``. ``detected``, ``true``: (N,21,2) pixels; ``right``: (N,) bool."""
    rows = []
    for d, t, r in zip(np.asarray(detected, np.float64), np.asarray(true, np.float64), right, strict=True):
        a, b, s = palm_frame(d, bool(r))
        e = (t - d) / s
        rows.append(np.stack([e @ a, e @ b], 1))
    if not rows:
        raise ValueError("no detections to calibrate the landmark offsets on")
    return np.median(np.stack(rows), 0)


def mirror_landmarks(landmarks: HandLandmarks, width: int) -> HandLandmarks:
    """The landmarks of the horizontally mirrored image (``u -> width - u``, world ``x -> -x``), the other hand."""
    uv = landmarks.uv.copy()
    uv[:, 0] = width - uv[:, 0]
    world = landmarks.world * np.array([-1.0, 1.0, 1.0])
    return HandLandmarks(uv, world, not landmarks.right, landmarks.score)
