"""Solid-modelling helpers for the category generators, on top of manifold3d.

Every builder returns a ``manifold3d.Manifold`` (a closed, oriented, 2-manifold solid), so
that unions and differences of the parts stay watertight; :func:`to_trimesh` converts the
result. Coordinates are metres; profiles for :func:`lathe` are (r, y) polylines revolved
about the +y axis.
"""

from __future__ import annotations

import numpy as np
import trimesh
from manifold3d import CrossSection, Manifold, OpType

SEGMENTS = 64  # circular resolution of revolved parts
_ADD = OpType.Add


def _ccw(polygon: np.ndarray) -> np.ndarray:
    x, y = polygon[:, 0], polygon[:, 1]
    area = 0.5 * np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y)
    return polygon if area > 0 else polygon[::-1]


def polygon(points: np.ndarray) -> CrossSection:
    """A 2D cross-section from one (N,2) simple polygon (either orientation)."""
    return CrossSection([_ccw(np.asarray(points, dtype=np.float64))])


def _transform(solid: Manifold, R: np.ndarray, t: np.ndarray | None = None) -> Manifold:
    M = np.zeros((3, 4))
    M[:, :3] = R
    if t is not None:
        M[:, 3] = t
    return solid.transform(M)


# Manifold revolves about the cross-section's y axis and makes it the solid's z axis; this
# rotation (x, y, z) -> (x, z, -y) brings that axis back to +y.
_Z_TO_Y = np.array([[1.0, 0, 0], [0, 0, 1], [0, -1, 0]])


def lathe(profile_ry: np.ndarray, segments: int = SEGMENTS) -> Manifold:
    """Revolve a closed (N,2) profile of (r >= 0, y) points about the +y axis.

    The profile should run along the axis (r = 0) where the solid is closed there.
    """
    section = polygon(np.asarray(profile_ry, dtype=float))
    return _transform(Manifold.revolve(section, circular_segments=segments), _Z_TO_Y)


def base_fillet(radius: float, fillet: float, n: int = 7) -> list[list[float]]:
    """(r, y) points of a quarter-circle fillet of radius ``fillet`` rounding the bottom edge
    of a revolved profile of outer ``radius`` standing on y = 0, from the bottom to the side."""
    return [[radius - fillet + fillet * np.cos(t), fillet + fillet * np.sin(t)] for t in np.linspace(-np.pi / 2, 0, n)]


def extrude_z(points_xy: np.ndarray, thickness: float, z_center: float = 0.0) -> Manifold:
    """Extrude an (N,2) xy polygon to a slab of ``thickness`` along z, centred on ``z_center``."""
    slab = Manifold.extrude(polygon(points_xy), thickness)
    return slab.translate((0.0, 0.0, z_center - thickness / 2))


def sphere(center, radius: float, segments: int = 24) -> Manifold:
    """A sphere of ``radius`` at ``center``."""
    return Manifold.sphere(radius, segments).translate(tuple(map(float, center)))


def ellipsoid(center, radii, segments: int = 24) -> Manifold:
    """An axis-aligned ellipsoid with semi-axes ``radii`` (3,) at ``center``."""
    return Manifold.sphere(1.0, segments).scale(tuple(map(float, radii))).translate(tuple(map(float, center)))


def rounded_box(extents, radius: float, center=(0.0, 0.0, 0.0), segments: int = 16) -> Manifold:
    """An axis-aligned box of ``extents`` (3,) with every edge rounded by ``radius``."""
    e = np.asarray(extents, dtype=float)
    c = np.asarray(center, dtype=float)
    radius = float(min(radius, e.min() / 2 * 0.999))
    if radius <= 1e-5:
        return Manifold.cube(tuple(e), center=True).translate(tuple(c))
    h = e / 2 - radius
    corners = [c + h * np.array([sx, sy, sz]) for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]
    return Manifold.batch_hull([sphere(p, radius, segments) for p in corners])


def cylinder(start, end, radius: float, radius_end: float | None = None, segments: int = SEGMENTS) -> Manifold:
    """A (possibly conical) cylinder from ``start`` to ``end`` (3,) with flat caps."""
    a, b = np.asarray(start, float), np.asarray(end, float)
    axis = b - a
    length = float(np.linalg.norm(axis))
    solid = Manifold.cylinder(length, radius, radius if radius_end is None else radius_end, segments)
    z = axis / length
    helper = np.array([1.0, 0, 0]) if abs(z[0]) < 0.9 else np.array([0, 1.0, 0])
    x = np.cross(helper, z)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    return _transform(solid, np.stack([x, y, z], axis=1), a)


def tube(path: np.ndarray, radius, segments: int = 20) -> Manifold:
    """A tube swept along an (N,3) polyline: the union of the hulls of consecutive spheres.

    ``radius`` is a scalar or an (N,) array (a tapering tube); the ends are rounded.
    """
    path = np.asarray(path, dtype=float)
    radii = np.broadcast_to(np.asarray(radius, dtype=float), (len(path),))
    balls = [sphere(p, r, segments) for p, r in zip(path, radii, strict=True)]
    return Manifold.batch_boolean(
        [Manifold.batch_hull([balls[i], balls[i + 1]]) for i in range(len(balls) - 1)], _ADD
    )


def union(*solids: Manifold) -> Manifold:
    """Boolean union of the solids."""
    return Manifold.batch_boolean(list(solids), _ADD)


def smooth_polyline(points: np.ndarray, n: int) -> np.ndarray:
    """Resample an (M,D) control polyline as a uniform Catmull-Rom spline with ``n`` points."""
    p = np.asarray(points, dtype=float)
    padded = np.concatenate([2 * p[:1] - p[1:2], p, 2 * p[-1:] - p[-2:-1]])
    t = np.linspace(0, len(p) - 1, n)
    i = np.minimum(t.astype(int), len(p) - 2)
    u = (t - i)[:, None]
    p0, p1, p2, p3 = padded[i], padded[i + 1], padded[i + 2], padded[i + 3]
    return 0.5 * (
        2 * p1 + (-p0 + p2) * u + (2 * p0 - 5 * p1 + 4 * p2 - p3) * u**2 + (-p0 + 3 * p1 - 3 * p2 + p3) * u**3
    )


MIN_SHELL_VOLUME = 1e-9  # m^3 (1 mm^3): smaller shells are boolean slivers and are dropped


def to_trimesh(solid: Manifold) -> trimesh.Trimesh:
    """Convert a manifold to a ``trimesh.Trimesh`` (float64 vertices, outward faces).

    Shells smaller than :data:`MIN_SHELL_VOLUME` (slivers that booleans occasionally leave
    inside a solid) are dropped, before and after trimesh merges duplicate vertices (the
    merge can leave a zero-volume pair of faces touching the body only at vertices).
    """
    shells = solid.decompose()
    if len(shells) > 1:
        solid = Manifold.compose([m for m in shells if abs(m.volume()) > MIN_SHELL_VOLUME])
    mesh = solid.to_mesh()
    vertices = np.asarray(mesh.vert_properties, dtype=np.float64)[:, :3]
    faces = np.asarray(mesh.tri_verts, dtype=np.int64)
    result = trimesh.Trimesh(vertices, faces, process=True)
    if not result.is_watertight:
        with np.errstate(invalid="ignore", divide="ignore"):  # the sliver has zero volume
            parts = [p for p in result.split(only_watertight=False) if abs(p.volume) > MIN_SHELL_VOLUME]
        if len(parts) == 1:
            result = parts[0]
    return result

