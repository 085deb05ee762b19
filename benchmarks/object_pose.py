"""The object prior's pose relative to a known hand: the grasp prior, then fits of the prior's SDF to object maps.

Usage: .venv/bin/python benchmarks/object_pose.py --data DIR [--split test] [--limit N] [--rounds 2]
       [--ckpt RUN] [--grasp-pose FILE] [--json PATH]

For every sample of the split, with the TRUE hand (the root-aligned protocol: this isolates the object's
pose from the hand's), the rows are:

- ``grasp``: the category's typical grasp relative to the wrist (:class:`chord.models.grasp_pose.GraspPose`,
  the shipped one unless ``--grasp-pose``);
- ``grasp + fit (true maps)``: that pose refined by :func:`chord.recon.objfit.fit_object_pose` to the object
  points of the sample's true depth map where the object is visible (the best G_N could give: an oracle); and
  from the category's ``pose_fit_turns`` starts (:func:`chord.recon.objfit.fit_object_pose_turns`: the mug's 4);
- ``grasp + fit (G_N maps) x k``: refined to the points of G_N's predicted object depth and mask, G_N run with
  the prior at the current pose, ``k`` = 1 .. ``--rounds`` rounds of (G_N, fit).

Each row: the symmetry-aware rotation error (deg, :func:`chord.metrics.pose.rotation_error_deg`) and the error of
the prior's centre (its bounding-sphere centre) relative to the wrist (mm), mean and median, overall and per
category, and the time of a round. The SDF is :class:`chord.recon.objfit.PriorSDFs`' grid (2 mm) of each prior
mesh the weights carry; a round is :func:`chord.recon.objfit.refine_prior_pose`, which ``chord eval chord --set
pose=est hand_from=true object_from=grasp object_fit_rounds=K`` also runs before reconstructing.
"""

from __future__ import annotations

import argparse
import json
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch


def _errors(T: np.ndarray, T_true: np.ndarray, centre: np.ndarray, symmetry) -> tuple[float, float]:
    from chord.metrics.pose import rotation_error_deg

    rot = float(rotation_error_deg(torch.from_numpy(T[None, :3, :3]), torch.from_numpy(T_true[None, :3, :3]),
                                   symmetry)[0])
    c, c_true = T[:3, :3] @ centre + T[:3, 3], T_true[:3, :3] @ centre + T_true[:3, 3]
    return rot, float(np.linalg.norm(c - c_true) * 1000.0)  # the wrist is the true one: relative = absolute


def _summary(rows: list[dict]) -> dict:
    out = {}
    for name in rows[0]["errors"]:
        rot = np.array([r["errors"][name][0] for r in rows])
        tr = np.array([r["errors"][name][1] for r in rows])
        out[name] = {"rot_deg_mean": float(rot.mean()), "rot_deg_median": float(np.median(rot)),
                     "transl_rel_wrist_mm_mean": float(tr.mean()), "transl_rel_wrist_mm_median": float(np.median(tr)),
                     "rot_within_20deg": float((rot <= 20).mean()), "transl_within_20mm": float((tr <= 20).mean())}
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, required=True, help="chord dataset folder")
    ap.add_argument("--split", default="test", help="split to score (default test)")
    ap.add_argument("--limit", type=int, default=0, help="score at most this many samples, spread evenly (0: all)")
    ap.add_argument("--rounds", type=int, default=2, help="rounds of (G_N, fit) (default 2)")
    ap.add_argument("--ckpt", type=Path, default=None, help="a chord train chord run folder (default: shipped G_N)")
    ap.add_argument("--grasp-pose", type=Path, default=None, help="grasp-pose file (default: the shipped one)")
    ap.add_argument("--json", type=Path, default=None, help="write the figures here")
    args = ap.parse_args()

    from chord.data.comic import ComicDataset
    from chord.geometry.mesh import bounding_sphere
    from chord.hand import load_hand_model
    from chord.objects.categories import get_category
    from chord.recon.loading import load_models
    from chord.recon.objfit import PriorSDFs, fit_object_pose, fit_object_pose_turns, object_points, refine_prior_pose
    from chord.recon.pipeline import Reconstructor, estimate_from_sample

    models = load_models({"chord", "grasp-pose"}, ckpt=args.ckpt, grasp_pose=args.grasp_pose)
    hand = load_hand_model()
    rec = Reconstructor(models.chord, hand)
    sdfs = PriorSDFs(models.chord.priors)
    data = ComicDataset(args.data, args.split, sdf_points=0)
    n = len(data)
    picks = np.unique(np.linspace(0, n - 1, args.limit).round().astype(int)) if args.limit and args.limit < n else range(n)
    rows, fit_seconds = [], []
    for i in picks:
        s = data[int(i)]
        cat = s["category"]
        if cat not in models.chord.priors:
            continue
        symmetry = get_category(cat).symmetry
        centre = bounding_sphere(models.chord.priors[cat].vertices)[0]
        truth = s["T_cam_obj"].double().numpy()
        est = estimate_from_sample(s, hand)
        T = models.grasp_pose.predict(est.hand_transforms[0], cat)
        errors = {"grasp": _errors(T, truth, centre, symmetry)}
        visible = (s["visible"] == 1) & (s["obj_depth"] > 0)
        pts = object_points(s["obj_depth"].numpy(), visible.numpy(), s["K"].double().numpy())
        if len(pts) >= 6:
            errors["grasp + fit (true maps)"] = _errors(
                fit_object_pose(pts, sdfs[cat], T, symmetry=symmetry).T_cam_obj, truth, centre, symmetry)
            errors["grasp + fit (true maps), category's turns"] = _errors(fit_object_pose_turns(
                pts, sdfs[cat], T, symmetry=symmetry, turns=get_category(cat).pose_fit_turns).T_cam_obj, truth, centre,
                symmetry)
        else:
            errors["grasp + fit (true maps)"] = errors["grasp + fit (true maps), category's turns"] = errors["grasp"]
        current = replace(est, T_cam_prior=T)
        for k in range(1, args.rounds + 1):
            t0 = time.perf_counter()
            current = refine_prior_pose(rec, s["image"], s["K"], current, sdfs, rounds=1)
            fit_seconds.append(time.perf_counter() - t0)
            errors[f"grasp + fit (G_N maps) x{k}"] = _errors(current.T_cam_prior, truth, centre, symmetry)
        rows.append({"sample_id": s["sample_id"], "category": cat, "errors": errors})
        print(s["sample_id"], {k: f"{v[0]:.1f} deg {v[1]:.1f} mm" for k, v in errors.items()}, flush=True)
    overall = _summary(rows)
    per_category = {c: _summary([r for r in rows if r["category"] == c]) for c in sorted({r["category"] for r in rows})}
    print(f"\n{len(rows)} samples of {args.data} ({args.split}), true hand; G_N + fit {np.median(fit_seconds) * 1000:.0f} ms "
          "median per round")
    print("| row | rotation mean / median (deg) | centre rel. wrist mean / median (mm) | rot <= 20 deg | centre <= 20 mm |")
    print("|---|---|---|---|---|")
    for name, m in overall.items():
        print(f"| {name} | {m['rot_deg_mean']:.1f} / {m['rot_deg_median']:.1f} | {m['transl_rel_wrist_mm_mean']:.1f} / "
              f"{m['transl_rel_wrist_mm_median']:.1f} | {m['rot_within_20deg']:.0%} | {m['transl_within_20mm']:.0%} |")
    for c, table in per_category.items():
        print(c, {k: f"{v['rot_deg_median']:.1f} deg / {v['transl_rel_wrist_mm_median']:.1f} mm" for k, v in table.items()})
    if args.json is not None:
        args.json.write_text(json.dumps({"data": str(args.data), "split": args.split, "overall": overall,
                                         "per_category": per_category, "samples": rows}, indent=2))


if __name__ == "__main__":
    main()
