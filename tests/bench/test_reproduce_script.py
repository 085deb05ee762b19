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


def _run(env: dict, steps: str) -> list[str]:
    subprocess.run(["bash", str(SCRIPT)], env={**env, "STEPS": steps}, check=True, capture_output=True, text=True)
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
