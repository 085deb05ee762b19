"""What the public-dataset loaders (OakInk, DexYCB, HO-3D, ObMan) share.

The formats themselves are documented in each loader's module; this module holds the one
implementation of what they have in common:

* categories: :data:`YCB_TO_CATEGORY` (DexYCB and HO-3D both show YCB objects),
  :data:`OTHER_CATEGORY` and :func:`resolve_categories` (the ``categories`` argument);
* MANO: :func:`resolve_mano` (``mano_path``, else ``$CHORD_MANO_PATH``, else one warning),
  :func:`rest_wrist`, :func:`hand_to_camera` and :func:`pose_hand`;
* frames and pixels: :data:`T_CV_GL`, :func:`gl_to_cv_points`, :func:`chord_intrinsics`;
* files: :func:`require_dir`, :func:`require_file`, :func:`read_rgb`, :func:`read_mesh`, :func:`as_array`,
  :func:`writable_dir`;
* per-instance SDF samples: :class:`InstanceSdf` (disk cache folder, in-memory
  :class:`LruCache`, per-index subsets), and :func:`check_index`.

Conventions (chord's): metres, OpenCV camera (x right, y down, z forward), pixel centres at
integer + 0.5, ``T_target_source`` 4x4 transforms.
"""

from __future__ import annotations

import os
import tempfile
import warnings
from collections import OrderedDict
from collections.abc import Callable, Hashable, Iterable
from pathlib import Path
from typing import TYPE_CHECKING, TypeVar

import numpy as np
import torch
import trimesh
from PIL import Image, UnidentifiedImageError

from chord.data.sample import HAND_KEYS, subsample_sdf
from chord.hand.transform import transform_hand_params
from chord.io.mesh import read_obj
from chord.objects.categories import category_names, get_category
from chord.objects.sdf import SdfSamples, cached_sdf_samples

if TYPE_CHECKING:
    from chord.hand import HandModel, HandOutput

_T = TypeVar("_T")

#: The category of objects outside chord's six (kept only with ``categories="all"``).
OTHER_CATEGORY = "other"
#: chord's six categories, in their canonical order.
CHORD_CATEGORIES: tuple[str, ...] = category_names()

#: YCB model name -> chord category (CHORD paper, supplementary, "Object Category of YCB Objects");
#: every other YCB object is :data:`OTHER_CATEGORY`.
YCB_TO_CATEGORY: dict[str, str] = {
    "002_master_chef_can": "bottle",
    "005_tomato_soup_can": "bottle",
    "006_mustard_bottle": "bottle",
    "007_tuna_fish_can": "bottle",
    "021_bleach_cleanser": "bottle",
    "003_cracker_box": "box",
    "004_sugar_box": "box",
    "008_pudding_box": "box",
    "009_gelatin_box": "box",
    "010_potted_meat_can": "box",
    "036_wood_block": "box",
    "061_foam_brick": "box",
    "025_mug": "mug",
}
#: A YCB model wider than this (m) is not in metres.
YCB_MAX_EXTENT_M = 3.0
#: Coordinates (m) beyond this are not metres (millimetres, most likely).
MAX_METRES = 10.0

#: OpenGL camera (x right, y up, z backward) -> OpenCV camera, 4x4 ``T_cv_gl``.
T_CV_GL = np.diag([1.0, -1.0, -1.0, 1.0])

#: Environment variable naming ``MANO_RIGHT.pkl`` when ``mano_path`` is not given.
MANO_ENV = "CHORD_MANO_PATH"
#: SDF samples drawn (and cached) per object instance by default.
SDF_POOL = 100_000
#: Objects (meshes, SDF samples) a loader keeps in memory by default.
CACHE_SIZE = 32


# ---------------------------------------------------------------------------------------- categories
def ycb_category(ycb_name: str) -> str:
    """chord category of a YCB model name (e.g. ``"025_mug"`` -> ``"mug"``; ``"other"`` outside the table)."""
    return YCB_TO_CATEGORY.get(ycb_name, OTHER_CATEGORY)


def ycb_model_path(models_root: str | Path, ycb_name: str) -> Path:
    """``models_root/models/<ycb_name>/textured_simple.obj``: a YCB model (metres, model frame)."""
    return Path(models_root) / "models" / ycb_name / "textured_simple.obj"


def resolve_categories(categories: str | Iterable[str] | None) -> frozenset[str]:
    """The chord categories a loader keeps, from its ``categories`` argument.

    Args:
        categories: ``None`` (chord's six), ``"all"`` (the six and ``"other"``: every object),
            one name or an iterable of names: chord categories (case, ``-`` and spaces as
            :func:`chord.objects.categories.get_category` takes them) or ``"other"``.
    Returns:
        The kept category names; a sample is kept when its category is in the set.
    Raises:
        ValueError: unknown names, listed with the choices.
    """
    if categories is None:
        return frozenset(CHORD_CATEGORIES)
    if isinstance(categories, str):
        if categories == "all":
            return frozenset((*CHORD_CATEGORIES, OTHER_CATEGORY))
        categories = [categories]
    keep, unknown = set(), []
    for name in categories:
        if str(name).strip().lower() == OTHER_CATEGORY:
            keep.add(OTHER_CATEGORY)
            continue
        try:
            keep.add(get_category(name).name)
        except ValueError:
            unknown.append(name)
    if unknown:
        raise ValueError(
            f"unknown categories {unknown}; categories must be None, 'all', or names from "
            f"{(*CHORD_CATEGORIES, OTHER_CATEGORY)}"
        )
    return frozenset(keep)


# ---------------------------------------------------------------------------------------- MANO
def resolve_mano(mano_path: str | Path | None, dataset: str, still: str, **options) -> HandModel | None:
    """The MANO model of a loader: ``mano_path``, else ``$CHORD_MANO_PATH``; None when neither is set.

    Without MANO it warns once (call it from the loader's ``__init__``, the warning points at
    the caller): ``"<dataset>: MANO is not configured (...): samples leave out <HAND_KEYS>;
    <still>"``.

    Args:
        mano_path: ``MANO_RIGHT.pkl`` or None.
        dataset: the loader's name, the warning's first word.
        still: the loader's sentence on what its samples still hold (and what else they lack).
        **options: :func:`chord.hand.load_hand_model` options the dataset's poses need
            (``use_pca``, ``num_pca_comps``, ``flat_hand_mean``).
    """
    path = mano_path if mano_path is not None else os.environ.get(MANO_ENV)
    if not path:
        warnings.warn(
            f"{dataset}: MANO is not configured (mano_path=None and ${MANO_ENV} unset): samples leave out "
            f"{', '.join(HAND_KEYS)}; {still}",
            UserWarning,
            stacklevel=3,
        )
        return None
    from chord.hand import load_hand_model

    return load_hand_model("mano", path=path, **options)


def rest_wrist(
    hand: HandModel | None, shape: np.ndarray, posed_wrist: np.ndarray | None = None, transl: np.ndarray | None = None
) -> np.ndarray:
    """(3,) MANO's rest wrist ``j0`` of ``shape``: the point the root rotation turns about.

    With ``hand`` it comes from the model. Without one it is ``posed_wrist - transl`` (the
    annotated wrist and translation, in one frame): ``hand(pose, shape, transl)`` puts the
    wrist at ``j0 + transl`` whatever the pose.
    """
    if hand is not None:
        with torch.no_grad():
            return hand.rest_joints(torch.as_tensor(shape, dtype=torch.float64)[None])[0, 0].detach().numpy()
    if posed_wrist is None or transl is None:
        raise ValueError("rest_wrist: without a hand model, pass the posed wrist and the translation")
    return np.asarray(posed_wrist, dtype=np.float64) - np.asarray(transl, dtype=np.float64)


def _batch(a) -> torch.Tensor:
    """A float64 tensor of ``a`` with a batch axis of one in front."""
    return torch.as_tensor(np.asarray(a, dtype=np.float64))[None]


def hand_to_camera(
    T_cam_src: np.ndarray, pose: np.ndarray, transl: np.ndarray, wrist_rest: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """MANO parameters annotated in a source frame, moved into the camera frame.

    Args:
        T_cam_src: (4,4) rigid source -> camera (e.g. :data:`T_CV_GL`, or ``T_cam_obj`` for a grasp frame).
        pose: (16,3) axis-angle, root rotation in the source frame.
        transl: (3,) translation in the source frame, metres.
        wrist_rest: (3,) :func:`rest_wrist` of the hand's shape.
    Returns:
        pose (16,3) with the root in the camera frame (fingers unchanged) and transl (3,).
    """
    pose = np.array(pose, dtype=np.float64).reshape(16, 3)
    root, transl_cam = transform_hand_params(_batch(T_cam_src), _batch(pose[0]), _batch(transl), _batch(wrist_rest))
    pose[0] = root[0].numpy()
    return pose, transl_cam[0].numpy()


def pose_hand(hand: HandModel, pose: np.ndarray, shape: np.ndarray, transl: np.ndarray) -> HandOutput:
    """``hand(pose, shape, transl)`` for one hand given as numpy arrays (float64, batch of one, no autograd)."""
    with torch.no_grad():
        return hand(_batch(pose), _batch(shape), _batch(transl))


# ---------------------------------------------------------------------------------------- frames, pixels
def gl_to_cv_points(points_gl: np.ndarray) -> np.ndarray:
    """(N,3) points from an OpenGL camera frame to the OpenCV camera frame (y and z negated)."""
    return np.asarray(points_gl, dtype=np.float64) * np.array([1.0, -1.0, -1.0])


def chord_intrinsics(K: np.ndarray) -> np.ndarray:
    """(3,3) float64 intrinsics in chord's pixel convention from integer-centred ones (OpenCV/RealSense).

    The toolkits put pixel centres at integers; chord puts them at integer + 0.5, so ``cx`` and
    ``cy`` move by +0.5 (focal lengths unchanged).
    """
    K = np.array(K, dtype=np.float64).reshape(3, 3)
    K[0, 2] += 0.5
    K[1, 2] += 0.5
    return K


# ---------------------------------------------------------------------------------------- files
def require_dir(path: str | Path, what: str) -> Path:
    """``path`` as a Path; FileNotFoundError ``"<path>: <what> not found"`` when it is not a folder."""
    path = Path(path)
    if not path.is_dir():
        raise FileNotFoundError(f"{path}: {what} not found")
    return path


def require_file(path: str | Path, what: str) -> Path:
    """``path`` as a Path; FileNotFoundError ``"<path>: <what> not found"`` when it is not a file."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: {what} not found")
    return path


def read_rgb(path: str | Path, size: tuple[int, int] | None = None, why: str = "") -> np.ndarray:
    """(H,W,3) uint8 RGB of an image file (converted to RGB whatever its mode; never BGR).

    Args:
        path: the image.
        size: ``(width, height)`` the image must have, or None for any.
        why: said after the wrong-size message (e.g. why the size matters).
    Raises:
        FileNotFoundError / ValueError naming ``path``: missing, unreadable, or of another size.
    """
    path = require_file(path, "image")
    try:
        with Image.open(path) as im:
            image = np.asarray(im.convert("RGB"))
    except (UnidentifiedImageError, OSError) as e:
        raise ValueError(f"{path}: not a readable image ({e})") from None
    if size is not None and image.shape[:2] != (size[1], size[0]):
        shown = f"{path}: image is {image.shape[1]}x{image.shape[0]}, expected {size[0]}x{size[1]}"
        raise ValueError(f"{shown} ({why})" if why else shown)
    return image


def read_mesh(path: str | Path, max_extent: float | None = MAX_METRES) -> trimesh.Trimesh:
    """A triangle mesh file, checked, vertices as stored (float64, ``process=False``).

    ``.obj`` is read by :func:`chord.io.mesh.read_obj` (positions and faces only, polygons
    fanned), other formats (``.ply``, ...) by trimesh.

    Args:
        path: the mesh file.
        max_extent: largest bounding-box side (m) accepted, None for no unit check.
    Raises:
        FileNotFoundError / ValueError naming ``path``: missing, unreadable, no valid
        triangles, non-finite vertices, or wider than ``max_extent`` (millimetres?).
    """
    path = require_file(path, "object mesh")
    try:
        if path.suffix.lower() == ".obj":
            V, F = read_obj(path)
        else:
            mesh = trimesh.load(path, process=False, force="mesh", skip_materials=True)
            V, F = np.asarray(mesh.vertices, dtype=np.float64), np.asarray(mesh.faces, dtype=np.int64)
    except Exception as e:  # the OBJ parser and trimesh raise many kinds on bad files
        raise ValueError(f"{path}: not a readable mesh ({e})") from None
    if len(V) == 0 or len(F) == 0 or F.min() < 0 or F.max() >= len(V):
        raise ValueError(f"{path}: no valid triangle mesh ({len(V)} vertices, {len(F)} faces)")
    if not np.isfinite(V).all():
        raise ValueError(f"{path}: non-finite vertex coordinates")
    extent = float(np.ptp(V, axis=0).max())
    if max_extent is not None and extent > max_extent:
        raise ValueError(f"{path}: {extent:.4g} units across, over {max_extent:g} m: not metres (millimetres?)")
    return trimesh.Trimesh(V, F, process=False)


def as_array(value, shape: tuple[int, ...], path: str | Path, what: str) -> np.ndarray:
    """An annotation value (numpy, list or torch tensor) as a finite float64 array of ``shape``.

    Accepted: exactly ``shape``, or the same number of values flat (``(64,)`` or ``(1,64)`` for
    ``(16,4)``, read in C order) or with other length-1 axes (``(3,1)`` for ``(3,)``,
    ``(1,21,3)`` for ``(21,3)``); not the values in another layout (``(3,21)`` for ``(21,3)``).

    Raises:
        ValueError ``"<path>: <what> ..."``: not numeric, another shape, NaN or infinite values.
    """
    if isinstance(value, torch.Tensor):
        value = value.detach().cpu().numpy()
    try:
        a = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"{path}: {what} is not numeric") from None
    squeezed = lambda s: tuple(d for d in s if d != 1)  # noqa: E731
    fits = a.size == int(np.prod(shape)) and (len(squeezed(a.shape)) <= 1 or squeezed(a.shape) == squeezed(shape))
    if a.shape != tuple(shape) and not fits:
        raise ValueError(f"{path}: {what} has shape {a.shape}, expected {tuple(shape)}")
    a = a.reshape(shape)
    if not np.isfinite(a).all():
        raise ValueError(f"{path}: {what} has NaN or infinite values")
    return a


def writable_dir(*candidates: str | Path, prefix: str) -> Path:
    """The first of ``candidates`` that can be created and written to, else a new temporary folder.

    Args:
        candidates: folders in order of preference (created with their parents).
        prefix: name prefix of the temporary folder (``tempfile.mkdtemp``) made when none is writable.
    """
    for candidate in map(Path, candidates):
        try:
            candidate.mkdir(parents=True, exist_ok=True)
            if os.access(candidate, os.W_OK):
                return candidate
        except OSError:
            pass
    return Path(tempfile.mkdtemp(prefix=prefix))


# ---------------------------------------------------------------------------------------- caches, indices
class LruCache:
    """A small least-recently-used map: :meth:`get` returns the value kept for a key, or makes and keeps it.

    Args:
        capacity: values kept at most (the least recently used goes first); None: no limit.
    """

    def __init__(self, capacity: int | None = CACHE_SIZE) -> None:
        if capacity is not None and capacity < 1:
            raise ValueError(f"capacity must be >= 1 or None, got {capacity}")
        self.capacity = capacity
        self._items: OrderedDict[Hashable, object] = OrderedDict()

    def get(self, key: Hashable, make: Callable[[], _T]) -> _T:
        """The value of ``key``, made by ``make()`` (and kept) when it is not held."""
        if key in self._items:
            self._items.move_to_end(key)
            return self._items[key]  # type: ignore[return-value]
        value = make()
        self._items[key] = value
        if self.capacity is not None and len(self._items) > self.capacity:
            self._items.popitem(last=False)
        return value

    def __contains__(self, key: Hashable) -> bool:
        return key in self._items

    def __len__(self) -> int:
        return len(self._items)


class InstanceSdf:
    """The SDF samples of a loader: ``pool`` per object instance, ``points`` of them per item.

    Each instance's samples are :func:`chord.objects.sdf.cached_sdf_samples` of its mesh with
    ``n_points=pool`` (content-addressed files in :attr:`cache_dir`), kept in an in-memory
    :class:`LruCache`; item ``index`` gets the subset
    ``subsample_sdf(..., points, np.random.default_rng((seed, index)))``, so the same seed and
    index give the same points.

    Args:
        root: the dataset folder; the cache defaults to ``root/.chord_sdf_cache``.
        points: samples per item (0: none).
        pool: samples drawn and cached per instance.
        cache: the cache folder (created); None: ``root/.chord_sdf_cache``, or
            ``<tmp>/chord_sdf_cache`` when that is not writable, or a new temporary folder.
        seed: seed of the per-item subsets.
        capacity: instances kept in memory.
    """

    def __init__(
        self,
        root: str | Path,
        points: int,
        pool: int = SDF_POOL,
        cache: str | Path | None = None,
        seed: int = 0,
        capacity: int | None = CACHE_SIZE,
    ) -> None:
        self.points, self.pool, self.seed = int(points), int(pool), int(seed)
        if self.points > 0 and self.pool < 1:
            raise ValueError(f"sdf_pool must be >= 1, got {pool}")
        self._root, self._cache = Path(root), None if cache is None else Path(cache)
        self._dir: Path | None = None
        self._samples = LruCache(capacity)

    @property
    def cache_dir(self) -> Path:
        """The folder of the cached samples (resolved, and created, on first use)."""
        if self._dir is None:
            if self._cache is not None:
                self._cache.mkdir(parents=True, exist_ok=True)
                self._dir = self._cache
            else:
                shared = Path(tempfile.gettempdir()) / "chord_sdf_cache"
                self._dir = writable_dir(self._root / ".chord_sdf_cache", shared, prefix="chord_sdf_")
        return self._dir

    def samples(self, instance_id: str, mesh: trimesh.Trimesh) -> SdfSamples:
        """All ``pool`` samples of the instance whose mesh (its model frame) is ``mesh``."""
        return self._samples.get(instance_id, lambda: cached_sdf_samples(mesh, self.cache_dir, n_points=self.pool))

    def subset(
        self, index: int, instance_id: str, mesh: trimesh.Trimesh
    ) -> tuple[np.ndarray, np.ndarray] | tuple[None, None]:
        """``points`` (N,3) object-frame points and (N,) signed distances for item ``index``; (None, None) when 0."""
        if self.points <= 0:
            return None, None
        s = self.samples(instance_id, mesh)
        return subsample_sdf(s.points, s.sdf, self.points, np.random.default_rng((self.seed, int(index))))


def check_index(index: int, length: int, dataset: str) -> int:
    """``index`` in ``range(length)``, negative ones counted from the end; IndexError naming ``dataset`` otherwise."""
    if not -length <= index < length:
        raise IndexError(f"index {index} out of range for {length} {dataset} samples")
    return int(index) % length
