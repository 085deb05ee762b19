import numpy as np
import pytest
import torch
import trimesh

from chord.geometry.camera import project
from chord.metrics.pose import rotation_error_deg
from chord.objects.sdf_grid import SdfGrid
from chord.objects.symmetry import NO_SYMMETRY, REVOLUTION_Y, rotation_about
from chord.recon.objfit import fit_object_pose, object_points

K = np.array([[600.0, 0, 320], [0, 600, 240], [0, 0, 1]])
RADIUS, HALF_HEIGHT = 0.035, 0.09


def _pose(axis, angle_deg, t) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = rotation_about(np.asarray(axis, float), np.deg2rad(angle_deg))
    T[:3, 3] = t
    return T


def _visible_points(mesh: trimesh.Trimesh, T: np.ndarray, n: int = 2000) -> np.ndarray:
    """Points on the side of the convex ``mesh`` posed at ``T`` that faces a camera at the origin."""
    posed = mesh.copy()
    posed.apply_transform(T)
    pts, face = trimesh.sample.sample_surface(posed, 3 * n, seed=0)
    front = (posed.face_normals[face] * pts).sum(1) < 0
    return pts[front][:n]


def _perturbed(T: np.ndarray, seed: int) -> np.ndarray:
    """``T`` turned by 15 degrees about a random axis and moved by 15 mm in a random direction."""
    rng = np.random.default_rng(seed)
    d = rng.normal(size=3)
    out = T.copy()
    out[:3, :3] = rotation_about(rng.normal(size=3), np.deg2rad(15)) @ T[:3, :3]
    out[:3, 3] += 0.015 * d / np.linalg.norm(d)
    return out


def _cylinder_sdf(q: torch.Tensor) -> torch.Tensor:
    """Exact SDF of a capped cylinder about canonical y (symmetric about y by construction)."""
    d = torch.stack([(q[:, 0] ** 2 + q[:, 2] ** 2 + 1e-12).sqrt() - RADIUS, q[:, 1].abs() - HALF_HEIGHT], 1)
    return d.max(1).values.clamp_max(0) + d.clamp_min(0).norm(dim=1)


def _rot_err(T_a: np.ndarray, T_b: np.ndarray, symmetry=NO_SYMMETRY) -> float:
    R = lambda T: torch.from_numpy(T[None, :3, :3])  # noqa: E731
    return float(rotation_error_deg(R(T_a), R(T_b), symmetry)[0])


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_recovers_a_box_pose_from_its_visible_side(seed):
    box = trimesh.creation.box(extents=(0.12, 0.08, 0.05))
    T_true = _pose([0.5, 0.7, 0.2], 50, [0.02, -0.01, 0.5])
    points = _visible_points(box, T_true)
    T0 = _perturbed(T_true, seed)
    assert _rot_err(T0, T_true) > 14 and np.linalg.norm(T0[:3, 3] - T_true[:3, 3]) > 0.014
    fit = fit_object_pose(points, SdfGrid.from_mesh(box, spacing=0.003), T0)
    assert _rot_err(fit.T_cam_obj, T_true) < 2.0
    assert np.linalg.norm(fit.T_cam_obj[:3, 3] - T_true[:3, 3]) < 0.002
    assert fit.inlier_fraction > 0.99 and fit.rms_sdf < 5e-4


def test_symmetric_prior_fit_ignores_the_rotation_about_its_axis():
    cyl = trimesh.creation.cylinder(radius=RADIUS, height=2 * HALF_HEIGHT, sections=128)
    cyl.apply_transform(_pose([1, 0, 0], 90, [0, 0, 0]))  # trimesh's cylinder runs along z; the prior's along y
    T_true = _pose([1.0, 0.2, 0.4], 40, [-0.03, 0.02, 0.45])
    points = _visible_points(cyl, T_true)
    T0 = _perturbed(T_true, 3)
    turn = _pose([0, 1, 0], 70, [0, 0, 0])  # the same start, turned about the symmetry axis
    fits = [fit_object_pose(points, _cylinder_sdf, T, symmetry=REVOLUTION_Y) for T in (T0, T0 @ turn)]
    for fit in fits:
        assert _rot_err(fit.T_cam_obj, T_true, REVOLUTION_Y) < 2.0
        assert np.linalg.norm(fit.T_cam_obj[:3, 3] - T_true[:3, 3]) < 0.002
    # the same answer, still turned about the axis: the fit is equivariant and does not move along it
    np.testing.assert_allclose(fits[1].T_cam_obj, fits[0].T_cam_obj @ turn, atol=1e-5)
    # the rotation relative to the start is a pure swing: it has no component about the axis
    rel = (np.linalg.inv(T0) @ fits[0].T_cam_obj)[:3, :3]
    assert abs(rel[0, 2] - rel[2, 0]) < 1e-6  # the y part of the relative rotation's axis
    # without the symmetry, the start's turn about the axis would be an error the fit cannot see
    assert _rot_err(fits[1].T_cam_obj, T_true) > 60


def test_object_points_invert_the_projection():
    rng = np.random.default_rng(0)
    depth = rng.uniform(0.3, 0.8, size=(24, 32))
    mask = rng.random((24, 32)) < 0.5
    pts = object_points(depth, mask, K, max_points=10_000)
    rows, cols = np.nonzero(mask)
    assert pts.shape == (mask.sum(), 3)
    np.testing.assert_allclose(pts[:, 2], depth[rows, cols])
    np.testing.assert_allclose(project(pts, K), np.stack([cols + 0.5, rows + 0.5], 1), atol=1e-9)
    sub = object_points(torch.from_numpy(depth), torch.from_numpy(mask), torch.from_numpy(K), max_points=50)
    assert sub.shape == (50, 3) and len({tuple(p) for p in sub.round(12)}) == 50
    assert np.isin(sub[:, 2], pts[:, 2]).all()


def test_bad_input_is_refused():
    depth, mask = np.ones((4, 5)), np.ones((4, 5), bool)
    with pytest.raises(ValueError, match="same size"):
        object_points(depth, mask[:3], K)
    with pytest.raises(ValueError, match="NaN or inf under the mask"):
        object_points(np.where(mask, np.nan, 1.0), mask, K)
    with pytest.raises(ValueError, match="max_points"):
        object_points(depth, mask, K, max_points=0)
    with pytest.raises(ValueError, match=r"K must be a finite \(3,3\)"):
        object_points(depth, mask, K[:2])
    pts = object_points(depth, mask, K)
    cases = [
        (dict(points_cam=pts[:, :2]), r"\(N,3\) with N >= 6"),
        (dict(points_cam=pts[:5]), r"\(N,3\) with N >= 6"),
        (dict(points_cam=np.where(pts > 0, np.nan, 0)), "NaN or inf"),
        (dict(T_cam_obj=np.eye(3)), r"finite \(4,4\)"),
        (dict(T_cam_obj=np.diag([1.0, 1, -1, 1])), "not a proper rotation"),
        (dict(huber=0.0), "huber must be positive"),
    ]
    for change, message in cases:
        args = dict(points_cam=pts, sdf=_cylinder_sdf, T_cam_obj=np.eye(4)) | change
        with pytest.raises(ValueError, match=message):
            fit_object_pose(**args)


def test_turned_starts_find_a_handle_on_the_far_side():
    from chord.objects.categories import get_category
    from chord.recon.objfit import fit_object_pose_turns

    body = trimesh.creation.cylinder(radius=RADIUS, height=2 * HALF_HEIGHT)
    body.apply_transform(_pose([1, 0, 0], -90, [0, 0, 0]))  # axis z -> canonical y
    handle = trimesh.creation.box(extents=(0.04, 0.08, 0.015))
    handle.apply_translation([RADIUS + 0.015, 0, 0])  # towards +x, as the mug's canonical frame has it
    mug = trimesh.util.concatenate([body, handle])
    T_true = _pose([0.3, 0.2, 0.1], 20, [0.0, 0.0, 0.45])
    posed = mug.copy()
    posed.apply_transform(T_true)
    points = trimesh.sample.sample_surface(posed, 3000, seed=0)[0]  # all round: the handle is seen
    T0 = T_true @ _pose([0, 1, 0], 160, [0, 0, 0])  # the handle on the far side of the start
    sdf = SdfGrid.from_mesh(mug, spacing=0.003)
    one = fit_object_pose(points, sdf, T0)
    four = fit_object_pose_turns(points, sdf, T0, turns=4)
    assert _rot_err(one.T_cam_obj, T_true) > 30  # a local minimum: the body fits, the handle does not
    assert _rot_err(four.T_cam_obj, T_true) < 2.0 and four.inlier_fraction > one.inlier_fraction
    assert get_category("mug").pose_fit_turns == 4 and get_category("box").pose_fit_turns == 1
    with pytest.raises(ValueError, match="turns must be at least 1"):
        fit_object_pose_turns(points, sdf, T0, turns=0)
