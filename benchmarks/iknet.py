"""IKNet vs the optimisation IK: keypoint accuracy and time per hand.

Usage: .venv/bin/python benchmarks/iknet.py [--iknet FILE] [--data DIR] [--test 512] [--noise-mm 0 5 10]
       [--iterations 40] [--threads 2] [--out results.json]

The test hands are ``--test`` random hands within the joint limits (a seed no training run
uses; random shapes clipped at +-2.5 SD, random global orientation) and, with ``--data``, the
TEST-split grasp poses of that dataset (random shapes and orientations; instances no
training run saw). At each ``--noise-mm`` level of Gaussian noise on the keypoints both IKs
run on the same noisy keypoints: the error is the mean distance (mm) between the TRUE
(noise-free) keypoints and those of the fitted hand, both wrist-relative; the time is the
wall time per hand of one batched call on this CPU (``--threads`` torch threads). IKNet is
``--iknet`` (a ``chord train iknet`` checkpoint) or the shipped one.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import torch

from chord.hand import load_hand_model
from chord.hand.limits import joint_limits, sample_plausible_poses
from chord.models.iknet import HandPoseConfig, hand_keypoints, keypoints_to_hand, load_iknet


def test_hands(hand, n: int, data: Path | None) -> dict[str, torch.Tensor]:
    """``{"random": (N,21,3), "data-test": (M,21,3)}``: wrist-relative keypoints of the test hands."""
    from chord.geometry.rotations import matrix_to_axis_angle, random_rotations

    g = torch.Generator().manual_seed(20261216)
    limits = joint_limits(hand).to(dtype=torch.float64)
    sets = {"random": sample_plausible_poses(n, limits, generator=g).double()}
    if data is not None:
        from chord.train.iknet import data_poses

        pose = data_poses(data, "test").clone()
        pose[:, 0] = matrix_to_axis_angle(random_rotations(len(pose), generator=g, dtype=torch.float64))
        sets["data-test"] = pose
    out = {}
    for name, pose in sets.items():
        shape = torch.randn(len(pose), hand.num_betas, generator=g, dtype=torch.float64).clamp(-2.5, 2.5)
        out[name] = hand_keypoints(hand, pose, shape)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--iknet", type=Path, default=None, help="IKNet checkpoint (default: the shipped one)")
    ap.add_argument("--data", type=Path, default=None, help="chord dataset: also test on its test-split grasp poses")
    ap.add_argument("--test", type=int, default=512, help="random test hands (default 512)")
    ap.add_argument("--noise-mm", type=float, nargs="+", default=[0.0, 5.0, 10.0],
                    help="Gaussian noise levels on the test keypoints, one evaluation each (default: 0 5 10)")
    ap.add_argument("--iterations", type=int, default=40, help="LM iterations of the optimisation IK (default 40)")
    ap.add_argument("--threads", type=int, default=2, help="torch CPU threads (default 2)")
    ap.add_argument("--out", type=Path, default=None, help="write the figures as JSON here (optional)")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    hand = load_hand_model()
    if args.iknet is None:
        from chord.io.weights import shipped_weights

        args.iknet = shipped_weights("iknet")
    net = load_iknet(args.iknet, hand)
    print(f"IKNet {args.iknet}; optimisation IK: {args.iterations} LM iterations; {args.threads} threads")
    print("| test hands | keypoint noise | IK | keypoint error (mm, wrist-relative) | time per hand (ms, batched, CPU) |\n"
          "|---|---|---|---|---|")
    results = []
    for name, hands in test_hands(hand, args.test, args.data).items():
        clean = hands.double()
        for noise in args.noise_mm:
            g = torch.Generator().manual_seed(7)
            target = clean + torch.randn(clean.shape, generator=g, dtype=torch.float64) * noise / 1000.0
            row = {"hands": name, "n": len(clean), "noise_mm": noise}
            for ik in ("iknet", "optim"):
                config = HandPoseConfig(ik=ik, iterations=args.iterations)
                keypoints_to_hand(target[:8], hand, config, net)  # warm-up
                start = time.perf_counter()
                fit = keypoints_to_hand(target, hand, config, net)
                seconds = (time.perf_counter() - start) / len(target)
                with torch.no_grad():
                    j = hand(fit.pose, fit.shape, fit.transl).joints
                err = float(((j - j[:, :1]) - (clean - clean[:, :1])).norm(dim=-1).mean() * 1000.0)
                row |= {f"{ik}_error_mm": err, f"{ik}_ms_per_hand": seconds * 1000.0}
                label = "IKNet" if ik == "iknet" else "optimisation (fit_keypoints)"
                print(f"| {name} ({len(clean)}) | {noise:g} mm | {label} | {err:.2f} | {seconds * 1000:.3f} |")
            print(f"|  |  | IKNet - optimisation | {row['iknet_error_mm'] - row['optim_error_mm']:+.2f} mm | "
                  f"speed-up x{row['optim_ms_per_hand'] / row['iknet_ms_per_hand']:.0f} |")
            results.append(row)
    if args.out:
        args.out.write_text(json.dumps({"args": {k: str(v) for k, v in vars(args).items()}, "results": results},
                                       indent=1))


if __name__ == "__main__":
    main()
