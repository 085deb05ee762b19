"""Weights: a damaged, NaN or malicious network file is refused in one line naming it; a file given on the
command line has its SHA-256 printed and stored with the results; shipped files are checked against the
manifest."""

from __future__ import annotations

import json
import shutil
import zipfile

import pytest
import torch

from chord.io.weights import shipped_weights

from .conftest import one_error, run


def _run_folder(root, gn=None, gs=None):
    """A ``chord train chord`` run folder holding the shipped G_N and G_S (or the given files)."""
    for stage, name, given in (("gn", "chord-gn", gn), ("gs", "chord-gs", gs)):
        folder = root / stage / "checkpoints"
        folder.mkdir(parents=True)
        shutil.copyfile(given or shipped_weights(name), folder / "best.ckpt")
    return root


def _flipped(src, dest, n: int = 64):
    """A copy of a torch file with ``n`` bytes of its largest tensor flipped."""
    b = bytearray(src.read_bytes())
    with zipfile.ZipFile(src) as z:
        info = max(z.infolist(), key=lambda i: i.file_size)
    start = info.header_offset + 30 + len(info.filename) + len(info.extra) + info.file_size // 2
    b[start : start + n] = bytes(x ^ 0x5A for x in b[start : start + n])
    dest.write_bytes(bytes(b))
    return dest


def _nan_weights(src, dest):
    ck = torch.load(src, weights_only=True)
    ck["state_dict"] = {k: torch.full_like(v, float("nan")) if torch.is_floating_point(v) else v
                        for k, v in ck["state_dict"].items()}
    torch.save(ck, dest)
    return dest


class _Evil:
    def __reduce__(self):
        import os

        return (os.system, ("echo pwned > /dev/null",))


@pytest.mark.parametrize("damage, message", [
    (lambda src, dest: _flipped(src, dest), "corrupt file (the bytes of"),
    (_nan_weights, "corrupt weights ("),
    (lambda src, dest: torch.save({"state_dict": _Evil()}, dest) or dest, "refused to unpickle it"),
], ids=["flipped bytes", "nan", "malicious pickle"])
def test_a_bad_gn_is_refused_before_any_result(tmp_path, fault_dataset, capsys, damage, message):
    bad = damage(shipped_weights("chord-gn"), tmp_path / "gn.pt")
    run_dir = _run_folder(tmp_path / "run", gn=bad)
    out = tmp_path / "eval"
    code, _, err = run(["eval", "chord", "--data", fault_dataset, "--ckpt", run_dir, "--out", out, "--no-progress"],
                       capsys)
    assert code == 2
    one_error(err, str(run_dir / "gn" / "checkpoints" / "best.ckpt"), message)
    assert not out.exists()


def test_a_bad_preceding_network_is_refused(tmp_path, fault_dataset, capsys):
    bad = _flipped(shipped_weights("preceding"), tmp_path / "preceding.pt")
    code, _, err = run(["eval", "preceding", "--data", fault_dataset, "--ckpt", bad, "--out", tmp_path / "e",
                        "--no-progress"], capsys)
    assert code == 2
    one_error(err, str(bad), "corrupt file")
    assert f"chord: --ckpt {bad}: sha256 " in err  # what was given is named by its digest first


def test_a_corrupt_or_malicious_resume_checkpoint_is_one_line(tmp_path):
    from chord.engine.trainer import read_resume_epoch

    torch.save({"epoch": 1, "state_dict": _Evil()}, tmp_path / "evil.ckpt")
    with pytest.raises(ValueError, match="refused to unpickle") as e:
        read_resume_epoch(tmp_path / "evil.ckpt")
    assert "\n" not in str(e.value)
    torch.save({"epoch": 1, "state_dict": {"w": torch.tensor([float("nan")])}}, tmp_path / "nan.ckpt")
    with pytest.raises(ValueError, match="corrupt weights"):
        read_resume_epoch(tmp_path / "nan.ckpt")
    (tmp_path / "short.ckpt").write_bytes((tmp_path / "nan.ckpt").read_bytes()[:200])
    with pytest.raises(ValueError, match="short.ckpt"):
        read_resume_epoch(tmp_path / "short.ckpt")


def test_a_prior_with_nan_vertices_is_refused(tmp_path):
    import trimesh

    from chord.prior.base import read_prior_file, save_prior

    mesh = trimesh.creation.box()
    mesh.vertices[0] = float("nan")
    save_prior(tmp_path / "p.prior", "dit", "box", mesh, {}, {})
    with pytest.raises(ValueError, match="corrupt weights"):
        read_prior_file(tmp_path / "p.prior")


def test_a_changed_shipped_file_fails_its_manifest_check(tmp_path):
    from chord.io.weights import WEIGHTS_DIR, read_manifest

    for entry in read_manifest():
        shutil.copyfile(WEIGHTS_DIR / entry["file"], tmp_path / entry["file"])
    (tmp_path / "manifest.json").write_text((WEIGHTS_DIR / "manifest.json").read_text())
    gn = next(e for e in read_manifest() if e["name"] == "chord-gn")
    _flipped(WEIGHTS_DIR / gn["file"], tmp_path / gn["file"])
    with pytest.raises(ValueError, match="does not match the manifest"):
        shipped_weights("chord-gn", tmp_path)


def test_given_weights_are_hashed_printed_and_stored_and_a_reused_out_never_mixes_runs(tmp_path, fault_dataset,
                                                                                         capsys):
    from chord.io.checksum import sha256_file

    run_dir = _run_folder(tmp_path / "run")
    out = tmp_path / "eval"
    args = ["eval", "chord", "--data", fault_dataset, "--ckpt", run_dir, "--out", out, "--no-progress"]
    code, _, err = run(args, capsys)
    assert code == 0, err
    gn = run_dir / "gn" / "checkpoints" / "best.ckpt"
    assert f"chord: --ckpt {gn}: sha256 {sha256_file(gn)}" in err
    stored = json.loads((out / "metrics.json").read_text())["weights"]
    assert {(w["name"], w["sha256"]) for w in stored} >= {("chord-gn", sha256_file(gn))}
    # an earlier run's leftovers do not survive the next run into the same folder
    (out / "meshes" / "stale-from-an-earlier-run.obj").write_text("o stale\n")
    assert run(args, capsys)[0] == 0
    assert not (out / "meshes" / "stale-from-an-earlier-run.obj").exists() and (out / "metrics.json").is_file()
    assert not list(tmp_path.glob(".eval.*"))  # no temporary folder left
