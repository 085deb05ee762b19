"""Reading pickles from untrusted files through an allow-list unpickler.

Dataset annotations (OakInk, HO3D, ObMan) and the MANO model file are pickles. A plain
``pickle.load`` runs any code a file names, so chord resolves only the globals such files
legitimately reference, from an allow-list given per file kind:

- :data:`NUMPY_GLOBALS`: numpy arrays (``_reconstruct`` only ever builds a plain
  ``numpy.ndarray``), dtypes, scalars, sets;
- :data:`DATASET_GLOBALS`: those plus ``collections.OrderedDict``, ``_codecs.encode``,
  slices and torch tensors (OakInk's ``general_info``), whose storage bytes are read by
  ``torch.load(..., weights_only=True)``.

Anything else, and any persistent id, raises :class:`UnsafePickleError` before it is
looked up or run.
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


def _numpy_multiarray(name: str):
    try:
        from numpy._core import multiarray
    except ImportError:  # numpy < 2
        from numpy.core import multiarray
    return getattr(multiarray, name)


def _safe_reconstruct(subtype, shape, dtype_code):
    if subtype is not np.ndarray:
        raise UnsafePickleError("numpy _reconstruct called with a type other than numpy.ndarray")
    return np.ndarray.__new__(np.ndarray, shape, dtype_code)


def _load_storage_from_bytes(b: bytes):
    import torch

    return torch.load(io.BytesIO(b), weights_only=True)


def _rebuild_tensor_v2(*args):
    from torch._utils import _rebuild_tensor_v2

    return _rebuild_tensor_v2(*args)


NUMPY_GLOBALS: dict[tuple[str, str], Any] = {
    ("numpy", "ndarray"): np.ndarray,
    ("numpy", "dtype"): np.dtype,
    ("builtins", "set"): set,
    ("__builtin__", "set"): set,
}
for _mod in ("numpy.core.multiarray", "numpy._core.multiarray"):
    NUMPY_GLOBALS[(_mod, "_reconstruct")] = _safe_reconstruct
    NUMPY_GLOBALS[(_mod, "scalar")] = _numpy_multiarray("scalar")

DATASET_GLOBALS: dict[tuple[str, str], Any] = {
    **NUMPY_GLOBALS,
    ("_codecs", "encode"): codecs.encode,
    ("collections", "OrderedDict"): collections.OrderedDict,
    ("builtins", "frozenset"): frozenset,
    ("builtins", "slice"): slice,
    ("torch._utils", "_rebuild_tensor_v2"): _rebuild_tensor_v2,
    ("torch.storage", "_load_from_bytes"): _load_storage_from_bytes,
}


class AllowListUnpickler(pickle.Unpickler):
    """Unpickler that resolves only the globals in ``allowed``; ``what`` names the list in errors."""

    def __init__(self, file, allowed: dict[tuple[str, str], Any], what: str = "allow-list", **kwargs):
        super().__init__(file, **kwargs)
        self._allowed = allowed
        self._what = what

    def find_class(self, module: str, name: str):
        try:
            return self._allowed[(module, name)]
        except KeyError:
            raise UnsafePickleError(
                f"refusing to unpickle: it references {module}.{name}, which is not in the {self._what}"
            ) from None

    def persistent_load(self, pid):
        raise UnsafePickleError("refusing to unpickle: persistent ids are not allowed")


def load_pickle(
    path: str | Path, allowed: dict[tuple[str, str], Any] | None = None, what: str = "allow-list"
) -> Any:
    """Load a pickle file safely.

    Args:
        path: the file.
        allowed: ``(module, name) -> object`` the file may reference (default
            :data:`DATASET_GLOBALS`).
        what: how errors name the allow-list.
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
            return AllowListUnpickler(f, DATASET_GLOBALS if allowed is None else allowed, what, encoding="latin1").load()
        except UnsafePickleError as e:
            raise UnsafePickleError(f"{path}: {e}") from None
        except (pickle.UnpicklingError, EOFError, ValueError, TypeError, AttributeError) as e:
            raise ValueError(f"{path}: not a readable pickle ({e})") from None
