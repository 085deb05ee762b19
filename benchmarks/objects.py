"""Object families benchmark: for every category and N seeds, watertightness, sizes against the
declared ranges, the spread of the main dimensions, style counts and generation time.

Usage: .venv/bin/python benchmarks/objects.py [--seeds 50]
"""

from __future__ import annotations

import argparse
import collections
import time

import numpy as np

from chord.objects import CATEGORIES, sample_instance


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seeds", type=int, default=50, help="instances per category (default 50)")
    args = ap.parse_args()
    print("| category | watertight | in range | extent x cm (min/median/max) | extent y cm | extent z cm | "
          "volume cm3 (min/median/max) | faces (median) | ms/instance | styles |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for name, cat in CATEGORIES.items():
        ext, vol, faces, tight, inrange, styles, t = [], [], [], 0, 0, collections.Counter(), 0.0
        lo = np.array([r[0] for r in cat.extent_range])
        hi = np.array([r[1] for r in cat.extent_range])
        for seed in range(args.seeds):
            t0 = time.perf_counter()
            inst = sample_instance(name, seed)
            t += time.perf_counter() - t0
            e = inst.mesh.extents
            ext.append(e * 100)
            vol.append(inst.mesh.volume * 1e6)
            faces.append(len(inst.mesh.faces))
            tight += inst.mesh.is_watertight
            inrange += bool(((e >= lo) & (e <= hi)).all())
            styles.update(f"{k[:-6] or 'style'}={v}" for k, v in inst.params.items() if k.endswith("style"))
        ext = np.array(ext)

        def spread(a):
            return f"{np.min(a):.1f} / {np.median(a):.1f} / {np.max(a):.1f}"

        print(f"| {name} | {tight}/{args.seeds} | {inrange}/{args.seeds} | {spread(ext[:, 0])} | {spread(ext[:, 1])} | "
              f"{spread(ext[:, 2])} | {spread(vol)} | {int(np.median(faces))} | {t / args.seeds * 1000:.0f} | "
              f"{', '.join(f'{k} {c}' for k, c in sorted(styles.items()))} |")


if __name__ == "__main__":
    main()
