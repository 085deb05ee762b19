"""Shipped model weights: ``chord/weights/manifest.json`` lists each file with its SHA-256.

Manifest format::

    {"weights": [{"name": "preceding", "file": "preceding.ckpt", "sha256": "...", "config": {...},
                  "data_command": "...", "training": {"seconds": ..., "hardware": "..."},
                  "test_metrics": {...}}]}

:func:`shipped_weights` returns a file's path only after its checksum matches; the caller
then reads it with ``torch.load(..., weights_only=True)``.
"""

from __future__ import annotations

import json
from pathlib import Path

from chord.io.checksum import sha256_file

WEIGHTS_DIR = Path(__file__).resolve().parents[1] / "weights"


def read_manifest(directory: str | Path = WEIGHTS_DIR) -> list[dict]:
    """The manifest's entries (an empty list when chord ships no weights)."""
    path = Path(directory) / "manifest.json"
    if not path.is_file():
        return []
    try:
        entries = json.loads(path.read_text())["weights"]
    except (json.JSONDecodeError, KeyError, TypeError) as e:
        raise ValueError(f"{path}: not a weights manifest ({e})") from None
    return list(entries)


def shipped_weights(name: str, directory: str | Path = WEIGHTS_DIR) -> Path:
    """The path of the shipped weights ``name``, its SHA-256 checked against the manifest.

    Raises:
        FileNotFoundError: no such entry or file (the message lists what is shipped).
        ValueError: the file's checksum differs from the manifest's.
    """
    entries = {e["name"]: e for e in read_manifest(directory)}
    if name not in entries:
        raise FileNotFoundError(f"this chord ships no {name!r} weights (shipped: {sorted(entries) or 'none'})")
    entry = entries[name]
    path = Path(directory) / entry["file"]
    if not path.is_file():
        raise FileNotFoundError(f"{path}: the manifest lists it but the file is missing")
    actual = sha256_file(path)
    if actual != entry["sha256"]:
        raise ValueError(f"{path}: SHA-256 {actual[:16]}... does not match the manifest's {entry['sha256'][:16]}...; "
                         "the file is corrupt or was replaced")
    return path
