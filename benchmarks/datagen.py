"""Dataset generation speed, end to end, beside a previous version of the generator, in one run.

Usage: .venv/bin/python benchmarks/datagen.py [--baseline REV] [--no-baseline]
       [--categories mug,bottle,box,knife,camera,trigger_sprayer] [--instances 2] [--grasps 2]
       [--views 12] [--res 256] [--workers 2] [--json PATH]

For this working tree and for the ``--baseline`` revision (checked out into a temporary git
worktree; default commit 1c7c467: the generator
before batched grasps, 0.77 samples/s at 4 views per grasp on 2026-12-21), in turn, with the same config (default look, default grasp settings,
``--instances`` per category x ``--grasps`` x ``--views`` at ``--res``):

- **total**: that version's own ``chord.data.generate.generate`` with ``--workers`` processes
  (instances, SDF samples, grasps, renders, files): samples per second of wall time;
- **stages**: one process makes one instance per category stage by stage and times each:
  instances (mesh + SDF samples), grasps (synthesis with its tries; the version's own batching),
  renders (views, maps, RGB, the npz). Reported per core: instances/s, grasps/s, views/s.

Each version runs in its own Python process, importing its own ``chord``; nothing else should
run on the machine meanwhile. Prints a table, and with ``--json`` writes the figures.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
DEFAULT_BASELINE = "1c7c4673059767ed2c4765c975212d67d1c35134"  # the generator before batched grasps


def _config(args):
    from chord.data.generate import GenerateConfig

    return GenerateConfig(categories=tuple(args.categories.split(",")), instances=args.instances, grasps=args.grasps,
                          views=args.views, res=args.res)


def _stages(args, root: Path) -> dict:
    """Time each stage for one instance per category, in this process (one core)."""
    import numpy as np
    import torch

    from chord.data import comic_format as fmt
    from chord.data import generate as G

    torch.set_num_threads(1)
    config = _config(args)
    for folder in ("instances", "grasps", "samples"):
        (root / folder).mkdir(parents=True, exist_ok=True)
    t = {"instances": 0.0, "grasps": 0.0, "views": 0.0}
    n = {"instances": 0, "grasps": 0, "views": 0}
    warm = root / "warm"  # imports, the hand model, the renderer's caches: one instance, grasp and view, untimed
    for folder in ("instances", "grasps", "samples"):
        (warm / folder).mkdir(parents=True, exist_ok=True)
    one = replace(config, grasps=1, views=1)
    cat = config.categories[0]
    G.make_instance(warm, one, cat, 0)
    inst = G.build_instance(one, cat, 0)
    grasp = G.make_grasp(warm, one, cat, 0, 0, instance=inst) if hasattr(G, "make_grasp") else \
        G.make_grasps(warm, one, cat, 0, [0], instance=inst)[0]
    scene = G.GraspScene(one, inst.mesh.vertices.astype(np.float64), inst.mesh.faces.astype(np.int64), grasp,
                         arm_seed=G.arm_seed(one, cat, 0, 0))
    G.render_view(one, scene, cat, 0, 0, 0)
    getattr(G, "_SDFS", {}).clear()  # no instance's grids carried into the timed part
    for cat in config.categories:
        t0 = time.perf_counter()
        inst = G.build_instance(config, cat, 0)
        G.make_instance(root, config, cat, 0)
        t1 = time.perf_counter()
        if hasattr(G, "make_grasps"):  # batched (this version)
            grasps = G.make_grasps(root, config, cat, 0, range(config.grasps), instance=inst)
        else:  # one grasp at a time (earlier versions)
            grasps = {g: G.make_grasp(root, config, cat, 0, g, instance=inst) for g in range(config.grasps)}
        t2 = time.perf_counter()
        V, F = inst.mesh.vertices.astype(np.float64), inst.mesh.faces.astype(np.int64)
        for g, grasp in grasps.items():
            scene = G.GraspScene(config, V, F, grasp, arm_seed=G.arm_seed(config, cat, 0, g))
            for v in range(config.views):
                arrays, strings = G.render_view(config, scene, cat, 0, g, v)
                fmt.write_npz(fmt.sample_path(root, strings["sample_id"]), arrays, strings)
        t3 = time.perf_counter()
        for key, dt, k in (("instances", t1 - t0, 1), ("grasps", t2 - t1, config.grasps),
                           ("views", t3 - t2, config.grasps * config.views)):
            t[key] += dt
            n[key] += k
    return {key: {"count": n[key], "seconds": round(t[key], 4), "per_s": round(n[key] / t[key], 3)} for key in t}


def _total(args, root: Path) -> dict:
    from chord.data.generate import generate

    config = _config(args)
    start = time.time()
    generate(root, config, workers=args.workers, progress=False, log=lambda *_: None)
    wall = time.time() - start
    samples = len(list((root / "samples").glob("*.npz")))
    return {"samples": samples, "seconds": round(wall, 1), "samples_per_s": round(samples / wall, 3)}


def measure(args) -> dict:
    """Both measurements of the ``chord`` this process imports."""
    import chord.data.generate as G

    with tempfile.TemporaryDirectory() as a, tempfile.TemporaryDirectory() as b:
        out = {"code": str(Path(G.__file__).resolve().parents[2]), "total": _total(args, Path(a))}
        out["stages"] = _stages(args, Path(b))
    return out


def _run_version(tree: Path, args) -> dict:
    """``measure`` in a child process that imports ``chord`` from ``tree``."""
    with tempfile.NamedTemporaryFile(suffix=".json") as f:
        cmd = [sys.executable, str(Path(__file__).resolve()), "--measure-into", f.name,
               "--categories", args.categories, "--instances", str(args.instances), "--grasps", str(args.grasps),
               "--views", str(args.views), "--res", str(args.res), "--workers", str(args.workers)]
        env = dict(os.environ, PYTHONPATH=str(tree))
        subprocess.run(cmd, env=env, cwd=tree, check=True)
        return json.loads(Path(f.name).read_text())


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--baseline", default=DEFAULT_BASELINE,
                    help=f"git revision of the previous version to compare with (default: {DEFAULT_BASELINE})")
    ap.add_argument("--no-baseline", action="store_true", help="measure this working tree only")
    ap.add_argument("--categories", default="mug,bottle,box,knife,camera,trigger_sprayer", help="comma-separated")
    ap.add_argument("--instances", type=int, default=2, help="instances per category in the total run (default 2)")
    ap.add_argument("--grasps", type=int, default=2, help="grasps per instance (default 2)")
    ap.add_argument("--views", type=int, default=12, help="views per grasp (default 12)")
    ap.add_argument("--res", type=int, default=256, help="image side (default 256)")
    ap.add_argument("--workers", type=int, default=2, help="processes of the total run (default 2)")
    ap.add_argument("--json", type=Path, default=None, help="write the figures here")
    ap.add_argument("--measure-into", default=None, help=argparse.SUPPRESS)  # the child process
    args = ap.parse_args()
    if args.measure_into:
        Path(args.measure_into).write_text(json.dumps(measure(args)))
        return
    versions = {"this tree": REPO}
    worktree = None
    if not args.no_baseline:
        worktree = Path(tempfile.mkdtemp(prefix="chord-baseline-"))
        subprocess.run(["git", "-C", str(REPO), "worktree", "add", "--detach", "-f", str(worktree), args.baseline],
                       check=True, capture_output=True)
        versions = {args.baseline: worktree, **versions}
    results = {}
    try:
        for name, tree in versions.items():
            print(f"measuring {name} ({tree}) ...", flush=True)
            results[name] = _run_version(tree, args)
    finally:
        if worktree is not None:
            subprocess.run(["git", "-C", str(REPO), "worktree", "remove", "--force", str(worktree)], check=False)
    n_cat = len(args.categories.split(","))
    print(f"\n{n_cat} categories x {args.instances} instances x {args.grasps} grasps x {args.views} views at "
          f"{args.res}x{args.res}; stages: 1 instance per category, one core")
    print("| version | total samples/s (" + f"{args.workers} workers) | instances/s per core | grasps/s per core | "
          "views/s per core |\n|---|---|---|---|---|")
    for name, r in results.items():
        s = r["stages"]
        print(f"| {name} | {r['total']['samples_per_s']:.2f} ({r['total']['samples']} in {r['total']['seconds']} s) | "
              f"{s['instances']['per_s']:.2f} | {s['grasps']['per_s']:.2f} | {s['views']['per_s']:.2f} |")
    if args.json:
        args.json.write_text(json.dumps({"config": vars(args) | {"json": str(args.json)}, "results": results}, indent=1))


if __name__ == "__main__":
    main()
