"""Exact MANO from a user-supplied ``MANO_RIGHT.pkl``, read without chumpy.

The official file is a Python 2 pickle whose values are numpy arrays, chumpy objects
(``chumpy.ch.Ch``, ``chumpy.reordering.Select``) and a scipy ``csc_matrix``. It is read
by chord's allow-list unpickler (``chord.io.safe_pickle``) with :data:`MANO_GLOBALS`,
which resolves only these globals:

    numpy.core.multiarray._reconstruct, numpy.ndarray, numpy.dtype, builtins.set,
    chumpy.ch.Ch, chumpy.reordering.Select, scipy.sparse.csc.csc_matrix

(``numpy._core.multiarray`` and ``scipy.sparse._csc`` / ``scipy.sparse`` are accepted as
the same names under their newer module paths). The chumpy and scipy classes are replaced
by inert stand-ins that only store their pickled state; they are converted to numpy
arrays afterwards. Any other global (``os.system``, ``builtins.eval``, ...) makes the load
fail with :class:`UnsafePickleError` before anything it names is looked up or run.

Skinning follows MANO (Romero et al. 2017): shape blend shapes, pose blend shapes on
``R(theta_j) - I`` of joints 1..15 ("lrotmin"), joints from ``J_regressor`` applied to the
shaped template, LBS. Optional PCA pose space (``hands_components``) with or without the
hand mean (``flat_hand_mean``). Fingertips are vertices 745, 317, 444, 556, 673 (thumb,
index, middle, ring, little), the convention of manopth and OakInk. The faces are closed at
the wrist with a fan (no new vertex) so the mesh is watertight; ``faces[:1538]`` are
MANO's own.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from chord.geometry.mesh import close_holes
from chord.hand.model import HandModel
from chord.io.safe_pickle import NUMPY_GLOBALS, UnsafePickleError, load_pickle

__all__ = ["MANO_GLOBALS", "UnsafePickleError", "load_mano", "safe_load_pickle"]

MANO_TIP_VERTEX_IDS = (745, 317, 444, 556, 673)


class ChumpyStandIn:
    """Inert replacement of ``chumpy.ch.Ch``: keeps the pickled ``__dict__``."""

    def __setstate__(self, state):
        self.state = state


class SelectStandIn(ChumpyStandIn):
    """Inert replacement of ``chumpy.reordering.Select`` (``a.ravel()[idxs]``, reshaped)."""


class CscStandIn:
    """Inert replacement of ``scipy.sparse.csc_matrix``: keeps data/indices/indptr/shape."""

    def __setstate__(self, state):
        self.state = state


MANO_GLOBALS = {
    **NUMPY_GLOBALS,
    ("chumpy.ch", "Ch"): ChumpyStandIn,
    ("chumpy.reordering", "Select"): SelectStandIn,
    ("scipy.sparse.csc", "csc_matrix"): CscStandIn,
    ("scipy.sparse._csc", "csc_matrix"): CscStandIn,
    ("scipy.sparse", "csc_matrix"): CscStandIn,
}


def safe_load_pickle(path: str | Path) -> dict:
    """Read a MANO-style pickle through the allow-list unpickler (latin1 for Python 2 strings).

    Raises:
        UnsafePickleError: the file references a global outside the allow-list.
        FileNotFoundError: no such file.
    """
    data = load_pickle(path, MANO_GLOBALS, "MANO allow-list")
    if not isinstance(data, dict):
        raise ValueError(f"{path}: expected a dict at the top of the MANO pickle, got {type(data).__name__}")
    return data


def to_numpy(value) -> np.ndarray:
    """Resolve chumpy / scipy stand-ins (recursively) into numpy arrays."""
    if isinstance(value, SelectStandIn):
        s = value.state
        out = to_numpy(s["a"]).ravel()[np.asarray(s["idxs"]).ravel()]
        return out.reshape(s["preferred_shape"]) if "preferred_shape" in s else out
    if isinstance(value, ChumpyStandIn):
        return np.asarray(to_numpy(value.state["x"]))
    if isinstance(value, CscStandIn):
        s = value.state
        shape = tuple(s.get("_shape", s.get("shape")))
        data, indices, indptr = (np.asarray(s[k]) for k in ("data", "indices", "indptr"))
        dense = np.zeros(shape, dtype=np.float64)
        for col in range(shape[1]):
            rows = indices[indptr[col] : indptr[col + 1]]
            dense[rows, col] = data[indptr[col] : indptr[col + 1]]
        return dense
    return np.asarray(value)


REQUIRED_KEYS = ("v_template", "f", "weights", "posedirs", "shapedirs", "J_regressor", "kintree_table")


def load_mano(
    path: str | Path,
    use_pca: bool = False,
    num_pca_comps: int = 6,
    flat_hand_mean: bool = True,
) -> HandModel:
    """Build exact MANO from the user's ``MANO_RIGHT.pkl``.

    Args:
        path: the pickle file.
        use_pca: if True, ``pose`` is (B, 3 + num_pca_comps): root axis-angle + PCA coefficients.
        num_pca_comps: number of PCA components (1..45).
        flat_hand_mean: if False, ``hands_mean`` is added to the finger pose (zero pose = mean pose).
    Returns:
        :class:`HandModel` with backend ``"mano"``.
    """
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"MANO file not found: {path}")
    raw = safe_load_pickle(path)
    missing = [k for k in REQUIRED_KEYS if k not in raw]
    if missing:
        raise ValueError(f"{path} is not a MANO model file: missing keys {missing}")
    v_template = to_numpy(raw["v_template"]).astype(np.float64)
    V = v_template.shape[0]
    shapedirs = to_numpy(raw["shapedirs"]).astype(np.float64)
    J_regressor = to_numpy(raw["J_regressor"]).astype(np.float64)
    posedirs = to_numpy(raw["posedirs"]).astype(np.float64)
    kintree = to_numpy(raw["kintree_table"])
    parents = [int(p) for p in kintree[0]]
    expected = [-1, 0, 1, 2, 0, 4, 5, 0, 7, 8, 0, 10, 11, 0, 13, 14]
    if parents[1:] != expected[1:]:
        raise ValueError(f"{path}: kinematic tree {parents} is not MANO's")
    if shapedirs.shape != (V, 3, 10) or J_regressor.shape != (16, V) or posedirs.shape != (V, 3, 135):
        raise ValueError(f"{path}: unexpected array shapes for a MANO hand")
    faces = close_holes(to_numpy(raw["f"]).astype(np.int64))
    pca = None
    if use_pca:
        if not 1 <= num_pca_comps <= 45:
            raise ValueError(f"num_pca_comps must be in 1..45, got {num_pca_comps}")
        pca = torch.from_numpy(to_numpy(raw["hands_components"])[:num_pca_comps].astype(np.float64))
    mean = torch.from_numpy(to_numpy(raw["hands_mean"]).astype(np.float64)) if "hands_mean" in raw else None
    return HandModel(
        backend="mano",
        v_template=torch.from_numpy(v_template),
        faces=torch.from_numpy(faces),
        weights=torch.from_numpy(to_numpy(raw["weights"]).astype(np.float64)),
        shapedirs=torch.from_numpy(shapedirs),
        joint_template=torch.from_numpy(J_regressor @ v_template),
        joint_shapedirs=torch.from_numpy(np.einsum("jv,vck->jck", J_regressor, shapedirs)),
        tip_vertex_ids=torch.tensor(MANO_TIP_VERTEX_IDS),
        posedirs=torch.from_numpy(posedirs.reshape(V * 3, 135)),
        pca_components=pca,
        hands_mean=mean,
        flat_hand_mean=flat_hand_mean,
        metadata={"path": str(path)},
    )
