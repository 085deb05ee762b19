"""File checksums."""

from __future__ import annotations

import hashlib
from pathlib import Path


def sha256_file(path: str | Path) -> str:
    """The hex SHA-256 of a file's bytes, read in 1 MiB blocks."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def content_sha256(obj: object) -> str:
    """The hex SHA-256 of a tree of plain containers (dicts, lists, tuples, tensors, arrays, numbers, strings).

    Canonical where ``torch.save`` is not: dict keys are sorted, and a tensor or array counts by its dtype,
    shape and bytes only, so the same values always give the same digest (a file's bytes also depend on its
    zip records and storage layout).
    """
    import numpy as np
    import torch

    h = hashlib.sha256()

    def feed(x: object) -> None:
        if isinstance(x, torch.Tensor):
            x = x.detach().cpu().contiguous().numpy()
        if isinstance(x, np.ndarray):
            h.update(f"array {x.dtype.str} {x.shape}|".encode())
            h.update(np.ascontiguousarray(x).tobytes())
        elif isinstance(x, dict):
            h.update(f"dict {len(x)}|".encode())
            for k in sorted(x, key=repr):
                feed(k)
                feed(x[k])
        elif isinstance(x, (list, tuple)):
            h.update(f"{type(x).__name__} {len(x)}|".encode())
            for v in x:
                feed(v)
        elif x is None or isinstance(x, (bool, int, float, str, np.generic)):
            h.update(f"{type(x).__name__} {x!r}|".encode())
        else:
            raise TypeError(f"content_sha256: cannot hash a {type(x).__name__}")

    feed(obj)
    return h.hexdigest()
