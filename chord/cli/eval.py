"""``chord eval`` (trained networks on a dataset split) and ``chord demo`` (the shipped examples, with a report)."""

from __future__ import annotations

from pathlib import Path

from chord.cli.options import add_ckpt_option, add_eval_options, atomic_dir, load_models
from chord.cli.registry import CLIError, Settings, command, group, resolve_config

group("eval", "evaluate trained networks on a dataset split")


def _preceding_arguments(p) -> None:
    add_eval_options(p)
    p.add_argument("--ckpt", type=Path, default=None,
                   help="checkpoint (chord train preceding's RUN/checkpoints/*.ckpt; default: the shipped one)")
    p.add_argument("--iknet", type=Path, default=None,
                   help="IKNet checkpoint for --set hand_pose.ik=iknet (chord train iknet's RUN/checkpoints/*.ckpt; "
                   "default: the shipped one)")


def _preceding_presets():
    from chord.bench.preceding import PRESETS

    return PRESETS


@command("eval preceding", help="keypoint, IK-hand and object-pose errors of the preceding model",
         description="Evaluate a preceding-model checkpoint on a split of a chord dataset: MPJPE (camera frame, "
         "root-relative and Procrustes-aligned), the wrist's depth error, the IK hand's vertex error, the "
         "symmetry-aware rotation error and the translation error of the object prior (absolute and relative to "
         "the wrist), per category and overall, beside references from the train split (the mean hand at the true "
         "wrist, the category's mean rotation, the mean object offset). Protocol root_aligned (default: the true "
         "wrist position is given) or camera (--preset camera, or --set protocol=camera: the wrist is estimated "
         "too). Writes OUT/metrics.json (the protocol at its top), samples.csv and cdf.png.",
         arguments=_preceding_arguments, replaces_out=True,
         settings=Settings(_preceding_presets, "default", "eval.preceding",
                           what="the evaluation (PrecedingEvalConfig: protocol, hand_pose, batch_size)",
                           example="hand_pose.ik=iknet hand_pose.iterations=20"))
def cmd_eval_preceding(args) -> int:
    """``chord eval preceding``: keypoint, IK-hand and object-pose errors of a checkpoint on a split."""
    from chord.bench.preceding import METRICS, evaluate_preceding, write_report
    from chord.config import to_dict

    config = resolve_config(args)
    needs = {"preceding"} | ({"iknet"} if config.hand_pose.ik == "iknet" else set())
    models = load_models(args, needs, {"preceding": "--ckpt RUN/checkpoints/best.ckpt",
                                       "iknet": "--iknet RUN/checkpoints/best.ckpt"},
                         preceding=args.ckpt, iknet=args.iknet, ckpt=None)
    files = {e["name"]: e["file"] for e in models.weights.entries}
    rows, refs, facts = evaluate_preceding(models.preceding, args.data, args.split, config, models.iknet,
                                            progress=not args.no_progress)
    with atomic_dir(args.out, "chord eval preceding") as out:
        metrics = write_report(rows, refs, out, {"checkpoint": files["preceding"], "iknet": files.get("iknet"),
                                                 "weights": models.weights.entries, "data": str(args.data),
                                                 "split": args.split, "config": to_dict(config), **facts})
    print(f"{'':16s}" + "".join(f"{m:>16s}" for m in METRICS))
    for name, summary in [("all", metrics["model"]["overall"]), *metrics["model"]["per_category"].items(),
                          ("reference", metrics["reference"]["overall"])]:
        print(f"{name:16s}" + "".join(f"{summary[m]['median']:16.1f}" if m in summary else f"{'-':>16s}"
                                      for m in METRICS))
    print(f"(medians, protocol {facts['protocol']}; {metrics['model']['samples']} samples; IK {facts['ik']}: "
          f"{facts['ik_ms_per_hand']:.2f} ms per hand) wrote {args.out}/metrics.json, samples.csv, cdf.png")
    return 0


def _chord_arguments(p) -> None:
    add_eval_options(p)
    add_ckpt_option(p)
    p.add_argument("--preceding", type=Path, default=None,
                   help="preceding-model checkpoint for pose=est (default: the shipped one)")
    p.add_argument("--grasp-pose", type=Path, default=None,
                   help="grasp-pose file for pose=est object_from=grasp (default: the shipped one)")
    p.add_argument("--landmarker", type=Path, default=None,
                   help="MediaPipe hand landmarker .task bundle for pose=est hand_from=landmarks (default: the one "
                   "`chord setup landmarker` wrote)")


def _chord_presets():
    from chord.bench.chord import PRESETS

    return PRESETS


IK_HINT = {"iknet": "--set recon.hand_pose.ik=optim"}
"""How ``eval chord`` and ``demo`` do without IKNet: their IK setting's key."""


@command("eval chord", help="reconstruct a split with CHORD and score it: Chamfer, F-score, penetration",
         description="Reconstruct every sample of a split of a chord dataset (G_N, then G_S with coarse-to-fine "
         "extraction) from ground-truth (--set pose=gt, the paper's +GT.pose) or estimated poses (pose=est: the "
         "preceding model on the crop around the true keypoints, then the IK). Scores each mesh in the camera frame: "
         "Chamfer distance (mm^2; the paper's tables use 10 mm^2), F-score at 5 and 10 mm (30,000 surface samples), "
         "penetration depth (cm) and intersection volume (cm^3, 0.5 cm voxels) with the hand used, beside the prior "
         "placed at the same pose. Writes OUT/metrics.json, samples.csv, meshes/ and contact_sheet.png.",
         arguments=_chord_arguments, replaces_out=True,
         settings=Settings(_chord_presets, "gt", "eval.chord",
                           what="the evaluation (ChordEvalConfig: pose, recon, limit)",
                           example="pose=est recon.levels=2 limit=24"))
def cmd_eval_chord(args) -> int:
    """``chord eval chord``: reconstruct a split and score it against the ground truth."""
    from chord.bench.chord import evaluate_chord, mean_table, write_chord_report
    from chord.recon.loading import evaluation_networks
    from chord.recon.pipeline import Reconstructor
    from chord.viz.contact_sheet import save_image_atomic
    from chord.viz.recon import reconstruction_sheet

    config = resolve_config(args)
    needs = evaluation_networks(config.pose, config.recon.hand_pose.ik, config.hand_from, config.object_from)
    models = load_models(args, needs, IK_HINT)
    landmarker, no_hand = None, []
    if config.pose == "est" and config.hand_from == "landmarks":
        from chord.recon.landmarks import HandLandmarker

        landmarker = HandLandmarker(args.landmarker)
    try:
        with atomic_dir(args.out, "chord eval chord") as out:  # a reused --out never mixes runs; a failed run leaves none
            rows, refs, results = evaluate_chord(Reconstructor(models.chord, models.hand, config.recon), models.hand,
                                                 args.data, args.split, config, models.preceding, models.iknet,
                                                 meshes_dir=out / "meshes", progress=not args.no_progress,
                                                 grasp_pose=models.grasp_pose, landmarker=landmarker, no_hand=no_hand)
            meta = {"ckpt": str(args.ckpt), "weights": models.weights.entries, "data": str(args.data),
                    "split": args.split, **({"no_hand": len(no_hand), "no_hand_ids": no_hand} if landmarker is not None else {})}
            metrics = write_chord_report(rows, refs, out, config, meta)
            picks = results[:: max(1, len(results) // 12)][:12]
            items = [{**s, "mesh": rec.mesh, "label": f"{s['sample_id']}"} for s, rec in picks]
            save_image_atomic(reconstruction_sheet(items), out / "contact_sheet.png")
    finally:
        if landmarker is not None:
            landmarker.close()
    print(mean_table(metrics))
    missed = f", {len(no_hand)} without a hand MediaPipe finds" if landmarker is not None else ""
    print(f"({metrics['model']['samples']} reconstructed, {metrics['no_surface']} without a surface{missed}; "
          f"pose {config.pose}) "
          f"wrote {args.out}/metrics.json, samples.csv, meshes/, contact_sheet.png")
    return 0


def _demo_arguments(p) -> None:
    p.add_argument("--out", type=Path, default=Path("chord_demo"), help="output folder (default: chord_demo)")
    add_ckpt_option(p)
    p.add_argument("--preceding", type=Path, default=None,
                   help="preceding-model checkpoint for estimated poses (default: the shipped one, if any)")
    p.add_argument("--workers", type=int, default=2, help="processes generating the examples (default 2)")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")


def _demo_presets():
    from chord.demo import PRESETS

    return PRESETS


@command("demo", help="reconstruct example images of every category (unseen objects) and write report.html",
         description="The main job on the embedded defaults: one image of a hand holding an unseen object of each "
         "category (the shipped examples, chord/examples/demo, for the default settings; other settings generate "
         "their own with chord data generate, fast grasps), reconstruct each with CHORD (G_N, G_S, coarse-to-fine "
         "marching cubes; shipped weights unless --ckpt), score it against the ground truth as `chord eval chord` "
         "does, and write OUT/report.html (input, overlay, metrics and a rotatable 3D view per example; local files "
         "only), metrics.json, samples.csv, contact_sheet.png and one folder per example. Poses: see --set pose.",
         arguments=_demo_arguments,
         settings=Settings(_demo_presets, "default", "demo", flags=("examples", "pose"),
                           what="the demo (DemoConfig: categories, examples, seed, pose, recon)",
                           example="categories=mug,bottle examples=2"))
def cmd_demo(args) -> int:
    """``chord demo``: generate examples, reconstruct them with the shipped (or given) weights, write a report."""
    from chord.demo import run_demo
    from chord.recon.loading import eval_pose, evaluation_networks

    config = resolve_config(args)
    pose = eval_pose(config.pose, args.preceding is not None)
    models = load_models(args, evaluation_networks(pose, config.recon.hand_pose.ik), IK_HINT)
    try:
        with atomic_dir(args.out, "chord demo") as out:  # a rerun replaces the whole folder; a failed run leaves none
            result = run_demo(out, models, config, workers=args.workers, progress=not args.no_progress)
    except ValueError as e:
        raise CLIError(str(e)) from None
    print(f"wrote {args.out}/: report.html (open it in a browser), metrics.json, samples.csv, contact_sheet.png, "
          f"one folder per example (input, meshes, overlay, two views); {result['seconds']['total']:.0f} s after "
          "loading the networks")
    return 0
