"""What a resumed ``chord data generate`` verifies before it trusts a file already on disk.

A run makes only what is missing, so a file it finds is approved as it is: a changed,
truncated or corrupt one would be hashed into ``SHA256SUMS`` and pass every later check.
:func:`verify_existing` therefore checks every existing data file of the run first:

- a file with a recorded SHA-256 (``SHA256SUMS`` of an earlier complete run, or the record of
  a complete shard in ``shards/``) must still have it;
- a file without one (made by an interrupted run) must be a readable npz whose arrays hold
  no NaN or inf (samples: the content rules of :func:`chord.data.comic_format.sample_problems`).

A file that fails is deleted, with one log line naming it and why, and the run regenerates it
(the generator is deterministic: the same bytes as the original). A ``SHA256SUMS`` that no
longer matches the checksum its manifest records is refused: the records themselves changed.
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable, Iterable
from pathlib import Path

import numpy as np

from chord.data import comic_format as fmt
from chord.io.checksum import sha256_file

SUMS = "SHA256SUMS"


def read_sums(path: Path) -> dict[str, str]:
    """``{relative path: sha256}`` of a ``sha256sum``-format file (``DIGEST  PATH`` lines).

    Raises:
        ValueError: a line that is not a digest and a path.
    """
    out = {}
    for n, line in enumerate(Path(path).read_text().splitlines(), 1):
        digest, sep, rel = line.partition("  ")
        if not sep or len(digest) != 64 or not rel:
            raise ValueError(f"{path}:{n}: not a 'SHA256  PATH' line")
        out[rel] = digest
    return out


def recorded_digests(root: Path) -> dict[str, str]:
    """Every SHA-256 recorded in ``root``: its ``SHA256SUMS`` and the file lists of its complete shard
    records (``shards/K-of-N.json``).

    Raises:
        ValueError: ``SHA256SUMS`` differs from the checksum the manifest records for it, or a
            shard record disagrees with it about a file.
    """
    root = Path(root)
    digests: dict[str, str] = {}
    sums = root / SUMS
    if sums.is_file():
        try:
            recorded = json.loads((root / "manifest.json").read_text()).get("sha256sums")
        except (OSError, ValueError, AttributeError):
            recorded = None
        if recorded is not None and recorded != sha256_file(sums):
            raise ValueError(f"{sums}: does not match the checksum manifest.json records for it (changed or "
                             f"corrupt), so the files cannot be verified: restore it, or generate into another --out")
        digests.update(read_sums(sums))
    shards = root / "shards"
    if shards.is_dir():
        for path in sorted(shards.glob("*.json")):
            try:
                rec = json.loads(path.read_text())
            except (OSError, ValueError):
                continue  # chord.data.shards.read_records reports unreadable records
            if not isinstance(rec, dict) or rec.get("status") != "complete":
                continue
            for rel, digest in dict(rec.get("files") or {}).items():
                if digests.setdefault(rel, digest) != digest:
                    raise ValueError(f"{path}: records another SHA-256 for {rel} than {SUMS}: the records "
                                     f"disagree; generate into another --out")
    return digests


def file_problem(path: Path) -> str | None:
    """Why a data file without a recorded checksum cannot be trusted (unreadable, NaN or inf, a sample's
    content), or None."""
    try:
        d = fmt.read_npz(path)
    except (FileNotFoundError, ValueError) as e:
        return str(e)
    if path.parent.name == "samples":
        missing = [k for k in (*fmt.SAMPLE_ARRAYS, *fmt.SAMPLE_STRINGS) if k not in d]
        if missing:
            return f"{path}: missing keys {missing}"
        problems = fmt.sample_problems({k: d[k] for k in fmt.SAMPLE_ARRAYS})
        return f"{path}: {problems[0]}" if problems else None
    for name, a in d.items():
        if a.dtype.kind == "f" and not np.isfinite(a).all():
            return f"{path}: {name} holds NaN or inf"
    return None


def verify_existing(root: Path, paths: Iterable[str], log: Callable[[str], None] = print,
                    prefix: str = "chord data generate") -> int:
    """Check every file of ``paths`` (relative to ``root``) that exists (see the module docstring); delete
    those that fail, logging one line each; returns how many were deleted.

    Raises:
        ValueError: the records themselves changed (:func:`recorded_digests`).
    """
    root = Path(root)
    digests = recorded_digests(root)
    deleted = 0
    for rel in paths:
        path = root / rel
        if not path.is_file():
            continue
        want = digests.get(rel)
        if want is not None:
            why = None if sha256_file(path) == want else "does not match its recorded SHA-256 (changed or corrupt)"
        else:
            problem = file_problem(path)
            why = None if problem is None else f"cannot be trusted ({problem})"
        if why is not None:
            os.remove(path)
            deleted += 1
            log(f"{prefix}: {rel} {why}: deleted, regenerating it")
    return deleted
