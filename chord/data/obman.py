"""ObMan (Hasson et al., CVPR 2019): synthetic right hands grasping ShapeNet objects.

Reads the official release as the dataset toolkit ``hassony2/obman`` (``obman/obman.py``)
and its training fork ``hassony2/obman_train`` (``handobjectdatasets/obman.py``) do, with
the meaning of every key checked against the generator ``hassony2/obman_render``
(``blender_grasps.py``, ``obman_render/coordutils.py``, ``obman_render/camutils.py``,
``obman_render/mesh_manip.py``, ``obman_render/grasps/grasputils.py``).

On-disk layout (``root`` = the unzipped ``obman/`` folder)::

    root/{train,val,test}/meta/{prefix}.pkl   one pickle per sample, prefix = '%08d'
    root/{train,val,test}/rgb/{prefix}.jpg    256x256 RGB render (hand, body and object)
    (rgb_obj/, rgb_hand/, depth/, segm/ are not read: chord renders its own maps)
    shapenet_root/{synset}/{model_id}/models/model_normalized.obj   ShapeNetCore.v2 mesh

The split is the folder: a split's samples are its ``meta/*.pkl`` files, sorted by name
(the toolkits index ``sorted(os.listdir(meta))``), and the image of ``meta/{prefix}.pkl``
is ``rgb/{prefix}.jpg``. Meta keys read (metres; the render camera is Blender's, OpenGL
convention: x right, y up, z backward, the camera at the origin):

=================== =========== =============================================================
key                 value       meaning
=================== =========== =============================================================
coords_3d           (21,3) f32  hand keypoints, OpenGL camera frame, already in OpenPose order
                                (``coordutils.get_hand_body_info`` reorders MANO+tips with
                                ``[0, 13, 14, 15, 16, 1, ...]`` = chord's MANO_TIPS_TO_OPENPOSE)
coords_2d           (21,2) f32  their pixel projections (used by the tests only)
verts_3d            (778,3) f32 the rendered hand (SMPL+H vertices in MANO topology), OpenGL
side                str         always ``'right'`` (``get_hand_body_info`` forces it)
hand_pose           48 floats   (a list) MANO axis-angle pose of the GraspIt grasp: root
                                rotation (in the grasp frame, see below) + 45 finger values
hand_trans          3 floats    (a list) MANO translation in the grasp frame, metres
pca_pose            (45,)       ``hand_pose[3:] @ inv(hands_components)``: the same fingers
                                as 45 PCA coefficients (``grasputils``); not read
mano_pose           (45,) f32   despite its name the PCA coefficients again; not read
affine_transform    (4,4) f32   model_normalized.obj vertices -> OpenGL camera, *scale included*
obj_scale           float       that scale (``grasp['sample_scale'] / 1000``)
class_id, sample_id str         ShapeNet synset and model id of the object
obj_path            str         the mesh path on the authors' machine
=================== =========== =============================================================

Traps handled:

* OpenGL camera. Both toolkits convert with ``cam_extr = [[1,0,0,0],[0,-1,0,0],[0,0,-1,0]]``
  (Blender's ``R_b2cv``, ``camutils.get_extrinsic``); chord applies the same flip
  ``diag(1,-1,-1)`` to joints, vertices and the object pose.
* Units and intrinsics. Everything is in metres (``obman_train`` multiplies by 1000 to get
  millimetres). The renders are 256x256 with the fixed K ``[[480,0,128],[0,480,128],[0,0,1]]``
  of both toolkits (``camutils.get_calib_matrix``: 60 mm lens, 32 mm sensor, principal point
  at the image centre ``res/2``, which is already chord's pixel-centre convention, so K is
  used as is). An image of another size is refused, since K would not hold for it.
* The object mesh. ``obj_path`` names the authors' disk; chord builds
  ``shapenet_root/{class_id}/{sample_id}/models/model_normalized.obj`` as the toolkit's
  template does (``obj_path`` as stored only when ``shapenet_root`` is None). The mesh is
  used as read, not recentred; the toolkit applies ``affine_transform`` to the raw OBJ
  vertices with no other scaling, and the generator builds it as
  ``rigid_transform @ obj.matrix_world`` with the object scaled by ``obj_scale``, so its 3x3
  block is ``obj_scale * R`` (``obman_train`` instead scales its own preprocessed
  ``model_normalized.pkl`` by ``obj_scale`` first; chord follows the dataset toolkit and
  checks the scale against ``obj_scale``). chord splits it: the object frame is the mesh scaled by
  ``obj_scale`` (metres; one instance per (model, scale) pair) and ``T_cam_obj`` is rigid,
  so signed distances hold in both frames. A block that is not a rotation times
  ``obj_scale`` raises ``ValueError`` naming the meta file.
* Hand pose. ``hand_pose`` is the full 48-d MANO pose (not PCA) with the flat hand mean:
  the generator poses SMPL+H with ``pca_pose`` over all 45 components and
  ``flat_hand_mean=True``, and ``pca_pose`` is ``hand_pose[3:]`` times the inverse
  components, so the fingers are ``hand_pose[3:]`` with no mean added (load MANO with
  ``flat_hand_mean=True``). Its root rotation and ``hand_trans`` are in the grasp frame,
  which is the object frame above (the generator moves both hand and object into the
  camera with the same ``rigid_transform``); chord moves them into the camera with
  :func:`chord.hand.transform.transform_hand_params`. Shape is zero (the grasps use MANO's
  mean shape and ``randomized_verts`` keeps ``random_shape=False``). The rendered hand is
  SMPL+H's, so MANO with these parameters matches ``verts_3d`` closely, not exactly;
  ``joints_cam`` and ``hand_verts_cam`` are the rendered (annotated) ones.
* Side. ObMan is right hands only; a meta whose ``side`` is not ``'right'`` raises.
* Pickles are read through :func:`chord.io.safe_pickle.load_pickle` only.

Categories: ObMan's objects are ShapeNet bottles, bowls, cans, jars, knives, cellphones,
cameras and remote controls (``hassony2/obman`` ``assets/shapenet_select.csv``); the
synset (``class_id``) maps to chord's categories by :data:`SYNSET_TO_CATEGORY`: bottle
02876657 -> bottle, can 02946921 -> bottle (a can is a short cylindrical bottle for chord),
mug 03797390 -> mug, knife 03624134 -> knife, camera 02942699 -> camera. The rest (bowl
02880940, jar 03593526, cellphone 02992529, remote 04074963) are "other", skipped unless
``categories="all"``.

MANO: hand vertices come from ``verts_3d``, but the hand faces (and the exact rest wrist)
come from ``MANO_RIGHT.pkl``. Without it (``mano_path=None`` and no ``$CHORD_MANO_PATH``)
the samples leave out :data:`chord.data.sample.HAND_KEYS`, ``hand_transl`` uses the
annotated wrist in place of MANO's rest wrist, and one warning says so.

Construction reads every meta pickle of the split (as the toolkits do), so the full train
split takes a while; ``__getitem__`` reads the meta again and keeps nothing large.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import trimesh
from torch.utils.data import Dataset

from chord.data import public
from chord.data.sample import build_sample
from chord.io.safe_pickle import load_pickle

#: Intrinsics of every ObMan render (256x256), OpenCV convention (both toolkits' ``cam_intr``).
OBMAN_K = np.array([[480.0, 0.0, 128.0], [0.0, 480.0, 128.0], [0.0, 0.0, 1.0]])
#: Side of the square renders the intrinsics hold for.
OBMAN_IMAGE_SIZE = 256
#: ShapeNet synset -> chord category; ObMan's other synsets are "other".
SYNSET_TO_CATEGORY: dict[str, str] = {
    "02876657": "bottle",  # bottle
    "02946921": "bottle",  # can: a short cylindrical bottle
    "03797390": "mug",
    "03624134": "knife",
    "02942699": "camera",
}
#: Every ShapeNet synset ObMan uses, with its ShapeNet name.
OBMAN_SYNSETS: dict[str, str] = {
    "03797390": "mug",
    "02876657": "bottle",
    "02880940": "bowl",
    "02946921": "can",
    "03593526": "jar",
    "03624134": "knife",
    "02992529": "cellphone",
    "02942699": "camera",
    "04074963": "remote",
}
SPLITS = ("train", "val", "test")
SHAPENET_MESH = "models/model_normalized.obj"
_REQUIRED = ("coords_3d", "verts_3d", "side", "hand_pose", "hand_trans", "affine_transform", "obj_scale", "class_id", "sample_id")
_SCALE_RTOL = 1e-3
_CACHE_SIZE = 8  # ShapeNet instances (meshes, SDF samples) kept in memory


@dataclass(frozen=True)
class _Entry:
    prefix: str
    meta: Path
    image: Path
    instance_id: str
    category: str


@dataclass(frozen=True)
class _Instance:
    mesh: Path
    scale: float


def _meta_array(meta: dict, key: str, shape: tuple[int, ...], path: Path) -> np.ndarray:
    return public.as_array(meta[key], shape, path, f"meta key {key!r}")


def _read_meta(path: Path) -> dict:
    meta = load_pickle(path)
    if not isinstance(meta, dict):
        raise ValueError(f"{path}: expected a dict in the ObMan meta pickle, got {type(meta).__name__}")
    missing = [k for k in _REQUIRED if k not in meta]
    if missing:
        raise ValueError(f"{path}: not an ObMan meta pickle, missing keys {missing}")
    if meta["side"] != "right":
        raise ValueError(f"{path}: side {meta['side']!r}; ObMan hands are right hands only")
    return meta


def split_affine(affine: np.ndarray, obj_scale: float, path: Path) -> np.ndarray:
    """The rigid ``T_glcam_obj`` inside ObMan's ``affine_transform`` (object frame: mesh * obj_scale).

    Args:
        affine: (4,4) ``affine_transform``: raw mesh vertices -> OpenGL camera, ``[s R | t]``.
        obj_scale: the meta's ``obj_scale`` s.
        path: the meta file (for error messages).
    Returns:
        (4,4) float64 ``[R | t]``.
    Raises:
        ValueError naming ``path`` when the 3x3 block is not ``obj_scale`` times a rotation.
    """
    A = np.asarray(affine, dtype=np.float64)
    if A.shape != (4, 4) or not np.allclose(A[3], [0, 0, 0, 1], atol=1e-6):
        raise ValueError(f"{path}: affine_transform is not a (4,4) affine matrix")
    U, S, Vt = np.linalg.svd(A[:3, :3])
    R = U @ Vt
    if np.linalg.det(R) < 0:
        raise ValueError(f"{path}: affine_transform mirrors the object (negative determinant)")
    s = float(obj_scale)
    if not (s > 0 and np.all(np.abs(S - s) <= _SCALE_RTOL * s)):
        raise ValueError(
            f"{path}: affine_transform scales by {np.round(S, 6).tolist()}, expected obj_scale {s:g} on every axis"
        )
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, A[:3, 3]
    return T


class ObMan(Dataset):
    """ObMan samples in chord's sample structure (see :mod:`chord.data.sample`).

    Args:
        root: the ``obman/`` folder holding ``train/``, ``val/``, ``test/``.
        split: ``"train"``, ``"val"`` or ``"test"``.
        shapenet_root: the ``ShapeNetCore.v2`` folder; None uses each meta's ``obj_path``
            as stored (only right on the machine that rendered the data).
        size: crop side in pixels.
        sdf_points: SDF samples per item (0: none, faster).
        sdf_cache: folder of the per-instance SDF sample cache (default
            ``root/.chord_sdf_cache``, or a temporary folder when that is not writable).
        mano_path: ``MANO_RIGHT.pkl`` (default ``$CHORD_MANO_PATH``); None: no hand mesh.
        categories: None (samples of chord's categories, :data:`SYNSET_TO_CATEGORY`),
            ``"all"`` (unmapped objects get category ``"other"``) or names to keep (see
            :func:`chord.data.public.resolve_categories`).
        seed: SDF subsampling uses ``np.random.default_rng((seed, index))``.
        sdf_pool: SDF samples drawn (and cached) per object instance.
    Raises:
        FileNotFoundError naming the missing root, meta folder, image or mesh;
        ValueError naming a meta pickle that is corrupt, incomplete or inconsistent.
    """

    def __init__(
        self,
        root: str | Path,
        split: str = "train",
        *,
        shapenet_root: str | Path | None = None,
        size: int = 256,
        sdf_points: int = 2048,
        sdf_cache: str | Path | None = None,
        mano_path: str | Path | None = None,
        categories: str | list[str] | tuple[str, ...] | None = None,
        seed: int = 0,
        sdf_pool: int = public.SDF_POOL,
    ) -> None:
        self.root = public.require_dir(root, "ObMan root folder")
        if split not in SPLITS:
            raise ValueError(f"unknown ObMan split {split!r}; choose one of {SPLITS}")
        self.split = split
        self.size = int(size)
        self.sdf_points = int(sdf_points)
        self.seed = int(seed)
        self.sdf_pool = int(sdf_pool)
        self.shapenet_root = None
        if shapenet_root is not None:
            self.shapenet_root = public.require_dir(shapenet_root, "ShapeNetCore.v2 folder")
        self._hand = public.resolve_mano(
            mano_path,
            "ObMan",
            "they keep joints_cam and the MANO parameters (the hand faces come from MANO_RIGHT.pkl), and "
            "hand_transl uses the annotated wrist instead of MANO's rest wrist",
            use_pca=False,
            flat_hand_mean=True,
        )
        self._wanted = public.resolve_categories(categories)
        self._entries: list[_Entry] = []
        self._instances: dict[str, _Instance] = {}
        self._build_index()
        self._meshes = public.LruCache(_CACHE_SIZE)
        self._sdf = public.InstanceSdf(self.root, sdf_points, sdf_pool, sdf_cache, seed, capacity=_CACHE_SIZE)

    # ------------------------------------------------------------------ construction
    def _mesh_path(self, meta: dict, path: Path) -> Path:
        if self.shapenet_root is not None:
            return self.shapenet_root / str(meta["class_id"]) / str(meta["sample_id"]) / SHAPENET_MESH
        if "obj_path" not in meta:
            raise ValueError(f"{path}: no obj_path in the meta; pass shapenet_root= to locate the mesh")
        return Path(str(meta["obj_path"]))

    def _build_index(self) -> None:
        split_dir = self.root / self.split
        meta_dir = split_dir / "meta"
        if not meta_dir.is_dir():
            raise FileNotFoundError(f"{meta_dir}: ObMan {self.split} split not found (no meta folder)")
        metas = sorted(p for p in meta_dir.iterdir() if p.suffix == ".pkl")
        if not metas:
            raise FileNotFoundError(f"{meta_dir}: no meta pickles (*.pkl)")
        for path in metas:
            if not path.stem.isdigit():
                raise ValueError(f"{path}: ObMan meta files are named by an 8-digit index")
            meta = _read_meta(path)
            synset = str(meta["class_id"])
            category = SYNSET_TO_CATEGORY.get(synset, public.OTHER_CATEGORY)
            if category not in self._wanted:
                continue
            image = split_dir / "rgb" / f"{path.stem}.jpg"
            if not image.is_file():
                raise FileNotFoundError(f"{image}: image of {path} not found")
            scale = float(meta["obj_scale"])
            split_affine(_meta_array(meta, "affine_transform", (4, 4), path), scale, path)
            instance_id = f"{synset}/{meta['sample_id']}/s{scale:.6g}"
            if instance_id not in self._instances:
                mesh = self._mesh_path(meta, path)
                if not mesh.is_file():
                    hint = "" if self.shapenet_root is not None else " (pass shapenet_root= to remap obj_path)"
                    raise FileNotFoundError(f"{mesh}: object mesh of {path} not found{hint}")
                self._instances[instance_id] = _Instance(mesh=mesh, scale=scale)
            self._entries.append(_Entry(path.stem, path, image, instance_id, category))

    # ------------------------------------------------------------------ accessors
    def __len__(self) -> int:
        return len(self._entries)

    @property
    def instance_ids(self) -> tuple[str, ...]:
        """Object instances of the kept samples: ``"{synset}/{model_id}/s{obj_scale}"``."""
        return tuple(self._instances)

    @property
    def has_hand_mesh(self) -> bool:
        """True when MANO is configured, so samples carry the hand keys."""
        return self._hand is not None

    def instance_mesh(self, instance_id: str) -> trimesh.Trimesh:
        """The object mesh in its model frame (``T_cam_obj`` maps from it), metres.

        ShapeNet's ``model_normalized.obj`` scaled by the instance's ``obj_scale``, vertices
        otherwise as stored (not recentred), ``process=False``.
        """
        if instance_id not in self._instances:
            raise KeyError(f"unknown ObMan instance {instance_id!r}")
        inst = self._instances[instance_id]

        def load() -> trimesh.Trimesh:
            mesh = public.read_mesh(inst.mesh, max_extent=None)  # ShapeNet's normalised units: obj_scale makes metres
            return trimesh.Trimesh(mesh.vertices * inst.scale, mesh.faces, process=False)

        return self._meshes.get(instance_id, load)

    def annotation(self, index: int) -> dict:
        """The annotations of sample ``index`` in the OpenCV camera frame, metres (numpy).

        Returns:
            dict with ``joints_cam`` (21,3), ``verts_cam`` (778,3), ``T_cam_obj`` (4,4),
            ``hand_pose`` (16,3) camera-frame root, ``hand_shape`` (10,), ``hand_transl`` (3,).
        """
        e = self._entries[index]
        meta = _read_meta(e.meta)
        joints = public.gl_to_cv_points(_meta_array(meta, "coords_3d", (21, 3), e.meta))
        verts = public.gl_to_cv_points(_meta_array(meta, "verts_3d", (778, 3), e.meta))
        T_gl_obj = split_affine(_meta_array(meta, "affine_transform", (4, 4), e.meta), float(meta["obj_scale"]), e.meta)
        T_cam_obj = public.T_CV_GL @ T_gl_obj
        transl_obj = _meta_array(meta, "hand_trans", (3,), e.meta)
        shape = np.zeros(10)
        T_obj_cam = np.linalg.inv(T_cam_obj)
        wrist_obj = T_obj_cam[:3, :3] @ joints[0] + T_obj_cam[:3, 3]  # the annotated wrist, in the grasp frame
        wrist_rest = public.rest_wrist(self._hand, shape, wrist_obj, transl_obj)
        pose_obj = _meta_array(meta, "hand_pose", (16, 3), e.meta)  # root rotation in the grasp frame
        pose, transl = public.hand_to_camera(T_cam_obj, pose_obj, transl_obj, wrist_rest)
        return {
            "joints_cam": joints,
            "verts_cam": verts,
            "T_cam_obj": T_cam_obj,
            "hand_pose": pose,
            "hand_shape": shape,
            "hand_transl": transl,
        }

    def __getitem__(self, index: int) -> dict:
        index = public.check_index(index, len(self), "ObMan")
        e = self._entries[index]
        ann = self.annotation(index)
        image = public.read_rgb(e.image, (OBMAN_IMAGE_SIZE,) * 2, "ObMan's fixed intrinsics hold only for that size")
        mesh = self.instance_mesh(e.instance_id)
        sdf_pts, sdf_val = self._sdf.subset(index, e.instance_id, mesh)
        hand_verts = hand_faces = None
        if self._hand is not None:
            hand_verts, hand_faces = ann["verts_cam"], self._hand.faces.numpy()
        return build_sample(
            image,
            OBMAN_K,
            joints_cam=ann["joints_cam"],
            obj_vertices=mesh.vertices,
            obj_faces=mesh.faces,
            T_cam_obj=ann["T_cam_obj"],
            category=e.category,
            instance_id=e.instance_id,
            sample_id=f"{self.split}/{e.prefix}",
            hand_pose=ann["hand_pose"],
            hand_shape=ann["hand_shape"],
            hand_transl=ann["hand_transl"],
            hand_verts_cam=hand_verts,
            hand_faces=hand_faces,
            sdf_points=sdf_pts,
            sdf_values=sdf_val,
            size=self.size,
        )
