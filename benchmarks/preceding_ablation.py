"""Short training runs of preceding-model variants: which settings let a from-scratch encoder learn.

Usage: .venv/bin/python benchmarks/preceding_ablation.py --data DIR [--samples 256] [--steps 150]
       [--variant NAME:KEY=V,KEY=V ...] [--threads 2]

Every variant trains from the same seed on the same ``--samples`` cached, augmented training
crops (batch 16) for ``--steps`` Adam steps, then reports its mean training losses over the
last fifth of the steps and its uv / depth / rotation losses on 64 validation samples. Keys
are fields of the experiment (``model.w_rotation=0.1``, ``train.lr=3e-3``). The reference
line "centre" is the uv loss of predicting the crop centre for every point.
"""

from __future__ import annotations

import argparse
import time

import torch

from chord.config import resolve
from chord.models.batches import collate
from chord.models.preceding import PrecedingModel, normalise, preceding_loss
from chord.train.preceding import PRESETS, PrecedingSamples


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", required=True, help="chord dataset folder")
    ap.add_argument("--samples", type=int, default=256, help="training samples (default 256)")
    ap.add_argument("--steps", type=int, default=150, help="Adam steps per variant (default 150)")
    ap.add_argument("--variant", action="append", default=[],
                    help="NAME:KEY=V,KEY=V (repeatable; 'base' = the cpu preset is always run first)")
    ap.add_argument("--threads", type=int, default=2, help="torch threads (default 2)")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    variants = [("base", [])] + [(v.split(":", 1)[0], v.split(":", 1)[1].split(",")) for v in args.variant]
    base = PRESETS["cpu"]
    crop = (base.model.input_size, base.model.crop_expand)
    train = PrecedingSamples(args.data, "train", augment=base.augment, cache=False, crop=crop)
    stride = max(1, len(train) // args.samples)
    ids = list(range(0, len(train), stride))[: args.samples]
    val = PrecedingSamples(args.data, "val", crop=crop)
    val_batch = collate([val[i] for i in range(0, len(val), max(1, len(val) // 64))][:64])
    t = val_batch.joints_cam
    target = normalise(torch.cat([t, val_batch.T_cam_obj[:, None, :3, 3]], 1), t[:, 0, 2], val_batch.K,
                       (crop[0], crop[0]), base.model.depth_range).clamp(0, 1)
    print(f"{len(ids)} training samples, {args.steps} steps; centre: val uv {(target[..., :2] - 0.5).abs().mean():.4f}")
    for name, overrides in variants:
        e = resolve(base, overrides=overrides)
        torch.manual_seed(e.train.seed)
        model = PrecedingModel(e.model)
        opt = torch.optim.Adam(model.parameters(), lr=e.train.lr)
        g = torch.Generator().manual_seed(0)
        start, tail = time.time(), {}
        for step in range(args.steps):
            picks = torch.randint(0, len(ids), (e.train.batch_size,), generator=g).tolist()
            batch = collate([train[step * len(train) + ids[i]] for i in picks])
            model.train()
            terms = preceding_loss(model(batch), batch, e.model)
            opt.zero_grad()
            terms["total"].backward()
            opt.step()
            if step >= args.steps * 4 // 5:
                for k, v in terms.items():
                    tail.setdefault(k, []).append(v.item())
        model.eval()
        with torch.no_grad():
            v = preceding_loss(model(val_batch), val_batch, e.model)
        shown = " ".join(f"{k} {sum(x) / len(x):.4f}" for k, x in tail.items() if k != "total")
        print(f"{name:12s} train: {shown} | val: uv {v['uv']:.4f} depth {v['depth']:.4f} "
              f"rotation {v['rotation']:.3f} ({time.time() - start:.0f} s)", flush=True)


if __name__ == "__main__":
    main()
