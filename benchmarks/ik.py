"""IK benchmark: fit the open hand to keypoints of random plausible poses and shapes.

    python benchmarks/ik.py [--n 256] [--device cpu|cuda] [--noise-mm 5] [--seed 0]

Prints, for clean keypoints and for keypoints with Gaussian noise (per coordinate, sigma
--noise-mm): mean / median / 95th-percentile / max per-sample mean keypoint error after
fitting (against the fitted targets and, for the noisy run, against the clean keypoints),
the wall time of the batch, and the worst joint-limit excess of the fitted poses.
"""

from __future__ import annotations

import argparse
import json
import time

import torch

from chord.hand import joint_limits, load_hand_model, sample_plausible_poses
from chord.hand.ik import fit_keypoints
from chord.hand.limits import limit_violation


def stats_mm(err: torch.Tensor) -> dict:
    e = err.double() * 1000
    return {"mean": round(e.mean().item(), 4), "median": round(e.median().item(), 4),
            "p95": round(e.quantile(0.95).item(), 4), "max": round(e.max().item(), 4)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--n", type=int, default=256, help="batch size (default 256)")
    parser.add_argument("--device", default="cpu", help="torch device (default cpu)")
    parser.add_argument("--noise-mm", type=float, default=5.0, help="keypoint noise sigma in mm (default 5)")
    parser.add_argument("--seed", type=int, default=0, help="seed (default 0)")
    parser.add_argument("--hand", default="open", help="hand backend (default open)")
    args = parser.parse_args()

    device = torch.device(args.device)
    hand = load_hand_model(args.hand).to(device)
    limits = joint_limits(hand)
    g = torch.Generator().manual_seed(args.seed)
    pose = sample_plausible_poses(args.n, limits.to("cpu"), generator=g).to(device)
    shape = torch.randn(args.n, 10, generator=g).clamp(-2.5, 2.5).to(device)
    transl = (torch.randn(args.n, 3, generator=g) * 0.1 + torch.tensor([0.0, 0.0, 0.5])).to(device)
    with torch.no_grad():
        clean = hand.keypoints(pose, shape, transl)
    noise = (torch.randn(clean.shape, generator=g) * args.noise_mm / 1000).to(device)

    report = {"n": args.n, "device": str(device), "torch_threads": torch.get_num_threads(),
              "gpu": torch.cuda.get_device_name(device) if device.type == "cuda" else None}
    fit_keypoints(hand, clean[:4], limits=limits, iterations=2)  # warm-up (kernels, caches)
    for name, target in (("clean", clean), (f"noise_{args.noise_mm:g}mm", clean + noise)):
        if device.type == "cuda":
            torch.cuda.synchronize()
        t0 = time.perf_counter()
        res = fit_keypoints(hand, target, limits=limits)
        if device.type == "cuda":
            torch.cuda.synchronize()
        wall = time.perf_counter() - t0
        with torch.no_grad():
            fitted = hand(res.pose, res.shape, res.transl).joints
        entry = {
            "wall_s": round(wall, 3),
            "iterations": res.iterations,
            "error_vs_target_mm": stats_mm((fitted - target).norm(dim=-1).mean(1)),
            "error_vs_clean_mm": stats_mm((fitted - clean).norm(dim=-1).mean(1)),
            "input_error_vs_clean_mm": stats_mm((target - clean).norm(dim=-1).mean(1)),
            "max_limit_excess_rad": float(limit_violation(res.full_pose, limits).abs().max()),
        }
        report[name] = entry
        print(f"[{name}] {json.dumps(entry)}", flush=True)
    print(json.dumps(report))


if __name__ == "__main__":
    main()
