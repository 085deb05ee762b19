import pickle

import numpy as np
import pytest
import torch

from chord.geometry.mesh import is_watertight
from chord.hand import load_hand_model
from chord.hand.mano import UnsafePickleError, safe_load_pickle

from .conftest import Py2Pickler, mano_reference


def _random_inputs(seed, n=3):
    g = torch.Generator().manual_seed(seed)
    pose = torch.randn(n, 16, 3, generator=g, dtype=torch.float64) * 0.5
    shape = torch.randn(n, 10, generator=g, dtype=torch.float64)
    transl = torch.randn(n, 3, generator=g, dtype=torch.float64) * 0.1
    return pose, shape, transl


def test_fixture_names_the_official_globals(mano_fixture):
    path, _ = mano_fixture
    import pickletools

    ops = [(op.name, arg) for op, arg, _ in pickletools.genops(path.read_bytes())]
    globals_used = {arg for name, arg in ops if name == "GLOBAL"}
    assert globals_used == {
        "numpy.core.multiarray _reconstruct",
        "numpy ndarray",
        "numpy dtype",
        "__builtin__ set",
        "chumpy.ch Ch",
        "chumpy.reordering Select",
        "scipy.sparse.csc csc_matrix",
    }
    assert any(name == "NEWOBJ" for name, _ in ops)


def test_mano_forward_matches_numpy_reference(mano_fixture):
    path, arrays = mano_fixture
    hand = load_hand_model("mano", path=path)
    assert hand.num_vertices == 778 and hand.backend == "mano"
    pose, shape, transl = _random_inputs(0)
    out = hand(pose.float(), shape.float(), transl.float())
    assert out.vertices.shape == (3, 778, 3) and out.joints.shape == (3, 21, 3) and out.transforms.shape == (3, 16, 4, 4)
    for b in range(3):
        verts, joints16 = mano_reference(arrays, pose[b].numpy(), shape[b].numpy(), transl[b].numpy())
        np.testing.assert_allclose(out.vertices[b].numpy(), verts, atol=2e-6)
        np.testing.assert_allclose(out.transforms[b, :, :3, 3].numpy(), joints16, atol=2e-6)
        tips = verts[[745, 317, 444, 556, 673]]
        expected21 = np.concatenate([joints16, tips])[list(hand.mano_tips_to_openpose)]
        np.testing.assert_allclose(out.joints[b].numpy(), expected21, atol=2e-6)


def test_mano_pca_and_hand_mean(mano_fixture):
    path, arrays = mano_fixture
    g = torch.Generator().manual_seed(1)
    coeffs = torch.randn(2, 6, generator=g, dtype=torch.float64)
    root = torch.randn(2, 3, generator=g, dtype=torch.float64) * 0.3
    comps = arrays["hands_components"][:6]
    for flat in (True, False):
        hand = load_hand_model("mano", path=path, use_pca=True, num_pca_comps=6, flat_hand_mean=flat)
        out = hand(torch.cat([root, coeffs], 1).float())
        fingers = coeffs.numpy() @ comps + (0 if flat else arrays["hands_mean"])
        full = np.concatenate([root.numpy(), fingers], 1).reshape(2, 16, 3)
        np.testing.assert_allclose(out.pose.numpy(), full, atol=1e-5)
        verts, _ = mano_reference(arrays, full[1], np.zeros(10), np.zeros(3))
        np.testing.assert_allclose(out.vertices[1].numpy(), verts, atol=2e-6)
    with pytest.raises(ValueError, match="expects 9"):
        hand(torch.zeros(1, 16, 3))


def test_mano_faces_closed_and_original_kept(mano_fixture):
    path, arrays = mano_fixture
    hand = load_hand_model("mano", path=path)
    faces = hand.faces.numpy()
    assert len(faces) == 1538 + 14  # a 16-edge wrist loop closed by a 14-triangle fan
    np.testing.assert_array_equal(faces[:1538], arrays["f"].astype(np.int64))
    assert is_watertight(faces)


def test_malicious_pickle_is_refused_and_nothing_runs(tmp_path):
    marker = tmp_path / "pwned"

    class Evil:
        def __reduce__(self):
            import os

            return (os.system, (f"touch {marker}",))

    import os

    path = tmp_path / "MANO_RIGHT.pkl"
    Py2Pickler.extra_globals = {id(os.system): ("posix", "system")}
    try:
        with open(path, "wb") as fh:
            Py2Pickler(fh, protocol=2).dump({"v_template": np.zeros((2, 3)), "evil": Evil()})
    finally:
        Py2Pickler.extra_globals = {}
    with pytest.raises(UnsafePickleError, match=r"posix\.system"):
        safe_load_pickle(path)
    with pytest.raises(UnsafePickleError, match="not in the MANO allow-list"):
        load_hand_model("mano", path=path)
    assert not marker.exists()


def test_other_globals_refused(tmp_path):
    path = tmp_path / "x.pkl"
    path.write_bytes(pickle.dumps({"a": print}, protocol=2))
    with pytest.raises(UnsafePickleError, match=r"__builtin__\.print"):
        safe_load_pickle(path)


def test_missing_file_and_not_mano(tmp_path):
    with pytest.raises(FileNotFoundError):
        load_hand_model("mano", path=tmp_path / "nope.pkl")
    path = tmp_path / "small.pkl"
    with open(path, "wb") as fh:
        Py2Pickler(fh, protocol=2).dump({"v_template": np.zeros((3, 3))})
    with pytest.raises(ValueError, match="missing keys"):
        load_hand_model("mano", path=path)
    with pytest.raises(TypeError, match="path="):
        load_hand_model("mano")
