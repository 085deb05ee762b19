"""Regenerate the example images ``chord demo`` ships (chord/examples/demo/) with the demo's defaults.

Usage: .venv/bin/python scripts/make_demo_examples.py [--workers 2]

The set is what ``chord demo`` would generate with ``demo.default`` (one unseen instance per
category, seed 2026); shipping it saves the demo about a minute of grasp synthesis on two
cores. ``tests/test_demo.py`` regenerates one category and checks it equals the shipped one, so
a generator change that alters the images fails there until this script is re-run.
"""

from __future__ import annotations

import argparse
import shutil
import tempfile
from pathlib import Path

from chord.data.generate import generate
from chord.demo import PRESETS, SHIPPED_EXAMPLES, example_config
from chord.objects.categories import category_names


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--workers", type=int, default=2, help="generator processes (default 2)")
    args = parser.parse_args()
    config = example_config(PRESETS["default"], category_names())
    with tempfile.TemporaryDirectory(dir=SHIPPED_EXAMPLES.parent.parent) as tmp:
        generate(Path(tmp) / "demo", config, workers=args.workers)
        shutil.rmtree(SHIPPED_EXAMPLES, ignore_errors=True)
        SHIPPED_EXAMPLES.parent.mkdir(exist_ok=True)
        shutil.move(Path(tmp) / "demo", SHIPPED_EXAMPLES)
    print(f"wrote {SHIPPED_EXAMPLES}")


if __name__ == "__main__":
    main()
