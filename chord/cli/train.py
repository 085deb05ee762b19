"""``chord train``: the networks (PyTorch Lightning; resumable; CPU or many GPUs): preceding, the 2D hand estimator,
CHORD, IKNet."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

from chord.cli.options import add_run_options, write_json
from chord.cli.registry import Settings, command, group, resolve_config

group("train", "train the networks (PyTorch Lightning; resumable; CPU or many GPUs)")


def print_run(out: Path, result, digits: int = 4) -> None:
    """Where a ``chord train`` run left its checkpoints and logs, with its final validation losses (``result``: a
    :class:`chord.train.FitResult`)."""
    shown = ", ".join(f"{k} {v:.{digits}f}" for k, v in sorted(result.metrics.items()) if k.startswith("val/"))
    print(f"trained {out}: last checkpoint {result.last}, best {result.best}" + (f"; {shown}" if shown else ""))
    print(f"logs: {out}/logs (CSV), {out}/tensorboard (tensorboard --logdir {out}/tensorboard)")


def _data_arguments(p) -> None:
    p.add_argument("--data", type=Path, required=True, help="chord dataset folder (chord data generate --out)")
    add_run_options(p)


def _preceding_presets():
    from chord.train.preceding import PRESETS

    return PRESETS


@command("train preceding", help="train the preceding model: 21 hand keypoints and the object prior's pose",
         description="Train the preceding model (CHORD Sec. 3.1: Integral Pose Regression of the 21 keypoints and "
         "the wrist depth; the prior's translation from a volumetric heatmap and its FS-Net decoupled rotation) on "
         "the train split of a chord dataset, validating on its val split. RUN gets config.yaml, "
         "checkpoints/last.ckpt and best.ckpt, CSV and TensorBoard logs. Multi-GPU: --set train.accelerator=gpu "
         "train.devices=8 train.strategy=ddp.",
         arguments=_data_arguments,
         settings=Settings(_preceding_presets, "cpu", "train.preceding",
                           what="the experiment (PrecedingExperiment: model, augment, train)",
                           example="train.epochs=10 model.backbone.depth=34 train.batch_size=32"))
def cmd_train_preceding(args) -> int:
    """``chord train preceding``: train the hand-pose and object-pose model on a dataset."""
    from chord.train.preceding import train_preceding

    experiment = resolve_config(args)
    print_run(args.out, train_preceding(args.data, args.out, experiment, resume=args.resume,
                                        progress=not args.no_progress))
    return 0


def _hand2d_arguments(p) -> None:
    _data_arguments(p)
    p.add_argument("--evaluate", choices=("val", "test"), default=None,
                   help="after training, score the run's best checkpoint (else its last) on this split: the mean and "
                   "median 2D keypoint error (crop pixels) and root-aligned MPJPE (mm), printed and written to "
                   "RUN/eval_SPLIT.json (with --resume on a finished run: evaluate it without training)")


def _hand2d_presets():
    from chord.train.hand2d import PRESETS

    return PRESETS


@command("train hand2d", help="train the 2D hand estimator: 21 keypoint heatmaps and their depths relative to the wrist",
         description="Train the 2D hand estimator (chord.models.hand2d: a from-scratch ResNet on the hand crop, "
         "21 keypoint heatmaps trained towards Gaussians and decoded to sub-pixel positions, and location maps of "
         "each keypoint's depth relative to the wrist) on the train split of a chord dataset, validating on its val "
         "split. Logged besides the loss: uv_px (2D error, crop pixels) and mpjpe_rr_mm (root-relative MPJPE after "
         "lifting with the true wrist depth and K). RUN gets config.yaml, checkpoints/last.ckpt and best.ckpt, CSV "
         "and TensorBoard logs and logs/curves.png. Presets: cpu (default), tiny (seconds; tests).",
         arguments=_hand2d_arguments,
         settings=Settings(_hand2d_presets, "cpu", "train.hand2d",
                           what="the experiment (Hand2DExperiment: model, augment, train)",
                           example="train.epochs=10 model.sigma=2 model.backbone.depth=34"))
def cmd_train_hand2d(args) -> int:
    """``chord train hand2d``: train the 2D hand estimator on a dataset (and score it with --evaluate)."""
    from chord.models.hand2d import load_hand2d
    from chord.train.hand2d import evaluate_hand2d, train_hand2d

    experiment = resolve_config(args)
    result = train_hand2d(args.data, args.out, experiment, resume=args.resume, progress=not args.no_progress)
    print_run(args.out, result)
    if args.evaluate is not None:
        ckpt = result.best if result.best is not None and result.best.is_file() else result.last
        report = evaluate_hand2d(load_hand2d(ckpt), args.data, args.evaluate, experiment.categories)
        write_json(args.out / f"eval_{args.evaluate}.json", {**report, "checkpoint": str(ckpt)})
        uv, rr = report["uv_px"], report["mpjpe_rr_mm"]
        print(f"{args.evaluate} split, {report['samples']} samples, {ckpt.name}: 2D error {uv['mean']:.2f} px mean "
              f"({uv['median']:.2f} median), root-aligned MPJPE {rr['mean']:.1f} mm mean ({rr['median']:.1f} median)")
    return 0


def _chord_arguments(p) -> None:
    p.add_argument("--data", type=Path, required=True, help="chord dataset folder (chord data generate --out)")
    p.add_argument("--priors", type=Path, default=None,
                   help="folder of <category>_<data.prior_method>.prior files, or G_S weights (.pt/.ckpt) whose "
                        "carried priors to use, e.g. chord/weights/chord-gs.pt (sets data.priors)")
    p.add_argument("--stage", choices=("gn", "gs", "all"), default="all",
                   help="which network to train: gn, gs or all (both, in order; default)")
    add_run_options(p)


def _chord_presets():
    from chord.train.chord import PRESETS

    return PRESETS


@command("train chord", help="train CHORD's G_N (2D deformation) and G_S (3D deformation) in stages",
         description="Train CHORD's deformation networks (Sec. 3.2-3.3, Appendix A) on the train split of a chord "
         "dataset, validating on its val split: G_N (image + rendered hand and prior maps -> object depth and normal "
         "maps) into RUN/gn, then G_S (the implicit network) into RUN/gs. Both train on perturbed ground-truth poses "
         "(data.perturb.*); each stage is resumable. G_S's object maps are RUN/gn's predictions (train --stage gn "
         "first), or the ground truth's with --set data.object_maps=gt. The category priors come from --priors "
         "(chord prior build files <category>_<method>.prior), or those G_S weights carry.",
         arguments=_chord_arguments,
         settings=Settings(_chord_presets, "cpu", "train.chord", what="the experiment (ChordExperiment: data, gn, gs)",
                           example="gs.model.width=512 gs.train.epochs=50 data.prior_method=voxel"))
def cmd_train_chord(args) -> int:
    """``chord train chord``: train G_N and/or G_S on a dataset, each stage its own run folder."""
    from chord.train.chord import train_chord

    experiment = resolve_config(args)
    if args.priors is not None:
        experiment = replace(experiment, data=replace(experiment.data, priors=str(args.priors)))
    results = train_chord(args.data, args.out, experiment, stage=args.stage, resume=args.resume,
                          progress=not args.no_progress)
    for stage, result in results.items():
        print_run(args.out / stage, result)
    return 0


def _iknet_arguments(p) -> None:
    p.add_argument("--data", type=Path, default=None, help="chord dataset whose train-split grasp poses join the "
                   "random hands (optional)")
    add_run_options(p)


def _iknet_presets():
    from chord.train.iknet import PRESETS

    return PRESETS


@command("train iknet", help="train IKNet: 21 keypoints -> hand pose and shape in one pass",
         description="Train IKNet (chord.models.iknet: an MLP refining the analytic IK, in the palm frame) on random "
         "hands within the joint limits and, with --data, jittered copies of the train split's grasp poses; the "
         "input keypoints get Gaussian noise, the loss compares the posed hand with the clean keypoints. RUN gets "
         "config.yaml, checkpoints/last.ckpt and best.ckpt, CSV and TensorBoard logs.",
         arguments=_iknet_arguments,
         settings=Settings(_iknet_presets, "cpu", "train.iknet",
                           what="the experiment (IKNetExperiment: model, train, hands, noise)",
                           example="train.epochs=10 hands=8192 noise_mm=0"))
def cmd_train_iknet(args) -> int:
    """``chord train iknet``: train IKNet on random hands (and a dataset's grasp poses)."""
    from chord.train.iknet import train_iknet

    experiment = resolve_config(args)
    print_run(args.out, train_iknet(args.out, experiment, data=args.data, resume=args.resume,
                                    progress=not args.no_progress), digits=5)
    return 0
