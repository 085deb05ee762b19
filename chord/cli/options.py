"""Options and helpers several ``chord`` commands share: the hand backend, run and evaluation folders, the
photo models, the networks a command loads, atomic output."""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Collection, Mapping
from pathlib import Path

from chord.cli.registry import CLIError

HAND_BACKENDS = ("open", "mano")


def add_hand_options(parser: argparse.ArgumentParser) -> None:
    """``--hand`` (the hand model backend) and ``--mano-path``."""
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


def load_hand_backend(args: argparse.Namespace):
    """The hand model ``--hand`` (and ``--mano-path``) names."""
    from chord.hand import load_hand_model

    if args.hand == "mano":
        if args.mano_path is None:
            raise CLIError("--hand mano needs --mano-path (or $CHORD_MANO_PATH) pointing to MANO_RIGHT.pkl")
        return load_hand_model("mano", path=args.mano_path)
    return load_hand_model("open")


def add_run_options(p: argparse.ArgumentParser) -> None:
    """``--out``, ``--resume`` and ``--no-progress`` of every ``chord train`` command."""
    p.add_argument("--out", type=Path, required=True, help="run folder (created)")
    p.add_argument("--resume", action="store_true", help="continue the run in --out from its last checkpoint")
    p.add_argument("--no-progress", action="store_true", help="no progress bars (CSV/TensorBoard logs only)")


def add_eval_options(p: argparse.ArgumentParser) -> None:
    """``--data``, ``--split``, ``--out`` and ``--no-progress`` of every ``chord eval`` command."""
    p.add_argument("--data", type=Path, required=True, help="chord dataset folder")
    p.add_argument("--split", choices=("test", "val", "train", "all"), default="test", help="split (default: test)")
    p.add_argument("--out", type=Path, required=True, help="output folder")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def add_ckpt_option(p: argparse.ArgumentParser) -> None:
    """``--ckpt``: the G_N and G_S of a training run, else the shipped ones."""
    p.add_argument("--ckpt", type=Path, default=None,
                   help="a `chord train chord --out RUN` folder (RUN/gn, RUN/gs; default: the shipped weights)")


def add_photo_model_options(p: argparse.ArgumentParser) -> None:
    """--ckpt, --grasp-pose and --landmarker: what `chord reconstruct` and `chord app` run on photos."""
    add_ckpt_option(p)
    p.add_argument("--grasp-pose", type=Path, default=None,
                   help="grasp-pose file giving the object's pose from the hand (benchmarks/grasp_pose.py --out; "
                   "default: the shipped one)")
    p.add_argument("--landmarker", type=Path, default=None,
                   help="MediaPipe hand landmarker .task bundle (default: the one `chord setup landmarker` wrote)")


def _note(line: str) -> None:
    print(f"chord: {line}", file=sys.stderr)


def load_models(args: argparse.Namespace, needs: Collection[str], hints: Mapping[str, str] | None = None,
                **files: Path | None):
    """:func:`chord.recon.loading.load_models` of the networks ``needs`` names, from ``args.ckpt``,
    ``args.preceding`` and ``args.grasp_pose`` where the command has them (``files`` overrides), each given
    file's SHA-256 printed on stderr."""
    from chord.recon.loading import load_models as load

    given = {k: getattr(args, k, None) for k in ("ckpt", "preceding", "grasp_pose")} | files
    return load(needs, hints=hints, note=_note, **given)


def atomic_dir(path: Path, what: str):
    """:func:`chord.io.atomic.atomic_dir`: a command's whole output written into a temporary folder and
    moved onto ``path`` at the end (imported here on use: ``chord --help`` stays light)."""
    from chord.io.atomic import atomic_dir as _atomic_dir

    return _atomic_dir(path, what)


def write_json(path: Path, data) -> None:
    """``data`` as indented JSON at ``path``, written atomically."""
    import json

    from chord.io.atomic import atomic_path

    with atomic_path(path) as tmp:
        tmp.write_text(json.dumps(data, indent=1, default=float))
