"""A small exact z-buffer rasteriser in numpy, for looking at meshes (contact sheets).

Not the dataset renderer (that is ``chord.render``); this one has no dependencies beyond
numpy and is deterministic. Camera: OpenCV pinhole (x right, y down, z forward), pixel
centres at integer + 0.5.
"""

from __future__ import annotations

import numpy as np

from chord.geometry.camera import look_at

_WINDOWS = (4, 8, 16, 32)
"""Faces whose pixel box fits one of these windows (pixels a side) are rasterised together, vectorised;
larger faces one by one."""
_CANDIDATES = 1 << 20
"""Candidate pixels per vectorised chunk (bounds the memory)."""


def _barycentric_depth(tri_uv: np.ndarray, tri_z: np.ndarray, px: np.ndarray, py: np.ndarray):
    """Perspective-correct depth at pixel positions (px, py) of triangles (..., 3, 2) with vertex depths (..., 3),
    and whether each position is inside (edges included); degenerate triangles cover nothing."""
    ax, ay = tri_uv[..., 0, 0], tri_uv[..., 0, 1]
    bx, by = tri_uv[..., 1, 0], tri_uv[..., 1, 1]
    cx, cy = tri_uv[..., 2, 0], tri_uv[..., 2, 1]
    area = (bx - ax) * (cy - ay) - (by - ay) * (cx - ax)
    ok = np.abs(area) >= 1e-12
    area = np.where(ok, area, 1.0)
    w0 = ((bx - px) * (cy - py) - (by - py) * (cx - px)) / area
    w1 = ((cx - px) * (ay - py) - (cy - py) * (ax - px)) / area
    w2 = 1.0 - w0 - w1
    inside = ok & (w0 >= 0) & (w1 >= 0) & (w2 >= 0)
    inv_z = w0 / tri_z[..., 0] + w1 / tri_z[..., 1] + w2 / tri_z[..., 2]  # interpolate 1/z
    return 1.0 / np.maximum(inv_z, 1e-12), inside


def rasterize(
    vertices_cam: np.ndarray, faces: np.ndarray, K: np.ndarray, height: int, width: int
) -> tuple[np.ndarray, np.ndarray]:
    """Per-pixel depth and face index of a triangle mesh.

    Args:
        vertices_cam: (V,3) camera-frame vertices (z > 0 in front of the camera).
        faces: (F,3) vertex indices.
        K: (3,3) intrinsics.
        height, width: image size.
    Returns:
        depth (H,W) camera z, ``inf`` where empty; face_id (H,W) int, -1 where empty.
    """
    vertices_cam, faces = np.asarray(vertices_cam, np.float64), np.asarray(faces, np.int64)
    depth = np.full((height, width), np.inf)
    face_id = np.full((height, width), -1, dtype=np.int64)
    z = vertices_cam[:, 2]
    uv = (vertices_cam @ K.T)[:, :2] / np.maximum(z, 1e-9)[:, None]
    tri_uv = uv[faces]  # (F,3,2)
    tri_z = z[faces]
    valid = (tri_z > 1e-6).all(1)
    lo = np.maximum(np.floor(tri_uv.min(1) - 0.5).astype(np.int64), 0)
    hi = np.minimum(np.ceil(tri_uv.max(1) - 0.5).astype(np.int64), [width - 1, height - 1])
    valid &= (lo <= hi).all(1)
    extent = (hi - lo + 1).max(1)
    flat_d, flat_f = depth.reshape(-1), face_id.reshape(-1)
    done = ~valid
    for window in _WINDOWS:  # faces whose pixel box fits a window, all at once, in chunks of increasing index
        cls = np.where(~done & (extent <= window))[0]
        done[cls] = True
        oy, ox = np.divmod(np.arange(window * window), window)
        for f in np.array_split(cls, max(1, -(-len(cls) * window * window // _CANDIDATES))):
            if not len(f):
                continue
            px = lo[f, 0][:, None] + ox  # (n, window^2) candidate pixels of each face's box
            py = lo[f, 1][:, None] + oy
            in_box = (px <= hi[f, 0][:, None]) & (py <= hi[f, 1][:, None])
            zz, inside = _barycentric_depth(tri_uv[f][:, None], tri_z[f][:, None], px + 0.5, py + 0.5)
            rows, cols = np.nonzero(in_box & inside)
            pix, zk, fk = py[rows, cols] * width + px[rows, cols], zz[rows, cols], f[rows]
            order = np.lexsort((fk, zk, pix))  # per pixel: nearest, then lowest face index
            pix, zk, fk = pix[order], zk[order], fk[order]
            first = np.ones(len(pix), bool)
            first[1:] = pix[1:] != pix[:-1]
            pix, zk, fk = pix[first], zk[first], fk[first]
            closer = (zk < flat_d[pix]) | ((zk == flat_d[pix]) & (fk < flat_f[pix]))
            flat_d[pix[closer]], flat_f[pix[closer]] = zk[closer], fk[closer]
    for f in np.where(~done)[0]:  # faces larger than every window
        x0, y0 = lo[f]
        x1, y1 = hi[f]
        px, py = np.meshgrid(np.arange(x0, x1 + 1) + 0.5, np.arange(y0, y1 + 1) + 0.5)
        zz, inside = _barycentric_depth(tri_uv[f], tri_z[f], px, py)
        if not inside.any():
            continue
        zz = np.where(inside, zz, np.inf)
        block = depth[y0 : y1 + 1, x0 : x1 + 1]
        ids = face_id[y0 : y1 + 1, x0 : x1 + 1]
        closer = (zz < block) | ((zz == block) & (f < ids))
        block[closer] = zz[closer]
        ids[closer] = f
    return depth, face_id


def shade_mesh(
    vertices_world: np.ndarray,
    faces: np.ndarray,
    T_cam_world: np.ndarray,
    K: np.ndarray,
    height: int,
    width: int,
    color: tuple[float, float, float] = (0.87, 0.68, 0.58),
    background: tuple[float, float, float] = (1.0, 1.0, 1.0),
    face_colors: np.ndarray | None = None,
) -> np.ndarray:
    """Lambert-shaded image of a mesh with a headlight and a fill light.

    Args:
        vertices_world: (V,3); faces: (F,3); T_cam_world: (4,4); K: (3,3).
        face_colors: optional (F,3) per-face RGB in [0,1], overriding ``color``.
    Returns:
        (H,W,3) uint8 RGB image.
    """
    v_cam = vertices_world @ T_cam_world[:3, :3].T + T_cam_world[:3, 3]
    _, face_id = rasterize(v_cam, faces, K, height, width)
    tri = v_cam[faces]
    normals = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    normals /= np.maximum(np.linalg.norm(normals, axis=1, keepdims=True), 1e-12)
    centres = tri.mean(1)
    view = -centres / np.linalg.norm(centres, axis=1, keepdims=True)
    lambert = np.abs((normals * view).sum(1))  # headlight, two-sided
    fill = np.clip(normals @ np.array([0.5, -0.7, -0.5]) / np.linalg.norm([0.5, -0.7, -0.5]), 0, None)
    intensity = 0.25 + 0.6 * lambert + 0.2 * fill
    base = np.tile(np.asarray(color, float), (len(faces), 1)) if face_colors is None else face_colors
    face_rgb = np.clip(base * intensity[:, None], 0, 1)
    img = np.tile(np.asarray(background, float), (height, width, 1))
    hit = face_id >= 0
    img[hit] = face_rgb[face_id[hit]]
    return (img * 255 + 0.5).astype(np.uint8)


def view_camera(
    points: np.ndarray, direction: np.ndarray, up: np.ndarray, size: int, fov_deg: float = 30.0
) -> tuple[np.ndarray, np.ndarray]:
    """A camera looking at the bounding-sphere centre of ``points`` from ``direction``, framing them.

    Args:
        points: (N,3) world points to frame; direction: (3,) from the target towards the eye.
        up: (3,) world up; size: image side in pixels.
    Returns:
        (T_cam_world (4,4), K (3,3)).
    """
    centre = 0.5 * (points.min(0) + points.max(0))
    radius = np.linalg.norm(points - centre, axis=1).max()
    f = 0.5 * size / np.tan(np.radians(fov_deg) / 2)
    dist = radius / np.sin(np.radians(fov_deg) / 2) * 1.05
    eye = centre + dist * direction / np.linalg.norm(direction)
    K = np.array([[f, 0, size / 2], [0, f, size / 2], [0, 0, 1.0]])
    return look_at(eye, centre, up), K
