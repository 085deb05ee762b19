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


def test_rasterize_equals_a_per_pixel_brute_force_on_a_fine_and_a_coarse_mesh():
    import trimesh

    from chord.viz.raster import rasterize

    K = np.array([[60.0, 0, 20], [0, 60.0, 16], [0, 0, 1]])
    fine = trimesh.creation.icosphere(subdivisions=3, radius=0.05)  # faces of a pixel or two: the vectorised path
    coarse = trimesh.creation.box(extents=[0.25, 0.12, 0.02])  # faces wider than every window: the loop
    fine.apply_translation([-0.02, 0.0, 0.3])
    coarse.apply_translation([0.03, 0.01, 0.34])
    mesh = trimesh.util.concatenate([fine, coarse])
    v, f = mesh.vertices, mesh.faces
    depth, face_id = rasterize(v, f, K, 32, 40)
    uv = (v @ K.T)[:, :2] / v[:, 2:]
    want_d, want_f = np.full((32, 40), np.inf), np.full((32, 40), -1)
    a, b, c = uv[f][:, 0], uv[f][:, 1], uv[f][:, 2]
    area = (b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0])
    for y in range(32):  # every pixel centre against every face: inside by barycentrics, nearest 1/z-interpolated z
        for x in range(40):
            px, py = x + 0.5, y + 0.5
            w0 = ((b[:, 0] - px) * (c[:, 1] - py) - (b[:, 1] - py) * (c[:, 0] - px)) / area
            w1 = ((c[:, 0] - px) * (a[:, 1] - py) - (c[:, 1] - py) * (a[:, 0] - px)) / area
            w = np.stack([w0, w1, 1 - w0 - w1], axis=1)
            hit = np.where((w >= 0).all(1))[0]
            if len(hit):
                zz = 1 / (w[hit] / v[f[hit], 2]).sum(1)
                k = np.argmin(zz)  # the first of equal depths, as the rasteriser
                want_d[y, x], want_f[y, x] = zz[k], hit[k]
    assert (face_id >= 0).sum() > 300 and np.isin(face_id, np.arange(len(fine.faces))).any()
    assert (face_id >= len(fine.faces)).any()  # both paths drew
    assert np.array_equal(face_id, want_f) and np.allclose(depth, want_d)
