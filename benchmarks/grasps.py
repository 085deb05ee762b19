"""Grasp synthesis benchmark: N grasps per category, quality figures and time per grasp.

Usage: .venv/bin/python benchmarks/grasps.py [--per-category 20] [--categories mug,box] [--out DIR]
       [--per-instance 1 [--batch]] [--shape-clip 2.5] [--preset fast] [--set close_iters=60 ...] [--plot PATH.png]
       [--objects DIR [--per-mesh 3] [--sheet PATH.png]] [--no-sim]

Each grasp uses a fresh instance (seed i) and grasp seed i (with ``--per-instance K``, instance i // K
and seed i), the open hand with a shape drawn
as the dataset generator draws it (standard normal per coefficient, clipped at
+-``--shape-clip``; 0: the mean hand), the grasp settings of ``--preset`` and ``--set``, CPU.
Prints one table row per category and an overall row, and the hand lengths; the targets
(issue 3) are median penetration <= 2 mm, 95th percentile <= 5 mm, median intersection
volume <= 1 cm^3, >= 3 fingers in contact in >= 90% of grasps. ``--batch`` optimises each
instance's K grasps as one batch (``synthesize_grasps``, as ``chord data generate`` does): the same
grasps and figures as one by one, and the time per grasp is the batch's divided by K. With --out, writes the
resolved settings and the per-grasp figures as JSON. With --plot, draws the table's figures per
category as bars (penetration, intersection volume, contact), the targets in the titles.

Every grasp is also checked for thumb opposition (the angle between the object normals under the
thumb and under the other contacts, >= 90 deg) and simulated (chord.grasp.physics: the object under
gravity in the fixed hand, MuJoCo, 1 s; its centre's displacement in cm, stable when <= 2 cm);
"plausible" needs every test. With --objects DIR (a folder of your meshes, as for
`chord data generate --objects`), --per-mesh grasps of each imported mesh follow as rows
"imported <category>", and --sheet draws them as a contact sheet.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
import torch

from chord.config import resolve, to_dict
from chord.grasp.physics import SIM_MAX_DISPLACEMENT_CM, simulate_instance_grasp
from chord.grasp.quality import PLAUSIBLE_MIN_OPPOSITION_DEG, hand_part_labels
from chord.grasp.synthesis import PRESETS, HandGeometry, synthesize_grasp, synthesize_grasps
from chord.hand import load_hand_model
from chord.hand.measure import hand_length
from chord.objects import category_names, sample_instance


def row(name: str, recs: list[dict]) -> str:
    pen = np.array([r["penetration_depth_mm"] for r in recs])
    vol = np.array([r["intersection_volume_cm3"] for r in recs])
    three = np.mean([r["n_contact_fingers"] >= 3 for r in recs]) * 100
    tips = np.mean([len(r["fingertip_contacts"]) for r in recs])
    opposed = np.mean([r["opposition_deg"] >= PLAUSIBLE_MIN_OPPOSITION_DEG for r in recs]) * 100
    sim = np.array([r.get("sim_displacement_cm", np.nan) for r in recs])
    stable = np.mean(sim <= SIM_MAX_DISPLACEMENT_CM) * 100
    plaus = np.mean([r["plausible"] for r in recs]) * 100
    t = np.mean([r["seconds"] for r in recs])
    return (f"| {name} | {len(recs)} | {np.median(pen):.2f} | {np.percentile(pen, 95):.2f} | {np.median(vol):.2f} | "
            f"{np.percentile(vol, 95):.2f} | {three:.0f} % | {tips:.1f} | {opposed:.0f} % | {np.median(sim):.2f} | "
            f"{stable:.0f} % | {plaus:.0f} % | {t:.1f} s |")


def plot(by_category: dict[str, list[dict]], path: Path, title: str) -> Path:
    """The table as bars per category (and all): PD and IV median / p95, % with >= 3 fingers / plausible."""
    from chord.viz.charts import Bars, bar_charts

    groups = list(by_category)
    recs = list(by_category.values())

    def stat(key, fn):
        return [float(fn(np.array([r[key] for r in rs], float))) for rs in recs]

    def p95(a):
        return np.percentile(a, 95)

    def pct(test):
        return [100.0 * np.mean([test(r) for r in rs]) for rs in recs]

    def text(values, fmt="{:.2f}"):
        return [fmt.format(v) for v in values]

    pd_med, pd_95 = stat("penetration_depth_mm", np.median), stat("penetration_depth_mm", p95)
    iv_med, iv_95 = stat("intersection_volume_cm3", np.median), stat("intersection_volume_cm3", p95)
    three, plaus = pct(lambda r: r["n_contact_fingers"] >= 3), pct(lambda r: r["plausible"])
    return bar_charts([
        Bars(groups, {"median": pd_med, "p95": pd_95}, "penetration depth", "mm",
             labels={"median": text(pd_med), "p95": text(pd_95)}, lines={"target median": 2.0, "target p95": 5.0}),
        Bars(groups, {"median": iv_med, "p95": iv_95}, "intersection volume", "cm^3",
             labels={"median": text(iv_med), "p95": text(iv_95)}, lines={"target median": 1.0}),
        Bars(groups, {">= 3 fingers": three, "plausible": plaus}, "contact", "% of grasps",
             labels={">= 3 fingers": text(three, "{:.0f}"), "plausible": text(plaus, "{:.0f}")},
             lines={"target >= 3 fingers": 90.0}),
    ], path, title)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--per-category", type=int, default=20, help="grasps per category (default 20)")
    ap.add_argument("--categories", default=",".join(category_names()), help="comma-separated categories")
    ap.add_argument("--out", type=Path, default=None, help="folder for per-grasp JSON (optional)")
    ap.add_argument("--threads", type=int, default=2, help="torch CPU threads (default 2)")
    ap.add_argument("--shape-clip", type=float, default=2.5,
                    help="hand shapes: standard normal clipped at +-this (default 2.5, as the data; 0: mean hand)")
    ap.add_argument("--preset", choices=sorted(PRESETS), default="default", help="grasp settings (default: default)")
    ap.add_argument("--set", action="extend", nargs="+", default=[], metavar="KEY=VALUE",
                    help="override grasp settings, e.g. --set close_iters=60")
    ap.add_argument("--plot", type=Path, default=None, metavar="PATH.png", help="also draw the table as bar charts")
    ap.add_argument("--objects", type=Path, default=None, metavar="DIR",
                    help="also grasp the meshes of this folder (DIR/<category>/*.obj|ply|stl, DIR/objects.json)")
    ap.add_argument("--per-mesh", type=int, default=3, help="grasps per imported mesh (default 3)")
    ap.add_argument("--sheet", type=Path, default=None, metavar="PATH.png",
                    help="with --objects: a contact sheet of the imported meshes' grasps")
    ap.add_argument("--no-sim", action="store_true", help="skip the physics simulation")
    ap.add_argument("--per-instance", type=int, default=1, help="grasps per procedural instance (default 1)")
    ap.add_argument("--batch", action="store_true", help="optimise each instance's grasps as one batch")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    settings = resolve(PRESETS[args.preset], overrides=args.set)
    hand = load_hand_model()
    labels = hand_part_labels(hand.weights.detach().numpy())
    rng = np.random.default_rng(0)
    header = ("| objects | grasps | median PD mm | p95 PD mm | median IV cm3 | p95 IV cm3 | >=3 fingers | "
              "tips in contact | thumb opposed | median sim. displacement cm | stable | plausible | time/grasp |\n"
              "|---|---|---|---|---|---|---|---|---|---|---|---|---|")

    def grasps(inst, seeds: list[int], name: str) -> list[tuple[dict, object]]:
        shapes = [np.clip(rng.standard_normal(hand.num_betas), -args.shape_clip, args.shape_clip) for _ in seeds]
        geos = [HandGeometry(hand, torch.as_tensor(shape, dtype=torch.float32)) for shape in shapes]
        if args.batch:
            t = time.perf_counter()
            gs = synthesize_grasps(hand, inst, seeds, geos, settings=settings)
            seconds = [(time.perf_counter() - t) / len(seeds)] * len(seeds)
        else:
            gs, seconds = [], []
            for seed, geo in zip(seeds, geos, strict=True):
                t = time.perf_counter()
                gs.append(synthesize_grasp(hand, inst, seed=seed, settings=settings, geometry=geo))
                seconds.append(time.perf_counter() - t)
        return [finish(inst, g, shape, sec, name) for g, shape, sec in zip(gs, shapes, seconds, strict=True)]

    def grasp(inst, seed: int, name: str) -> tuple[dict, object]:
        return grasps(inst, [seed], name)[0]

    def finish(inst, g, shape, seconds, name) -> tuple[dict, object]:
        seed = g.seed
        rec = g.quality.to_dict() | {"object": name, "seed": seed, "template": g.template, "shape": shape.tolist(),
                                      "seconds": seconds}
        line = (f"{name} {seed}: {g.template}, PD {rec['penetration_depth_mm']:.2f} mm, "
                f"IV {rec['intersection_volume_cm3']:.2f} cm3, fingers {rec['n_contact_fingers']}, "
                f"opposition {rec['opposition_deg']:.0f} deg")
        if not args.no_sim:
            sim = simulate_instance_grasp(g.vertices, labels, inst)
            rec |= {"sim_displacement_cm": sim.displacement_cm, "sim_rotation_deg": sim.rotation_deg,
                    "plausible": rec["plausible"] and sim.stable}
            line += f", simulation {sim.displacement_cm:.2f} cm"
        print(line + f", {rec['seconds']:.1f} s", flush=True)
        return rec, g

    rows, everything, by_category = [], [], {}
    for cat in (args.categories.split(",") if args.per_category > 0 else []):  # --per-category 0: imported only
        k = args.per_instance
        recs = [rec for i in range(0, args.per_category, k)
                for rec, _ in grasps(sample_instance(cat, i // k), list(range(i, min(i + k, args.per_category))), cat)]
        rows.append(row(cat, recs))
        everything += recs
        by_category[cat] = recs
    imported_recs, sheet_items, sheet_names = [], [], []
    if args.objects is not None:
        from chord.objects.anchors import imported_instance
        from chord.objects.library import load_library

        usable, skipped = load_library(args.objects)
        for rec in skipped:
            print(f"skipped {rec['file']}: {rec['reason']}")
        by_imported: dict[str, list[dict]] = {}
        for obj in usable:
            inst = imported_instance(obj.imported)
            print(f"{obj.source.file}: " + "; ".join(inst.params["anchor_notes"]))
            for k in range(args.per_mesh):
                rec, g = grasp(inst, k, obj.source.file)
                by_imported.setdefault(obj.source.category, []).append(rec)
                imported_recs.append(rec)
                sheet_items.append((inst, g))
                sheet_names.append(f"{obj.source.file} {g.template}")
        rows += [row(f"imported {cat}", recs) for cat, recs in by_imported.items()]
    print("\n" + header)
    print("\n".join(rows))
    if everything:
        print(row("all procedural", everything))
    if imported_recs:
        print(row("all imported", imported_recs))
    lengths = hand_length(hand, torch.tensor([r["shape"] for r in everything + imported_recs])).numpy() * 1000.0
    print(f"hands: shape clip {args.shape_clip}, wrist to middle fingertip {lengths.mean():.1f} +- {lengths.std():.1f} mm "
          f"({lengths.min():.1f}-{lengths.max():.1f})")
    if args.plot and everything:
        plot(by_category | {"all": everything}, args.plot,
             f"grasp synthesis, {args.per_category} grasps per category (preset {args.preset}, shape clip {args.shape_clip})")
        print(f"wrote {args.plot}")
    if args.sheet and sheet_items:
        from chord.viz.contact_sheet import grasp_contact_sheet, save_image_atomic

        notes = [f"opp {r['opposition_deg']:.0f}" + (f" sim {r['sim_displacement_cm']:.1f}cm" if not args.no_sim else "")
                 for r in imported_recs]
        with torch.no_grad():
            save_image_atomic(grasp_contact_sheet(sheet_items, hand.faces.numpy(), names=sheet_names, notes=notes),
                              args.sheet)
        print(f"wrote {args.sheet}")
    if args.out:
        args.out.mkdir(parents=True, exist_ok=True)
        (args.out / "grasps.json").write_text(json.dumps({"settings": to_dict(settings), "shape_clip": args.shape_clip,
                                                          "grasps": everything, "imported": imported_recs}, indent=1))


if __name__ == "__main__":
    main()
