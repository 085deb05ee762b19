import numpy as np
import pytest

from chord.io.mesh import read_obj, write_obj
from tests.geometry.test_mesh import CUBE_F, CUBE_V


def test_obj_round_trip(tmp_path):
    path = write_obj(tmp_path / "cube.obj", CUBE_V * 0.1, CUBE_F)
    v, f = read_obj(path)
    np.testing.assert_allclose(v, CUBE_V * 0.1, atol=1e-6)
    np.testing.assert_array_equal(f, CUBE_F)
    assert not list(tmp_path.glob("*.tmp*")) and len(list(tmp_path.iterdir())) == 1


def test_obj_bad_input_leaves_existing_file(tmp_path):
    path = write_obj(tmp_path / "cube.obj", CUBE_V, CUBE_F)
    before = path.read_bytes()
    with pytest.raises(ValueError, match="out of range"):
        write_obj(path, CUBE_V, CUBE_F + 100)
    with pytest.raises(ValueError, match=".obj"):
        write_obj(tmp_path / "cube.ply", CUBE_V, CUBE_F)
    assert path.read_bytes() == before


def test_written_files_get_umask_permissions(tmp_path):
    import os

    umask = os.umask(0)
    os.umask(umask)
    path = write_obj(tmp_path / "cube.obj", CUBE_V, CUBE_F)
    assert path.stat().st_mode & 0o777 == 0o666 & ~umask
