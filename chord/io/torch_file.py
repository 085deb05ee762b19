"""Reading torch files safely."""

from __future__ import annotations

from pathlib import Path

import torch


def read_torch_file(path: str | Path, what: str):
    """``torch.load(path, weights_only=True)`` on the CPU; any failure is a ValueError naming the file.

    ``what`` says what the file should have been (``"chord prior file"``, ``"DIT checkpoint"``).
    """
    try:
        return torch.load(path, map_location="cpu", weights_only=True)
    except Exception as e:  # torch raises several kinds for a bad file
        raise ValueError(f"{path}: not a readable {what} ({type(e).__name__}: {e})") from None
