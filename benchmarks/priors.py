"""Object priors benchmark: voxel mean vs DeepSDF latent mean vs Deep Implicit Templates.

Usage: .venv/bin/python benchmarks/priors.py --data DIR [--categories mug,bottle]
       [--methods voxel,deepsdf,dit] [--out DIR] [--split test] [--fit-iterations 300]
       [--fit-samples 4096] [--fit-starts 4] [--reuse]

For each category and method: the prior is built from the dataset's TRAIN instances
(``chord.prior.build_prior``; default configs, CPU), then measured on the TEST instances
(never seen in training) with chord's protocol (30k surface points, canonical frame, mm^2):

* CD prior: mean Chamfer distance from the prior to each test instance;
* CD fit (learned methods): a latent code is optimised against each test instance's SDF
  samples with the network frozen (``fit_instance``, several starting codes), and its
  surface compared;
* training time (s).

``--reuse`` loads priors already built in ``--out`` (e.g. by ``chord prior build`` runs in
parallel) instead of training them again; their training time is read from the file. Writes
the priors (``<out>/<category>_<method>.prior``), a table (``results.json``) and the figure
``<out>/priors.png``: one row per category, the three priors side by side and two test
instances for reference.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
import torch

from chord.metrics.chamfer import chamfer_mm2
from chord.prior import build_prior, load_prior, load_shapes
from chord.viz.contact_sheet import prior_sheet, save_image_atomic


def fit_cd(method: str, path: Path, test, iterations: int, samples: int, starts: int, resolution: int) -> list[dict]:
    """Each test instance's latent fit (network frozen): its CD (mm^2) to the instance and the winning start."""
    if method == "deepsdf":
        from chord.prior.deepsdf import fit_instance
    else:
        from chord.prior.dit import fit_instance
    payload = torch.load(path, weights_only=True)["payload"]
    out = []
    for i, mesh in enumerate(test.meshes):
        t = time.time()
        fit = fit_instance(payload, test.sdf_points[i], test.sdf[i], iterations=iterations, samples=samples,
                           starts=starts, seed=i)
        out.append({"cd": chamfer_mm2(fit.mesh(resolution=resolution), mesh), "start": fit.start,
                    "loss": fit.loss, "seconds": round(time.time() - t, 1)})
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, required=True, help="a chord dataset (chord data generate)")
    ap.add_argument("--categories", default="mug,bottle")
    ap.add_argument("--methods", default="voxel,deepsdf,dit")
    ap.add_argument("--out", type=Path, default=Path("prior_bench"))
    ap.add_argument("--split", default="test", help="instances the priors are measured on (default: test)")
    ap.add_argument("--fit-iterations", type=int, default=300, help="Adam steps of each fit (default: 300)")
    ap.add_argument("--fit-samples", type=int, default=4096, help="SDF samples per fit step (default: 4096)")
    ap.add_argument("--fit-starts", type=int, default=4,
                    help="starting codes per fit: the mean (DeepSDF) or a random (DIT) code and the best-fitting "
                         "training codes (default: 4; 1 = the methods' own single start)")
    ap.add_argument("--fit-resolution", type=int, default=96, help="marching cubes of the fits (default: 96)")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--reuse", action="store_true",
                    help="load priors already in --out instead of rebuilding them (their training time is read back)")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    args.out.mkdir(parents=True, exist_ok=True)
    methods = args.methods.split(",")
    results, rows = [], []
    print(f"{'category':<16}{'method':<9}{'train n':>8}{'test n':>7}{'CD prior mm2':>14}{'CD fit mm2':>12}{'train s':>9}")
    for cat in args.categories.split(","):
        train, test = load_shapes(args.data, cat, "train"), load_shapes(args.data, cat, args.split)
        items = []
        for method in methods:
            path = args.out / f"{cat}_{method}.prior"
            if args.reuse and path.is_file():
                prior = load_prior(path)
                seconds = prior.metadata["seconds"]
            else:
                t = time.time()
                prior = build_prior(method, train, out=path, progress=False)
                seconds = time.time() - t
            cd_prior = [chamfer_mm2(prior.mesh, m) for m in test.meshes]
            fits = ([] if method == "voxel" else
                    fit_cd(method, path, test, args.fit_iterations, args.fit_samples, args.fit_starts, args.fit_resolution))
            cd_fit = [f["cd"] for f in fits]
            rec = {"category": cat, "method": method, "train_instances": len(train), "test_instances": len(test),
                   "cd_prior_mm2": float(np.mean(cd_prior)), "cd_prior_each": cd_prior,
                   "cd_fit_mm2": float(np.mean(cd_fit)) if cd_fit else None, "cd_fit_each": cd_fit, "fits": fits,
                   "train_seconds": round(seconds, 1), "prior_vertices": len(prior.vertices)}
            results.append(rec)
            fit_txt = f"{rec['cd_fit_mm2']:12.1f}" if cd_fit else f"{'-':>12}"
            print(f"{cat:<16}{method:<9}{len(train):>8}{len(test):>7}{rec['cd_prior_mm2']:14.1f}{fit_txt}{seconds:9.1f}",
                  flush=True)
            items.append((method, prior.vertices, prior.faces))
        for i, m in enumerate(test.meshes[:2]):
            items.append((f"test {test.instance_ids[i]}", m.vertices, m.faces))
        rows.append((cat, items))
    print("mean over categories:")
    for method in methods:
        recs = [r for r in results if r["method"] == method]
        fit = [r["cd_fit_mm2"] for r in recs if r["cd_fit_mm2"] is not None]
        print(f"  {method:<9} CD prior {np.mean([r['cd_prior_mm2'] for r in recs]):8.1f} mm2"
              + (f", CD fit {np.mean(fit):8.1f} mm2" if fit else "")
              + f", train {np.mean([r['train_seconds'] for r in recs]):7.1f} s")
    (args.out / "results.json").write_text(json.dumps({"args": {k: str(v) for k, v in vars(args).items()},
                                                       "results": results}, indent=2))
    save_image_atomic(prior_sheet(rows), args.out / "priors.png")
    print(f"wrote {args.out}/results.json and {args.out}/priors.png")


if __name__ == "__main__":
    main()
