import numpy as np
import pytest
import trimesh
from scipy.spatial import cKDTree

from chord.io.mesh import read_obj, write_obj
from chord.objects.canonical import choose_units, import_mesh, parse_axis
from chord.objects.categories import get_category


def rotation(seed: int) -> np.ndarray:
    q, r = np.linalg.qr(np.random.default_rng(seed).normal(size=(3, 3)))
    q = q * np.sign(np.diag(r))
    return q if np.linalg.det(q) > 0 else -q


def apply(T: np.ndarray, v: np.ndarray) -> np.ndarray:
    return v @ T[:3, :3].T + T[:3, 3]


def same_points(a: np.ndarray, b: np.ndarray, tol: float) -> bool:
    """Every point of a has a point of b within tol."""
    return cKDTree(b).query(a)[0].max() < tol


def check_transform(im, source_vertices: np.ndarray, tol: float = 1e-5):
    """T_canon_source maps the source vertices onto the output, and is scale * proper rotation."""
    assert same_points(apply(im.T_canon_source, source_vertices), im.mesh.vertices, tol)
    assert same_points(im.mesh.vertices, apply(im.T_canon_source, source_vertices), tol)
    A = im.T_canon_source[:3, :3] / {"m": 1, "cm": 0.01, "mm": 0.001}[im.units]
    np.testing.assert_allclose(A @ A.T, np.eye(3), atol=1e-9)
    assert np.linalg.det(A) == pytest.approx(1.0)
    np.testing.assert_allclose(im.mesh.bounds.sum(0), 0.0, atol=1e-12)  # centred on the bbox


def test_rotated_translated_mm_box_obj(tmp_path):
    box = trimesh.creation.box(extents=(0.12, 0.20, 0.05))
    src = (box.vertices @ rotation(1).T + [0.3, -0.1, 0.5]) * 1000
    write_obj(tmp_path / "box.obj", src, box.faces)
    im = import_mesh(tmp_path / "box.obj", "box")
    assert im.units == "mm" and im.watertight and im.report == []
    np.testing.assert_allclose(im.mesh.extents, [0.12, 0.20, 0.05], atol=1e-5)  # longest -> y, middle -> x
    check_transform(im, src)
    assert im.mesh.volume == pytest.approx(0.12 * 0.2 * 0.05)


def test_cm_cylinder_ply_bottle(tmp_path):
    cyl = trimesh.creation.cylinder(radius=0.035, height=0.25, sections=48)
    src = (cyl.vertices @ rotation(2).T + [5, 6, 7]) * 100
    trimesh.Trimesh(src, cyl.faces, process=False).export(tmp_path / "c.ply")
    im = import_mesh(tmp_path / "c.ply", "bottle")
    assert im.units == "cm" and im.watertight
    assert im.mesh.extents[1] == pytest.approx(0.25, abs=1e-5)
    # the revolution axis is canonical y: every vertex at radius 0.035 or on the axis
    radius = np.linalg.norm(im.mesh.vertices[:, [0, 2]], axis=1)
    assert np.all((np.abs(radius - 0.035) < 1e-5) | (radius < 1e-5))
    check_transform(im, src)


def test_estimated_frame_is_deterministic_under_rigid_motion(tmp_path):
    """An asymmetric shape imported in two poses lands on the same canonical mesh (skewness signs)."""
    pts = np.random.default_rng(0).normal(size=(300, 3)) * [0.07, 0.012, 0.004]
    pts[:, 0] += 0.3 * pts[:, 1] ** 2 / 0.012  # bend it: non-zero third moments
    hull = trimesh.convex.convex_hull(pts)
    hull.export(tmp_path / "a.stl")
    R0, t0 = rotation(3), np.array([1.0, 2.0, 3.0])
    trimesh.Trimesh((hull.vertices @ R0.T + t0) * 1000, hull.faces).export(tmp_path / "b.stl")
    a = import_mesh(tmp_path / "a.stl", "knife")
    b = import_mesh(tmp_path / "b.stl", "knife")
    assert (a.units, b.units) == ("m", "mm")
    M = np.eye(4)
    M[:3, :3], M[:3, 3] = 1000 * R0, 1000 * t0  # a's source -> b's source
    np.testing.assert_allclose(b.T_canon_source @ M, a.T_canon_source, atol=1e-5)  # STL stores float32
    assert same_points(a.mesh.vertices, b.mesh.vertices, 1e-5)
    ext = a.mesh.extents
    assert ext[0] > ext[1] > ext[2]  # knife: longest x, middle y, shortest z
    # the long axis is signed so the surface is skewed towards +x (independent sampled estimate)
    x = trimesh.sample.sample_surface(a.mesh, 20000, seed=0)[0][:, 0]
    x = x - x.mean()
    assert np.mean(x**3) / np.std(x) ** 3 > 0.1


def test_given_up_and_front(tmp_path):
    pts = np.random.default_rng(1).uniform(-1, 1, (80, 3)) * [0.06, 0.05, 0.04]
    canon = trimesh.convex.convex_hull(pts)
    canon.apply_translation(-canon.bounds.mean(0))
    # source: canonical +y is source +z, canonical +x is source -y (so canonical z = source -x)
    R = np.stack([[0, -1, 0], [0, 0, 1], [-1, 0, 0]]).astype(float)
    src = canon.vertices @ R + [0.2, 0.0, 0.1]
    write_obj(tmp_path / "mug.obj", src, canon.faces)
    with pytest.raises(ValueError, match="give --up AXIS"):
        import_mesh(tmp_path / "mug.obj", "mug")
    im = import_mesh(tmp_path / "mug.obj", "mug", up="+z", front="-y", units="m")
    np.testing.assert_allclose(im.T_canon_source[:3, :3], R, atol=1e-12)
    assert same_points(im.mesh.vertices, canon.vertices, 1e-5)
    check_transform(im, src)
    with pytest.raises(ValueError, match="different axes"):
        import_mesh(tmp_path / "mug.obj", "mug", up="+z", front="-z")
    with pytest.raises(ValueError, match="bad axis"):
        import_mesh(tmp_path / "mug.obj", "mug", up="up")


def test_up_only_uses_principal_rule_in_the_plane(tmp_path):
    box = trimesh.creation.box(extents=(0.06, 0.12, 0.22))  # longest along source z
    c, s = np.cos(0.5), np.sin(0.5)
    Rz = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    src = box.vertices @ Rz.T
    write_obj(tmp_path / "b.obj", src, box.faces)
    im = import_mesh(tmp_path / "b.obj", "box", up="z")
    np.testing.assert_allclose(im.mesh.extents, [0.12, 0.22, 0.06], atol=1e-5)
    np.testing.assert_allclose(im.T_canon_source[1, :3], [0, 0, 1], atol=1e-12)
    check_transform(im, src)


def test_repair_report_hole_duplicates_and_bodies(tmp_path):
    box = trimesh.creation.box(extents=(0.1, 0.15, 0.04))
    tri = box.vertices[box.faces]  # unmerged: every face has its own three vertices
    V, F = tri.reshape(-1, 3), np.arange(36).reshape(12, 3)
    F = np.concatenate([F[1:], F[3:4], [[0, 0, 1]]])  # one face missing, one duplicated, one degenerate
    F[4] = F[4][::-1]  # one face wound the wrong way
    write_obj(tmp_path / "broken.obj", V, F)
    im = import_mesh(tmp_path / "broken.obj", "box")
    report = "\n".join(im.report)
    for expected in ("duplicate vertices", "removed 1 degenerate faces", "removed 1 duplicate faces",
                     "flipped 1 faces", "filled 1 of 1 holes with 1 faces"):
        assert expected in report, report
    assert len(im.mesh.vertices) == 8 and len(im.mesh.faces) == 12
    assert im.watertight and im.mesh.volume == pytest.approx(0.1 * 0.15 * 0.04, rel=1e-6)
    assert im.units == "m"

    sphere = trimesh.creation.icosphere(3, radius=0.04)
    keep = sphere.triangles_center[:, 1] < 0.02  # cut off a cap: a large hole fill_holes leaves
    inverted = sphere.faces[keep][:, ::-1]
    small = trimesh.creation.box(extents=(0.01, 0.01, 0.01))
    V = np.concatenate([sphere.vertices, small.vertices + [0.1, 0, 0]])
    F = np.concatenate([inverted, small.faces + len(sphere.vertices)])
    write_obj(tmp_path / "two.obj", V, F)
    im = import_mesh(tmp_path / "two.obj", "bottle", up="+y", units="m", remesh=False)
    report = "\n".join(im.report)
    assert not im.watertight
    assert "not watertight after repair: 1 boundary loops" in report, report
    assert "filled" not in report  # fill_holes closes nothing here: no line claims it did
    assert "2 disconnected bodies" in report
    assert "inverted" in report and "open" in report
    # by default the open sphere is closed by the winding-number remesh
    im = import_mesh(tmp_path / "two.obj", "bottle", up="+y", units="m")
    assert im.watertight and any("remeshed as a closed surface" in line for line in im.report), im.report
    np.testing.assert_allclose(im.mesh.extents[1], 0.06, atol=0.002)  # the cut sphere spans y -4..2 cm
    im = import_mesh(tmp_path / "two.obj", "bottle", up="+y", units="m", keep_largest=True, remesh=False)
    assert "kept the largest of 2 bodies by area" in im.report
    assert len(im.mesh.vertices) < len(sphere.vertices)
    assert not any("disconnected" in line for line in im.report)


def test_stray_faces_are_removed_and_sizes_checked(tmp_path):
    box = trimesh.creation.box(extents=(0.12, 0.20, 0.05))
    stray = np.array([[0.3, 0, 0], [0.301, 0, 0], [0.3, 0.001, 0]])
    V = np.concatenate([box.vertices, stray])
    F = np.concatenate([box.faces, [[8, 9, 10]]])
    write_obj(tmp_path / "box.obj", V, F)
    im = import_mesh(tmp_path / "box.obj", "box", units="m")
    assert im.report[0].startswith("removed 1 stray body (1 face, ") and im.watertight, im.report
    assert not any("bodies" in line for line in im.report)
    np.testing.assert_allclose(im.mesh.extents, [0.12, 0.20, 0.05], atol=1e-9)
    big = trimesh.creation.box(extents=(0.12, 0.40, 0.05))
    write_obj(tmp_path / "big.obj", big.vertices, big.faces)
    im = import_mesh(tmp_path / "big.obj", "box", units="m")
    assert im.report == ["size: 40.0 cm along y is outside the box range 6.0-26.0 cm "
                         "(kept: only unit conversion ever scales a mesh)"]


def test_open_mesh_orientation_is_outward(tmp_path):
    from chord.objects.sdf import MeshSDF

    sphere = trimesh.creation.icosphere(3, radius=0.04)
    keep = sphere.triangles_center[:, 1] < 0.03
    write_obj(tmp_path / "open.obj", sphere.vertices, sphere.faces[keep][:, ::-1])
    im = import_mesh(tmp_path / "open.obj", "bottle", up="+y", units="m")
    centre = apply(im.T_canon_source, np.zeros((1, 3)))  # the sphere's centre, source origin
    assert "inverted" in "\n".join(im.report)
    assert MeshSDF(im.mesh).inside(centre).tolist() == [True]  # outward faces: winding number +1 inside


def test_errors(tmp_path):
    with pytest.raises(FileNotFoundError, match="nope.obj"):
        import_mesh(tmp_path / "nope.obj", "box")
    (tmp_path / "m.xyz").write_text("0 0 0\n")
    with pytest.raises(ValueError, match=r"\.obj, \.ply, \.stl"):
        import_mesh(tmp_path / "m.xyz", "box")
    (tmp_path / "empty.obj").write_text("# nothing\n")
    with pytest.raises(ValueError, match="no triangles"):
        import_mesh(tmp_path / "empty.obj", "box")
    write_obj(tmp_path / "ok.obj", *(lambda b: (b.vertices, b.faces))(trimesh.creation.box()))
    with pytest.raises(ValueError, match="units"):
        import_mesh(tmp_path / "ok.obj", "box", units="inch")
    with pytest.raises(ValueError, match="unknown category"):
        import_mesh(tmp_path / "ok.obj", "teapot")
    with pytest.raises(ValueError, match="front= needs up="):
        import_mesh(tmp_path / "ok.obj", "box", front="+x")


def test_units_and_axis_helpers():
    box = get_category("box")
    expected = np.linalg.norm([(lo + hi) / 2 for lo, hi in box.extent_range])
    assert choose_units(expected, box) == "m"
    assert choose_units(expected * 100 * 2, box) == "cm"
    assert choose_units(expected * 1000 / 2.5, box) == "mm"
    np.testing.assert_array_equal(parse_axis("-Y"), [0, -1, 0])
    np.testing.assert_array_equal(parse_axis("z"), [0, 0, 1])


def test_the_import_command_takes_signed_axes_and_names_its_flags(tmp_path, capsys):
    from chord.cli import main
    from chord.cli.entry import join_axis_values

    assert join_axis_values(["objects", "import", "m.obj", "--up", "-x", "--front=+z", "--out", "o.obj"]) == [
        "objects", "import", "m.obj", "--up=-x", "--front=+z", "--out", "o.obj"]
    cyl = trimesh.creation.cylinder(radius=0.035, height=0.25, sections=32)  # its axis along source z
    write_obj(tmp_path / "c.obj", cyl.vertices @ np.array([[0, 0, 1], [0, 1, 0], [-1, 0, 0.0]]).T, cyl.faces)
    # its axis now runs along source x: "--up -x" (the value a separate argument) must parse
    assert main(["objects", "import", str(tmp_path / "c.obj"), "--category", "bottle", "--up", "-x", "--units", "m",
                 "--out", str(tmp_path / "b.obj")]) == 0
    v, _ = read_obj(tmp_path / "b.obj")
    assert np.ptp(v[:, 1]) == pytest.approx(0.25, abs=1e-6)  # the cylinder's length is canonical y
    assert main(["objects", "import", str(tmp_path / "c.obj"), "--category", "mug", "--units", "m",
                 "--out", str(tmp_path / "m.obj")]) == 2
    err = capsys.readouterr().err
    assert "give --up AXIS (the handle gives the front)" in err and len(err.strip().splitlines()) == 1


@pytest.mark.parametrize("category,seed", [("knife", 4), ("knife", 0), ("bottle", 2), ("trigger_sprayer", 4)])
def test_automatic_frames_of_generated_shapes_are_the_right_way_round(tmp_path, category, seed):
    """A generated instance, turned and written in cm, comes back in its own canonical frame: the
    knife's handle at -x and edge at -y, the bottle's cap and the sprayer's head up, the nozzle at +x
    (within the tilt principal axes leave, not a half turn off)."""
    from chord.objects.categories import sample_instance

    inst = sample_instance(category, seed)
    R = rotation(100 + seed)
    write_obj(tmp_path / "m.obj", inst.mesh.vertices @ R.T * 100, inst.mesh.faces)
    im = import_mesh(tmp_path / "m.obj", category)
    A = im.T_canon_source[:3, :3] / 0.01 @ R  # canonical(import) <- canonical(generator)
    assert A[1, 1] > np.cos(np.radians(16))  # up stays up
    if category != "bottle":  # a bottle may turn freely about its axis
        assert A[0, 0] > np.cos(np.radians(16))


def test_camera_given_up_takes_its_front_from_the_lens(tmp_path):
    from chord.objects.example_meshes import compact_camera

    cam = compact_camera()  # canonical: lens +z, grip -x
    for P in (np.eye(3)[[2, 0, 1]], np.array([[0, 0, -1.0], [0, 1, 0], [1, 0, 0]])):  # y -> z, lens -> x; y -> y, lens -> -x
        write_obj(tmp_path / "c.obj", cam.vertices @ P.T, cam.faces)
        up = "+" + "xyz"[int(np.argmax(P[:, 1]))]
        im = import_mesh(tmp_path / "c.obj", "camera", up=up, units="m")
        np.testing.assert_allclose(im.T_canon_source[:3, :3] @ P, np.eye(3), atol=1e-12)
    with pytest.raises(ValueError, match="give --up AXIS \\(the lens gives the front\\)"):
        import_mesh(tmp_path / "c.obj", "camera", units="m")


def test_mug_given_up_takes_its_front_from_the_handle(tmp_path):
    from chord.objects.categories import sample_instance

    inst = sample_instance("mug", 4)
    P = np.eye(3)[[2, 0, 1]]  # source = P @ canonical: canonical y -> source z, canonical x -> source y
    write_obj(tmp_path / "m.obj", inst.mesh.vertices @ P.T * 1000, inst.mesh.faces)
    im = import_mesh(tmp_path / "m.obj", "mug", up="+z")
    np.testing.assert_allclose(im.T_canon_source[:3, :3] / 0.001 @ P, np.eye(3), atol=1e-12)
