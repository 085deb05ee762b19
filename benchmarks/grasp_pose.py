"""The object pose from the hand alone (chord.models.grasp_pose): fit on a dataset's train grasps, score its test split.

Usage: .venv/bin/python benchmarks/grasp_pose.py --data data/comic6 [--out grasp-pose.pt] [--metrics m.json]

Fits the medoid wrist-frame object pose per category on the train split (one view per grasp:
the pose in the wrist frame does not depend on the view), predicts every test image's
``T_cam_obj`` from its true hand, and prints per category the rotation error (degrees, up to
the category's symmetry as everywhere in chord: :func:`chord.metrics.pose.rotation_error_deg`;
a bottle spun about its axis is no error, a box turned onto its other symmetric side neither)
and the object centre's error (mm). ``--out`` writes the fitted poses (the
shipped ``grasp-pose.pt`` is made this way), ``--metrics`` the figures as JSON.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import torch

from chord.hand import load_hand_model
from chord.metrics.pose import rotation_error_deg
from chord.models.grasp_pose import dataset_grasps, fit_grasp_pose
from chord.objects.categories import get_category


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, required=True, help="chord dataset (train and test splits)")
    ap.add_argument("--out", type=Path, default=None, help="write the fitted grasp poses here (.pt)")
    ap.add_argument("--metrics", type=Path, default=None, help="write the figures here (.json)")
    args = ap.parse_args()
    hand = load_hand_model()
    pose = fit_grasp_pose(dataset_grasps(args.data, "train", hand, views=1))
    errors: dict[str, list[tuple[float, float]]] = {}
    for category, T_cam_wrist, T_cam_obj in dataset_grasps(args.data, "test", hand):
        T = pose.predict(T_cam_wrist, category)
        angle = rotation_error_deg(torch.from_numpy(T[None, :3, :3]), torch.from_numpy(T_cam_obj[None, :3, :3]),
                                   get_category(category).symmetry)
        errors.setdefault(category, []).append((float(angle[0]), float(np.linalg.norm(T[:3, 3] - T_cam_obj[:3, 3]) * 1000)))
    table = {c: {"images": len(e), "rotation_deg": float(np.mean([a for a, _ in e])),
                 "translation_mm": float(np.mean([t for _, t in e]))} for c, e in errors.items()}
    every = [x for e in errors.values() for x in e]
    table["overall"] = {"images": len(every), "rotation_deg": float(np.mean([a for a, _ in every])),
                        "translation_mm": float(np.mean([t for _, t in every]))}
    print("| category | train grasps | test images | rotation (deg) | centre (mm) |\n|---|---|---|---|---|")
    for c, row in table.items():
        print(f"| {c} | {pose.grasps.get(c, sum(pose.grasps.values()))} | {row['images']} | "
              f"{row['rotation_deg']:.1f} | {row['translation_mm']:.1f} |")
    if args.out is not None:
        print(f"wrote {pose.save(args.out)}")
    if args.metrics is not None:
        args.metrics.write_text(json.dumps({"data": str(args.data), "split": "test", "per_category": table}, indent=2))
        print(f"wrote {args.metrics}")


if __name__ == "__main__":
    main()
