"""Dataset generation throughput: samples per second at 256^2 with 2 workers.

Usage: .venv/bin/python benchmarks/datagen.py [--workers 2] [--res 256] [--views 12]
       [--instances 4] [--categories mug,bottle] [--end-to-end]

Render stage (the issue-4 target, >= 4 samples/s for maps + fast RGB): grasps are
synthesised first (not timed), then ``workers`` spawned processes each render and write
their share of ``instances x categories x views`` samples (exact hand/object depth, normal
and mask maps, the supersampled lit RGB image, the compressed npz). The wall time counts
from the moment every worker is warm. A per-stage breakdown (maps, RGB, write) of one
worker's samples is printed too.

``--end-to-end`` additionally times ``chord data generate`` as a user runs it (instances,
SDF samples and grasp synthesis included) on a small config.
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from chord.data import comic_format as fmt
from chord.data.generate import (
    PRESETS,
    GenerateConfig,
    GraspScene,
    arm_seed,
    build_instance,
    generate,
    make_grasp,
    render_view,
)

_STATE: dict = {}


def _init(config, grasps):
    import torch

    torch.set_num_threads(1)
    _STATE["config"] = config
    _STATE["grasps"] = grasps
    _STATE["scenes"] = {}


def _warm(_):
    time.sleep(0.2)
    return mp.current_process().pid


def _render(job):
    category, index, v, out = job
    cfg = _STATE["config"]
    key = (category, index)
    t0 = time.perf_counter()
    if key not in _STATE["scenes"]:  # once per grasp and worker (timed: part of making samples)
        inst = build_instance(cfg, category, index)
        V, F = inst.mesh.vertices.astype(np.float64), inst.mesh.faces.astype(np.int64)
        _STATE["scenes"][key] = GraspScene(cfg, V, F, _STATE["grasps"][key], arm_seed=arm_seed(cfg, category, index, 0))
    arrays, strings = render_view(cfg, _STATE["scenes"][key], category, index, 0, v)
    t1 = time.perf_counter()
    fmt.write_npz(Path(out) / f"{strings['sample_id']}.npz", arrays, strings)
    t2 = time.perf_counter()
    return t1 - t0, t2 - t1


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--res", type=int, default=256)
    ap.add_argument("--views", type=int, default=12, help="views per instance (default: 12)")
    ap.add_argument("--instances", type=int, default=4, help="instances per category (default: 4)")
    ap.add_argument("--categories", default="mug,bottle")
    ap.add_argument("--end-to-end", action="store_true", help="also time `chord data generate` end to end")
    args = ap.parse_args()
    cats = tuple(args.categories.split(","))
    config = replace(PRESETS["fast"], categories=cats, instances=args.instances, grasps=1, views=args.views,
                     res=args.res)
    with tempfile.TemporaryDirectory() as tmp:
        grasps = {}
        t = time.time()
        for c in cats:
            for i in range(args.instances):
                inst = build_instance(config, c, i)
                grasps[(c, i)] = make_grasp(Path(tmp), config, c, i, 0, instance=inst)
        print(f"setup: {len(grasps)} grasps synthesised in {time.time() - t:.1f} s (not timed below)")
        jobs = [(c, i, v, tmp) for c in cats for i in range(args.instances) for v in range(args.views)]
        ctx = mp.get_context("spawn")
        with ctx.Pool(args.workers, initializer=_init, initargs=(config, grasps)) as pool:
            pool.map(_warm, range(args.workers * 2))
            pool.map(_render, jobs[: args.workers])  # first render per worker: imports, caches
            t = time.time()
            times = pool.map(_render, jobs, chunksize=1)
            wall = time.time() - t
        render = np.array([a for a, _ in times])
        write = np.array([b for _, b in times])
        size = np.mean([p.stat().st_size for p in Path(tmp).glob("*.npz")]) / 1e6
    n = len(jobs)
    print(f"render stage: {n} samples at {args.res}x{args.res}, {args.workers} workers: "
          f"{wall:.1f} s wall -> {n / wall:.2f} samples/s (target >= 4)")
    print(f"  per sample in one worker: views + maps + RGB {render.mean() * 1000:.0f} ms (median "
          f"{np.median(render) * 1000:.0f}), write npz {write.mean() * 1000:.0f} ms; file {size:.2f} MB")
    if args.end_to_end:
        e2e = GenerateConfig(categories=cats, instances=2, grasps=1, views=8, res=args.res, sdf_points=100_000)
        with tempfile.TemporaryDirectory() as tmp:
            t = time.time()
            generate(tmp, e2e, workers=args.workers, progress=False, log=lambda *_: None)
            wall = time.time() - t
        n = len(cats) * 2 * 8
        print(f"end to end (`chord data generate`, default grasp settings, {len(cats) * 2} instances x 1 grasp x 8 views,"
              f" {args.workers} workers): {n} samples in {wall:.1f} s -> {n / wall:.2f} samples/s")


if __name__ == "__main__":
    main()
