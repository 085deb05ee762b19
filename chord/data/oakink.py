"""OakInk-Image (Yang et al., CVPR 2022) in its official on-disk layout, as chord samples.

Layout read (``root`` is ``$OAKINK_DIR``, the folder holding ``image/`` and optionally
``shape/``; as read by the official toolkit oakink/OakInk ``oikit/oi_image/oi_image.py`` and
documented in its ``docs/datasets.md``)::

    image/anno/seq_all.json                                  split "all"
    image/anno/split/<key>/seq_train.json                    split "train+val"
    image/anno/split/<key>/seq_test.json                     split "test"
    image/anno/split_train_val/<key>/example_split_train.json   split "train"
    image/anno/split_train_val/<key>/example_split_val.json     split "val"
    image/anno/{cam_intr,hand_j,hand_v,obj_transf,general_info}/<info>.pkl
    image/obj/<obj_id>.obj   (or .ply)
    image/stream_release_v2/<seq>/<ts>/<cam_name>_<frame>.png
    shape/metaV2/yodaobject_cat.json                         optional, category names

A split file is a JSON list of samples ``[seq/ts, sbj_flag, frame, cam_id]``, e.g.
``["A01001_0001_0000/2021-09-26-19-59-58", 0, 27, 1]``; ``sbj_flag`` picks the subject of
a two-person handover sequence (every hand is a right hand), ``cam_id`` indexes
:data:`CAMERA_NAMES`. ``<info>`` is ``"__".join(str(x) for x in item)`` with ``/`` replaced
by ``__``. The sequence name is ``<obj_id>_<intent>_<subject>[_<subject2>]``. Split modes
(``mode_split``, folder ``<key>``, see :data:`SPLIT_MODES`): ``"default"`` (split0, by
views, the official default), ``"subject"`` (split1), ``"object"`` (split2) and
``"handobject"`` (split0_ho, the hand-object pose task).

Per-sample annotations (pickles, read through :func:`chord.io.safe_pickle.load_pickle`):

============ ============================ ======================================================
file         content                      frame, units
============ ============================ ======================================================
cam_intr     (3,3) K                      OpenCV; pixel centres at integers (shifted by +0.5 to
                                          chord's convention, see below)
hand_j       (21,3) keypoints             camera frame, metres, OpenPose order (= chord's)
hand_v       (778,3) MANO vertices        camera frame, metres
obj_transf   (4,4) ``T_c_o``              bbox-centred object model -> camera, metres
general_info dict of **torch tensors**:   world frame
             ``hand_anno.hand_pose``      (16,4) or (64,) quaternions (w,x,y,z), MANO order,
                                          root in the world frame, flat hand mean
             ``hand_anno.hand_shape``     (10,) MANO betas
             ``hand_anno.hand_tsl``       (3,) world wrist position (centred MANO layer)
             ``cam_extr``                 (4,4) ``T_c_w``; also ``cam_intr``, ``obj_anno`` (T_w_o)
============ ============================ ======================================================

Traps handled (each has a test in ``tests/data/test_oakink.py``):

* Object meshes are centred on their bounding box (``(min + max) / 2`` of the vertices)
  before ``obj_transf`` applies; the toolkit does this in ``load_object``
  (``oikit/oi_image/utils.py``). :meth:`OakInkImage.instance_mesh` returns the centred mesh.
* ``general_info`` holds torch tensors (the toolkit calls ``.numpy()`` / ``.matmul`` on
  them): it goes through chord's allow-list unpickler, which rebuilds tensors safely.
* Quaternions are (w,x,y,z): the toolkit converts them with pytorch3d's
  ``quaternion_to_matrix`` (``oikit/common.py``), which is scalar first.
* Frames and units: ``hand_j``, ``hand_v`` and ``obj_transf`` are already in the camera
  frame, in metres (the toolkit projects them with ``cam_intr`` directly and its
  ``scripts/viz_oakink_image_seq.py`` adds metre-scale manotorch vertices to ``hand_j[0]``);
  only the MANO root rotation is in the world frame, so it is turned into the camera frame
  with ``cam_extr`` as the toolkit's ``get_mano_pose`` does: ``R_root_cam = R_c_w R_root``.
  Camera-space coordinates above 10 m are rejected as not metres. ``hand_tsl`` is the world
  wrist (the official Tink ``get_hand_parameter`` moves it as a point, with a centred MANO
  layer); chord's ``hand_transl`` is instead ``hand_j[0] - j0(shape)`` with ``j0`` MANO's
  rest wrist, so it needs the MANO file.
* Intrinsics: the toolkit projects with ``K @ X`` and draws with OpenCV (integer pixel
  centres); chord's pixel centres are at integer + 0.5, so ``cx`` and ``cy`` get +0.5.

Categories: the object id's characters 1-2 are a code into OakInk's
``shape/metaV2/yodaobject_cat.json`` (e.g. ``A16012`` -> ``"16"`` -> bottle, the example of
``docs/datasets.md``); the file is read when present, otherwise :data:`OAKINK_CATEGORY_CODES`
(the same table, as released with oakink/Tink ``assets/yodaobject_cat.json``). OakInk names
map to chord's categories by :data:`CHORD_FROM_OAKINK`::

    mug -> mug, bottle -> bottle, cylinder_bottle -> bottle, knife -> knife,
    cameras -> camera, trigger_sprayer -> trigger_sprayer   (OakInk has no box category)

Every other object is category ``"other"``, kept only with ``categories="all"``.

Without MANO (no ``mano_path`` and no ``CHORD_MANO_PATH``) samples hold the joints, the
camera-frame pose and the shape, but leave out ``hand_transl`` and the hand-vertex keys
(:data:`chord.data.sample.HAND_KEYS`); one warning at construction says so.
"""

from __future__ import annotations

import json
from collections.abc import Iterable
from pathlib import Path

import numpy as np
import torch
import trimesh
from torch.utils.data import Dataset

from chord.data import public
from chord.data.sample import build_sample
from chord.geometry import matrix_to_axis_angle, quaternion_to_matrix
from chord.io.safe_pickle import load_pickle

CAMERA_NAMES = ("north_east_color", "south_east_color", "north_west_color", "south_west_color")
SPLIT_MODES = {"default": "split0", "subject": "split1", "object": "split2", "handobject": "split0_ho"}
SPLITS = ("train", "val", "test", "train+val", "all")

#: OakInk's category codes (object id characters 1-2) -> category name (``yodaobject_cat.json``).
OAKINK_CATEGORY_CODES = {
    "01": "trigger_sprayer", "02": "lotion_pump", "03": "squeezable", "10": "mug", "11": "cup",
    "12": "bowl", "13": "teapot", "14": "wineglass", "15": "cylinder_bottle", "16": "bottle",
    "17": "can", "20": "knife", "21": "screwdriver", "22": "hammer", "23": "flashlight",
    "24": "wrench", "25": "toothbrush", "26": "fryingpan", "27": "power_drill", "28": "lightbulb",
    "29": "pen", "35": "scissors", "36": "pincer", "37": "stapler", "40": "eyeglasses",
    "41": "headphones", "42": "binoculars", "43": "gamecontroller", "50": "cameras", "51": "mouse",
    "52": "phone", "90": "apple", "91": "banana", "93": "donut",
}  # fmt: skip

#: OakInk category name -> chord category.
CHORD_FROM_OAKINK = {
    "mug": "mug",
    "bottle": "bottle",
    "cylinder_bottle": "bottle",
    "knife": "knife",
    "cameras": "camera",
    "trigger_sprayer": "trigger_sprayer",
}


def split_file(root: str | Path, split: str = "train", mode_split: str = "default") -> Path:
    """Path of the official split definition (see the module docstring)."""
    anno = Path(root) / "image" / "anno"
    if split not in SPLITS:
        raise ValueError(f"unknown OakInk split {split!r}; choose one of {SPLITS}")
    if mode_split not in SPLIT_MODES:
        raise ValueError(f"unknown OakInk mode_split {mode_split!r}; choose one of {tuple(SPLIT_MODES)}")
    key = SPLIT_MODES[mode_split]
    return {
        "all": anno / "seq_all.json",
        "train+val": anno / "split" / key / "seq_train.json",
        "test": anno / "split" / key / "seq_test.json",
        "train": anno / "split_train_val" / key / "example_split_train.json",
        "val": anno / "split_train_val" / key / "example_split_val.json",
    }[split]


def info_string(item: tuple) -> str:
    """The annotation file stem of a split item ``(seq/ts, sbj_flag, frame, cam_id)``."""
    return "__".join(str(x) for x in item).replace("/", "__")


def object_id(item: tuple) -> str:
    """Object id of a split item: the first ``_`` field of its sequence name."""
    return item[0].split("/")[0].split("_")[0]


def category_table(root: str | Path) -> dict[str, str]:
    """OakInk's code -> category name table: ``shape/metaV2/yodaobject_cat.json`` if present, else the constant."""
    path = Path(root) / "shape" / "metaV2" / "yodaobject_cat.json"
    if not path.is_file():
        return dict(OAKINK_CATEGORY_CODES)
    try:
        table = json.loads(path.read_text())
    except (OSError, ValueError) as e:
        raise ValueError(f"{path}: not a readable JSON file ({e})") from None
    if not isinstance(table, dict) or not all(isinstance(k, str) and isinstance(v, str) for k, v in table.items()):
        raise ValueError(f"{path}: expected a JSON object of code -> category name")
    return table


def chord_category(obj_id: str, table: dict[str, str] | None = None) -> str:
    """chord category of an OakInk object id (``"other"`` outside chord's six)."""
    name = (OAKINK_CATEGORY_CODES if table is None else table).get(obj_id[1:3])
    return CHORD_FROM_OAKINK.get(name, public.OTHER_CATEGORY)


def load_mesh(path: Path) -> trimesh.Trimesh:
    """An OakInk object mesh centred on its bounding box, as the toolkit's ``load_object`` does (metres)."""
    mesh = public.read_mesh(path, max_extent=public.MAX_METRES)
    V = mesh.vertices
    return trimesh.Trimesh(V - (V.min(0) + V.max(0)) / 2, mesh.faces, process=False)


def _metres(a: np.ndarray, path: Path, what: str) -> np.ndarray:
    m = float(np.abs(a).max())
    if m > public.MAX_METRES:
        raise ValueError(f"{path}: {what} has coordinates up to {m:.4g}; expected metres (millimetres?)")
    return a


def read_array(path: Path, shape: tuple[int, ...]) -> np.ndarray:
    """A pickled array of ``shape`` (numpy or torch), as float64."""
    return public.as_array(load_pickle(path), shape, path, "the array")


def camera_frame_pose(quats_wxyz: np.ndarray, R_cam_world: np.ndarray) -> np.ndarray:
    """OakInk's (16,4) (w,x,y,z) MANO quaternions, root in the world frame, to (16,3) axis-angle, root in camera."""
    R = quaternion_to_matrix(torch.as_tensor(quats_wxyz, dtype=torch.float64))
    R[0] = torch.as_tensor(R_cam_world, dtype=torch.float64) @ R[0]
    return matrix_to_axis_angle(R).numpy()


class OakInkImage(Dataset):
    """OakInk-Image samples (chord's sample dict, see :mod:`chord.data.sample`).

    Args:
        root: ``$OAKINK_DIR`` (holds ``image/``).
        split: ``"train"``, ``"val"``, ``"test"``, ``"train+val"`` or ``"all"``.
        size: crop side in pixels.
        sdf_points: SDF samples per item (0: none, faster).
        sdf_cache: folder of the per-instance SDF cache (default ``root/.chord_sdf_cache``, or
            a temporary folder if that is not writable).
        mano_path: ``MANO_RIGHT.pkl`` (default: ``$CHORD_MANO_PATH``); without it the samples
            leave out ``hand_transl`` and the hand-vertex keys.
        categories: see :func:`chord.data.public.resolve_categories`: ``None`` (chord's six,
            see the module docstring), ``"all"`` (every object, category ``"other"`` outside
            the six), a name or an iterable of names.
        mode_split: ``"default"``, ``"subject"``, ``"object"`` or ``"handobject"``.
        seed: seed of the per-item SDF subsampling, ``default_rng((seed, i))``.
        sdf_pool: SDF samples drawn (and cached) per instance.
    """

    def __init__(
        self,
        root: str | Path,
        split: str = "train",
        *,
        size: int = 256,
        sdf_points: int = 2048,
        sdf_cache: str | Path | None = None,
        mano_path: str | Path | None = None,
        categories: str | Iterable[str] | None = None,
        mode_split: str = "default",
        seed: int = 0,
        sdf_pool: int = public.SDF_POOL,
    ):
        self.root = Path(root)
        public.require_dir(self.root / "image" / "anno", "OakInk annotation folder (root/image/anno)")
        self.split, self.mode_split = split, mode_split
        self.size, self.sdf_points, self.seed, self.sdf_pool = int(size), int(sdf_points), int(seed), int(sdf_pool)
        keep = public.resolve_categories(categories)
        path = split_file(self.root, split, mode_split)
        self.items: list[tuple[str, int, int, int]] = []
        self.categories: list[str] = []
        table = category_table(self.root)
        for item in self._read_split(path):
            category = chord_category(object_id(item), table)
            if category in keep:
                self.items.append(item)
                self.categories.append(category)
        self._mesh_paths = {oid: self._mesh_path(oid) for oid in sorted({object_id(it) for it in self.items})}
        self._meshes = public.LruCache()
        self._sdf = public.InstanceSdf(self.root, sdf_points, sdf_pool, sdf_cache, seed)
        self.hand = public.resolve_mano(
            mano_path,
            "OakInkImage",
            "they keep joints_cam, hand_pose and hand_shape but leave out hand_transl (it needs MANO's rest wrist)",
            use_pca=False,
            flat_hand_mean=True,
        )

    @staticmethod
    def _read_split(path: Path) -> list[tuple[str, int, int, int]]:
        public.require_file(path, "OakInk split file")
        try:
            raw = json.loads(path.read_text())
        except (OSError, ValueError) as e:
            raise ValueError(f"{path}: not a readable JSON file ({e})") from None
        if not isinstance(raw, list):
            raise ValueError(f"{path}: expected a JSON list of [seq/ts, sbj_flag, frame, cam_id]")
        items = []
        for entry in raw:
            ok = isinstance(entry, list) and len(entry) == 4 and isinstance(entry[0], str) and "/" in entry[0]
            ok = ok and all(isinstance(x, int) and not isinstance(x, bool) for x in entry[1:])
            if not ok or not 0 <= entry[3] < len(CAMERA_NAMES):
                raise ValueError(f"{path}: bad entry {entry!r}, expected [seq/ts, sbj_flag, frame, cam_id 0-3]")
            items.append(tuple(entry))
        return items

    def _mesh_path(self, obj_id: str) -> Path:
        base = self.root / "image" / "obj" / obj_id
        for ext in (".obj", ".ply"):
            if base.with_suffix(ext).is_file():
                return base.with_suffix(ext)
        raise FileNotFoundError(f"{base.with_suffix('.obj')}: no such object mesh (nor .ply)")

    def __len__(self) -> int:
        return len(self.items)

    def instance_mesh(self, instance_id: str) -> trimesh.Trimesh:
        """The object mesh, bbox-centred: the frame ``T_cam_obj`` maps from (metres)."""
        path = self._mesh_paths.get(instance_id) or self._mesh_path(instance_id)
        return self._meshes.get(instance_id, lambda: load_mesh(path))

    def image_path(self, i: int) -> Path:
        """The full image of item ``i``."""
        seq, _, frame, cam = self.items[i]
        return self.root / "image" / "stream_release_v2" / seq / f"{CAMERA_NAMES[cam]}_{frame}.png"

    def annotation(self, i: int) -> dict:
        """Full-image annotations of item ``i``, camera frame, metres (numpy float64).

        Returns:
            dict with ``K`` (3,3) in chord's pixel convention, ``joints_cam`` (21,3),
            ``T_cam_obj`` (4,4), ``hand_pose`` (16,3) camera-frame root, ``hand_shape`` (10,),
            ``T_cam_world`` (4,4); with MANO also ``hand_transl`` (3,) and ``hand_verts_cam`` (778,3).
        """
        anno = self.root / "image" / "anno"
        info = info_string(self.items[i])
        file = {k: anno / k / f"{info}.pkl" for k in ("cam_intr", "hand_j", "hand_v", "obj_transf", "general_info")}
        K = public.chord_intrinsics(read_array(file["cam_intr"], (3, 3)))  # integer pixel centres -> chord's
        joints = _metres(read_array(file["hand_j"], (21, 3)), file["hand_j"], "hand_j")
        T_cam_obj = read_array(file["obj_transf"], (4, 4))
        _metres(T_cam_obj[:3, 3], file["obj_transf"], "the translation")
        info_dict = load_pickle(file["general_info"])
        try:
            hand_anno = info_dict["hand_anno"]
            quats, shape, extr = hand_anno["hand_pose"], hand_anno["hand_shape"], info_dict["cam_extr"]
        except (KeyError, TypeError, IndexError) as e:
            raise ValueError(f"{file['general_info']}: missing key {e} (expected hand_anno.hand_pose/hand_shape, cam_extr)") from None
        path = file["general_info"]
        quats = public.as_array(quats, (16, 4), path, "hand_anno.hand_pose")
        if (np.linalg.norm(quats, axis=1) < 1e-6).any():
            raise ValueError(f"{path}: hand_anno.hand_pose has zero quaternions")
        T_cam_world = public.as_array(extr, (4, 4), path, "cam_extr")
        out = {
            "K": K,
            "joints_cam": joints,
            "T_cam_obj": T_cam_obj,
            "T_cam_world": T_cam_world,
            "hand_pose": camera_frame_pose(quats, T_cam_world[:3, :3]),
            "hand_shape": public.as_array(shape, (10,), path, "hand_anno.hand_shape"),
        }
        if self.hand is not None:
            V = self.hand.num_vertices
            out["hand_verts_cam"] = _metres(read_array(file["hand_v"], (V, 3)), file["hand_v"], "hand_v")
            # the root rotates about MANO's rest wrist j0, so the wrist lands at j0 + transl
            out["hand_transl"] = joints[0] - public.rest_wrist(self.hand, out["hand_shape"])
        return out

    def __getitem__(self, i: int) -> dict:
        i = public.check_index(i, len(self.items), "OakInk")
        ann = self.annotation(i)
        obj_id = object_id(self.items[i])
        mesh = self.instance_mesh(obj_id)
        pts, sdf = self._sdf.subset(i, obj_id, mesh)
        return build_sample(
            public.read_rgb(self.image_path(i)),
            ann["K"],
            joints_cam=ann["joints_cam"],
            obj_vertices=mesh.vertices,
            obj_faces=mesh.faces,
            T_cam_obj=ann["T_cam_obj"],
            category=self.categories[i],
            instance_id=obj_id,
            sample_id=info_string(self.items[i]),
            hand_pose=ann["hand_pose"],
            hand_shape=ann["hand_shape"],
            hand_transl=ann.get("hand_transl"),
            hand_verts_cam=ann.get("hand_verts_cam"),
            hand_faces=None if self.hand is None else self.hand.faces.numpy(),
            sdf_points=pts,
            sdf_values=sdf,
            size=self.size,
        )
