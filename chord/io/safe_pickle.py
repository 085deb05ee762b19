"""Reading pickles from untrusted files through an allow-list unpickler.

Dataset annotations (OakInk, HO3D, ObMan) are pickles. A plain ``pickle.load`` runs any
code a file names, so chord resolves only the globals those files legitimately reference:
numpy arrays, dtypes and scalars, ``collections.OrderedDict``, a few builtins, and torch
tensors (OakInk's ``general_info``), whose storage bytes are read by
``torch.load(..., weights_only=True)``. Anything else raises :class:`UnsafePickleError`.
"""

from __future__ import annotations

import codecs
import collections
import io
import pickle
from pathlib import Path
from typing import Any

import numpy as np


class UnsafePickleError(pickle.UnpicklingError):
    """The pickle references a global outside the allow-list."""


def _load_storage_from_bytes(b: bytes):
    import torch

    return torch.load(io.BytesIO(b), weights_only=True)


def _rebuild_tensor_v2(*args):
    from torch._utils import _rebuild_tensor_v2

    return _rebuild_tensor_v2(*args)


def _numpy_global(name: str):
    try:
        from numpy._core import multiarray
    except ImportError:  # numpy < 2
        from numpy.core import multiarray
    return getattr(multiarray, name)


_ALLOWED: dict[tuple[str, str], Any] = {
    ("numpy", "ndarray"): np.ndarray,
    ("numpy", "dtype"): np.dtype,
    ("_codecs", "encode"): codecs.encode,
    ("collections", "OrderedDict"): collections.OrderedDict,
    ("builtins", "set"): set,
    ("builtins", "frozenset"): frozenset,
    ("builtins", "slice"): slice,
    ("__builtin__", "set"): set,
    ("torch._utils", "_rebuild_tensor_v2"): _rebuild_tensor_v2,
    ("torch.storage", "_load_from_bytes"): _load_storage_from_bytes,
}
for _mod in ("numpy.core.multiarray", "numpy._core.multiarray"):
    _ALLOWED[(_mod, "_reconstruct")] = _numpy_global("_reconstruct")
    _ALLOWED[(_mod, "scalar")] = _numpy_global("scalar")


class AllowListUnpickler(pickle.Unpickler):
    """Unpickler that resolves only the allow-listed globals (plus ``extra``)."""

    def __init__(self, file, extra: dict[tuple[str, str], Any] | None = None, **kwargs):
        super().__init__(file, **kwargs)
        self._allowed = {**_ALLOWED, **(extra or {})}

    def find_class(self, module: str, name: str):
        try:
            return self._allowed[(module, name)]
        except KeyError:
            raise UnsafePickleError(f"refusing to load global {module}.{name}") from None


def load_pickle(path: str | Path, extra: dict[tuple[str, str], Any] | None = None) -> Any:
    """Load a pickle file safely.

    Args:
        path: the file.
        extra: additional ``(module, name) -> object`` entries to allow.
    Returns:
        The unpickled object. Python-2 pickles are read with ``encoding="latin1"``.
    Raises:
        FileNotFoundError naming the file; :class:`UnsafePickleError` for a disallowed
        global; ``ValueError`` naming the file when it is not a readable pickle.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such file")
    with open(path, "rb") as f:
        try:
            return AllowListUnpickler(f, extra=extra, encoding="latin1").load()
        except UnsafePickleError as e:
            raise UnsafePickleError(f"{path}: {e}") from None
        except (pickle.UnpicklingError, EOFError, ValueError, TypeError, AttributeError) as e:
            raise ValueError(f"{path}: not a readable pickle ({e})") from None
