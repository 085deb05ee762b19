"""Depth / normal / mask maps: exact against the meshes and an independent rasteriser."""

from __future__ import annotations

import igl
import numpy as np
import pytest
import trimesh

from chord.geometry.camera import unproject_depth
from chord.render.maps import corner_normals, render_scene_maps, render_surface_maps
from chord.render.raycast import RayScene, camera_rays
from chord.viz.raster import rasterize

K = np.array([[320.0, 0.0, 64.0], [0.0, 300.0, 60.0], [0.0, 0.0, 1.0]])
H, W = 120, 128


def _sphere(centre, radius, subdivisions=4):
    m = trimesh.creation.icosphere(subdivisions=subdivisions, radius=radius)
    return m.vertices + np.asarray(centre), m.faces


def _box(centre, extents, angle=0.4):
    m = trimesh.creation.box(extents=extents)
    R = trimesh.transformations.rotation_matrix(angle, [0.3, 1.0, 0.2])[:3, :3]
    return m.vertices @ R.T + np.asarray(centre), m.faces


def test_depth_reprojects_onto_the_mesh():
    V, F = _box([0.01, -0.02, 0.5], [0.12, 0.08, 0.1])
    maps = render_surface_maps(V, F, K, H, W)
    pts, _ = unproject_depth(maps.depth, K)
    assert len(pts) > 2000
    d, _, _ = igl.point_mesh_squared_distance(pts, V, F)
    assert np.sqrt(d).max() < 1e-6  # metres: exact up to float32 storage


def test_mask_agrees_with_depth_and_with_an_independent_rasteriser():
    V, F = _sphere([0.0, 0.01, 0.45], 0.08)
    maps = render_surface_maps(V, F, K, H, W)
    assert np.array_equal(maps.mask, maps.depth > 0)
    assert np.array_equal(maps.mask, maps.face_id >= 0)
    ref_depth, ref_face = rasterize(V, F, K, H, W)
    ref_mask = np.isfinite(ref_depth)
    # the two methods may disagree only on pixel centres within rounding of an edge
    assert (maps.mask != ref_mask).sum() <= 2
    both = maps.mask & ref_mask
    assert np.abs(maps.depth[both] - ref_depth[both]).max() < 1e-6


def test_sphere_depth_and_normals_match_the_analytic_sphere():
    c, r = np.array([0.0, 0.0, 0.5]), 0.1
    V, F = _sphere(c, r, subdivisions=5)
    maps = render_surface_maps(V, F, K, H, W)
    pts, rc = unproject_depth(maps.depth, K)
    # points on the tessellated sphere are within the chord sagitta of the true sphere
    assert np.abs(np.linalg.norm(pts - c, axis=1) - r).max() < 2e-4
    n = maps.normal[rc[:, 0], rc[:, 1]]
    true_n = (pts - c) / np.linalg.norm(pts - c, axis=1, keepdims=True)
    assert np.allclose(np.linalg.norm(n, axis=1), 1.0, atol=1e-5)
    assert np.degrees(np.arccos(np.clip((n * true_n).sum(1), -1, 1))).max() < 1.0
    assert (n[:, 2] < 0).all()  # facing the camera (OpenCV: z forward)
    assert np.abs(maps.normal[~maps.mask]).max() == 0 and np.abs(maps.depth[~maps.mask]).max() == 0


def test_corner_normals_keep_box_creases_and_smooth_spheres():
    V, F = _box([0, 0, 0], [1, 2, 3], angle=0.0)
    cn = corner_normals(V, F)
    face_n = trimesh.Trimesh(V, F, process=False).face_normals
    assert np.allclose(cn, face_n[:, None, :], atol=1e-9)  # 90 degree creases stay sharp
    Vs, Fs = _sphere([0, 0, 0], 1.0)
    cs = corner_normals(Vs, Fs)
    radial = Vs[Fs] / np.linalg.norm(Vs[Fs], axis=-1, keepdims=True)
    assert np.degrees(np.arccos(np.clip((cs * radial).sum(-1), -1, 1))).max() < 0.5  # smooth: radial


def test_scene_maps_separate_and_together():
    obj = _sphere([0.0, 0.0, 0.6], 0.1)
    hand = _box([0.03, 0.0, 0.45], [0.06, 0.06, 0.02], angle=0.0)  # in front of the sphere
    maps = render_scene_maps({"object": obj, "hand": hand}, K, H, W)
    o, h = maps.layers["object"], maps.layers["hand"]
    alone = render_surface_maps(*obj, K, H, W)
    assert np.array_equal(o.mask, alone.mask) and np.array_equal(o.depth, alone.depth)  # occlusion ignored
    both = o.mask & h.mask
    assert both.sum() > 50
    assert (maps.visible[both] == 2).all()  # the hand is nearer there
    assert np.array_equal(maps.visible == 1, o.mask & ~h.mask)
    assert np.array_equal(maps.visible > 0, o.mask | h.mask)
    assert np.array_equal(maps.depth, np.where(h.mask, h.depth, o.depth))
    assert np.array_equal(maps.visible_mask("hand"), h.mask)


def test_raycast_reports_mesh_ids_and_misses():
    a = _box([0, 0, 5], [1, 1, 1], angle=0.0)
    b = _sphere([3, 0, 5], 1.0)
    empty = (np.zeros((0, 3)), np.zeros((0, 3), dtype=int))
    hits = RayScene([empty, a, b]).cast(np.zeros(3), np.array([[0, 0, 1.0], [0.6, 0, 1.0], [0, 1.0, 0]]))
    assert hits.mesh_id.tolist() == [1, 2, -1]
    assert hits.t[0] == pytest.approx(4.5, abs=1e-9)
    assert np.isinf(hits.t[2])
    assert np.allclose(hits.bary[:2].sum(1), 1.0)


def test_camera_rays_go_through_pixel_centres():
    rays = camera_rays(K, H, W)
    assert rays.shape == (H * W, 3) and np.allclose(rays[:, 2], 1.0)
    uv = (rays @ K.T)[:, :2]
    assert np.allclose(uv[0], [0.5, 0.5]) and np.allclose(uv[W + 2], [2.5, 1.5])


def test_mesh_behind_the_camera_renders_nothing():
    V, F = _sphere([0.0, 0.0, -0.5], 0.1)
    maps = render_surface_maps(V, F, K, H, W)
    assert not maps.mask.any()


def test_batched_views_in_the_world_frame_match_camera_frame_renders():
    from chord.geometry.camera import look_at
    from chord.render.maps import render_views

    obj = _box([0.0, 0.0, 0.0], [0.1, 0.06, 0.04], angle=0.3)
    hand = _sphere([0.05, 0.0, 0.02], 0.03)
    eyes = [[0.0, 0.1, 0.5], [0.4, -0.2, 0.1], [-0.3, 0.3, -0.3]]
    T = np.stack([look_at(np.array(e), np.zeros(3), np.array([0.0, 1.0, 0.1])) for e in eyes])
    batch = render_views({"object": obj, "hand": hand}, T, K, H, W)
    assert len(batch) == 3
    for Tb, maps in zip(T, batch, strict=True):
        cam = {n: (v @ Tb[:3, :3].T + Tb[:3, 3], f) for n, (v, f) in (("object", obj), ("hand", hand))}
        ref = render_scene_maps(cam, K, H, W)
        for name in ("object", "hand"):
            a, b = maps.layers[name], ref.layers[name]
            assert (a.mask != b.mask).sum() <= 2
            both = a.mask & b.mask
            assert both.sum() > 100
            assert np.abs(a.depth[both] - b.depth[both]).max() < 1e-6
            assert np.abs(a.normal[both] - b.normal[both]).max() < 1e-4
        assert (maps.visible != ref.visible).sum() <= 4


def test_camera_rays_of_some_pixels_are_those_of_the_whole_image():
    K_skew = np.array([[310.0, 2.5, 61.3], [0.0, 290.0, 47.9], [0.0, 0.0, 1.0]])
    full = camera_rays(K_skew, 40, 50)
    cols, rows = np.meshgrid(np.arange(50) + 0.5, np.arange(40) + 0.5)
    uv1 = np.stack([cols.ravel(), rows.ravel(), np.ones(2000)], axis=1)
    np.testing.assert_allclose(full, uv1 @ np.linalg.inv(K_skew).T, rtol=0, atol=1e-15)
    pixels = np.array([0, 7, 49, 50, 1999])
    np.testing.assert_array_equal(camera_rays(K_skew, 40, 50, pixels), full[pixels])
