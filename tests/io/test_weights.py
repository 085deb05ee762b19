"""Shipped weights: the manifest's SHA-256 is checked before a file is used."""

from __future__ import annotations

import json

import pytest

from chord.io.checksum import sha256_file
from chord.io.weights import read_manifest, shipped_weights


def test_shipped_weights_check_the_sha256(tmp_path):
    (tmp_path / "net.ckpt").write_bytes(b"weights")
    manifest = {"weights": [{"name": "net", "file": "net.ckpt", "sha256": sha256_file(tmp_path / "net.ckpt")}]}
    (tmp_path / "manifest.json").write_text(json.dumps(manifest))
    assert shipped_weights("net", tmp_path) == tmp_path / "net.ckpt"
    assert [e["name"] for e in read_manifest(tmp_path)] == ["net"]
    with pytest.raises(FileNotFoundError, match=r"ships no 'other' weights \(shipped: \['net'\]\)"):
        shipped_weights("other", tmp_path)
    (tmp_path / "net.ckpt").write_bytes(b"tampered")
    with pytest.raises(ValueError, match=r"net.ckpt: SHA-256 .* does not match the manifest's"):
        shipped_weights("net", tmp_path)
    (tmp_path / "net.ckpt").unlink()
    with pytest.raises(FileNotFoundError, match="the manifest lists it but the file is missing"):
        shipped_weights("net", tmp_path)
    assert read_manifest(tmp_path / "nowhere") == []
    (tmp_path / "manifest.json").write_text("[1, 2]")
    with pytest.raises(ValueError, match="not a weights manifest"):
        read_manifest(tmp_path)
