"""``chord data check``: validate a generated dataset (files, shapes, checksums, splits)."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import trimesh

from chord.data import comic_format as fmt
from chord.io.checksum import sha256_file


@dataclass
class CheckReport:
    """What :func:`check_dataset` found: ``problems`` (one line each), counts, and summary
    lines (the spread of the hand shapes)."""

    problems: list[str] = field(default_factory=list)
    counts: dict[str, int] = field(default_factory=dict)
    summary: list[str] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return not self.problems


def _check_sample(path: Path, sid: str, res: int, n_hand_verts: int | None, problems: list[str],
                  sensor: tuple[int, int] | None = None) -> int | None:
    """Append the problems of one sample file (unreadable, wrong arrays, bad content); returns the hand's
    vertex count (from the first readable sample) for the next one."""
    try:
        d = fmt.read_npz(path, tuple(fmt.SAMPLE_ARRAYS) + fmt.SAMPLE_STRINGS)
    except (FileNotFoundError, ValueError) as e:
        problems.append(str(e))
        return n_hand_verts
    for name, (dtype, shape) in fmt.SAMPLE_ARRAYS.items():
        a = d[name]
        if name == "hand_verts_cam" and n_hand_verts is None and a.ndim == 2:
            n_hand_verts = a.shape[0]
        want = tuple({"H": res, "W": res, "V": n_hand_verts}.get(s, s) for s in shape)
        if a.dtype != np.dtype(dtype) or a.shape != want:
            problems.append(f"{path}: {name} is {a.dtype}{list(a.shape)}, expected {dtype}{list(want)}")
            return n_hand_verts
    if str(d["sample_id"]) != sid:
        problems.append(f"{path}: sample_id {str(d['sample_id'])!r} does not match the file name")
    problems += [f"{path}: {p}" for p in fmt.sample_problems({k: d[k] for k in fmt.SAMPLE_ARRAYS}, sensor)]
    vis = d["visible"]
    if not (
        np.array_equal(vis > 0, d["obj_mask"] | d["hand_mask"])
        and d["obj_mask"][vis == 1].all()
        and d["hand_mask"][vis == 2].all()
    ):
        problems.append(f"{path}: visible disagrees with the object and hand masks")
    return n_hand_verts


def _shards_hint(root: Path) -> str:
    """For an unfinished folder of shard runs: which shards are complete, and what to do."""
    from chord.data.shards import read_records

    try:
        records = read_records(root)
    except ValueError as e:
        return f" ({e})"
    if not records:
        return ""
    count = records[0].shard.count
    done = sorted(r.shard.index for r in records if r.data.get("status") == "complete")
    return (f" (shards: {len(done)} of {count} complete{': ' + ', '.join(f'{k}/{count}' for k in done) if done else ''}; "
            f"finish the others, then `chord data merge`)")


def check_dataset(root: str | Path, verify_checksums: bool = True) -> CheckReport:
    """Validate a dataset folder; every problem is one line naming the file."""
    from chord.data.generate import config_of_manifest, expected_files

    root = Path(root)
    report = CheckReport()
    problems = report.problems
    try:
        manifest = fmt.read_manifest(root)
        config = config_of_manifest(manifest)
    except (FileNotFoundError, ValueError, KeyError, TypeError) as e:
        problems.append(str(e))
        return report
    if manifest.get("status") != "complete":
        problems.append(f"{root / 'manifest.json'}: status is {manifest.get('status')!r}, not 'complete'"
                        + _shards_hint(root))
    files = expected_files(config)
    report.counts = {k: len(v) for k, v in files.items()}
    for paths in files.values():
        for p in paths:
            if not (root / p).is_file():
                problems.append(f"{root / p}: missing file")
    # checksums
    sums_path = root / "SHA256SUMS"
    if verify_checksums and sums_path.is_file():
        if manifest.get("sha256sums") != sha256_file(sums_path):
            problems.append(f"{sums_path}: does not match the checksum recorded in manifest.json")
        for line in sums_path.read_text().splitlines():
            digest, _, rel = line.partition("  ")
            if (root / rel).is_file() and sha256_file(root / rel) != digest:
                problems.append(f"{root / rel}: checksum mismatch (file changed or corrupt)")
    elif verify_checksums:
        problems.append(f"{sums_path}: missing file")
    # splits
    splits = manifest.get("splits", {})
    seen: dict[str, str] = {}
    for split in fmt.SPLITS:
        for iid in splits.get(split, []):
            if iid in seen:
                problems.append(f"{root / 'manifest.json'}: instance {iid} is in both {seen[iid]} and {split}")
            seen[iid] = split
    all_instances = {Path(p).stem for p in files["instances"]}
    if set(seen) != all_instances:
        problems.append(f"{root / 'manifest.json'}: splits do not cover exactly the dataset's instances")
    report.counts.update({f"{s}_instances": len(splits.get(s, [])) for s in fmt.SPLITS})
    # instances
    for p in files["instances"]:
        path = root / p
        if not path.is_file():
            continue
        try:
            d = fmt.read_npz(path, fmt.INSTANCE_ARRAYS + fmt.INSTANCE_STRINGS)
        except ValueError as e:
            problems.append(str(e))
            continue
        V, F = d["vertices"], d["faces"]
        bad = [k for k in ("vertices", "sdf_points", "sdf") if not np.isfinite(d[k]).all()]
        if bad:
            problems.append(f"{path}: {', '.join(bad)} hold NaN or inf")
            continue
        if V.ndim != 2 or V.shape[1] != 3 or F.ndim != 2 or F.shape[1] != 3 or F.min() < 0 or F.max() >= len(V):
            problems.append(f"{path}: mesh arrays are malformed")
        elif not trimesh.Trimesh(V, F, process=False).is_watertight:  # the format promises closed instances
            problems.append(f"{path}: the object mesh is not watertight (its SDF samples have no inside)")
        if d["sdf_points"].shape != (config.sdf_points, 3) or d["sdf"].shape != (config.sdf_points,):
            problems.append(f"{path}: SDF samples are not ({config.sdf_points},3) and ({config.sdf_points},)")
    # grasps: the hand shapes
    shapes = []
    for p in files["grasps"]:
        if (root / p).is_file():
            try:
                g = fmt.read_npz(root / p, fmt.GRASP_ARRAYS)
            except ValueError as e:
                problems.append(str(e))
                continue
            bad = [k for k in fmt.GRASP_ARRAYS if not np.isfinite(g[k]).all()]
            if bad:
                problems.append(f"{root / p}: {', '.join(bad)} hold NaN or inf")
            else:
                shapes.append(g["shape"])
    if shapes:
        report.summary += hand_shape_summary(np.stack(shapes), config.hand)
    # samples
    n_verts = None
    for p in files["samples"]:
        path = root / p
        if path.is_file():
            n_verts = _check_sample(path, path.stem, config.res, n_verts, problems, tuple(config.view.sensor))
    return report


def hand_shape_summary(shapes: np.ndarray, backend: str = "open") -> list[str]:
    """Lines describing the spread of (G,B) grasp hand shapes: per-coefficient SD and hand lengths."""
    sd = shapes.std(axis=0)
    lines = [f"hand shapes: {len(shapes)} grasps, coefficient SD {sd.mean():.2f} on average "
             f"(per coefficient {' '.join(f'{v:.2f}' for v in sd)}), range [{shapes.min():.2f}, {shapes.max():.2f}]"]
    from chord.hand import load_hand_model
    from chord.hand.measure import hand_length

    try:
        length = hand_length(load_hand_model(backend), shapes).numpy() * 1000.0
    except (OSError, ValueError) as e:  # MANO without its file
        return lines + [f"hand lengths: unavailable ({e})"]
    lines.append(f"hand lengths (wrist to middle fingertip): mean {length.mean():.1f} mm, SD {length.std():.1f} mm, "
                 f"range {length.min():.1f}-{length.max():.1f} mm")
    return lines
