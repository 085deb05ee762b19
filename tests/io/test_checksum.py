"""Checksums of files and of value trees."""

from __future__ import annotations

import hashlib

import numpy as np
import pytest
import torch

from chord.io.checksum import content_sha256, sha256_file


def test_file_checksum_is_the_sha256_of_its_bytes(tmp_path):
    path = tmp_path / "f.bin"
    path.write_bytes(b"chord" * 300_000)  # more than one 1 MiB block
    assert sha256_file(path) == hashlib.sha256(b"chord" * 300_000).hexdigest()


def test_content_checksum_ignores_key_order_and_sees_every_value():
    tree = {"a": torch.arange(6, dtype=torch.float32).reshape(2, 3), "b": [1, 2.5, "x", None, True], "c": {"d": 0}}
    same = {"c": {"d": 0}, "b": [1, 2.5, "x", None, True], "a": torch.arange(6, dtype=torch.float32).reshape(2, 3)}
    assert content_sha256(tree) == content_sha256(same)
    assert content_sha256(tree) == content_sha256({**tree, "a": tree["a"].numpy()})  # tensor or array: its values
    changed = [
        {**tree, "a": tree["a"] + 1e-6},  # a value
        {**tree, "a": tree["a"].reshape(3, 2)},  # a shape
        {**tree, "a": tree["a"].double()},  # a dtype
        {**tree, "b": [1, 2.5, "x", None, 1]},  # True against 1
        {**tree, "b": (1, 2.5, "x", None, True)},  # a tuple against a list
        {**tree, "c": {"d": 0, "e": 0}},
    ]
    digests = {content_sha256(t) for t in changed}
    assert len(digests) == len(changed) and content_sha256(tree) not in digests
    assert content_sha256(np.zeros(3)[::2]) == content_sha256(np.zeros(2))  # strided views hash by value


def test_content_checksum_refuses_what_it_cannot_hash():
    with pytest.raises(TypeError, match="cannot hash a set"):
        content_sha256({"a": {1, 2}})
