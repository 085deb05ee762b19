"""Fixtures of the hand tests: a MANO_RIGHT.pkl look-alike and a numpy MANO reference.

The fixture pickle has the structure of the official file: a Python 2 (protocol 2) pickle
of a dict with the real keys and shapes, numpy arrays pickled through
``numpy.core.multiarray._reconstruct``, py2 ``str`` opcodes for bytes and strings,
``chumpy.ch.Ch`` objects (with their ``__dict__`` state, a ``set`` inside), a
``chumpy.reordering.Select`` and a ``scipy.sparse.csc.csc_matrix`` -- all written by a
pickler that names these globals exactly, without chumpy or scipy installed. Values are
random (MANO itself is licensed).
"""

from __future__ import annotations

import pickle
import struct

import numpy as np
import pytest

V, F = 778, 1538


class FakeCh:
    def __init__(self, x):
        self.x = x
        self._dirty_vars = set()
        self._itr = None
        self._depends_on_deps = {}
        self._make_dense = False
        self._make_sparse = False


class FakeSelect(FakeCh):
    def __init__(self, a, idxs, preferred_shape):
        super().__init__(None)
        del self.x
        self.a, self.idxs, self.preferred_shape = a, idxs, preferred_shape


class FakeCsc:
    def __init__(self, dense):
        rows, cols = np.nonzero(dense.T)  # column-major order
        self._shape = dense.shape
        self.indices = cols.astype(np.int32)
        self.data = dense.T[rows, cols]
        counts = np.bincount(rows, minlength=dense.shape[1])
        self.indptr = np.concatenate([[0], np.cumsum(counts)]).astype(np.int32)
        self.maxprint = 50
        self.format = "csc"


GLOBAL_NAMES = {
    id(np._core.multiarray._reconstruct): ("numpy.core.multiarray", "_reconstruct"),
    id(np.ndarray): ("numpy", "ndarray"),
    id(np.dtype): ("numpy", "dtype"),
    id(set): ("__builtin__", "set"),
    id(FakeCh): ("chumpy.ch", "Ch"),
    id(FakeSelect): ("chumpy.reordering", "Select"),
    id(FakeCsc): ("scipy.sparse.csc", "csc_matrix"),
}


class Py2Pickler(pickle._Pickler):
    """Protocol-2 pickler that writes globals under given names and bytes/str as py2 str."""

    dispatch = dict(pickle._Pickler.dispatch)
    extra_globals: dict = {}

    def save_global(self, obj, name=None):
        names = GLOBAL_NAMES.get(id(obj)) or self.extra_globals.get(id(obj))
        if names is None:
            raise pickle.PicklingError(f"fixture pickler: unexpected global {obj!r}")
        module, qualname = names
        self.write(pickle.GLOBAL + module.encode() + b"\n" + qualname.encode() + b"\n")
        self.memoize(obj)

    def save_py2_str(self, obj):
        data = obj.encode("latin1") if isinstance(obj, str) else bytes(obj)
        if len(data) < 256:
            self.write(pickle.SHORT_BINSTRING + bytes([len(data)]) + data)
        else:
            self.write(pickle.BINSTRING + struct.pack("<i", len(data)) + data)
        self.memoize(obj)

    dispatch[bytes] = save_py2_str
    dispatch[str] = save_py2_str
    dispatch[type] = save_global
    dispatch[type(len)] = save_global  # builtin functions, e.g. numpy's _reconstruct


def tube_faces() -> np.ndarray:
    """MANO's face count and topology class: a disc (one 16-edge boundary loop), 778 vertices.

    48 rings of 16 vertices closed by a pole vertex at one end (769 vertices, 1520 faces),
    then 9 faces split in three (778 vertices, 1538 faces). Consistently oriented.
    """
    n, rings = 16, 48
    faces = []
    for r in range(rings - 1):
        for k in range(n):
            a, b = r * n + k, r * n + (k + 1) % n
            c, d = a + n, b + n
            faces += [(a, b, d), (a, d, c)]
    pole = rings * n
    last = (rings - 1) * n
    faces += [(last + k, last + (k + 1) % n, pole) for k in range(n)]
    faces = [list(f) for f in faces]
    next_vertex = pole + 1
    for i in range(9):
        a, b, c = faces[i * 50]
        m = next_vertex
        next_vertex += 1
        faces[i * 50] = [a, b, m]
        faces += [[b, c, m], [c, a, m]]
    out = np.array(faces, dtype=np.uint32)
    assert out.shape == (F, 3) and out.max() == V - 1
    return out


def random_mano_arrays(seed: int = 0) -> dict:
    """Random arrays with MANO's keys and shapes and plausible magnitudes."""
    rng = np.random.default_rng(seed)
    v_template = rng.normal(scale=0.03, size=(V, 3))
    weights = rng.random((V, 16)) ** 4
    weights /= weights.sum(1, keepdims=True)
    J_regressor = np.zeros((16, V))
    for j in range(16):
        idx = rng.choice(V, 20, replace=False)
        J_regressor[j, idx] = rng.random(20)
        J_regressor[j] /= J_regressor[j].sum()
    f = tube_faces()
    return {
        "v_template": v_template,
        "f": f,
        "weights": weights,
        "posedirs": rng.normal(scale=1e-3, size=(V, 3, 135)),
        "shapedirs": rng.normal(scale=5e-3, size=(V, 3, 10)),
        "J_regressor": J_regressor,
        "kintree_table": np.array([[4294967295, 0, 1, 2, 0, 4, 5, 0, 7, 8, 0, 10, 11, 0, 13, 14], list(range(16))], dtype=np.int64),
        "hands_components": np.linalg.qr(rng.normal(size=(45, 45)))[0],
        "hands_mean": rng.normal(scale=0.2, size=45),
        "hands_coeffs": rng.normal(size=(1554, 45)),
        "J": rng.normal(scale=0.03, size=(16, 3)),
        "bs_style": "lbs",
        "bs_type": "lrotmin",
    }


def write_mano_pickle(path, arrays: dict) -> None:
    """Write ``arrays`` with the official file's object structure."""
    d = dict(arrays)
    d["J_regressor"] = FakeCsc(arrays["J_regressor"])
    d["shapedirs"] = FakeSelect(
        FakeCh(arrays["shapedirs"].ravel()), np.arange(arrays["shapedirs"].size), arrays["shapedirs"].shape
    )
    d["J"] = FakeCh(arrays["J"])
    # the real kintree_table stores -1 as uint32 max; chord reads the parents row
    d["kintree_table"] = arrays["kintree_table"]
    with open(path, "wb") as fh:
        Py2Pickler(fh, protocol=2).dump(d)


def mano_reference(arrays: dict, pose: np.ndarray, betas: np.ndarray, transl: np.ndarray):
    """Independent numpy MANO: returns vertices (V,3) and joints (16,3) for one sample.

    pose: (16,3) full axis-angle; betas: (10,); transl: (3,).
    """

    def rodrigues(r):
        theta = np.linalg.norm(r)
        if theta < 1e-12:
            return np.eye(3)
        k = r / theta
        K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
        return np.eye(3) + np.sin(theta) * K + (1 - np.cos(theta)) * K @ K

    parents = [-1, 0, 1, 2, 0, 4, 5, 0, 7, 8, 0, 10, 11, 0, 13, 14]
    v_shaped = arrays["v_template"] + arrays["shapedirs"] @ betas
    J = arrays["J_regressor"] @ v_shaped
    Rs = [rodrigues(pose[j]) for j in range(16)]
    lrotmin = np.concatenate([(Rs[j] - np.eye(3)).ravel() for j in range(1, 16)])
    v_posed = v_shaped + arrays["posedirs"] @ lrotmin
    G = [None] * 16
    for j in range(16):
        local = np.eye(4)
        local[:3, :3] = Rs[j]
        local[:3, 3] = J[j] - (J[parents[j]] if parents[j] >= 0 else 0)
        G[j] = local if parents[j] < 0 else G[parents[j]] @ local
    verts = np.zeros_like(v_posed)
    for i in range(len(v_posed)):
        M = sum(arrays["weights"][i, j] * (G[j] @ np.block([[np.eye(3), -J[j][:, None]], [np.zeros((1, 3)), np.ones((1, 1))]])) for j in range(16))
        verts[i] = (M @ np.append(v_posed[i], 1.0))[:3]
    joints = np.stack([G[j][:3, 3] for j in range(16)])
    return verts + transl, joints + transl


@pytest.fixture(scope="session")
def mano_fixture(tmp_path_factory):
    """(path of a MANO_RIGHT.pkl look-alike, the arrays it holds)."""
    arrays = random_mano_arrays(0)
    path = tmp_path_factory.mktemp("mano") / "MANO_RIGHT.pkl"
    write_mano_pickle(path, arrays)
    return path, arrays
