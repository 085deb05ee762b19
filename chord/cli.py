"""The ``chord`` command line."""

from __future__ import annotations

import argparse
import os
import platform
import sys
from pathlib import Path


class CLIError(Exception):
    """A user-facing error: printed as one line, exit status 2."""


def _add_hand_options(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--hand",
        choices=("open", "mano"),
        default=os.environ.get("CHORD_HAND_MODEL", "open"),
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


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of every subcommand."""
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
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``chord`` console script; returns the exit status."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if getattr(args, "func", None) is None:
        # a group without its subcommand: show that group's help
        if args.command == "hand":
            parser.parse_args(["hand", "--help"])
        parser.print_help()
        return 0
    try:
        return args.func(args)
    except (CLIError, FileNotFoundError, ValueError) as e:
        print(f"chord: error: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
