import numpy as np
import pytest

from chord.render.appearance import (
    BACKGROUND_KINDS,
    MONK_SKIN_TONES_SRGB,
    TEXTURE_KINDS,
    Light,
    Look,
    Material,
    SolidTexture,
    fbm,
    linear_to_srgb,
    luminance,
    post_process,
    sample_background,
    sample_lights,
    sample_look,
    sample_object_material,
    sample_skin_material,
    sample_texture,
    skin_tone,
    srgb_to_linear,
    value_noise,
)

# --------------------------------------------------------------------------- colour


def test_srgb_curve_values_and_round_trip():
    # IEC 61966-2-1: 12.92 x below 0.0031308, else 1.055 x^(1/2.4) - 0.055
    assert linear_to_srgb(np.array(0.5)) == pytest.approx(1.055 * 0.5 ** (1 / 2.4) - 0.055)
    assert linear_to_srgb(np.array(0.5)) == pytest.approx(0.7353569830, abs=1e-9)
    assert linear_to_srgb(np.array(0.002)) == pytest.approx(0.02584)
    assert linear_to_srgb(np.array([-1.0, 0.0, 1.0, 3.0])).tolist() == pytest.approx([0.0, 0.0, 1.0, 1.0])
    x = np.linspace(0, 1, 101)
    np.testing.assert_allclose(srgb_to_linear(linear_to_srgb(x)), x, atol=1e-12)
    assert srgb_to_linear(np.array(0.04045)) == pytest.approx(0.04045 / 12.92)


# --------------------------------------------------------------------------- noise


def test_value_noise_interpolates_its_lattice():
    rng = np.random.default_rng(0)
    cells = rng.integers(-300, 300, size=(50, 3)).astype(float)
    at_lattice = value_noise(cells, seed=3)
    # at a lattice point the fade weights are exactly 0 or 1
    assert ((at_lattice >= 0) & (at_lattice <= 1)).all() and np.unique(at_lattice).size > 40
    # the quintic fade is 1/2 at a half cell: an edge midpoint is the mean of its two ends
    mid = value_noise(cells + [0.5, 0, 0], seed=3)
    ends = value_noise(cells + [1, 0, 0], seed=3)
    np.testing.assert_allclose(mid, 0.5 * (at_lattice + ends), atol=1e-12)
    # a quarter of the way along an edge the quintic fade 6t^5 - 15t^4 + 10t^3 weighs 0.103515625
    quarter = value_noise(cells + [0, 0.25, 0], seed=3)
    up = value_noise(cells + [0, 1, 0], seed=3)
    np.testing.assert_allclose(quarter, at_lattice + 0.103515625 * (up - at_lattice), atol=1e-12)
    # period 256 lattice cells on every axis
    p = rng.uniform(-20, 20, size=(100, 3))
    np.testing.assert_allclose(value_noise(p + [256, -512, 256], 3), value_noise(p, 3), atol=1e-9)


def test_value_noise_is_smooth_seeded_and_deterministic():
    rng = np.random.default_rng(1)
    p = rng.uniform(-10, 10, size=(4000, 3))
    a = value_noise(p, seed=7)
    assert (a >= 0).all() and (a <= 1).all()
    np.testing.assert_array_equal(a, value_noise(p, seed=7))
    assert np.abs(a - value_noise(p, seed=8)).mean() > 0.1
    # |grad| <= 1.875 * sqrt(3) (max slope of the quintic fade, values in [0,1])
    step = rng.normal(size=(4000, 3))
    step *= 1e-4 / np.linalg.norm(step, axis=1, keepdims=True)
    assert np.abs(value_noise(p + step, 7) - a).max() <= 1.875 * np.sqrt(3) * 1e-4 + 1e-12
    assert 0.4 < a.mean() < 0.6 and a.std() > 0.1


def test_fbm_is_the_normalised_octave_sum():
    p = np.random.default_rng(2).uniform(0, 5, size=(500, 3))
    np.testing.assert_allclose(fbm(p, 5, octaves=1), value_noise(p, 5))
    two = (value_noise(p, 5) + 0.5 * value_noise(2 * p + 17.31, 5 + 101)) / 1.5
    np.testing.assert_allclose(fbm(p, 5, octaves=2), two, atol=1e-12)
    f = fbm(p, 5, octaves=5)
    assert (f >= 0).all() and (f <= 1).all()
    with pytest.raises(ValueError, match="octaves"):
        fbm(p, 5, octaves=0)


# --------------------------------------------------------------------------- textures


def test_stripes_checker_dots_patterns():
    a, b = np.array([0.1, 0.2, 0.3]), np.array([0.9, 0.8, 0.7])
    # stripes across x, period 1 cm, half of each period in colour b (at the period ends)
    st = SolidTexture("stripes", a, b, scale=0.01, param=0.5)
    x = np.array([0.005, 0.015, 0.0, 0.01, 0.0299])  # mid-period, mid-period, ends
    pts = np.stack([x, np.full(5, 0.3), np.full(5, -0.7)], 1)
    np.testing.assert_allclose(st.weight(pts), [0, 0, 1, 1, 1], atol=1e-9)
    np.testing.assert_allclose(st.evaluate(pts)[0], a)
    np.testing.assert_allclose(st.evaluate(pts)[2], b)
    # 3D checker: parity of the cube index
    ch = SolidTexture("checker", a, b, scale=0.02)
    q = np.array([[0.01, 0.01, 0.01], [0.03, 0.01, 0.01], [0.03, 0.03, 0.01], [-0.01, 0.01, 0.01]])
    np.testing.assert_array_equal(ch.weight(q), [0, 1, 0, 1])
    # dots: spheres around lattice points
    dots = SolidTexture("dots", a, b, scale=0.01, param=0.3)
    np.testing.assert_allclose(dots.weight(np.array([[0.02, -0.03, 0.05], [0.005, 0.005, 0.005]])), [1, 0])


def test_texture_rotation_moves_the_pattern_frame():
    a, b = np.zeros(3), np.ones(3)
    R = np.array([[0.0, 1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])  # pattern x = local y
    st = SolidTexture("stripes", a, b, scale=0.01, rotation=R)
    pts = np.array([[0.0, 0.005, 0.0], [0.005, 0.0, 0.0]])
    np.testing.assert_allclose(st.weight(pts), [0, 1], atol=1e-9)


@pytest.mark.parametrize("kind", [k for k in TEXTURE_KINDS if k not in ("none", "label")])
def test_every_texture_kind_is_bounded_and_deterministic(kind):
    rng = np.random.default_rng(4)
    tex = sample_texture(rng, np.array([0.5, 0.2, 0.1]), kind)
    pts = np.random.default_rng(5).uniform(-0.1, 0.1, size=(3000, 3))
    w = tex.weight(pts)
    assert w.shape == (3000,) and np.isfinite(w).all() and (w >= 0).all() and (w <= 1).all()
    assert w.std() > 0.02  # it is a pattern, not a constant
    np.testing.assert_array_equal(tex.evaluate(pts), tex.evaluate(pts))
    lo, hi = np.minimum(tex.color_a, tex.color_b), np.maximum(tex.color_a, tex.color_b)
    c = tex.evaluate(pts)
    assert (c >= lo - 1e-12).all() and (c <= hi + 1e-12).all()


def test_material_and_texture_validation():
    with pytest.raises(ValueError, match="roughness"):
        Material(np.array([0.5, 0.5, 0.5]), roughness=1.5)
    with pytest.raises(ValueError, match="metalness"):
        Material(np.array([0.5, 0.5, 0.5]), metalness=-0.1)
    with pytest.raises(ValueError, match="base_color"):
        Material(np.array([0.5, 0.5]))
    with pytest.raises(ValueError, match="texture kind"):
        SolidTexture("plaid", np.zeros(3), np.ones(3))
    with pytest.raises(ValueError, match="scale"):
        SolidTexture("noise", np.zeros(3), np.ones(3), scale=0.0)
    m = Material(np.array([0.2, 0.3, 0.4]))
    np.testing.assert_array_equal(m.albedo(np.zeros((4, 3))), np.tile([0.2, 0.3, 0.4], (4, 1)))


# --------------------------------------------------------------------------- skin and objects


def test_skin_tones_span_light_to_dark():
    lin = srgb_to_linear(MONK_SKIN_TONES_SRGB)
    np.testing.assert_allclose(skin_tone(0.0), lin[0])
    np.testing.assert_allclose(skin_tone(1.0), lin[-1])
    np.testing.assert_allclose(skin_tone(0.5 / 9), 0.5 * (lin[0] + lin[1]))
    lum = luminance(np.stack([skin_tone(u) for u in np.linspace(0, 1, 19)]))
    assert (np.diff(lum) < 0.01).all() and lum[0] > 40 * lum[-1]  # (almost) monotonically darker
    rng = np.random.default_rng(0)
    skins = [sample_skin_material(rng) for _ in range(300)]
    y = luminance(np.stack([s.base_color for s in skins]))
    assert y.max() / y.min() > 10  # Monk 01 vs 10 is about 45x
    assert y.max() < 0.8  # no white-paper skin
    assert all(s.metalness == 0 and 0.45 <= s.roughness <= 0.7 for s in skins)
    assert all(s.texture is not None and s.texture.kind == "noise" for s in skins)
    red = np.stack([s.base_color for s in skins])
    assert (red[:, 0] >= red[:, 1]).all() and (red[:, 1] >= red[:, 2]).all()  # skin is red > green > blue
    with pytest.raises(ValueError, match="skin tone"):
        skin_tone(1.2)


def test_object_materials_are_varied():
    rng = np.random.default_rng(1)
    mats = [sample_object_material(rng) for _ in range(300)]
    metal = np.array([m.metalness for m in mats])
    rough = np.array([m.roughness for m in mats])
    assert (metal > 0.85).mean() > 0.08 and (metal == 0).mean() > 0.6
    assert rough.min() < 0.15 and rough.max() > 0.85
    kinds = {m.texture.kind for m in mats if m.texture is not None}
    assert kinds == set(TEXTURE_KINDS) - {"none", "label"}  # labels are the photo style's
    hues = np.stack([m.base_color for m in mats if m.texture is None and m.metalness == 0])
    assert np.ptp(hues, axis=0).min() > 0.5  # every channel varies widely


# --------------------------------------------------------------------------- lights


def test_light_incident_directional_and_point():
    pts = np.array([[0.0, 0.0, 1.0], [0.3, -0.4, 1.0]])
    d = Light("directional", np.array([1.0, 0.5, 0.25]), 2.0, direction=np.array([0.0, 0.0, -2.0]))
    l, rad, dist = d.incident(pts)
    np.testing.assert_allclose(l, [[0, 0, -1], [0, 0, -1]])
    np.testing.assert_allclose(rad, [[2, 1, 0.5]] * 2)
    assert np.isinf(dist).all()
    p = Light("point", np.ones(3), 0.5, position=np.zeros(3))
    l, rad, dist = p.incident(pts)
    np.testing.assert_allclose(dist, [1.0, np.sqrt(1.25)])
    np.testing.assert_allclose(l[1], -pts[1] / np.sqrt(1.25))
    np.testing.assert_allclose(rad[:, 0], [0.5, 0.5 / 1.25])  # inverse square
    with pytest.raises(ValueError, match="light kind"):
        Light("spot", np.ones(3), 1.0)


def test_sampled_lights_come_from_the_camera_side():
    rng = np.random.default_rng(2)
    centre = np.array([0.0, 0.0, 0.6])
    counts = set()
    for _ in range(200):
        lights, ambient = sample_lights(rng, centre)
        counts.add(len(lights))
        key = lights[0]
        to_key = key.direction if key.kind == "directional" else key.position - centre
        to_key = to_key / np.linalg.norm(to_key)
        assert np.degrees(np.arccos(-to_key[2])) <= 65.0 + 1e-6  # within 65 deg of the view axis
        if key.kind == "point":  # irradiance at the centre as a directional key would give
            _, rad, _ = key.incident(centre[None])
            assert 1.0 - 1e-9 <= rad[0] @ [0.2126, 0.7152, 0.0722] <= 2.2 + 1e-9
        assert ambient.shape == (3,) and (ambient > 0).all() and luminance(ambient) < 0.35
    assert counts == {1, 2, 3}


# --------------------------------------------------------------------------- backgrounds and post


@pytest.mark.parametrize("kind", BACKGROUND_KINDS)
def test_backgrounds_are_varied_valid_images(kind):
    bg = sample_background(np.random.default_rng(3), 48, 64, kind)
    assert bg.shape == (48, 64, 3) and np.isfinite(bg).all() and bg.min() >= 0 and bg.max() <= 1
    assert bg.std() > 0.01
    np.testing.assert_array_equal(bg, sample_background(np.random.default_rng(3), 48, 64, kind))
    assert not np.array_equal(bg, sample_background(np.random.default_rng(4), 48, 64, kind))


def test_background_kind_errors():
    with pytest.raises(ValueError, match="background kind"):
        sample_background(np.random.default_rng(0), 8, 8, "sky")
    with pytest.raises(ValueError, match="size"):
        sample_background(np.random.default_rng(0), 0, 8)


def test_post_process_blur_noise_and_encoding():
    rng = np.random.default_rng(0)
    img = rng.uniform(0, 1, size=(32, 40, 3))
    out = post_process(img)
    assert out.dtype == np.float32
    np.testing.assert_allclose(out, linear_to_srgb(img), atol=1e-6)
    # blur happens in linear: a flat image stays flat, an impulse keeps its energy
    flat = np.full((20, 20, 3), 0.3)
    np.testing.assert_allclose(post_process(flat, blur_sigma=1.5), linear_to_srgb(flat), atol=1e-6)
    imp = np.zeros((31, 31, 3))
    imp[15, 15] = 0.9
    blurred = srgb_to_linear(post_process(imp, blur_sigma=1.0).astype(np.float64))
    assert blurred[..., 0].sum() == pytest.approx(0.9, rel=1e-3) and blurred[15, 15, 0] < 0.2
    # noise: std as asked, seeded, clipped
    grey = np.full((128, 128, 3), 0.2)
    noisy = post_process(grey, noise_sigma=0.02, noise_seed=5)
    assert (noisy - linear_to_srgb(grey)).std() == pytest.approx(0.02, rel=0.05)
    np.testing.assert_array_equal(noisy, post_process(grey, noise_sigma=0.02, noise_seed=5))
    assert post_process(np.ones((8, 8, 3)), noise_sigma=0.5).max() <= 1.0
    with pytest.raises(ValueError, match=r"\(H,W,3\)"):
        post_process(np.zeros((8, 8)))


def test_sample_look_assigns_skin_to_the_hand():
    look = sample_look(np.random.default_rng(6), 40, 50, ("hand", "object", "skin"))
    assert len(look.materials) == 3
    assert look.materials[0].texture.kind == "noise" and look.materials[2].texture.kind == "noise"
    assert look.background.shape == (40, 50, 3)
    assert 1 <= len(look.lights) <= 3 and look.blur_sigma >= 0 and look.noise_sigma >= 0
    again = sample_look(np.random.default_rng(6), 40, 50, ("hand", "object", "skin"))
    np.testing.assert_array_equal(look.background, again.background)
    np.testing.assert_array_equal(look.materials[1].base_color, again.materials[1].base_color)
    with pytest.raises(ValueError, match="background"):
        Look([], [], np.zeros(3), np.zeros((4, 4)))


def test_label_is_a_printed_band_about_the_local_y_axis():
    tex = SolidTexture("label", np.array([0.1, 0.1, 0.1]), np.array([0.9, 0.8, 0.7]), scale=0.003,
                       offset=np.array([0.0, 0.02, 0.0]), param=0.03)
    rng = np.random.default_rng(0)
    inside = np.c_[rng.uniform(-0.05, 0.05, 500), rng.uniform(-0.005, 0.045, 500), rng.uniform(-0.05, 0.05, 500)]
    outside = inside + [0.0, 0.1, 0.0]
    assert np.allclose(tex.weight(outside), 0.0)
    w = tex.weight(inside)
    assert (w > 0.9).mean() > 0.3 and (w < 0.3).mean() > 0.05  # the band's colour with dark print marks


@pytest.mark.parametrize("kind", ["noise", "checker", "stripes", "dots"])
def test_a_pixel_larger_than_the_pattern_sees_its_mean(kind):
    """Band limiting: at a footprint of many periods the pattern is its mean (no aliasing noise); at a
    footprint much finer than its features it is unchanged."""
    tex = sample_texture(np.random.default_rng(2), np.array([0.5, 0.2, 0.1]), kind)
    pts = np.random.default_rng(5).uniform(-0.1, 0.1, size=(2000, 3))
    fine = tex.weight(pts, np.full(len(pts), tex.scale * 1e-3))
    if kind != "noise":  # fBm's finest octave is below the scale: it fades first
        np.testing.assert_allclose(fine, tex.weight(pts), atol=1e-12)
    coarse = tex.weight(pts, np.full(len(pts), tex.scale * 10))
    assert coarse.std() < 1e-9 and 0 <= coarse.mean() <= 1


def test_photo_materials_cover_the_everyday_families():
    from chord.render.appearance import sample_photo_object_material, sample_photo_skin_material

    rng = np.random.default_rng(3)
    mats = [sample_photo_object_material(rng) for _ in range(400)]
    kinds = {m.texture.kind for m in mats if m.texture is not None}
    assert {"label", "wood", "noise"} <= kinds
    assert sum(m.specular == 1.0 and m.roughness < 0.1 for m in mats) > 10  # glass-like
    skins = [sample_photo_skin_material(rng) for _ in range(200)]
    assert all(0.2 <= m.wrap <= 0.45 for m in skins)
    lum = np.array([m.base_color @ [0.2126, 0.7152, 0.0722] for m in skins])
    assert lum.min() < 0.08 and lum.max() > 0.6  # dark to light
    sat = np.array([np.ptp(m.base_color) / max(m.base_color.max(), 1e-9) for m in skins])
    assert sat.min() > 0.2  # no grey or white skin
