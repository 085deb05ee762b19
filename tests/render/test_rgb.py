import numpy as np
import pytest
import trimesh

from chord.geometry.camera import unproject_depth
from chord.render.appearance import Light, Look, Material, SolidTexture, random_rotation, sample_look
from chord.render.maps import corner_normals, render_scene_maps, render_surface_maps
from chord.render.rgb import RenderMesh, render_linear, render_rgb

H = W = 64
K = np.array([[120.0, 0.0, 32.0], [0.0, 120.0, 32.0], [0.0, 0.0, 1.0]])
SPHERE = trimesh.creation.icosphere(subdivisions=3, radius=0.1)
SPHERE_C = np.array([0.01, -0.02, 0.5])


def srgb(x):
    """The sRGB encoding written out independently of chord."""
    x = np.clip(x, 0, 1)
    return np.where(x <= 0.0031308, 12.92 * x, 1.055 * x ** (1 / 2.4) - 0.055)


def sphere(centre=SPHERE_C, radius=1.0):
    return RenderMesh(SPHERE.vertices * radius + centre, SPHERE.faces)


def plane(z=1.0, half=1.0):
    v = np.array([[-half, -half, z], [half, -half, z], [half, half, z], [-half, half, z]])
    return RenderMesh(v, np.array([[0, 1, 2], [0, 2, 3]]))


def flat_look(materials, lights=(), ambient=(0, 0, 0), bg=(0, 0, 0), h=H, w=W):
    return Look(list(materials), list(lights), np.array(ambient, float), np.broadcast_to(np.array(bg, float), (h, w, 3)))


def lambert(albedo):
    return Material(np.array(albedo), roughness=0.5, metalness=0.0, specular=0.0)


def test_lambertian_sphere_matches_albedo_times_n_dot_l():
    albedo = np.array([0.6, 0.45, 0.3])
    l = np.array([-0.7, -0.4, -0.6])
    l /= np.linalg.norm(l)
    look = flat_look([lambert(albedo)], [Light("directional", np.ones(3), 1.0, direction=l)])
    mesh = sphere()
    lin, cov = render_linear([mesh], K, H, W, look, supersample=1)
    img = render_rgb([mesh], K, H, W, look, supersample=1)
    maps = render_surface_maps(mesh.vertices_cam, mesh.faces, K, H, W)
    pts, rc = unproject_depth(maps.depth, K)
    # the interpolated normals of the maps, turned outwards where the maps flipped them to
    # face the camera (a few silhouette pixels)
    n = maps.normal.astype(np.float64)
    outward = np.ones((H, W))
    outward[rc[:, 0], rc[:, 1]] = np.sign(np.sum(n[rc[:, 0], rc[:, 1]] * (pts - SPHERE_C), 1))
    assert (outward < 0).sum() < 10
    ndl = (n * outward[..., None]) @ l
    expected = albedo * np.maximum(ndl, 0)[..., None]
    lit = maps.mask & (ndl > 0.1)
    assert lit.sum() > 300
    np.testing.assert_allclose(lin[lit], expected[lit], atol=2e-5)
    np.testing.assert_allclose(img[lit], srgb(expected[lit]), atol=2e-5)
    # unlit side (facing away from the light): exactly black, as is the background
    dark = maps.mask & (ndl < -0.05)
    assert dark.sum() > 100 and np.abs(lin[dark]).max() == 0
    assert (img[~maps.mask] == 0).all()
    # and the interpolated normals are close to the analytic sphere normal
    n_true = (pts - SPHERE_C) / 0.1
    analytic = albedo * np.maximum(n_true @ l, 0)[:, None]
    sel = lit[rc[:, 0], rc[:, 1]]
    np.testing.assert_allclose(lin[rc[sel, 0], rc[sel, 1]], analytic[sel], atol=0.02)


def test_ggx_highlight_value_and_position():
    albedo = np.array([0.2, 0.3, 0.5])
    l = np.array([0.4, -0.3, -1.0])
    l /= np.linalg.norm(l)
    mat = Material(albedo, roughness=0.3, metalness=0.0, specular=0.5)
    look = flat_look([mat], [Light("directional", np.ones(3), 1.5, direction=l)])
    mesh = sphere()
    lin, _ = render_linear([mesh], K, H, W, look, supersample=1)
    maps = render_surface_maps(mesh.vertices_cam, mesh.faces, K, H, W)
    pts, rc = unproject_depth(maps.depth, K)
    n = maps.normal[rc[:, 0], rc[:, 1]].astype(np.float64)
    v = -pts / np.linalg.norm(pts, axis=1, keepdims=True)
    h = (l + v) / np.linalg.norm(l + v, axis=1, keepdims=True)
    ndl, ndv, ndh, vdh = n @ l, np.sum(n * v, 1), np.sum(n * h, 1), h @ l
    # Cook-Torrance: GGX D (alpha = r^2), Schlick-GGX G with k = (r+1)^2/8, Schlick F with F0 = 0.08 * 0.5
    a2 = 0.3**4
    D = a2 / (np.pi * (ndh**2 * (a2 - 1) + 1) ** 2)
    k = 1.3**2 / 8
    G = ndl / (ndl * (1 - k) + k) * ndv / (ndv * (1 - k) + k)
    F = 0.04 + (1.0 - 0.04) * (1 - vdh) ** 5  # f90 = min(1, 50 * 0.04) = 1
    spec = D * G * F / (4 * ndl * ndv)
    expected = 1.5 * ndl[:, None] * (albedo + np.pi * spec[:, None])
    ok = (ndl > 0.1) & (ndv > 0.05)  # at grazing silhouette pixels the shader clamps n.v
    np.testing.assert_allclose(lin[rc[ok, 0], rc[ok, 1]], expected[ok], rtol=1e-4, atol=1e-5)
    # the highlight sits where the normal is the half vector
    peak = np.argmax(lin[..., 2] - albedo[2] * 1.5 * np.maximum(maps.normal @ l, 0))
    best = np.argmax(np.where(ok, ndh, -1))
    assert np.abs(np.array(divmod(peak, W)) - rc[best]).max() <= 1


def test_sphere_shadow_falls_on_the_plane_where_the_geometry_says():
    r, c = 0.05, np.array([0.0, 0.0, 0.8])
    l = np.array([1.0, 0.0, -1.0]) / np.sqrt(2)
    albedo_plane = np.array([0.5, 0.5, 0.5])
    ambient = 0.1
    meshes = [plane(1.0), sphere(c, r / 0.1)]
    look = flat_look(
        [lambert(albedo_plane), lambert([0.9, 0.1, 0.1])],
        [Light("directional", np.ones(3), 1.0, direction=l)],
        ambient=(ambient,) * 3,
    )
    lin, _ = render_linear(meshes, K, H, W, look, supersample=1)
    no_shadow, _ = render_linear(meshes, K, H, W, look, supersample=1, shadows=False)
    maps = render_scene_maps({"plane": (meshes[0].vertices_cam, meshes[0].faces),
                              "ball": (meshes[1].vertices_cam, meshes[1].faces)}, K, H, W)
    on_plane = maps.visible_mask("plane")
    pts, rc = unproject_depth(np.where(on_plane, maps.depth, 0), K)
    # distance from the sphere centre to the ray from each plane point towards the light
    to_c = c - pts
    along = to_c @ l
    dist = np.linalg.norm(to_c - along[:, None] * l, axis=1)
    shadowed = (dist < 0.9 * r) & (along > 0)
    lit = dist > 1.1 * r
    assert shadowed.sum() > 30 and lit.sum() > 1000
    vals = lin[rc[:, 0], rc[:, 1]]
    lit_value = albedo_plane * (ambient + 1 / np.sqrt(2))  # plane normal (0,0,-1) . l
    np.testing.assert_allclose(vals[shadowed], np.tile(albedo_plane * ambient, (shadowed.sum(), 1)), atol=1e-6)
    np.testing.assert_allclose(vals[lit], np.tile(lit_value, (lit.sum(), 1)), atol=1e-6)
    # the analytic shadow is off to the -x side, not behind the ball
    assert pts[shadowed, 0].max() < -0.1
    np.testing.assert_allclose(no_shadow[rc[:, 0], rc[:, 1]], np.tile(lit_value, (len(rc), 1)), atol=1e-6)
    look.lights[0].casts_shadows = False  # a light without shadows, as the sampled fills are
    np.testing.assert_array_equal(render_linear(meshes, K, H, W, look, supersample=1)[0], no_shadow)


def test_point_light_inverse_square_on_a_plane():
    albedo = np.array([0.8, 0.7, 0.6])
    look = flat_look([lambert(albedo)], [Light("point", np.ones(3), 0.5, position=np.zeros(3))])
    lin, _ = render_linear([plane(0.7)], K, H, W, look, supersample=1)
    maps = render_surface_maps(plane(0.7).vertices_cam, plane(0.7).faces, K, H, W)
    pts, rc = unproject_depth(maps.depth, K)
    d = np.linalg.norm(pts, axis=1)
    expected = albedo * (0.5 / d**2 * (0.7 / d))[:, None]  # cos = z / d for the plane z = 0.7
    np.testing.assert_allclose(lin[rc[:, 0], rc[:, 1]], expected, rtol=1e-5)


def test_creased_box_shades_with_the_maps_normals_and_precomputed_normals_match():
    box = trimesh.creation.box((0.12, 0.08, 0.1))
    R = random_rotation(np.random.default_rng(3))
    V = box.vertices @ R.T + [0.0, 0.0, 0.45]
    albedo = np.array([0.3, 0.6, 0.9])
    l = np.array([0.3, -0.6, -0.7])
    l /= np.linalg.norm(l)
    look = flat_look([lambert(albedo)], [Light("directional", np.ones(3), 1.2, direction=l)], ambient=(0.05,) * 3)
    lin, _ = render_linear([RenderMesh(V, box.faces)], K, H, W, look, supersample=1)
    maps = render_surface_maps(V, box.faces, K, H, W)
    ndl = maps.normal.astype(np.float64) @ l
    expected = albedo * (0.05 + 1.2 * np.maximum(ndl, 0))[..., None]
    assert 2 <= len(np.unique(ndl[maps.mask].round(4))) <= 3  # flat faces in view, sharp creases
    np.testing.assert_allclose(lin[maps.mask], expected[maps.mask], atol=2e-5)
    given = RenderMesh(V, box.faces, normals=corner_normals(V, box.faces))
    np.testing.assert_array_equal(render_linear([given], K, H, W, look, supersample=2)[0],
                                  render_linear([RenderMesh(V, box.faces)], K, H, W, look, supersample=2)[0])
    with pytest.raises(ValueError, match="normals must be"):
        RenderMesh(V, box.faces, normals=np.zeros((3, 3, 3)))


def test_background_exactly_where_the_mask_is_empty():
    rng = np.random.default_rng(0)
    meshes = [sphere(), RenderMesh(trimesh.creation.box((0.08, 0.05, 0.1)).vertices + [-0.08, 0.07, 0.45],
                                   trimesh.creation.box().faces)]
    look = sample_look(rng, H, W, ("hand", "object"))
    look.noise_sigma = look.blur_sigma = 0.0
    masks = [render_surface_maps(m.vertices_cam, m.faces, K, H, W).mask for m in meshes]
    union = masks[0] | masks[1]
    # supersample = 1: coverage is the union of the ray-cast masks, exactly
    lin1, cov1 = render_linear(meshes, K, H, W, look, supersample=1)
    np.testing.assert_array_equal(cov1 > 0, union)
    assert set(np.unique(cov1)) == {0.0, 1.0}
    np.testing.assert_array_equal(lin1[~union], look.background[~union])
    # supersample = 2: background untouched away from the edges, full coverage inside
    lin2, cov2 = render_linear(meshes, K, H, W, look, supersample=2)
    pad = np.pad(union, 1)
    near = np.zeros_like(union)
    full = np.ones_like(union)
    for dr in (-1, 0, 1):
        for dc in (-1, 0, 1):
            win = pad[1 + dr : 1 + dr + H, 1 + dc : 1 + dc + W]
            near |= win
            full &= win
    np.testing.assert_array_equal(lin2[~near], look.background[~near])
    assert (cov2[~near] == 0).all() and (cov2[full] == 1).all()
    partial = (cov2 > 0) & (cov2 < 1)
    assert partial.sum() > 20 and (near & ~full)[partial].all()  # anti-aliased edge pixels only
    img = render_rgb(meshes, K, H, W, look, supersample=2)
    np.testing.assert_allclose(img[~near], srgb(look.background[~near]), atol=1e-6)


def test_coverage_pixels_differ_from_a_flat_background_exactly_on_the_mask():
    mesh = sphere()
    look = flat_look([lambert([0.9, 0.1, 0.1])], ambient=(0.2, 0.2, 0.2), bg=(0.0, 1.0, 0.0))
    img = render_rgb([mesh], K, H, W, look, supersample=1)
    mask = render_surface_maps(mesh.vertices_cam, mesh.faces, K, H, W).mask
    is_bg = np.all(img == np.float32(1.0) * np.array([0, 1, 0], np.float32), axis=2)
    np.testing.assert_array_equal(is_bg, ~mask)
    # compositing: linear = coverage * surface + (1 - coverage) * background, for any background
    look_b = flat_look([lambert([0.9, 0.1, 0.1])], ambient=(0.2, 0.2, 0.2), bg=(0.3, 0.0, 0.8))
    for s in (1, 2):
        lin_a, cov = render_linear([mesh], K, H, W, look, supersample=s)
        lin_b, cov_b = render_linear([mesh], K, H, W, look_b, supersample=s)
        np.testing.assert_array_equal(cov, cov_b)
        np.testing.assert_allclose(lin_a - lin_b, (1 - cov)[..., None] * np.array([-0.3, 1.0, -0.8]), atol=1e-12)


def test_solid_texture_follows_the_object_not_the_camera():
    tex = SolidTexture("noise", np.array([0.05, 0.1, 0.6]), np.array([0.9, 0.6, 0.1]), scale=0.03, seed=3, param=2.5)
    mat = Material(tex.color_a, roughness=0.5, specular=0.0, texture=tex)
    look = flat_look([mat], ambient=(1.0, 1.0, 1.0))  # ambient only: the image is the albedo
    V_local, F = SPHERE.vertices, SPHERE.faces
    rng = np.random.default_rng(1)
    for _ in range(2):
        T_cam_obj = np.eye(4)
        T_cam_obj[:3, :3] = random_rotation(rng)
        T_cam_obj[:3, 3] = SPHERE_C
        V_cam = V_local @ T_cam_obj[:3, :3].T + T_cam_obj[:3, 3]
        T_obj_cam = np.linalg.inv(T_cam_obj)
        lin, _ = render_linear([RenderMesh(V_cam, F, T_obj_cam)], K, H, W, look, supersample=1)
        depth = render_surface_maps(V_cam, F, K, H, W).depth
        pts, rc = unproject_depth(depth, K)
        local = pts @ T_obj_cam[:3, :3].T + T_obj_cam[:3, 3]
        np.testing.assert_allclose(lin[rc[:, 0], rc[:, 1]], tex.evaluate(local), atol=1e-4)
        assert lin[rc[:, 0], rc[:, 1]].std(0).max() > 0.05  # a visible pattern
        # evaluated in the camera frame instead, the pattern would swim
        cam_lin, _ = render_linear([RenderMesh(V_cam, F)], K, H, W, look, supersample=1)
        assert np.abs(cam_lin[rc[:, 0], rc[:, 1]] - lin[rc[:, 0], rc[:, 1]]).max() > 0.1


def test_random_looks_are_deterministic_finite_and_in_range():
    meshes = [sphere(), plane(0.9, 0.5)]
    imgs = []
    for seed in (0, 0, 1, 2, 3):
        look = sample_look(np.random.default_rng(seed), H, W, ("hand", "object"))
        img = render_rgb(meshes, K, H, W, look)
        assert img.shape == (H, W, 3) and img.dtype == np.float32
        assert np.isfinite(img).all() and img.min() >= 0 and img.max() <= 1
        imgs.append(img)
    np.testing.assert_array_equal(imgs[0], imgs[1])
    assert np.abs(imgs[0] - imgs[2]).mean() > 0.02


def test_metal_has_no_diffuse_and_tints_its_highlight():
    gold = Material(np.array([1.0, 0.71, 0.29]), roughness=0.3, metalness=1.0)
    l = np.array([0.0, 0.0, -1.0])
    lin, _ = render_linear([sphere()], K, H, W, flat_look([gold], [Light("directional", np.ones(3), 1.0, direction=l)]),
                           supersample=1)
    maps = render_surface_maps(sphere().vertices_cam, sphere().faces, K, H, W)
    ndl = maps.normal @ l
    rim = maps.mask & (ndl > 0.2) & (ndl < 0.5)  # far from the highlight: a diffuse surface would be bright
    assert lin[rim].max() < 0.05
    peak = lin[maps.mask].max(0)
    assert peak[0] > 1.0 and peak[0] > peak[1] > peak[2]


def test_bad_inputs_are_reported():
    mesh = sphere()
    look = flat_look([lambert([0.5, 0.5, 0.5])])
    with pytest.raises(ValueError, match="1 materials for 2 meshes"):
        render_rgb([mesh, mesh], K, H, W, look)
    with pytest.raises(ValueError, match="background"):
        render_rgb([mesh], K, H + 1, W, look)
    with pytest.raises(ValueError, match="supersample"):
        render_rgb([mesh], K, H, W, look, supersample=0)
    with pytest.raises(ValueError, match="faces index"):
        RenderMesh(mesh.vertices_cam, mesh.faces + 10_000)
    with pytest.raises(ValueError, match="K must be"):
        render_rgb([mesh], np.eye(4), H, W, look)
    # meshes given as tuples, and nothing in view, work
    img = render_rgb([(mesh.vertices_cam - [0, 0, 2.0], mesh.faces)], K, H, W, look)
    assert (img == 0).all()


# ----------------------------------------------------------------------------- the photo style's additions


def test_adaptive_render_matches_the_centre_sample_inside_and_averages_edges():
    from chord.render.rgb import render_adaptive

    light = Light("directional", np.ones(3), 1.5, direction=np.array([0.3, -0.5, -0.8]))
    look = flat_look([lambert([0.6, 0.5, 0.4])], [light], ambient=(0.05, 0.05, 0.05), bg=(0.2, 0.3, 0.4))
    img, cov, depth = render_adaptive([sphere()], K, H, W, look, denoise_sigma=0.0)
    ref, _ = render_linear([sphere()], K, H, W, look, supersample=1)
    mask = render_surface_maps(SPHERE.vertices + SPHERE_C, SPHERE.faces, K, H, W).mask
    edge = mask ^ np.roll(mask, 1, 0) | mask ^ np.roll(mask, -1, 0) | mask ^ np.roll(mask, 1, 1) | mask ^ np.roll(mask, -1, 1)
    inner = mask & ~edge
    assert np.allclose(img[inner], ref[inner], atol=1e-5)  # one centre sample off the edges
    assert np.array_equal(cov[~edge], mask[~edge].astype(float))
    assert ((cov[edge] > 0) & (cov[edge] < 1)).any()  # edges partly covered
    assert np.isfinite(depth[mask]).all() and np.isinf(depth[~mask & ~edge]).all()


def test_wrap_diffuse_lights_past_the_terminator():
    light = Light("directional", np.ones(3), 1.0, direction=np.array([1.0, 0.0, 0.0]), casts_shadows=False)
    plain = Material(np.array([0.5, 0.5, 0.5]), specular=0.0)
    wrapped = Material(np.array([0.5, 0.5, 0.5]), specular=0.0, wrap=0.4)
    a, _ = render_linear([sphere()], K, H, W, flat_look([plain], [light]), supersample=1)
    b, _ = render_linear([sphere()], K, H, W, flat_look([wrapped], [light]), supersample=1)
    maps = render_surface_maps(SPHERE.vertices + SPHERE_C, SPHERE.faces, K, H, W)
    ndl = maps.normal[..., 0]
    dark = maps.mask & (ndl < -0.05) & (ndl > -0.35)
    assert np.allclose(a[dark], 0.0) and (b[dark] > 0).all()
    # the wrap formula: albedo * clip((n.l + w) / (1 + w)), evaluated on the maps' normals
    want = 0.5 * np.clip((ndl + 0.4) / 1.4, 0, 1)
    assert np.allclose(b[dark][:, 0], want[dark], atol=0.02)


def test_vertex_tint_multiplies_the_albedo():
    light = Light("directional", np.ones(3), 1.0, direction=np.array([0.0, 0.0, -1.0]))
    mat = lambert([0.5, 0.5, 0.5])
    tint = np.tile([[2.0, 1.0, 0.5]], (len(SPHERE.vertices), 1))
    base, _ = render_linear([sphere()], K, H, W, flat_look([mat], [light]), supersample=1)
    tinted, _ = render_linear([RenderMesh(SPHERE.vertices + SPHERE_C, SPHERE.faces, vertex_tint=tint)], K, H, W,
                              flat_look([mat], [light]), supersample=1)
    m = base.sum(-1) > 0
    assert np.allclose(tinted[m], base[m] * [2.0, 1.0, 0.5], rtol=1e-5)


def test_a_sized_light_softens_the_shadow_edge():
    from chord.render.rgb import render_adaptive

    blocker = RenderMesh(SPHERE.vertices * 0.5 + [0.0, 0.0, 0.5], SPHERE.faces)
    ground = plane(z=1.0)
    mats = [lambert([0.5, 0.5, 0.5]), lambert([0.8, 0.8, 0.8])]

    def penumbra(radius):
        light = Light("directional", np.ones(3), 1.0, direction=np.array([0.0, 0.0, -1.0]), radius=radius)
        look = flat_look(mats, [light])
        img, _, depth = render_adaptive([blocker, ground], K, H, W, look)
        floor = np.isclose(depth, 1.0, atol=1e-3)
        v = img[..., 0][floor] / 0.8
        return ((v > 0.05) & (v < 0.95)).mean()

    hard, soft = penumbra(0.0), penumbra(np.radians(10))
    assert soft > 3 * hard + 0.005, (hard, soft)
