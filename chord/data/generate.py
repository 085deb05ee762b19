"""The COMIC-style dataset generator: instance x grasp x camera view.

For each category, ``instances`` procedural objects (``chord.objects``) are made, each with
``grasps`` synthesised grasps (``chord.grasp``), each seen from ``views`` random cameras
(``chord.data.views``) and rendered: exact depth / normal / mask maps of the hand and the
object, separately and together (``chord.render.maps``), and a lit RGB image with a
random look (``chord.render.rgb``). Splits are by object instance.

Determinism: every instance, grasp, view and look draws from its own generator, seeded by
``(seed, category, instance, grasp, view, stream)`` (the category by its index in chord's
category list, so a category's data does not depend on which others are generated), and
torch runs single-threaded in the generator, so the same seed gives the same arrays,
whatever the number of workers and however often a run is interrupted.

Resuming: every file is written atomically; a run looks at what is on disk and makes only
what is missing. A run with a different config in the same folder is refused.

Sharding: ``chord.data.shards.generate_shard`` makes only every N-th instance from the K-th
(with all its grasps and views), through :func:`begin_run` and :func:`make_items`; N such
runs, into one folder or joined by ``chord.data.shards.merge``, write the same bytes as one
run of :func:`generate`.
"""

from __future__ import annotations

import json
import multiprocessing as mp
import os
import time
from collections.abc import Collection
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import torch

from chord.config import SEED_MAX, Config, ConfigError, from_dict, require_same, setting, to_dict
from chord.data import comic_format as fmt
from chord.data.views import View, ViewSettings, propose_view, visibility_ok
from chord.grasp.synthesis import FAST_GRASPS, GraspSettings
from chord.io.atomic import atomic_path
from chord.io.checksum import sha256_file
from chord.objects.categories import category_names, get_category

RENDERERS = ("fast", "blender")
STYLES = ("photo", "classic")

_INSTANCE, _GRASP, _VIEW, _LOOK, _SPLIT, _SHAPE, _ARM = 1, 2, 3, 4, 5, 6, 7


@dataclass(frozen=True)
class GenerateConfig(Config):
    """Everything that determines a dataset's content (stored, resolved, in its manifest)."""

    categories: tuple[str, ...] = ("mug", "bottle")
    """Categories to generate (chord's names; case and '-'/'_' are normalised)."""
    instances: int = setting(10, ge=0, le=1_000_000)
    """Procedural object instances per category (0: only the meshes of ``objects``)."""
    objects: str = ""
    """A folder of your own meshes per category (``DIR/mug/*.obj|ply|stl``, axes in
    ``DIR/objects.json``; :mod:`chord.objects.library`), imported and added to each category
    after its procedural instances; '' for procedural instances only."""
    grasps: int = setting(2, ge=1, le=1000)
    """Synthesised grasps per instance."""
    views: int = setting(4, ge=1, le=10_000)
    """Camera views per grasp."""
    res: int = setting(256, ge=8, le=2048)
    """Side of the stored hand-centred crop, pixels."""
    seed: int = setting(0, ge=0, le=SEED_MAX)
    """The dataset seed: the same seed gives the same arrays."""
    split_fractions: tuple[float, float, float] = setting((0.8, 0.1, 0.1), ge=0, le=1)
    """(train, val, test) fractions of each category's instances; a category with at least 2
    instances gets a test instance, with at least 3 a validation instance."""
    sdf_points: int = setting(100_000, ge=1, le=10_000_000)
    """DeepSDF-style SDF samples stored per instance."""
    hand: str = setting("open", choices=("open", "mano"))
    """Hand model backend ('mano' reads $CHORD_MANO_PATH)."""
    hand_shape_clip: float = setting(2.5, ge=0, le=5)
    """Each grasp's hand shape: 10 coefficients drawn from a standard normal (one unit is about
    one adult standard deviation) and clipped to +-this; 0 gives every grasp the mean hand."""
    grasp: GraspSettings = setting(factory=GraspSettings)
    """The grasp optimisation (chord.grasp.synthesis.GraspSettings)."""
    grasp_tries: int = setting(3, ge=1, le=100)
    """Grasp seeds tried per grasp until one is plausible (else the least penetrating is kept)."""
    supersample: int = setting(2, ge=1, le=8)
    """RGB anti-aliasing samples per pixel side (the maps use pixel centres)."""
    renderer: str = setting("fast", choices=RENDERERS)
    """RGB renderer: 'fast' (ray-cast deferred shading on the CPU: about 0.15 s per 256x256 image in the
    classic style, 0.37 s in the photo style) or 'blender' (Cycles in a separate Python with bpy,
    ~1.5 s/image; set $CHORD_BLENDER_PYTHON)."""
    blender_samples: int = setting(16, ge=1, le=4096)
    """Cycles samples per pixel (renderer 'blender')."""
    view: ViewSettings = setting(factory=ViewSettings)
    """Camera ranges and the visibility rule."""
    style: str = setting("photo", choices=STYLES)
    """The look of the RGB images: 'photo' (a forearm, photo-like cameras, a table, walls, clutter,
    soft shadows, camera effects: chord.data.photo_style) or 'classic' (a floating hand over
    procedural wallpaper, seen from anywhere: datasets made before the photo style). The maps
    are the same kind in both."""

    def __post_init__(self):
        try:
            names = tuple(get_category(c).name for c in self.categories)
        except ValueError as e:
            raise ConfigError("categories", str(e)) from None
        object.__setattr__(self, "categories", names)
        super().__post_init__()

    def check(self) -> None:
        if not self.categories:
            raise ConfigError("categories", "name at least one category")
        if len(set(self.categories)) != len(self.categories):
            raise ConfigError("categories", f"categories repeat: {list(self.categories)}")
        if abs(sum(self.split_fractions) - 1) > 1e-6:
            raise ConfigError("split_fractions", f"must sum to 1, got {self.split_fractions}")
        if self.instances == 0 and not self.objects:
            raise ConfigError("instances", "must be at least 1 unless objects names a folder of meshes")


PRESETS = {
    "default": GenerateConfig(),
    # short grasp optimisations: for tests and smoke runs
    "fast": replace(GenerateConfig(), grasp=FAST_GRASPS),
}
"""Named dataset configs (``chord config show data.fast``)."""


def config_of_manifest(manifest: dict) -> GenerateConfig:
    """The :class:`GenerateConfig` a dataset's manifest records.

    Format version 1 (before the hand shapes varied) named a grasp preset instead of the
    grasp settings and drew no hand shapes: it is read as those settings with
    ``hand_shape_clip=0``.
    """
    stored = dict(manifest["config"])
    stored.setdefault("style", "classic")  # datasets from before the photo style
    if manifest.get("version", fmt.FORMAT_VERSION) < 2:
        preset = stored.pop("grasp_preset", "default")
        stored["grasp"] = to_dict(FAST_GRASPS if preset == "fast" else GraspSettings())
        stored["hand_shape_clip"] = 0.0
    return from_dict(GenerateConfig, stored)


def derive_seed(seed: int, *keys: int) -> int:
    """A 63-bit seed for one item, from the dataset seed and the item's integer keys."""
    state = np.random.SeedSequence([int(seed), *[int(k) for k in keys]]).generate_state(2, np.uint32)
    return int(state[0]) << 31 | int(state[1]) >> 1


def _category_key(category: str) -> int:
    return category_names().index(category)


_LIBRARIES: dict[tuple, tuple[dict, list]] = {}


def library(config: GenerateConfig) -> tuple[dict[str, list], list[dict]]:
    """The imported meshes of ``config.objects`` by category (``{category: [LibraryObject]}``, only
    the config's categories) and the skipped ones; loaded once per process."""
    if not config.objects:
        return {}, []
    from chord.objects.library import load_library, scan_library

    root = Path(config.objects)
    files = tuple((src.file, (root / src.file).stat().st_mtime_ns, (root / src.file).stat().st_size)
                  for src in scan_library(root))
    key = (str(root.resolve()), config.categories, files)  # a changed file is read again
    if key not in _LIBRARIES:

        usable, skipped = load_library(config.objects, config.categories)
        by_cat: dict[str, list] = {}
        for obj in usable:
            by_cat.setdefault(obj.source.category, []).append(obj)
        _LIBRARIES[key] = by_cat, skipped
    return _LIBRARIES[key]


def instance_count(config: GenerateConfig, category: str) -> int:
    """Instances of ``category``: the procedural ones, then the usable imported meshes."""
    return config.instances + len(library(config)[0].get(category, []))


def make_splits(config: GenerateConfig) -> dict[str, list[str]]:
    """Instance ids per split, drawn per category from the dataset seed (imported meshes are
    split like procedural instances)."""
    splits: dict[str, list[str]] = {s: [] for s in fmt.SPLITS}
    for cat in config.categories:
        n = instance_count(config, cat)
        order = np.random.default_rng(derive_seed(config.seed, _SPLIT, _category_key(cat))).permutation(n)
        n_test = max(int(round(config.split_fractions[2] * n)), 1 if n >= 2 else 0)
        n_val = max(int(round(config.split_fractions[1] * n)), 1 if n >= 3 else 0)
        n_val = min(n_val, n - n_test - 1) if n - n_test >= 1 else 0
        parts = {"test": order[:n_test], "val": order[n_test : n_test + n_val], "train": order[n_test + n_val :]}
        for split, idx in parts.items():
            splits[split] += [fmt.instance_id(cat, int(i)) for i in sorted(idx)]
    return splits


# ----------------------------------------------------------------------------- per-item work


INSTANCE_ATTEMPTS = 5


def build_instance(config: GenerateConfig, category: str, index: int):
    """The dataset's instance ``index`` of ``category`` (a :class:`ObjectInstance`): procedural
    below ``config.instances``, else the imported mesh ``index - config.instances`` of the library.

    Its seed is derived from the dataset seed; in the rare case the family's generator
    fails its watertightness check for that seed, the next derived seed is taken (up to
    :data:`INSTANCE_ATTEMPTS`), so the result is still a function of the dataset seed.
    """
    from chord.objects.categories import sample_instance

    if index >= config.instances:  # an imported mesh, anchors estimated from its geometry
        from chord.objects.anchors import imported_instance

        obj = library(config)[0][category][index - config.instances]
        return imported_instance(obj.imported, seed=derive_seed(config.seed, _INSTANCE, _category_key(category), index))
    for attempt in range(INSTANCE_ATTEMPTS):
        seed = derive_seed(config.seed, _INSTANCE, _category_key(category), index, attempt)
        try:
            return sample_instance(category, seed)
        except RuntimeError:
            if attempt == INSTANCE_ATTEMPTS - 1:
                raise
    raise AssertionError("unreachable")


def make_instance(root: Path, config: GenerateConfig, category: str, index: int, instance=None) -> str:
    """Write ``instances/<id>.npz`` (mesh in the canonical frame + SDF samples) if missing
    (``instance``: the already built :func:`build_instance`)."""
    from chord.objects.sdf import sample_sdf

    iid = fmt.instance_id(category, index)
    path = fmt.instance_path(root, iid)
    if path.is_file():
        return iid
    inst = instance if instance is not None else build_instance(config, category, index)
    seed = inst.seed
    sdf = sample_sdf(inst.mesh, n_points=config.sdf_points, seed=seed)
    params = {"seed": seed, "params": inst.params}
    fmt.write_npz(
        path,
        {
            "vertices": inst.mesh.vertices.astype(np.float64),
            "faces": inst.mesh.faces.astype(np.int32),
            "sdf_points": sdf.points.astype(np.float32),
            "sdf": sdf.sdf.astype(np.float32),
        },
        {"category": category, "instance_id": iid, "params": json.dumps(params, default=_json_default)},
    )
    return iid


def _json_default(o):
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, np.generic):
        return o.item()
    return str(o)


class _Context:
    """Per-process state: the hand model (float64, for rendering) and the float32 one the grasp
    optimiser runs, built once."""

    hand = None
    grasp_hand = None
    faces = None


def _hand(config: GenerateConfig):
    if _Context.hand is None:
        from chord.hand import load_hand_model

        _Context.hand = load_hand_model(config.hand).double()
        _Context.grasp_hand = load_hand_model(config.hand)
        _Context.faces = _Context.hand.faces.cpu().numpy().astype(np.int64)
    return _Context.hand, _Context.grasp_hand, _Context.faces


def draw_hand_shape(config: GenerateConfig, category: str, index: int, g: int, num_betas: int = 10) -> np.ndarray:
    """The hand shape (num_betas,) of grasp ``g`` of an instance: standard normal, clipped to
    +-``config.hand_shape_clip`` (zeros when it is 0), from the grasp's own seed."""
    if config.hand_shape_clip == 0:
        return np.zeros(num_betas)
    rng = np.random.default_rng(derive_seed(config.seed, _SHAPE, _category_key(category), index, g))
    return np.clip(rng.standard_normal(num_betas), -config.hand_shape_clip, config.hand_shape_clip)


_SDFS: dict = {}


def _object_sdfs(config: GenerateConfig, category: str, index: int, instance) -> tuple:
    """The grasp optimiser's SDF grid of the instance's keep-out mesh and the exact SDF of its mesh,
    built once per process and instance (the last few kept; the instance is a function of the config,
    category and index): what ``synthesize_grasp`` would build itself on every call."""
    from chord.grasp.synthesis import grasp_sdfs

    key = (config.seed, config.objects, category, index, config.grasp.grid_spacing)
    if key not in _SDFS:
        if len(_SDFS) >= 4:
            _SDFS.pop(next(iter(_SDFS)))
        _SDFS[key] = grasp_sdfs(instance, config.grasp)
    return _SDFS[key]


def make_grasps(root: Path, config: GenerateConfig, category: str, index: int, gs: Collection[int],
                instance=None) -> dict[int, dict]:
    """Write the missing ``grasps/<id>.npz`` of grasps ``gs`` of one instance; returns every grasp's
    arrays (object frame), by ``g``.

    Grasp ``g`` is synthesised for its own hand shape (:func:`draw_hand_shape`) from the seeds of its
    tries in order; the first plausible try is kept, else the one that penetrates least. All the
    grasps still looking for a plausible try are optimised together, one batch per round of tries
    (:func:`chord.grasp.synthesis.synthesize_grasps`): the same grasps as one by one, for about the
    cost of one.
    """
    from chord.grasp.synthesis import HandGeometry, synthesize_grasps

    iid = fmt.instance_id(category, index)
    paths = {g: fmt.grasp_path(root, fmt.grasp_id(iid, g)) for g in gs}
    todo = [g for g in gs if not paths[g].is_file()]
    if todo:
        instance = instance if instance is not None else build_instance(config, category, index)
        _, grasp_hand, _ = _hand(config)
        geometry = {g: HandGeometry(grasp_hand, torch.as_tensor(
            draw_hand_shape(config, category, index, g, grasp_hand.num_betas), dtype=torch.float32)) for g in todo}
        grid, exact = _object_sdfs(config, category, index, instance)  # once for every try and grasp of the instance
        best, attempts, searching = {}, {}, list(todo)
        for attempt in range(config.grasp_tries):
            if not searching:
                break
            seeds = [derive_seed(config.seed, _GRASP, _category_key(category), index, g, attempt) for g in searching]
            results = synthesize_grasps(grasp_hand, instance, seeds, [geometry[g] for g in searching],
                                        settings=config.grasp, grid=grid, exact=exact)
            for g, result in zip(searching, results, strict=True):
                attempts[g] = attempt + 1
                if result.quality.plausible or g not in best or \
                        result.quality.penetration_depth_mm < best[g].quality.penetration_depth_mm:
                    best[g] = result
            searching = [g for g in searching if not best[g].quality.plausible]
        for g in todo:
            b = best[g]
            arrays = {"pose": b.pose.detach().double().numpy(), "shape": b.shape.detach().double().numpy().reshape(-1),
                      "transl": b.transl.detach().double().numpy().reshape(-1)}
            quality = {**b.quality.to_dict(), "seed": b.seed, "attempts": attempts[g]}
            strings = {"instance_id": iid, "grasp_id": fmt.grasp_id(iid, g), "template": b.template}
            fmt.write_npz(paths[g], arrays, {**strings, "quality": json.dumps(quality, default=_json_default)})
    return {g: fmt.read_npz(paths[g], fmt.GRASP_ARRAYS) for g in gs}


class GraspScene:
    """One grasp ready to be viewed: the hand posed in the object frame and the ray-casting
    scenes of hand and object, built once for all the grasp's views.

    Args:
        config: the dataset config (hand backend).
        obj_vertices, obj_faces: the instance mesh, canonical frame.
        grasp: the grasp's arrays (``pose``, ``shape``, ``transl``, object frame).
        arm_seed: the photo style's forearm seed (:func:`chord.data.photo_style.build_arm`).
    """

    def __init__(self, config: GenerateConfig, obj_vertices: np.ndarray, obj_faces: np.ndarray, grasp: dict,
                 arm_seed: int | None = None):
        from chord.render.maps import MeshRenderer

        hand, _, self.hand_faces = _hand(config)
        self.obj_vertices, self.obj_faces = obj_vertices, obj_faces
        self.pose = torch.as_tensor(grasp["pose"], dtype=torch.float64)[None]
        self.shape = torch.as_tensor(grasp["shape"], dtype=torch.float64)[None]
        self.transl = torch.as_tensor(grasp["transl"], dtype=torch.float64)[None]
        with torch.no_grad():
            out = hand.articulate(self.pose, self.shape, self.transl)
            self.wrist_rest = hand.rest_joints(self.shape)[:, 0]
        self.hand_vertices = out.vertices[0].numpy()
        self.joints = out.joints[0].numpy()
        self.renderers = {
            "object": MeshRenderer(obj_vertices, obj_faces),
            "hand": MeshRenderer(self.hand_vertices, self.hand_faces),
        }
        self.arm = self.palm = None  # the photo style's forearm and palm normal (object frame)
        if config.style == "photo":
            from chord.data.photo_style import build_arm

            self.arm = build_arm(hand, self.shape, self.hand_vertices, out.transforms[0, 0].numpy(), obj_vertices,
                                 obj_faces, 0 if arm_seed is None else arm_seed)
            from chord.hand.skin_regions import skin_regions

            self.skin_regions = skin_regions(hand)
            j = self.joints  # the palm's outward normal (the palm faces -y at rest): index x little MCP about the wrist
            palm = np.cross(j[5] - j[0], j[17] - j[0])
            self.palm = palm / np.linalg.norm(palm)


def arm_seed(config: GenerateConfig, category: str, index: int, g: int) -> int:
    """The seed of grasp ``g``'s forearm (photo style)."""
    return derive_seed(config.seed, _ARM, _category_key(category), index, g)


VIEW_RESCUE = 8
"""A view none of whose first ``view.max_tries`` camera draws passes the visibility rule goes on drawing, up to this
many times as many, under the rescue rule (:data:`RESCUE_HAND_VISIBLE`), before the generator stops with an error.
The draws continue the same random stream, so a view found within ``max_tries`` is the same as before; only views
that would have stopped the run are new."""

RESCUE_HAND_VISIBLE = 0.15
"""The rescue rule: the photo style's hand visibility threshold (``view.photo_min_hand_visible``, 0.95) lowered by
this much. Some grasps hide more than 5 % of the hand behind the object from every side (measured: the large set's
trigger_sprayer-00061-g00, whose 204 of 240 draws that saw both kept at most 94.7 % of the hand visible)."""


def render_view(config: GenerateConfig, scene: GraspScene, category: str, index: int, g: int, v: int) -> tuple[dict, dict]:
    """Render view ``v`` of grasp ``g`` of an instance; returns (arrays, strings) as stored in
    ``samples/<id>.npz``."""
    from chord.hand.transform import transform_hand_params
    from chord.render.appearance import sample_look
    from chord.render.maps import combine_maps
    from chord.render.rgb import RenderMesh, render_rgb

    keys = (_category_key(category), index, g, v)
    rng = np.random.default_rng(derive_seed(config.seed, _VIEW, *keys))
    res = config.res
    elbow = scene.arm.elbow if scene.arm is not None else None
    look_rng = np.random.default_rng(derive_seed(config.seed, _LOOK, *keys))  # photo style: drawn per proposal
    rule = config.view
    for attempt in range(config.view.max_tries * VIEW_RESCUE):
        if attempt == config.view.max_tries:  # none passed: the rescue rule for the rest
            rule = replace(config.view, photo_min_hand_visible=max(
                config.view.min_hand_visible, config.view.photo_min_hand_visible - RESCUE_HAND_VISIBLE))
        view: View | None = propose_view(scene.hand_vertices, scene.obj_vertices, res, rng, config.view, elbow,
                                         scene.palm)
        if view is None:
            continue
        maps = combine_maps({n: r.render(view.T_cam_obj, view.K, res, res) for n, r in scene.renderers.items()})
        o, h = maps.layers["object"], maps.layers["hand"]
        if scene.arm is None:
            if visibility_ok(o.mask, h.mask, maps.visible, rule):
                break
            continue
        # The photo style's rule, cheapest test first: the object alone, then the forearm, then the surroundings
        # (drawn only for a view that passed the others).
        if not visibility_ok(o.mask, h.mask, maps.visible, rule, np.zeros_like(o.mask)):
            continue
        from chord.data.photo_style import arm_occluders, occlusion

        arm_hides = occlusion(maps.depth, arm_occluders(scene.arm, view.T_cam_obj, len(scene.hand_vertices)),
                              view.T_cam_obj, view.K, res)
        if not visibility_ok(o.mask, h.mask, maps.visible, rule, arm_hides):
            continue
        photo = _photo_view(config, scene, view, maps.depth, look_rng, arm_hides)
        if visibility_ok(o.mask, h.mask, maps.visible, rule, photo[2]):
            break
    else:
        raise RuntimeError(
            f"no view of {fmt.grasp_id(fmt.instance_id(category, index), g)} passed the visibility rule "
            f"in {config.view.max_tries * VIEW_RESCUE} tries ({VIEW_RESCUE} x view.max_tries, the last under the rescue "
            f"rule: at least {rule.photo_min_hand_visible:.0%} of the hand visible)"
        )
    R, t = view.T_cam_obj[:3, :3], view.T_cam_obj[:3, 3]
    obj_cam, hand_cam = scene.obj_vertices @ R.T + t, scene.hand_vertices @ R.T + t
    T = torch.as_tensor(view.T_cam_obj)[None]
    root_cam, transl_cam = transform_hand_params(T, scene.pose[:, 0], scene.transl, scene.wrist_rest)
    pose_cam = scene.pose.clone()
    pose_cam[:, 0] = root_cam
    joints_cam = scene.joints @ R.T + t
    if scene.arm is not None:
        meshes, look, _ = photo
    else:
        centre = 0.5 * (obj_cam.mean(0) + hand_cam.mean(0))
        look = sample_look(look_rng, res, res, mesh_names=("object", "hand"), centre=centre)
        # solid textures are evaluated in the object frame: they stick to the object (and, the
        # grasp being rigid, to the hand) across the views
        T_obj_cam = np.linalg.inv(view.T_cam_obj)
        meshes = [RenderMesh(obj_cam, scene.obj_faces, T_obj_cam), RenderMesh(hand_cam, scene.hand_faces, T_obj_cam)]
    if config.renderer == "blender":
        from chord.render.blender import render_rgb_blender

        # one Cycles thread per worker process when several run at once
        threads = 0 if mp.current_process().name == "MainProcess" else 1
        rgb = render_rgb_blender(meshes, view.K, res, res, look, samples=config.blender_samples, threads=threads)
    else:
        rgb = render_rgb(meshes, view.K, res, res, look, supersample=config.supersample)
    arrays = {
        "rgb": np.clip(np.round(rgb * 255), 0, 255).astype(np.uint8),
        "obj_depth": o.depth,
        "hand_depth": h.depth,
        "obj_normal": o.normal.astype(np.float16),
        "hand_normal": h.normal.astype(np.float16),
        "obj_mask": o.mask,
        "hand_mask": h.mask,
        "visible": maps.visible,
        "K": view.K,
        "K_full": view.K_full,
        "crop_box": view.crop_box,
        "hand_pose": pose_cam[0].numpy(),
        "hand_shape": scene.shape[0].numpy(),
        "hand_transl": transl_cam[0].numpy(),
        "joints_cam": joints_cam,
        "hand_verts_cam": hand_cam.astype(np.float32),
        "T_cam_obj": view.T_cam_obj,
    }
    iid = fmt.instance_id(category, index)
    gid = fmt.grasp_id(iid, g)
    strings = {
        "category": category,
        "instance_id": iid,
        "grasp_id": gid,
        "sample_id": fmt.sample_id(gid, v),
        "look": json.dumps(look.to_dict()),
    }
    return arrays, strings


def _photo_view(config: GenerateConfig, scene: GraspScene, view: View, near_depth: np.ndarray,
                look_rng: np.random.Generator, arm_hides: np.ndarray) -> tuple:
    """The photo style's meshes, look and occlusion mask of a proposed view (``(meshes, look,
    occluded)``, see :func:`chord.data.photo_style.photo_meshes_and_look`); ``near_depth`` (H,W) is
    the depth of the nearer of hand and object (0 where neither), ``arm_hides`` (H,W) what the forearm
    hides there (the occlusion mask adds the surroundings')."""
    from chord.data.photo_style import occlusion, photo_meshes_and_look

    R, t = view.T_cam_obj[:3, :3], view.T_cam_obj[:3, 3]
    obj_cam, hand_cam = scene.obj_vertices @ R.T + t, scene.hand_vertices @ R.T + t
    meshes, look, occluders = photo_meshes_and_look(look_rng, scene.arm, view.T_cam_obj, view.up, obj_cam,
                                                    scene.obj_faces, hand_cam, config.res, scene.skin_regions)
    return meshes, look, arm_hides | occlusion(near_depth, occluders, view.T_cam_obj, view.K, config.res)


def instance_complete(root: Path, config: GenerateConfig, category: str, index: int) -> bool:
    """The instance file and all its grasp and sample files exist."""
    iid = fmt.instance_id(category, index)
    gids = [fmt.grasp_id(iid, g) for g in range(config.grasps)]
    return fmt.instance_path(root, iid).is_file() and all(fmt.grasp_path(root, gid).is_file() for gid in gids) \
        and all(fmt.sample_path(root, fmt.sample_id(gid, v)).is_file() for gid in gids for v in range(config.views))


def make_instance_views(root: Path, config: GenerateConfig, category: str, index: int) -> int:
    """Make what is missing of one instance: its file, its grasps (batched), every grasp's views;
    returns the number of samples it holds."""
    from chord.io.process import guard_worker

    guard_worker()  # in a pool worker: Ctrl-C is the parent's, and the worker exits when the parent dies
    n = config.grasps * config.views
    if instance_complete(root, config, category, index):
        return n
    iid = fmt.instance_id(category, index)
    inst = build_instance(config, category, index)
    make_instance(root, config, category, index, instance=inst)
    grasps = make_grasps(root, config, category, index, range(config.grasps), instance=inst)
    V, F = inst.mesh.vertices.astype(np.float64), inst.mesh.faces.astype(np.int64)
    for g, grasp in grasps.items():
        gid = fmt.grasp_id(iid, g)
        missing = [v for v in range(config.views) if not fmt.sample_path(root, fmt.sample_id(gid, v)).is_file()]
        if not missing:
            continue
        scene = GraspScene(config, V, F, grasp, arm_seed=arm_seed(config, category, index, g))
        for v in missing:
            arrays, strings = render_view(config, scene, category, index, g, v)
            fmt.write_npz(fmt.sample_path(root, strings["sample_id"]), arrays, strings)
    return n


# ----------------------------------------------------------------------------- the driver


def _worker_init():
    torch.set_num_threads(1)
    os.environ.setdefault("OMP_NUM_THREADS", "1")


def _run_job(job):
    root, config, (category, index) = job
    return make_instance_views(Path(root), config, category, index)


def _progress(total: int, desc: str, enabled: bool):
    from tqdm import tqdm

    return tqdm(total=total, desc=desc, unit="sample", disable=not enabled, dynamic_ncols=True, leave=True)


def _run(jobs: list, workers: int, bar) -> None:
    if workers <= 1:
        threads = torch.get_num_threads()
        torch.set_num_threads(1)
        try:
            for job in jobs:
                bar.update(_run_job(job))
        finally:
            torch.set_num_threads(threads)
        return
    pool = _spawn_ignoring_sigint(workers)
    try:
        for n in pool.imap_unordered(_run_job, jobs):
            bar.update(n)
    except BaseException:
        _stop_workers(pool)
        raise
    # Done: the workers leave on the queue's sentinel (no signal needed).
    pool.close()
    pool.join()


STOP_GRACE_SECONDS = 5.0
"""How long an interrupted run waits for its workers to leave on SIGTERM before it kills them."""


def _stop_workers(pool) -> None:
    """End an interrupted run's workers. The pool's own ``terminate`` (in a helper thread, so that its order
    stays: take the task queue's lock, then SIGTERM the workers, each of which deletes its temporaries and
    exits) gets :data:`STOP_GRACE_SECONDS`; a worker still alive then (its handler could not run: its main
    thread waits in a call no signal interrupts) is killed, which lets ``terminate`` finish."""
    import threading

    workers = list(pool._pool)
    stopper = threading.Thread(target=pool.terminate, name="chord-pool-stop", daemon=True)
    stopper.start()
    stopper.join(STOP_GRACE_SECONDS)
    if stopper.is_alive():
        for p in workers:
            if p.exitcode is None:
                p.kill()
        stopper.join(STOP_GRACE_SECONDS)


def _spawn_ignoring_sigint(workers: int):
    """A spawn pool whose workers start with Ctrl-C ignored: the parent ignores SIGINT while it starts them
    (an ignored signal stays ignored across exec, and Python then installs no KeyboardInterrupt handler),
    so a Ctrl-C during their start-up prints no traceback of theirs; the parent alone handles it."""
    import signal
    import threading

    if threading.current_thread() is not threading.main_thread():
        return mp.get_context("spawn").Pool(workers, initializer=_worker_init)
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        return mp.get_context("spawn").Pool(workers, initializer=_worker_init)
    finally:
        signal.signal(signal.SIGINT, previous)


def instance_order(config: GenerateConfig) -> list[tuple[str, int]]:
    """Every ``(category, index)`` of the dataset, flattened category by category: the order
    of the files in ``SHA256SUMS`` and the order shards deal the instances out in."""
    return [(cat, i) for cat in config.categories for i in range(instance_count(config, cat))]


def expected_files(config: GenerateConfig, instances: Collection[str] | None = None) -> dict[str, list[str]]:
    """Relative paths of every data file a complete dataset has, by kind; with ``instances``
    (instance ids), only the files of those instances (a shard's)."""
    out: dict[str, list[str]] = {"instances": [], "grasps": [], "samples": []}
    for cat, i in instance_order(config):
        iid = fmt.instance_id(cat, i)
        if instances is not None and iid not in instances:
            continue
        out["instances"].append(f"instances/{iid}.npz")
        for g in range(config.grasps):
            gid = fmt.grasp_id(iid, g)
            out["grasps"].append(f"grasps/{gid}.npz")
            out["samples"] += [f"samples/{fmt.sample_id(gid, v)}.npz" for v in range(config.views)]
    return out


def all_files(files: dict[str, list[str]]) -> list[str]:
    """The paths of :func:`expected_files` in ``SHA256SUMS`` order: instances, grasps, samples."""
    return [p for kind in ("instances", "grasps", "samples") for p in files[kind]]


def base_manifest(config: GenerateConfig) -> dict:
    """The manifest of a dataset being generated (status ``"in progress"``); a function of the
    config and the code (``code``: :func:`chord.io.version.code_version`) alone, so every run and every
    shard of a config writes the same one."""
    from chord.io.version import code_version

    return {
        "format": fmt.FORMAT_NAME,
        "version": fmt.FORMAT_VERSION,
        "code": code_version(),
        "config": to_dict(config),
        "seed": config.seed,
        "splits": make_splits(config),
        "status": "in progress",
        "counts": {k: len(v) for k, v in expected_files(config).items()},
        **_objects_record(config),
    }


def _objects_record(config: GenerateConfig) -> dict:
    """The manifest's record of the imported meshes: per instance id the file, checksum, import
    report and anchor notes; and the meshes skipped, with their reasons."""
    if not config.objects:
        return {}
    by_cat, skipped = library(config)
    objects = {fmt.instance_id(cat, config.instances + k): obj.record()
               for cat in config.categories for k, obj in enumerate(by_cat.get(cat, []))}
    return {"objects": objects, "skipped_objects": skipped}


def refuse_other_dataset(root: Path, config: GenerateConfig) -> None:
    """Refuse to write into ``root`` if its manifest records another format version or config.

    Raises:
        ValueError: naming the version, or every differing config field.
    """
    if not (root / "manifest.json").exists():
        return
    old = fmt.read_manifest(root)
    if old.get("version") != fmt.FORMAT_VERSION:
        raise ValueError(f"{root} holds a dataset of format version {old.get('version')}; this chord writes "
                         f"version {fmt.FORMAT_VERSION} and cannot resume it: use another --out")
    # through config_of_manifest: fields added since (e.g. objects) read as their defaults
    require_same(to_dict(config_of_manifest(old)), config, f"the dataset in {root}")
    if config.objects:
        now = {iid: rec["sha256"] for iid, rec in _objects_record(config)["objects"].items()}
        was = {iid: rec["sha256"] for iid, rec in old.get("objects", {}).items()}
        if now != was:
            changed = sorted(set(now.items()) ^ set(was.items()))
            raise ValueError(f"the meshes in {config.objects} changed since {root} was started "
                             f"({', '.join(sorted({i for i, _ in changed}))}): use another --out")


def finish_dataset(root: Path, config: GenerateConfig, digests: dict[str, str], seconds: float) -> dict:
    """Write ``SHA256SUMS`` (every data file's ``digests``, in :func:`all_files` order), then the
    complete manifest; returns the manifest. Single runs, shard finalisation and
    ``chord data merge`` all end here, so their outputs are the same bytes (but for
    ``seconds_last_run``)."""
    sums = "".join(f"{digests[p]}  {p}\n" for p in all_files(expected_files(config)))
    with atomic_path(root / "SHA256SUMS") as tmp:
        tmp.write_text(sums)
    manifest = {**base_manifest(config), "status": "complete", "sha256sums": sha256_file(root / "SHA256SUMS"),
                "seconds_last_run": round(seconds, 1)}
    fmt.write_json(root / "manifest.json", manifest)
    return manifest


def make_items(root: Path, config: GenerateConfig, items: list[tuple[str, int]], workers: int, progress: bool) -> None:
    """Make what is missing of ``items`` (``(category, index)``), one job per instance: its file, its
    grasps, their views (the instance is built once, and its grasps optimised as one batch)."""
    todo = [(str(root), config, (c, i)) for c, i in items if not instance_complete(root, config, c, i)]
    total = len(items) * config.grasps * config.views
    try:
        with _progress(total, "samples", progress) as bar:
            bar.update(total - len(todo) * config.grasps * config.views)
            _run(todo, workers, bar)
    except BaseException:
        # A worker stopped by SIGKILL (see _stop_workers) leaves its file in progress: remove this run's.
        fmt.remove_stale_temporaries(root, {fmt.instance_id(c, i) for c, i in items})
        raise


def begin_run(root: Path, config: GenerateConfig, log=print, instances: Collection[str] | None = None,
              label: str = "") -> tuple[dict[str, list[str]], int]:
    """Everything a run does before it makes files: check the renderer, refuse another
    dataset in ``root``, delete stale temporaries, log what it will make and write the
    in-progress manifest; returns the files the run makes (:func:`expected_files`) and how
    many of their samples are already on disk.

    With ``instances`` (a shard run: ``chord.data.shards``) the run makes only those
    instances' files, deletes only their temporaries, and writes the manifest only if
    ``root`` has none (every shard of a config writes the same one).
    """
    if config.renderer == "blender":
        from chord.render.blender import blender_python

        blender_python()  # fail now, in one line, if no Blender Python is configured
    for cat in config.categories:  # before anything is written
        if instance_count(config, cat) == 0:
            raise ValueError(f"no {cat} instances: instances=0 and {config.objects} holds no usable {cat} mesh")
    root.mkdir(parents=True, exist_ok=True)
    refuse_other_dataset(root, config)
    stale = fmt.remove_stale_temporaries(root, instances)
    files = expected_files(config, instances)
    from chord.data.integrity import verify_existing

    verify_existing(root, all_files(files), log)  # a changed or corrupt file is deleted, then made again
    done = sum((root / p).is_file() for p in files["samples"])
    log(
        f"chord data generate: {label}{len(files['instances'])} instances, {len(files['grasps'])} grasps, "
        f"{len(files['samples'])} samples at {config.res}px -> {root}"
        + (f" (resuming: {done} samples on disk, {stale} stale temporary files removed)" if done or stale else "")
    )
    for rec in library(config)[1]:
        log(f"chord data generate: skipped {rec['file']} ({rec['category']}): {rec['reason']}")
    if instances is None or not (root / "manifest.json").exists():
        fmt.write_json(root / "manifest.json", base_manifest(config))
    return files, done


def generate(root: str | Path, config: GenerateConfig, workers: int = 1, progress: bool = True, log=print) -> dict:
    """Generate (or resume) a dataset in ``root``; returns the final manifest.

    (``chord.data.shards.generate_shard`` makes one of N slices of it instead.)

    Raises:
        ValueError: ``root`` holds a dataset made with a different config.
    """
    root = Path(root)
    files, done = begin_run(root, config, log)
    start = time.time()
    make_items(root, config, instance_order(config), workers, progress)
    elapsed = time.time() - start
    manifest = finish_dataset(root, config, {p: sha256_file(root / p) for p in all_files(files)}, elapsed)
    total = len(files["samples"])
    log(f"chord data generate: complete, {total} samples ({total - done} new in {elapsed:.1f} s)")
    return manifest
