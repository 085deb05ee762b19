"""IKNet vs the optimisation IK: keypoint accuracy and time per hand.

Usage: .venv/bin/python benchmarks/iknet.py [--steps 1500] [--batch 128] [--width 512] [--layers 4]
       [--test 512] [--noise-mm 0 5] [--threads 2] [--out DIR]

IKNet (``chord.models.iknet``) is trained for ``--steps`` Adam steps on random hands drawn
within the joint limits (random shapes, clipped at +-2.5 SD, random global orientation),
then both IKs are run on ``--test`` held-out random hands at each ``--noise-mm`` level of
Gaussian noise on the keypoints: the error is the mean distance (mm) between the TRUE
(noise-free) keypoints and those of the fitted hand, both wrist-relative; the time is the
wall time per hand of one batched call on the CPU. With ``--out``, IKNet's weights and the figures are written there.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import torch

from chord.config import to_dict
from chord.hand import load_hand_model
from chord.hand.ik import fit_keypoints
from chord.models.iknet import IKNet, IKNetConfig, iknet_loss, synthetic_hands


def keypoint_error_mm(hand, pose, shape, target) -> float:
    with torch.no_grad():
        j = hand.articulate(pose.to(hand.v_template.dtype), shape.to(hand.v_template.dtype)).joints.float()
    return float(((j - j[:, :1]) - (target - target[:, :1])).norm(dim=-1).mean() * 1000.0)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--steps", type=int, default=1500, help="IKNet training steps (default 1500)")
    ap.add_argument("--batch", type=int, default=128, help="hands per training step (default 128)")
    ap.add_argument("--width", type=int, default=512, help="IKNet hidden width (default 512)")
    ap.add_argument("--layers", type=int, default=4, help="IKNet hidden layers (default 4)")
    ap.add_argument("--lr", type=float, default=1e-3, help="Adam learning rate, divided by 10 for the last fifth")
    ap.add_argument("--test", type=int, default=512, help="held-out hands (default 512)")
    ap.add_argument("--noise-mm", type=float, nargs="+", default=[0.0, 5.0],
                    help="Gaussian noise levels on the test keypoints, one evaluation each (default: 0 5)")
    ap.add_argument("--threads", type=int, default=2, help="torch CPU threads (default 2)")
    ap.add_argument("--out", type=Path, default=None, help="folder for iknet.pt and results.json (optional)")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    hand = load_hand_model()
    cfg = IKNetConfig(width=args.width, layers=args.layers)
    net = IKNet(cfg)
    opt = torch.optim.Adam(net.parameters(), lr=args.lr)
    sched = torch.optim.lr_scheduler.MultiStepLR(opt, milestones=[int(0.8 * args.steps)], gamma=0.1)
    g = torch.Generator().manual_seed(1)
    t0 = time.time()
    for step in range(1, args.steps + 1):
        batch = synthetic_hands(hand, args.batch, g)
        net.train()
        opt.zero_grad()
        loss = iknet_loss(net(batch), batch, hand, cfg)
        loss["total"].backward()
        opt.step()
        sched.step()
        if step % max(1, args.steps // 10) == 0:
            print(f"step {step}/{args.steps}: keypoints {loss['keypoints'].item() * 1000:.1f} mm "
                  f"({time.time() - t0:.0f} s)", flush=True)
    train_s = time.time() - t0

    test = synthetic_hands(hand, args.test, torch.Generator().manual_seed(99))
    net.eval()
    print(f"\ntest: {args.test} held-out random hands; IKNet trained {args.steps} steps x {args.batch} hands in "
          f"{train_s:.0f} s")
    print("| keypoint noise | IK | keypoint error (mm, wrist-relative) | time per hand (ms, batched, CPU) |\n"
          "|---|---|---|---|")
    results = []
    for noise in args.noise_mm:
        target = test["joints_cam"] + torch.randn(test["joints_cam"].shape,
                                                  generator=torch.Generator().manual_seed(7)) * noise / 1000.0
        with torch.no_grad():
            net({"joints_cam": target[:8]})  # warm-up
            t = time.perf_counter()
            out = net({"joints_cam": target})
            iknet_s = (time.perf_counter() - t) / args.test
        iknet_err = keypoint_error_mm(hand, out.pose, out.shape, test["joints_cam"])
        t = time.perf_counter()
        fit = fit_keypoints(hand, target.double())
        optim_s = (time.perf_counter() - t) / args.test
        with torch.no_grad():
            j = hand(fit.pose, fit.shape, fit.transl).joints.float()
        clean = test["joints_cam"]
        optim_err = float(((j - j[:, :1]) - (clean - clean[:, :1])).norm(dim=-1).mean() * 1000.0)
        print(f"| {noise:g} mm | IKNet | {iknet_err:.2f} | {iknet_s * 1000:.3f} |")
        print(f"| {noise:g} mm | optimisation (fit_keypoints) | {optim_err:.2f} | {optim_s * 1000:.3f} |")
        print(f"|  | IKNet - optimisation | {iknet_err - optim_err:+.2f} mm | speed-up x{optim_s / iknet_s:.0f} |")
        results.append({"noise_mm": noise, "iknet_error_mm": iknet_err, "iknet_ms_per_hand": iknet_s * 1000,
                         "optim_error_mm": optim_err, "optim_ms_per_hand": optim_s * 1000})
    if args.out:
        args.out.mkdir(parents=True, exist_ok=True)
        torch.save({"config": to_dict(cfg), "state_dict": net.state_dict()}, args.out / "iknet.pt")
        (args.out / "results.json").write_text(json.dumps({
            "args": {k: str(v) for k, v in vars(args).items()}, "config": to_dict(cfg), "train_seconds": train_s,
            "results": results}, indent=1))


if __name__ == "__main__":
    main()
