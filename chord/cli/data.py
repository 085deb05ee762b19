"""``chord data``: COMIC-style datasets: generate (resumable, shardable), merge shards, check, show."""

from __future__ import annotations

import os
import sys
from pathlib import Path

from chord.cli.registry import CLIError, Settings, command, group, resolve_config

group("data", "COMIC-style datasets: generate, merge shards, check, show")


def _generate_arguments(p) -> None:
    p.add_argument("--out", type=Path, required=True, help="dataset folder (created; an existing one is resumed)")
    p.add_argument("--workers", type=int, default=2, help="worker processes (default: 2); the data do not depend on it")
    p.add_argument("--blender-python", type=Path, default=None,
                   help="Python interpreter with bpy for --set renderer=blender (default: $CHORD_BLENDER_PYTHON)")
    p.add_argument("--no-progress", action="store_true", help="no progress bars (log lines only)")
    p.add_argument("--shard", default=None, metavar="K/N",
                   help="make only shard K of N (1 <= K <= N): every N-th instance from the K-th, with all its grasps "
                   "and views. N such runs (a SLURM array, a job list), into one shared --out or into separate "
                   "folders joined by `chord data merge`, give the same dataset as one run (docs/data_format.md)")


def _generate_presets():
    from chord.data.generate import PRESETS

    return PRESETS


@command("data generate", help="render a dataset: instances x grasps x camera views (resumable, seeded)",
         description="Render a COMIC-style dataset: for each category, INSTANCES procedural objects (and, with "
         "--objects DIR, your meshes of DIR/<category>/, imported and grasped from their own geometry), GRASPS "
         "synthesised grasps each, VIEWS random camera views each; RGB, hand/object depth, normals, masks, K, hand "
         "pose/shape/joints, T_cam_obj; splits by instance. With --objects and no --categories, the categories are "
         "those of the meshes. Interrupted runs resume where they stopped; the same seed gives the same arrays. "
         "Format: docs/data_format.md.",
         arguments=_generate_arguments,
         settings=Settings(_generate_presets, "default", "data",
                           flags=("categories", "instances", "objects", "grasps", "views", "res", "seed", "sdf_points",
                                  "renderer"),
                           what="the dataset (GenerateConfig; 'fast' has short grasp optimisations for smoke runs)",
                           example="view.max_tries=10 grasp.close_iters=60 hand_shape_clip=2"))
def cmd_data_generate(args) -> int:
    """``chord data generate``: make (or resume) a COMIC-style dataset."""
    from chord.data.generate import generate
    from chord.data.shards import generate_shard, parse_shard

    if args.workers < 1:
        raise CLIError(f"--workers must be at least 1, got {args.workers}")
    shard = None if args.shard is None else parse_shard(args.shard)
    if args.config_flag_objects and args.config_flag_categories is None:
        from chord.objects.library import scan_library

        # the categories of the meshes (``--categories`` adds procedural ones of others)
        found = dict.fromkeys(src.category for src in scan_library(args.config_flag_objects))
        args.config_flag_categories = ",".join(found)
    config = resolve_config(args)
    if args.blender_python is not None:
        os.environ["CHORD_BLENDER_PYTHON"] = str(args.blender_python)  # inherited by the workers
    if shard is None:
        generate(args.out, config, workers=args.workers, progress=not args.no_progress)
    else:
        generate_shard(args.out, config, shard, workers=args.workers, progress=not args.no_progress)
    return 0


def _merge_arguments(p) -> None:
    p.add_argument("folders", nargs="+", type=Path, metavar="FOLDER",
                   help="the shard folders to join (with --out), or the one shared folder to finalise (without)")
    p.add_argument("--out", type=Path, default=None,
                   help="the merged dataset's folder (created; may be one of the FOLDERs); default: finalise the "
                   "single FOLDER in place")
    p.add_argument("--copy", action="store_true",
                   help="copy the files (default: hard-link them where the filesystem allows, else copy)")
    p.add_argument("--no-checksums", action="store_true",
                   help="trust the shard records' SHA-256s instead of re-hashing every file (faster; "
                   "`chord data check` verifies the result anyway)")


@command("data merge", help="join the shard folders of `data generate --shard K/N` into one dataset, or finalise "
         "a shared one",
         description="Join the folders of shard runs (chord data generate --shard K/N) into --out, or, without "
         "--out, finalise the one folder all the shards wrote into. Checks that the shards have the same config and "
         "cover every instance once, then writes manifest.json and SHA256SUMS: the result is byte for byte the "
         "dataset of one run. Run it when no shard is writing. Format: docs/data_format.md.",
         arguments=_merge_arguments)
def cmd_data_merge(args) -> int:
    """``chord data merge``: join shard folders into one dataset, or finalise a shared one in place."""
    from chord.data.shards import merge

    if args.out is None and len(args.folders) != 1:
        raise CLIError("without --out, name the one folder every shard wrote into (it is finalised in place); "
                       "to join separate shard folders, give --out DIR")
    out = args.folders[0] if args.out is None else args.out
    merge(out, args.folders, link=not args.copy, verify=not args.no_checksums)
    return 0


def _check_arguments(p) -> None:
    p.add_argument("dir", type=Path, help="dataset folder")
    p.add_argument("--no-checksums", action="store_true", help="skip the SHA-256 verification (faster)")
    p.add_argument("--max-problems", type=int, default=20, help="problems listed before summarising (default: 20)")


@command("data check", help="validate a dataset: files, shapes, masks vs depth, checksums, splits",
         arguments=_check_arguments)
def cmd_data_check(args) -> int:
    """``chord data check``: validate a dataset; exit 1 listing every problem."""
    from chord.data.check import check_dataset

    if not args.dir.is_dir():
        raise CLIError(f"{args.dir}: no such dataset folder" if not args.dir.exists() else f"{args.dir}: not a folder")
    report = check_dataset(args.dir, verify_checksums=not args.no_checksums)
    for line in report.problems[: args.max_problems]:
        print(f"problem: {line}")
    if len(report.problems) > args.max_problems:
        print(f"... and {len(report.problems) - args.max_problems} more problems")
    counts = ", ".join(f"{v} {k}" for k, v in report.counts.items())
    if report.ok:
        print(f"ok: {args.dir}: {counts}")
    for line in report.summary:
        print(line)
    if report.ok:
        return 0
    print(f"chord: error: {args.dir} has {len(report.problems)} problem(s) ({counts})", file=sys.stderr)
    return 1


def _show_arguments(p) -> None:
    p.add_argument("dir", type=Path, help="dataset folder")
    p.add_argument("-n", type=int, default=16, help="number of samples, one row each (default: 16)")
    p.add_argument("--split", choices=("train", "val", "test"), default=None, help="only this split (default: all)")
    p.add_argument("--seed", type=int, default=0, help="seed of the random choice of samples (default: 0)")
    p.add_argument("--tile", type=int, default=128, help="tile size in pixels (default: 128)")
    p.add_argument("--out", type=Path, default=None, help="output PNG (default: DIR/contact_sheet.png)")


@command("data show", help="contact sheet of random samples: RGB, overlay, masks, depth, normals",
         arguments=_show_arguments)
def cmd_data_show(args) -> int:
    """``chord data show``: contact sheet of random samples (RGB, overlay, masks, depth, normals)."""
    from chord.viz.contact_sheet import save_image_atomic
    from chord.viz.data_sheet import dataset_contact_sheet

    if args.n < 1:
        raise CLIError(f"-n must be at least 1, got {args.n}")
    sheet = dataset_contact_sheet(args.dir, n=args.n, split=args.split, seed=args.seed, tile=args.tile)
    out = args.out or args.dir / "contact_sheet.png"
    save_image_atomic(sheet, out)
    print(f"wrote {out}")
    return 0
