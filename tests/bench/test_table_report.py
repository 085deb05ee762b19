"""The table builder's lines from hand-made row records: per-category counts and priors, common-sample means."""

from __future__ import annotations

import pytest

from chord.bench.table_report import common_samples, table_lines, write_table
from chord.bench.tables import TABLES


def _record(row: str, scores: dict[str, list[tuple[str, str, float | None, float]]]) -> dict:
    """A row record with the per-sample scores ``{pose: [(sample_id, category, cd_mm2, ref_cd_mm2)]}``; its means
    are those of the scores (no-surface samples left out, as the evaluation does)."""
    def metrics(rows):
        cds = [cd for _, _, cd, _ in rows if cd is not None]
        return {"overall": {"cd_mm2": sum(cds) / len(cds)}, "per_category": {},
                "reference": {"cd_mm2": sum(r for *_, r in rows) / len(rows)}, "samples": len(cds),
                "no_surface": len(rows) - len(cds)}
    by_pose = {pose: metrics(rows) for pose, rows in scores.items()}
    return {"row": row, "key": row, "metrics": by_pose["gt"], "by_pose": by_pose,
            "samples": {pose: [{"sample_id": i, "category": c, "cd_mm2": cd, "ref_cd_mm2": ref} for i, c, cd, ref in rows]
                        for pose, rows in scores.items()},
            "val_loss": {"gs": 0.1}, "seconds": {"train_gn": 1, "train_gs": 2, "eval": 3}, "seeds": {"gn": 0, "gs": 0},
            "hardware": {"device": "cpu"}}


def test_est_pose_means_over_the_samples_every_row_reconstructed():
    gt = [("a", "mug", 10.0, 5.0), ("b", "mug", 20.0, 5.0), ("c", "box", 30.0, 5.0)]
    records = [_record("alignsdf_c", {"gt": gt, "est": [("a", "mug", 100.0, 9.0), ("b", "mug", 200.0, 9.0),
                                                        ("c", "box", 300.0, 9.0)]}),
               _record("ihoi_c", {"gt": gt, "est": [("a", "mug", 110.0, 9.0), ("b", "mug", None, 9.0),
                                                    ("c", "box", 330.0, 9.0)]}),
               _record("chord", {"gt": gt, "est": [("a", "mug", 90.0, 9.0), ("b", "mug", 180.0, 9.0),
                                                   ("c", "box", None, 9.0)]})]
    assert common_samples(records, "est") == {"a"}
    lines = {line["row"]: line for line in table_lines(TABLES["A"], records)}
    assert lines["alignsdf_c"]["cd_mm2_est"] == pytest.approx(200.0)  # its own mean, all three samples
    assert lines["ihoi_c"]["cd_mm2_est"] == pytest.approx(220.0)  # its own mean leaves "b" out
    assert [lines[r]["cd_common_mm2_est"] for r in ("alignsdf_c", "ihoi_c", "chord")] == pytest.approx([100, 110, 90])
    assert lines["chord"]["cd_mm2"] == pytest.approx(20.0) and lines["chord"]["prior_cd_mm2_est"] == pytest.approx(9.0)


def test_per_category_lines_count_their_samples_and_carry_their_prior():
    gt = [("a", "mug", 10.0, 4.0), ("b", "mug", 20.0, 8.0), ("c", "box", 30.0, 50.0)]
    record = _record("chord", {"gt": gt})
    record["metrics"]["per_category"] = {"mug": {"cd_mm2": 15.0}, "box": {"cd_mm2": 30.0}}
    lines = {line["row"]: line for line in table_lines(TABLES["F"], [record])}
    assert (lines["mug"]["samples"], lines["mug"]["prior_cd_mm2"]) == (2, pytest.approx(6.0))
    assert (lines["box"]["samples"], lines["box"]["prior_cd_mm2"]) == (1, pytest.approx(50.0))
    assert (lines["overall"]["samples"], lines["overall"]["prior_cd_mm2"]) == (3, pytest.approx(62 / 3))


def test_a_table_rewritten_from_the_same_records_is_the_same_file_dated_by_its_newest_row(tmp_path):
    gt = [("a", "mug", 10.0, 5.0), ("b", "box", 20.0, 5.0)]
    records = [_record(row, {"gt": gt}) for row in ("I", "I+A+S+P")]
    records[0]["date"], records[1]["date"] = "2026-12-20T10:00:00+00:00", "2026-12-21T09:30:00+00:00"
    write_table(tmp_path, TABLES["B"], records, {"preset": "tiny"})
    first = (tmp_path / "table.md").read_bytes(), (tmp_path / "results.csv").read_bytes()
    assert "- date (of the newest row): 2026-12-21T09:30:00+00:00;" in first[0].decode()
    write_table(tmp_path, TABLES["B"], records, {"preset": "tiny"})
    assert ((tmp_path / "table.md").read_bytes(), (tmp_path / "results.csv").read_bytes()) == first
