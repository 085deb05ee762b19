"""Grasp synthesis benchmark: N grasps per category, quality figures and time per grasp.

Usage: .venv/bin/python benchmarks/grasps.py [--per-category 20] [--categories mug,box] [--out DIR]
       [--shape-clip 2.5] [--preset fast] [--set close_iters=60 ...]

Each grasp uses a fresh instance (seed i) and grasp seed i, the open hand with a shape drawn
as the dataset generator draws it (standard normal per coefficient, clipped at
+-``--shape-clip``; 0: the mean hand), the grasp settings of ``--preset`` and ``--set``, CPU.
Prints one table row per category and an overall row, and the hand lengths; the targets
(issue 3) are median penetration <= 2 mm, 95th percentile <= 5 mm, median intersection
volume <= 1 cm^3, >= 3 fingers in contact in >= 90% of grasps. With --out, writes the
resolved settings and the per-grasp figures as JSON.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
import torch

from chord.config import resolve, to_dict
from chord.grasp.synthesis import PRESETS, HandGeometry, synthesize_grasp
from chord.hand import load_hand_model
from chord.hand.measure import hand_length
from chord.objects import category_names, sample_instance


def row(name: str, recs: list[dict]) -> str:
    pen = np.array([r["penetration_depth_mm"] for r in recs])
    vol = np.array([r["intersection_volume_cm3"] for r in recs])
    three = np.mean([r["n_contact_fingers"] >= 3 for r in recs]) * 100
    tips = np.mean([len(r["fingertip_contacts"]) for r in recs])
    plaus = np.mean([r["plausible"] for r in recs]) * 100
    t = np.mean([r["seconds"] for r in recs])
    return (f"| {name} | {len(recs)} | {np.median(pen):.2f} | {np.percentile(pen, 95):.2f} | {np.median(vol):.2f} | "
            f"{np.percentile(vol, 95):.2f} | {three:.0f} % | {tips:.1f} | {plaus:.0f} % | {t:.1f} s |")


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
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    settings = resolve(PRESETS[args.preset], overrides=args.set)
    hand = load_hand_model()
    rng = np.random.default_rng(0)
    header = ("| category | grasps | median PD mm | p95 PD mm | median IV cm3 | p95 IV cm3 | >=3 fingers | "
              "tips in contact | plausible | time/grasp |\n|---|---|---|---|---|---|---|---|---|---|")
    rows, everything = [], []
    for cat in args.categories.split(","):
        recs = []
        for i in range(args.per_category):
            inst = sample_instance(cat, i)
            shape = np.clip(rng.standard_normal(hand.num_betas), -args.shape_clip, args.shape_clip)
            t = time.perf_counter()
            g = synthesize_grasp(hand, inst, seed=i, settings=settings,
                                 geometry=HandGeometry(hand, torch.as_tensor(shape, dtype=torch.float32)))
            rec = g.quality.to_dict() | {"category": cat, "seed": i, "template": g.template, "shape": shape.tolist(),
                                          "seconds": time.perf_counter() - t}
            recs.append(rec)
            print(f"{cat} {i}: {g.template}, PD {rec['penetration_depth_mm']:.2f} mm, "
                  f"IV {rec['intersection_volume_cm3']:.2f} cm3, fingers {rec['n_contact_fingers']}, "
                  f"{rec['seconds']:.1f} s", flush=True)
        rows.append(row(cat, recs))
        everything += recs
    print("\n" + header)
    print("\n".join(rows))
    print(row("all", everything))
    lengths = hand_length(hand, torch.tensor([r["shape"] for r in everything])).numpy() * 1000.0
    print(f"hands: shape clip {args.shape_clip}, wrist to middle fingertip {lengths.mean():.1f} +- {lengths.std():.1f} mm "
          f"({lengths.min():.1f}-{lengths.max():.1f})")
    if args.out:
        args.out.mkdir(parents=True, exist_ok=True)
        (args.out / "grasps.json").write_text(json.dumps({"settings": to_dict(settings), "shape_clip": args.shape_clip,
                                                          "grasps": everything}, indent=1))


if __name__ == "__main__":
    main()
