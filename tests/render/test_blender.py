import json
import sys
from pathlib import Path

import numpy as np
import pytest
import trimesh
from scipy.ndimage import binary_dilation, binary_erosion

from chord.render import blender
from chord.render.appearance import Light, Look, Material, SolidTexture, post_process
from chord.render.blender import (
    blender_camera,
    blender_light,
    blender_python,
    render_linear_blender,
    render_rgb_blender,
    rotation_to_quaternion,
    subdivide,
    write_scene_spec,
)
from chord.render.maps import corner_normals, render_surface_maps
from chord.render.rgb import RenderMesh, render_linear

H = W = 64
K = np.array([[110.0, 0.0, 29.0], [0.0, 124.0, 35.5], [0.0, 0.0, 1.0]])  # fx != fy, off-centre


def plane(z=1.0, half=1.0):
    v = np.array([[-half, -half, z], [half, -half, z], [half, half, z], [-half, half, z]])
    return RenderMesh(v, np.array([[0, 1, 2], [0, 2, 3]]))


def flat_look(materials, lights=(), ambient=(0, 0, 0), bg=(0, 0, 0), h=H, w=W, seed=0):
    background = np.broadcast_to(np.array(bg, float), (h, w, 3))
    return Look(list(materials), list(lights), np.array(ambient, float), background, noise_seed=seed)


def lambert(albedo):
    return Material(np.array(albedo, float), roughness=0.5, metalness=0.0, specular=0.0)


def quat_rotate(q, v):
    """Rotate v by the unit quaternion q = (w, x, y, z): v + 2 w (u x v) + 2 u x (u x v)."""
    w, u = q[0], np.asarray(q[1:])
    return v + 2 * w * np.cross(u, v) + 2 * np.cross(u, np.cross(u, v))


# --------------------------------------------------------------------------- pure python


def cycles_project(cam, points_cv, height, width):
    """Pixel coordinates of OpenCV camera-frame points through a Blender camera, written out
    from Cycles' viewplane (intern/cycles/blender/camera.cpp, horizontal sensor fit): screen
    window [-a, a] x [-1, 1] shifted by 2 a shift, a = (W ax) / (H ay),
    tan(fov/2) = sensor / (2 lens a); the camera is OpenCV's turned 180 degrees about x."""
    a = (width * cam["pixel_aspect_x"]) / (height * cam["pixel_aspect_y"])
    left, right = -a + 2 * a * cam["shift_x"], a + 2 * a * cam["shift_x"]
    bottom, top = -1 + 2 * a * cam["shift_y"], 1 + 2 * a * cam["shift_y"]
    tan_half = 0.5 * cam["sensor_width"] / cam["lens"] / a
    X, Y, Z = points_cv.T
    xb, yb, zb = X, -Y, -Z  # Blender camera frame: looks down -z, +y up
    sx, sy = (xb / -zb) / tan_half, (yb / -zb) / tan_half
    u = (sx - left) / (right - left) * width
    v = height - (sy - bottom) / (top - bottom) * height  # raster rows counted from the top
    return np.stack([u, v], 1)


@pytest.mark.parametrize(
    "Kc, h, w",
    [
        (K, H, W),
        (np.array([[500.0, 0, 128.0], [0, 500.0, 128.0], [0, 0, 1]]), 256, 256),
        (np.array([[300.0, 0, 90.0], [0, 250.0, 140.0], [0, 0, 1]]), 240, 160),  # portrait, fy < fx
        (np.array([[620.0, 0, 350.0], [0, 700.0, 200.0], [0, 0, 1]]), 480, 640),
    ],
)
def test_blender_camera_projects_like_K(Kc, h, w):
    cam = blender_camera(Kc, h, w)
    assert min(cam["pixel_aspect_x"], cam["pixel_aspect_y"]) == 1.0 and cam["lens"] >= 1.0
    rng = np.random.default_rng(0)
    pts = np.column_stack([rng.uniform(-0.3, 0.3, (50, 2)), rng.uniform(0.3, 2.0, 50)])
    uv_k = pts @ Kc.T
    uv_k = uv_k[:, :2] / uv_k[:, 2:]
    np.testing.assert_allclose(cycles_project(cam, pts, h, w), uv_k, atol=1e-9)


def test_blender_camera_rejects_what_blender_cannot_do():
    skew = K.copy()
    skew[0, 1] = 0.5
    with pytest.raises(ValueError, match="no skew"):
        blender_camera(skew, H, W)
    with pytest.raises(ValueError, match="fx, fy > 0"):
        blender_camera(np.diag([-100.0, 100.0, 1.0]), H, W)
    with pytest.raises(ValueError, match="too wide"):
        blender_camera(np.diag([1.0, 1.0, 1.0]), H, W)  # lens = 36 / 64 mm


def test_rotation_to_quaternion_matches_matrix():
    from scipy.spatial.transform import Rotation

    mats = list(Rotation.random(200, random_state=1).as_matrix())
    mats += [Rotation.from_rotvec(np.pi * a).as_matrix() for a in np.eye(3)]  # w = 0 cases
    mats.append(np.eye(3))
    for R in mats:
        q = rotation_to_quaternion(R)
        assert abs(np.linalg.norm(q) - 1) < 1e-12 and q[0] >= 0
        np.testing.assert_allclose(np.stack([quat_rotate(q, e) for e in np.eye(3)], 1), R, atol=1e-12)


def test_blender_light_units_and_placement():
    d = np.array([0.3, -0.5, -0.8])
    sun = blender_light(Light("directional", [1.0, 0.9, 0.8], 1.5, direction=d, casts_shadows=False))
    assert sun["type"] == "SUN" and sun["use_shadow"] is False
    assert sun["energy"] == pytest.approx(np.pi * 1.5)  # white Lambert facing it: S / pi = 1.5
    assert sun["color"] == pytest.approx([1.0, 0.9, 0.8])
    # a Blender sun shines along its local -z: its local +z must point towards the light
    np.testing.assert_allclose(quat_rotate(np.array(sun["rotation_quaternion"]), [0, 0, 1]), d / np.linalg.norm(d),
                               atol=1e-12)
    point = blender_light(Light("point", np.ones(3), 0.25, position=[0.1, -0.2, 0.3]))
    assert point["type"] == "POINT" and point["use_shadow"] is True
    assert point["energy"] == pytest.approx(4 * np.pi**2 * 0.25)  # P / (4 pi^2 r^2) at r = 1 m: 0.25
    assert point["location"] == pytest.approx([0.1, -0.2, 0.3])


def test_subdivide_keeps_the_surface_and_interpolates_normals():
    mesh = trimesh.creation.icosphere(subdivisions=1, radius=0.1)
    v, f = mesh.vertices, mesh.faces
    n = corner_normals(v, f)
    v2, f2, n2 = subdivide(v, f, n)
    assert len(f2) == 4 * len(f) and len(v2) == len(v) + len(mesh.edges_unique)  # midpoints shared
    np.testing.assert_allclose(v2[: len(v)], v)

    def area(vv, ff):
        return np.linalg.norm(np.cross(vv[ff[:, 1]] - vv[ff[:, 0]], vv[ff[:, 2]] - vv[ff[:, 0]]), axis=1)

    np.testing.assert_allclose(area(v2, f2).reshape(4, -1).sum(0), area(v, f), rtol=1e-12)  # child k of face i: k*F+i
    # child 0 of face i is (a, mid(ab), mid(ca)): its corner normals are n_a and the normalised means
    a, b, c = n[:, 0], n[:, 1], n[:, 2]

    def unit(x):
        return x / np.linalg.norm(x, axis=1, keepdims=True)

    np.testing.assert_allclose(n2[: len(f), 0], a, atol=1e-12)
    np.testing.assert_allclose(n2[: len(f), 1], unit(a + b), atol=1e-12)
    np.testing.assert_allclose(n2[: len(f), 2], unit(c + a), atol=1e-12)
    np.testing.assert_allclose(v2[f2[: len(f), 1]], 0.5 * (v[f[:, 0]] + v[f[:, 1]]), atol=1e-15)


def test_write_scene_spec_bakes_albedo_in_the_local_frame(tmp_path, monkeypatch):
    monkeypatch.setattr(blender, "MAX_TEXTURE_SUBDIVISIONS", 0)
    sphere = trimesh.creation.icosphere(subdivisions=2, radius=0.05)
    T_cam_obj = np.eye(4)
    T_cam_obj[:3, :3] = trimesh.transformations.rotation_matrix(0.7, [0, 1, 1])[:3, :3]
    T_cam_obj[:3, 3] = [0.02, -0.01, 0.5]
    v_cam = sphere.vertices @ T_cam_obj[:3, :3].T + T_cam_obj[:3, 3]
    faces = np.vstack([sphere.faces, [[0, 0, 1]]])  # a degenerate face is dropped
    tex = SolidTexture("checker", [0.9, 0.1, 0.1], [0.1, 0.1, 0.9], scale=0.03, offset=[0.5, 0.5, 0.5])
    textured = Material(np.array([0.5, 0.5, 0.5]), roughness=0.3, metalness=0.2, specular=0.7, texture=tex)
    meshes = [RenderMesh(v_cam, faces, np.linalg.inv(T_cam_obj)), RenderMesh(np.zeros((0, 3)), np.zeros((0, 3), int)),
              plane()]
    lights = [Light("directional", np.ones(3), 1.2, direction=[0, -1, -1]), Light("point", np.ones(3), 0.3)]
    look = flat_look([textured, lambert([0.2, 0.3, 0.4]), lambert([0.6, 0.6, 0.6])], lights, ambient=(0.1, 0.2, 0.3),
                     seed=2**31 + 5)
    path = write_scene_spec(tmp_path, meshes, K, H, W, look, samples=7, denoise=True, threads=3)
    spec = json.loads(path.read_text())
    arrays = np.load(tmp_path / "meshes.npz")
    assert path == tmp_path / "scene.json"
    assert (spec["width"], spec["height"], spec["samples"], spec["seed"], spec["denoise"]) == (W, H, 7, 5, True)
    assert spec["threads"] == 3 and spec["format"] == "chord-blender-scene"
    assert spec["camera"] == pytest.approx(blender_camera(K, H, W))
    assert spec["world_color"] == pytest.approx([0.1, 0.2, 0.3])
    assert [lt["type"] for lt in spec["lights"]] == ["SUN", "POINT"]
    # the empty mesh is left out: spec mesh 1 is the plane
    assert len(spec["meshes"]) == 2 and sorted(arrays.files) == sorted(
        f"{k}_{i}" for k in ("vertices", "faces", "colors", "normals") for i in (0, 1))
    assert spec["meshes"][0] == pytest.approx({"roughness": 0.3, "metallic": 0.2, "specular_ior_level": 0.7})
    np.testing.assert_array_equal(arrays["faces_0"], sphere.faces)
    np.testing.assert_allclose(arrays["vertices_0"], v_cam, atol=1e-7)
    np.testing.assert_allclose(arrays["normals_0"], corner_normals(v_cam, sphere.faces).reshape(-1, 3), atol=1e-6)
    # the checker evaluated independently in the object frame (3 cm cubes, shifted half a cube)
    cell = np.floor(sphere.vertices / 0.03 + 0.5).astype(int).sum(1) & 1
    expected = np.where(cell[:, None] == 1, [0.1, 0.1, 0.9], [0.9, 0.1, 0.1])
    assert 0 < cell.sum() < len(cell)
    np.testing.assert_allclose(arrays["colors_0"], expected, atol=1e-6)
    np.testing.assert_allclose(arrays["colors_1"], np.full((4, 3), 0.6), atol=1e-7)


def test_write_scene_spec_subdivides_fine_textures(tmp_path):
    v = plane(half=0.01).vertices_cam  # 2 cm square, edges 2 and 2.8 cm
    fine = SolidTexture("stripes", [1.0, 1.0, 1.0], [0.0, 0.0, 0.0], scale=0.02)
    look = flat_look([Material(np.ones(3), texture=fine), lambert([1, 1, 1])])
    write_scene_spec(tmp_path, [(v, plane().faces), (v, plane().faces)], K, H, W, look)
    arrays = np.load(tmp_path / "meshes.npz")
    assert len(arrays["faces_0"]) == 2 * 16  # two 1-to-4 splits (the cap), plain mesh untouched
    assert len(arrays["faces_1"]) == 2
    # the colours are the stripes at the new vertices: period 2 cm along x, half white
    x = arrays["vertices_0"][:, 0].astype(float)
    np.testing.assert_allclose(arrays["colors_0"], fine.evaluate(arrays["vertices_0"].astype(float)), atol=1e-6)
    assert len(np.unique(x)) == 5 and arrays["colors_0"].min() < 0.1 < 0.9 < arrays["colors_0"].max()


def test_blender_python_explains_how_to_set_it_up(monkeypatch, tmp_path):
    monkeypatch.delenv(blender.ENV_VAR, raising=False)
    with pytest.raises(FileNotFoundError, match="CHORD_BLENDER_PYTHON.*setup_blender.sh"):
        blender_python()
    with pytest.raises(FileNotFoundError, match="no Blender Python configured"):
        render_rgb_blender([plane()], K, H, W, flat_look([lambert([1, 1, 1])]))
    missing = tmp_path / "nope" / "python"
    monkeypatch.setenv(blender.ENV_VAR, str(missing))
    with pytest.raises(FileNotFoundError, match=f"{missing} does not exist.*setup_blender.sh"):
        blender_python()
    # chord's own interpreter has no bpy (numpy 2): a ValueError naming it
    with pytest.raises(ValueError, match=f"{sys.executable} cannot import bpy.*No module named 'bpy'"):
        blender_python(sys.executable)
    not_python = tmp_path / "python"
    not_python.write_text("not a program")
    with pytest.raises(ValueError, match=f"{not_python} cannot be run"):
        blender_python(not_python)


def test_script_failures_surface_as_one_line_errors(tmp_path):
    write_scene_spec(tmp_path, [plane()], K, H, W, flat_look([lambert([1, 1, 1])]))
    with pytest.raises(RuntimeError, match=r"failed \(exit 1\): ModuleNotFoundError: No module named 'bpy'"):
        blender._run_blender(Path(sys.executable), tmp_path, timeout=60)
    with pytest.raises(TimeoutError, match="longer than 0.001 s"):
        blender._run_blender(Path(sys.executable), tmp_path, timeout=0.001)


def test_script_imports_only_stdlib_numpy_and_bpy():
    import ast

    tree = ast.parse(blender.SCRIPT.read_text())
    names = {a.name.split(".")[0] for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names}
    names |= {n.module.split(".")[0] for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)}
    assert names == {"json", "sys", "pathlib", "bpy", "numpy"}


# --------------------------------------------------------------------------- with Blender


def test_sphere_silhouette_matches_the_maps(bpy_python):
    sphere = trimesh.creation.icosphere(subdivisions=3, radius=0.05)
    centre = np.array([0.06, -0.045, 0.5])  # off-centre, with an off-centre principal point and fx != fy
    mesh = RenderMesh(sphere.vertices + centre, sphere.faces)
    look = flat_look([lambert([0.8, 0.8, 0.8])], [Light("directional", np.ones(3), 1.0)])
    _, alpha = render_linear_blender([mesh], K, H, W, look, samples=4, python=bpy_python)
    mask = render_surface_maps(mesh.vertices_cam, mesh.faces, K, H, W).mask
    ours = alpha > 0.5
    assert (ours & mask).sum() / (ours | mask).sum() > 0.97
    rc = np.indices((H, W)).reshape(2, -1)
    np.testing.assert_allclose((rc * alpha.ravel()).sum(1) / alpha.sum(), np.argwhere(mask).mean(0), atol=0.3)


def test_pixel_footprints_and_premultiplied_alpha(bpy_python):
    # a plane whose edge x = 0.5 / f at z = 1 projects to u = 8.5: column 8 is half covered
    k = np.array([[100.0, 0, 8.0], [0, 100.0, 8.0], [0, 0, 1]])
    x0 = 0.5 / 100
    half = RenderMesh(np.array([[-1, -1, 1], [x0, -1, 1], [x0, 1, 1], [-1, 1, 1.0]]), np.array([[0, 1, 2], [0, 2, 3]]))
    look = flat_look([lambert([0.5, 0.5, 0.5])], [Light("directional", np.ones(3), 1.0)], bg=(0.1, 0.2, 1.0), h=16, w=16)
    img, alpha = render_linear_blender([half], k, 16, 16, look, samples=16, python=bpy_python)
    np.testing.assert_allclose(alpha[:, :8], 1.0)
    np.testing.assert_allclose(alpha[:, 9:], 0.0)
    np.testing.assert_allclose(alpha[:, 8], 0.5, atol=1 / 16 + 1e-6)  # 16 samples: multiples of 1/16
    assert abs(alpha[:, 8].mean() - 0.5) < 0.04
    # composited as premultiplied colour + (1 - alpha) * background
    np.testing.assert_allclose(img[:, 8], 0.5 * alpha[:, 8, None] + (1 - alpha[:, 8, None]) * [0.1, 0.2, 1.0], atol=1e-5)
    np.testing.assert_allclose(img[:, :8], 0.5, atol=1e-5)
    np.testing.assert_allclose(img[:, 9:], np.broadcast_to([0.1, 0.2, 1.0], (16, 7, 3)))


def test_light_units_match_the_fast_path_convention(bpy_python):
    albedo = np.array([0.8, 0.5, 0.2])
    d = np.array([0.3, -0.2, -1.0])
    sun = Light("directional", [1.1, 1.0, 0.8], 0.9, direction=d)
    pos = np.array([0.15, 0.1, 0.6])
    point = Light("point", [0.9, 1.0, 1.1], 0.2, position=pos)
    # the plane z = 1 faces the camera, n = (0, 0, -1); its points at the pixel centres:
    u, v = np.meshgrid(np.arange(W) + 0.5, np.arange(H) + 0.5)
    p = np.stack([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], np.ones_like(u)], -1)
    r = np.linalg.norm(pos - p, axis=-1)
    expected = {
        "sun": albedo * sun.color * 0.9 * (1.0 / np.linalg.norm(d)),  # I * n.l, the pi folded in
        "point": albedo * point.color * 0.2 * ((1.0 - 0.6) / r**3)[..., None],  # I * n.l / r^2
    }
    for name, light in (("sun", sun), ("point", point)):
        look = flat_look([lambert(albedo)], [light], bg=(0.3, 0.6, 0.1))
        img, alpha = render_linear_blender([plane()], K, H, W, look, samples=4, python=bpy_python)
        assert (alpha == 1).all()
        np.testing.assert_allclose(img, np.broadcast_to(expected[name], img.shape), rtol=0.02, err_msg=name)


def test_lambert_cylinder_shades_like_the_fast_path(bpy_python):
    # flat fan-triangulated caps next to a smooth side: the crease-aware corner normals must
    # reach Cycles intact (a float "custom_normal" attribute shades some cap triangles wrongly)
    cyl = trimesh.creation.cylinder(radius=0.05, height=0.08, sections=24)
    R = trimesh.transformations.rotation_matrix(1.0, [1, 0.3, 0])[:3, :3]
    mesh = RenderMesh(cyl.vertices @ R.T + [0.0, 0.0, 0.45], cyl.faces)
    l = np.array([0.5, 0.6, -0.6])  # n.l = 0.7 on the visible cap
    look = flat_look([lambert([0.7, 0.7, 0.7])], [Light("directional", np.ones(3), 1.0, direction=l)])
    img, _ = render_linear_blender([mesh], K, H, W, look, samples=4, python=bpy_python)
    ref, cov = render_linear([mesh], K, H, W, look, supersample=4)
    maps = render_surface_maps(mesh.vertices_cam, mesh.faces, K, H, W)
    # pixels whose whole footprint is on a cap or on the side (4 random samples and a 4x4
    # grid do not agree on pixels that straddle the crease)
    on_cap = np.abs(maps.normal @ (R @ [0, 0, 1])) > 0.999
    cap = binary_erosion(on_cap & (cov == 1))
    side = binary_erosion(~on_cap & (cov == 1))
    assert cap.sum() > 60 and side.sum() > 300 and ref[cap].min() > 0.4
    err = np.abs(img - ref).max(-1)
    assert err[cap].max() < 0.01 and err[side].mean() < 0.003 and np.percentile(err[side], 95) < 0.01


def test_same_spec_same_image_and_the_render_rgb_contract(bpy_python):
    box = trimesh.creation.box([0.08, 0.06, 0.05])
    mesh = RenderMesh(box.vertices + [0.0, 0.01, 0.4], box.faces)
    mat = Material(np.array([0.6, 0.3, 0.2]), roughness=0.4, metalness=0.0, specular=0.5)
    bg = np.random.default_rng(0).uniform(0, 1, (H, W, 3))
    look = Look([mat], [Light("directional", np.ones(3), 1.5, direction=[0.2, -0.5, -1])], np.full(3, 0.2), bg,
                noise_seed=11)
    a = render_rgb_blender([mesh], K, H, W, look, samples=4, python=bpy_python)
    b = render_rgb_blender([mesh], K, H, W, look, samples=4, python=bpy_python)
    assert a.shape == (H, W, 3) and a.dtype == np.float32 and 0 <= a.min() and a.max() <= 1
    np.testing.assert_array_equal(a, b)
    # away from the box: exactly the post-processed background
    mask = render_surface_maps(mesh.vertices_cam, mesh.faces, K, H, W).mask
    far = ~binary_dilation(mask, iterations=3)
    assert far.sum() > 1000
    np.testing.assert_array_equal(a[far], post_process(bg)[far])
    assert np.abs(a[mask] - post_process(bg)[mask]).mean() > 0.1
