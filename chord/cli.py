"""The ``chord`` command line."""

from __future__ import annotations

import argparse
import logging
import os
import platform
import re
import sys
from dataclasses import replace
from pathlib import Path

from chord.io.process import guard_spawning_worker

guard_spawning_worker()  # a dataset worker importing this module as it starts: Ctrl-C is the parent's


class CLIError(Exception):
    """A user-facing error: printed as one line, exit status 2."""


def atomic_dir(path: Path, what: str):
    """:func:`chord.io.atomic.atomic_dir`: a command's whole output written into a temporary folder and
    moved onto ``path`` at the end (imported here on use: ``chord --help`` stays light)."""
    from chord.io.atomic import atomic_dir as _atomic_dir

    return _atomic_dir(path, what)


HAND_BACKENDS = ("open", "mano")


def _add_hand_options(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--hand",
        choices=HAND_BACKENDS,
        default=os.environ.get("CHORD_HAND_MODEL", "open").strip().lower() or "open",
        help="hand model backend (default: $CHORD_HAND_MODEL or 'open', the shipped open hand)",
    )
    parser.add_argument(
        "--mano-path",
        type=Path,
        default=os.environ.get("CHORD_MANO_PATH"),
        help="your MANO_RIGHT.pkl, needed with --hand mano (default: $CHORD_MANO_PATH)",
    )


def _load_hand(args):
    from chord.hand import load_hand_model

    if args.hand == "mano":
        if args.mano_path is None:
            raise CLIError("--hand mano needs --mano-path (or $CHORD_MANO_PATH) pointing to MANO_RIGHT.pkl")
        return load_hand_model("mano", path=args.mano_path)
    return load_hand_model("open")


# ----------------------------------------------------------------------------- configs on the command line


def all_presets() -> dict:
    """Every named preset, ``{"data.fast": GenerateConfig(...), "prior.dit.paper": DITConfig(...), ...}``.

    Each component owns its presets (a ``PRESETS`` mapping beside its config); this is the one
    table of their public names.
    """
    from chord.bench.chord import PRESETS as EVAL_CHORD
    from chord.bench.preceding import PRESETS as EVAL_PRECEDING
    from chord.data.generate import PRESETS as DATA
    from chord.demo import PRESETS as DEMO
    from chord.grasp.synthesis import PRESETS as GRASP
    from chord.prior.methods import METHODS
    from chord.recon.pipeline import PRESETS as RECON
    from chord.train.chord import PRESETS as CHORD
    from chord.train.iknet import PRESETS as IKNET
    from chord.train.preceding import PRESETS as PRECEDING

    out = {f"data.{k}": v for k, v in DATA.items()}
    out |= {f"grasp.{k}": v for k, v in GRASP.items()}
    for name, method in METHODS.items():
        out |= {f"prior.{name}.{k}": v for k, v in method.presets.items()}
    out |= {f"train.preceding.{k}": v for k, v in PRECEDING.items()}
    out |= {f"train.iknet.{k}": v for k, v in IKNET.items()}
    out |= {f"train.chord.{k}": v for k, v in CHORD.items()}
    out |= {f"eval.preceding.{k}": v for k, v in EVAL_PRECEDING.items()}
    out |= {f"eval.chord.{k}": v for k, v in EVAL_CHORD.items()}
    out |= {f"recon.{k}": v for k, v in RECON.items()}
    out |= {f"demo.{k}": v for k, v in DEMO.items()}
    return out


def _add_run_options(p: argparse.ArgumentParser) -> None:
    """``--out``, ``--resume`` and ``--no-progress`` of every ``chord train`` command."""
    p.add_argument("--out", type=Path, required=True, help="run folder (created)")
    p.add_argument("--resume", action="store_true", help="continue the run in --out from its last checkpoint")
    p.add_argument("--no-progress", action="store_true", help="no progress bars (CSV/TensorBoard logs only)")


def _add_eval_options(p: argparse.ArgumentParser) -> None:
    """``--data``, ``--split``, ``--out`` and ``--no-progress`` of every ``chord eval`` command."""
    p.add_argument("--data", type=Path, required=True, help="chord dataset folder")
    p.add_argument("--split", choices=("test", "val", "train", "all"), default="test", help="split (default: test)")
    p.add_argument("--out", type=Path, required=True, help="output folder")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def _add_photo_model_options(p: argparse.ArgumentParser) -> None:
    """--ckpt, --grasp-pose and --landmarker: what `chord reconstruct` and `chord app` run on photos."""
    p.add_argument("--ckpt", type=Path, default=None,
                   help="a `chord train chord --out RUN` folder (RUN/gn, RUN/gs; default: the shipped weights)")
    p.add_argument("--grasp-pose", type=Path, default=None,
                   help="grasp-pose file giving the object's pose from the hand (benchmarks/grasp_pose.py --out; "
                   "default: the shipped one)")
    p.add_argument("--landmarker", type=Path, default=None,
                   help="MediaPipe hand landmarker .task bundle (default: the one `chord setup landmarker` wrote)")


def _flag_value_text(value) -> str:
    return ",".join(str(v) for v in value) if isinstance(value, tuple) else str(value)


def _add_config_options(p: argparse.ArgumentParser, presets: dict, default: str, flags: tuple[str, ...] = (),
                        what: str = "", example: str = "") -> None:
    """``--preset``, ``--config FILE.yaml``, ``--set KEY=VALUE`` and one flag per field named in
    ``flags``; the flags' types, help and defaults come from the config's fields."""
    from chord.config import field_docs, is_sequence_field

    base = presets[default]
    cls, docs = type(base), field_docs(type(base))
    g = p.add_argument_group(
        "settings",
        f"{what or cls.__name__}: applied in order preset < --config files < the flags below < --set. "
        f"`chord config show` prints a preset as YAML with every field explained.",
    )
    for name in flags:
        seq = is_sequence_field(cls, name)
        g.add_argument("--" + name.replace("_", "-"), dest=f"config_flag_{name}", default=None,
                       metavar="A,B,..." if seq else name.upper(),
                       help=f"{docs[name]} (config field {name}; default: {_flag_value_text(getattr(base, name))})")
    g.add_argument("--preset", choices=sorted(presets), default=default,
                   help=f"named settings to start from (default: {default})")
    g.add_argument("--config", action="append", type=Path, default=[], metavar="FILE.yaml",
                   help="YAML file of settings (nested keys as in `chord config show`); repeatable, later files win")
    g.add_argument("--set", action="extend", nargs="+", default=[], metavar="KEY=VALUE",
                   help=f"override settings by their dotted keys, e.g. --set {example or 'seed=3'} "
                   "(lists: a,b or [a,b]); repeatable")
    p.set_defaults(config_presets=presets, config_flags=flags)


def _resolve_config(args, base=None):
    """The config a command runs with: its preset (or ``base``), then ``--config``, flags and ``--set``."""
    from chord.config import resolve

    base = args.config_presets[args.preset] if base is None else base
    flags = [f"{n}={getattr(args, 'config_flag_' + n)}" for n in args.config_flags
             if getattr(args, "config_flag_" + n) is not None]
    return resolve(base, files=args.config, overrides=[*flags, *args.set])


def cmd_config_list(args) -> int:
    """``chord config list``: every named preset and what it configures."""
    for name, config in all_presets().items():
        doc = (type(config).__doc__ or "").strip().splitlines()[0]
        print(f"{name:24s} {type(config).__name__:16s} {doc}")
    return 0


def cmd_config_show(args) -> int:
    """``chord config show NAME``: a preset (after any --config/--set) as YAML, each field explained."""
    from chord.config import resolve, to_yaml

    presets = all_presets()
    if args.name not in presets:
        raise CLIError(f"unknown preset {args.name!r}; choose one of: {', '.join(presets)}")
    config = resolve(presets[args.name], files=args.config, overrides=args.set)
    sys.stdout.write(to_yaml(config, comments=not args.no_comments))
    return 0


def cmd_info(args) -> int:
    """``chord info``: versions, the hand backend in use, GPU visibility."""
    import numpy
    import torch
    import torchvision

    import chord

    print(f"chord        {chord.__version__}")
    print(f"python       {platform.python_version()} ({sys.executable})")
    print(f"torch        {torch.__version__}")
    print(f"torchvision  {torchvision.__version__}")
    print(f"numpy        {numpy.__version__}")
    try:
        hand = _load_hand(args)
        detail = f"{hand.num_vertices} vertices, {len(hand.faces)} faces"
        print(f"hand model   {hand.backend} ({detail}; {hand.metadata.get('path', '')})")
    except (CLIError, OSError, ValueError) as e:
        print(f"hand model   {args.hand}: unavailable ({e})")
    if torch.cuda.is_available():
        names = ", ".join(torch.cuda.get_device_name(i) for i in range(torch.cuda.device_count()))
        print(f"gpu          yes: {names}")
    else:
        print("gpu          none visible (CPU only)")
    print(f"cpu threads  {torch.get_num_threads()}")
    return 0


def cmd_hand_sheet(args) -> int:
    """``chord hand sheet``: render the hand model's contact sheet to a PNG."""
    from chord.viz.contact_sheet import hand_contact_sheet, save_image_atomic

    if args.out.suffix.lower() != ".png":
        raise CLIError(f"--out must be a .png file, got {args.out}")
    hand = _load_hand(args)
    image = hand_contact_sheet(hand, seed=args.seed, n_poses=args.poses, tile=args.tile)
    save_image_atomic(image, args.out)
    print(f"wrote {args.out} ({image.width}x{image.height}): rest views, shape modes +-2, {args.poses} sampled poses")
    return 0


def cmd_hand_export(args) -> int:
    """``chord hand export``: write the rest or a random plausible posed hand as OBJ."""
    import torch

    from chord.hand import joint_limits, sample_plausible_poses
    from chord.io.mesh import write_obj

    hand = _load_hand(args)
    if args.pose == "random":
        g = torch.Generator().manual_seed(args.seed)
        pose = sample_plausible_poses(1, joint_limits(hand), generator=g, random_root=False)
    else:
        pose = torch.zeros(1, 16, 3)
    shape = torch.zeros(1, hand.num_betas)
    if args.shape:
        values = [float(v) for v in args.shape.split(",")]
        if len(values) > hand.num_betas:
            raise CLIError(f"--shape takes at most {hand.num_betas} comma-separated values")
        shape[0, : len(values)] = torch.tensor(values)
    with torch.no_grad():
        out = hand.articulate(pose, shape)
    write_obj(args.out, out.vertices[0].numpy(), hand.faces.numpy())
    print(f"wrote {args.out}: {hand.num_vertices} vertices, {len(hand.faces)} faces ({args.pose} pose)")
    return 0


def _write_json(path: Path, data) -> None:
    import json

    from chord.io.atomic import atomic_path

    with atomic_path(path) as tmp:
        tmp.write_text(json.dumps(data, indent=1, default=float))


def cmd_objects_sample(args) -> int:
    """``chord objects sample``: generate instances of a category, write meshes, parameters
    and a contact sheet."""
    from chord.io.mesh import write_obj
    from chord.objects import get_category, sample_instance
    from chord.viz.contact_sheet import object_contact_sheet, save_image_atomic

    cat = get_category(args.category)
    if args.n < 1:
        raise CLIError(f"-n must be at least 1, got {args.n}")
    instances, records = [], []
    for i in range(args.n):
        seed = args.seed + i
        inst = sample_instance(cat.name, seed)
        name = f"{cat.name}_{seed:05d}"
        write_obj(args.out / f"{name}.obj", inst.mesh.vertices, inst.mesh.faces)
        records.append({"file": f"{name}.obj", "seed": seed, "extents_m": inst.mesh.extents.tolist(),
                        "volume_cm3": inst.mesh.volume * 1e6, "watertight": bool(inst.mesh.is_watertight),
                        "params": inst.params})
        instances.append(inst)
        print(f"[{i + 1}/{args.n}] {name}.obj  {' x '.join(f'{e * 100:.1f}' for e in inst.mesh.extents)} cm", flush=True)
    _write_json(args.out / "instances.json", {"category": cat.name, "symmetry": cat.symmetry.kind,
                                              "frame": cat.frame, "instances": records})
    sheet = object_contact_sheet(instances, tile=args.tile)
    save_image_atomic(sheet, args.out / "contact_sheet.png")
    print(f"wrote {args.n} meshes, instances.json and contact_sheet.png to {args.out}")
    return 0


def cmd_objects_import(args) -> int:
    """``chord objects import``: put a real mesh into a category's canonical frame."""
    from chord.io.mesh import write_obj
    from chord.objects.canonical import import_mesh

    imported = import_mesh(args.mesh, args.category, up=args.up, front=args.front, units=args.units)
    write_obj(args.out, imported.mesh.vertices, imported.mesh.faces)
    for line in imported.report:
        print(f"  {line}")
    print(f"wrote {args.out}: units {imported.units}, extents "
          f"{' x '.join(f'{e * 100:.1f}' for e in imported.mesh.extents)} cm, watertight {imported.watertight}")
    return 0


def cmd_grasp(args) -> int:
    """``chord grasp``: synthesise grasps of generated instances or of an imported mesh; write
    meshes, quality and stability figures, a contact sheet."""
    import torch

    from chord.config import to_dict
    from chord.grasp.physics import SIM_MAX_DISPLACEMENT_CM, simulate_instance_grasp
    from chord.grasp.quality import hand_part_labels
    from chord.grasp.synthesis import HandGeometry, synthesize_grasp
    from chord.io.mesh import write_obj
    from chord.objects import get_category, sample_instance
    from chord.viz.contact_sheet import grasp_contact_sheet, save_image_atomic

    cat = get_category(args.category)
    if args.n < 1:
        raise CLIError(f"-n must be at least 1, got {args.n}")
    settings = _resolve_config(args)
    imported = None
    if args.mesh is not None:
        from chord.objects.anchors import imported_instance
        from chord.objects.canonical import import_mesh

        try:
            imported = imported_instance(import_mesh(args.mesh, cat.name, up=args.up, front=args.front,
                                                     units=args.units))
        except (OSError, ValueError) as e:
            raise CLIError(str(e)) from None
        for line in imported.params["anchor_notes"]:
            print(f"{args.mesh.name}: {line}")
    elif args.up or args.front or args.units != "auto":
        raise CLIError("--up, --front and --units apply to --mesh only")
    hand = _load_hand(args)
    geo = HandGeometry(hand)
    faces = hand.faces.cpu().numpy()
    labels = hand_part_labels(hand.weights.detach().cpu().numpy())
    items, records, names, notes = [], [], [], []
    for i in range(args.n):
        seed = args.seed + i
        inst = imported if imported is not None else sample_instance(cat.name, seed)
        grasp = synthesize_grasp(hand, inst, seed=seed, template=args.template, settings=settings, geometry=geo)
        name = f"{args.mesh.stem}_g{seed:03d}" if imported is not None else f"{cat.name}_{seed:05d}"
        if imported is None or i == 0:
            object_file = f"{args.mesh.stem}_object.obj" if imported is not None else f"{name}_object.obj"
            write_obj(args.out / object_file, inst.mesh.vertices, inst.mesh.faces)
        write_obj(args.out / f"{name}_hand.obj", grasp.vertices, faces)
        q = grasp.quality
        record = {"object": object_file, "hand": f"{name}_hand.obj", "seed": seed,
                  "template": grasp.template, "hand_model": hand.backend,
                  "pose": grasp.pose.tolist(), "shape": grasp.shape.tolist(), "transl": grasp.transl.tolist(),
                  "quality": q.to_dict(), "plausible": q.plausible}
        line = (f"[{i + 1}/{args.n}] {name}: {grasp.template}; penetration {q.penetration_depth_mm:.2f} mm, "
                f"intersection {q.intersection_volume_cm3:.2f} cm3, fingers in contact: "
                f"{', '.join(q.contact_fingers) or 'none'}, thumb opposition {q.opposition_deg:.0f} deg")
        note = f"opp {q.opposition_deg:.0f}"
        if not args.no_sim:
            sim = simulate_instance_grasp(grasp.vertices, labels, inst)
            record["simulation"] = {"displacement_cm": sim.displacement_cm, "rotation_deg": sim.rotation_deg,
                                    "stable": sim.stable, "object_parts": sim.object_parts}
            record["plausible"] = q.plausible and sim.stable
            line += f", simulation displacement {sim.displacement_cm:.1f} cm"
            note += f" sim {sim.displacement_cm:.1f}cm"
        line += f"; plausible {record['plausible']}"
        records.append(record)
        items.append((inst, grasp))
        names.append(f"{name} {grasp.template}")
        notes.append(note)
        print(line, flush=True)
    out = {"category": cat.name, "frame": "object canonical (m)", "settings": to_dict(settings),
           "plausible_rule": "penetration <= 5 mm, intersection <= 2 cm3, >= 3 fingers in contact, thumb opposition "
           f">= 90 deg{'' if args.no_sim else f', simulation displacement <= {SIM_MAX_DISPLACEMENT_CM} cm'}",
           "grasps": records}
    if imported is not None:
        out["mesh"] = {"file": str(args.mesh), "anchor_notes": imported.params["anchor_notes"]}
    _write_json(args.out / "grasps.json", out)
    with torch.no_grad():
        save_image_atomic(grasp_contact_sheet(items, faces, names=names, notes=notes), args.out / "contact_sheet.png")
    print(f"wrote {args.n} grasps (hand + object OBJ), grasps.json and contact_sheet.png to {args.out}")
    return 0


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
    config = _resolve_config(args)
    if args.blender_python is not None:
        os.environ["CHORD_BLENDER_PYTHON"] = str(args.blender_python)  # inherited by the workers
    if shard is None:
        generate(args.out, config, workers=args.workers, progress=not args.no_progress)
    else:
        generate_shard(args.out, config, shard, workers=args.workers, progress=not args.no_progress)
    return 0


def cmd_data_merge(args) -> int:
    """``chord data merge``: join shard folders into one dataset, or finalise a shared one in place."""
    from chord.data.shards import merge

    if args.out is None and len(args.folders) != 1:
        raise CLIError("without --out, name the one folder every shard wrote into (it is finalised in place); "
                       "to join separate shard folders, give --out DIR")
    out = args.folders[0] if args.out is None else args.out
    merge(out, args.folders, link=not args.copy, verify=not args.no_checksums)
    return 0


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


def cmd_prior_build(args) -> int:
    """``chord prior build``: a category prior from a dataset's training instances."""
    from chord.prior import build_prior, get_method, load_shapes

    method = get_method(args.method)
    if args.preset not in method.presets:
        raise CLIError(f"--preset {args.preset}: the {method.name} prior has the presets {sorted(method.presets)}")
    config = _resolve_config(args, method.presets[args.preset])
    shapes = load_shapes(args.data, args.category, split="train")
    print(f"chord prior build: {args.method} prior of {len(shapes)} {shapes.category} training instances from {args.data}")
    prior = build_prior(config, shapes, out=args.out, progress=not args.no_progress, checkpoint_dir=args.checkpoint_dir)
    print(f"wrote {args.out}: {len(prior.vertices)} vertices, {prior.metadata['seconds']:.1f} s")
    return 0


def _print_run(args, result, digits: int = 4) -> None:
    """Where a ``chord train`` run left its checkpoints and logs, with its final validation losses."""
    shown = ", ".join(f"{k} {v:.{digits}f}" for k, v in sorted(result.metrics.items()) if k.startswith("val/"))
    print(f"trained {args.out}: last checkpoint {result.last}, best {result.best}" + (f"; {shown}" if shown else ""))
    print(f"logs: {args.out}/logs (CSV), {args.out}/tensorboard (tensorboard --logdir {args.out}/tensorboard)")


def cmd_train_preceding(args) -> int:
    """``chord train preceding``: train the hand-pose and object-pose model on a dataset."""
    from chord.train.preceding import train_preceding

    experiment = _resolve_config(args)
    _print_run(args, train_preceding(args.data, args.out, experiment, resume=args.resume,
                                     progress=not args.no_progress))
    return 0


WEIGHTS_USED: list[dict] = []
"""Every weights file the running command loaded: ``{"name", "file", "sha256", "shipped"}``, stored with its
results (eval ``metrics.json``, ``reconstruct``'s ``weights.json``); reset by :func:`main`."""


def _given_weights(path: Path, name: str, flag: str) -> Path:
    """A weights file the user named (``--ckpt``, ``--preceding``, ...): its SHA-256 printed on stderr and
    recorded in :data:`WEIGHTS_USED` (a missing file is left for its loader to report)."""
    from chord.io.checksum import sha256_file

    if Path(path).is_file():
        digest = sha256_file(path)
        print(f"chord: {flag} {path}: sha256 {digest}", file=sys.stderr)
        WEIGHTS_USED.append({"name": name, "file": str(path), "sha256": digest, "shipped": False})
    return path


def _weights_file(given: Path | None, name: str, flag: str) -> Path:
    """``given`` (:func:`_given_weights`), or the shipped weights ``name`` (SHA-256 checked against the manifest)."""
    if given is not None:
        return _given_weights(given, name, flag.split()[0])
    from chord.io.weights import read_manifest, shipped_weights

    try:
        path = shipped_weights(name)
    except FileNotFoundError as e:
        raise CLIError(f"{e}; pass {flag}") from None
    digest = next(e["sha256"] for e in read_manifest() if e["name"] == name)
    WEIGHTS_USED.append({"name": name, "file": str(path), "sha256": digest, "shipped": True})
    return path


def cmd_train_chord(args) -> int:
    """``chord train chord``: train G_N and/or G_S on a dataset, each stage its own run folder."""
    from chord.train.chord import train_chord

    experiment = _resolve_config(args)
    if args.priors is not None:
        experiment = replace(experiment, data=replace(experiment.data, priors=str(args.priors)))
    results = train_chord(args.data, args.out, experiment, stage=args.stage, resume=args.resume,
                          progress=not args.no_progress)
    for stage, result in results.items():
        _print_run(argparse.Namespace(out=args.out / stage), result)
    return 0


def cmd_train_iknet(args) -> int:
    """``chord train iknet``: train IKNet on random hands (and a dataset's grasp poses)."""
    from chord.train.iknet import train_iknet

    experiment = _resolve_config(args)
    _print_run(args, train_iknet(args.out, experiment, data=args.data, resume=args.resume,
                                 progress=not args.no_progress), digits=5)
    return 0


def cmd_eval_preceding(args) -> int:
    """``chord eval preceding``: keypoint, IK-hand and object-pose errors of a checkpoint on a split."""
    from chord.bench.preceding import METRICS, evaluate_preceding, write_report
    from chord.recon.models import load_preceding

    config = _resolve_config(args)
    ckpt = _weights_file(args.ckpt, "preceding", "--ckpt RUN/checkpoints/best.ckpt")
    model = load_preceding(ckpt)
    iknet, iknet_file = None, None
    if config.hand_pose.ik == "iknet":
        from chord.hand import load_hand_model
        from chord.models.iknet import load_iknet

        iknet_file = _weights_file(args.iknet, "iknet", "--iknet RUN/checkpoints/best.ckpt")
        iknet = load_iknet(iknet_file, load_hand_model())
    rows, refs, timing = evaluate_preceding(model, args.data, args.split, config, iknet, progress=not args.no_progress)
    from chord.config import to_dict

    with atomic_dir(args.out, "chord eval preceding") as out:
        metrics = write_report(rows, refs, out, {"checkpoint": str(ckpt), "iknet": iknet_file and str(iknet_file),
                                                 "weights": list(WEIGHTS_USED), "data": str(args.data),
                                                 "split": args.split, "config": to_dict(config), **timing})
    print(f"{'':16s}" + "".join(f"{m:>16s}" for m in METRICS))
    for name, summary in [("all", metrics["model"]["overall"]), *metrics["model"]["per_category"].items(),
                          ("reference", metrics["reference"]["overall"])]:
        print(f"{name:16s}" + "".join(f"{summary[m]['median']:16.1f}" if m in summary else f"{'-':>16s}"
                                      for m in METRICS))
    print(f"(medians; {metrics['model']['samples']} samples; IK {timing['ik']}: {timing['ik_ms_per_hand']:.2f} ms per "
          f"hand) wrote {args.out}/metrics.json, samples.csv, cdf.png")
    return 0


def _chord_models(args):
    """G_N and G_S of ``--ckpt RUN`` (RUN/gn, RUN/gs best checkpoints), else the shipped ones; the
    priors travel with G_S."""
    from chord.recon.models import load_chord, stage_checkpoint

    if args.ckpt is None:
        return load_chord(_weights_file(None, "chord-gn", "--ckpt RUN"), _weights_file(None, "chord-gs", "--ckpt RUN"))
    return load_chord(_given_weights(stage_checkpoint(args.ckpt, "gn"), "chord-gn", "--ckpt"),
                      _given_weights(stage_checkpoint(args.ckpt, "gs"), "chord-gs", "--ckpt"))


def _preceding_models(ckpt: Path | None, ik: str, hand, ik_key: str):
    """The preceding network (``ckpt``, else the shipped one) and, for ``ik == "iknet"``, the shipped IKNet."""
    from chord.recon.models import load_preceding

    preceding = load_preceding(_weights_file(ckpt, "preceding", "--preceding RUN/checkpoints/best.ckpt"))
    if ik != "iknet":
        return preceding, None
    from chord.models.iknet import load_iknet

    return preceding, load_iknet(_weights_file(None, "iknet", f"--set {ik_key}=optim"), hand)


def _read_image(path: Path):
    """A photo or rendered image as (H,W,3) uint8 RGB (chord.recon.photo.read_photo)."""
    from chord.recon.photo import read_photo

    try:
        return read_photo(path)
    except ValueError as e:
        raise CLIError(f"{path}: {e}") from None


def _read_json_array(path: Path, key: str, shape: tuple[int, ...]):
    import json

    import numpy as np

    try:
        value = np.asarray(json.loads(Path(path).read_text())[key], dtype=np.float64)
    except (OSError, ValueError, KeyError, TypeError) as e:
        raise CLIError(f"{path}: needs a JSON object with {key!r} ({type(e).__name__}: {e})") from None
    if value.shape != shape:
        raise CLIError(f"{path}: {key!r} must have shape {list(shape)}, got {list(value.shape)}")
    return value


def _intrinsics(text: str | None, width: int, height: int):
    """--K fx,fy,cx,cy, else the photo default (chord.recon.photo.parse_intrinsics)."""
    from chord.recon.photo import parse_intrinsics

    try:
        return parse_intrinsics(text, width, height)
    except ValueError as e:
        raise CLIError(f"--K: {e}") from None


def cmd_reconstruct(args) -> int:
    """``chord reconstruct``: the whole pipeline on one image."""
    import torch
    import trimesh

    from chord.hand import load_hand_model
    from chord.objects.categories import category_names
    from chord.recon.photo import image_tensor, reconstruct_crop
    from chord.recon.pipeline import Estimate, Reconstructor, estimate_from_image, hand_estimate

    if args.category not in category_names():  # normalised by _check_common_arguments
        raise CLIError(f"unknown category {args.category!r}; choose one of {', '.join(category_names())}")
    config = _resolve_config(args)
    rgb = _read_image(args.image)
    H, W = rgb.shape[:2]
    K = _intrinsics(args.K, W, H)
    models = _chord_models(args)
    if args.category not in models.priors:
        raise CLIError(f"the weights know no {args.category!r} (they have {', '.join(models.categories)})")
    hand = load_hand_model()
    reconstructor = Reconstructor(models, hand, config)
    T_given = _read_json_array(args.object_pose, "T_cam_obj", (4, 4)) if args.object_pose is not None else None
    object_from = args.object_from
    if object_from == "auto":  # the typical grasp places the prior closer than the shipped network (docs/models.md)
        object_from = "preceding" if args.preceding is not None else "grasp"
    need_preceding = (args.hand is None and args.hand_from == "preceding") or (T_given is None and object_from == "preceding")
    preceding = iknet = None
    if need_preceding:
        preceding, iknet = _preceding_models(args.preceding, config.hand_pose.ik, hand, "hand_pose.ik")
    elif config.hand_pose.ik == "iknet":
        from chord.models.iknet import load_iknet

        iknet = load_iknet(_weights_file(None, "iknet", "--set hand_pose.ik=optim"), hand)
    grasp = None
    if T_given is None and object_from == "grasp":
        from chord.models.grasp_pose import load_grasp_pose

        grasp = load_grasp_pose(_weights_file(args.grasp_pose, "grasp-pose", "--grasp-pose FILE"))
    left, source = False, "given" if T_given is not None else object_from
    if args.hand is None and args.hand_from == "landmarks":
        from chord.recon.landmarks import HandLandmarker
        from chord.recon.photo import NoHandError, reconstruct_photo

        try:
            with HandLandmarker(args.landmarker) as landmarker:
                photo = reconstruct_photo(rgb, args.category, reconstructor, hand, landmarker,
                                          object_pose=grasp, preceding=preceding if object_from == "preceding" else None,
                                          K=K, iknet=iknet, T_cam_obj=T_given)
        except (NoHandError, FileNotFoundError, ImportError, ValueError) as e:
            raise CLIError(f"{args.image}: {e}") from None
        mesh, hand_mesh, message, seconds = photo.mesh, photo.hand_mesh, photo.message, photo.seconds
        left, source = photo.left, photo.object_pose_source
    else:
        image = image_tensor(rgb)
        if args.hand is not None:
            fields = hand_estimate(hand, _read_json_array(args.hand, "hand_pose", (16, 3)),
                                   _read_json_array(args.hand, "hand_shape", (10,)),
                                   _read_json_array(args.hand, "hand_transl", (3,)))
            T_pre = None
        else:
            side = max(H, W)
            square = torch.zeros(3, side, side)
            square[:, :H, :W] = image
            est = estimate_from_image(preceding, square, torch.from_numpy(K).float(), args.category, hand, config, iknet)
            fields = {k: getattr(est, k) for k in ("hand_vertices", "hand_transforms", "joints_cam", "hand_pose",
                                                   "hand_shape", "hand_transl")}
            T_pre = est.T_cam_prior
        if T_given is not None:
            T = T_given
        elif object_from == "preceding":
            T = T_pre if T_pre is not None else estimate_from_image(
                preceding, image, torch.from_numpy(K).float(), args.category, hand, config, iknet).T_cam_prior
        else:
            T = grasp.predict(fields["hand_transforms"][0], args.category)
        est = Estimate(category=args.category, T_cam_prior=T, **fields)
        rec, _ = reconstruct_crop(reconstructor, image, K, est)
        mesh, message, seconds = rec.mesh, rec.message, rec.seconds
        hand_mesh = trimesh.Trimesh(est.hand_vertices, hand.faces.numpy(), process=False)
    if mesh is None:
        print(f"chord: {args.image}: {message}; wrote no mesh", file=sys.stderr)
        return 1
    import json

    from chord.viz.recon import HAND_RGB, OBJECT_RGB, write_reconstruction

    with atomic_dir(args.out, "chord reconstruct") as out:
        written = write_reconstruction(out, image_tensor(rgb), torch.from_numpy(K).float(), mesh, hand_mesh)
        if args.turntable:
            from chord.viz.turntable import write_turntable_gif

            written.append(write_turntable_gif(out / "turntable.gif", [(mesh, OBJECT_RGB), (hand_mesh, HAND_RGB)]))
        (out / "weights.json").write_text(json.dumps({"image": str(args.image), "weights": WEIGHTS_USED}, indent=2))
        written.append(out / "weights.json")
    print(f"reconstructed a {args.category} ({len(mesh.vertices)} vertices, {sum(seconds.values()):.2f} s; "
          f"{'left hand, mirrored; ' if left else ''}object pose: {source}): wrote "
          f"{', '.join(p.name for p in written)} to {args.out}")
    return 0


def cmd_setup_landmarker(args) -> int:
    """``chord setup landmarker``: the hand landmarker's models from the mediapipe 0.10.21 wheel."""
    from chord.recon.landmarks import build_bundle, default_bundle, install_landmarker

    out = args.out or default_bundle()
    try:
        if args.wheel is not None:
            print(f"wrote {build_bundle(args.wheel, out)}")
        else:
            install_landmarker(out)
    except (ValueError, RuntimeError) as e:
        raise CLIError(str(e)) from None
    return 0


def cmd_eval_chord(args) -> int:
    """``chord eval chord``: reconstruct a split and score it against the ground truth."""
    from chord.bench.chord import evaluate_chord, mean_table, write_chord_report
    from chord.config import to_dict
    from chord.hand import load_hand_model
    from chord.recon.pipeline import Reconstructor
    from chord.viz.contact_sheet import save_image_atomic
    from chord.viz.recon import reconstruction_sheet

    config = _resolve_config(args)
    models = _chord_models(args)
    hand = load_hand_model()
    preceding = iknet = None
    if config.pose == "est":
        preceding, iknet = _preceding_models(args.preceding, config.recon.hand_pose.ik, hand, "recon.hand_pose.ik")
    with atomic_dir(args.out, "chord eval chord") as out:  # a reused --out never mixes runs; a failed run leaves none
        rows, refs, results = evaluate_chord(Reconstructor(models, hand, config.recon), hand, args.data, args.split,
                                             config, preceding, iknet, meshes_dir=out / "meshes",
                                             progress=not args.no_progress)
        metrics = write_chord_report(rows, refs, out, {"ckpt": str(args.ckpt), "weights": list(WEIGHTS_USED),
                                                       "data": str(args.data), "split": args.split,
                                                       "config": to_dict(config)})
        picks = results[:: max(1, len(results) // 12)][:12]
        items = [{**s, "mesh": rec.mesh, "label": f"{s['sample_id']}"} for s, rec in picks]
        save_image_atomic(reconstruction_sheet(items), out / "contact_sheet.png")
    print(mean_table(metrics))
    print(f"({metrics['model']['samples']} reconstructed, {metrics['no_surface']} without a surface; pose {config.pose}) "
          f"wrote {args.out}/metrics.json, samples.csv, meshes/, contact_sheet.png")
    return 0


def cmd_bench(args) -> int:
    """``chord bench``: train, evaluate and report the rows of the paper's tables named; draw their bar charts."""
    from chord.bench.harness import EvalData, run_table, table_tag
    from chord.bench.table_report import chart_series, table_lines
    from chord.bench.tables import POSE_LABELS, get_table
    from chord.viz.charts import Bars, bar_charts

    names = [t.strip() for t in args.table.split(",") if t.strip()]
    if not names:
        raise CLIError("--table: name at least one table (A-F)")
    try:
        tables = [get_table(n) for n in names]
    except ValueError as e:
        raise CLIError(f"--table: {e}") from None
    for table in tables:
        table.check_available()  # before any work: one line, exit 2
    rows = [r.strip() for r in args.rows.split(",") if r.strip()] if args.rows else None
    if rows and len(tables) > 1:
        raise CLIError("--rows selects rows of one table; name one table with --table")
    eval_data = EvalData()
    if args.dataset != "comic":
        if args.root is None:
            raise CLIError(f"--dataset {args.dataset} needs --root PATH (the local copy of the dataset)")
        if any(t.name != "F" for t in tables):
            raise CLIError(f"--dataset {args.dataset}: only Table F (per category) evaluates on a public dataset")
        eval_data = EvalData(args.dataset, str(args.root))
    for table in tables:  # one process: the tables' G_S rows share their prepared samples
        records = run_table(table, args.data, args.out, args.preset, args.priors, progress=not args.no_progress,
                            rows=rows, seed=args.seed, eval_data=eval_data)
        lines = table_lines(table, records)
        panels = [Bars(*chart_series(table, lines, pose), title=POSE_LABELS[pose], ylabel="Chamfer distance (mm²)")
                  for pose in table.poses]
        folder = args.out / table_tag(table, args.seed, eval_data)
        seed = "" if args.seed is None else f", G_S seed {args.seed}"
        bar_charts(panels, folder / "chart.png", f"Table {table.name}: {table.title} (preset {args.preset}{seed})")
        print((folder / "table.md").read_text())
        print(f"wrote {folder}/results.csv, table.md, chart.png; {args.out}/rows/ (one record per row), runs/")
    return 0


def cmd_demo(args) -> int:
    """``chord demo``: generate examples, reconstruct them with the shipped (or given) weights, write a report."""
    from chord.demo import run_demo
    from chord.hand import load_hand_model

    config = _resolve_config(args)
    models = _chord_models(args)
    hand = load_hand_model()
    preceding = iknet = None
    if config.pose == "est" or (config.pose == "auto" and args.preceding is not None):
        preceding, iknet = _preceding_models(args.preceding, config.recon.hand_pose.ik, hand, "recon.hand_pose.ik")
    try:
        with atomic_dir(args.out, "chord demo") as out:  # a rerun replaces the whole folder; a failed run leaves none
            result = run_demo(out, models, hand, config, preceding, iknet, workers=args.workers,
                              progress=not args.no_progress)
    except ValueError as e:
        raise CLIError(str(e)) from None
    print(f"wrote {args.out}/: report.html (open it in a browser), metrics.json, samples.csv, contact_sheet.png, "
          f"one folder per example (input, meshes, overlay, two views); {result['seconds']['total']:.0f} s after "
          "loading the networks")
    return 0


def cmd_app(args) -> int:
    """``chord app``: the local web app, served until Ctrl-C."""
    from chord.hand import load_hand_model
    from chord.models.grasp_pose import load_grasp_pose
    from chord.recon.landmarks import HandLandmarker

    try:
        from chord.app import build_app, serve
    except ImportError as e:
        if e.name not in ("gradio", "gradio_client"):
            raise
        raise CLIError("the web app needs gradio: pip install -e '.[app]'") from None
    try:
        HandLandmarker(args.landmarker).close()  # fail now, not on the first photo (FileNotFoundError: set-up hint)
    except ImportError as e:
        raise CLIError(str(e)) from None
    models = _chord_models(args)
    grasp = load_grasp_pose(_weights_file(args.grasp_pose, "grasp-pose", "--grasp-pose FILE"))
    app = build_app(models, load_hand_model(), grasp, args.landmarker)
    try:
        serve(app, args.host, args.port, ready=lambda url: print(f"chord app: serving on {url} (Ctrl-C stops it)",
                                                                  flush=True))
    except OSError as e:
        raise CLIError(f"cannot serve on {args.host}:{args.port}: {str(e).split('. ')[0]}; try another --port") from None
    return 0


def cmd_prior_show(args) -> int:
    """``chord prior show``: render prior files side by side."""
    from chord.prior import load_prior
    from chord.viz.contact_sheet import prior_sheet, save_image_atomic

    priors = [load_prior(p) for p in args.priors]
    rows: dict[str, list] = {}
    for path, prior in zip(args.priors, priors, strict=True):
        rows.setdefault(prior.category, []).append((f"{prior.method} ({path.name})", prior.vertices, prior.faces))
    save_image_atomic(prior_sheet(list(rows.items()), tile=args.tile), args.out)
    print(f"wrote {args.out}")
    return 0


def _command_path(argv: list[str]) -> list[str]:
    """The subcommand words at the start of ``argv`` (``["data", "generate"]``)."""
    words = []
    for a in argv:
        if a.startswith("-") or len(words) == 2:
            break
        words.append(a)
    return words


def build_parser(argv: list[str] | None = None) -> argparse.ArgumentParser:
    """The argument parser of every subcommand.

    With ``argv``, the settings options of commands other than the one ``argv`` names are
    left out: building them imports the components (torch among them), which ``chord --help``
    and the light commands need not wait for.
    """

    def full(*path: str) -> bool:
        return argv is None or _command_path(argv)[: len(path)] == list(path)

    parser = argparse.ArgumentParser(
        prog="chord",
        description="chord: reconstruct hand-held objects from one RGB image (CHORD, ICCV 2023). "
        "Runs offline; every default runs on CPU.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")

    p = sub.add_parser("info", help="versions, hand model backend in use, whether a GPU is visible")
    _add_hand_options(p)
    p.set_defaults(func=cmd_info)

    hand = sub.add_parser("hand", help="the hand model layer: pictures and mesh export")
    hand_sub = hand.add_subparsers(dest="hand_command", metavar="HAND_COMMAND")
    p = hand_sub.add_parser("sheet", help="render a contact sheet of the hand's rest pose, shape modes and random poses")
    p.add_argument("--out", type=Path, default=Path("hand_sheet.png"), help="output PNG (default: hand_sheet.png)")
    p.add_argument("--seed", type=int, default=0, help="seed of the sampled poses (default: 0)")
    p.add_argument("--poses", type=int, default=6, help="number of sampled poses (default: 6)")
    p.add_argument("--tile", type=int, default=200, help="tile size in pixels (default: 200)")
    _add_hand_options(p)
    p.set_defaults(func=cmd_hand_sheet)

    p = hand_sub.add_parser("export", help="write the hand mesh (rest or a random plausible pose) as OBJ")
    p.add_argument("--out", type=Path, default=Path("hand.obj"), help="output .obj (default: hand.obj)")
    p.add_argument("--pose", choices=("rest", "random"), default="rest", help="flat rest pose or a random plausible pose")
    p.add_argument("--seed", type=int, default=0, help="seed of the random pose (default: 0)")
    p.add_argument("--shape", default="", help="comma-separated shape coefficients, e.g. '1.5,0,-1' (default: mean hand)")
    _add_hand_options(p)
    p.set_defaults(func=cmd_hand_export)

    from chord.objects.categories import category_names

    cats = ", ".join(category_names())
    objects = sub.add_parser("objects", help="procedural object categories: sample instances, import real meshes")
    obj_sub = objects.add_subparsers(dest="objects_command", metavar="OBJECTS_COMMAND")
    p = obj_sub.add_parser("sample", help="generate instances of a category: OBJ meshes, parameters, contact sheet")
    p.add_argument("--category", required=True, help=f"one of: {cats}")
    p.add_argument("-n", type=int, default=16, help="number of instances (default: 16)")
    p.add_argument("--seed", type=int, default=0, help="seed of the first instance; instance i uses seed+i (default: 0)")
    p.add_argument("--out", type=Path, required=True, help="output folder")
    p.add_argument("--tile", type=int, default=200, help="contact-sheet tile size in pixels (default: 200)")
    p.set_defaults(func=cmd_objects_sample)
    p = obj_sub.add_parser("import", help="put a real mesh (.obj/.ply/.stl) into a category's canonical frame")
    p.add_argument("mesh", type=Path, help="input mesh file")
    p.add_argument("--category", required=True, help=f"one of: {cats}")
    p.add_argument("--up", default=None, help="source axis that becomes canonical +y, e.g. '+z' (default: estimated)")
    p.add_argument("--front", default=None, help="source axis that becomes canonical +x, e.g. '-y' (default: estimated)")
    p.add_argument("--units", choices=("auto", "m", "cm", "mm"), default="auto",
                   help="units of the input (default: auto, from the category's size range)")
    p.add_argument("--out", type=Path, required=True, help="output .obj")
    p.set_defaults(func=cmd_objects_import)

    p = sub.add_parser("grasp", help="synthesise hand grasps of generated instances of a category, or of your mesh",
                       description="Synthesise grasps: of N generated instances (one each), or N grasps of one "
                       "imported mesh (--mesh), whose grasp anchors are estimated from its geometry. Each grasp is "
                       "scored (penetration, intersection, contacts, thumb opposition) and simulated (the object "
                       "under gravity in the fixed hand, MuJoCo); 'plausible' needs all of them.")
    p.add_argument("--category", required=True, help=f"one of: {cats}")
    p.add_argument("-n", type=int, default=8, help="number of grasps: one per generated instance, or of the --mesh "
                   "(default: 8)")
    p.add_argument("--seed", type=int, default=0, help="seed of the first instance and grasp (default: 0)")
    p.add_argument("--mesh", type=Path, default=None,
                   help="grasp this mesh (.obj/.ply/.stl) instead of generated instances; imported as `chord objects "
                   "import` does (--up, --front, --units)")
    p.add_argument("--up", default=None, help="with --mesh: source axis that becomes canonical +y (default: estimated)")
    p.add_argument("--front", default=None, help="with --mesh: source axis that becomes canonical +x")
    p.add_argument("--units", choices=("auto", "m", "cm", "mm"), default="auto",
                   help="with --mesh: its units (default: auto, from the category's size range)")
    p.add_argument("--no-sim", action="store_true",
                   help="skip the physics simulation (faster; 'plausible' then omits the stability test)")
    p.add_argument("--template", default=None, help="force one of the category's grasp templates by name")
    p.add_argument("--out", type=Path, required=True, help="output folder")
    _add_hand_options(p)
    if full("grasp"):
        from chord.grasp.synthesis import PRESETS as GRASP_PRESETS

        _add_config_options(p, GRASP_PRESETS, "default", what="the grasp optimisation (GraspSettings)",
                            example="close_iters=60 w_contact=3")
    p.set_defaults(func=cmd_grasp)

    data = sub.add_parser("data", help="COMIC-style datasets: generate, merge shards, check, show")
    data_sub = data.add_subparsers(dest="data_command", metavar="DATA_COMMAND")
    p = data_sub.add_parser(
        "generate",
        help="render a dataset: instances x grasps x camera views (resumable, seeded)",
        description="Render a COMIC-style dataset: for each category, INSTANCES procedural objects (and, with "
        "--objects DIR, your meshes of DIR/<category>/, imported and grasped from their own geometry), GRASPS "
        "synthesised grasps each, VIEWS random camera views each; RGB, hand/object depth, normals, masks, K, hand "
        "pose/shape/joints, T_cam_obj; splits by instance. With --objects and no --categories, the categories are "
        "those of the meshes. Interrupted runs resume where they stopped; the same seed gives the same arrays. "
        "Format: docs/data_format.md.",
    )
    p.add_argument("--out", type=Path, required=True, help="dataset folder (created; an existing one is resumed)")
    p.add_argument("--workers", type=int, default=2, help="worker processes (default: 2); the data do not depend on it")
    p.add_argument("--blender-python", type=Path, default=None,
                   help="Python interpreter with bpy for --set renderer=blender (default: $CHORD_BLENDER_PYTHON)")
    p.add_argument("--no-progress", action="store_true", help="no progress bars (log lines only)")
    p.add_argument("--shard", default=None, metavar="K/N",
                   help="make only shard K of N (1 <= K <= N): every N-th instance from the K-th, with all its grasps "
                   "and views. N such runs (a SLURM array, a job list), into one shared --out or into separate "
                   "folders joined by `chord data merge`, give the same dataset as one run (docs/data_format.md)")
    if full("data", "generate"):
        from chord.data.generate import PRESETS as DATA_PRESETS

        _add_config_options(p, DATA_PRESETS, "default",
                            flags=("categories", "instances", "objects", "grasps", "views", "res", "seed", "sdf_points",
                                   "renderer"),
                            what="the dataset (GenerateConfig; 'fast' has short grasp optimisations for smoke runs)",
                            example="view.max_tries=10 grasp.close_iters=60 hand_shape_clip=2")
    p.set_defaults(func=cmd_data_generate)
    p = data_sub.add_parser(
        "merge",
        help="join the shard folders of `data generate --shard K/N` into one dataset, or finalise a shared one",
        description="Join the folders of shard runs (chord data generate --shard K/N) into --out, or, without --out, "
        "finalise the one folder all the shards wrote into. Checks that the shards have the same config and cover "
        "every instance once, then writes manifest.json and SHA256SUMS: the result is byte for byte the dataset of "
        "one run. Run it when no shard is writing. Format: docs/data_format.md.",
    )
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
    p.set_defaults(func=cmd_data_merge)
    p = data_sub.add_parser("check", help="validate a dataset: files, shapes, masks vs depth, checksums, splits")
    p.add_argument("dir", type=Path, help="dataset folder")
    p.add_argument("--no-checksums", action="store_true", help="skip the SHA-256 verification (faster)")
    p.add_argument("--max-problems", type=int, default=20, help="problems listed before summarising (default: 20)")
    p.set_defaults(func=cmd_data_check)
    p = data_sub.add_parser("show", help="contact sheet of random samples: RGB, overlay, masks, depth, normals")
    p.add_argument("dir", type=Path, help="dataset folder")
    p.add_argument("-n", type=int, default=16, help="number of samples, one row each (default: 16)")
    p.add_argument("--split", choices=("train", "val", "test"), default=None, help="only this split (default: all)")
    p.add_argument("--seed", type=int, default=0, help="seed of the random choice of samples (default: 0)")
    p.add_argument("--tile", type=int, default=128, help="tile size in pixels (default: 128)")
    p.add_argument("--out", type=Path, default=None, help="output PNG (default: DIR/contact_sheet.png)")
    p.set_defaults(func=cmd_data_show)

    prior = sub.add_parser("prior", help="categorical object priors: voxel mean, DeepSDF latent mean, DIT template")
    prior_sub = prior.add_subparsers(dest="prior_command", metavar="PRIOR_COMMAND")
    if full("prior", "build"):
        from chord.prior.methods import METHODS
    else:
        METHODS = {}
    p = prior_sub.add_parser(
        "build",
        help="build a category prior from a dataset's training instances",
        description="Build a categorical object prior (CHORD Sec. 3.4) from the TRAIN split instances of one category "
        "of a chord dataset with one of the methods: "
        + "; ".join(f"'{n}' ({m.summary}, settings {m.config.__name__})" for n, m in METHODS.items())
        + ". `chord config show prior.METHOD.cpu` lists a method's settings.",
    )
    p.add_argument("--category", required=True, help=f"one of: {cats}")
    p.add_argument("--method", required=True, choices=sorted(METHODS) or None, help="how the prior is made (see above)")
    p.add_argument("--data", type=Path, required=True, help="chord dataset folder (chord data generate --out)")
    p.add_argument("--out", type=Path, required=True, help="output prior file (e.g. mug_dit.prior)")
    p.add_argument("--checkpoint-dir", type=Path, default=None,
                   help="learned methods: save checkpoints here and resume from them (default: none)")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    if METHODS:
        # the preset names the methods share ("cpu", "paper"); a method lacking one refuses it
        _add_config_options(p, {k: v for m in METHODS.values() for k, v in m.presets.items()}, "cpu", flags=("seed",),
                            what="the method's settings (cpu: the CPU defaults; paper: the method's own GPU settings)",
                            example="epochs=500 device=cuda")
    p.set_defaults(func=cmd_prior_build)
    p = prior_sub.add_parser("show", help="render prior files side by side (one row per category)")
    p.add_argument("priors", type=Path, nargs="+", help="prior files")
    p.add_argument("--out", type=Path, default=Path("priors.png"), help="output PNG (default: priors.png)")
    p.add_argument("--tile", type=int, default=200, help="tile size in pixels (default: 200)")
    p.set_defaults(func=cmd_prior_show)

    train = sub.add_parser("train", help="train the networks (PyTorch Lightning; resumable; CPU or many GPUs)")
    train_sub = train.add_subparsers(dest="train_command", metavar="TRAIN_COMMAND")
    p = train_sub.add_parser(
        "preceding", help="train the preceding model: 21 hand keypoints and the object prior's pose",
        description="Train the preceding model (CHORD Sec. 3.1: Integral Pose Regression of the 21 keypoints and the "
        "wrist depth; the prior's translation from a volumetric heatmap and its FS-Net decoupled rotation) on the "
        "train split of a chord dataset, validating on its val split. RUN gets config.yaml, checkpoints/last.ckpt "
        "and best.ckpt, CSV and TensorBoard logs. Multi-GPU: --set train.accelerator=gpu train.devices=8 "
        "train.strategy=ddp.",
    )
    p.add_argument("--data", type=Path, required=True, help="chord dataset folder (chord data generate --out)")
    _add_run_options(p)
    if full("train", "preceding"):
        from chord.train.preceding import PRESETS as PRECEDING_PRESETS

        _add_config_options(p, PRECEDING_PRESETS, "cpu", what="the experiment (PrecedingExperiment: model, augment, "
                            "train)", example="train.epochs=10 model.backbone.depth=34 train.batch_size=32")
    p.set_defaults(func=cmd_train_preceding)

    p = train_sub.add_parser(
        "chord", help="train CHORD's G_N (2D deformation) and G_S (3D deformation) in stages",
        description="Train CHORD's deformation networks (Sec. 3.2-3.3, Appendix A) on the train split of a chord "
        "dataset, validating on its val split: G_N (image + rendered hand and prior maps -> object depth and normal "
        "maps) into RUN/gn, then G_S (the implicit network) into RUN/gs. Both train on perturbed ground-truth poses "
        "(data.perturb.*); each stage is resumable. G_S's object maps are RUN/gn's predictions (train --stage gn "
        "first), or the ground truth's with --set data.object_maps=gt. The category priors come from --priors "
        "(chord prior build files <category>_<method>.prior).",
    )
    p.add_argument("--data", type=Path, required=True, help="chord dataset folder (chord data generate --out)")
    p.add_argument("--priors", type=Path, default=None,
                   help="folder of <category>_<data.prior_method>.prior files (sets data.priors)")
    p.add_argument("--stage", choices=("gn", "gs", "all"), default="all",
                   help="which network to train: gn, gs or all (both, in order; default)")
    _add_run_options(p)
    if full("train", "chord"):
        from chord.train.chord import PRESETS as CHORD_PRESETS

        _add_config_options(p, CHORD_PRESETS, "cpu", what="the experiment (ChordExperiment: data, gn, gs)",
                            example="gs.model.width=512 gs.train.epochs=50 data.prior_method=voxel")
    p.set_defaults(func=cmd_train_chord)

    p = train_sub.add_parser(
        "iknet", help="train IKNet: 21 keypoints -> hand pose and shape in one pass",
        description="Train IKNet (chord.models.iknet: an MLP refining the analytic IK, in the palm frame) on random "
        "hands within the joint limits and, with --data, jittered copies of the train split's grasp poses; the input "
        "keypoints get Gaussian noise, the loss compares the posed hand with the clean keypoints. RUN gets "
        "config.yaml, checkpoints/last.ckpt and best.ckpt, CSV and TensorBoard logs.",
    )
    p.add_argument("--data", type=Path, default=None, help="chord dataset whose train-split grasp poses join the "
                   "random hands (optional)")
    _add_run_options(p)
    if full("train", "iknet"):
        from chord.train.iknet import PRESETS as IKNET_PRESETS

        _add_config_options(p, IKNET_PRESETS, "cpu", what="the experiment (IKNetExperiment: model, train, hands, "
                            "noise)", example="train.epochs=10 hands=8192 noise_mm=0")
    p.set_defaults(func=cmd_train_iknet)

    p = sub.add_parser(
        "reconstruct", help="reconstruct the hand-held object of one image or photo: meshes, overlay, two views",
        description="The whole CHORD pipeline on one image of a hand holding an object of a known category. The "
        "hand: MediaPipe's hand landmarks lifted to 3D with the camera and fitted by the IK (--hand-from landmarks, "
        "the default; needs `chord setup landmarker` once), the preceding network (--hand-from preceding), or "
        "--hand. The object prior's pose: --object-pose, else the preceding network when one is given or "
        "shipped, else the category's typical grasp relative to the fitted hand (--object-from). Then the "
        "hand-centred crop, the hand and prior maps, G_N, G_S and coarse-to-fine marching cubes. A left hand is "
        "reconstructed in the mirrored photo and mirrored back. Writes OUT/object.ply and .obj, hand.ply and "
        ".obj (camera frame, metres), overlay.png and two_views.png (and turntable.gif with --turntable). A photo "
        "with no hand, an unreadable file or an unknown category exits with status 2; an image where no surface "
        "is found writes no mesh and exits with status 1. Without --K the camera has focal length 0.9 x the "
        "image's longer side and its principal point at the centre.",
    )
    p.add_argument("image", type=Path, help="the image (PNG, JPEG, ...)")
    p.add_argument("--category", required=True, help="the object's category: mug, bottle, box, knife, camera, "
                   "trigger_sprayer")
    p.add_argument("--K", default=None, help="intrinsics fx,fy,cx,cy in pixels (default: see above)")
    p.add_argument("--hand", type=Path, default=None,
                   help="JSON with hand_pose (16x3 axis-angle), hand_shape (10) and hand_transl (3): the hand to use")
    p.add_argument("--hand-from", choices=("landmarks", "preceding"), default="landmarks",
                   help="where the hand comes from without --hand (default: landmarks, MediaPipe's)")
    p.add_argument("--object-pose", type=Path, default=None, help="JSON with T_cam_obj (4x4): the prior's pose to use")
    p.add_argument("--object-from", choices=("auto", "grasp", "preceding"), default="auto",
                   help="where the prior's pose comes from without --object-pose: the preceding network or the "
                   "category's typical grasp (default auto: preceding when --preceding is given, else grasp, which "
                   "places the prior closer than the shipped network: docs/models.md)")
    _add_photo_model_options(p)
    p.add_argument("--preceding", type=Path, default=None,
                   help="preceding-model checkpoint (default: the shipped one; used by --hand-from preceding and "
                   "--object-from preceding)")
    p.add_argument("--turntable", action="store_true", help="also write turntable.gif: the meshes turning")
    p.add_argument("--out", type=Path, required=True, help="output folder")
    if full("reconstruct"):
        from chord.recon.pipeline import PRESETS as RECON_PRESETS

        _add_config_options(p, RECON_PRESETS, "default", what="the extraction and IK (ReconConfig)",
                            example="levels=2 hand_pose.ik=iknet")
    p.set_defaults(func=cmd_reconstruct)

    evaluate = sub.add_parser("eval", help="evaluate trained networks on a dataset split")
    eval_sub = evaluate.add_subparsers(dest="eval_command", metavar="EVAL_COMMAND")
    p = eval_sub.add_parser(
        "preceding", help="keypoint, IK-hand and object-pose errors of the preceding model",
        description="Evaluate a preceding-model checkpoint on a split of a chord dataset: MPJPE (camera frame and "
        "root-relative), the IK hand's vertex error, the symmetry-aware rotation error and the translation error of "
        "the object prior, per category and overall, beside references from the train split (the mean hand at the "
        "true wrist, the category's mean rotation, the mean object offset). Writes OUT/metrics.json, samples.csv "
        "and cdf.png.",
    )
    _add_eval_options(p)
    p.add_argument("--ckpt", type=Path, default=None,
                   help="checkpoint (chord train preceding's RUN/checkpoints/*.ckpt; default: the shipped one)")
    p.add_argument("--iknet", type=Path, default=None,
                   help="IKNet checkpoint for --set hand_pose.ik=iknet (chord train iknet's RUN/checkpoints/*.ckpt; "
                   "default: the shipped one)")
    if full("eval", "preceding"):
        from chord.bench.preceding import PRESETS as EVAL_PRESETS

        _add_config_options(p, EVAL_PRESETS, "default", what="the evaluation (PrecedingEvalConfig: hand_pose, "
                            "batch_size)", example="hand_pose.ik=iknet hand_pose.iterations=20")
    p.set_defaults(func=cmd_eval_preceding)

    p = eval_sub.add_parser(
        "chord", help="reconstruct a split with CHORD and score it: Chamfer, F-score, penetration",
        description="Reconstruct every sample of a split of a chord dataset (G_N, then G_S with coarse-to-fine "
        "extraction) from ground-truth (--set pose=gt, the paper's +GT.pose) or estimated poses (pose=est: the "
        "preceding model on the crop around the true keypoints, then the IK). Scores each mesh in the camera frame: "
        "Chamfer distance (mm^2; the paper's tables use 10 mm^2), F-score at 5 and 10 mm (30,000 surface samples), "
        "penetration depth (cm) and intersection volume (cm^3, 0.5 cm voxels) with the hand used, beside the prior "
        "placed at the same pose. Writes OUT/metrics.json, samples.csv, meshes/ and contact_sheet.png.",
    )
    _add_eval_options(p)
    p.add_argument("--ckpt", type=Path, default=None,
                   help="a `chord train chord --out RUN` folder (RUN/gn, RUN/gs; default: the shipped weights)")
    p.add_argument("--preceding", type=Path, default=None,
                   help="preceding-model checkpoint for pose=est (default: the shipped one)")
    if full("eval", "chord"):
        from chord.bench.chord import PRESETS as EVAL_CHORD_PRESETS

        _add_config_options(p, EVAL_CHORD_PRESETS, "gt", what="the evaluation (ChordEvalConfig: pose, recon, limit)",
                            example="pose=est recon.levels=2 limit=24")
    p.set_defaults(func=cmd_eval_chord)

    p = sub.add_parser(
        "bench", help="one of the paper's tables (A-F) with one command: train, evaluate, table.md, chart",
        description="Reproduce a table of the CHORD paper: train (or reuse) what each row needs with the same "
        "budget for every row (G_N once per G_N config, shared by the rows whose G_S reads its maps; each row's G_S), reconstruct the "
        "test split with ground-truth poses (+GT.pose; Table A also with the shipped preceding network's, "
        "+Est.pose, and its MPJPE) and score it as `chord eval chord` does, then write OUT/<table>/results.csv, "
        "OUT/<table>/table.md (ours in mm² and in the paper's 10 mm² beside the paper's figures and the undeformed "
        "prior's; preset, data, date and hardware in its header), OUT/<table>/chart.png and "
        "OUT/rows/<table>-<row>.json (metrics overall and per category, seconds, seeds, hardware, config). Runs are "
        "keyed by the resolved config, the dataset's checksums and the prior files: tables sharing OUT share runs, "
        "rerunning reuses finished rows, and a killed run picks up at the row and stage it was on. Tables chord "
        "cannot run yet exit with status 2 and say what they need.",
    )
    p.add_argument("--table", required=True, type=str.upper, metavar="T[,T...]",
                   help="the paper's table, or several comma-separated, run in order in one process (their rows "
                   "share prepared training samples): A (vs AlignSDF_C/iHOI_C), B (the three awarenesses), "
                   "C (priors), D (pose features), E (appearance features), F (per category)")
    p.add_argument("--data", type=Path, required=True, help="chord dataset folder (train, val and test splits)")
    p.add_argument("--out", type=Path, required=True,
                   help="output folder (created; reuse it to resume or to share runs between tables)")
    p.add_argument("--preset", choices=("tiny", "cpu", "paper"), default="cpu",
                   help="training and evaluation budget of every row: tiny (tests, seconds a row), cpu (a whole "
                   "table in about 3 hours on a 2-core CPU), paper (Appendix A, for a GPU); default: cpu")
    p.add_argument("--priors", type=Path, default=None,
                   help="folder of the category priors <category>_<method>.prior (chord prior build); Table C "
                   "needs the voxel, deepsdf and dit files")
    p.add_argument("--rows", default=None, metavar="NAME,NAME",
                   help="run only these rows of the table (comma-separated names as in table.md, e.g. I,I+A+S+P)")
    p.add_argument("--dataset", choices=("comic", "oakink", "dexycb"), default="comic",
                   help="where Table F evaluates the model trained on --data: comic (--data's own test split, the "
                   "default), or the test split of a local OakInk-Image or DexYCB (s0) copy at --root; the prior's "
                   "pose there is fitted to each object model, the hand to the true keypoints. Writes OUT/F-<dataset>/")
    p.add_argument("--root", type=Path, default=None, help="the public dataset's folder (with --dataset oakink|dexycb)")
    p.add_argument("--seed", type=int, default=None,
                   help="train each row's G_S with this seed instead of the preset's (G_N is kept and shared), to "
                   "measure the spread of rows; writes OUT/<table>-seed<S>/ and OUT/rows/<table>-seed<S>-<row>.json")
    p.add_argument("--no-progress", action="store_true", help="no progress bars (log lines only)")
    p.set_defaults(func=cmd_bench)

    p = sub.add_parser(
        "demo", help="reconstruct example images of every category (unseen objects) and write report.html",
        description="The main job on the embedded defaults: one image of a hand holding an unseen object of each "
        "category (the shipped examples, chord/examples/demo, for the default settings; other settings generate "
        "their own with chord data generate, fast grasps), reconstruct each with CHORD (G_N, G_S, coarse-to-fine "
        "marching cubes; shipped weights unless --ckpt), score it against the ground truth as `chord eval chord` "
        "does, and write OUT/report.html (input, overlay, metrics and a rotatable 3D view per example; local files "
        "only), metrics.json, samples.csv, contact_sheet.png and one folder per example. Poses: see --set pose.",
    )
    p.add_argument("--out", type=Path, default=Path("chord_demo"), help="output folder (default: chord_demo)")
    p.add_argument("--ckpt", type=Path, default=None,
                   help="a `chord train chord --out RUN` folder (RUN/gn, RUN/gs; default: the shipped weights)")
    p.add_argument("--preceding", type=Path, default=None,
                   help="preceding-model checkpoint for estimated poses (default: the shipped one, if any)")
    p.add_argument("--workers", type=int, default=2, help="processes generating the examples (default 2)")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    if full("demo"):
        from chord.demo import PRESETS as DEMO_PRESETS

        _add_config_options(p, DEMO_PRESETS, "default", flags=("examples", "pose"),
                            what="the demo (DemoConfig: categories, examples, seed, pose, recon)",
                            example="categories=mug,bottle examples=2")
    p.set_defaults(func=cmd_demo)

    p = sub.add_parser(
        "app", help="a local web app: upload a photo, get the object's 3D mesh (needs pip install -e '.[app]')",
        description="Serve chord in the browser (Gradio; local only, nothing is fetched from the internet): upload "
        "a photo of a hand holding an object or pick an example, choose the category (and optionally the camera's "
        "intrinsics), and get the meshes over the photo, a rotatable 3D view of the object and the hand, the meshes "
        "to download (.ply, .obj; camera frame, metres) and a status line. The hand comes from MediaPipe's "
        "landmarks (run `chord setup landmarker` once), the object's pose from the category's typical grasp. The "
        "networks load once at start; requests run one at a time. Ctrl-C stops the server.",
    )
    p.add_argument("--port", type=int, default=7860, help="TCP port to serve on (default 7860)")
    p.add_argument("--host", default="127.0.0.1",
                   help="address to listen on (default 127.0.0.1: this computer only; 0.0.0.0 opens it to your "
                   "network, without any login)")
    _add_photo_model_options(p)
    p.set_defaults(func=cmd_app)

    setup = sub.add_parser("setup", help="one-time set-up of optional parts (the photo hand landmarker)")
    setup_sub = setup.add_subparsers(dest="setup_command", required=True)
    p = setup_sub.add_parser(
        "landmarker", help="MediaPipe's hand landmarker models for photos, from the package registry",
        description="Downloads the mediapipe 0.10.21 wheel with pip (no model hub; newer wheels carry no models) and "
        "packs its palm detector and hand landmark model into the .task bundle `chord reconstruct` reads "
        "(default place: $CHORD_HAND_LANDMARKER, else ~/.cache/chord/hand_landmarker.task). Photos also need "
        "the mediapipe package itself: pip install -e '.[photo]'.")
    p.add_argument("--out", type=Path, default=None, help="bundle path (default: see above)")
    p.add_argument("--wheel", type=Path, default=None, help="use this already downloaded mediapipe 0.10.21 wheel")
    p.set_defaults(func=cmd_setup_landmarker)

    config = sub.add_parser("config", help="named presets of every component's settings: list, show as YAML")
    config_sub = config.add_subparsers(dest="config_command", metavar="CONFIG_COMMAND")
    p = config_sub.add_parser("list", help="every preset name, its config class and what it configures")
    p.set_defaults(func=cmd_config_list)
    p = config_sub.add_parser("show", help="print a preset as YAML (a --config file), each field explained",
                              description="Print preset NAME (see `chord config list`), after any --config files and "
                              "--set overrides, as YAML with each field's documentation as a comment. The output is a "
                              "valid --config file for the command the preset belongs to.")
    p.add_argument("name", metavar="NAME", help="preset name, e.g. data.default, grasp.fast, prior.dit.paper")
    p.add_argument("--config", action="append", type=Path, default=[], metavar="FILE.yaml",
                   help="YAML settings applied over the preset; repeatable")
    p.add_argument("--set", action="extend", nargs="+", default=[], metavar="KEY=VALUE",
                   help="dotted overrides applied last, e.g. --set view.max_tries=10")
    p.add_argument("--no-comments", action="store_true", help="plain YAML without the field documentation")
    p.set_defaults(func=cmd_config_show)
    _tag_out_kinds(parser)
    return parser


def _tag_out_kinds(parser: argparse.ArgumentParser) -> None:
    """Give every subcommand with ``--out`` the default ``out_kind``: ``"folder"`` where its help says the
    output is a folder, else ``"file"`` (read by :func:`_check_common_arguments`)."""
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for sub in action.choices.values():
                _tag_out_kinds(sub)
        elif action.dest == "out":
            parser.set_defaults(out_kind="folder" if "folder" in (action.help or "") else "file")


def _log_to_stderr() -> None:
    """chord's log lines (training epochs, resumes) on stderr, once, unless the caller configured logging."""
    logger = logging.getLogger("chord")
    if not logger.handlers and not logging.getLogger().handlers:
        handler = logging.StreamHandler(sys.stderr)
        handler.setFormatter(logging.Formatter("%(message)s"))
        logger.addHandler(handler)
        logger.setLevel(logging.INFO)


AXIS_FLAGS = ("--up", "--front")
"""Flags whose values are signed axes (``-x``), which argparse would otherwise take for options."""


def join_axis_values(argv: list[str]) -> list[str]:
    """``["--up", "-x"]`` -> ``["--up=-x"]`` for the :data:`AXIS_FLAGS` (``--up=-x`` and ``--up +z`` pass as they are)."""
    out: list[str] = []
    i = 0
    while i < len(argv):
        if argv[i] in AXIS_FLAGS and i + 1 < len(argv) and re.fullmatch(r"[+-][xyzXYZ]", argv[i + 1]):
            out.append(f"{argv[i]}={argv[i + 1]}")
            i += 2
        else:
            out.append(argv[i])
            i += 1
    return out


def _debug() -> bool:
    """``$CHORD_DEBUG``: "1" shows the traceback of an error as well as its line; "", "0" or unset do not."""
    value = os.environ.get("CHORD_DEBUG", "").strip()
    if value not in ("", "0", "1"):
        print(f"chord: warning: $CHORD_DEBUG must be 0 or 1, got {value!r}; taken as 0", file=sys.stderr)
    return value == "1"


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``chord`` console script; returns the exit status."""
    argv = join_axis_values(sys.argv[1:] if argv is None else list(argv))
    parser = build_parser(argv)
    args = parser.parse_args(argv)
    if getattr(args, "func", None) is None:
        # a group without its subcommand: show that group's help
        if args.command in ("hand", "objects", "data", "prior", "train", "eval", "config", "setup"):
            parser.parse_args([args.command, "--help"])
        parser.print_help()
        return 0
    _log_to_stderr()
    WEIGHTS_USED.clear()
    previous = _stop_on_sigterm()
    try:
        _check_common_arguments(args)
        return args.func(args)
    except (CLIError, FileNotFoundError, ValueError, PermissionError, IsADirectoryError, NotADirectoryError) as e:
        if _debug():  # CHORD_DEBUG=1: the traceback too, to tell an internal bug from bad input
            import traceback

            traceback.print_exc()
        print(f"chord: error: {_one_line(e)}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        name = "SIGTERM" if _TERMINATED else "Ctrl-C"
        print(f"chord: interrupted ({name}); stopped, partial output removed", file=sys.stderr)
        return 143 if _TERMINATED else 130
    finally:
        _TERMINATED.clear()
        if previous is not None:
            import signal

            signal.signal(signal.SIGTERM, previous)


_TERMINATED: list[int] = []
"""Non-empty while a SIGTERM is being handled (it is raised as KeyboardInterrupt, so ``finally`` blocks
and context managers clean up as for Ctrl-C)."""


def _stop_on_sigterm():
    """Turn SIGTERM into KeyboardInterrupt in the main thread; returns the previous handler (None where
    signals cannot be set: another thread)."""
    import signal
    import threading

    if threading.current_thread() is not threading.main_thread():
        return None

    def handler(signum, frame):
        _TERMINATED.append(signum)
        raise KeyboardInterrupt

    return signal.signal(signal.SIGTERM, handler)


def _one_line(e: Exception) -> str:
    """An error's message as one line (a FileNotFoundError raised by the OS: ``PATH: reason``)."""
    if isinstance(e, OSError) and e.filename is not None and e.strerror:
        return f"{e.filename}: {e.strerror}"
    return " ".join(str(e).split()) or type(e).__name__


def _check_common_arguments(args) -> None:
    """Before any work: ``--out`` can be written as the command wants it (a folder or a file; its kind is
    read from the option's help), and ``--category`` is a chord category (normalised: ``Bottle`` ->
    ``bottle``)."""
    from chord.io.validate import check_output_path

    hand = getattr(args, "hand", None)
    if isinstance(hand, str) and hand not in HAND_BACKENDS:  # argparse checks a typed --hand, not its default
        raise CLIError(f"$CHORD_HAND_MODEL: must be one of {', '.join(HAND_BACKENDS)}, got {hand!r}")
    out = getattr(args, "out", None)
    if isinstance(out, Path):
        check_output_path(out, getattr(args, "out_kind", "file"))
        if getattr(args, "func", None) in (cmd_eval_chord, cmd_eval_preceding, cmd_reconstruct):
            from chord.io.atomic import check_replaceable

            check_replaceable(out)  # these replace --out as a whole at the end: refuse a folder of other files now
    category = getattr(args, "category", None)
    if isinstance(category, str):
        from chord.objects.categories import get_category

        args.category = get_category(category).name


if __name__ == "__main__":
    sys.exit(main())
