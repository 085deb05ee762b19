"""The six procedural categories: watertight, centred, in range, deterministic, canonical frames."""

import functools
import importlib

import numpy as np
import pytest

from chord.objects.categories import CATEGORIES, category_names, get_category, sample_instance
from chord.objects.sdf import MeshSDF

NAMES = ("mug", "bottle", "box", "knife", "camera", "trigger_sprayer")
SEEDS = range(6)


@functools.cache
def instance(name: str, seed: int):
    # shared between tests: generate each (category, seed) once; tests must not mutate it
    return sample_instance(name, seed)


def style_constants(name: str) -> dict[str, tuple[str, ...]]:
    """{params key: allowed values} from the family module's *_STYLES constants
    (``STYLES`` -> ``"style"``, ``BODY_STYLES`` -> ``"body_style"``)."""
    module = importlib.import_module(CATEGORIES[name].generator.rsplit(".", 1)[0])
    out = {}
    for attr in dir(module):
        if attr == "STYLES" or attr.endswith("_STYLES"):
            key = attr[: -len("STYLES")].lower() + "style"
            out[key] = getattr(module, attr)
    return out


def test_category_names_are_the_six():
    assert category_names() == NAMES
    assert set(CATEGORIES) == set(NAMES)


@pytest.mark.parametrize("name", NAMES)
@pytest.mark.parametrize("seed", SEEDS)
def test_mesh_watertight_centred_and_within_extent_range(name, seed):
    inst = instance(name, seed)
    mesh = inst.mesh
    assert inst.category == name and inst.seed == seed
    assert mesh.is_watertight
    assert mesh.is_winding_consistent
    assert mesh.volume > 0
    np.testing.assert_allclose(mesh.bounds.mean(0), 0.0, atol=1e-9)
    for axis, (lo, hi) in enumerate(CATEGORIES[name].extent_range):
        assert lo <= mesh.extents[axis] <= hi, (axis, mesh.extents[axis], (lo, hi))


@pytest.mark.parametrize("name", NAMES)
def test_same_seed_same_mesh_different_seed_different_mesh(name):
    a = instance(name, 0)
    b = sample_instance(name, 0)  # a fresh generation, not the cached object
    assert a.mesh is not b.mesh
    np.testing.assert_array_equal(a.mesh.vertices, b.mesh.vertices)
    np.testing.assert_array_equal(a.mesh.faces, b.mesh.faces)
    assert a.params == b.params
    c = instance(name, 1)
    same_shape = c.mesh.vertices.shape == a.mesh.vertices.shape
    assert not (same_shape and np.allclose(c.mesh.vertices, a.mesh.vertices))
    assert c.params != a.params


@pytest.mark.parametrize("name", NAMES)
def test_params_hold_valid_style_names(name):
    styles = style_constants(name)
    assert styles, f"{name}: no *_STYLES constants found"
    for seed in SEEDS:
        params = instance(name, seed).params
        for key, allowed in styles.items():
            assert key in params, (seed, key)
            assert isinstance(params[key], str)
            assert params[key] in allowed, (seed, key, params[key])


def test_style_constants_cover_the_documented_styles():
    # guards style_constants() itself: the key derivation must find these
    assert style_constants("box") == {"style": ("sharp", "rounded", "chamfered", "tin")}
    assert set(style_constants("trigger_sprayer")) == {"bottle_style", "head_style", "trigger_style"}
    assert set(style_constants("mug")) == {"body_style", "handle_style"}


@pytest.mark.parametrize("name", NAMES)
def test_anchors_finite_and_near_the_object(name):
    for seed in SEEDS:
        inst = instance(name, seed)
        assert inst.anchors
        lo, hi = inst.mesh.bounds
        for key, p in inst.anchors.items():
            assert p.shape == (3,) and p.dtype == np.float64, key
            assert np.isfinite(p).all(), key
            assert np.all(p >= lo - 0.02) and np.all(p <= hi + 0.02), (seed, key, p, lo, hi)


# --- per-category canonical frames -----------------------------------------------------------


@pytest.mark.parametrize("seed", SEEDS)
def test_mug_has_one_handle_and_an_open_cavity(seed):
    inst = instance("mug", seed)
    assert inst.mesh.euler_number == 0  # genus 1: the handle loop
    bottom, top = inst.anchors["body_axis_bottom"], inst.anchors["body_axis_top"]
    np.testing.assert_allclose(top - bottom, [0.0, inst.params["height"], 0.0], atol=1e-12)
    np.testing.assert_allclose(bottom[1], inst.mesh.bounds[0, 1], atol=1e-9)  # the foot is the lowest point
    inside_cavity = bottom + np.array([0.0, (inst.params["bottom"] + inst.params["height"]) / 2, 0.0])
    in_wall = bottom + np.array([0.0, inst.params["bottom"] / 2, 0.0])  # in the solid bottom
    w_mesh = MeshSDF(inst.mesh).winding_number(np.stack([inside_cavity, in_wall]))
    assert w_mesh[0] < 0.5  # the cavity is empty
    assert w_mesh[1] > 0.5
    proxy = inst.grasp_proxy
    assert proxy is not None and proxy.is_watertight and proxy.volume > inst.mesh.volume
    assert MeshSDF(proxy).winding_number(inside_cavity[None])[0] > 0.5  # the proxy fills it
    # the handle is on +x: from the body axis the mesh reaches much farther along +x than along -x
    (x_lo, x_hi), x_axis = inst.mesh.bounds[:, 0], bottom[0]
    assert x_hi - x_axis > x_axis - x_lo + 0.015
    np.testing.assert_allclose(x_axis - x_lo, inst.params["body_radius_max"], rtol=1e-6)
    assert inst.anchors["handle_center"][0] > x_axis + inst.params["radius"] * 0.6


def test_other_categories_have_no_cavity_proxy():
    for name in NAMES[1:]:
        assert instance(name, 0).grasp_proxy is None


@pytest.mark.parametrize("seed", SEEDS)
def test_bottle_cap_at_plus_y(seed):
    inst = instance("bottle", seed)
    v, p = inst.mesh.vertices, inst.params
    r_xz = np.hypot(v[:, 0], v[:, 2])
    y_max = v[:, 1].max()
    np.testing.assert_allclose(inst.anchors["cap_top"][1], y_max, atol=1e-9)
    top_most = v[:, 1] > y_max - 1e-9
    assert top_most.any() and r_xz[top_most].max() <= p["cap_radius"] + 1e-9
    cap_region = v[:, 1] > y_max - p["cap_height"] + 1e-6  # the whole cap is thin ...
    assert r_xz[cap_region].max() <= p["cap_radius"] + 1e-8
    bottom_half = v[:, 1] < v[:, 1].min() + 0.5 * p["body_height"]  # ... the body is not
    np.testing.assert_allclose(r_xz[bottom_half].max(), p["radius"], rtol=1e-6)
    assert p["radius"] > p["cap_radius"]
    np.testing.assert_allclose(inst.mesh.extents[1], p["height"], rtol=1e-6)


@pytest.mark.parametrize("seed", SEEDS)
def test_knife_tip_at_plus_x_edge_at_minus_y(seed):
    inst = instance("knife", seed)
    v, p, a = inst.mesh.vertices, inst.params, inst.anchors
    front, butt = a["handle_front"], a["handle_butt"]
    np.testing.assert_allclose(front - butt, [p["handle_length"], 0, 0], atol=1e-12)
    tip = v[v[:, 0].argmax()]
    assert tip[0] - front[0] >= p["blade_length"] - 1e-6  # the tip is a blade length beyond the handle
    assert tip[0] - butt[0] > tip[0] - front[0] > 0
    assert abs(v[:, 0].min() - butt[0]) < 0.003  # the butt is the -x end
    # blade (clear of tang and bolster, heel half): spine on top, the edge a blade width below it
    heel = (v[:, 0] > front[0] + 0.005) & (v[:, 0] < front[0] + 0.4 * p["blade_length"])
    assert heel.sum() >= 4
    spine = v[heel, 1].max() - front[1]
    np.testing.assert_allclose(spine, p["handle_height"] / 2 - 0.002, atol=1e-6)
    np.testing.assert_allclose(v[heel, 1].min() - front[1], spine - p["blade_width"], atol=1e-6)
    np.testing.assert_allclose(np.ptp(v[heel, 2]), p["blade_thickness"], atol=1e-6)  # flat side is z


@pytest.mark.parametrize("seed", SEEDS)
def test_camera_lens_towards_plus_z_grip_at_minus_x(seed):
    inst = instance("camera", seed)
    v, p, a = inst.mesh.vertices, inst.params, inst.anchors
    lens = a["lens_center"]
    assert lens[2] > 0
    assert a["grip_center"][0] < -p["body_width"] / 4
    assert a["grip_center"][0] < lens[0]
    front = v[:, 2] > v[:, 2].max() - 1e-6  # the front-most vertices are the lens rim
    d = np.hypot(v[front, 0] - lens[0], v[front, 1] - lens[1])
    assert d.max() <= p["lens_radius"] * 1.05 + 1e-9
    np.testing.assert_allclose(v[:, 2].max() - lens[2], p["lens_length"] / 2, atol=1e-6)
    # the grip bulges out of the body's front face at -x, not at +x
    z_front_body = a["body_center"][2] + p["body_depth"] / 2
    left = v[:, 0] < a["body_center"][0] - p["body_width"] / 2 + 0.01
    right = v[:, 0] > a["body_center"][0] + p["body_width"] / 2 - 0.01
    assert v[left, 2].max() > z_front_body + 0.5 * p["grip_depth"]
    assert v[right, 2].max() <= z_front_body + 1e-6


@pytest.mark.parametrize("seed", SEEDS)
def test_trigger_sprayer_nozzle_has_the_largest_x(seed):
    inst = instance("trigger_sprayer", seed)
    a = inst.anchors
    nozzle_x = a["nozzle"][0]
    assert all(nozzle_x > p[0] for k, p in a.items() if k != "nozzle")
    assert abs(inst.mesh.bounds[1, 0] - nozzle_x) < 0.003
    assert a["nozzle"][1] > a["trigger_center"][1] > a["bottle_center"][1]  # head above trigger above bottle


# --- single shell ---------------------------------------------------------------------------------


def _n_shells(mesh) -> int:
    return len(mesh.split(only_watertight=False))


@pytest.mark.parametrize("name", category_names())
def test_instances_are_one_connected_shell(name):
    for seed in SEEDS:
        assert _n_shells(instance(name, seed).mesh) == 1, seed


def test_sprayer_trigger_attached_to_head_and_camera_sliver_dropped():
    # seeds that once had a floating trigger (sleek head) / a boolean sliver shell inside
    for seed in (7, 9, 15, 32):
        assert _n_shells(sample_instance("trigger_sprayer", seed).mesh) == 1, seed
    assert _n_shells(instance("camera", 0).mesh) == 1


# --- names ----------------------------------------------------------------------------------------


def test_unknown_category_lists_all_names():
    with pytest.raises(ValueError) as err:
        get_category("teapot")
    msg = str(err.value)
    assert "teapot" in msg
    for name in NAMES:
        assert name in msg
    with pytest.raises(ValueError):
        sample_instance("teapot", 0)


@pytest.mark.parametrize("spelling", ["Trigger-Sprayer", "trigger_sprayer", " TRIGGER SPRAYER ", "trigger-sprayer"])
def test_name_variants_resolve(spelling):
    assert get_category(spelling) is CATEGORIES["trigger_sprayer"]


def test_name_variant_generates_the_same_instance():
    a = instance("trigger_sprayer", 2)
    b = sample_instance("Trigger-Sprayer", 2)
    assert b.category == "trigger_sprayer"
    np.testing.assert_array_equal(a.mesh.vertices, b.mesh.vertices)
