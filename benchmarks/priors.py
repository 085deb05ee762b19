"""Object priors benchmark: voxel mean vs DeepSDF latent mean vs Deep Implicit Templates.

Usage: .venv/bin/python benchmarks/priors.py --data DIR [--categories mug,bottle]
       [--methods voxel,deepsdf,dit] [--out DIR] [--split test] [--fit-iterations 300]
       [--fit-samples 4096] [--fit-starts 4] [--workers 2] [--set dit.epochs=200 ...] [--reuse]

For each category and method: the prior is built from the dataset's TRAIN instances
(``chord.prior.build_prior``; default configs, CPU), then measured on the TEST instances
(never seen in training) with chord's protocol (30k surface points, canonical frame, mm^2):

* CD prior: mean Chamfer distance from the prior to each test instance;
* CD fit (learned methods): a latent code is optimised against each test instance's SDF
  samples with the network frozen (``fit_instance``, several starting codes), and its
  surface compared;
* training time (s).

``--set METHOD.KEY=VALUE`` overrides a method's CPU settings; every result records the
resolved config it was built with. ``--reuse`` loads priors already built in ``--out`` with
the same settings (e.g. by ``chord prior build`` runs in parallel) instead of training them
again; their training time is read from the file. Writes
the priors (``<out>/<category>_<method>.prior``), a table (``results.json``) and the figure
``<out>/priors.png``: one row per category, the three priors side by side and two test
instances for reference; ``<out>/fits.png``: two test instances per category, each beside
its DeepSDF and DIT fits.
"""

from __future__ import annotations

import argparse
import json
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np
import torch
import trimesh

from chord.config import differences, resolve, to_dict
from chord.metrics.chamfer import chamfer_mm2
from chord.prior import build_prior, get_method, load_prior, load_shapes
from chord.viz.contact_sheet import prior_sheet, save_image_atomic


def _one_thread() -> None:
    torch.set_num_threads(1)


def fit_one(method: str, path: str, points: np.ndarray, sdf: np.ndarray, mesh: trimesh.Trimesh, seed: int,
            iterations: int, samples: int, starts: int, resolution: int) -> tuple[dict, trimesh.Trimesh]:
    """One test instance's latent fit (network frozen): (its CD (mm^2) to the instance, the winning start,
    loss, seconds; the fitted mesh)."""
    if method == "deepsdf":
        from chord.prior.deepsdf import fit_instance
    else:
        from chord.prior.dit import fit_instance
    t = time.time()
    payload = torch.load(path, weights_only=True)["payload"]
    fit = fit_instance(payload, points, sdf, iterations=iterations, samples=samples, starts=starts, seed=seed)
    fitted = fit.mesh(resolution=resolution)
    rec = {"cd": chamfer_mm2(fitted, mesh), "start": fit.start, "loss": fit.loss, "seconds": round(time.time() - t, 1)}
    return rec, fitted


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, required=True, help="a chord dataset (chord data generate)")
    ap.add_argument("--categories", default="mug,bottle", help="comma-separated categories (default: mug,bottle)")
    ap.add_argument("--methods", default="voxel,deepsdf,dit", help="comma-separated methods (default: all three)")
    ap.add_argument("--out", type=Path, default=Path("prior_bench"), help="output folder (default: prior_bench)")
    ap.add_argument("--split", default="test", help="instances the priors are measured on (default: test)")
    ap.add_argument("--fit-iterations", type=int, default=300, help="Adam steps of each fit (default: 300)")
    ap.add_argument("--fit-samples", type=int, default=4096, help="SDF samples per fit step (default: 4096)")
    ap.add_argument("--fit-starts", type=int, default=4,
                    help="starting codes per fit: the mean (DeepSDF) or a random (DIT) code and the best-fitting "
                         "training codes (default: 4; 1 = the methods' own single start)")
    ap.add_argument("--fit-resolution", type=int, default=96, help="marching cubes of the fits (default: 96)")
    ap.add_argument("--threads", type=int, default=2, help="torch threads of the builds (default: 2)")
    ap.add_argument("--workers", type=int, default=2, help="processes for the fits, one thread each (default: 2)")
    ap.add_argument("--set", action="extend", nargs="+", default=[], metavar="METHOD.KEY=VALUE",
                    help="override a method's settings, e.g. --set dit.epochs=200 deepsdf.width=128 (repeatable)")
    ap.add_argument("--reuse", action="store_true",
                    help="load priors already in --out built with the same settings instead of rebuilding them "
                    "(their training time is read back)")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    args.out.mkdir(parents=True, exist_ok=True)
    methods, categories = args.methods.split(","), args.categories.split(",")
    configs = {m: resolve(get_method(m).presets["cpu"], overrides=[o.split(".", 1)[1] for o in args.set
                                                                    if o.startswith(m + ".")]) for m in methods}

    # 1. the priors (built or read back) and their CD to the test instances
    results, tests, jobs = [], {}, []
    for cat in categories:
        train, test = load_shapes(args.data, cat, "train"), load_shapes(args.data, cat, args.split)
        tests[cat] = test
        for method in methods:
            path = args.out / f"{cat}_{method}.prior"
            prior = load_prior(path) if args.reuse and path.is_file() else None
            if prior is not None and differences(prior.metadata["config"], to_dict(configs[method])):
                print(f"{path}: built with other settings "
                      f"({', '.join(differences(prior.metadata['config'], to_dict(configs[method])))}); rebuilding")
                prior = None
            if prior is not None:
                seconds = prior.metadata["seconds"]
            else:
                t = time.time()
                prior = build_prior(configs[method], train, out=path, progress=False)
                seconds = time.time() - t
            results.append({"category": cat, "method": method, "train_instances": len(train),
                            "test_instances": len(test), "cd_prior_each": [chamfer_mm2(prior.mesh, m) for m in test.meshes],
                            "train_seconds": round(seconds, 1), "prior": prior,
                            "config": prior.metadata["config"]})
            if method != "voxel":
                jobs += [(len(results) - 1, i) for i in range(len(test))]
            print(f"{cat} {method}: prior ready ({seconds:.0f} s)", flush=True)

    # 2. latent fits to the test instances, in parallel
    t0 = time.time()
    with ProcessPoolExecutor(args.workers, initializer=_one_thread) as pool:
        futures = []
        for r, i in jobs:
            rec, test = results[r], tests[results[r]["category"]]
            futures.append(pool.submit(fit_one, rec["method"], str(args.out / f"{rec['category']}_{rec['method']}.prior"),
                                       test.sdf_points[i], test.sdf[i], test.meshes[i], i, args.fit_iterations,
                                       args.fit_samples, args.fit_starts, args.fit_resolution))
        fitted = {}
        for n, ((r, i), fut) in enumerate(zip(jobs, futures, strict=True)):
            fit, mesh = fut.result()
            iid = tests[results[r]["category"]].instance_ids[i]
            results[r].setdefault("fits", []).append({"instance": iid, **fit})
            fitted[r, i] = mesh
            print(f"[{n + 1}/{len(jobs)}] {results[r]['method']} fit {iid}: CD {fit['cd']:.1f} mm2, start {fit['start']}, "
                  f"{fit['seconds']:.0f} s", flush=True)
    print(f"{len(jobs)} fits in {time.time() - t0:.0f} s ({args.workers} workers)")

    # 3. table and figures
    print(f"{'category':<16}{'method':<9}{'train n':>8}{'test n':>7}{'CD prior mm2':>14}{'CD fit mm2':>12}{'train s':>9}")
    rows, fit_rows = [], []
    for cat in categories:
        test, items, fit_items = tests[cat], [], []
        for rec in results:
            if rec["category"] != cat:
                continue
            rec["cd_prior_mm2"] = float(np.mean(rec["cd_prior_each"]))
            rec["cd_fit_each"] = [f["cd"] for f in rec.get("fits", [])]
            rec["cd_fit_mm2"] = float(np.mean(rec["cd_fit_each"])) if rec["cd_fit_each"] else None
            fit_txt = f"{rec['cd_fit_mm2']:12.1f}" if rec["cd_fit_each"] else f"{'-':>12}"
            print(f"{cat:<16}{rec['method']:<9}{rec['train_instances']:>8}{rec['test_instances']:>7}"
                  f"{rec['cd_prior_mm2']:14.1f}{fit_txt}{rec['train_seconds']:9.1f}")
            prior = rec.pop("prior")
            rec["prior_vertices"] = len(prior.vertices)
            items.append((rec["method"], prior.vertices, prior.faces))
        for i, m in enumerate(test.meshes[:2]):
            items.append((f"test {test.instance_ids[i]}", m.vertices, m.faces))
            fit_items.append((f"test {test.instance_ids[i]}", m.vertices, m.faces))
            fit_items += [(f"{results[r]['method']} fit", fitted[r, j].vertices, fitted[r, j].faces)
                          for (r, j) in fitted if j == i and results[r]["category"] == cat]
        rows.append((cat, items))
        fit_rows.append((cat, fit_items))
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
    if fitted:
        save_image_atomic(prior_sheet(fit_rows), args.out / "fits.png")
    print(f"wrote {args.out}/results.json, {args.out}/priors.png" + (f" and {args.out}/fits.png" if fitted else ""))


if __name__ == "__main__":
    main()
