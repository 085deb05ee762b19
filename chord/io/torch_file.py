"""Reading torch files safely: no code runs, damaged bytes are found, numbers are finite.

:func:`read_torch_file` is the one way chord reads a ``.pt`` / ``.ckpt`` / ``.prior`` file:
``torch.load(..., weights_only=True)`` (a file naming any global outside torch's allow-list
is refused, never run) after :func:`verify_zip` has checked the CRC-32 of every member of
the file's zip archive (torch itself does not: a flipped byte in the weights would load as a
wrong number). :func:`require_finite_tensors` refuses a network whose weights hold NaN or inf.
Every failure is one line naming the file.
"""

from __future__ import annotations

import pickle
import warnings
import zipfile
import zlib
from collections.abc import Mapping
from pathlib import Path

import numpy as np
import torch


def verify_zip(path: str | Path) -> None:
    """Check the CRC-32 of every member of a torch zip file (files of torch's legacy, non-zip format pass).

    Raises:
        ValueError: a member's bytes do not match their CRC-32, or the archive is damaged.
    """
    path = Path(path)
    if not zipfile.is_zipfile(path):
        return
    try:
        with zipfile.ZipFile(path) as z:
            bad = z.testzip()
    except (zipfile.BadZipFile, zlib.error, OSError, EOFError, ValueError, NotImplementedError) as e:
        raise ValueError(f"{path}: corrupt file (damaged archive: {' '.join(str(e).split())})") from None
    if bad is not None:
        raise ValueError(f"{path}: corrupt file (the bytes of {bad} do not match their CRC-32)")


def _one_line(e: Exception) -> str:
    """The informative line of a torch load error (torch's weights-only refusal runs to several paragraphs
    of advice around one line saying what it refused)."""
    kept = []
    for line in str(e).splitlines():
        line = " ".join(line.split())
        if "WeightsUnpickler error:" in line:
            line = line.split("WeightsUnpickler error:", 1)[1].strip()
        if line and not line.startswith(("Weights only load failed", "Check the documentation", "Please file an issue")):
            kept.append(line)
    return kept[0] if kept else (" ".join(str(e).split())[:200] or type(e).__name__)


def read_torch_file(path: str | Path, what: str):
    """``torch.load(path, weights_only=True)`` on the CPU after :func:`verify_zip`; any failure is a
    one-line ValueError naming the file.

    ``what`` says what the file should have been (``"chord prior file"``, ``"DIT checkpoint"``).
    """
    verify_zip(path)
    try:
        with warnings.catch_warnings():  # torch's note on the pickle protocol of a non-torch file
            warnings.simplefilter("ignore", UserWarning)
            return torch.load(path, map_location="cpu", weights_only=True)
    except Exception as e:  # torch raises several kinds for a bad file
        refused = isinstance(e, pickle.UnpicklingError) and "Weights only" in str(e)
        why = "refused to unpickle it" if refused else "unreadable"
        raise ValueError(f"{path}: not a readable {what} ({why}: {_one_line(e)})") from None


def require_finite_tensors(state: object, path: str | Path, prefix: str = "", allow_inf: bool = False) -> None:
    """Refuse weights (a state dict, or any tree of dicts and lists of tensors and arrays) holding NaN, or
    inf unless ``allow_inf`` (a state dict's buffers may hold infinite bounds, e.g. unbounded joint limits).

    Raises:
        ValueError: ``PATH: corrupt weights (N NaN or inf values of M in KEY)``, naming the first such tensor.
    """
    if isinstance(state, np.ndarray) and state.dtype.kind in "fc":
        state = torch.from_numpy(state)
    if isinstance(state, torch.Tensor):
        if torch.is_floating_point(state) or torch.is_complex(state):
            bad = int(torch.isnan(state).sum()) if allow_inf else int((~torch.isfinite(state)).sum())
            if bad:
                raise ValueError(f"{path}: corrupt weights ({bad} {'NaN' if allow_inf else 'NaN or inf'} values of "
                                 f"{state.numel()} in {prefix.rstrip('.') or 'the tensor'})")
    elif isinstance(state, Mapping):
        for k, v in state.items():
            require_finite_tensors(v, path, f"{prefix}{k}.", allow_inf)
    elif isinstance(state, (list, tuple)):
        for i, v in enumerate(state):
            require_finite_tensors(v, path, f"{prefix}{i}.", allow_inf)


def require_finite_network(net: torch.nn.Module, path: str | Path) -> torch.nn.Module:
    """Refuse a loaded network whose parameters hold NaN or inf (its buffers: NaN); returns it.

    Raises:
        ValueError: one line naming ``path`` and the first bad tensor.
    """
    require_finite_tensors(dict(net.named_parameters()), path)
    require_finite_tensors(dict(net.named_buffers()), path, allow_inf=True)
    return net
