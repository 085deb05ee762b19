"""Ship a trained network in the package: export its weights and add/replace its manifest entry.

Usage (maintainers; see chord/io/weights.py for the manifest format)::

    .venv/bin/python scripts/ship_weights.py --name preceding --kind preceding \
        --ckpt runs/preceding/checkpoints/best.ckpt --int8 \
        --data-command "chord data generate ..." --train-command "chord train preceding ..." \
        --train-seconds 2700 --hardware "2-core CPU" --metrics eval/metrics.json

Writes ``chord/weights/<name>.pt`` (network weights and config only; float16 with --half,
per-channel int8 weights with --int8)
and its entry in ``chord/weights/manifest.json`` (file, sha256, config, data command,
training command, time and hardware, test metrics), both atomically. Every version stays in
the repository's history, so ship rarely; all shipped files together must stay under 25 MB.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from chord.io.atomic import atomic_path
from chord.io.checksum import sha256_file
from chord.io.version import code_version
from chord.io.weights import BUDGET_BYTES, WEIGHTS_DIR, export_weights, read_checkpoint, read_manifest


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--name", required=True, help="entry name (what shipped_weights() is asked for)")
    ap.add_argument("--kind", required=True, help="checkpoint kind: preceding, iknet, ...")
    ap.add_argument("--ckpt", type=Path, required=True, help="training checkpoint to export")
    ap.add_argument("--half", action="store_true", help="store floating-point weights as float16")
    ap.add_argument("--int8", action="store_true", help="store weight matrices and kernels as int8 with a "
                    "float16 scale per output channel (half of float16's size), the rest as float16")
    ap.add_argument("--data-command", default="", help="the command that made the training data")
    ap.add_argument("--train-command", required=True, help="the training command")
    ap.add_argument("--train-seconds", type=float, required=True, help="measured wall time of the training")
    ap.add_argument("--hardware", required=True, help="where it was trained, e.g. '2-core CPU (no GPU)'")
    ap.add_argument("--metrics", type=Path, nargs="*", default=[], help="JSON files of test figures to record")
    args = ap.parse_args()

    out = WEIGHTS_DIR / f"{args.name}.pt"
    storage = "int8" if args.int8 else "float16" if args.half else "float32"
    staged = export_weights(args.ckpt, WEIGHTS_DIR / f".{args.name}.staged.pt", args.kind, storage=storage)
    config, _ = read_checkpoint(staged, args.kind)
    stems = [p.stem for p in args.metrics]
    names = stems if len(set(stems)) == len(stems) else [p.parent.name for p in args.metrics]  # DIR/metrics.json
    metrics = {name if len(args.metrics) > 1 else "test": json.loads(p.read_text())
               for name, p in zip(names, args.metrics, strict=True)}
    entry = {"name": args.name, "kind": args.kind, "file": out.name, "sha256": sha256_file(staged),
             "bytes": staged.stat().st_size, "dtype": storage, "config": config,
             "data_command": args.data_command, "training": {"command": args.train_command,
                                                              "seconds": args.train_seconds,
                                                              "hardware": args.hardware},
             "test_metrics": metrics, "code": code_version()}
    entries = [e for e in read_manifest() if e["name"] != args.name] + [entry]
    total = sum(e["bytes"] if e is entry else (WEIGHTS_DIR / e["file"]).stat().st_size for e in entries)
    if total > BUDGET_BYTES:
        print(f"ship_weights: the shipped weights would total {total / 2**20:.1f} MB (> 25 MB); not shipped",
              file=sys.stderr)
        staged.unlink()
        return 1
    staged.replace(out)
    with atomic_path(WEIGHTS_DIR / "manifest.json") as tmp:
        tmp.write_text(json.dumps({"weights": sorted(entries, key=lambda e: e["name"])}, indent=1))
    print(f"shipped {out} ({out.stat().st_size / 2**20:.2f} MB; all shipped weights {total / 2**20:.2f} MB)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
