"""Fast lit RGB renders of meshes, pixel-aligned with chord's ray-cast maps.

A deferred shader over an exact ray-cast G-buffer (numpy + Embree, no GL, deterministic):
primary rays through the centres of an ``s x s`` supersampled grid (the view of
``scale_intrinsics(K, s)``) hit the meshes of one :class:`~chord.render.raycast.RayScene`;
each hit is shaded with Lambert diffuse plus GGX / Cook-Torrance specular (Schlick-GGX
visibility, Schlick Fresnel) per light, hard shadows from shadow rays against the same
scene (for the lights that cast shadows), and an ambient term (uniform for the diffuse
part, a soft up-down gradient for the specular one); the samples of each output pixel
are box-averaged over the background, so edges are anti-aliased. With ``supersample=1`` the covered
pixels are exactly the ``mask`` of :func:`chord.render.maps.render_surface_maps`, and
the shading normals are the ones of its ``normal`` map (crease-aware corner normals
interpolated by the barycentrics, on the camera's side of the hit face).

Shading and compositing happen in linear RGB; :func:`chord.render.appearance.post_process`
blurs, encodes to sRGB and adds pixel noise at the end.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from chord.geometry.camera import scale_intrinsics
from chord.render.appearance import Light, Look, Material, post_process
from chord.render.maps import CREASE_DEGREES, hit_corner_normals, pixel_window
from chord.render.raycast import RayHits, RayScene, camera_rays

MIN_ROUGHNESS = 0.06  # sharper highlights than this alias badly at 2x supersampling
ENV_GRADIENT = 0.7  # specular environment: 1 +- this from straight up to straight down (mirror-like)


@dataclass
class RenderMesh:
    """One mesh to render.

    Attributes:
        vertices_cam: (V,3) camera-frame vertices, metres.
        faces: (F,3) vertex indices.
        T_local_cam: (4,4) local-from-camera transform: the frame in which the material's
            solid texture is evaluated (e.g. ``inv(T_cam_obj)`` for the object's canonical
            frame). Identity: textures are evaluated in the camera frame.
        normals: optional (F,3,3) camera-frame corner normals, as
            :func:`chord.render.maps.corner_normals` gives (computed when ``None``; pass them
            to reuse across views: rotate the local-frame ones by ``T_cam_local``).
        vertex_tint: optional (V,3) per-vertex multipliers of the material's colour, interpolated
            over each face (a hand's lighter palms, nails, creases: :mod:`chord.hand.skin_regions`).
        crease_degrees: faces meeting at a sharper angle than this keep a sharp shading edge
            (the maps' :data:`chord.render.maps.CREASE_DEGREES` by default; 180 shades an organic
            low-poly mesh such as a hand fully smooth).
    """

    vertices_cam: np.ndarray
    faces: np.ndarray
    T_local_cam: np.ndarray = field(default_factory=lambda: np.eye(4))
    normals: np.ndarray | None = None
    vertex_tint: np.ndarray | None = None
    crease_degrees: float = CREASE_DEGREES

    def __post_init__(self):
        self.vertices_cam = np.asarray(self.vertices_cam, dtype=np.float64)
        self.faces = np.asarray(self.faces, dtype=np.int64)
        self.T_local_cam = np.asarray(self.T_local_cam, dtype=np.float64)
        if self.vertices_cam.ndim != 2 or self.vertices_cam.shape[1] != 3:
            raise ValueError(f"vertices_cam must be (V,3), got {self.vertices_cam.shape}")
        if self.faces.ndim != 2 or self.faces.shape[1] != 3:
            raise ValueError(f"faces must be (F,3), got {self.faces.shape}")
        if len(self.faces) and (self.faces.min() < 0 or self.faces.max() >= len(self.vertices_cam)):
            raise ValueError(f"faces index vertices outside [0, {len(self.vertices_cam)})")
        if self.T_local_cam.shape != (4, 4):
            raise ValueError(f"T_local_cam must be (4,4), got {self.T_local_cam.shape}")
        if self.normals is not None:
            self.normals = np.asarray(self.normals, dtype=np.float64)
            if self.normals.shape != (len(self.faces), 3, 3):
                raise ValueError(f"normals must be (F,3,3) = {(len(self.faces), 3, 3)}, got {self.normals.shape}")
        if self.vertex_tint is not None:
            self.vertex_tint = np.asarray(self.vertex_tint, dtype=np.float32)
            if self.vertex_tint.shape != (len(self.vertices_cam), 3):
                raise ValueError(f"vertex_tint must be (V,3) = {(len(self.vertices_cam), 3)}, got {self.vertex_tint.shape}")


MeshLike = RenderMesh | tuple


def _as_mesh(m: MeshLike) -> RenderMesh:
    return m if isinstance(m, RenderMesh) else RenderMesh(*m)


@dataclass
class _GBuffer:
    """Per-hit surface attributes, (N,...) each, camera frame."""

    points: np.ndarray  # (N,3)
    view: np.ndarray  # (N,3) unit, towards the camera
    normal: np.ndarray  # (N,3) unit shading normal facing the camera
    geo_normal: np.ndarray  # (N,3) unit face normal facing the camera
    albedo: np.ndarray  # (N,3) linear
    roughness: np.ndarray  # (N,)
    metalness: np.ndarray  # (N,)
    specular: np.ndarray  # (N,)
    wrap: np.ndarray  # (N,)
    lift: np.ndarray  # (N,) shadow-ray lift along the shading normal, m


def _gbuffer(meshes: list[RenderMesh], materials: Sequence[Material], rays: np.ndarray, hits: RayHits,
             pixel_size: float | None = None) -> _GBuffer:
    """Surface attributes of the hits (float32; the ray parameters were refined in float64).

    ``pixel_size``: the angle of a sample's pixel (1/focal length in pixels); textures are then
    band-limited to the footprint ``depth * pixel_size`` (None: no band limit)."""
    n = len(rays)
    f32 = np.float32
    rays32 = rays.astype(f32)
    points = (rays * hits.t[:, None]).astype(f32)  # rays have z = 1 and t is camera z
    view = -rays32 / np.sqrt((rays32 * rays32).sum(1, keepdims=True))
    bary = hits.bary.astype(f32)
    normal, geo, albedo = np.zeros((n, 3), f32), np.zeros((n, 3), f32), np.zeros((n, 3), f32)
    rough, metal, spec, wrap, lift = (np.zeros(n, f32) for _ in range(5))
    for i, (m, mat) in enumerate(zip(meshes, materials, strict=True)):
        sel = np.flatnonzero(hits.mesh_id == i)
        if len(sel) == 0:
            continue
        fid = hits.face_id[sel]
        v, f = m.vertices_cam, m.faces
        face_n = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
        face_n /= np.maximum(np.linalg.norm(face_n, axis=1, keepdims=True), 1e-30)
        g = face_n.astype(f32)[fid]
        cn = (m.normals[fid] if m.normals is not None else hit_corner_normals(v, f, fid, m.crease_degrees)).astype(f32)
        b = bary[sel]
        ns = b[:, 0:1] * cn[:, 0] + b[:, 1:2] * cn[:, 1] + b[:, 2:3] * cn[:, 2]
        length = np.sqrt((ns * ns).sum(1, keepdims=True))
        ns = np.where(length > 1e-12, ns / np.maximum(length, 1e-30), g)
        # Orient both by the face, as the normal maps do: flip where the ray hits the face's back.
        back = (g * rays32[sel]).sum(1) > 0
        g[back] *= -1
        ns[back] *= -1
        normal[sel], geo[sel] = ns, g
        T = m.T_local_cam
        local = (rays[sel] * hits.t[sel, None]) @ T[:3, :3].T + T[:3, 3]  # float64: textures are fine-grained
        albedo[sel] = mat.albedo(local, None if pixel_size is None else hits.t[sel] * pixel_size)
        if m.vertex_tint is not None:
            albedo[sel] *= np.einsum("nk,nkc->nc", b, m.vertex_tint[f[fid]])
        rough[sel], metal[sel], spec[sel], wrap[sel] = mat.roughness, mat.metalness, mat.specular, mat.wrap
        lift[sel] = SHADOW_LIFT if m.crease_degrees >= 180 else 0.0
    return _GBuffer(points, view, normal, geo, albedo, rough, metal, spec, wrap, lift)


def _unit_vectors(rng: np.random.Generator, n: int) -> np.ndarray:
    v = rng.normal(size=(n, 3)).astype(np.float32)
    return v / np.maximum(np.linalg.norm(v, axis=1, keepdims=True), 1e-12)


def _soft_direction(light: Light, points: np.ndarray, l: np.ndarray, dist: np.ndarray,
                    rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Shadow-ray directions and lengths towards a random point of a light of non-zero ``radius``."""
    n = len(points)
    if light.kind == "directional":
        d = l + np.tan(light.radius) * np.cbrt(rng.random((n, 1))).astype(np.float32) * _unit_vectors(rng, n)
        return d / np.linalg.norm(d, axis=1, keepdims=True), dist
    target = light.position.astype(points.dtype) + light.radius * np.cbrt(rng.random((n, 1))) * _unit_vectors(rng, n)
    d = target - points
    length = np.maximum(np.linalg.norm(d, axis=1), 1e-9)
    return d / length[:, None], length


def _visibility(scene: RayScene, gb: _GBuffer, lights: Sequence[Light], lit: list[np.ndarray],
                rng: np.random.Generator | None = None) -> list[np.ndarray]:
    """(N,) 0/1 visibility of each light from each hit (0 where ``lit`` is False), one batch
    of shadow rays for the lights that cast shadows (the others: visibility = ``lit``).

    Shadow rays start at the hit offset along its face normal (towards the camera side)
    by 0.02% of the depth plus 1 micron, so they do not re-hit their own triangle. Towards a
    light with a ``radius``, each ray aims at a random point of the source (``rng``): averaged
    over a pixel's samples, the shadows are soft.
    """
    eps = (2e-4 * gb.points[:, 2] + 1e-6)[:, None]
    origins, dirs, dists, owners = [], [], [], []
    for j, light in enumerate(lights):
        idx = np.flatnonzero(lit[j]) if light.casts_shadows else np.zeros(0, dtype=np.int64)
        l, _, dist = light.incident(gb.points[idx])
        if light.radius > 0 and rng is not None and len(idx):
            l, dist = _soft_direction(light, gb.points[idx], l, dist, rng)
        # off the face, and a little along the shading normal: smooth-shaded low-poly surfaces (a hand)
        # otherwise shadow themselves in jagged patches near the terminator
        origins.append(gb.points[idx] + eps[idx] * gb.geo_normal[idx] + gb.lift[idx, None] * gb.normal[idx])
        dirs.append(l)
        dists.append(dist)
        owners.append(idx)
    vis = [np.zeros(len(gb.points), dtype=gb.points.dtype) if light.casts_shadows else lit_j.astype(gb.points.dtype)
           for light, lit_j in zip(lights, lit, strict=True)]
    if sum(len(i) for i in owners) == 0:
        return vis
    blocked = scene.occluded(np.concatenate(origins), np.concatenate(dirs), np.concatenate(dists))
    start = 0
    for j, idx in enumerate(owners):
        vis[j][idx] = ~blocked[start : start + len(idx)]
        start += len(idx)
    return vis


SHADOW_LIFT = 5e-4
"""Shadow rays from fully smooth-shaded meshes (``crease_degrees >= 180``) start this far (m) along the
shading normal (besides the offset off the face)."""
AO_RAYS = 2
"""Ambient-occlusion rays per sample (averaged over a pixel's supersamples)."""
AO_DISTANCE = 0.05
"""How far (m) an ambient-occlusion ray looks: creases and contacts, not the room."""


def _ambient_visibility(scene: RayScene, gb: _GBuffer, rng: np.random.Generator) -> np.ndarray:
    """(N,) fraction of :data:`AO_RAYS` cosine-weighted rays about the face normal that escape within
    :data:`AO_DISTANCE`."""
    n = len(gb.points)
    eps = (2e-4 * gb.points[:, 2] + 1e-6)[:, None]
    free = np.zeros(n, np.float32)
    for _ in range(AO_RAYS):
        d = gb.geo_normal + _unit_vectors(rng, n)  # cosine-weighted about the normal
        d /= np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-9)
        free += ~scene.occluded(gb.points + eps * gb.geo_normal, d, np.full(n, AO_DISTANCE, np.float32))
    return free / AO_RAYS


def _shade(scene: RayScene, gb: _GBuffer, lights: Sequence[Light], ambient: np.ndarray, shadows: bool,
           ambient_occlusion: float = 0.0, rng: np.random.Generator | None = None,
           sky: tuple[np.ndarray, float] | None = None, smooth=None) -> np.ndarray:
    """(N,3) linear radiance of the hits (units of :mod:`chord.render.appearance`).

    ``rng`` draws the rays of soft shadows and ambient occlusion (strength ``ambient_occlusion``);
    ``sky`` = (up (3,), gradient) makes the diffuse ambient hemispherical (see :class:`Look`);
    ``smooth`` (a function of an (N,) array of the hits) denoises each light's visibility and the
    ambient occlusion before they shade (the adaptive renderer's filter over the pixel grid)."""
    smooth = smooth or (lambda a: a)
    n, v = gb.normal, gb.view
    metal = gb.metalness[:, None]
    diffuse = (1.0 - metal) * gb.albedo
    f0 = (1.0 - metal) * (0.08 * gb.specular[:, None]) + metal * gb.albedo
    f90 = np.clip(50.0 * f0[:, 1:2], 0.0, 1.0)  # below 2% reflectance counts as shadowing (UE4)
    r = np.maximum(gb.roughness, MIN_ROUGHNESS)
    a2 = (r * r) ** 2
    k = (r + 1.0) ** 2 / 8.0  # Schlick-GGX k for punctual lights
    ndv = np.clip(np.einsum("ij,ij->i", n, v), 1e-4, 1.0)
    gv = ndv * (1.0 - k) + k
    # ambient: uniform for the diffuse term; for the specular one a Fresnel-weighted,
    # roughness-damped environment that is brighter above (image up = -y) than below, seen
    # in the mirror direction, so flat metal faces are not one flat grey
    f_env = f0 + (f90 - f0) * ((1.0 - ndv) ** 5 * (1.0 - r))[:, None]
    mirror_y = 2.0 * ndv * n[:, 1] - v[:, 1]
    sky_spec = 1.0 - ENV_GRADIENT * (1.0 - r) * mirror_y
    if sky is not None:
        hemi = (1.0 + sky[1] * (n @ np.asarray(sky[0], np.float32)))[:, None]
        out = ambient.astype(np.float32) * (diffuse * hemi + f_env * sky_spec[:, None])
    else:
        out = ambient.astype(np.float32) * (diffuse + f_env * sky_spec[:, None])
    if ambient_occlusion > 0 and rng is not None:
        out *= (1.0 - ambient_occlusion * (1.0 - smooth(_ambient_visibility(scene, gb, rng))))[:, None]
    incident = [light.incident(gb.points) for light in lights]
    ndls = [np.einsum("ij,ij->i", n, l) for l, _, _ in incident]
    lit = [ndl > -gb.wrap for ndl in ndls]  # wrap-around diffuse reaches past the terminator
    vis = _visibility(scene, gb, lights, lit, rng) if shadows else [m.astype(float) for m in lit]
    vis = [smooth(w) if light.radius > 0 else w for light, w in zip(lights, vis, strict=True)]
    wrapped = np.flatnonzero(gb.wrap > 0)
    for (l, radiance, _), ndl, mask, w in zip(incident, ndls, lit, vis, strict=True):
        weight = np.where(mask, w * ndl, 0.0).astype(np.float32)
        sel = np.flatnonzero(weight > 0)
        if len(sel) == 0:
            continue
        if len(sel) > 0.6 * len(weight):  # mostly lit: whole-array views beat gathers
            sel = slice(None)
        li, vi, ni, nl = l[sel], v[sel], n[sel], weight[sel]
        h = li + vi
        h /= np.maximum(np.sqrt(np.einsum("ij,ij->i", h, h)), 1e-12)[:, None]
        ndh = np.clip(np.einsum("ij,ij->i", ni, h), 0.0, 1.0)
        vdh = np.clip(np.einsum("ij,ij->i", vi, h), 0.0, 1.0)
        cos_l = np.maximum(ndl[sel], 0.0)
        a2i, ki = a2[sel], k[sel]
        d_pi = a2i / (ndh * ndh * (a2i - 1.0) + 1.0) ** 2  # pi * GGX D
        vis_term = 1.0 / (4.0 * (cos_l * (1.0 - ki) + ki) * gv[sel])  # G / (4 n.l n.v)
        fres = f0[sel] + (f90[sel] - f0[sel]) * ((1.0 - vdh) ** 5)[:, None]
        brdf = diffuse[sel] + (d_pi * vis_term)[:, None] * fres  # times pi
        out[sel] += radiance[sel] * nl[:, None] * brdf  # nl = visibility * n.l
    if len(wrapped):  # wrap-around diffuse: (n.l + w) / (1 + w) instead of max(n.l, 0)
        for (_, radiance, _), ndl, w in zip(incident, ndls, vis, strict=True):
            ndl_w, wr = ndl[wrapped], gb.wrap[wrapped]
            extra = np.clip((ndl_w + wr) / (1.0 + wr), 0.0, 1.0) - np.maximum(ndl_w, 0.0)
            out[wrapped] += (radiance[wrapped] * (w[wrapped] * extra)[:, None] * diffuse[wrapped]).astype(np.float32)
    return out


def render_linear(
    meshes: Sequence[MeshLike],
    K: np.ndarray,
    height: int,
    width: int,
    look: Look,
    supersample: int = 2,
    shadows: bool = True,
    with_depth: bool = False,
) -> tuple[np.ndarray, np.ndarray] | tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Shade meshes and composite them over the look's background, in linear RGB.

    Args:
        meshes: :class:`RenderMesh` (or ``(vertices_cam, faces[, T_local_cam])`` tuples),
            camera frame, metres; ``look.materials[i]`` shades ``meshes[i]``.
        K: (3,3) intrinsics of the (height, width) output image.
        look: materials, lights, ambient and a (height, width, 3) background.
        supersample: samples per pixel side (s x s box-averaged samples per pixel).
        shadows: cast shadow rays (else every light reaches every surface facing it).
        with_depth: also return the pixels' depth.
    Returns:
        image (H,W,3) float64 linear RGB (not clipped), and coverage (H,W) float64: the
        fraction of each pixel's samples that hit a mesh; with ``with_depth`` also (H,W) float64 the
        mean camera z of the samples that hit (``inf`` where none did).
    """
    meshes = [_as_mesh(m) for m in meshes]
    K = np.asarray(K, dtype=np.float64)
    if K.shape != (3, 3):
        raise ValueError(f"K must be (3,3), got {K.shape}")
    if int(height) < 1 or int(width) < 1:
        raise ValueError(f"image size must be positive, got {height}x{width}")
    if int(supersample) != supersample or supersample < 1:
        raise ValueError(f"supersample must be a positive integer, got {supersample}")
    if len(look.materials) != len(meshes):
        raise ValueError(f"look has {len(look.materials)} materials for {len(meshes)} meshes")
    if look.background.shape != (height, width, 3):
        raise ValueError(f"look background is {look.background.shape}, the image is {(height, width, 3)}")
    s = int(supersample)
    Ks = scale_intrinsics(K, s)
    hs, ws = height * s, width * s
    # rows / columns of the supersampled grid that can see any mesh, aligned to pixel blocks
    wins = [pixel_window(m.vertices_cam, Ks, hs, ws) for m in meshes if len(m.faces)]
    wins = [w for w in wins if w[1] > w[0] and w[3] > w[2]]
    total = np.zeros((height * width, 3))
    count = np.zeros(height * width)
    depth_sum = np.zeros(height * width)
    if wins:
        r0 = min(w[0] for w in wins) // s * s
        r1 = -(-max(w[1] for w in wins) // s) * s
        c0 = min(w[2] for w in wins) // s * s
        c1 = -(-max(w[3] for w in wins) // s) * s
        K_win = Ks.copy()
        K_win[0, 2] -= c0
        K_win[1, 2] -= r0
        h, w = r1 - r0, c1 - c0
        rays = camera_rays(K_win, h, w)
        scene = RayScene([(m.vertices_cam, m.faces) for m in meshes])
        hits = scene.cast(np.zeros(3), rays)
        idx = np.flatnonzero(hits.hit)
        if len(idx):
            sub = RayHits(hits.t[idx], hits.mesh_id[idx], hits.face_id[idx], hits.bary[idx])
            gb = _gbuffer(meshes, look.materials, rays[idx], sub)
            rng = np.random.default_rng([int(look.noise_seed), 0x50F7])
            sky = (look.sky_up, look.sky_gradient) if look.sky_gradient and look.sky_up is not None else None
            colour = _shade(scene, gb, look.lights, look.ambient, shadows, look.ambient_occlusion, rng, sky)
            rows, cols = np.divmod(idx, w)
            pix = ((r0 + rows) // s) * width + (c0 + cols) // s
            count = np.bincount(pix, minlength=height * width).astype(np.float64)
            total = np.stack([np.bincount(pix, colour[:, c], minlength=height * width) for c in range(3)], 1)
            if with_depth:
                depth_sum = np.bincount(pix, sub.t, minlength=height * width)
    coverage = (count / (s * s)).reshape(height, width)
    image = total.reshape(height, width, 3) / (s * s) + (1.0 - coverage)[..., None] * look.background
    if with_depth:
        with np.errstate(invalid="ignore", divide="ignore"):
            depth = np.where(count > 0, depth_sum / count, np.inf).reshape(height, width)
        return image, coverage, depth
    return image, coverage


def _mesh_aware_smoother(mesh_id: np.ndarray, hit_index: np.ndarray, shape: tuple[int, int], sigma: float):
    """A function that smooths an (N,) per-hit array over the (H,W) pixel grid with a Gaussian of
    ``sigma`` pixels, each mesh's pixels only among themselves (normalised convolution)."""
    from scipy.ndimage import gaussian_filter

    H, W = shape
    grid_id = np.full(H * W, -1, np.int64)
    grid_id[hit_index] = mesh_id
    grid_id = grid_id.reshape(H, W)
    ids = np.unique(mesh_id)
    # Each mesh is filtered within its pixels' bounding box grown by the kernel's reach (scipy truncates the
    # Gaussian at 4 sigma), clipped to the image: the values outside the box are zero, so the result is the
    # whole image's, for the cost of the box (most meshes cover a small part of the picture).
    reach = int(np.ceil(4.0 * sigma)) + 1
    rows, cols = np.divmod(hit_index, W)
    boxes, masks, weights, local = {}, {}, {}, {}
    for i in ids:
        sel = mesh_id == i
        r, c = rows[sel], cols[sel]
        box = (slice(max(r.min() - reach, 0), min(r.max() + reach + 1, H)),
               slice(max(c.min() - reach, 0), min(c.max() + reach + 1, W)))
        boxes[int(i)], masks[int(i)] = box, grid_id[box] == i
        weights[int(i)] = gaussian_filter(masks[int(i)].astype(np.float32), sigma, mode="nearest")
        local[int(i)] = (r - box[0].start, c - box[1].start)

    def smooth(values: np.ndarray) -> np.ndarray:
        grid = np.zeros(H * W, np.float32)
        grid[hit_index] = values
        grid = grid.reshape(H, W)
        out = np.zeros(len(values), np.float32)
        for i in ids:
            sel = mesh_id == i
            box, r, c = boxes[int(i)], *local[int(i)]
            blurred = gaussian_filter(grid[box] * masks[int(i)], sigma, mode="nearest") / np.maximum(weights[int(i)], 1e-6)
            out[sel] = blurred[r, c]
        return out

    return smooth


def render_adaptive(
    meshes: Sequence[MeshLike], K: np.ndarray, height: int, width: int, look: Look, denoise_sigma: float = 1.2,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The photo style's renderer: shading at pixel centres, 2x2 supersampling only at edges.

    Every pixel is shaded once at its centre; its soft-shadow and ambient-occlusion rays (one per
    light, :data:`AO_RAYS` for the ambient) are denoised over the pixel grid by a Gaussian of
    ``denoise_sigma`` pixels among the pixels of the same mesh. Pixels whose centre sees another
    mesh (or none) than one of its 4 neighbours are edges: they are shaded again at 2x2 sub-pixel
    positions and averaged, over the background where a sub-ray misses. About 3x cheaper than
    :func:`render_linear` at ``supersample=2`` for a full-frame scene.

    Returns:
        image (H,W,3) float64 linear, coverage (H,W) (fraction of the pixel's samples that hit; the
        centre alone off the edges), depth (H,W) camera z of the centre hit (``inf`` on a miss).
    """
    meshes = [_as_mesh(m) for m in meshes]
    K = np.asarray(K, dtype=np.float64)
    if len(look.materials) != len(meshes):
        raise ValueError(f"look has {len(look.materials)} materials for {len(meshes)} meshes")
    if look.background.shape != (height, width, 3):
        raise ValueError(f"look background is {look.background.shape}, the image is {(height, width, 3)}")
    H, W = int(height), int(width)
    scene = RayScene([(m.vertices_cam, m.faces) for m in meshes])
    rng = np.random.default_rng([int(look.noise_seed), 0x50F7])
    sky = (look.sky_up, look.sky_gradient) if look.sky_gradient and look.sky_up is not None else None
    rays = camera_rays(K, H, W)
    hits = scene.cast(np.zeros(3), rays, refine=False)
    idx = np.flatnonzero(hits.hit)
    image = look.background.reshape(-1, 3).astype(np.float64).copy()
    coverage = np.zeros(H * W)
    depth = np.full(H * W, np.inf)
    if len(idx) == 0:
        return image.reshape(H, W, 3), coverage.reshape(H, W), depth.reshape(H, W)
    sub = RayHits(hits.t[idx], hits.mesh_id[idx], hits.face_id[idx], hits.bary[idx])
    gb = _gbuffer(meshes, look.materials, rays[idx], sub, pixel_size=1.0 / K[0, 0])
    smooth = _mesh_aware_smoother(sub.mesh_id, idx, (H, W), denoise_sigma) if denoise_sigma > 0 else None
    image[idx] = _shade(scene, gb, look.lights, look.ambient, True, look.ambient_occlusion, rng, sky, smooth)
    coverage[idx] = 1.0
    depth[idx] = sub.t
    # edges: the centre sees another mesh (or none) than a 4-neighbour
    ids = hits.mesh_id.reshape(H, W)
    edge = np.zeros((H, W), bool)
    edge[1:] |= ids[1:] != ids[:-1]
    edge[:-1] |= ids[1:] != ids[:-1]
    edge[:, 1:] |= ids[:, 1:] != ids[:, :-1]
    edge[:, :-1] |= ids[:, 1:] != ids[:, :-1]
    epix = np.flatnonzero(edge.ravel())
    if len(epix):
        rows, cols = np.divmod(epix, W)
        offsets = np.array([[-0.25, -0.25], [0.25, -0.25], [-0.25, 0.25], [0.25, 0.25]])
        uv = np.stack([cols + 0.5, rows + 0.5], 1)[:, None, :] + offsets[None]  # (E,4,2)
        uv1 = np.concatenate([uv.reshape(-1, 2), np.ones((len(epix) * 4, 1))], 1)
        srays = uv1 @ np.linalg.inv(K).T
        shits = scene.cast(np.zeros(3), srays, refine=False)
        sidx = np.flatnonzero(shits.hit)
        colour = np.broadcast_to(look.background.reshape(-1, 3)[epix][:, None], (len(epix), 4, 3)).reshape(-1, 3).copy()
        if len(sidx):
            ssub = RayHits(shits.t[sidx], shits.mesh_id[sidx], shits.face_id[sidx], shits.bary[sidx])
            sgb = _gbuffer(meshes, look.materials, srays[sidx], ssub, pixel_size=0.5 / K[0, 0])
            colour[sidx] = _shade(scene, sgb, look.lights, look.ambient, True, look.ambient_occlusion, rng, sky)
        image[epix] = colour.reshape(-1, 4, 3).mean(1)
        coverage[epix] = shits.hit.reshape(-1, 4).mean(1)
    return image.reshape(H, W, 3), coverage.reshape(H, W), depth.reshape(H, W)


def render_rgb(
    meshes: Sequence[MeshLike],
    K: np.ndarray,
    height: int,
    width: int,
    look: Look,
    supersample: int = 2,
    shadows: bool = True,
) -> np.ndarray:
    """A lit, shaded, anti-aliased image of meshes over the look's background.

    See :func:`render_linear` for the arguments; the look's blur and pixel noise are then
    applied by :func:`chord.render.appearance.post_process`, or, for a look with a ``camera``
    (the photo style), rendered by :func:`render_adaptive` (``supersample`` and ``shadows`` do not
    apply), then its exposure, depth of field, noise and JPEG by :func:`chord.render.camera_fx.apply_camera`.

    Returns:
        (H,W,3) float32 sRGB in [0,1].
    """
    if look.camera is not None:
        from chord.render.camera_fx import apply_camera

        image, _, depth = render_adaptive(meshes, K, height, width, look)
        return apply_camera(image, depth, look.camera)
    image, _ = render_linear(meshes, K, height, width, look, supersample, shadows)
    return post_process(image, look.blur_sigma, look.noise_sigma, look.noise_seed)
