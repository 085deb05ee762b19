import numpy as np
import pytest
import trimesh

from chord.grasp.templates import choose_template
from chord.objects.anchors import estimate_anchors, imported_instance
from chord.objects.canonical import ImportedMesh
from chord.objects.categories import sample_instance
from chord.objects.sdf import MeshSDF

# (anchor or parameter, tolerance): estimated from the mesh alone vs what the generator recorded
EXPECTED = {
    "knife": {"handle_center": 0.008, "handle_front": 0.008, "handle_thickness": 0.0005, "handle_length": 0.006},
    "bottle": {"cap_top": 0.001, "body_center": 0.012, "radius": 0.0005, "cap_radius": 0.001},
    "box": {"size_x": 1e-4, "size_y": 1e-4, "size_z": 1e-4},
    "mug": {"body_axis_bottom": 0.002, "handle_outer": 0.002, "handle_top": 0.011, "body_radius_max": 0.001,
            "handle_thickness": 0.0015},
    "camera": {"shutter": 0.007, "body_width": 1e-4},
    "trigger_sprayer": {"trigger_center": 0.013, "collar_radius": 0.0005},
}


@pytest.mark.parametrize("category", list(EXPECTED))
def test_anchors_of_generated_instances_are_recovered_from_the_mesh_alone(category):
    for seed in (0, 1):
        inst = sample_instance(category, seed)
        est = estimate_anchors(inst.mesh, category)
        assert est.ok, est.notes
        for key, tol in EXPECTED[category].items():
            got = est.anchors[key] if key in inst.anchors else est.params[key]
            true = inst.anchors[key] if key in inst.anchors else inst.params[key]
            assert np.linalg.norm(np.asarray(got) - true) < tol, (category, seed, key, got, true)


def test_mug_stand_in_fills_the_cavity():
    inst = sample_instance("mug", 2)
    est = estimate_anchors(inst.mesh, "mug")
    assert est.proxy is not None and est.proxy.is_watertight
    top = inst.anchors["body_axis_top"]
    in_cavity = np.array([top - [0, 0.02, 0], top - [0, 0.05, 0]])  # on the axis, inside the cup
    assert not MeshSDF(inst.mesh).inside(in_cavity).any()
    assert MeshSDF(est.proxy).inside(in_cavity).all()
    assert MeshSDF(inst.grasp_proxy).inside(in_cavity).all()  # the generator's stand-in agrees
    assert abs(est.proxy.volume - inst.grasp_proxy.volume) / inst.grasp_proxy.volume < 0.05


def _imported(mesh, category):
    return ImportedMesh(mesh=mesh, T_canon_source=np.eye(4), units="m", watertight=True, category=category)


def test_a_failed_estimate_says_why_and_falls_back_to_the_generic_wrap():
    slab = trimesh.creation.box(extents=(0.25, 0.03, 0.004))  # a "knife" with no handle
    inst = imported_instance(_imported(slab, "knife"))
    assert inst.anchors == {}
    assert inst.params["anchor_notes"] == [
        "knife: no handle thicker than the blade (thickest near the butt 4.0 mm, blade 4.0 mm); using the generic wrap"]
    assert choose_template(inst, np.random.default_rng(0)).name == "generic wrap"
    can = trimesh.creation.cylinder(radius=0.035, height=0.2, sections=48)
    can.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [1, 0, 0]))  # axis along y
    assert "no neck" in estimate_anchors(can, "bottle").notes[0]


def test_imported_knife_gets_the_handle_template():
    knife = sample_instance("knife", 3)
    inst = imported_instance(_imported(knife.mesh, "knife"))
    tpl = choose_template(inst, np.random.default_rng(0))
    assert tpl.name == "knife handle power grasp"
    # the palm goes on the handle, not the blade
    assert tpl.palm_target[0] < knife.anchors["handle_front"][0]
