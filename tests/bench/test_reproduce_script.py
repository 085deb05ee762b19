"""``benchmarks/reproduce_tables.sh``: the order of its commands, the committed records put back into a fresh OUT, and
the tables and records archived, driven with a stand-in for ``chord`` that logs its calls."""

from __future__ import annotations

import os
import subprocess
from pathlib import Path

import pytest

SCRIPT = Path(__file__).resolve().parents[2] / "benchmarks" / "reproduce_tables.sh"

FAKE_CHORD = r"""#!/usr/bin/env bash
echo "$*" >> "$CALLS"
out=""; tables=""; prev=""; seed=""
for a in "$@"; do
    [[ $prev == --out ]] && out=$a; [[ $prev == --table ]] && tables=$a; [[ $prev == --seed ]] && seed=$a; prev=$a
done
if [[ $1 == bench ]]; then
    for t in ${tables//,/ }; do
        tag=$t${seed:+-seed$seed}
        mkdir -p "$out/$tag" && echo "$t" > "$out/$tag/table.md" && touch "$out/$tag/results.csv" "$out/$tag/chart.png"
        echo "{\"row\": \"$tag\"}" > "$out/rows/$tag-I.json"
    done
elif [[ $1 == prior ]]; then
    touch "$out"
fi
"""


@pytest.fixture
def fake(tmp_path):
    chord = tmp_path / "chord"
    chord.write_text(FAKE_CHORD)
    chord.chmod(0o755)
    results = tmp_path / "results"
    (results / "rows").mkdir(parents=True)
    (results / "rows" / "B-I+S.json").write_text('{"committed": true}')
    env = {**os.environ, "CHORD": str(chord), "OUT": str(tmp_path / "out"), "RESULTS": str(results),
           "PRIORS": str(tmp_path / "priors"), "CALLS": str(tmp_path / "calls.txt")}
    return tmp_path, env


def _run(env: dict, steps: str, *args: str) -> list[str]:
    subprocess.run(["bash", str(SCRIPT), *args], env={**env, "STEPS": steps}, check=True, capture_output=True,
                   text=True)
    return Path(env["CALLS"]).read_text().splitlines()


def test_tables_run_in_order_and_are_archived_with_their_records(fake):
    tmp, env = fake
    calls = _run(env, "main seed E C")
    assert [c.split(" --data")[0] for c in calls] == [
        "bench --table B --rows I,I+A+S+P", "bench --table B,A,F,D", "bench --table B --seed 1 --rows I,I+A+S+P",
        "bench --table E", "bench --table C"]
    assert all(f"--out {tmp / 'out'} --preset cpu" in c for c in calls)
    # the committed record went into the fresh OUT before the first bench, and stays
    assert (tmp / "out" / "rows" / "B-I+S.json").read_text() == '{"committed": true}'
    for tag in ("A", "B", "C", "D", "E", "F", "B-seed1"):
        assert sorted(p.name for p in (tmp / "results" / tag).iterdir()) == ["chart.png", "results.csv", "table.md"]
        assert (tmp / "results" / "rows" / f"{tag}-I.json").is_file()
    assert (tmp / "results" / "B-seed1" / "table.md").read_text() == "B\n"


def test_a_record_already_in_out_is_not_replaced_by_the_committed_one(fake):
    tmp, env = fake
    (tmp / "out" / "rows").mkdir(parents=True)
    (tmp / "out" / "rows" / "B-I+S.json").write_text('{"local": true}')
    _run(env, "seed")
    assert (tmp / "out" / "rows" / "B-I+S.json").read_text() == '{"local": true}'
    assert (tmp / "results" / "rows" / "B-I+S.json").read_text() == '{"local": true}'  # archived back


def test_priors_are_built_once_per_category_and_method(fake):
    tmp, env = fake
    calls = _run(env, "dit voxel")
    assert len(calls) == 12 and calls[0].startswith("prior build --category mug --method dit")
    assert sorted(p.name for p in (tmp / "priors").iterdir())[:2] == ["bottle_dit.prior", "bottle_voxel.prior"]
    assert len(_run(env, "dit voxel")) == 12  # a second run builds nothing (the log holds the first run's calls)


def test_the_default_steps_are_every_step_in_the_documented_order():
    import re

    text = SCRIPT.read_text()
    (default,) = re.findall(r'^STEPS=\$\{STEPS:-([^}]*)\}', text, re.M)
    (documented,) = re.findall(r'STEPS \(all: "([^"]*)"', text)
    used = re.findall(r'want (\w+)', text.split("want() {")[1])
    assert default.split() == documented.split() == list(dict.fromkeys(used))
    assert default.split().index("E") < default.split().index("deepsdf") < default.split().index("C")


def test_the_clean_mode_reuses_no_record_prior_or_data_and_refuses_folders_made_otherwise(fake):
    tmp, env = fake
    clean = {**env, "DATA": str(tmp / "clean" / "data"), "PRIORS": str(tmp / "clean" / "priors"),
             "OUT": str(tmp / "clean" / "out")}
    calls = _run(clean, "data dit main", "--clean")
    assert calls[0].startswith(f"data generate --out {tmp / 'clean' / 'data'}")  # the data made anew
    assert sum(c.startswith("prior build") for c in calls) == 6  # every DIT prior built
    assert [c.split(" --data")[0] for c in calls[7:]] == ["bench --table B --rows I,I+A+S+P", "bench --table B,A,F,D"]
    out = tmp / "clean" / "out"
    assert all(f"--out {out} " in c for c in calls[7:])
    # the committed record was not put into OUT: the benches saw only what they wrote themselves
    assert sorted(p.name for p in (out / "rows").iterdir()) == ["A-I.json", "B-I.json", "D-I.json", "F-I.json"]
    assert (out / ".reproduce-clean").is_file()
    assert len(_run(clean, "dit", "--clean")) == len(calls)  # the same command resumes the clean run: no rebuild
    # folders that a clean run did not make are refused, before anything runs
    (tmp / "out" / "rows").mkdir(parents=True)
    (tmp / "out" / "rows" / "B-I.json").write_text("{}")
    done = subprocess.run(["bash", str(SCRIPT), "--clean"], env={**env, "STEPS": "main"}, capture_output=True, text=True)
    assert done.returncode == 2 and f"{tmp / 'out'} exists and was not made by a clean run" in done.stderr
    assert len(Path(env["CALLS"]).read_text().splitlines()) == len(calls)


def test_the_help_names_both_modes_and_a_wrong_argument_is_refused():
    text = subprocess.run(["bash", str(SCRIPT), "--help"], capture_output=True, text=True, check=True).stdout
    assert "--clean    reuse nothing" in text and "(default)  reuse what is there" in text
    bad = subprocess.run(["bash", str(SCRIPT), "--cleen"], capture_output=True, text=True)
    assert bad.returncode == 2 and "unknown argument --cleen" in bad.stderr
