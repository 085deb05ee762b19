"""Import a real object mesh into its category's canonical frame (units, axes, centre, repair).

See :func:`import_mesh`. The canonical frames are declared in :mod:`chord.objects.categories`.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import trimesh
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from chord.geometry.mesh import face_parts
from chord.objects.categories import Category, get_category

SUPPORTED_EXTENSIONS = (".obj", ".ply", ".stl")
UNIT_SCALES = {"m": 1.0, "cm": 0.01, "mm": 0.001}
_AXIS_RE = re.compile(r"^\s*([+-]?)\s*([xyz])\s*$", re.IGNORECASE)
_SKEW_REL_TOL = 1e-4  # |skewness| below this counts as symmetric: fall back to a sign convention
STRAY_BODY_AREA = 0.002
"""A body with less than this fraction of the surface area (or under 4 faces) is a stray and is removed."""
REMESH_STEPS = 128
"""Grid steps per axis of the winding-number remesh that closes meshes repair left open."""


@dataclass
class ImportedMesh:
    """A mesh in its category's canonical frame.

    Attributes:
        mesh: the repaired ``trimesh.Trimesh`` in the canonical frame (m), centred on its
            axis-aligned bounding box.
        T_canon_source: (4,4) ``x_canon = T[:3,:3] @ x_source + T[:3,3]``; ``T[:3,:3] = s R``
            with ``s`` the unit scale and ``R`` a proper rotation.
        units: the source units used, ``"m"``, ``"cm"`` or ``"mm"``.
        watertight: whether the repaired mesh is watertight.
        report: every repair done and every problem that remains, one line each.
        category: the category name.
    """

    mesh: trimesh.Trimesh
    T_canon_source: np.ndarray
    units: str
    watertight: bool
    report: list[str] = field(default_factory=list)
    category: str = ""


def parse_axis(spec: str) -> np.ndarray:
    """(3,) unit vector of an axis spec such as ``"+z"``, ``"-y"`` or ``"x"`` (sign optional)."""
    m = _AXIS_RE.match(str(spec))
    if not m:
        raise ValueError(f"bad axis {spec!r}; use one of +x, -x, +y, -y, +z, -z")
    v = np.zeros(3)
    v["xyz".index(m.group(2).lower())] = -1.0 if m.group(1) == "-" else 1.0
    return v


def _load(path: Path) -> trimesh.Trimesh:
    if not path.is_file():
        raise FileNotFoundError(f"mesh file not found: {path}")
    if path.suffix.lower() not in SUPPORTED_EXTENSIONS:
        raise ValueError(f"unsupported mesh format {path.suffix!r} ({path}); supported: {', '.join(SUPPORTED_EXTENSIONS)}")
    try:
        mesh = trimesh.load(path, force="mesh", process=False)
    except Exception as e:  # trimesh raises many types for malformed files
        raise ValueError(f"cannot read mesh {path}: {e}") from e
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0 or len(mesh.vertices) == 0:
        raise ValueError(f"mesh file {path} contains no triangles")
    if not np.isfinite(mesh.vertices).all():
        raise ValueError(f"mesh file {path} has NaN or infinite vertex coordinates")
    # keep geometry only: colours/uv/normals would stop duplicate vertices from merging
    return trimesh.Trimesh(vertices=np.asarray(mesh.vertices, np.float64), faces=np.asarray(mesh.faces, np.int64),
                           process=False)


def face_components(mesh: trimesh.Trimesh) -> tuple[int, np.ndarray]:
    """Number of edge-connected face components and the (F,) component label of each face
    (:func:`chord.geometry.mesh.face_parts`)."""
    label = face_parts(mesh.faces)
    return (int(label.max()) + 1 if len(label) else 0), label


def boundary_loop_count(mesh: trimesh.Trimesh) -> int:
    """Number of connected boundary curves (edges used by exactly one face)."""
    edges = mesh.edges_sorted
    _, inverse, counts = np.unique(edges, axis=0, return_inverse=True, return_counts=True)
    boundary = edges[counts[inverse.ravel()] == 1]
    if len(boundary) == 0:
        return 0
    verts, idx = np.unique(boundary, return_inverse=True)
    idx = idx.reshape(-1, 2)
    graph = coo_matrix((np.ones(len(idx)), (idx[:, 0], idx[:, 1])), shape=(len(verts), len(verts)))
    return int(connected_components(graph, directed=False)[0])


def _signed_volume(vertices: np.ndarray, faces: np.ndarray) -> float:
    tri = vertices[faces]
    tri = tri - tri.reshape(-1, 3).mean(0)  # about the centroid: less dependent on the origin if open
    return float(np.einsum("fi,fi->f", tri[:, 0], np.cross(tri[:, 1], tri[:, 2])).sum() / 6.0)


def repair_mesh(mesh: trimesh.Trimesh, keep_largest: bool = False) -> list[str]:
    """Repair ``mesh`` in place and return the report lines.

    Steps: merge duplicate vertices (exact up to 1e-8), remove degenerate and duplicate faces and
    unreferenced vertices, make the winding consistent, fill holes (``trimesh.repair.fill_holes``;
    undone if it closes none), orient every body outwards (positive volume about its centroid),
    remove stray bodies (under :data:`STRAY_BODY_AREA` of the area or under 4 faces), optionally
    keep only the connected component with the largest area. Then list what is still wrong.
    """
    report: list[str] = []
    n = len(mesh.vertices)
    mesh.merge_vertices(merge_tex=True, merge_norm=True)
    if len(mesh.vertices) < n:
        report.append(f"merged {n - len(mesh.vertices)} duplicate vertices")
    for what, mask in (("degenerate", mesh.nondegenerate_faces), ("duplicate", mesh.unique_faces)):
        keep = mask()
        if not keep.all():
            mesh.update_faces(keep)
            report.append(f"removed {int((~keep).sum())} {what} faces")
    if len(mesh.faces) == 0:
        raise ValueError("the mesh has no non-degenerate faces")
    n = len(mesh.vertices)
    mesh.remove_unreferenced_vertices()
    if len(mesh.vertices) < n:
        report.append(f"removed {n - len(mesh.vertices)} unreferenced vertices")

    before = mesh.faces.copy()
    trimesh.repair.fix_winding(mesh)
    flipped = int((mesh.faces != before).any(1).sum())
    if flipped:
        report.append(f"flipped {flipped} faces for consistent winding")

    n_bodies, label = face_components(mesh)
    if n_bodies > 1:  # slivers and single stray faces are not bodies of the object: drop them
        area = np.bincount(label, weights=mesh.area_faces, minlength=n_bodies)
        count = np.bincount(label, minlength=n_bodies)
        stray = (area < STRAY_BODY_AREA * area.sum()) | (count < 4)
        if stray.any() and not stray.all():
            mesh.update_faces(~stray[label])
            mesh.remove_unreferenced_vertices()
            report.append(f"removed {int(stray.sum())} stray {'body' if stray.sum() == 1 else 'bodies'} "
                          f"({int(count[stray].sum())} face{'s' if count[stray].sum() > 1 else ''}, "
                          f"{100 * area[stray].sum() / area.sum():.2f}% of the area)")
    if not mesh.is_watertight:
        loops, n_faces = boundary_loop_count(mesh), len(mesh.faces)
        trimesh.repair.fill_holes(mesh)
        added, left = len(mesh.faces) - n_faces, boundary_loop_count(mesh)
        if added and left < loops:
            report.append(f"filled {loops - left} of {loops} holes with {added} faces")
        elif added:  # faces went in but closed nothing (e.g. they made non-manifold edges): undo
            mesh.update_faces(np.arange(n_faces))

    n_bodies, label = face_components(mesh)
    flip = np.zeros(len(mesh.faces), bool)
    for b in range(n_bodies):
        faces = label == b
        if _signed_volume(mesh.vertices, mesh.faces[faces]) < 0:
            flip |= faces
    if flip.any():
        open_note = "" if mesh.is_watertight else " (judged by volume about the centroid: the mesh is open)"
        mesh.faces = np.where(flip[:, None], mesh.faces[:, ::-1], mesh.faces)
        report.append(f"inverted {int(flip.sum())} faces of inside-out bodies to face outwards{open_note}")

    if keep_largest and n_bodies > 1:
        area = np.bincount(label, weights=mesh.area_faces, minlength=n_bodies)
        mesh.update_faces(label == int(np.argmax(area)))
        mesh.remove_unreferenced_vertices()
        report.append(f"kept the largest of {n_bodies} bodies by area")
        n_bodies = 1

    if not mesh.is_watertight:
        loops = boundary_loop_count(mesh)
        problem = f"{loops} boundary loops" if loops else "non-manifold edges"
        report.append(f"not watertight after repair: {problem}")
    if not mesh.is_winding_consistent:
        report.append("winding still inconsistent (non-manifold or non-orientable)")
    if n_bodies > 1:
        report.append(f"{n_bodies} disconnected bodies")
    return report


def _surface_moments(vertices: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """Area-weighted surface mean (3,), covariance (3,3) and total area, exact per triangle."""
    tri = vertices[faces]
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    total = float(area.sum())
    if not total > 0:
        raise ValueError("the mesh has zero surface area")
    mean = (area[:, None] * tri.mean(1)).sum(0) / total
    t = tri - mean
    s = t.sum(1)
    # integral of x x^T over a triangle = A/12 (sum_i v_i v_i^T + s s^T), s = sum_i v_i
    second = np.einsum("f,fij->ij", area, np.einsum("fki,fkj->fij", t, t) + np.einsum("fi,fj->fij", s, s)) / 12
    return mean, second / total, total


def _third_moments(vertices: np.ndarray, faces: np.ndarray, mean: np.ndarray, axes: np.ndarray) -> np.ndarray:
    """(K,) area integral of ((x - mean) . axes[k])^3 over the surface, exact per triangle.

    For a linear f over a triangle of area A, the integral of f^3 is A/10 times the complete
    homogeneous symmetric polynomial h3 of the corner values.
    """
    tri = vertices[faces] - mean
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    f = tri @ axes.T  # (F,3 corners,K)
    a, b, c = f[:, 0], f[:, 1], f[:, 2]
    h3 = a**3 + b**3 + c**3 + a * a * (b + c) + b * b * (a + c) + c * c * (a + b) + a * b * c
    return (area[:, None] * h3).sum(0) / 10


def _orient_by_skew(vertices, faces, mean, axes: np.ndarray, scale: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Flip each row of ``axes`` (K,3) to give positive third moment; returns axes and the
    reliability |skewness| per axis. Near-symmetric axes make their largest component positive."""
    skew = _third_moments(vertices, faces, mean, axes) / np.maximum(scale, 1e-300)
    axes = axes.copy()
    for k in range(len(axes)):
        if abs(skew[k]) > _SKEW_REL_TOL:
            sign = np.sign(skew[k])
        else:
            sign = np.sign(axes[k][np.argmax(np.abs(axes[k]) + 1e-9 * np.arange(3)[::-1])])
        axes[k] *= sign
    return axes, np.abs(skew)


def _estimated_rotation(mesh: trimesh.Trimesh, cat: Category) -> np.ndarray:
    """(3,3) R with canonical = R @ source, from principal axes and skewness."""
    if cat.principal_axes is None:
        flags = {"mug": "--up AXIS (the handle gives the front)",
                 "camera": "--up AXIS (the lens gives the front)"}.get(cat.name, "--up AXIS --front AXIS")
        raise ValueError(f"a {cat.name}'s axes cannot be estimated from its shape: give {flags}, e.g. --up +z "
                         f"({cat.frame}; import_mesh(up=, front=))")
    mean, cov, total = _surface_moments(mesh.vertices, mesh.faces)
    w, vecs = np.linalg.eigh(cov)
    order = np.argsort(w)[::-1]
    axes = vecs[:, order].T  # rows: long, mid, short
    std = np.sqrt(np.maximum(w[order], 0))
    axes, reliability = _orient_by_skew(mesh.vertices, mesh.faces, mean, axes, total * std**3)
    R = np.zeros((3, 3))
    for k, target in enumerate(cat.principal_axes):
        R[target] = axes[k]
    if np.linalg.det(R) < 0:
        weakest = int(np.argmin(reliability))
        R[cat.principal_axes[weakest]] *= -1
    return R


def _rotation_from_up(mesh: trimesh.Trimesh, cat: Category, up: np.ndarray) -> np.ndarray:
    """(3,3) R with R @ up = +y; x and z by the principal-axis rule in the plane normal to up, or
    (no rule) x = the first source axis of (+x, +y, +z) not along up, z = x cross y."""
    R = np.zeros((3, 3))
    R[1] = up
    if cat.principal_axes is None:
        R[0] = np.eye(3)[[i for i in range(3) if up[i] == 0][0]]
    else:
        mean, cov, total = _surface_moments(mesh.vertices, mesh.faces)
        basis = np.eye(3)[[i for i in range(3) if up[i] == 0]]  # (2,3) source axes spanning the plane
        w, vecs = np.linalg.eigh(basis @ cov @ basis.T)
        longer = vecs[:, int(np.argmax(w))] @ basis
        longer, _ = _orient_by_skew(mesh.vertices, mesh.faces, mean, longer[None], total * np.sqrt(max(w.max(), 0)) ** 3)
        # of canonical x and z, the one earlier in principal_axes receives the longer in-plane direction
        rank = {a: i for i, a in enumerate(cat.principal_axes)}
        target = 0 if rank[0] < rank[2] else 2
        R[target] = longer[0]
        if target == 2:
            R[0] = np.cross(R[1], R[2])
    R[2] = np.cross(R[0], R[1])
    return R


_FLIP_X = np.diag([-1.0, 1.0, -1.0])  # half turn about y: x and z change sign
_FLIP_Y = np.diag([1.0, -1.0, -1.0])  # half turn about x: y and z change sign


def _knife_flips(v: np.ndarray, flip_up: bool) -> np.ndarray:
    """The handle (thicker along z) at -x; the spine at +y: where the blade leaves the handle, its
    back (spine) runs close to the handle's top while its edge hangs well below the handle."""
    from chord.objects.anchors import knife_handle_bins, profile

    R = np.eye(3)
    centres, thick = profile(v[:, 0], v[:, 2], 40, np.ptp)
    if np.nanmean(thick[-8:]) > np.nanmean(thick[:8]):
        R = _FLIP_X
        v = v @ R.T
        centres, thick = profile(v[:, 0], v[:, 2], 40, np.ptp)
    n = knife_handle_bins(np.nan_to_num(thick))
    if not flip_up or n is None or n + 4 > len(centres):
        return R
    step = centres[1] - centres[0]
    x_end = centres[n - 1] + step / 2
    handle = v[(v[:, 0] > x_end - 5 * step) & (v[:, 0] < x_end - 2 * step)]  # the last bins may hold the heel
    heel = v[(v[:, 0] > x_end + step) & (v[:, 0] < x_end + 5 * step)]
    if len(handle) < 10 or len(heel) < 10:
        return R
    top_gap = abs(heel[:, 1].max() - handle[:, 1].max())
    bottom_gap = abs(heel[:, 1].min() - handle[:, 1].min())
    return _FLIP_Y @ R if top_gap > bottom_gap else R


def _radius_profile_ends(v: np.ndarray) -> tuple[float, float]:
    y = v[:, 1]
    lo, hi = y.min(), y.max()
    r = np.linalg.norm(v[:, [0, 2]] - np.median(v[:, [0, 2]], axis=0), axis=1)
    return float(r[y < lo + 0.15 * (hi - lo)].max()), float(r[y > hi - 0.15 * (hi - lo)].max())


def _bottle_flips(v: np.ndarray, flip_up: bool) -> np.ndarray:
    """The cap (the narrower end) at +y."""
    bottom, top = _radius_profile_ends(v)
    return _FLIP_Y if flip_up and top > bottom else np.eye(3)


def _sprayer_flips(v: np.ndarray, flip_up: bool) -> np.ndarray:
    """The bottle (the end wider along z, the thin axis) at -y, so the head is at +y; the nozzle
    (the head's reach out sideways past the bottle's mid-height axis) towards +x."""
    R = np.eye(3)
    y = v[:, 1]
    lo, hi = y.min(), y.max()
    if flip_up and np.ptp(v[y > hi - 0.3 * (hi - lo), 2]) > np.ptp(v[y < lo + 0.3 * (hi - lo), 2]):
        R = _FLIP_Y
        v = v @ R.T
    mid = v[(v[:, 1] > lo + 0.3 * (hi - lo)) & (v[:, 1] < lo + 0.6 * (hi - lo)), 0]
    axis = (mid.min() + mid.max()) / 2
    head = v[v[:, 1] > hi - 0.3 * (hi - lo), 0]
    if (head.max() - axis) + (head.min() - axis) < 0:
        R = _FLIP_X @ R
    return R


ORIENTATION_RULES = {"knife": _knife_flips, "bottle": _bottle_flips, "trigger_sprayer": _sprayer_flips}
"""Per category, the half turns that fix what principal axes and skewness leave to chance
(the knife's handle end and edge side, the bottle's cap end, the sprayer's head and nozzle).
Each takes surface points in the canonical frame and whether the up axis may flip (it was not given)."""


def _surface_samples(mesh: trimesh.Trimesh) -> np.ndarray:
    """Area-weighted surface points (vertex density varies with the tessellation); the same
    points, moved, for any pose of the mesh."""
    from chord.objects.sdf import sample_surface_points

    return sample_surface_points(mesh.vertices, mesh.faces, 20_000, np.random.default_rng(0))


def _horizontal_axes(up: np.ndarray) -> list[tuple[np.ndarray, np.ndarray]]:
    """The four signed source axes normal to the axis ``up``, each with the other horizontal axis."""
    idx = [i for i in range(3) if up[i] == 0]
    return [(sign * np.eye(3)[i], np.eye(3)[j]) for i, j in (idx, idx[::-1]) for sign in (1.0, -1.0)]


def _mug_front(mesh: trimesh.Trimesh, up: np.ndarray) -> np.ndarray:
    """Source axis (signed, normal to ``up``) pointing from the body's axis to the handle: of the
    four, the one along which the surface reaches farthest from the surface's median."""
    v = _surface_samples(mesh)
    v = v - np.median(v, axis=0)
    return max(_horizontal_axes(up), key=lambda ab: float((v @ ab[0]).max()))[0]


def _camera_front(mesh: trimesh.Trimesh, up: np.ndarray) -> np.ndarray:
    """Source axis (signed, normal to ``up``) that becomes canonical +x for a camera: the lens is the
    narrow part at one end of a horizontal axis (its end quarter has the smallest cross-section box),
    the lens axis becomes +z and x = y cross z (so the grip is at -x, the user's right)."""
    v = _surface_samples(mesh)

    def end_section(ab) -> float:
        t = v @ ab[0]
        end = v[t > t.max() - 0.25 * np.ptp(t)]
        return float(np.ptp(end @ ab[1]) * np.ptp(end @ up))

    return np.cross(up, min(_horizontal_axes(up), key=end_section)[0])


def _rotation(mesh: trimesh.Trimesh, cat: Category, up: str | None, front: str | None) -> np.ndarray:
    if up is None:
        if front is not None:
            raise ValueError("--front needs --up as well (import_mesh: front= needs up=)")
        R = _estimated_rotation(mesh, cat)
    else:
        u = parse_axis(up)
        if front is not None:
            f = parse_axis(front)
            if abs(float(u @ f)) > 0:
                raise ValueError(f"up {up!r} and front {front!r} must be different axes")
            return np.stack([f, u, np.cross(f, u)])
        if cat.name in ("mug", "camera"):  # the handle, or the lens, gives the front
            f = (_mug_front if cat.name == "mug" else _camera_front)(mesh, u)
            return np.stack([f, u, np.cross(f, u)])
        if cat.principal_axes is None:
            raise ValueError(f"a {cat.name}'s front cannot be estimated from its shape: give --front AXIS too "
                             f"({cat.frame}; import_mesh(front=))")
        R = _rotation_from_up(mesh, cat, u)
    rule = ORIENTATION_RULES.get(cat.name)
    return R if rule is None else rule(_surface_samples(mesh) @ R.T, up is None) @ R


def remesh_watertight(mesh: trimesh.Trimesh, steps: int = REMESH_STEPS) -> trimesh.Trimesh:
    """A closed surface of an open mesh: the 0.5 level of its generalised winding number (which
    stays meaningful with holes) on a grid of ``steps`` points along every axis of its box."""
    from chord.geometry.marching import evaluate_points, mesh_from_grid
    from chord.objects.sdf import MeshSDF

    msdf = MeshSDF(mesh)
    pad = 3.0 * mesh.extents / (steps - 7) + 1e-5  # three steps of margin: the grid's border is outside
    lo, hi = mesh.bounds[0] - pad, mesh.bounds[1] + pad
    axes = [np.linspace(lo[i], hi[i], steps) for i in range(3)]
    points = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
    values = evaluate_points(lambda p: 0.5 - msdf.winding_number(p), points).reshape((steps,) * 3)
    if not (values < 0).any():
        raise ValueError("the mesh encloses no volume (winding number below 0.5 everywhere): it cannot be closed")
    out = mesh_from_grid(values, lo, (hi - lo) / (steps - 1), 0.0)
    if len(out.faces) == 0:
        raise ValueError("the mesh encloses no volume (winding number below 0.5 everywhere): it cannot be closed")
    return out


def size_warnings(extents: np.ndarray, cat: Category) -> list[str]:
    """One line per canonical axis whose extent (m) lies outside ``cat.extent_range``."""
    out = []
    for axis, e, (lo, hi) in zip("xyz", extents, cat.extent_range, strict=True):
        if not lo <= e <= hi:
            out.append(f"size: {e * 100:.1f} cm along {axis} is outside the {cat.name} range "
                       f"{lo * 100:.1f}-{hi * 100:.1f} cm (kept: only unit conversion ever scales a mesh)")
    return out


def choose_units(diagonal: float, cat: Category) -> str:
    """The unit among m, cm, mm whose scaled ``diagonal`` is nearest (in log) to the category's
    expected bounding-box diagonal (the norm of the ``extent_range`` midpoints)."""
    expected = float(np.linalg.norm([(lo + hi) / 2 for lo, hi in cat.extent_range]))
    if not diagonal > 0:
        raise ValueError("the mesh has a zero-size bounding box")
    return min(UNIT_SCALES, key=lambda u: abs(math.log(diagonal * UNIT_SCALES[u] / expected)))


def import_mesh(
    path: str | Path,
    category: str,
    up: str | None = None,
    front: str | None = None,
    units: str = "auto",
    keep_largest: bool = False,
    remesh: bool = True,
) -> ImportedMesh:
    """Load a real mesh (.obj/.ply/.stl), repair it and put it into ``category``'s canonical frame.

    Axes: ``up`` names the source axis (``"+z"``, ``"-y"``, ``"x"``...) that becomes canonical +y,
    ``front`` the one that becomes canonical +x (z = x cross y). With ``up`` only, x and z come
    from the category's principal-axis rule applied in the plane normal to ``up`` (the longer
    in-plane principal direction goes to whichever of x, z the rule ranks first, signed by
    skewness), or, for a category without a rule, x is the first of source +x, +y, +z not along
    ``up``. With neither, the area-weighted principal axes of the surface are assigned by
    ``principal_axes`` (longest, middle, shortest), each signed so the surface's third moment
    along it is positive (near-symmetric axes: largest component positive), and the least skewed
    axis is flipped if needed for a proper rotation. A category whose ``principal_axes`` is None
    needs ``up`` (and ``front``).

    Units/scale policy: ``units`` is ``"m"``, ``"cm"``, ``"mm"`` or ``"auto"``; auto picks the one
    whose bounding-box diagonal (after rotation) is nearest, on a log scale, to the category's
    expected diagonal (norm of the ``extent_range`` midpoints). The only scaling ever applied is
    that unit conversion: the metric size of the object is kept, even if outside ``extent_range``.

    Automatic frames are then fixed by the category's :data:`ORIENTATION_RULES` (a knife's handle
    at -x and edge at -y, a bottle's cap at +y, a sprayer's head at +y and nozzle at +x); a mug
    given only ``up`` takes its front (+x) from the handle, a camera from its lens (the narrow end of a
    horizontal axis becomes +z).

    The result is centred on its axis-aligned bounding box (as the generators' instances are).
    Repairs (see :func:`repair_mesh`) and remaining problems are listed in ``report``; a mesh
    repair leaves open is, with ``remesh``, replaced by the closed surface of
    :func:`remesh_watertight`; sizes outside the category's ``extent_range`` are reported.

    Raises:
        FileNotFoundError: missing file. ValueError: unsupported extension, empty mesh, bad
        axis or units, or a category that needs ``up``.
    """
    path = Path(path)
    cat = get_category(category)
    if units not in (*UNIT_SCALES, "auto"):
        raise ValueError(f"bad units {units!r}; choose one of m, cm, mm, auto")
    mesh = _load(path)
    report = repair_mesh(mesh, keep_largest=keep_largest)
    R = _rotation(mesh, cat, up, front)
    rotated = mesh.vertices @ R.T
    if units == "auto":
        units = choose_units(float(np.linalg.norm(np.ptp(rotated, axis=0))), cat)
    s = UNIT_SCALES[units]
    scaled = rotated * s
    centre = (scaled.min(0) + scaled.max(0)) / 2
    T = np.eye(4)
    T[:3, :3] = s * R
    T[:3, 3] = -centre
    out = trimesh.Trimesh(vertices=scaled - centre, faces=mesh.faces.copy(), process=False)
    if remesh and not out.is_watertight:
        out = remesh_watertight(out)
        report.append(f"remeshed as a closed surface (the winding number's 0.5 level on a {REMESH_STEPS}-step grid): "
                      f"{len(out.faces)} faces, watertight {out.is_watertight}")
    report += size_warnings(out.extents, cat)
    return ImportedMesh(mesh=out, T_canon_source=T, units=units, watertight=bool(out.is_watertight), report=report,
                        category=cat.name)
