"""How close the category prior comes to unseen instances when it may only be stretched: an oracle bound.

Usage: .venv/bin/python benchmarks/prior_oracle.py DATA [--per-category 12] [--split test] [--priors WEIGHTS]
       [--json out.json]

For each of ``--per-category`` instances per category of a dataset's split (the first in its
manifest order whose files exist), in the canonical object frame:

- ``prior``: the Chamfer distance (mm², chord's metric: 30k surface points each way) and F@5mm
  between the category prior and the instance;
- ``scaled``: the same after the prior is scaled per canonical axis and shifted, ``x -> s * x + t``,
  by the ``(s, t)`` that fit it best to the instance (alternating closest points both ways and a
  per-axis least-squares line, 30 rounds on 4000 surface points each).

The second is what G_S's scale head (``gs.model.prior_scale``, :mod:`chord.models.prior_scale`)
could reach if it read those six numbers exactly from the image: a bound, not a result. The
priors are those the G_S weights carry (default: the shipped ``chord/weights/chord-gs.pt``).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import trimesh
from scipy.spatial import cKDTree

from chord.data import comic_format as fmt
from chord.metrics.chamfer import surface_distances, surface_points
from chord.objects.categories import category_names


def fit_axis_scale(prior_pts: np.ndarray, target_pts: np.ndarray, rounds: int = 30) -> tuple[np.ndarray, np.ndarray]:
    """``(s (3,), t (3,))`` with ``prior_pts * s + t`` close to ``target_pts`` ((N,3), (M,3)): each round matches
    every point to its nearest on the other side and solves ``target = s_k * prior + t_k`` per axis k."""
    s, t = np.ones(3), target_pts.mean(0) - prior_pts.mean(0)
    target_tree = cKDTree(target_pts)
    for _ in range(rounds):
        moved = prior_pts * s + t
        _, to_target = target_tree.query(moved)
        _, to_prior = cKDTree(moved).query(target_pts)
        a = np.concatenate([prior_pts, prior_pts[to_prior]])
        b = np.concatenate([target_pts[to_target], target_pts])
        for k in range(3):
            s[k], t[k] = np.linalg.lstsq(np.stack([a[:, k], np.ones(len(a))], 1), b[:, k], rcond=None)[0]
    return s, t


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0], epilog=__doc__.split("\n\n", 1)[1],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("data", type=Path, help="dataset folder (chord data generate output)")
    ap.add_argument("--per-category", type=int, default=12, help="instances per category (default: 12)")
    ap.add_argument("--split", default="test", choices=fmt.SPLITS, help="which split's instances (default: test)")
    ap.add_argument("--priors", type=Path, default=None,
                    help="G_S weights whose carried priors to use (default: the shipped chord-gs.pt)")
    ap.add_argument("--json", type=Path, help="write the per-instance figures as JSON")
    args = ap.parse_args()
    from chord.io.weights import shipped_weights
    from chord.recon.models import load_gs

    priors = load_gs(args.priors or shipped_weights("chord-gs"))[0].prior_meshes()
    split = fmt.read_manifest(args.data)["splits"][args.split]
    rows = []
    for category in category_names():
        if category not in priors:
            continue
        ids = [i for i in split if i.rsplit("-", 1)[0] == category and (args.data / "instances" / f"{i}.npz").is_file()]
        for iid in ids[: args.per_category]:
            z = np.load(args.data / "instances" / f"{iid}.npz")
            target = trimesh.Trimesh(z["vertices"], z["faces"], process=False)
            prior = priors[category]
            before = surface_distances(prior, target)
            s, t = fit_axis_scale(surface_points(prior, 4000), surface_points(target, 4000))
            after = surface_distances(trimesh.Trimesh(np.asarray(prior.vertices) * s + t, prior.faces, process=False),
                                      target)
            rows.append({"instance": iid, "category": category, "prior_cd_mm2": before.chamfer_mm2,
                         "scaled_cd_mm2": after.chamfer_mm2, "prior_f5": before.fscore_5mm,
                         "scaled_f5": after.fscore_5mm, "scale": s.round(4).tolist(), "shift_m": t.round(5).tolist()})
    if not rows:
        raise SystemExit(f"{args.data}: no instances of a category the priors know in split {args.split}")
    print(f"{'category':16s} {'n':>3s} {'prior CD':>9s} {'scaled CD':>9s} {'ratio':>6s} {'F@5 prior':>9s} {'scaled':>7s}")
    for category in [*dict.fromkeys(r["category"] for r in rows), "overall"]:
        rs = [r for r in rows if category in ("overall", r["category"])]
        p, q = np.mean([r["prior_cd_mm2"] for r in rs]), np.mean([r["scaled_cd_mm2"] for r in rs])
        print(f"{category:16s} {len(rs):3d} {p:9.1f} {q:9.1f} {q / p:6.2f} {np.mean([r['prior_f5'] for r in rs]):9.2f} "
              f"{np.mean([r['scaled_f5'] for r in rs]):7.2f}")
    if args.json:
        args.json.write_text(json.dumps(rows, indent=1))


if __name__ == "__main__":
    main()
