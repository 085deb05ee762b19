"""``chord prior``: categorical object priors (voxel mean, DeepSDF latent mean, DIT template): build, show."""

from __future__ import annotations

from pathlib import Path

from chord.cli.objects import category_help
from chord.cli.registry import CLIError, Settings, command, group, resolve_config

group("prior", "categorical object priors: voxel mean, DeepSDF latent mean, DIT template")


def _methods():
    from chord.prior.methods import METHODS

    return METHODS


def _build_description() -> str:
    return ("Build a categorical object prior (CHORD Sec. 3.4) from the TRAIN split instances of one category of a "
            "chord dataset with one of the methods: "
            + "; ".join(f"'{n}' ({m.summary}, settings {m.config.__name__})" for n, m in _methods().items())
            + ". `chord config show prior.METHOD.cpu` lists a method's settings.")


def _build_arguments(p) -> None:
    p.add_argument("--category", required=True, help=category_help())
    p.add_argument("--method", required=True, choices=sorted(_methods()), help="how the prior is made (see above)")
    p.add_argument("--data", type=Path, required=True, help="chord dataset folder (chord data generate --out)")
    p.add_argument("--out", type=Path, required=True, help="output prior file (e.g. mug_dit.prior)")
    p.add_argument("--checkpoint-dir", type=Path, default=None,
                   help="learned methods (deepsdf, dit): the training engine's run folder (config, checkpoints, logs, "
                   "curves); a rerun with the same settings resumes the run it holds (default: a temporary folder)")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")


def _shared_presets() -> dict:
    """The preset names the methods share ("cpu", "paper"; a method lacking one refuses it)."""
    return {k: v for m in _methods().values() for k, v in m.presets.items()}


def _listing() -> dict:
    return {f"prior.{name}.{k}": v for name, m in _methods().items() for k, v in m.presets.items()}


@command("prior build", help="build a category prior from a dataset's training instances",
         description=_build_description, arguments=_build_arguments,
         settings=Settings(_shared_presets, "cpu", "prior.METHOD", flags=("seed",), listing=_listing,
                           what="the method's settings (cpu: the CPU defaults; paper: the method's own GPU settings)",
                           example="epochs=500 device=cuda"))
def cmd_prior_build(args) -> int:
    """``chord prior build``: a category prior from a dataset's training instances."""
    from chord.prior import build_prior, get_method, load_shapes

    method = get_method(args.method)
    if args.preset not in method.presets:
        raise CLIError(f"--preset {args.preset}: the {method.name} prior has the presets {sorted(method.presets)}")
    config = resolve_config(args, method.presets[args.preset])
    shapes = load_shapes(args.data, args.category, split="train")
    print(f"chord prior build: {args.method} prior of {len(shapes)} {shapes.category} training instances from {args.data}")
    prior = build_prior(config, shapes, out=args.out, progress=not args.no_progress, checkpoint_dir=args.checkpoint_dir)
    print(f"wrote {args.out}: {len(prior.vertices)} vertices, {prior.metadata['seconds']:.1f} s")
    return 0


def _show_arguments(p) -> None:
    p.add_argument("priors", type=Path, nargs="+", help="prior files")
    p.add_argument("--out", type=Path, default=Path("priors.png"), help="output PNG (default: priors.png)")
    p.add_argument("--tile", type=int, default=200, help="tile size in pixels (default: 200)")


@command("prior show", help="render prior files side by side (one row per category)", arguments=_show_arguments)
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
