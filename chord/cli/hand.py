"""``chord hand``: the hand model layer's pictures and mesh export."""

from __future__ import annotations

from pathlib import Path

from chord.cli.options import add_hand_options, load_hand_backend
from chord.cli.registry import CLIError, command, group

group("hand", "the hand model layer: pictures and mesh export")


def _sheet_arguments(p) -> None:
    p.add_argument("--out", type=Path, default=Path("hand_sheet.png"), help="output PNG (default: hand_sheet.png)")
    p.add_argument("--seed", type=int, default=0, help="seed of the sampled poses (default: 0)")
    p.add_argument("--poses", type=int, default=6, help="number of sampled poses (default: 6)")
    p.add_argument("--tile", type=int, default=200, help="tile size in pixels (default: 200)")
    add_hand_options(p)


@command("hand sheet", help="render a contact sheet of the hand's rest pose, shape modes and random poses",
         arguments=_sheet_arguments)
def cmd_hand_sheet(args) -> int:
    """``chord hand sheet``: render the hand model's contact sheet to a PNG."""
    from chord.viz.contact_sheet import hand_contact_sheet, save_image_atomic

    if args.out.suffix.lower() != ".png":
        raise CLIError(f"--out must be a .png file, got {args.out}")
    hand = load_hand_backend(args)
    image = hand_contact_sheet(hand, seed=args.seed, n_poses=args.poses, tile=args.tile)
    save_image_atomic(image, args.out)
    print(f"wrote {args.out} ({image.width}x{image.height}): rest views, shape modes +-2, {args.poses} sampled poses")
    return 0


def _export_arguments(p) -> None:
    p.add_argument("--out", type=Path, default=Path("hand.obj"), help="output .obj (default: hand.obj)")
    p.add_argument("--pose", choices=("rest", "random"), default="rest", help="flat rest pose or a random plausible pose")
    p.add_argument("--seed", type=int, default=0, help="seed of the random pose (default: 0)")
    p.add_argument("--shape", default="", help="comma-separated shape coefficients, e.g. '1.5,0,-1' (default: mean hand)")
    add_hand_options(p)


@command("hand export", help="write the hand mesh (rest or a random plausible pose) as OBJ",
         arguments=_export_arguments)
def cmd_hand_export(args) -> int:
    """``chord hand export``: write the rest or a random plausible posed hand as OBJ."""
    import torch

    from chord.hand import joint_limits, sample_plausible_poses
    from chord.io.mesh import write_obj

    hand = load_hand_backend(args)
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
