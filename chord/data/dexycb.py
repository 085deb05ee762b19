"""DexYCB (Chao et al., CVPR 2021) in the official on-disk layout of ``NVlabs/dex-ycb-toolkit``.

>>> from chord.data import DexYCB
>>> ds = DexYCB("/data/dex-ycb", "train")            # setup "s0" (the default)
>>> s = ds[0]; s["joints_cam"].shape, s["T_cam_obj"].shape, s["category"]

Layout read (verified in ``dex_ycb_toolkit/dex_ycb.py``, ``sequence_loader.py``,
``layers/mano_layer.py``, ``layers/mano_group_layer.py``, ``hpe_eval.py``,
``examples/visualize_pose.py`` and the README's label description)::

    <root>/
      <subject>/<sequence>/meta.yml        subject e.g. 20200709-subject-01, sequence e.g. 20200709_141754
      <subject>/<sequence>/pose.npz        world-frame poses of the whole sequence (not read, see below)
      <subject>/<sequence>/<serial>/color_%06d.jpg     640x480 RGB (JPEG)
      <subject>/<sequence>/<serial>/labels_%06d.npz    per-image annotations, camera frame
      calibration/intrinsics/<serial>_640x480.yml      ``color: {fx, fy, ppx, ppy}`` (pixels)
      calibration/mano_<meta['mano_calib'][0]>/mano.yml  ``betas: [10 floats]``
      models/<ycb_name>/textured_simple.obj          object model, metres, model frame

``meta.yml`` keys used: ``num_frames``, ``ycb_ids`` (YCB class ids 1..21, :data:`YCB_CLASSES`),
``ycb_grasp_ind`` (index into ``ycb_ids`` of the grasped object), ``mano_sides``
(``['right']`` or ``['left']``), ``mano_calib``. ``labels_*.npz`` keys: ``pose_y`` float32
``(num_obj,3,4)`` ``[R|t]`` object-model -> camera, one per entry of ``ycb_ids``;
``pose_m`` float32 ``(1,51)``; ``joint_3d`` float32 ``(1,21,3)``, metres, camera frame, in
the order of the toolkit's ``_MANO_JOINTS`` (wrist; thumb mcp,pip,dip,tip; index; middle;
ring; little), which is chord's OpenPose order, so no permutation is applied; ``seg`` and
``joint_2d`` are not used. The depth images are not read.

Traps handled:

* **MANO pose is PCA.** ``pose_m[0, :48]`` is 3 global (root) axis-angle values followed by
  45 PCA coefficients and ``pose_m[0, 48:51]`` the translation (metres), for manopth's
  ``ManoLayer(use_pca=True, ncomps=45, flat_hand_mean=False)`` with the subject's
  ``mano_calib`` betas (``mano_layer.py``, ``mano_group_layer.pose2pt``). The full
  axis-angle needs MANO's ``hands_components`` and ``hands_mean``: with a MANO file the
  loader decodes it with ``load_hand_model("mano", use_pca=True, num_pca_comps=45,
  flat_hand_mean=False)`` and returns ``hand_pose`` (16,3) and the hand vertices; without one
  it returns only the raw ``hand_pose_pca`` (48,) (and ``hand_shape``, ``hand_transl``) and
  warns once. ``hand_pose_pca`` is returned in both cases. The pose is in the camera frame
  (the labels are per camera), so no frame change is applied.
* **Units and frames.** ``joint_3d`` and ``pose_y`` are metres in the OpenCV camera frame
  (``hpe_eval.py`` multiplies ``joint_3d`` by 1000 for mm; ``examples/visualize_pose.py``
  flips rows 1 and 2 of ``pose_y`` and the MANO vertices to get pyrender's OpenGL camera). Object models are metres;
  a model larger than 3 m is rejected as millimetres.
* **Which object pose.** The toolkit's dataset and evaluations use the per-image
  ``labels_*.npz['pose_y']`` (3x4, camera frame), and so does this loader. The sequence's
  ``pose.npz['pose_y']`` ``(num_frames, num_obj, 7)`` holds quaternions in **(x, y, z, w)**
  order (scipy's, ``sequence_loader.py``) plus translation, in the world frame of the
  sequence's extrinsics; :func:`read_sequence_poses` reads it, reordering to chord's
  (w, x, y, z).
* **The grasped object** is ``ycb_ids[ycb_grasp_ind]`` and its pose ``pose_y[ycb_grasp_ind]``
  (an index into the sequence's object list, not a class id).
* **Right hands only.** chord is a right-hand toolkit: sequences whose ``mano_sides[0]`` is
  ``'left'`` are skipped.
* **Absent hands.** Frames whose ``joint_3d`` is all ``-1`` (no visible hand / no
  annotation, README; ``hpe_eval.py`` skips them) are skipped, and so are frames whose
  grasped object's ``pose_y`` is all zero (no pose; ``examples/visualize_pose.py`` skips
  those objects). Finding them means reading every label file of the kept sequences once;
  the result is cached per sequence and camera in ``index_cache`` (default
  ``<root>/.chord_index_cache``; delete it after changing the data).
* **Pixel centres.** The toolkit deprojects pixel ``(x, y)`` at integer coordinates
  (``sequence_loader.py``: rays ``K^-1 [x, y, 1]`` with ``x = arange(w)``), i.e. the
  RealSense/OpenCV convention of pixel centres at integers. chord puts them at
  integer + 0.5, so ``K = [[fx, 0, ppx + 0.5], [0, fy, ppy + 0.5], [0, 0, 1]]``.
* **Sequence order.** The split rules pick sequences by their position in the sorted
  listing of a subject's 100 sequence folders, so a subject folder that does not hold
  exactly 100 of them is an error (the toolkit asserts the same).

Splits (``dex_ycb.py``): setups ``s0`` (default; seen subjects, views and objects), ``s1``
(unseen subjects), ``s2`` (unseen camera views), ``s3`` (unseen grasped objects); see
:data:`SETUPS`. ``s0``: train = all 10 subjects, all 8 cameras, sequences with
``i % 5 != 4``; val = subjects 0-1, ``i % 5 == 4``; test = subjects 2-9, ``i % 5 == 4``
(``i`` the position in the sorted listing). Every frame ``0..num_frames-1`` of every camera
is a sample (the toolkit's BOP subsampling of the test split only marks targets). Samples
keep the toolkit's order (subject, sequence, camera, frame); :attr:`DexYCB.toolkit_ids`
gives each sample's index in the toolkit's ``DexYCBDataset`` (the ``image_id`` of its
evaluations).

Categories (CHORD paper, appendix table): :data:`chord.data.public.YCB_TO_CATEGORY` maps bottle:
002_master_chef_can, 005_tomato_soup_can, 006_mustard_bottle, 007_tuna_fish_can,
021_bleach_cleanser; box: 003_cracker_box, 004_sugar_box, 008_pudding_box, 009_gelatin_box,
010_potted_meat_can, 036_wood_block, 061_foam_brick; mug: 025_mug. Other objects are
category ``"other"``, kept only with ``categories="all"``. The object frame of ``T_cam_obj``
is the YCB model frame of ``textured_simple.obj`` (not chord's canonical category frame).
"""

from __future__ import annotations

import os
import zipfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
import trimesh

from chord.data import public
from chord.data.sample import build_sample
from chord.io.atomic import atomic_path

#: YCB class id -> model name (``dex_ycb.py`` ``_YCB_CLASSES``).
YCB_CLASSES: dict[int, str] = {
    1: "002_master_chef_can",
    2: "003_cracker_box",
    3: "004_sugar_box",
    4: "005_tomato_soup_can",
    5: "006_mustard_bottle",
    6: "007_tuna_fish_can",
    7: "008_pudding_box",
    8: "009_gelatin_box",
    9: "010_potted_meat_can",
    10: "011_banana",
    11: "019_pitcher_base",
    12: "021_bleach_cleanser",
    13: "024_bowl",
    14: "025_mug",
    15: "035_power_drill",
    16: "036_wood_block",
    17: "037_scissors",
    18: "040_large_marker",
    19: "051_large_clamp",
    20: "052_extra_large_clamp",
    21: "061_foam_brick",
}

#: The subject folders, in the toolkit's order (``dex_ycb.py`` ``_SUBJECTS``).
SUBJECTS: tuple[str, ...] = (
    "20200709-subject-01",
    "20200813-subject-02",
    "20200820-subject-03",
    "20200903-subject-04",
    "20200908-subject-05",
    "20200918-subject-06",
    "20200928-subject-07",
    "20201002-subject-08",
    "20201015-subject-09",
    "20201022-subject-10",
)

#: The camera serials, in the toolkit's order (``dex_ycb.py`` ``_SERIALS``).
SERIALS: tuple[str, ...] = (
    "836212060125",
    "839512060362",
    "840412060917",
    "841412060263",
    "932122060857",
    "932122060861",
    "932122061900",
    "932122062010",
)

SEQUENCES_PER_SUBJECT = 100
IMAGE_WIDTH, IMAGE_HEIGHT = 640, 480

_ALL_SUBJECTS = tuple(range(10))
_ALL_SERIALS = tuple(range(8))
_ALL_SEQUENCES = tuple(range(100))

#: (setup, split) -> (subject indices, serial indices, sequence positions) (``dex_ycb.py``).
SETUPS: dict[tuple[str, str], tuple[tuple[int, ...], tuple[int, ...], tuple[int, ...]]] = {
    ("s0", "train"): (_ALL_SUBJECTS, _ALL_SERIALS, tuple(i for i in range(100) if i % 5 != 4)),
    ("s0", "val"): ((0, 1), _ALL_SERIALS, tuple(i for i in range(100) if i % 5 == 4)),
    ("s0", "test"): ((2, 3, 4, 5, 6, 7, 8, 9), _ALL_SERIALS, tuple(i for i in range(100) if i % 5 == 4)),
    ("s1", "train"): ((0, 1, 2, 3, 4, 5, 9), _ALL_SERIALS, _ALL_SEQUENCES),
    ("s1", "val"): ((6,), _ALL_SERIALS, _ALL_SEQUENCES),
    ("s1", "test"): ((7, 8), _ALL_SERIALS, _ALL_SEQUENCES),
    ("s2", "train"): (_ALL_SUBJECTS, (0, 1, 2, 3, 4, 5), _ALL_SEQUENCES),
    ("s2", "val"): (_ALL_SUBJECTS, (6,), _ALL_SEQUENCES),
    ("s2", "test"): (_ALL_SUBJECTS, (7,), _ALL_SEQUENCES),
    ("s3", "train"): (_ALL_SUBJECTS, _ALL_SERIALS, tuple(i for i in range(100) if i // 5 not in (3, 7, 11, 15, 19))),
    ("s3", "val"): (_ALL_SUBJECTS, _ALL_SERIALS, tuple(i for i in range(100) if i // 5 in (3, 19))),
    ("s3", "test"): (_ALL_SUBJECTS, _ALL_SERIALS, tuple(i for i in range(100) if i // 5 in (7, 11, 15))),
}

_INDEX_CACHE_VERSION = 1


# ---------------------------------------------------------------------------------------- readers
def _load_yaml(path: Path) -> dict:
    try:
        import yaml
    except ImportError as e:  # pragma: no cover - PyYAML is present wherever the tests run
        raise ImportError("the DexYCB loader reads YAML files and needs PyYAML (pip install pyyaml)") from e
    if not path.is_file():
        raise FileNotFoundError(f"DexYCB file not found: {path}")
    loader = getattr(yaml, "CSafeLoader", yaml.SafeLoader)
    try:
        with open(path) as f:
            data = yaml.load(f, Loader=loader)
    except yaml.YAMLError as e:
        raise ValueError(f"{path}: not a readable YAML file ({e.__class__.__name__})") from None
    if not isinstance(data, dict):
        raise ValueError(f"{path}: expected a YAML mapping, got {type(data).__name__}")
    return data


def read_intrinsics(path: str | Path) -> np.ndarray:
    """Intrinsics of a DexYCB ``calibration/intrinsics/<serial>_640x480.yml``, in chord's convention.

    The file's ``color`` block gives ``fx, fy, ppx, ppy`` with pixel centres at integers
    (RealSense/OpenCV); chord's pixel centres are at integer + 0.5, so the principal point
    moves by +0.5.

    Returns:
        (3,3) float64 ``[[fx, 0, ppx + 0.5], [0, fy, ppy + 0.5], [0, 0, 1]]``.
    """
    path = Path(path)
    data = _load_yaml(path)
    color = data.get("color")
    if not isinstance(color, dict) or any(k not in color for k in ("fx", "fy", "ppx", "ppy")):
        raise ValueError(f"{path}: expected a 'color' block with fx, fy, ppx, ppy")
    fx, fy, ppx, ppy = (float(color[k]) for k in ("fx", "fy", "ppx", "ppy"))
    return public.chord_intrinsics([[fx, 0.0, ppx], [0.0, fy, ppy], [0.0, 0.0, 1.0]])


def read_mano_betas(path: str | Path) -> np.ndarray:
    """(10,) float64 MANO shape of a ``calibration/mano_<name>/mano.yml`` (key ``betas``)."""
    path = Path(path)
    data = _load_yaml(path)
    betas = np.asarray(data.get("betas", []), dtype=np.float64).reshape(-1)
    if betas.shape != (10,):
        raise ValueError(f"{path}: expected 'betas' with 10 values, got {betas.size}")
    return betas


def _open_npz(path: Path):
    """``np.load`` of an .npz archive (no pickles); anything else is a ValueError naming ``path``."""
    try:
        data = np.load(path, allow_pickle=False)
    except (OSError, ValueError, EOFError, zipfile.BadZipFile) as e:
        raise ValueError(f"{path}: not a readable npz file ({e})") from None
    if not isinstance(data, np.lib.npyio.NpzFile):
        raise ValueError(f"{path}: not an npz archive")
    return data


def _npz_array(data, key: str, path: Path) -> np.ndarray:
    if key not in data.files:
        raise ValueError(f"{path}: missing key {key!r} (has {sorted(data.files)})")
    try:
        return np.asarray(data[key], dtype=np.float64)
    except (OSError, ValueError, EOFError, zipfile.BadZipFile) as e:
        raise ValueError(f"{path}: cannot read {key!r} ({e})") from None


def read_label(path: str | Path, num_objects: int) -> dict[str, np.ndarray]:
    """The annotations of one ``labels_%06d.npz`` used by chord, shape-checked.

    Args:
        path: the label file.
        num_objects: ``len(meta['ycb_ids'])`` of its sequence.
    Returns:
        ``pose_y`` (num_objects,3,4) object -> camera, ``pose_m`` (51,) (3 root axis-angle,
        45 PCA coefficients, 3 translation), ``joint_3d`` (21,3) metres, camera frame; float64.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"DexYCB label file not found: {path}")
    expected = {"pose_y": (num_objects, 3, 4), "pose_m": (1, 51), "joint_3d": (1, 21, 3)}
    out = {}
    with _open_npz(path) as data:
        for key, shape in expected.items():
            value = _npz_array(data, key, path)
            if value.shape != shape:
                raise ValueError(f"{path}: {key} has shape {value.shape}, expected {shape}")
            out[key] = value
    out["pose_m"] = out["pose_m"].reshape(51)
    out["joint_3d"] = out["joint_3d"].reshape(21, 3)
    return out


def read_sequence_poses(path: str | Path) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Poses of a sequence's ``pose.npz`` (world frame of the sequence's extrinsics).

    ``pose_y`` is (num_frames, num_obj, 7): a quaternion in (x, y, z, w) order followed by the
    translation (``sequence_loader.py`` passes it to scipy's ``Rotation.from_quat``); an
    entry equal to ``[0, 0, 0, 1, 0, 0, 0]`` means no pose. ``pose_m`` is
    (num_frames, num_hands, 51) in the same layout as the labels.

    Returns:
        ``T_world_obj`` (F,O,4,4) float64 (identity where absent), ``valid`` (F,O) bool,
        ``pose_m`` (F,H,51) float64.
    """
    from chord.geometry.rotations import quaternion_to_matrix

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"DexYCB pose file not found: {path}")
    with _open_npz(path) as data:
        pose_y, pose_m = _npz_array(data, "pose_y", path), _npz_array(data, "pose_m", path)
    if pose_y.ndim != 3 or pose_y.shape[2] != 7 or pose_m.ndim != 3 or pose_m.shape[2] != 51:
        raise ValueError(f"{path}: pose_y {pose_y.shape} / pose_m {pose_m.shape}, expected (F,O,7) / (F,H,51)")
    valid = np.any(pose_y != np.array([0, 0, 0, 1, 0, 0, 0.0]), axis=2)
    q_xyzw = np.where(valid[..., None], pose_y[..., :4], np.array([0, 0, 0, 1.0]))
    q_wxyz = torch.from_numpy(q_xyzw[..., [3, 0, 1, 2]])
    T = np.tile(np.eye(4), (*pose_y.shape[:2], 1, 1))
    T[..., :3, :3] = quaternion_to_matrix(q_wxyz).numpy()
    T[..., :3, 3] = np.where(valid[..., None], pose_y[..., 4:], 0.0)
    return T, valid, pose_m


@dataclass(frozen=True)
class _Sequence:
    subject: str
    name: str
    num_frames: int
    ycb_ids: tuple[int, ...]
    grasp_ind: int
    ycb_name: str
    category: str
    betas: np.ndarray


# ---------------------------------------------------------------------------------------- dataset
class DexYCB(torch.utils.data.Dataset):
    """DexYCB images of right hands holding an object, as chord samples.

    Args:
        root: the dataset folder (``$DEX_YCB_DIR`` of the toolkit).
        split: ``"train"``, ``"val"`` or ``"test"``.
        setup: ``"s0"`` (default), ``"s1"``, ``"s2"`` or ``"s3"`` (see :data:`SETUPS`).
        size: crop side in pixels.
        sdf_points: SDF samples per item (0: no SDF keys, faster).
        sdf_cache: folder of the per-instance SDF sample cache (default
            ``<root>/.chord_sdf_cache``, or a temporary folder if that is not writable).
        sdf_pool: SDF samples generated (and cached) per object instance.
        mano_path: ``MANO_RIGHT.pkl`` (default ``$CHORD_MANO_PATH``). Without it the samples
            have no ``hand_pose`` and none of :data:`chord.data.sample.HAND_KEYS`.
        categories: see :func:`chord.data.public.resolve_categories`: None (chord's categories;
            in DexYCB the objects of :data:`chord.data.public.YCB_TO_CATEGORY`), ``"all"``
            (every object; unmapped ones are ``"other"``), a name or category names.
        seed: SDF subsampling uses ``numpy.random.default_rng((seed, index))``.
        index_cache: folder caching which frames have a hand and an object pose (default
            ``<root>/.chord_index_cache``, or a temporary folder if that is not writable).

    Each item is the sample dict of :mod:`chord.data.sample` plus ``hand_pose_pca`` (48,)
    (the raw ``pose_m[:48]``: root axis-angle and 45 PCA coefficients, camera frame).
    ``hand_shape`` is the subject's calibrated betas and ``hand_transl`` ``pose_m[48:51]``;
    with MANO, ``hand(hand_pose_pca, hand_shape, hand_transl)`` of a PCA-45,
    non-flat-mean MANO gives the hand in the camera frame.
    """

    def __init__(
        self,
        root: str | Path,
        split: str = "train",
        *,
        setup: str = "s0",
        size: int = 256,
        sdf_points: int = 2048,
        sdf_cache: str | Path | None = None,
        sdf_pool: int = public.SDF_POOL,
        mano_path: str | Path | None = None,
        categories: str | list[str] | tuple[str, ...] | None = None,
        seed: int = 0,
        index_cache: str | Path | None = None,
    ) -> None:
        self.root = public.require_dir(root, "DexYCB root folder")
        if (setup, split) not in SETUPS:
            setups = sorted({s for s, _ in SETUPS})
            raise ValueError(f"unknown DexYCB setup/split {setup!r}/{split!r}; setups {setups}, splits train/val/test")
        self.setup, self.split = setup, split
        self.size, self.sdf_points, self.sdf_pool, self.seed = int(size), int(sdf_points), int(sdf_pool), int(seed)
        self._categories = public.resolve_categories(categories)
        self._index_cache = (
            Path(index_cache)
            if index_cache is not None
            else public.writable_dir(self.root / ".chord_index_cache", prefix="chord_dexycb_index_")
        )

        subject_ind, serial_ind, sequence_pos = SETUPS[(setup, split)]
        self.serials = tuple(SERIALS[i] for i in serial_ind)
        intr_dir = self.root / "calibration" / "intrinsics"
        self._K = {s: read_intrinsics(intr_dir / f"{s}_{IMAGE_WIDTH}x{IMAGE_HEIGHT}.yml") for s in self.serials}

        self._sequences: list[_Sequence] = []
        rows: list[np.ndarray] = []
        betas_cache: dict[str, np.ndarray] = {}
        toolkit_offset = 0
        for subject in (SUBJECTS[i] for i in subject_ind):
            listing = self._list_sequences(subject)
            for name in (listing[p] for p in sequence_pos):
                meta_path = self.root / subject / name / "meta.yml"
                meta = self._read_meta(meta_path)
                n_frames = meta["num_frames"]
                seq = self._make_sequence(subject, name, meta, meta_path, betas_cache)
                if seq is not None:
                    s = len(self._sequences)
                    self._sequences.append(seq)
                    for c, serial in enumerate(self.serials):
                        valid = self._valid_frames(seq, serial)
                        frames = np.nonzero(valid)[0]
                        ids = toolkit_offset + c * n_frames + frames
                        rows.append(np.stack([np.full_like(frames, s), np.full_like(frames, c), frames, ids], 1))
                toolkit_offset += len(self.serials) * n_frames
        index = np.concatenate(rows) if rows else np.zeros((0, 4), dtype=np.int64)
        self._index = index[:, :3].astype(np.int64)
        #: (N,) index of each sample in the toolkit's ``DexYCBDataset(setup, split)``.
        self.toolkit_ids = index[:, 3].astype(np.int64)

        self.hand = public.resolve_mano(
            mano_path,
            "DexYCB",
            "DexYCB stores PCA hand poses, so they carry the raw 'hand_pose_pca' (48,), hand_shape and "
            "hand_transl but no decoded 'hand_pose'",
            use_pca=True,
            num_pca_comps=45,
            flat_hand_mean=False,
        )
        self._meshes = public.LruCache()
        self._sdf = public.InstanceSdf(self.root, sdf_points, sdf_pool, sdf_cache, seed)

    # ------------------------------------------------------------------ index construction
    def _list_sequences(self, subject: str) -> list[str]:
        sdir = self.root / subject
        if not sdir.is_dir():
            raise FileNotFoundError(f"DexYCB subject folder not found: {sdir}")
        with os.scandir(sdir) as entries:
            names = sorted(e.name for e in entries if e.is_dir() and not e.name.startswith("."))
        if len(names) != SEQUENCES_PER_SUBJECT:
            raise ValueError(
                f"{sdir}: expected the {SEQUENCES_PER_SUBJECT} sequence folders of the official release, found "
                f"{len(names)}; the split rules select sequences by their position in this listing"
            )
        return names

    @staticmethod
    def _read_meta(path: Path) -> dict:
        meta = _load_yaml(path)
        missing = [k for k in ("num_frames", "ycb_ids", "ycb_grasp_ind", "mano_sides", "mano_calib") if k not in meta]
        if missing:
            raise ValueError(f"{path}: missing key(s) {missing}")
        try:
            meta["num_frames"] = int(meta["num_frames"])
            meta["ycb_ids"] = tuple(int(i) for i in meta["ycb_ids"])
            meta["ycb_grasp_ind"] = int(meta["ycb_grasp_ind"])
            meta["mano_sides"] = [str(s) for s in meta["mano_sides"]]
            meta["mano_calib"] = [str(s) for s in meta["mano_calib"]]
        except (TypeError, ValueError):
            raise ValueError(f"{path}: num_frames, ycb_ids, ycb_grasp_ind, mano_sides or mano_calib malformed") from None
        if not 0 <= meta["ycb_grasp_ind"] < len(meta["ycb_ids"]):
            raise ValueError(f"{path}: ycb_grasp_ind {meta['ycb_grasp_ind']} outside ycb_ids {list(meta['ycb_ids'])}")
        unknown = [i for i in meta["ycb_ids"] if i not in YCB_CLASSES]
        if unknown or not meta["mano_sides"] or not meta["mano_calib"] or meta["num_frames"] < 0:
            raise ValueError(f"{path}: unknown ycb_ids {unknown} or empty mano_sides/mano_calib or bad num_frames")
        return meta

    def _make_sequence(self, subject: str, name: str, meta: dict, meta_path: Path, betas_cache: dict) -> _Sequence | None:
        """The sequence's record, or None when it is skipped (left hand, category filtered out)."""
        ycb_name = YCB_CLASSES[meta["ycb_ids"][meta["ycb_grasp_ind"]]]
        category = public.ycb_category(ycb_name)
        side = meta["mano_sides"][0]
        if side not in ("right", "left"):
            raise ValueError(f"{meta_path}: mano_sides[0] is {side!r}, expected 'right' or 'left'")
        if side != "right" or category not in self._categories:
            return None
        calib = meta["mano_calib"][0]
        if calib not in betas_cache:
            betas_cache[calib] = read_mano_betas(self.root / "calibration" / f"mano_{calib}" / "mano.yml")
        mesh_path = self._mesh_path(ycb_name)
        if not mesh_path.is_file():
            raise FileNotFoundError(f"DexYCB object model not found: {mesh_path}")
        return _Sequence(subject, name, meta["num_frames"], meta["ycb_ids"], meta["ycb_grasp_ind"], ycb_name, category, betas_cache[calib])

    def _valid_frames(self, seq: _Sequence, serial: str) -> np.ndarray:
        """(num_frames,) bool: the hand is annotated and the grasped object has a pose (cached)."""
        cache = self._index_cache / "valid_frames" / seq.subject / seq.name / f"{serial}.npz"
        if cache.is_file():
            try:
                with np.load(cache, allow_pickle=False) as data:
                    hand, obj = data["hand"], data["obj"]
                    if int(data["version"]) == _INDEX_CACHE_VERSION and obj.shape == (seq.num_frames, len(seq.ycb_ids)):
                        return hand & obj[:, seq.grasp_ind]
            except (OSError, KeyError, ValueError, zipfile.BadZipFile, EOFError):
                pass  # unreadable cache: rebuild it below
        d = self.root / seq.subject / seq.name / serial
        hand = np.zeros(seq.num_frames, dtype=bool)
        obj = np.zeros((seq.num_frames, len(seq.ycb_ids)), dtype=bool)
        for f in range(seq.num_frames):
            label = read_label(d / f"labels_{f:06d}.npz", len(seq.ycb_ids))
            hand[f] = not np.all(label["joint_3d"] == -1)
            obj[f] = np.any(label["pose_y"] != 0, axis=(1, 2))
        try:
            with atomic_path(cache) as tmp, open(tmp, "wb") as fh:
                np.savez(fh, hand=hand, obj=obj, version=np.array(_INDEX_CACHE_VERSION))
        except OSError:
            pass  # a read-only cache folder only costs the rescan next time
        return hand & obj[:, seq.grasp_ind]

    # ------------------------------------------------------------------ access
    def __len__(self) -> int:
        return len(self._index)

    def _mesh_path(self, ycb_name: str) -> Path:
        return public.ycb_model_path(self.root, ycb_name)

    def sample_id(self, i: int) -> str:
        """``<subject>/<sequence>/<serial>/<frame:06d>`` of sample ``i``."""
        s, c, f = self._index[i]
        seq = self._sequences[s]
        return f"{seq.subject}/{seq.name}/{self.serials[c]}/{f:06d}"

    def instance_mesh(self, instance_id: str) -> trimesh.Trimesh:
        """The YCB model ``instance_id`` (e.g. ``"025_mug"``) in its model frame (metres), the frame of ``T_cam_obj``."""
        if instance_id not in YCB_CLASSES.values():
            raise ValueError(f"unknown DexYCB object {instance_id!r}; expected one of {sorted(YCB_CLASSES.values())}")
        path = self._mesh_path(instance_id)
        return self._meshes.get(instance_id, lambda: public.read_mesh(path, max_extent=public.YCB_MAX_EXTENT_M))

    def __getitem__(self, i: int) -> dict:
        """The sample dict of :mod:`chord.data.sample` for index ``i`` (plus ``hand_pose_pca``)."""
        i = public.check_index(i, len(self), "DexYCB")
        s, c, f = (int(v) for v in self._index[i])
        seq, serial = self._sequences[s], self.serials[c]
        d = self.root / seq.subject / seq.name / serial
        label = read_label(d / f"labels_{f:06d}.npz", len(seq.ycb_ids))
        image = public.read_rgb(d / f"color_{f:06d}.jpg", (IMAGE_WIDTH, IMAGE_HEIGHT))
        T_cam_obj = np.eye(4)
        T_cam_obj[:3, :4] = label["pose_y"][seq.grasp_ind]
        pose_pca, transl = label["pose_m"][:48], label["pose_m"][48:51]
        mesh = self.instance_mesh(seq.ycb_name)

        hand = {}
        if self.hand is not None:
            out = public.pose_hand(self.hand, pose_pca, seq.betas, transl)
            hand = dict(
                hand_pose=out.pose[0].numpy(), hand_verts_cam=out.vertices[0].numpy(), hand_faces=self.hand.faces.numpy()
            )
        pts, vals = self._sdf.subset(i, seq.ycb_name, mesh)
        sample = build_sample(
            image,
            self._K[serial],
            joints_cam=label["joint_3d"],
            obj_vertices=mesh.vertices,
            obj_faces=mesh.faces,
            T_cam_obj=T_cam_obj,
            category=seq.category,
            instance_id=seq.ycb_name,
            sample_id=self.sample_id(i),
            hand_shape=seq.betas,
            hand_transl=transl,
            sdf_points=pts,
            sdf_values=vals,
            size=self.size,
            **hand,
        )
        sample["hand_pose_pca"] = torch.as_tensor(pose_pca, dtype=torch.float32)
        return sample

