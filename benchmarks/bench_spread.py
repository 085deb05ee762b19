"""How much of a table's differences is noise: paired bootstrap over test samples, and the spread over G_S seeds.

Usage: .venv/bin/python benchmarks/bench_spread.py --out runs/bench --table B [--baseline I] [--pose gt]
       [--boot 2000] [--json FILE]

Reads what ``chord bench --out OUT`` wrote: the row records ``OUT/rows/<table>-<row>.json``
(and ``OUT/rows/<table>-seed<S>-<row>.json`` of ``chord bench --seed S``) whose run key is in
the table's current ``OUT/<table>[-seed<S>]/results.csv``, with each row's per-sample scores
(kept in the record, so the run folders are not needed). Every row of a table is evaluated on
the same test samples, so differences are paired. For each row it prints:

* the mean CD (mm^2) and the undeformed prior's on the same samples;
* the mean per-sample difference to the baseline row (``--baseline``, default the table's
  first) with a 95 % bootstrap interval over samples (``--boot`` resamplings): an interval
  that holds 0 is a difference these samples cannot tell from noise;
* the share of samples on which the row beats the baseline;
* where the same row was trained with other G_S seeds: the mean CD per seed and their range.
"""

from __future__ import annotations

import argparse
import csv
import json
from pathlib import Path

import numpy as np

from chord.bench.harness import eval_folder, sample_scores
from chord.bench.tables import get_table


def _samples(record: dict, pose: str) -> tuple[dict[str, float], dict[str, float]]:
    """``({sample_id: cd_mm2}, {sample_id: the prior's cd_mm2})`` of a record's evaluation under ``pose``: the
    record's own per-sample scores, or (records written before it kept them) its eval folder's samples.csv
    (:func:`chord.bench.harness.eval_folder`)."""
    rows = record.get("samples", {}).get(pose)
    if rows is None:
        path = eval_folder(Path(record["run"]), {**record["eval"], "pose": pose})
        if not (path / "samples.csv").is_file():
            raise SystemExit(f"{path}/samples.csv: missing (row {record['row']}, pose {pose}); rerun chord bench")
        rows = sample_scores(path)
    return ({r["sample_id"]: r["cd_mm2"] for r in rows if r["cd_mm2"] is not None},
            {r["sample_id"]: r["ref_cd_mm2"] for r in rows})


def current_keys(folder: Path) -> set[str]:
    """The run keys of the rows in ``folder/results.csv`` (what ``chord bench`` last wrote for a table tag):
    records of other keys are from an earlier preset or code and are left out."""
    path = folder / "results.csv"
    if not path.is_file():
        return set()
    with open(path) as f:
        return {r["key"] for r in csv.DictReader(f)}


def bootstrap_mean(values: np.ndarray, boot: int, seed: int = 0) -> tuple[float, float]:
    """95 % percentile interval of the mean of ``values`` over ``boot`` resamplings."""
    rng = np.random.default_rng(seed)
    means = values[rng.integers(0, len(values), (boot, len(values)))].mean(1)
    return float(np.percentile(means, 2.5)), float(np.percentile(means, 97.5))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", type=Path, required=True, help="the chord bench output folder (OUT)")
    ap.add_argument("--table", required=True, help="the table's letter (A-F)")
    ap.add_argument("--baseline", default=None, help="the row the others are compared with (default: the first)")
    ap.add_argument("--pose", default="gt", choices=("gt", "est"), help="which evaluation (default gt)")
    ap.add_argument("--boot", type=int, default=2000, help="bootstrap resamplings (default 2000)")
    ap.add_argument("--json", type=Path, default=None, help="also write the figures to this JSON file")
    args = ap.parse_args()

    table = get_table(args.table)
    records, seeds, stale = {}, {}, []
    current = current_keys(args.out / table.name)
    for row in table.rows:
        path = args.out / "rows" / f"{table.name}-{row.name}.json"
        if path.is_file():
            r = json.loads(path.read_text())
            if r["key"] in current:
                records[row.name] = r
            else:
                stale.append(path.name)
        for p in sorted((args.out / "rows").glob(f"{table.name}-seed*-{row.name}.json")):
            r = json.loads(p.read_text())
            if r["key"] in current_keys(args.out / p.name[: -len(f"-{row.name}.json")]):
                seeds.setdefault(row.name, {})[r["seeds"]["gs"]] = r["metrics"]["overall"]["cd_mm2"]
            else:
                stale.append(p.name)
    if stale:
        print(f"left out, not in the table's current results.csv (an earlier preset or fix): {', '.join(stale)}")
    if not records:
        raise SystemExit(f"{args.out}/rows: no records of table {table.name}; run chord bench --table {table.name}")
    base_name = args.baseline or next(iter(records))
    if base_name not in records:
        raise SystemExit(f"--baseline {base_name}: no record (rows with records: {', '.join(records)})")
    base = _samples(records[base_name], args.pose)[0]
    print(f"table {table.name}, pose {args.pose}, baseline {base_name}, {len(base)} samples, {args.boot} resamplings")
    print(f"{'row':<14} {'CD':>8} {'prior':>8} {'Δ vs base':>10} {'95% interval':>20} {'beats':>6}  seeds")
    out = {}
    for name, record in records.items():
        cd, prior = _samples(record, args.pose)
        ids = sorted(set(cd) & set(base))
        diff = np.array([cd[i] - base[i] for i in ids])
        lo, hi = bootstrap_mean(diff, args.boot) if name != base_name else (0.0, 0.0)
        row_seeds = {record["seeds"]["gs"]: record["metrics"]["overall"]["cd_mm2"], **seeds.get(name, {})}
        spread = (f"{', '.join(f's{k} {v:.1f}' for k, v in sorted(row_seeds.items()))}; range "
                  f"{max(row_seeds.values()) - min(row_seeds.values()):.1f}") if len(row_seeds) > 1 else "—"
        beats = float(np.mean(diff < 0)) if name != base_name else float("nan")
        print(f"{name:<14} {np.mean(list(cd.values())):8.1f} {np.mean(list(prior.values())):8.1f} "
              f"{diff.mean():+10.1f} {f'[{lo:+.1f}, {hi:+.1f}]':>20} {beats:6.0%}  {spread}")
        out[name] = {"cd_mm2": float(np.mean(list(cd.values()))), "prior_cd_mm2": float(np.mean(list(prior.values()))),
                     "diff_vs_baseline": float(diff.mean()), "diff_ci95": [lo, hi], "beats_baseline": beats,
                     "samples": len(ids), "seeds": row_seeds}
    if args.json:
        args.json.write_text(json.dumps({"table": table.name, "pose": args.pose, "baseline": base_name,
                                         "rows": out}, indent=1))


if __name__ == "__main__":
    main()
