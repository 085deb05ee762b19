"""What every evaluation writes: per-metric summaries, metrics.json and a per-sample CSV (atomic writes)."""

from __future__ import annotations

import csv
import json
from collections.abc import Iterable
from pathlib import Path

import numpy as np

from chord.io.atomic import atomic_path


def summarise(rows: list[dict], metrics: Iterable[str]) -> dict:
    """``{"samples": n, "overall": {metric: {"mean", "median"}}, "per_category": {category: {...}}}``
    over the rows that have each metric (non-finite values left out)."""
    metrics = tuple(metrics)

    def stats(rs):
        out = {}
        for m in metrics:
            v = [r[m] for r in rs if m in r and r[m] is not None and np.isfinite(r[m])]
            if v:
                out[m] = {"mean": float(np.mean(v)), "median": float(np.median(v))}
        return out

    cats = sorted({r["category"] for r in rows})
    return {"samples": len(rows), "overall": stats(rows),
            "per_category": {c: stats([r for r in rows if r["category"] == c]) for c in cats}}


def write_json(path: Path, data: dict) -> None:
    with atomic_path(path) as tmp:
        tmp.write_text(json.dumps(data, indent=1))


def write_csv(path: Path, rows: list[dict], fields: list[str]) -> None:
    with atomic_path(path) as tmp, open(tmp, "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=fields, extrasaction="ignore")
        writer.writeheader()
        writer.writerows(rows)
