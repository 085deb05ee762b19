"""The allow-list unpickler: what datasets legitimately pickle loads, nothing else runs."""

from __future__ import annotations

import collections
import pickle

import numpy as np
import pytest
import torch

from chord.io.safe_pickle import NUMPY_GLOBALS, UnsafePickleError, load_pickle


def test_numpy_torch_and_containers_round_trip(tmp_path):
    data = {
        "a": np.arange(6, dtype=np.float32).reshape(2, 3),
        "s": np.float64(2.5),
        "t": torch.tensor([[1.0, 2.0]], dtype=torch.float64)[:, 1:],
        "o": collections.OrderedDict(k={1, 2}),
    }
    for protocol in (2, 4):
        path = tmp_path / f"p{protocol}.pkl"
        path.write_bytes(pickle.dumps(data, protocol=protocol))
        back = load_pickle(path)
        assert np.array_equal(back["a"], data["a"]) and back["a"].dtype == np.float32
        assert back["s"] == 2.5 and torch.equal(back["t"], data["t"]) and back["o"]["k"] == {1, 2}


def test_code_execution_and_other_lists_are_refused(tmp_path):
    marker = tmp_path / "ran"

    class Evil:
        def __reduce__(self):
            import os

            return (os.system, (f"touch {marker}",))

    path = tmp_path / "evil.pkl"
    path.write_bytes(pickle.dumps({"x": Evil()}))
    with pytest.raises(UnsafePickleError, match=r"evil.pkl: refusing to unpickle: it references posix\.system"):
        load_pickle(path)
    assert not marker.exists()
    tensors = tmp_path / "t.pkl"
    tensors.write_bytes(pickle.dumps(torch.zeros(2)))
    with pytest.raises(UnsafePickleError, match="not in the numpy-only list"):
        load_pickle(tensors, NUMPY_GLOBALS, "numpy-only list")
    sub = tmp_path / "matrix.pkl"
    sub.write_bytes(pickle.dumps(np.ma.masked_array([1, 2])))
    with pytest.raises(UnsafePickleError):
        load_pickle(sub)


def test_missing_and_garbage_files_name_the_file(tmp_path):
    with pytest.raises(FileNotFoundError, match="nope.pkl: no such file"):
        load_pickle(tmp_path / "nope.pkl")
    bad = tmp_path / "bad.pkl"
    bad.write_bytes(b"\x80\x04not a pickle")
    with pytest.raises(ValueError, match="bad.pkl: not a readable pickle"):
        load_pickle(bad)
