"""Depth, normal and mask maps of meshes seen by a pinhole camera (OpenCV frame).

Every map is sampled at pixel centres (integer + 0.5) by exact ray casting, so a depth
pixel unprojected with :func:`chord.geometry.camera.unproject_depth` lies on the mesh up
to float rounding. Depth is camera-frame z in metres, 0 where empty; normals are unit
camera-frame vectors facing the camera, 0 where empty.

``render_scene_maps`` renders each named mesh on its own (the hand and the object
"separately", occlusion ignored, as CHORD's appearance features use them) and combines
them into the visible label map and the joint ("together") depth and normal maps.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from chord.render.raycast import RayScene, camera_rays

CREASE_DEGREES = 40.0


def corner_normals(vertices: np.ndarray, faces: np.ndarray, crease_degrees: float = CREASE_DEGREES) -> np.ndarray:
    """Per-corner shading normals with crease handling ("auto smooth").

    A corner's normal is the area-weighted mean of the normals of the faces around its
    vertex that are within ``crease_degrees`` of its own face, so smooth surfaces shade
    smoothly and sharp edges (box corners, blade edges) stay sharp.

    Args:
        vertices: (V,3); faces: (F,3).
    Returns:
        (F,3,3) unit normals, ``[f, k]`` for corner ``k`` of face ``f``.
    """
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    area_n = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])  # 2*area * unit normal
    unit = area_n / np.maximum(np.linalg.norm(area_n, axis=1, keepdims=True), 1e-30)
    # all (corner, neighbouring face) pairs sharing the corner's vertex
    corner_vertex = f.ravel()  # corner c = 3*face + k
    order = np.argsort(corner_vertex, kind="stable")
    sorted_v = corner_vertex[order]
    starts = np.searchsorted(sorted_v, np.arange(len(v)))
    counts = np.bincount(corner_vertex, minlength=len(v))
    deg = counts[corner_vertex]  # neighbours of each corner
    c_idx = np.repeat(np.arange(len(corner_vertex)), deg)
    offs = np.arange(len(c_idx)) - np.repeat(np.cumsum(deg) - deg, deg)
    g_face = order[starts[corner_vertex[c_idx]] + offs] // 3
    own = c_idx // 3
    keep = np.einsum("ij,ij->i", unit[own], unit[g_face]) >= np.cos(np.radians(crease_degrees))
    c_keep, g_keep = c_idx[keep], g_face[keep]
    acc = np.stack([np.bincount(c_keep, area_n[g_keep, k], minlength=len(corner_vertex)) for k in range(3)], 1)
    acc /= np.maximum(np.linalg.norm(acc, axis=1, keepdims=True), 1e-30)
    return acc.reshape(len(f), 3, 3)


def hit_corner_normals(
    vertices: np.ndarray, faces: np.ndarray, face_id: np.ndarray, crease_degrees: float = CREASE_DEGREES
) -> np.ndarray:
    """``corner_normals(vertices, faces)[face_id]`` (n,3,3), computed near the hit faces only.

    A corner's normal depends only on the faces around its vertex, so the faces sharing a
    vertex with a hit face give the hit faces' corner normals exactly; one view sees a
    fraction of a mesh (a 9k-face mug: 4 ms instead of 19 ms).
    """
    hit = np.unique(face_id)
    touched = np.zeros(len(vertices), dtype=bool)
    touched[faces[hit]] = True
    near = np.flatnonzero(touched[faces].any(1))
    lut = np.full(len(faces), -1, dtype=np.int64)
    lut[near] = np.arange(len(near))
    return corner_normals(vertices, faces[near], crease_degrees)[lut[face_id]]


@dataclass
class SurfaceMaps:
    """Maps of one mesh (or the nearest of several).

    Attributes:
        depth: (H,W) float32 camera z, metres, 0 where empty.
        normal: (H,W,3) float32 unit camera-frame shading normals facing the camera, 0 where empty.
        mask: (H,W) bool, the surface covers the pixel centre.
        face_id: (H,W) int32 face index, -1 where empty.
        bary: (H,W,3) float32 barycentric weights of the hit on that face.
    """

    depth: np.ndarray
    normal: np.ndarray
    mask: np.ndarray
    face_id: np.ndarray
    bary: np.ndarray


def _empty_maps(height: int, width: int) -> SurfaceMaps:
    return SurfaceMaps(
        depth=np.zeros((height, width), np.float32),
        normal=np.zeros((height, width, 3), np.float32),
        mask=np.zeros((height, width), bool),
        face_id=np.full((height, width), -1, np.int32),
        bary=np.zeros((height, width, 3), np.float32),
    )


def pixel_window(vertices_cam: np.ndarray, K: np.ndarray, height: int, width: int) -> tuple[int, int, int, int]:
    """Rows/columns (r0, r1, c0, c1) that can see the mesh; the whole image if it crosses z=0."""
    z = vertices_cam[:, 2]
    if len(z) == 0 or (z <= 1e-6).all():
        return 0, 0, 0, 0
    if (z <= 1e-6).any():
        return 0, height, 0, width
    uv = (vertices_cam @ K.T)[:, :2] / z[:, None]
    c0, r0 = np.floor(uv.min(0) - 1).astype(int)
    c1, r1 = np.ceil(uv.max(0) + 1).astype(int)
    return max(r0, 0), min(r1, height), max(c0, 0), min(c1, width)


class MeshRenderer:
    """Renders one mesh from any number of cameras, building its ray-casting scene once.

    The mesh stays in its own ("world") frame; each view casts rays from the camera centre
    along ``R^T d`` (``T_cam_world = [R | t]``, ``d`` the camera ray with z = 1), so the
    ray parameter is still the camera z, and normals are rotated into the camera frame.

    Args:
        vertices: (V,3) world-frame vertices, metres; faces: (F,3).
        smooth: interpolate crease-aware corner normals (else flat face normals); either
            way oriented to the camera's side of the hit face.
        views: ``"many"`` computes the corner normals of the whole mesh once; ``"one"``
            only those around the faces a view hits (cheaper for a single render).
    """

    def __init__(
        self,
        vertices: np.ndarray,
        faces: np.ndarray,
        smooth: bool = True,
        crease_degrees: float = CREASE_DEGREES,
        views: str = "many",
    ):
        self.vertices = np.asarray(vertices, dtype=np.float64)
        self.faces = np.asarray(faces, dtype=np.int64)
        self.smooth = smooth
        self.crease_degrees = crease_degrees
        self._one_view = views == "one"
        self._scene = RayScene([(self.vertices, self.faces)])
        self._corner_normals: np.ndarray | None = None

    def _shading(self, fid: np.ndarray) -> np.ndarray:
        if self._one_view:
            return hit_corner_normals(self.vertices, self.faces, fid, self.crease_degrees)
        if self._corner_normals is None:
            self._corner_normals = corner_normals(self.vertices, self.faces, self.crease_degrees)
        return self._corner_normals[fid]

    def render(self, T_cam_world: np.ndarray, K: np.ndarray, height: int, width: int) -> SurfaceMaps:
        """Maps of the mesh seen by camera ``T_cam_world`` (4,4) with intrinsics ``K`` (3,3)."""
        T = np.asarray(T_cam_world, dtype=np.float64)
        R, t = T[:3, :3], T[:3, 3]
        K = np.asarray(K, dtype=np.float64)
        out = _empty_maps(height, width)
        if len(self.faces) == 0:
            return out
        r0, r1, c0, c1 = pixel_window(self.vertices @ R.T + t, K, height, width)
        if r1 <= r0 or c1 <= c0:
            return out
        # rays of the window only: shift the principal point so the window is its own image
        K_win = K.copy()
        K_win[0, 2] -= c0
        K_win[1, 2] -= r0
        h, w = r1 - r0, c1 - c0
        rays_cam = camera_rays(K_win, h, w)
        rays = rays_cam @ R  # R^T d, world frame; the same length, so t stays camera z
        hits = self._scene.cast(-R.T @ t, rays)
        hit = hits.hit
        depth = np.zeros(h * w, dtype=np.float32)
        depth[hit] = hits.t[hit]
        normal = np.zeros((h * w, 3))
        if hit.any():
            fid = hits.face_id[hit]
            tri = self.vertices[self.faces[fid]]
            face_n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
            n = np.einsum("nk,nkc->nc", hits.bary[hit], self._shading(fid)) if self.smooth else face_n
            n = n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-30)
            # Face the camera, judged by the hit face (an interpolated normal near a silhouette
            # may turn slightly away from the camera; flipping it on its own sign would turn it inwards).
            n[np.einsum("ij,ij->i", face_n, rays[hit]) > 0] *= -1
            normal[hit] = n @ R.T
        win = SurfaceMaps(
            depth=depth.reshape(h, w),
            normal=normal.astype(np.float32).reshape(h, w, 3),
            mask=hit.reshape(h, w),
            face_id=hits.face_id.reshape(h, w),
            bary=hits.bary.astype(np.float32).reshape(h, w, 3),
        )
        for name in ("depth", "normal", "mask", "face_id", "bary"):
            getattr(out, name)[r0:r1, c0:c1] = getattr(win, name)
        return out


def render_surface_maps(
    vertices_cam: np.ndarray,
    faces: np.ndarray,
    K: np.ndarray,
    height: int,
    width: int,
    smooth: bool = True,
    crease_degrees: float = CREASE_DEGREES,
) -> SurfaceMaps:
    """Depth, normal and mask maps of one mesh given in the camera frame.

    Args:
        vertices_cam: (V,3) camera-frame vertices, metres; faces: (F,3).
        K: (3,3) intrinsics; height, width: image size.
        smooth: see :class:`MeshRenderer`.
    Returns:
        :class:`SurfaceMaps` of the image.
    """
    return MeshRenderer(vertices_cam, faces, smooth, crease_degrees, views="one").render(np.eye(4), K, height, width)


@dataclass
class SceneMaps:
    """Maps of several named meshes, each on its own and together.

    Attributes:
        names: mesh names in label order.
        layers: per-name :class:`SurfaceMaps`, each mesh rendered alone (occlusion by the
            others ignored): its full silhouette, depth and normals.
        visible: (H,W) uint8 label of the nearest surface: 0 background, ``i + 1`` for
            ``names[i]``.
        depth: (H,W) float32 depth of the nearest surface (0 where empty).
        normal: (H,W,3) float32 normals of the nearest surface.
    """

    names: tuple[str, ...]
    layers: dict[str, SurfaceMaps]
    visible: np.ndarray
    depth: np.ndarray
    normal: np.ndarray

    def visible_mask(self, name: str) -> np.ndarray:
        """(H,W) bool, ``name`` is the nearest surface at the pixel."""
        return self.visible == self.names.index(name) + 1


def combine_maps(layers: dict[str, SurfaceMaps]) -> SceneMaps:
    """Join per-mesh maps (same view) into the visible labels and the nearest surface."""
    names = tuple(layers)
    stack = np.stack([np.where(layers[n].mask, layers[n].depth, np.inf) for n in names])  # (M,H,W)
    nearest = stack.argmin(0)
    any_hit = np.isfinite(stack.min(0))
    visible = np.where(any_hit, nearest + 1, 0).astype(np.uint8)
    depth = np.where(any_hit, stack.min(0), 0).astype(np.float32)
    normals = np.stack([layers[n].normal for n in names])
    normal = np.take_along_axis(normals, nearest[None, :, :, None], 0)[0] * any_hit[..., None]
    return SceneMaps(names, layers, visible, depth, normal.astype(np.float32))


def render_scene_maps(
    meshes: dict[str, tuple[np.ndarray, np.ndarray]], K: np.ndarray, height: int, width: int, smooth: bool = True
) -> SceneMaps:
    """Render named meshes (camera frame) separately and together; see :class:`SceneMaps`."""
    layers = {n: render_surface_maps(v, f, K, height, width, smooth) for n, (v, f) in meshes.items()}
    return combine_maps(layers)


def render_views(
    meshes: dict[str, tuple[np.ndarray, np.ndarray]],
    T_cam_world: np.ndarray,
    K: np.ndarray,
    height: int,
    width: int,
    smooth: bool = True,
) -> list[SceneMaps]:
    """Batched: named meshes in one world frame, seen by B cameras.

    Args:
        meshes: name -> (vertices (V,3) world frame, faces (F,3)).
        T_cam_world: (B,4,4) camera-from-world transforms.
        K: (3,3) shared or (B,3,3) per-view intrinsics.
        height, width: image size.
    Returns:
        B :class:`SceneMaps` (each mesh alone and together, camera frame).
    """
    T_cam_world = np.asarray(T_cam_world, dtype=np.float64).reshape(-1, 4, 4)
    K = np.asarray(K, dtype=np.float64)
    Ks = np.broadcast_to(K, (len(T_cam_world), 3, 3)) if K.ndim == 2 else K
    if len(Ks) != len(T_cam_world):
        raise ValueError(f"got {len(Ks)} intrinsics for {len(T_cam_world)} views")
    renderers = {n: MeshRenderer(v, f, smooth) for n, (v, f) in meshes.items()}
    return [
        combine_maps({n: r.render(T, Kb, height, width) for n, r in renderers.items()})
        for T, Kb in zip(T_cam_world, Ks, strict=True)
    ]
