"""Sharded generation (``--shard K/N``) and ``chord data merge``: byte-identical to one run."""

from __future__ import annotations

import json
import os
import shutil
from dataclasses import replace
from pathlib import Path

import pytest

from chord.cli import main
from chord.data import comic_format as fmt
from chord.data.check import check_dataset
from chord.data.generate import PRESETS, base_manifest, generate
from chord.data.shards import (
    Shard,
    generate_shard,
    merge,
    parse_shard,
    read_records,
    shard_instance_ids,
    write_record,
)

# The smallest dataset with 2 categories and 2 instances per shard of 2: the two categories
# whose meshes are cheapest to grasp, one grasp and one 32 px view each, very short grasp
# optimisations (tests/conftest.py's tiny_config takes about 4x as long).
SMALL = dict(categories=("box", "knife"), instances=2, grasps=1, views=1, res=32, sdf_points=200, seed=5,
             grasp_tries=1, supersample=1)
QUIET = dict(progress=False, log=lambda *_: None)


@pytest.fixture(scope="module")
def small_config():
    fast = PRESETS["fast"]
    grasp = replace(fast.grasp, approach_iters=2, close_iters=4, settle_iters=1, n_object_points=500)
    return replace(fast, grasp=grasp, **SMALL)


@pytest.fixture(scope="module")
def reference(tmp_path_factory, small_config) -> Path:
    """One ordinary run of the small config."""
    root = tmp_path_factory.mktemp("shards") / "single"
    generate(root, small_config, **QUIET)
    return root


@pytest.fixture(scope="module")
def shard_folders(tmp_path_factory, small_config) -> tuple[Path, Path]:
    """Shards 1/2 and 2/2 of the small config, each in its own folder."""
    base = tmp_path_factory.mktemp("shards")
    for k in (1, 2):
        generate_shard(base / f"part{k}", small_config, Shard(k, 2), **QUIET)
    return base / "part1", base / "part2"


def _data_files(root: Path) -> dict[str, bytes]:
    """Every file's bytes but the manifest's and the shard records'."""
    return {p.relative_to(root).as_posix(): p.read_bytes() for p in sorted(root.rglob("*"))
            if p.is_file() and p.name != "manifest.json" and p.relative_to(root).parts[0] != "shards"}


def _assert_same_dataset(root: Path, reference: Path) -> None:
    """All npz files and SHA256SUMS byte-identical; the manifests equal but for seconds_last_run."""
    got, want = _data_files(root), _data_files(reference)
    assert sorted(got) == sorted(want) and len(want) == 4 + 4 + 4 + 1
    assert [rel for rel in want if got[rel] != want[rel]] == []
    ours, theirs = (json.loads((r / "manifest.json").read_text()) for r in (root, reference))
    assert ours.keys() == theirs.keys()
    assert {k for k in ours if ours[k] != theirs[k]} <= {"seconds_last_run"}
    assert ours["status"] == "complete" and ours["splits"] == theirs["splits"]
    assert check_dataset(root).ok


def test_shards_deal_instances_round_robin(small_config):
    assert shard_instance_ids(small_config, Shard(1, 2)) == ["box-00000", "knife-00000"]
    assert shard_instance_ids(small_config, Shard(2, 2)) == ["box-00001", "knife-00001"]
    big = replace(small_config, categories=("mug", "box"), instances=5)
    assert shard_instance_ids(big, Shard(3, 4)) == ["mug-00002", "box-00001"]
    parts = [shard_instance_ids(big, Shard(k, 3)) for k in (1, 2, 3)]
    assert [len(p) for p in parts] == [4, 3, 3]
    assert sorted(sum(parts, [])) == sorted(f"{c}-{i:05d}" for c in ("mug", "box") for i in range(5))
    assert shard_instance_ids(big, Shard(11, 11)) == []  # more shards than instances: an empty one


def test_parse_shard():
    assert parse_shard("3/8") == Shard(3, 8) and parse_shard(" 1 / 2 ") == Shard(1, 2) and str(Shard(3, 8)) == "3/8"
    for bad in ("0/2", "3/2", "2", "a/b", "1/0", "-1/2", ""):
        with pytest.raises(ValueError, match=r"^--shard wants K/N with 1 <= K <= N, got '"):
            parse_shard(bad)


def test_separate_shard_folders_merge_into_the_single_run(reference, shard_folders, tmp_path, capsys):
    part1, part2 = shard_folders
    for part, k in ((part1, 1), (part2, 2)):
        (rec,) = read_records(part)
        assert rec.shard == Shard(k, 2) and rec.data["status"] == "complete"
        assert sorted(rec.data["files"]) == sorted(_data_files(part))  # only its own files, all recorded
        assert fmt.read_manifest(part)["status"] == "in progress"
    assert not (part1 / "samples" / "box-00001-g00-v00.npz").exists()
    out = tmp_path / "merged"
    assert main(["data", "merge", "--out", str(out), str(part1), str(part2)]) == 0
    assert "2 shards, 12 files (12 hard-linked, 0 copied, 0 already in place)" in capsys.readouterr().out
    _assert_same_dataset(out, reference)
    assert not (out / "shards").exists()
    assert os.path.samefile(out / "samples" / "box-00001-g00-v00.npz", part2 / "samples" / "box-00001-g00-v00.npz")
    merge(out, [part1, part2], log=lambda *_: None)  # again: every file kept
    copied = tmp_path / "copied"
    merge(copied, [part2, part1], link=False, log=lambda *_: None)
    assert not os.path.samefile(copied / "instances" / "box-00000.npz", part1 / "instances" / "box-00000.npz")
    _assert_same_dataset(copied, reference)


def test_shards_in_one_shared_folder_finalise_it(reference, small_config, tmp_path):
    shared = tmp_path / "shared"
    lines: list[str] = []
    generate_shard(shared, small_config, Shard(2, 2), progress=False, log=lines.append)
    assert "1 of 2 shards complete" in lines[-1]
    assert fmt.read_manifest(shared)["status"] == "in progress"
    generate_shard(shared, small_config, Shard(1, 2), progress=False, log=lines.append)
    assert "all 2 shards are: wrote" in lines[-1]  # the last shard to finish finalised the folder
    _assert_same_dataset(shared, reference)
    # had the last shard died before finalising: check says so, merge finalises in place
    (shared / "SHA256SUMS").unlink()
    fmt.write_json(shared / "manifest.json", base_manifest(small_config))
    problems = check_dataset(shared).problems
    assert "status is 'in progress', not 'complete' (shards: 2 of 2 complete: 1/2, 2/2;" in problems[0]
    assert main(["data", "merge", str(shared)]) == 0
    _assert_same_dataset(shared, reference)
    assert main(["data", "check", str(shared)]) == 0


def test_a_killed_shard_resumes(reference, shard_folders, small_config, tmp_path):
    part1, part2 = shard_folders
    killed = tmp_path / "killed"
    shutil.copytree(part1, killed)
    sample = killed / "samples" / "knife-00000-g00-v00.npz"
    sample.unlink()
    write_record(killed, small_config, Shard(1, 2))  # what a killed run leaves: its record in progress
    own_temp = killed / "samples" / ".knife-00000-g00-v00.npz.abcd1234.npz"
    other_temp = killed / "samples" / ".box-00001-g00-v00.npz.abcd1234.npz"  # shard 2 still writing it
    for temp in (own_temp, other_temp):
        temp.write_bytes(b"half a file")
    with pytest.raises(ValueError, match=r"shard 1/2 in .*killed is not complete \(status 'in progress'\)"):
        merge(tmp_path / "out", [killed, part2], log=lambda *_: None)
    lines: list[str] = []
    generate_shard(killed, small_config, Shard(1, 2), progress=False, log=lines.append)
    assert "(resuming: 1 samples on disk, 1 stale temporary files removed)" in lines[0]
    assert not own_temp.exists() and other_temp.exists()
    assert sample.read_bytes() == (reference / "samples" / sample.name).read_bytes()
    other_temp.unlink()
    merge(tmp_path / "out", [killed, part2], log=lambda *_: None)
    _assert_same_dataset(tmp_path / "out", reference)


def test_refusals(shard_folders, small_config, tmp_path, capsys):
    part1, part2 = shard_folders
    # another N, another config in a shard folder: refused before anything is written
    with pytest.raises(ValueError, match=r"holds shards of a 2-way split \(1-of-2.json\); this run asks for shard 1/3"):
        generate_shard(part1, small_config, Shard(1, 3), **QUIET)
    with pytest.raises(ValueError, match=r"the dataset in .*part1 was made with a different config \(seed: 5 -> 6\)"):
        generate_shard(part1, replace(small_config, seed=6), Shard(2, 2), **QUIET)
    assert [r.shard for r in read_records(part1)] == [Shard(1, 2)]
    # shards of different configs (this one is empty: 1 instance, 2 shards)
    other = tmp_path / "other"
    generate_shard(other, replace(small_config, categories=("box",), instances=1), Shard(2, 2), **QUIET)
    assert read_records(other)[0].data["files"] == {}
    with pytest.raises(ValueError, match=r"^shard 2/2 in .*other, unlike shard 1/2 in .*part1, was made with a "
                                         r"different config \(categories: \['box', 'knife'\] -> \['box'\]; "
                                         r"instances: 2 -> 1\)$"):
        merge(tmp_path / "out", [part1, other], log=lambda *_: None)
    with pytest.raises(ValueError, match=r"^missing shard 2/2 \(instances box-00001, knife-00001\)"):
        merge(tmp_path / "out", [part1], log=lambda *_: None)
    with pytest.raises(ValueError, match=r"shard 1/2 is in both .*part1 and .*again"):
        shutil.copytree(part1, tmp_path / "again")
        merge(tmp_path / "out", [part1, tmp_path / "again", part2], log=lambda *_: None)
    with pytest.raises(ValueError, match=r"holds no shard records"):
        merge(tmp_path / "out", [part1, tmp_path / "out"], log=lambda *_: None)
    # the command line: one-line errors, exit status 2
    assert main(["data", "generate", "--out", str(tmp_path / "x"), "--shard", "3/2"]) == 2
    assert capsys.readouterr().err == "chord: error: --shard wants K/N with 1 <= K <= N, got '3/2'\n"
    assert main(["data", "merge", str(part1), str(part2)]) == 2
    assert "without --out, name the one folder" in capsys.readouterr().err
    assert not (tmp_path / "x").exists()
