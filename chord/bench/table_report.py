"""What ``chord bench`` writes for a table: ``results.csv``, ``table.md`` and the data of its bar chart.

One line per row (for a ``per_category`` table such as F: one line per category of its one row,
then ``overall``), in the paper's row order: the row's descriptive cells, our means over the
evaluated test samples -- CD in mm^2 and in the paper's unit (10 mm^2), F@5mm, F@10mm, PD
(cm), PV (cm^3) -- the paper's figures beside them, the sample counts, the seconds (training
G_N, G_S; evaluation), the seeds, the run key and the device. ``table.md`` starts with the
preset, the data, the date and the hardware. The chart itself is drawn by the command line
(``chord.viz.charts``, a layer above this one) from :func:`chart_series`.
"""

from __future__ import annotations

import functools
import math
from datetime import UTC, datetime
from pathlib import Path

from chord.bench.report import write_csv
from chord.bench.tables import PAPER_UNIT_MM2, POSE_LABELS, Table
from chord.io.atomic import atomic_path

OURS = ("cd_mm2", "cd_10mm2", "f5", "f10", "pd_cm", "pv_cm3")
HEADERS = {"cd_mm2": "CD (mm²)", "cd_10mm2": "CD (10 mm²)", "f5": "F@5mm", "f10": "F@10mm", "pd_cm": "PD (cm)",
           "pv_cm3": "PV (cm³)"}
NAN = float("nan")


EXTRA = ("cd_mm2", "cd_10mm2", "pd_cm", "pv_cm3", "mpjpe_mm")
"""Our figures under each pose setting after a table's first (Table A's +Est.pose), suffixed ``_<pose>``."""
EXTRA_HEADERS = {"cd_mm2": "CD (mm²", "cd_10mm2": "CD (10 mm²", "pd_cm": "PD (cm", "pv_cm3": "PV (cm³",
                 "mpjpe_mm": "MPJPE (mm"}


def _ours(means: dict) -> dict:
    cd = means.get("cd_mm2", NAN)
    return {"cd_mm2": cd, "cd_10mm2": cd / PAPER_UNIT_MM2, **{m: means.get(m, NAN) for m in (*OURS[2:], "mpjpe_mm")}}


def record_poses(record: dict) -> dict[str, dict]:
    """``{pose: metrics}`` of a row record (records written before ``by_pose`` hold their one pose's)."""
    return record.get("by_pose") or {record["eval"].get("pose", "gt"): record["metrics"]}


def _scores(record: dict, pose: str) -> dict[str, float]:
    """``{sample_id: cd_mm2}`` of a record under ``pose``, samples without a surface left out."""
    return {s["sample_id"]: s["cd_mm2"] for s in (record.get("samples") or {}).get(pose, []) if s["cd_mm2"] is not None}


def common_samples(records: list[dict], pose: str) -> set[str]:
    """The test samples that every record reconstructed under ``pose`` (a surface came out): the set on which the
    rows' means compare like with like when some rows have no surface on some samples."""
    sets = [set(_scores(r, pose)) for r in records]
    return set.intersection(*sets) if sets else set()


def _extra(table: Table, record: dict, category: str | None, common: dict[str, set[str]]) -> dict:
    """The :data:`EXTRA` figures of one record under the table's poses after its first (overall: category None),
    and overall its mean CD over the ``common[pose]`` samples."""
    out = {}
    for pose in table.poses[1:]:
        m = record_poses(record).get(pose, {})
        means = m.get("overall", {}) if category is None else m.get("per_category", {}).get(category, {})
        out.update({f"{k}_{pose}": v for k, v in _ours(means).items() if k in EXTRA})
        if category is None:
            out[f"prior_cd_mm2_{pose}"] = m.get("reference", {}).get("cd_mm2", NAN)
            scores = _scores(record, pose)
            ids = common.get(pose, set())
            out[f"cd_common_mm2_{pose}"] = sum(scores[i] for i in sorted(ids)) / len(ids) if ids else NAN
    return out


def category_counts_and_prior(record: dict, pose: str) -> dict[str, tuple[int, float]]:
    """``{category: (test samples, the undeformed prior's mean CD in mm^2)}`` of a record under ``pose``, from its
    per-sample scores (``record["samples"]``); empty for records that hold none."""
    groups: dict[str, list[float]] = {}
    for s in (record.get("samples") or {}).get(pose, []):
        groups.setdefault(s["category"], []).append(NAN if s["ref_cd_mm2"] is None else s["ref_cd_mm2"])
    return {c: (len(v), sum(v) / len(v)) for c, v in groups.items()}


def table_lines(table: Table, records: list[dict]) -> list[dict]:
    """The table's lines (see the module docstring) from the rows' records; missing figures are NaN.

    Each line has our figures under the table's first pose setting (:data:`OURS`), ``prior_cd_mm2`` (the prior
    placed at the same poses, no deformation), and :data:`EXTRA` ``_<pose>`` for its other pose settings, with
    ``cd_common_mm2_<pose>``: the row's mean CD over the samples every row reconstructed (:func:`common_samples`).
    A per-category line's ``samples`` and ``prior_cd_mm2`` are its category's."""
    lines = []
    shared = {pose: common_samples(records, pose) for pose in table.poses[1:]}
    for record in records:
        row = next(r for r in table.rows if r.name == record["row"])
        extra = functools.partial(_extra, table, record, common=shared)
        common = {"table": table.name, "samples": record["metrics"]["samples"],
                  "val_loss_gs": record.get("val_loss", {}).get("gs", NAN),
                  "no_surface": record["metrics"]["no_surface"], "train_gn_s": record["seconds"]["train_gn"],
                  "train_gs_s": record["seconds"]["train_gs"], "eval_s": record["seconds"]["eval"],
                  "seed_gn": record["seeds"]["gn"], "seed_gs": record["seeds"]["gs"], "key": record["key"],
                  "device": record["hardware"]["device"]}
        if table.per_category:
            per = record["metrics"]["per_category"]
            by_category = category_counts_and_prior(record, table.poses[0])
            for name, means in [*per.items(), ("overall", record["metrics"]["overall"])]:
                paper = table.category_paper.get(name, {})
                if name == "overall":
                    counts = {"prior_cd_mm2": record["metrics"]["reference"].get("cd_mm2", NAN)}
                elif name in by_category:
                    counts = dict(zip(("samples", "prior_cd_mm2"), by_category[name], strict=True))
                else:
                    counts = {"prior_cd_mm2": NAN}
                lines.append({"row": name, "cells": (), **_ours(means), **extra(None if name == "overall" else name),
                              **{f"paper_{k}": paper.get(k, NAN) for k, _ in table.paper_columns}, **common,
                              **counts})
        else:
            lines.append({"row": row.name, "cells": row.cells, **_ours(record["metrics"]["overall"]),
                          "prior_cd_mm2": record["metrics"]["reference"].get("cd_mm2", NAN), **extra(None),
                          **{f"paper_{k}": row.paper.get(k, NAN) for k, _ in table.paper_columns}, **common})
    return lines


def extra_columns(table: Table) -> list[tuple[str, str]]:
    """``(line key, header)`` of our figures under the table's pose settings after its first."""
    cols = []
    for pose in table.poses[1:]:
        label = POSE_LABELS[pose]
        cols += [(f"{k}_{pose}", f"{EXTRA_HEADERS[k]}, {label})") for k in EXTRA]
        cols.append((f"prior_cd_mm2_{pose}", f"prior CD (mm², {label})"))
        cols.append((f"cd_common_mm2_{pose}", f"CD (mm², {label}, common samples)"))
    return cols


def _fmt(value, digits: int) -> str:
    if value is None:  # e.g. the G_N time of a row without G_N
        return "—"
    if isinstance(value, float):
        return "—" if math.isnan(value) else f"{value:.{digits}f}"
    return str(value)


def markdown(table: Table, lines: list[dict], meta: dict) -> str:
    """``table.md``: a header (preset, data, date, hardware, what is compared) and the table."""
    hw = meta.get("hardware") or {}
    pose = POSE_LABELS[table.poses[0]]
    others = ", ".join(POSE_LABELS[p] for p in table.poses[1:])
    has_paper = any(not math.isnan(line[f"paper_{k}"]) for line in lines for k, _ in table.paper_columns)
    head = [f"# Table {table.name}: {table.title}", "",
            f"- preset: {meta.get('preset')}; data: {meta.get('data')} (sha256sums {str(meta.get('data_sha256sums'))[:16]}…)",
            f"- date (of the newest row): {meta.get('date')}; hardware: {hw.get('device', '?')} ({hw.get('accelerator', '?')}, "
            f"{hw.get('cpus', '?')} CPUs, torch {hw.get('torch', '?')})",
            f"- ours: {pose}" + (f" (and {others} in the columns so marked)" if others else "")
            + (f", the test split of {meta['test_set']} (trained on the data above)" if meta.get("test_set")
               else ", test split") + ", "
            f"{meta.get('limit') or 'every'} samples per row, the same training budget for every row, G_S seed "
            f"{meta.get('seed_gs', '?')}; CD in mm² and in the paper's unit (10 mm²); 'prior CD': the prior "
            "placed at the same poses, undeformed; 'G_S val loss': its last clamped-L1 SDF loss on the validation "
            "split (in units of the 2 cm clamp)"
            + "".join(f"; 'common samples': the mean over the {n} test samples that every row reconstructed under "
                      f"{POSE_LABELS[p]} (a row's own mean leaves out those where it made no surface)"
                      for p, n in meta.get("common_samples", {}).items()),
            f"- paper: chord-iccv2023.tex, the paper's main column is {POSE_LABELS[table.pose]}"
            + ("" if has_paper else "; the paper source we have holds no numbers for this table"), ""]
    extra = extra_columns(table)
    cols = ["row", *table.columns, *[HEADERS[m] for m in OURS[:2]], "prior CD (mm²)",
            *[h for _, h in table.paper_columns], *[HEADERS[m] for m in OURS[2:]], *[h for _, h in extra],
            "G_S val loss", "samples", "train G_N (s)", "train G_S (s)", "eval (s)"]
    body = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    for line in lines:
        cells = [line["row"], *line["cells"], _fmt(line["cd_mm2"], 1), _fmt(line["cd_10mm2"], 2),
                 _fmt(line["prior_cd_mm2"], 1), *[_fmt(line[f"paper_{k}"], 2) for k, _ in table.paper_columns],
                 _fmt(line["f5"], 3), _fmt(line["f10"], 3), _fmt(line["pd_cm"], 2), _fmt(line["pv_cm3"], 2),
                 *[_fmt(line.get(k, NAN), 2 if "10mm2" in k or "_cm" in k else 1) for k, _ in extra],
                 _fmt(line["val_loss_gs"], 4), str(line["samples"]), _fmt(line["train_gn_s"], 0),
                 _fmt(line["train_gs_s"], 0),
                 _fmt(line["eval_s"], 0)]
        body.append("| " + " | ".join(cells) + " |")
    return "\n".join(head + body) + "\n"


def write_table(out: Path, table: Table, records: list[dict], meta: dict) -> list[dict]:
    """Write ``OUT/results.csv`` and ``OUT/table.md`` (atomically); returns the lines."""
    lines = table_lines(table, records)
    # the newest row's date, not the writing time: rewriting a table of the same records gives the same file
    meta = {"date": max((r["date"] for r in records if r.get("date")),
                        default=datetime.now(UTC).isoformat(timespec="seconds")),
            "hardware": records[0]["hardware"] if records else {},
            "common_samples": {} if table.per_category else
            {pose: len(common_samples(records, pose)) for pose in table.poses[1:]}, **meta}
    fields = ["table", "row", *table.columns, *OURS, "prior_cd_mm2", *[k for k, _ in extra_columns(table)],
              *[f"paper_{k}" for k, _ in table.paper_columns], "val_loss_gs", "samples",
              "no_surface", "train_gn_s", "train_gs_s", "eval_s", "seed_gn", "seed_gs", "key", "device"]
    csv_rows = [{**line, **dict(zip(table.columns, line["cells"], strict=False))} for line in lines]
    write_csv(Path(out) / "results.csv", csv_rows, fields)
    with atomic_path(Path(out) / "table.md") as tmp:
        tmp.write_text(markdown(table, lines, meta))
    return lines


def chart_series(table: Table, lines: list[dict], pose: str | None = None) -> tuple[list[str], dict[str, list[float]]]:
    """The bar chart's groups (rows) and series under ``pose`` (one of ``table.poses``; None: the first), CD in
    mm^2: ours, the undeformed prior's at the same poses, and the paper's x 10 where it has numbers (its column
    of ``pose`` if it has one, else its main column)."""
    pose = pose or table.poses[0]
    suffix = "" if pose == table.poses[0] else f"_{pose}"
    groups = [line["row"] for line in lines]
    series = {f"ours ({POSE_LABELS[pose]})": [line.get(f"cd_mm2{suffix}", NAN) for line in lines]}
    prior = [line.get(f"prior_cd_mm2{suffix}", NAN) for line in lines]
    if any(not math.isnan(v) for v in prior):
        series["prior at the same pose, undeformed"] = prior
    keys = [k for k, _ in table.paper_columns]
    key = f"cd_{pose}" if f"cd_{pose}" in keys else f"cd_{table.pose}"
    if key in keys:
        values = [line[f"paper_{key}"] * PAPER_UNIT_MM2 for line in lines]
        if any(not math.isnan(v) for v in values):
            series[f"paper × 10 ({POSE_LABELS[key.split('_')[1]]})"] = values
    return groups, series
