"""HO-3D v2 / v3 (Hampali et al., CVPR 2020) in its official on-disk layout.

Layout read (``root`` is the folder where ``train/`` and ``evaluation/`` branch off;
``models_root`` the YCB-Video models folder, where ``models/`` branches off, default
``root``)::

    root/train.txt, root/evaluation.txt    one frame per line: "<sequence>/<frame id>"
    root/<split>/<seq>/rgb/<id>.png        v2 (RGB, 640x480)
    root/<split>/<seq>/rgb/<id>.jpg        v3 (the README: v3 images are jpg, else same format)
    root/<split>/<seq>/meta/<id>.pkl       annotations, a pickle of a dict (read by
                                           chord.io.safe_pickle, never plain pickle)
    models_root/models/<objName>/textured_simple.obj   the YCB object meshes

``<split>`` is ``train`` or ``evaluation``; the split files are the official split
definition (``pred.py`` reads ``<split>.txt`` and splits each line at "/"). The toolkit's
sizes (``utils/vis_utils.py: db_size``): v2 66,034 train / 11,524 evaluation, v3 78,297 /
20,137 (:data:`OFFICIAL_SIZES`; not enforced, so subsets work). The sensor depth
(``depth/<id>.png``) is not read: the object maps are rendered from the annotated pose.

Meta keys used (metres, HO-3D's OpenGL camera frame unless said):

=============== ========== ==========================================================
key             shape      meaning
=============== ========== ==========================================================
camMat          (3,3)      intrinsics; applied *after* the OpenGL->OpenCV flip
objName         str        YCB object, e.g. ``006_mustard_bottle``
objRot          (3,1)/(3,) axis-angle (cv2.Rodrigues) of the object model frame
objTrans        (3,)       ``x_gl = R(objRot) x_model + objTrans``
handJoints3D    (21,3)     train: MANO order + tips (thumb, index, middle, ring, pinky)
                (3,)       evaluation: the root (wrist) joint only
handPose        (48,)      train: full MANO axis-angle (no PCA, flat hand mean), root first
handTrans       (3,)       train: MANO translation
handBeta        (10,)      train: MANO shape
handBoundingBox (4,)       evaluation: hand box (x0, y0, x1, y1), pixels
=============== ========== ==========================================================

Traps handled (verified in ``shreyashampali/ho3d``):

* OpenGL camera (y up, z backward): the toolkit projects with ``coordChangeMat =
  diag(1,-1,-1)`` before ``camMat`` (``utils/vis_utils.py: project_3D_points``, the
  README's "OpenGL coordinate system"). Joints, the object pose and the MANO root
  rotation/translation are moved to OpenCV here (``T_cam_obj = F [R|t]``, MANO via
  :func:`chord.hand.transform.transform_hand_params`, F = diag(1,-1,-1)).
* Joint order: ``handJoints3D`` is MANO's 16 joints with the tips appended in the order
  thumb, index, middle, ring, pinky (``setup_mano.py`` patches the tips, vertices 744,
  333, 444, 555, 672, onto ``J_transformed``); ``vis_HO3D.py: jointsMapManoToSimple`` is
  exactly :data:`chord.hand.joints.MANO_TIPS_TO_OPENPOSE`, applied here. (HO-3D's tip
  vertices are not chord's MANO tips, so ``joints_cam`` keeps the annotated tips.)
* Units: metres throughout (``vis_HO3D.py`` applies ``objRot``/``objTrans`` to the raw
  ``textured_simple.obj`` vertices; ``plot3dVisualize`` multiplies by 1000 for mm;
  ``eval.py`` thresholds 0.005/0.015 are "5mm"/"15mm"). The object frame is the YCB model's
  own frame, used as is (not re-centred): ``instance_mesh`` returns that mesh.
* Pixels: ``camMat`` follows OpenCV's integer-centred pixel convention (the toolkit draws
  ``project_3D_points`` output with cv2 at those coordinates), chord puts pixel centres at
  integer + 0.5: ``K = camMat`` with ``cx, cy`` (and ``handBoundingBox``) shifted by +0.5.
* Images are read as RGB (the toolkit's cv2 reads BGR); v2 png, v3 jpg.
* Frames whose annotation is ``None`` (``vis_HO3D.py`` checks ``anno['objRot'] is None``)
  or lacks a key raise ``ValueError`` naming the meta file rather than giving a wrong sample.

Categories (:data:`chord.data.public.YCB_TO_CATEGORY`, the CHORD paper's supplementary table): bottle =
002_master_chef_can, 005_tomato_soup_can, 006_mustard_bottle, 007_tuna_fish_can,
021_bleach_cleanser; box = 003_cracker_box, 004_sugar_box, 008_pudding_box,
009_gelatin_box, 010_potted_meat_can, 036_wood_block, 061_foam_brick; mug = 025_mug.
Every other object (banana, power drill, pitcher, scissors, ...) is ``"other"`` and is
skipped unless ``categories="all"``. Each HO-3D sequence shows one object, so the index
reads the first listed meta file of each sequence for ``objName``; a frame whose
``objName`` differs raises ``ValueError``.

Evaluation split: its meta files hold no hand pose, only the root joint and the hand box
(``vis_HO3D.py``: "Only root joint available in evaluation split"), but they do hold the
object pose. ``split="evaluation"`` therefore gives *object-only* samples: the crop is
centred on ``handBoundingBox`` (1.5 times its longer side, holding the object, as for
train), with the object maps, ``T_cam_obj`` and SDF, and instead of the hand keys
``hand_root_cam`` (3,) (the root joint, OpenCV camera frame) and ``hand_box`` (4,) (the
box in crop pixels). ``joints_cam``, ``hand_pose``/``hand_shape``/``hand_transl`` and the
hand-map keys are absent; no MANO warning is given for this split. A frame without the
object pose raises ``ValueError`` naming its meta file.

Hand vertices need MANO (``mano_path`` or ``CHORD_MANO_PATH``); without it the train
samples keep joints and MANO parameters, leave out :data:`chord.data.sample.HAND_KEYS`, and
one warning at construction says so.
"""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path

import numpy as np
import torch
import trimesh

from chord.data import public
from chord.data.sample import build_sample
from chord.geometry import axis_angle_to_matrix
from chord.geometry.camera import project
from chord.hand.joints import MANO_TIPS_TO_OPENPOSE
from chord.io.safe_pickle import load_pickle

#: Split sizes of the official release (``utils/vis_utils.py: db_size``).
OFFICIAL_SIZES = {("v2", "train"): 66034, ("v2", "evaluation"): 11524, ("v3", "train"): 78297, ("v3", "evaluation"): 20137}

RGB_EXTENSION = {"v2": ".png", "v3": ".jpg"}
SPLITS = ("train", "evaluation")
TRAIN_KEYS = ("camMat", "objName", "objRot", "objTrans", "handJoints3D", "handPose", "handTrans", "handBeta")
EVAL_KEYS = ("camMat", "objName", "objRot", "objTrans", "handJoints3D", "handBoundingBox")


def ho3d_T_cam_obj(obj_rot: np.ndarray, obj_trans: np.ndarray) -> np.ndarray:
    """(4,4) OpenCV ``T_cam_obj`` from HO-3D's ``objRot`` (axis-angle) and ``objTrans`` (m, OpenGL)."""
    R = axis_angle_to_matrix(torch.as_tensor(np.asarray(obj_rot, dtype=np.float64).reshape(3)))
    T_gl_obj = np.eye(4)
    T_gl_obj[:3, :3] = R.numpy()
    T_gl_obj[:3, 3] = np.asarray(obj_trans, dtype=np.float64).reshape(3)
    return public.T_CV_GL @ T_gl_obj


def ho3d_joints_cam(hand_joints_3d: np.ndarray) -> np.ndarray:
    """(21,3) OpenPose-order OpenCV keypoints from HO-3D's (21,3) MANO+tips OpenGL ``handJoints3D``."""
    return public.gl_to_cv_points(np.asarray(hand_joints_3d, dtype=np.float64).reshape(21, 3))[list(MANO_TIPS_TO_OPENPOSE)]


def _array(meta: dict, key: str, shape: tuple[int, ...], path: Path) -> np.ndarray:
    return public.as_array(meta[key], shape, path, key)


class HO3D(torch.utils.data.Dataset):
    """HO-3D v2/v3 frames as chord samples (see the module docstring for layout and traps).

    Args:
        root: dataset folder holding ``train/``, ``evaluation/``, ``train.txt``, ``evaluation.txt``.
        split: ``"train"`` (full samples) or ``"evaluation"`` (object-only samples, see above).
        size: crop side in pixels.
        sdf_points: SDF samples per item (0: none, faster).
        sdf_cache: folder of the per-instance SDF caches (default ``root/.chord_sdf_cache``, or
            a temporary folder if that is not writable).
        mano_path: ``MANO_RIGHT.pkl`` (default: ``$CHORD_MANO_PATH``); without it no hand vertices.
        categories: None (chord's categories), ``"all"`` (also ``"other"``), a name or a list of
            names (see :func:`chord.data.public.resolve_categories`).
        version: ``"v3"`` or ``"v2"`` (the RGB file extension).
        models_root: folder where the YCB ``models/`` folder branches off (default ``root``).
        sdf_pool: SDF samples cached per instance (drawn from by each item).
        seed: seed of the per-item SDF subsampling (``default_rng((seed, i))``).
        check_files: check at construction that every listed RGB and meta file exists.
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
        version: str = "v3",
        models_root: str | Path | None = None,
        sdf_pool: int = public.SDF_POOL,
        seed: int = 0,
        check_files: bool = True,
    ) -> None:
        if version not in RGB_EXTENSION:
            raise ValueError(f"unknown HO-3D version {version!r}; choose 'v2' or 'v3'")
        if split not in SPLITS:
            raise ValueError(f"unknown HO-3D split {split!r}; choose one of {SPLITS}")
        self.root = public.require_dir(root, "HO-3D root folder")
        self.split, self.version, self.size = split, version, int(size)
        self.sdf_points, self.sdf_pool, self.seed = int(sdf_points), int(sdf_pool), int(seed)
        self.models_root = Path(models_root) if models_root is not None else self.root
        self._keep = public.resolve_categories(categories)
        self._meshes = public.LruCache()
        self._sdf = public.InstanceSdf(self.root, sdf_points, sdf_pool, sdf_cache, seed)

        self.sequence_objects: dict[str, str] = {}  # sequence -> objName (from its first listed frame)
        self.frames: list[tuple[str, str]] = []
        for seq, fid in self._read_split_file():
            if seq not in self.sequence_objects:
                meta_path = self._path(seq, "meta", fid)
                self.sequence_objects[seq] = self._object_name(load_pickle(meta_path), meta_path)
            obj = self.sequence_objects[seq]
            if public.ycb_category(obj) in self._keep:
                self.frames.append((seq, fid))
        if check_files:
            for seq, fid in self.frames:
                for kind in ("rgb", "meta"):
                    if not self._path(seq, kind, fid).is_file():
                        raise FileNotFoundError(f"{self._path(seq, kind, fid)}: listed in {self.split}.txt but missing")
        for obj in sorted({self.sequence_objects[s] for s, _ in self.frames}):
            if not self.mesh_path(obj).is_file():
                raise FileNotFoundError(f"{self.mesh_path(obj)}: YCB model of {obj} not found")

        self.hand = None
        if split == "train":  # the evaluation split has no hand pose to pose MANO with
            self.hand = public.resolve_mano(
                mano_path, "HO3D", "they keep joints_cam and the MANO parameters", use_pca=False, flat_hand_mean=True
            )

    # ------------------------------------------------------------------ files
    def _read_split_file(self) -> list[tuple[str, str]]:
        path = public.require_file(self.root / f"{self.split}.txt", "HO-3D split file")
        frames = []
        for n, line in enumerate(path.read_text().splitlines(), start=1):
            line = line.strip()
            if not line:
                continue
            parts = line.split("/")
            if len(parts) != 2 or not all(parts):
                raise ValueError(f"{path}:{n}: expected '<sequence>/<frame id>', got {line!r}")
            frames.append((parts[0], parts[1]))
        return frames

    def _path(self, seq: str, kind: str, fid: str) -> Path:
        ext = {"rgb": RGB_EXTENSION[self.version], "meta": ".pkl"}[kind]
        return self.root / self.split / seq / kind / f"{fid}{ext}"

    def mesh_path(self, obj_name: str) -> Path:
        """The YCB model file ``models_root/models/<obj_name>/textured_simple.obj``."""
        return public.ycb_model_path(self.models_root, obj_name)

    @staticmethod
    def _object_name(meta, path: Path) -> str:
        if not isinstance(meta, dict):
            raise ValueError(f"{path}: expected a dict of annotations, got {type(meta).__name__}")
        name = meta.get("objName")
        if isinstance(name, bytes):
            name = name.decode()
        if not isinstance(name, str) or not name:
            raise ValueError(f"{path}: no objName annotation")
        return name

    def _meta(self, seq: str, fid: str) -> tuple[dict, Path]:
        path = self._path(seq, "meta", fid)
        meta = load_pickle(path)
        obj = self._object_name(meta, path)
        keys = TRAIN_KEYS if self.split == "train" else EVAL_KEYS
        missing = [k for k in keys if meta.get(k) is None]
        if missing:
            raise ValueError(f"{path}: frame has no {', '.join(missing)} annotation (not an annotated {self.split} frame)")
        if obj != self.sequence_objects[seq]:
            raise ValueError(f"{path}: objName {obj!r} differs from {self.sequence_objects[seq]!r} of sequence {seq}")
        return meta, path

    # ------------------------------------------------------------------ objects
    def instance_mesh(self, instance_id: str) -> trimesh.Trimesh:
        """The YCB mesh ``instance_id`` (an ``objName``) in its model frame, metres (T_cam_obj's source)."""
        path = self.mesh_path(instance_id)
        return self._meshes.get(instance_id, lambda: public.read_mesh(path, max_extent=public.YCB_MAX_EXTENT_M))

    # ------------------------------------------------------------------ dataset
    def __len__(self) -> int:
        return len(self.frames)

    def __getitem__(self, i: int) -> dict:
        i = public.check_index(i, len(self), "HO-3D")
        seq, fid = self.frames[i]
        meta, path = self._meta(seq, fid)
        obj = self.sequence_objects[seq]
        K = public.chord_intrinsics(_array(meta, "camMat", (3, 3), path))
        T_cam_obj = ho3d_T_cam_obj(_array(meta, "objRot", (3,), path), _array(meta, "objTrans", (3,), path))
        mesh = self.instance_mesh(obj)
        image = public.read_rgb(self._path(seq, "rgb", fid))
        sdf_points, sdf_values = self._sdf.subset(i, obj, mesh)
        common = dict(
            obj_vertices=mesh.vertices,
            obj_faces=mesh.faces,
            T_cam_obj=T_cam_obj,
            category=public.ycb_category(obj),
            instance_id=obj,
            sample_id=f"{self.version}/{self.split}/{seq}/{fid}",
            sdf_points=sdf_points,
            sdf_values=sdf_values,
            size=self.size,
        )
        if self.split == "evaluation":
            return self._evaluation_sample(image, K, meta, path, common)
        return self._train_sample(image, K, meta, path, common)

    def _train_sample(self, image: np.ndarray, K: np.ndarray, meta: dict, path: Path, common: dict) -> dict:
        joints_gl = _array(meta, "handJoints3D", (21, 3), path)
        transl_gl = _array(meta, "handTrans", (3,), path)
        shape = _array(meta, "handBeta", (10,), path)
        wrist_rest = public.rest_wrist(self.hand, shape, joints_gl[0], transl_gl)
        pose_gl = _array(meta, "handPose", (16, 3), path)
        pose, transl_cv = public.hand_to_camera(public.T_CV_GL, pose_gl, transl_gl, wrist_rest)
        hand_verts = hand_faces = None
        if self.hand is not None:
            hand_verts = public.pose_hand(self.hand, pose, shape, transl_cv).vertices[0].numpy()
            hand_faces = self.hand.faces.numpy()
        return build_sample(
            image,
            K,
            joints_cam=ho3d_joints_cam(joints_gl),
            hand_pose=pose,
            hand_shape=shape,
            hand_transl=transl_cv,
            hand_verts_cam=hand_verts,
            hand_faces=hand_faces,
            **common,
        )

    def _evaluation_sample(self, image: np.ndarray, K: np.ndarray, meta: dict, path: Path, common: dict) -> dict:
        root_cv = public.gl_to_cv_points(_array(meta, "handJoints3D", (3,), path)[None])[0]
        if root_cv[2] <= 0:
            raise ValueError(f"{path}: root joint {root_cv.tolist()} is not in front of the camera")
        x0, y0, x1, y1 = _array(meta, "handBoundingBox", (4,), path) + 0.5  # to chord's pixel convention
        if x1 <= x0 or y1 <= y0:
            raise ValueError(f"{path}: handBoundingBox {[x0 - 0.5, y0 - 0.5, x1 - 0.5, y1 - 0.5]} is empty")
        # the box corners at the root's depth stand in for the hand when cropping
        corners_uv1 = np.array([[x0, y0, 1.0], [x1, y0, 1.0], [x1, y1, 1.0], [x0, y1, 1.0]])
        corners_cam = corners_uv1 @ np.linalg.inv(K).T * root_cv[2]
        sample = build_sample(image, K, joints_cam=corners_cam, **common)
        del sample["joints_cam"]
        uv = project(corners_cam, sample["K"].double().numpy())
        sample["hand_root_cam"] = torch.as_tensor(root_cv, dtype=torch.float32)
        sample["hand_box"] = torch.as_tensor(np.concatenate([uv.min(0), uv.max(0)]), dtype=torch.float32)
        return sample
