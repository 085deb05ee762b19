"""``chord objects`` (procedural categories: sample instances, import real meshes) and ``chord grasp``."""

from __future__ import annotations

from pathlib import Path

from chord.cli.options import add_hand_options, load_hand_backend, write_json
from chord.cli.registry import CLIError, Settings, command, group, resolve_config

group("objects", "procedural object categories: sample instances, import real meshes")


def category_help() -> str:
    """``--category``'s help: the category names."""
    from chord.objects.categories import category_names

    return f"one of: {', '.join(category_names())}"


def _sample_arguments(p) -> None:
    p.add_argument("--category", required=True, help=category_help())
    p.add_argument("-n", type=int, default=16, help="number of instances (default: 16)")
    p.add_argument("--seed", type=int, default=0, help="seed of the first instance; instance i uses seed+i (default: 0)")
    p.add_argument("--out", type=Path, required=True, help="output folder")
    p.add_argument("--tile", type=int, default=200, help="contact-sheet tile size in pixels (default: 200)")


@command("objects sample", help="generate instances of a category: OBJ meshes, parameters, contact sheet",
         arguments=_sample_arguments)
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
    write_json(args.out / "instances.json", {"category": cat.name, "symmetry": cat.symmetry.kind,
                                             "frame": cat.frame, "instances": records})
    sheet = object_contact_sheet(instances, tile=args.tile)
    save_image_atomic(sheet, args.out / "contact_sheet.png")
    print(f"wrote {args.n} meshes, instances.json and contact_sheet.png to {args.out}")
    return 0


def _add_axes_options(p, prefix: str = "") -> None:
    """``--up``, ``--front`` and ``--units`` of an imported mesh."""
    p.add_argument("--up", default=None, help=f"{prefix}source axis that becomes canonical +y, e.g. '+z' "
                   "(default: estimated)")
    p.add_argument("--front", default=None, help=f"{prefix}source axis that becomes canonical +x, e.g. '-y' "
                   "(default: estimated)")
    p.add_argument("--units", choices=("auto", "m", "cm", "mm"), default="auto",
                   help=f"{prefix}units of the input (default: auto, from the category's size range)")


def _import_arguments(p) -> None:
    p.add_argument("mesh", type=Path, help="input mesh file")
    p.add_argument("--category", required=True, help=category_help())
    _add_axes_options(p)
    p.add_argument("--out", type=Path, required=True, help="output .obj")


@command("objects import", help="put a real mesh (.obj/.ply/.stl) into a category's canonical frame",
         arguments=_import_arguments)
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


# ----------------------------------------------------------------------------- chord grasp


def _grasp_arguments(p) -> None:
    p.add_argument("--category", required=True, help=category_help())
    p.add_argument("-n", type=int, default=8, help="number of grasps: one per generated instance, or of the --mesh "
                   "(default: 8)")
    p.add_argument("--seed", type=int, default=0, help="seed of the first instance and grasp (default: 0)")
    p.add_argument("--mesh", type=Path, default=None,
                   help="grasp this mesh (.obj/.ply/.stl) instead of generated instances; imported as `chord objects "
                   "import` does (--up, --front, --units)")
    _add_axes_options(p, "with --mesh: ")
    p.add_argument("--no-sim", action="store_true",
                   help="skip the physics simulation (faster; 'plausible' then omits the stability test)")
    p.add_argument("--template", default=None, help="force one of the category's grasp templates by name")
    p.add_argument("--out", type=Path, required=True, help="output folder")
    add_hand_options(p)


def _grasp_presets():
    from chord.grasp.synthesis import PRESETS

    return PRESETS


def _imported(args, category: str):
    """The ``--mesh`` as an instance with grasp anchors (None without ``--mesh``), its anchor notes printed."""
    if args.mesh is None:
        if args.up or args.front or args.units != "auto":
            raise CLIError("--up, --front and --units apply to --mesh only")
        return None
    from chord.objects.anchors import imported_instance
    from chord.objects.canonical import import_mesh

    try:
        imported = imported_instance(import_mesh(args.mesh, category, up=args.up, front=args.front, units=args.units))
    except (OSError, ValueError) as e:
        raise CLIError(str(e)) from None
    for line in imported.params["anchor_notes"]:
        print(f"{args.mesh.name}: {line}")
    return imported


@command("grasp", help="synthesise hand grasps of generated instances of a category, or of your mesh",
         description="Synthesise grasps: of N generated instances (one each), or N grasps of one imported mesh "
         "(--mesh), whose grasp anchors are estimated from its geometry. Each grasp is scored (penetration, "
         "intersection, contacts, thumb opposition) and simulated (the object under gravity in the fixed hand, "
         "MuJoCo); 'plausible' needs all of them.",
         arguments=_grasp_arguments,
         settings=Settings(_grasp_presets, "default", "grasp", what="the grasp optimisation (GraspSettings)",
                           example="close_iters=60 w_contact=3"))
def cmd_grasp(args) -> int:
    """``chord grasp``: synthesise grasps of generated instances or of an imported mesh; write
    meshes, quality and stability figures, a contact sheet."""
    import torch

    from chord.config import to_dict
    from chord.grasp.runs import grasp_instances, plausible_rule
    from chord.io.mesh import write_obj
    from chord.objects import get_category
    from chord.viz.contact_sheet import grasp_contact_sheet, save_image_atomic

    cat = get_category(args.category)
    if args.n < 1:
        raise CLIError(f"-n must be at least 1, got {args.n}")
    settings = resolve_config(args)
    imported = _imported(args, cat.name)
    hand = load_hand_backend(args)
    faces = hand.faces.cpu().numpy()
    outcomes = []
    for i, o in enumerate(grasp_instances(hand, cat.name, args.n, args.seed, settings, args.template, imported,
                                          args.mesh.stem if args.mesh else "mesh", simulate=not args.no_sim)):
        if imported is None or i == 0:
            write_obj(args.out / o.object_file, o.instance.mesh.vertices, o.instance.mesh.faces)
        write_obj(args.out / f"{o.name}_hand.obj", o.grasp.vertices, faces)
        outcomes.append(o)
        print(f"[{i + 1}/{args.n}] {o.line}", flush=True)
    out = {"category": cat.name, "frame": "object canonical (m)", "settings": to_dict(settings),
           "plausible_rule": plausible_rule(not args.no_sim), "grasps": [o.record for o in outcomes]}
    if imported is not None:
        out["mesh"] = {"file": str(args.mesh), "anchor_notes": imported.params["anchor_notes"]}
    write_json(args.out / "grasps.json", out)
    with torch.no_grad():
        sheet = grasp_contact_sheet([(o.instance, o.grasp) for o in outcomes], faces,
                                    names=[f"{o.name} {o.grasp.template}" for o in outcomes],
                                    notes=[o.note for o in outcomes])
    save_image_atomic(sheet, args.out / "contact_sheet.png")
    print(f"wrote {args.n} grasps (hand + object OBJ), grasps.json and contact_sheet.png to {args.out}")
    return 0
