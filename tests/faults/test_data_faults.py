"""Data integrity: a resume trusts no file it cannot verify, readers name a corrupt sample, `data check`
validates content, and a failed merge leaves nothing behind."""

from __future__ import annotations

import json

import numpy as np
import pytest

from chord.data import comic_format as fmt
from chord.data.check import check_dataset

from .conftest import copy_of, data_files, one_error, run

SAMPLE = "samples/box-00001-g00-v00.npz"  # the test split's sample


def _generate(root, config_file, capsys, *extra):
    return run(["data", "generate", "--out", root, "--preset", "fast", "--config", config_file, "--no-progress",
                *extra], capsys)


def _resave(path, **changes):
    d = dict(np.load(path))
    d.update(changes)
    np.savez_compressed(path, **d)


def _assert_regenerated(dataset, pristine) -> None:
    """The damaged sample was made again: its views and hand as the original's (the generator's seeds), the
    damage gone, and the dataset's new SHA256SUMS vouching for the new file (``data check`` passes)."""
    new, old = fmt.read_sample(dataset / SAMPLE), fmt.read_sample(pristine / SAMPLE)
    for key in ("T_cam_obj", "K", "K_full", "hand_pose", "joints_cam", "obj_mask", "hand_mask"):
        assert np.array_equal(new[key], old[key]), key
    assert new["rgb"].any()
    assert check_dataset(dataset).ok


def _flip(path, n: int = 64) -> None:
    """Damage ``n`` bytes in the middle of a file (inside a compressed array)."""
    b = bytearray(path.read_bytes())
    mid = len(b) // 2
    b[mid : mid + n] = bytes(x ^ 0xFF for x in b[mid : mid + n])
    path.write_bytes(bytes(b))


def test_a_rerun_regenerates_an_edited_sample_instead_of_approving_it(dataset, fault_dataset, fault_config_file, capsys):
    path = dataset / SAMPLE
    d = np.load(path)
    T = d["T_cam_obj"].copy()
    T[0, 3] += 0.5  # object moved 0.5 m
    _resave(path, rgb=np.zeros_like(d["rgb"]), T_cam_obj=T)  # and a black image
    code, out, _ = _generate(dataset, fault_config_file, capsys)
    assert code == 0
    assert f"{SAMPLE} does not match its recorded SHA-256 (changed or corrupt): deleted, regenerating it" in out
    _assert_regenerated(dataset, fault_dataset)


def test_a_resume_without_recorded_sums_regenerates_a_truncated_file(dataset, fault_dataset, fault_config_file,
                                                                      capsys):
    # an interrupted first run: no SHA256SUMS, no complete shard records yet
    (dataset / "SHA256SUMS").unlink()
    for rec in (dataset / "shards").glob("*.json"):
        rec.unlink()
    (dataset / SAMPLE).write_bytes((dataset / SAMPLE).read_bytes()[:300])
    code, out, _ = _generate(dataset, fault_config_file, capsys)
    assert code == 0 and f"{SAMPLE} cannot be trusted (corrupt sample box-00001-g00-v00" in out
    _assert_regenerated(dataset, fault_dataset)


def test_a_shard_rerun_verifies_its_record(dataset, fault_dataset, fault_config_file, capsys):
    _flip(dataset / SAMPLE)
    (dataset / "SHA256SUMS").unlink()  # only the shard's own record vouches for the file
    code, out, _ = _generate(dataset, fault_config_file, capsys, "--shard", "2/2")
    assert code == 0 and f"{SAMPLE} does not match its recorded SHA-256" in out
    _assert_regenerated(dataset, fault_dataset)


def test_changed_checksum_records_are_refused(dataset, fault_config_file, capsys):
    sums = dataset / "SHA256SUMS"
    sums.write_text(sums.read_text().replace("a", "b", 1))
    before = data_files(dataset)
    code, _, err = _generate(dataset, fault_config_file, capsys)
    assert code == 2
    one_error(err, "SHA256SUMS: does not match the checksum manifest.json records")
    assert data_files(dataset) == before  # nothing deleted, nothing approved


def test_a_corrupt_compressed_array_is_named_by_every_reader(dataset, tmp_path, capsys):
    _flip(dataset / SAMPLE)
    code, out, err = run(["data", "check", dataset], capsys)
    assert code == 1 and "problem: corrupt sample box-00001-g00-v00 (" in out
    one_error(err, "problem(s)")
    code, _, err = run(["data", "show", dataset, "--split", "test", "-n", "1", "--out", tmp_path / "s.png"], capsys)
    assert code == 2 and not (tmp_path / "s.png").exists()
    one_error(err, "corrupt sample box-00001-g00-v00")
    from chord.data.comic import ComicDataset

    with pytest.raises(ValueError, match="corrupt sample box-00001-g00-v00"):
        ComicDataset(dataset, "test")[0]


@pytest.mark.parametrize("change, problem", [
    (lambda d: {"K": np.where(np.eye(3, dtype=bool), np.nan, d["K"])}, "K: 3 of 9 values are NaN or inf"),
    (lambda d: {"joints_cam": d["joints_cam"] * np.nan}, "joints_cam: 63 of 63 values are NaN or inf"),
    (lambda d: {"hand_verts_cam": np.full_like(d["hand_verts_cam"], np.inf)}, "hand_verts_cam:"),
    (lambda d: {"T_cam_obj": np.diag([1.0, 1.0, -1.0, 1.0]) @ d["T_cam_obj"]}, "T_cam_obj rotation: not a proper rotation"),
    (lambda d: {"T_cam_obj": d["T_cam_obj"] * np.array([[1], [1], [-1], [1]]) * np.array([1, 1, 1, 1])},
     "not a proper rotation"),
    (lambda d: {"K_full": d["K_full"] + np.array([[0, 0, 5000], [0, 0, 0], [0, 0, 0]])},
     "K_full: principal point"),
    (lambda d: {"K": d["K"] * np.array([[-1], [1], [1]])}, "K: the focal lengths must be positive"),
    (lambda d: {"obj_mask": ~d["obj_mask"]}, "obj_mask disagrees with obj_depth > 0"),
], ids=["nan K", "nan keypoints", "inf hand vertices", "reflection", "mirrored pose", "principal point", "focal",
        "mask"])
def test_data_check_validates_content_and_names_the_sample(dataset, capsys, change, problem):
    path = dataset / SAMPLE
    _resave(path, **change(dict(np.load(path))))
    code, out, err = run(["data", "check", dataset, "--no-checksums"], capsys)
    assert code == 1, out
    assert any(line.startswith(f"problem: {path}: ") and problem in line for line in out.splitlines()), out
    with pytest.raises(ValueError, match="corrupt sample box-00001-g00-v00"):
        fmt.read_sample(path, (640, 480))


def test_data_check_of_a_missing_folder_is_one_line_and_status_2(tmp_path, capsys):
    code, _, err = run(["data", "check", tmp_path / "nowhere"], capsys)
    assert code == 2
    one_error(err, "nowhere: no such dataset folder")


def test_a_failed_merge_leaves_no_partial_output(dataset, tmp_path, capsys):
    _flip(dataset / SAMPLE)
    out = tmp_path / "merged"
    code, _, err = run(["data", "merge", dataset, "--out", out], capsys)
    assert code == 2
    one_error(err, f"{dataset / SAMPLE}: its SHA-256 differs from shard 2/2's record")
    assert not out.exists() or not any(p.is_file() for p in out.rglob("*"))


def test_a_merge_interrupted_while_placing_removes_what_it_placed(fault_dataset, tmp_path, monkeypatch):
    from chord.data import shards

    src = copy_of(fault_dataset, tmp_path / "src")
    real, calls = shards._place, []

    def failing(*args):
        calls.append(args)
        if len(calls) == 3:
            raise KeyboardInterrupt
        return real(*args)

    monkeypatch.setattr(shards, "_place", failing)
    out = tmp_path / "merged"
    with pytest.raises(KeyboardInterrupt):
        shards.merge(out, [src], log=lambda *_: None)
    assert not any(p.is_file() for p in out.rglob("*.npz"))
    assert json.loads((src / "manifest.json").read_text())["status"] == "complete"  # the source is untouched
