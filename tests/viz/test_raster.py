import numpy as np

from chord.geometry.camera import look_at
from chord.viz.raster import rasterize, shade_mesh
from tests.geometry.test_mesh import CUBE_F, CUBE_V


def test_rasterized_cube_depth_and_silhouette():
    # unit cube centred at the origin, camera at z=-3 looking at +z (OpenCV frame = world)
    v = CUBE_V - 0.5
    T = look_at(np.array([0.0, 0.0, -3.0]), np.zeros(3), up=np.array([0.0, -1.0, 0.0]))
    np.testing.assert_allclose(T[:3, :3], np.eye(3), atol=1e-12)
    K = np.array([[100.0, 0, 50], [0, 100.0, 50], [0, 0, 1]])
    v_cam = v @ T[:3, :3].T + T[:3, 3]
    depth, face = rasterize(v_cam, CUBE_F, K, 100, 100)
    assert depth[50, 50] == np.float64(depth[50, 50]) and abs(depth[50, 50] - 2.5) < 1e-9  # front face z = 2.5
    # silhouette: the front face spans u in 50 +- 100*0.5/2.5 = [30, 70]
    cols = np.where(np.isfinite(depth[50]))[0]
    assert cols.min() == 30 and cols.max() == 69
    assert (face[np.isfinite(depth)] >= 0).all() and (face[~np.isfinite(depth)] == -1).all()


def test_look_at_keeps_up_upwards():
    T = look_at(np.array([0.0, 0.0, 3.0]), np.zeros(3), up=np.array([0.0, 1.0, 0.0]))
    # world +y projects upwards (camera y points down); seen from +z, world +x is on the right
    np.testing.assert_allclose(T[:3, :3] @ np.array([0, 1.0, 0]), [0, -1, 0], atol=1e-12)
    np.testing.assert_allclose(T[:3, :3] @ np.array([1.0, 0, 0]), [1, 0, 0], atol=1e-12)
    assert np.isclose(np.linalg.det(T[:3, :3]), 1.0)


def test_shade_mesh_colours_only_the_object():
    v = CUBE_V - 0.5
    T = look_at(np.array([2.0, 1.5, -3.0]), np.zeros(3))
    K = np.array([[80.0, 0, 40], [0, 80.0, 40], [0, 0, 1]])
    img = shade_mesh(v, CUBE_F, T, K, 80, 80)
    assert img.shape == (80, 80, 3) and img.dtype == np.uint8
    assert (img[0, 0] == 255).all() and (img[40, 40] < 255).any()
