"""``chord bench``: the table registry, the harness on the tiny preset (rows, reuse, a killed run), the command."""

from __future__ import annotations

import csv
import json
import math
import os
import shutil
from dataclasses import replace

import numpy as np
import pytest
import torch
from PIL import Image

import chord.bench.harness as harness
from chord.bench.harness import PRESETS, plan_row, run_table, stage_done
from chord.bench.tables import TABLES, Row, Table, TableUnavailable, get_table, row_overrides_ok
from chord.cli import main

B_ROWS = ["I", "I+A+S+P"]


@pytest.fixture(scope="module")
def priors(tiny_priors, tmp_path_factory):
    """The tiny priors as all three methods' files (the voxel 'mean' a little larger, to differ)."""
    import trimesh

    from chord.prior.base import save_prior

    folder = tmp_path_factory.mktemp("bench_priors")
    for f in tiny_priors.glob("*_dit.prior"):
        shutil.copy(f, folder / f.name)
    box, bottle = trimesh.creation.box(extents=[0.08, 0.12, 0.05]), trimesh.creation.cylinder(radius=0.03, height=0.2)
    for method, scale in (("voxel", 1.1), ("deepsdf", 1.0)):
        save_prior(folder / f"box_{method}.prior", method, "box", box.copy().apply_scale(scale), {}, {})
        save_prior(folder / f"bottle_{method}.prior", method, "bottle", bottle.copy().apply_scale(scale), {}, {})
    return folder


@pytest.fixture(scope="module")
def bench_b(tiny_dataset, priors, tmp_path_factory):
    """Two rows of Table B in one OUT: a run killed when its second row starts training, the rerun, a third run."""
    out = tmp_path_factory.mktemp("bench") / "out"
    real, calls = harness.train_chord, []

    def killed_at_second_gs(*args, stage="all", **kwargs):
        calls.append(stage)
        if calls.count("gs") == 2:
            raise KeyboardInterrupt("killed")
        return real(*args, stage=stage, **kwargs)

    logs: list[list[str]] = [[], [], []]
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(harness, "train_chord", killed_at_second_gs)
        with pytest.raises(KeyboardInterrupt):
            run_table(TABLES["B"], tiny_dataset, out, "tiny", priors, progress=False, log=logs[0].append, rows=B_ROWS)
    logs[0].append("records after the kill: " + ",".join(sorted(p.name for p in (out / "rows").glob("*.json"))))
    records = run_table(TABLES["B"], tiny_dataset, out, "tiny", priors, progress=False, log=logs[1].append,
                        rows=B_ROWS)
    again = run_table(TABLES["B"], tiny_dataset, out, "tiny", priors, progress=False, log=logs[2].append,
                      rows=B_ROWS)
    return out, records, again, logs


def _trained(log: list[str]) -> list[str]:
    return [line for line in log if ": training in " in line or ": resuming in " in line]


def test_registry_rows_and_unavailable_tables():
    b = get_table("b")
    assert [r.name for r in b.rows] == ["I", "I+A", "I+S", "I+P", "I+A+S", "I+A+P", "I+S+P", "I+A+S+P"]
    assert len({r.overrides for r in b.rows}) == 8 and b.rows[-1].paper == {"cd_est": 7.69, "cd_gt": 3.11}
    assert b.rows[0].paper == {"cd_est": 12.88, "cd_gt": 8.16}
    assert [r.name for r in TABLES["C"].rows] == ["voxel", "deepsdf", "dit"]
    for name in "ABCDEF":
        TABLES[name].check_available()
    with pytest.raises(TableUnavailable, match="table X .* cannot run yet: it needs a model"):
        Table("X", "a table", missing="a model").check_available()
    a = TABLES["A"]
    assert [r.name for r in a.rows] == ["alignsdf_c", "ihoi_c", "chord"]
    # AlignSDF_C is the shared G_S with Table B's image-only streams (the supplementary's inputs); CHORD its full row
    b_rows = {r.name: set(r.overrides) for r in TABLES["B"].rows}
    assert set(a.rows[0].overrides) == b_rows["I"] and set(a.rows[2].overrides) == b_rows["I+A+S+P"]
    assert set(a.rows[1].overrides) == b_rows["I+P"]
    assert [r.overrides for r in TABLES["D"].rows] == [(f"gs.model.pose_feature={k}",) for k in
                                                       ("contactpose23", "hand_sdf1", "ihoi45", "chord48")]
    e = TABLES["E"]
    assert [r.name for r in e.rows] == ["none", "normals", "depths", "joint", "separate"]
    assert all("data.object_maps=gt" in r.overrides for r in e.rows) and e.eval_overrides == ("object_maps=gt",)
    assert [r.paper["cd_est"] for r in e.rows] == [7.88, 8.03, 7.58, 7.45, 7.07]
    with pytest.raises(ValueError, match=r"has no row X \(its rows: I, I\+A"):
        b.select(["X"])
    with pytest.raises(ValueError, match="changes the training budget"):
        row_overrides_ok(Row("r", ("gs.train.epochs=3",)))


def test_table_b_rows_give_finite_metrics_beside_the_paper(bench_b):
    out, records, _, _ = bench_b
    with open(out / "B" / "results.csv") as f:
        lines = list(csv.DictReader(f))
    assert [line["row"] for line in lines] == B_ROWS
    for line in lines:
        cd, f5, f10 = float(line["cd_mm2"]), float(line["f5"]), float(line["f10"])
        assert math.isfinite(cd) and cd > 0 and float(line["cd_10mm2"]) == pytest.approx(cd / 10)
        assert 0 <= f5 <= f10 <= 1 and math.isfinite(float(line["pd_cm"])) and math.isfinite(float(line["pv_cm3"]))
        assert int(line["samples"]) == 2
    assert float(lines[0]["prior_cd_mm2"]) == pytest.approx(records[0]["metrics"]["reference"]["cd_mm2"])
    assert float(lines[0]["prior_cd_mm2"]) == pytest.approx(float(lines[1]["prior_cd_mm2"]))  # same poses, same prior
    assert [float(lines[0]["paper_cd_est"]), float(lines[0]["paper_cd_gt"])] == [12.88, 8.16]
    assert (lines[0]["appearance"], lines[1]["appearance"]) == ("✗", "✓")
    md = (out / "B" / "table.md").read_text()
    assert all(s in md for s in ("12.88", "8.16", "7.69", "3.11", "preset: tiny", "+GT.pose", "hardware:",
                                 "prior CD (mm²)", "G_S seed 0"))
    assert "CD (mm², +Est.pose)" not in md and "cd_mm2_est" not in lines[0]  # Table B: true poses only
    first, full = records
    assert first["config"]["gs"]["model"]["use_appearance"] is False and full["config"]["gs"]["model"]["use_pose"]
    assert first["gn_key"] is None and full["gn_key"] and first["key"] != full["key"]  # I reads no G_N maps
    assert first["seconds"]["train_gn"] is None and full["seconds"]["train_gn"] > 0
    assert not os.path.exists(out / "runs" / f"row-{first['key']}" / "gn")
    assert set(first["metrics"]["per_category"]) == {"box", "bottle"}
    assert first["seeds"] == {"gn": 0, "gs": 0} and first["hardware"]["cpus"] == os.cpu_count()
    # the record names the vector instructions its CPU kernels ran with, so byte differences can be traced
    assert first["hardware"]["cpu_capability"] == torch.backends.cpu.get_cpu_capability() and first["hardware"]["cpu"]
    assert first["seconds"]["train_gs"] > 0 and first["seconds"]["eval"] > 0
    assert 0 < first["val_loss"]["gs"] < 2 and float(lines[0]["val_loss_gs"]) == pytest.approx(first["val_loss"]["gs"])
    stored = json.loads((out / "rows" / "B-I+A+S+P.json").read_text())
    assert stored["key"] == full["key"] and stored["metrics"] == full["metrics"]
    # the record keeps every test sample's CD (and the prior's), those of the evaluation's samples.csv
    folder = harness.eval_folder(out / "runs" / f"row-{full['key']}", {**full["eval"], "pose": "gt"})
    with open(folder / "samples.csv") as f:
        csv_rows = list(csv.DictReader(f))
    assert [s["sample_id"] for s in stored["samples"]["gt"]] == [r["sample_id"] for r in csv_rows]
    assert [s["cd_mm2"] for s in stored["samples"]["gt"]] == pytest.approx([float(r["cd_mm2"]) for r in csv_rows])
    assert np.mean([s["cd_mm2"] for s in stored["samples"]["gt"]]) == pytest.approx(full["metrics"]["overall"]["cd_mm2"])
    assert np.mean([s["ref_cd_mm2"] for s in stored["samples"]["gt"]]) == pytest.approx(
        full["metrics"]["reference"]["cd_mm2"])
    assert os.path.islink(out / "runs" / f"row-{full['key']}" / "gn")


def test_a_killed_run_resumes_at_its_row_and_a_rerun_trains_nothing(bench_b):
    out, records, again, (killed, rerun, third) = bench_b
    trained = _trained(killed)  # row I's G_S, then G_N, then the kill as the second row's G_S starts
    assert len(trained) == 3 and f"row-{records[1]['key']}" in trained[2]
    assert killed[-1] == "records after the kill: B-I.json"
    assert any("row 1/2 I: done before" in line for line in rerun)
    trained = _trained(rerun)
    assert len(trained) == 1 and f"row-{records[1]['key']}" in trained[0]  # only the second row's G_S
    assert _trained(third) == [] and sum("done before" in line for line in third) == 2
    assert [r["metrics"] for r in again] == [r["metrics"] for r in records]
    gs = out / "runs" / f"row-{records[0]['key']}" / "gs"
    assert stage_done(gs, 1) and not stage_done(gs, 2) and not stage_done(out / "nothing", 1)


def test_running_one_row_keeps_the_other_finished_rows_in_the_table(bench_b, tiny_dataset, priors):
    out, records, _, _ = bench_b
    (only,) = run_table(TABLES["B"], tiny_dataset, out, "tiny", priors, progress=False, log=lambda _: None,
                        rows=["I+A+S+P"])
    assert only["key"] == records[1]["key"]
    with open(out / "B" / "results.csv") as f:
        assert [(r["row"], r["key"]) for r in csv.DictReader(f)] == [(r["row"], r["key"]) for r in records]


def test_g_s_only_data_settings_change_the_row_key_and_keep_g_n_s(tiny_dataset, priors, tmp_path):
    base = PRESETS["tiny"].experiment
    row = TABLES["B"].rows[0]
    plan = plan_row(base, row, tiny_dataset, tmp_path, priors)
    for change in ({"far_fraction": 0.0}, {"far_radius": 2.0}, {"sdf_points": 32}):
        other = plan_row(replace(base, data=replace(base.data, **change)), row, tiny_dataset, tmp_path, priors)
        assert other.key != plan.key and other.gn_key == plan.gn_key, change
    other = plan_row(replace(base, data=replace(base.data, image_size=64)), row, tiny_dataset, tmp_path, priors)
    assert other.gn_key != plan.gn_key  # G_N reads that one


def test_row_keys_follow_the_priors_content_not_their_folder_or_build_time(tiny_dataset, priors, tmp_path):
    """Priors rebuilt elsewhere (another folder, another build time in their metadata) keep the keys; priors
    with other content change them."""
    import torch

    base, row = PRESETS["tiny"].experiment, TABLES["B"].rows[0]
    plan = plan_row(base, row, tiny_dataset, tmp_path, priors)
    moved = shutil.copytree(priors, tmp_path / "elsewhere")
    for f in moved.glob("*_dit.prior"):
        data = torch.load(f, weights_only=True)
        data["metadata"] = {**data["metadata"], "seconds": 12345.6}
        torch.save(data, f)
        assert f.read_bytes() != (priors / f.name).read_bytes()
    again = plan_row(base, row, tiny_dataset, tmp_path, moved)
    assert (again.key, again.gn_key) == (plan.key, plan.gn_key)
    (f := next(moved.glob("*_dit.prior")))
    data = torch.load(f, weights_only=True)
    data["vertices"] = data["vertices"] * 1.01
    torch.save(data, f)
    other = plan_row(base, row, tiny_dataset, tmp_path, moved)
    assert other.key != plan.key and other.gn_key != plan.gn_key


def test_table_c_plans_one_g_n_per_prior_and_shares_table_b_s(bench_b, tiny_dataset, priors):
    """Table C's rows as planned (training them is what Table B's test already exercises): shape feature only,
    one G_N per prior method (G_N sees the rendered prior), the DIT row is Table B's I+S run."""
    out, b_records, _, _ = bench_b
    base = PRESETS["tiny"].experiment
    plans = [plan_row(base, row, tiny_dataset, out, priors) for row in TABLES["C"].rows]
    assert [p.experiment.data.prior_method for p in plans] == ["voxel", "deepsdf", "dit"]
    assert all(p.experiment.gs.model.use_shape and not p.experiment.gs.model.use_pose for p in plans)
    assert len({p.gn_key for p in plans}) == 3 and plans[2].gn_key == b_records[1]["gn_key"]
    assert not any(harness.reads_gn(p.experiment, PRESETS["tiny"].eval) for p in plans)  # so none trains a G_N
    (i_s,) = [r for r in TABLES["B"].rows if r.name == "I+S"]
    assert plans[2].key == plan_row(base, i_s, tiny_dataset, out, priors).key
    assert all(r.paper == {} for r in TABLES["C"].rows)  # the paper source lacks the table file (tables.py)


def test_table_f_reports_chord_per_category_from_table_b_s_run(bench_b, tiny_dataset, priors):
    out, b_records, _, _ = bench_b
    log: list[str] = []
    (record,) = run_table(TABLES["F"], tiny_dataset, out, "tiny", priors, progress=False, log=log.append)
    assert record["key"] == b_records[1]["key"] and _trained(log) == []  # the I+A+S+P row's run
    assert any("evaluation (gt pose): reusing" in line for line in log)
    with open(out / "F" / "results.csv") as f:
        lines = {line["row"]: line for line in csv.DictReader(f)}
    assert set(lines) == {"box", "bottle", "overall"}
    assert float(lines["bottle"]["paper_cd_est"]) == 19.86 and float(lines["box"]["paper_cd_est"]) == 15.5
    for c in ("box", "bottle"):
        assert float(lines[c]["cd_mm2"]) == pytest.approx(record["metrics"]["per_category"][c]["cd_mm2"])
        own = [s for s in record["samples"]["gt"] if s["category"] == c]  # the per-category prior and count
        assert int(lines[c]["samples"]) == len(own) >= 1
        assert float(lines[c]["prior_cd_mm2"]) == pytest.approx(np.mean([s["ref_cd_mm2"] for s in own]))
    assert sum(int(lines[c]["samples"]) for c in ("box", "bottle")) == int(lines["overall"]["samples"])


def test_bench_command_reuses_rows_and_draws_the_chart(bench_b, tiny_dataset, priors, capsys):
    out, _, _, _ = bench_b
    assert main(["bench", "--table", "b", "--data", str(tiny_dataset), "--out", str(out), "--preset", "tiny",
                 "--priors", str(priors), "--rows", ",".join(B_ROWS), "--no-progress"]) == 0
    text = capsys.readouterr().out
    assert text.count("done before") == 2 and ": training in " not in text and "| I+A+S+P |" in text
    assert Image.open(out / "B" / "chart.png").size[0] > 100


def test_table_e_row_trains_and_evaluates_on_true_maps_without_g_n(bench_b, tiny_dataset, priors):
    out = bench_b[0]
    logs: list[str] = []
    (record,) = run_table(TABLES["E"], tiny_dataset, out, "tiny", priors, progress=False, log=logs.append,
                          rows=["joint"])
    assert record["config"]["gs"]["model"]["appearance_maps"] == "joint"
    assert record["config"]["data"]["object_maps"] == "gt" and record["eval"]["object_maps"] == "gt"
    assert record["gn_key"] is None and not record["trained"]["gn"]  # true maps in and out: no G_N
    assert any("G_N: not needed" in line for line in logs) and not any("G_N gn-" in line for line in logs)
    assert math.isfinite(record["metrics"]["overall"]["cd_mm2"]) and record["metrics"]["samples"] == 2
    assert "| joint |" in (out / "E" / "table.md").read_text()


def test_rows_without_appearance_key_the_object_maps_out_and_the_others_keep_them(tiny_dataset, priors, tmp_path):
    """G_S without appearance never reads the maps: Table E's ``none`` is Table B's I+S+P run, while E's rows
    with maps do not share B's runs (they train on the true maps, B on G_N's)."""
    base, rows = PRESETS["tiny"].experiment, {**{f"B/{r.name}": r for r in TABLES["B"].rows},
                                              **{f"E/{r.name}": r for r in TABLES["E"].rows}}
    plans = {name: plan_row(base, row, tiny_dataset, tmp_path, priors) for name, row in rows.items()}
    assert plans["E/none"].experiment.data.object_maps == "gt"  # it still trains as configured
    assert plans["E/none"].key == plans["B/I+S+P"].key
    assert plans["E/separate"].key != plans["B/I+A+S+P"].key
    assert len({p.key for p in plans.values()}) == len(plans) - 1


def test_table_d_row_with_a_hand_surface_feature_trains_and_evaluates(bench_b, tiny_dataset, priors):
    (record,) = run_table(TABLES["D"], tiny_dataset, bench_b[0], "tiny", priors, progress=False, log=lambda _: None,
                          rows=["contactpose23"])
    assert record["config"]["gs"]["model"]["pose_feature"] == "contactpose23" and not record["trained"]["gn"]
    assert math.isfinite(record["metrics"]["overall"]["cd_mm2"]) and record["metrics"]["samples"] == 2


def test_presets_share_the_budget_rules():
    assert set(PRESETS) == {"tiny", "cpu", "paper"}
    assert PRESETS["cpu"].experiment.gs.train.epochs == 10 and PRESETS["cpu"].eval.limit == 64
    assert PRESETS["paper"].experiment.gs.train.epochs == 100 and PRESETS["paper"].experiment.gs.train.batch_size == 32


def test_table_a_adds_est_pose_with_the_shipped_preceding_network(bench_b, tiny_dataset, priors):
    """Table A's AlignSDF_C is Table B's I row: its runs and +GT.pose evaluation are reused, and only the +Est.pose
    evaluation (the shipped preceding network) runs; it reports MPJPE, zero under the true poses."""
    out, b_records, _, _ = bench_b
    logs: list[str] = []
    (record,) = run_table(TABLES["A"], tiny_dataset, out, "tiny", priors, progress=False, log=logs.append,
                          rows=["alignsdf_c"])
    assert record["key"] == b_records[0]["key"] and _trained(logs) == []
    assert any("evaluation (gt pose): reusing" in line for line in logs)
    assert any("evaluation (est pose): 2 test samples" in line for line in logs)
    gt, est = record["by_pose"]["gt"], record["by_pose"]["est"]
    assert gt == record["metrics"] and gt["overall"]["cd_mm2"] == pytest.approx(b_records[0]["metrics"]["overall"]["cd_mm2"])
    assert gt["overall"]["mpjpe_mm"] < 0.5 and est["overall"]["mpjpe_mm"] > 5  # the network's keypoints are off
    assert est["overall"]["cd_mm2"] != gt["overall"]["cd_mm2"] and est["samples"] == 2
    (eval_folder,) = [p for p in (out / "runs" / f"row-{record['key']}" / "eval").iterdir()
                      if json.loads((p / "metrics.json").read_text())["config"]["pose"] == "est"]
    assert len(json.loads((eval_folder / "metrics.json").read_text())["preceding_sha256"]) == 64
    with open(out / "A" / "results.csv") as f:
        (line,) = list(csv.DictReader(f))
    assert float(line["cd_mm2_est"]) == pytest.approx(est["overall"]["cd_mm2"])
    assert float(line["mpjpe_mm_est"]) == pytest.approx(est["overall"]["mpjpe_mm"])
    assert float(line["prior_cd_mm2_est"]) == pytest.approx(est["reference"]["cd_mm2"])
    assert float(line["paper_mpjpe_est"]) == 6.18
    md = (out / "A" / "table.md").read_text()
    assert "MPJPE (mm, +Est.pose)" in md and "CD (mm², +Est.pose)" in md and "paper MPJPE" in md
    logs.clear()  # rerun: nothing to do
    run_table(TABLES["A"], tiny_dataset, out, "tiny", priors, progress=False, log=logs.append, rows=["alignsdf_c"])
    assert any("done before" in line for line in logs)


def test_a_second_seed_trains_its_own_g_s(bench_b, tiny_dataset, priors):
    out, b_records, _, _ = bench_b
    logs: list[str] = []
    (record,) = run_table(TABLES["B"], tiny_dataset, out, "tiny", priors, progress=False, log=logs.append,
                          rows=["I"], seed=1)
    assert record["seeds"] == {"gn": 0, "gs": 1} and record["gn_key"] is None
    assert record["key"] != b_records[0]["key"] and not record["trained"]["gn"] and record["trained"]["gs"]
    assert (out / "rows" / "B-seed1-I.json").is_file() and (out / "B-seed1" / "table.md").is_file()
    assert "G_S seed 1" in (out / "B-seed1" / "table.md").read_text()
    assert json.loads((out / "rows" / "B-I.json").read_text())["key"] == b_records[0]["key"]  # seed 0 untouched


@pytest.mark.slow
def test_bench_command_runs_several_tables_in_one_process(bench_b, tiny_dataset, priors, capsys):
    out = bench_b[0]
    common = ["--data", str(tiny_dataset), "--out", str(out), "--preset", "tiny", "--priors", str(priors),
              "--no-progress"]
    assert main(["bench", "--table", "b,f", "--rows", "I", *common]) == 2
    assert "--rows selects rows of one table" in capsys.readouterr().err
    assert main(["bench", "--table", "B,X", *common]) == 2
    assert "no table 'X'" in capsys.readouterr().err
    assert main(["bench", "--table", "F,A", *common]) == 0  # of A, only ihoi_c (B's I+P) is new
    text = capsys.readouterr().out
    assert "[table F] wrote" in text and "[table A] wrote" in text
    assert (out / "F" / "chart.png").is_file() and Image.open(out / "A" / "chart.png").size[0] > 100



def test_table_f_on_an_oakink_copy_fits_the_prior_and_the_hand(bench_b, tiny_dataset, priors, tmp_path, capsys):
    """Table F evaluated on a fixture tree in OakInk-Image's layout (tests/data/test_oakink.py): its one test
    sample (a bottle) is reconstructed with the model trained on the tiny dataset; the prior is fitted to the
    object model and the hand to the true keypoints."""
    from chord.bench.public import PublicTestSet, open_loader
    from chord.hand import load_hand_model
    from chord.prior.base import prior_meshes
    from tests.data.test_oakink import make_oakink

    root = tmp_path / "OakInk"
    make_oakink(root, load_hand_model())
    out = bench_b[0]
    common = ["--data", str(tiny_dataset), "--out", str(out), "--preset", "tiny", "--priors", str(priors),
              "--no-progress"]
    assert main(["bench", "--table", "F", "--dataset", "oakink", *common]) == 2
    assert "needs --root" in capsys.readouterr().err
    assert main(["bench", "--table", "B", "--dataset", "oakink", "--root", str(root), *common]) == 2
    assert "only Table F" in capsys.readouterr().err
    assert main(["bench", "--table", "F", "--dataset", "oakink", "--root", str(root), *common]) == 0
    text = capsys.readouterr().out
    assert "evaluation (gt pose of oakink):" in text and ": training in " not in text
    with open(out / "F-oakink" / "results.csv") as f:
        lines = {line["row"]: line for line in csv.DictReader(f)}
    assert set(lines) == {"bottle", "overall"} and float(lines["bottle"]["paper_cd_est_oakink"]) == 34.37
    assert math.isfinite(float(lines["bottle"]["cd_mm2"])) and int(lines["bottle"]["samples"]) == 1
    record = json.loads((out / "rows" / "F-oakink-chord.json").read_text())
    assert record["eval"]["dataset"] == "oakink" and record["metrics"]["overall"]["mpjpe_mm"] < 2  # IK on true joints
    assert "the test split of oakink at" in (out / "F-oakink" / "table.md").read_text()
    # the prior's fitted pose: the cylinder's axis on the model's (both z), its centre on the model's box centre
    # (the loader centres OakInk's models on their boxes)
    ds = PublicTestSet(open_loader("oakink", root, ["bottle"], size=32),
                       prior_meshes(priors, "dit", ["bottle"]))
    T = ds.T_obj_prior("A16002", "bottle")
    assert abs(T[2, 2]) == 1 and np.allclose(T[:3, 3], ds.instance_mesh("A16002").bounds.mean(0), atol=1e-9)
    s = ds[0]
    assert np.allclose(s["T_cam_prior"].numpy(), s["T_cam_obj"].double().numpy() @ T)


def test_bench_spread_pairs_the_current_rows_and_leaves_stale_records_out(bench_b, tmp_path):
    import subprocess
    import sys
    from pathlib import Path

    out, records, _, _ = bench_b
    copy = tmp_path / "out"
    shutil.copytree(out, copy, symlinks=True)
    shutil.rmtree(copy / "runs")  # the records alone suffice (as when they are all a fresh machine has)
    stale = {**records[0], "key": "000000000000", "row": "I+S"}  # a record of an earlier preset
    (copy / "rows" / "B-I+S.json").write_text(json.dumps(stale))
    script = Path(__file__).resolve().parents[2] / "benchmarks" / "bench_spread.py"
    res = subprocess.run([sys.executable, str(script), "--out", str(copy), "--table", "B", "--boot", "200",
                          "--json", str(tmp_path / "spread.json")], capture_output=True, text=True, check=True)
    assert "left out, not in the table's current results.csv (an earlier preset or fix): B-I+S.json" in res.stdout
    spread = json.loads((tmp_path / "spread.json").read_text())
    assert list(spread["rows"]) == B_ROWS and spread["baseline"] == "I"
    full = spread["rows"]["I+A+S+P"]
    first = {r["row"]: r for r in records}
    assert full["cd_mm2"] == pytest.approx(first["I+A+S+P"]["metrics"]["overall"]["cd_mm2"])
    assert full["diff_vs_baseline"] == pytest.approx(full["cd_mm2"] - spread["rows"]["I"]["cd_mm2"])
    assert full["diff_ci95"][0] <= full["diff_vs_baseline"] <= full["diff_ci95"][1]
