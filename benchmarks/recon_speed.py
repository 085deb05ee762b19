"""Coarse-to-fine surface extraction against one dense grid of the same final resolution.

Usage: .venv/bin/python benchmarks/recon_speed.py --ckpt RUN --data DIR [--samples 6] [--coarse 32 --levels 2]
       [--margin M] [--threads 2] [--plot PATH.png]

On the same trained G_S and test images (ground-truth poses), both extract the surface at
``coarse * 2^levels`` cells per axis (default 128^3): the dense grid evaluates every point,
coarse-to-fine only the cells near the surface. Prints per object the network queries, the
wall time of G_S + marching cubes, the Chamfer distance of both meshes to the ground truth,
and the FLOP bound: queries x decoder FLOPs per query / the matrix-multiply rate measured
in the same run (a 4096 x width x width float32 product). ``--plot`` also draws, per object,
the seconds and the network queries of both as bars, the speed-up written on them.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np
import torch

from chord.data.comic import ComicDataset
from chord.geometry.marching import evaluate_grid, extract_mesh_coarse_to_fine, mesh_from_grid
from chord.metrics.chamfer import chamfer_mm2
from chord.recon.loading import load_models
from chord.recon.pipeline import ReconConfig, Reconstructor, estimate_from_sample


def matmul_gflops(width: int, repeats: int = 20) -> float:
    a, b = torch.randn(4096, width), torch.randn(width, width)
    a @ b
    start = time.perf_counter()
    for _ in range(repeats):
        a @ b
    return 2 * 4096 * width * width * repeats / (time.perf_counter() - start) / 1e9


def decoder_flops(gs) -> int:
    """Multiply-adds x 2 of G_S's decoder per query point (the feature streams are not counted)."""
    return decoder_flops_of(gs.decoder)


def paper_width_seconds(gs, queries: int, threads: int) -> None:
    """Time the same number of queries through the paper's 512-wide decoder (same input width) and print it."""
    from chord.geometry.marching import POINT_BATCH
    from chord.models.gs import SDFDecoder

    dec = SDFDecoder(gs.decoder.in_dim, 512).eval()
    x = torch.randn(POINT_BATCH, gs.decoder.in_dim)
    with torch.no_grad():
        dec(x)
        start = time.perf_counter()
        for _ in range(0, queries, POINT_BATCH):
            dec(x)
    t = time.perf_counter() - start
    bound = queries * decoder_flops_of(dec) / (matmul_gflops(512) * 1e9)
    print(f"paper width 512: {queries} queries (the mean above) take {t:.2f} s in the decoder alone "
          f"(FLOP bound {bound:.2f} s, {threads} threads)")


def decoder_flops_of(decoder) -> int:
    return 2 * sum(m.weight.numel() for m in decoder.modules() if isinstance(m, torch.nn.Linear))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--ckpt", required=True, help="a chord train chord --out RUN folder")
    ap.add_argument("--data", required=True, help="chord dataset folder (its test split)")
    ap.add_argument("--samples", type=int, default=6, help="test images, one per category first (default 6)")
    ap.add_argument("--coarse", type=int, default=32, help="coarse cells per axis (default 32)")
    ap.add_argument("--levels", type=int, default=2, help="refinements (default 2: 128^3)")
    ap.add_argument("--margin", type=float, default=ReconConfig().margin,
                    help=f"cells kept: a corner within this many cell diagonals of the zero level (default {ReconConfig().margin})")
    ap.add_argument("--threads", type=int, default=2, help="torch threads (default 2)")
    ap.add_argument("--plot", type=Path, default=None, metavar="PATH.png",
                    help="also draw the seconds and queries per object as a bar chart")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)

    loaded = load_models({"chord"}, ckpt=args.ckpt)
    models, hand = loaded.chord, loaded.hand
    rec = Reconstructor(models, hand, ReconConfig(coarse=args.coarse, levels=args.levels, margin=args.margin))
    ds = ComicDataset(args.data, "test", sdf_points=0, categories=models.categories)
    by_cat: dict[str, list[int]] = {}
    for i, sid in enumerate(ds.sample_ids):
        by_cat.setdefault(sid.rsplit("-", 3)[0], []).append(i)
    order = [i for k in range(max(map(len, by_cat.values()))) for ids in by_cat.values() if k < len(ids) for i in [ids[k]]]
    cells = args.coarse * 2**args.levels
    gflops = matmul_gflops(models.gs.config.width)
    per_query = decoder_flops(models.gs)
    print(f"final grid {cells}^3 cells ({(cells + 1) ** 3} points); decoder {per_query / 1e3:.0f} kFLOP per query; "
          f"matmul rate {gflops:.1f} GFLOP/s ({args.threads} threads)")
    print(f"{'sample':28s} {'c2f queries':>12s} {'dense':>10s} {'c2f s':>7s} {'dense s':>8s} {'speed-up':>8s} "
          f"{'bound s':>8s} {'CD c2f':>8s} {'CD dense':>9s}")
    rows = []
    for i in order[: args.samples]:
        s = ds[i]
        est = estimate_from_sample(s, hand)
        full = rec.reconstruct(s["image"], s["K"], est)  # the whole pipeline once, for its timings
        ctx_sdf = rec.sdf_function(rec.encode(s["image"], s["K"], est)[0])
        lo, hi = rec.cube(est)
        start = time.perf_counter()
        c2f = extract_mesh_coarse_to_fine(ctx_sdf, lo, hi, args.coarse, args.levels, margin=args.margin)
        t_c2f = time.perf_counter() - start
        start = time.perf_counter()
        step = float((hi - lo).max() / cells)
        values, _ = evaluate_grid(ctx_sdf, lo, lo + cells * step, cells + 1)
        try:
            dense = mesh_from_grid(values, lo, step)
        except ValueError:
            dense = None
        t_dense = time.perf_counter() - start
        target = ds.instance_mesh(s["instance_id"]).apply_transform(s["T_cam_obj"].double().numpy())
        cd = [chamfer_mm2(m, target) if m is not None else float("nan") for m in (c2f.mesh, dense)]
        bound = c2f.queries * per_query / (gflops * 1e9)
        rows.append((t_c2f, t_dense, cd, bound, c2f.queries, full.seconds, s["sample_id"], c2f.dense_queries))
        print(f"{s['sample_id']:28s} {c2f.queries:12d} {c2f.dense_queries:10d} {t_c2f:7.2f} {t_dense:8.2f} "
              f"{t_dense / t_c2f:8.1f} {bound:8.2f} {cd[0]:8.1f} {cd[1]:9.1f}")
    t_c2f, t_dense = np.mean([r[0] for r in rows]), np.mean([r[1] for r in rows])
    cd_c2f, cd_dense = np.nanmean([r[2][0] for r in rows]), np.nanmean([r[2][1] for r in rows])
    image_to_mesh = np.mean([sum(r[5].values()) for r in rows])
    paper_width_seconds(models.gs, int(np.mean([r[4] for r in rows])), args.threads)
    print(f"mean: coarse-to-fine {t_c2f:.2f} s, dense {t_dense:.2f} s (x{t_dense / t_c2f:.1f}); FLOP bound "
          f"{np.mean([r[3] for r in rows]):.2f} s (c2f at x{t_c2f / np.mean([r[3] for r in rows]):.1f} of it); "
          f"CD {cd_c2f:.1f} vs {cd_dense:.1f} mm^2 ({100 * (cd_c2f - cd_dense) / cd_dense:+.1f} %); "
          f"image to mesh (render + G_N + G_S + mesh, {args.coarse}->{cells}) {image_to_mesh:.2f} s")
    if args.plot:
        plot(rows, args.plot, f"surface extraction at {cells}^3 cells: dense grid vs coarse-to-fine from {args.coarse}^3 "
             f"(CD {cd_c2f:.1f} vs {cd_dense:.1f} mm^2, {args.threads} threads)")
        print(f"wrote {args.plot}")


def plot(rows: list[tuple], path: Path, title: str) -> Path:
    """Seconds and network queries per object, dense vs coarse-to-fine, the speed-up on the bars."""
    from chord.viz.charts import Bars, bar_charts

    names = [r[6] for r in rows]
    t_c2f, t_dense, q_c2f, q_dense = ([r[k] for r in rows] for k in (0, 1, 4, 7))
    return bar_charts([
        Bars(names, {"dense": t_dense, "coarse-to-fine": t_c2f}, "G_S + marching cubes", "seconds",
             labels={"coarse-to-fine": [f"{d / c:.1f}\u00d7 faster" for c, d in zip(t_c2f, t_dense, strict=True)]}),
        Bars(names, {"dense": q_dense, "coarse-to-fine": q_c2f}, "network queries", "query points",
             labels={"coarse-to-fine": [f"{d / c:.1f}\u00d7 fewer" for c, d in zip(q_c2f, q_dense, strict=True)]}),
    ], path, title)



if __name__ == "__main__":
    main()
