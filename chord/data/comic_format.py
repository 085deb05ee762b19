"""The on-disk format of chord's COMIC-style datasets (see docs/data_format.md).

::

    DIR/
      manifest.json             format, version, config, seed, splits, counts, status
      SHA256SUMS                sha256 of every data file (``sha256sum -c`` format)
      instances/<instance>.npz  object mesh (canonical frame) + SDF samples
      grasps/<grasp>.npz        hand pose / shape / translation in the object frame
      samples/<sample>.npz      one rendered view (RGB, maps, masks, K, hand, T_cam_obj)
      shards/<K>-of-<N>.json    shard records, in a folder shard runs wrote into (chord.data.shards)

Identifiers: ``<category>-<i:05d>`` (instance), ``<instance>-g<j:02d>`` (grasp),
``<grasp>-v<k:02d>`` (sample). Every file is written to a temporary name beside it and
renamed, so a file either is complete or does not exist.
"""

from __future__ import annotations

import json
import os
import re
import zipfile
import zlib
from collections.abc import Collection
from pathlib import Path

import numpy as np

from chord.io.atomic import atomic_path

FORMAT_NAME = "chord-comic"
FORMAT_VERSION = 2  # 2: the manifest's config holds the grasp settings and the hand-shape clip
SPLITS = ("train", "val", "test")

# name -> (dtype, shape with "H"/"W"/"V" placeholders) of the arrays in a sample file
SAMPLE_ARRAYS: dict[str, tuple[str, tuple]] = {
    "rgb": ("uint8", ("H", "W", 3)),
    "obj_depth": ("float32", ("H", "W")),
    "hand_depth": ("float32", ("H", "W")),
    "obj_normal": ("float16", ("H", "W", 3)),
    "hand_normal": ("float16", ("H", "W", 3)),
    "obj_mask": ("bool", ("H", "W")),
    "hand_mask": ("bool", ("H", "W")),
    "visible": ("uint8", ("H", "W")),
    "K": ("float64", (3, 3)),
    "K_full": ("float64", (3, 3)),
    "crop_box": ("float64", (4,)),
    "hand_pose": ("float64", (16, 3)),
    "hand_shape": ("float64", (10,)),
    "hand_transl": ("float64", (3,)),
    "joints_cam": ("float64", (21, 3)),
    "hand_verts_cam": ("float32", ("V", 3)),
    "T_cam_obj": ("float64", (4, 4)),
}
SAMPLE_STRINGS = ("category", "instance_id", "grasp_id", "sample_id", "look")
INSTANCE_ARRAYS = ("vertices", "faces", "sdf_points", "sdf")
INSTANCE_STRINGS = ("category", "instance_id", "params")
GRASP_ARRAYS = ("pose", "shape", "transl")
GRASP_STRINGS = ("instance_id", "grasp_id", "template", "quality")


def instance_id(category: str, index: int) -> str:
    return f"{category}-{index:05d}"


def grasp_id(instance: str, index: int) -> str:
    return f"{instance}-g{index:02d}"


def sample_id(grasp: str, index: int) -> str:
    return f"{grasp}-v{index:02d}"


_SAMPLE_RE = re.compile(r"^(?P<instance>.+-\d{5})-g(?P<grasp>\d{2})-v(?P<view>\d{2})$")


def parse_sample_id(sid: str) -> tuple[str, str]:
    """``(instance_id, grasp_id)`` of a sample id."""
    m = _SAMPLE_RE.match(sid)
    if m is None:
        raise ValueError(f"not a chord sample id: {sid!r}")
    return m["instance"], f"{m['instance']}-g{m['grasp']}"


def instance_path(root: Path, iid: str) -> Path:
    return Path(root) / "instances" / f"{iid}.npz"


def grasp_path(root: Path, gid: str) -> Path:
    return Path(root) / "grasps" / f"{gid}.npz"


def sample_path(root: Path, sid: str) -> Path:
    return Path(root) / "samples" / f"{sid}.npz"


def write_npz(path: Path, arrays: dict, strings: dict[str, str] | None = None) -> None:
    """Write arrays (and strings, as 0-d unicode arrays) to a compressed npz, atomically."""
    payload = {k: np.asarray(v) for k, v in arrays.items()}
    payload.update({k: np.asarray(str(v)) for k, v in (strings or {}).items()})
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as f:
            np.savez_compressed(f, **payload)


_KIND_OF_FOLDER = {"samples": "sample", "instances": "instance", "grasps": "grasp"}


def read_npz(path: Path, required: tuple[str, ...] = ()) -> dict[str, np.ndarray]:
    """Read an npz written by :func:`write_npz` (no pickles), with errors naming the file.

    Every array is decompressed here, so a damaged file fails now, in one line
    (``corrupt sample NAME (PATH: why)``; ``instance`` or ``grasp`` for those folders), and
    never later inside a reader.

    Raises:
        FileNotFoundError: the file is missing. ValueError: it is not a readable npz (a bad zip,
        a failed decompression, a truncated or malformed array), or a ``required`` key is missing.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: missing file")
    try:
        with np.load(path, allow_pickle=False) as z:
            data = {k: z[k] for k in z.files}
    except (zipfile.BadZipFile, zlib.error, OSError, ValueError, EOFError, KeyError, RuntimeError) as e:
        kind = _KIND_OF_FOLDER.get(path.parent.name, "file")
        why = " ".join(str(e).split()) or type(e).__name__
        raise ValueError(f"corrupt {kind} {path.stem} ({path}: not a readable npz: {why})") from None
    missing = [k for k in required if k not in data]
    if missing:
        raise ValueError(f"{path}: missing keys {missing}")
    return data


def sample_problems(d: dict[str, np.ndarray], sensor: tuple[int, int] | None = None) -> list[str]:
    """What is wrong with the content of a sample's arrays (one line each, without the file name):
    NaN or inf anywhere, ``T_cam_obj`` not a rigid transform with a proper rotation in front of the
    camera, intrinsics with focal lengths that are not positive or (``K_full``, with the ``sensor``
    (width, height)) a principal point outside the frame, masks that disagree with the depth maps.
    An empty list: the content is sound. The arrays' dtypes and shapes are checked by the caller
    (:data:`SAMPLE_ARRAYS`)."""
    from chord.io.validate import check_intrinsics, check_pose

    problems = []
    for name, value in d.items():
        a = np.asarray(value)
        if a.dtype.kind == "f" and not np.isfinite(a).all():
            problems.append(f"{name}: {int((~np.isfinite(a)).sum())} of {a.size} values are NaN or inf")
    if problems:
        return problems
    checks = []
    if "T_cam_obj" in d:
        checks.append(lambda: check_pose(d["T_cam_obj"], "T_cam_obj", min_depth=0.0))
    if "K" in d and "rgb" in d:
        h, w = d["rgb"].shape[:2]
        checks.append(lambda: check_intrinsics(d["K"], w, h, "K", margin=float("inf")))
    if "K_full" in d and sensor is not None:
        checks.append(lambda: check_intrinsics(d["K_full"], sensor[0], sensor[1], "K_full", margin=0.0))
    for check in checks:
        try:
            check()
        except ValueError as e:
            problems.append(str(e))
    for part in ("obj", "hand"):
        mask, depth = d.get(f"{part}_mask"), d.get(f"{part}_depth")
        if mask is not None and depth is not None:
            if (np.asarray(depth) < 0).any():
                problems.append(f"{part}_depth: negative depths")
            if not np.array_equal(mask, np.asarray(depth) > 0):
                problems.append(f"{part}_mask disagrees with {part}_depth > 0")
    return problems


def read_sample(path: Path, sensor: tuple[int, int] | None = None) -> dict[str, np.ndarray]:
    """A sample file's arrays (:func:`read_npz` with every :data:`SAMPLE_ARRAYS` and :data:`SAMPLE_STRINGS`),
    its content checked (:func:`sample_problems`).

    Raises:
        FileNotFoundError: missing. ValueError: ``corrupt sample NAME (...)``, naming the first problem.
    """
    path = Path(path)
    d = read_npz(path, tuple(SAMPLE_ARRAYS) + SAMPLE_STRINGS)
    problems = sample_problems({k: d[k] for k in SAMPLE_ARRAYS}, sensor)
    if problems:
        more = f"; and {len(problems) - 1} more" if len(problems) > 1 else ""
        raise ValueError(f"corrupt sample {path.stem} ({path}: {problems[0]}{more})")
    return d


def write_json(path: Path, data: dict) -> None:
    with atomic_path(path) as tmp:
        tmp.write_text(json.dumps(data, indent=2, sort_keys=True) + "\n")


def read_manifest(root: Path) -> dict:
    """The manifest of a dataset, checked for format and version."""
    path = Path(root) / "manifest.json"
    if not path.is_file():
        raise FileNotFoundError(f"{path}: missing file (is {root} a chord dataset?)")
    try:
        manifest = json.loads(path.read_text())
    except json.JSONDecodeError as e:
        raise ValueError(f"{path}: not valid JSON ({e})") from None
    if manifest.get("format") != FORMAT_NAME:
        raise ValueError(f"{path}: format {manifest.get('format')!r} is not {FORMAT_NAME!r}")
    version = manifest.get("version")
    if not isinstance(version, int) or version > FORMAT_VERSION:
        raise ValueError(f"{path}: format version {version!r} is newer than this chord reads ({FORMAT_VERSION})")
    return manifest


# a temporary of an instance's data file: ".<instance>[-gNN[-vNN]].npz.<random>.npz" (chord.io.atomic)
_TEMP_OWNER_RE = re.compile(r"^\.(?P<instance>.+?-\d{5})(?:-g\d{2}(?:-v\d{2})?)?\.npz\.")


def remove_stale_temporaries(root: Path, instances: Collection[str] | None = None) -> int:
    """Delete temporary files left by a killed writer (``.<name>.*``); returns how many.

    With ``instances`` (a shard run, which may share ``root`` with other shards running at the
    same time), only the temporaries of those instances' instance, grasp and sample files are
    deleted: another shard's temporaries are files it is still writing.
    """
    n = 0
    for sub in ("instances", "grasps", "samples") + ((".",) if instances is None else ()):
        folder = Path(root) / sub
        if not folder.is_dir():
            continue
        for entry in os.scandir(folder):
            if not (entry.name.startswith(".") and entry.is_file()):
                continue
            if instances is not None:
                owner = _TEMP_OWNER_RE.match(entry.name)
                if owner is None or owner["instance"] not in instances:
                    continue
            os.remove(entry.path)
            n += 1
    return n
