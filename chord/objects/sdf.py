"""Signed distance to a triangle mesh: exact queries, a torch autograd wrapper, DeepSDF samples, a cache.

Distances come from an ``igl.AABB`` tree (exact point-to-triangle distance). The sign, on a
closed, consistently oriented mesh, comes from the angle-weighted pseudonormal at the closest
point (Baerentzen & Aanaes 2005: the face's normal inside a face, the sum of the two faces'
normals on an edge, the angle-weighted vertex normal at a vertex; ``(p - c) . n < 0`` means
inside), which costs almost nothing beyond the distance query. Elsewhere it comes from the
generalized winding number (``igl.FastWindingNumberBVH``; > 0.5 means inside), which stays
right away from the holes of a mesh that is not watertight: for a mesh that is not closed, and,
on a closed mesh, for the few points whose pseudonormal test is unsure (closest face a
near-degenerate sliver or next to one, or ``p - c`` almost tangent to the surface). Faces must
be oriented outwards (positive volume); the signed distance is negative inside. Everything is in the mesh's frame and units
(metres, canonical object frame in this project).
"""

from __future__ import annotations

import hashlib
import inspect
import json
import warnings
import zipfile
from dataclasses import dataclass
from pathlib import Path

import igl
import numpy as np
import torch
import trimesh

from chord.io.atomic import atomic_path

_EPS_DIR = 1e-7  # below this |p - c| (m) the gradient falls back to the closest face's normal
_SLIVER = 1e-4  # a face with 2 * area / longest edge^2 below this has no reliable normal
_BARY_TOL = 1e-9  # a closest point's barycentric coordinate below this puts it on an edge or vertex
_SURE_COS = 1e-3  # the pseudonormal test decides where |cos(p - c, n)| is at least this
_CACHE_VERSION = 1


def _as_vertices_faces(mesh_or_vertices, faces=None) -> tuple[np.ndarray, np.ndarray]:
    if isinstance(mesh_or_vertices, trimesh.Trimesh):
        if faces is not None:
            raise ValueError("give either a trimesh.Trimesh or (vertices, faces), not both")
        vertices, faces = mesh_or_vertices.vertices, mesh_or_vertices.faces
    else:
        vertices = mesh_or_vertices
        if faces is None:
            raise ValueError("faces are required when vertices are given as an array")
    V = np.ascontiguousarray(vertices, dtype=np.float64)
    F = np.ascontiguousarray(faces, dtype=np.int64)
    if V.ndim != 2 or V.shape[1] != 3 or len(V) == 0:
        raise ValueError(f"vertices must be a non-empty (V,3) array, got shape {V.shape}")
    if F.ndim != 2 or F.shape[1] != 3 or len(F) == 0:
        raise ValueError(f"faces must be a non-empty (F,3) array, got shape {F.shape}")
    if F.min() < 0 or F.max() >= len(V):
        raise ValueError(f"face indices must lie in [0, {len(V) - 1}], got [{F.min()}, {F.max()}]")
    if not np.isfinite(V).all():
        raise ValueError("vertices contain NaN or infinite values")
    return V, F


def _as_points(points) -> np.ndarray:
    P = np.ascontiguousarray(points, dtype=np.float64)
    if P.ndim != 2 or P.shape[1] != 3:
        raise ValueError(f"points must be an (N,3) array, got shape {P.shape}")
    if not np.isfinite(P).all():
        raise ValueError("points contain NaN or infinite values")
    return P


class MeshSDF:
    """Signed distance field of one triangle mesh (built once, queried many times).

    Args:
        mesh_or_vertices: a ``trimesh.Trimesh``, or (V,3) vertices.
        faces: (F,3) vertex indices when vertices are given; outward-oriented.
    """

    def __init__(self, mesh_or_vertices, faces=None):
        self.vertices, self.faces = _as_vertices_faces(mesh_or_vertices, faces)
        self._tree = igl.AABB()
        self._tree.init(self.vertices, self.faces)
        self._winding = None  # igl's fast-winding-number hierarchy, built on the first query and kept
        tri = self.vertices[self.faces]
        n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        norm = np.linalg.norm(n, axis=1, keepdims=True)
        # degenerate faces get a zero normal (they are never the unique closest face in practice)
        self.face_normals = np.divide(n, norm, out=np.zeros_like(n), where=norm > 0)
        self._pseudo = _Pseudonormals.of(self.vertices, self.faces, self.face_normals, norm[:, 0])

    def winding_number(self, points) -> np.ndarray:
        """(N,) generalized winding numbers of (N,3) points (about 1 inside, 0 outside)."""
        P = _as_points(points)
        if len(P) == 0:
            return np.zeros(0)
        if self._winding is None:  # the same numbers as igl.fast_winding_number, without rebuilding its tree per call
            self._winding = igl.FastWindingNumberBVH()
            self._winding.init(self.vertices, self.faces, 2)
        return np.asarray(self._winding.winding_number(P, 2.0), dtype=np.float64)

    def inside(self, points) -> np.ndarray:
        """(N,) bool: inside the mesh, for (N,3) points (the module docstring says how it is decided)."""
        P = _as_points(points)
        if self._pseudo is None:
            return self.winding_number(P) > 0.5
        _, face, closest = self.closest(P)
        return self._inside_at(P, face, closest)

    def _inside_at(self, P: np.ndarray, face: np.ndarray, closest: np.ndarray) -> np.ndarray:
        """(N,) bool inside for (N,3) points whose closest faces (N,) and points (N,3) are known."""
        if self._pseudo is None:
            return self.winding_number(P) > 0.5
        inside, sure = self._pseudo.inside(self.vertices, self.faces, P, face, closest)
        if not sure.all():
            unsure = ~sure
            inside[unsure] = self.winding_number(P[unsure]) > 0.5
        return inside

    def closest(self, points) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Closest surface points of (N,3) points.

        Returns:
            squared distances (N,), closest face indices (N,) int64, closest points (N,3).
        """
        P = _as_points(points)
        if len(P) == 0:
            return np.zeros(0), np.zeros(0, dtype=np.int64), np.zeros((0, 3))
        sqrd, face, closest = self._tree.squared_distance(self.vertices, self.faces, P)
        return np.asarray(sqrd, np.float64), np.asarray(face, np.int64), np.asarray(closest, np.float64)

    def query(self, points) -> tuple[np.ndarray, np.ndarray]:
        """Signed distances and their gradients.

        Args:
            points: (N,3) points in the mesh frame.
        Returns:
            sdf (N,) float64, negative inside; grad (N,3) float64 unit vectors
            ``sign * (p - c) / |p - c|`` (c the closest surface point), or the closest face's
            outward normal where ``|p - c| <= 1e-7``.
        """
        P = _as_points(points)
        sqrd, face, closest = self.closest(P)
        sign = np.where(self._inside_at(P, face, closest), -1.0, 1.0)
        dist = np.sqrt(np.maximum(sqrd, 0.0))
        diff = P - closest
        far = dist > _EPS_DIR
        grad = self.face_normals[face].copy()
        grad[far] = sign[far, None] * diff[far] / dist[far, None]
        return sign * dist, grad

    def signed_distance(self, points) -> np.ndarray:
        """(N,) signed distances of (N,3) points (negative inside)."""
        return self.query(points)[0]


@dataclass
class _Pseudonormals:
    """Angle-weighted pseudonormals of a closed, consistently oriented mesh (not unit length).

    Attributes:
        edge: (F,3,3) the normal of face f's edge k (from corner k to corner k+1): the sum of its
            two faces' unit normals.
        vertex: (V,3) each vertex's incident unit face normals weighted by the face's angle there.
        unsure: (F,) bool faces where the test does not decide: slivers and faces sharing a vertex
            with one.
    """

    edge: np.ndarray
    vertex: np.ndarray
    unsure: np.ndarray

    @classmethod
    def of(cls, V: np.ndarray, F: np.ndarray, normals: np.ndarray, twice_area: np.ndarray) -> _Pseudonormals | None:
        """The pseudonormals of (V,3), (F,3), given (F,3) unit face normals and (F,) twice the areas;
        ``None`` unless every directed edge appears once and its reverse once (closed, oriented)."""
        tail, head = F.reshape(-1), np.roll(F, -1, axis=1).reshape(-1)  # directed edge 3f+k: corner k -> k+1
        key, reverse = tail * len(V) + head, head * len(V) + tail
        order = np.argsort(key, kind="stable")
        sorted_key = key[order]
        if len(np.unique(sorted_key)) != len(key):
            return None
        pos = np.minimum(np.searchsorted(sorted_key, reverse), len(key) - 1)
        if not np.array_equal(sorted_key[pos], reverse):
            return None
        twin_face = order[pos] // 3
        edge = (normals[np.arange(len(key)) // 3] + normals[twin_face]).reshape(-1, 3, 3)
        tri = V[F]
        longest = np.max([np.sum((tri[:, (k + 1) % 3] - tri[:, k]) ** 2, axis=1) for k in range(3)], axis=0)
        sliver = twice_area < _SLIVER * np.maximum(longest, np.finfo(float).tiny)
        vertex = np.zeros_like(V)
        for k in range(3):
            u, w = tri[:, (k + 1) % 3] - tri[:, k], tri[:, (k + 2) % 3] - tri[:, k]
            angle = np.arctan2(np.linalg.norm(np.cross(u, w), axis=1), np.sum(u * w, axis=1))
            np.add.at(vertex, F[:, k], np.where(sliver, 0.0, angle)[:, None] * normals)
        near_sliver = np.zeros(len(V), bool)
        near_sliver[F[sliver].reshape(-1)] = True
        return cls(edge=edge, vertex=vertex, unsure=near_sliver[F].any(axis=1))

    def inside(self, V: np.ndarray, F: np.ndarray, P: np.ndarray, face: np.ndarray,
               closest: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(N,) bool inside and (N,) bool sure for (N,3) points with closest faces (N,) and points (N,3)."""
        a, b, c = (V[F[face, k]] for k in range(3))
        e0, e1, q = b - a, c - a, closest - a
        d00, d01, d11 = np.sum(e0 * e0, 1), np.sum(e0 * e1, 1), np.sum(e1 * e1, 1)
        d20, d21 = np.sum(q * e0, 1), np.sum(q * e1, 1)
        den = d00 * d11 - d01 * d01
        with np.errstate(divide="ignore", invalid="ignore"):
            bv, bw = (d11 * d20 - d01 * d21) / den, (d00 * d21 - d01 * d20) / den
        bary = np.stack([1.0 - bv - bw, bv, bw], axis=1)
        on_zero = bary < _BARY_TOL
        zeros = on_zero.sum(axis=1)
        normal = np.cross(e0, e1)  # inside the face: the face's own normal
        on_edge = zeros == 1  # the coordinate of corner k vanishes: the edge from corner k+1 to k+2
        k = np.argmax(on_zero[on_edge], axis=1)
        normal[on_edge] = self.edge[face[on_edge], (k + 1) % 3]
        on_vertex = zeros >= 2
        corner = np.argmax(bary[on_vertex], axis=1)
        normal[on_vertex] = self.vertex[F[face[on_vertex], corner]]
        d = P - closest
        dot = np.sum(d * normal, axis=1)
        scale = np.linalg.norm(d, axis=1) * np.linalg.norm(normal, axis=1)
        sure = np.isfinite(bary).all(axis=1) & ~self.unsure[face] & (np.abs(dot) >= _SURE_COS * scale) & (scale > 0)
        return dot < 0, sure


class _SdfFunction(torch.autograd.Function):
    @staticmethod
    def forward(ctx, points: torch.Tensor, msdf: MeshSDF) -> torch.Tensor:
        flat = points.detach().reshape(-1, 3).to(device="cpu", dtype=torch.float64).numpy()
        sdf, grad = msdf.query(flat)
        ctx.save_for_backward(torch.from_numpy(grad).to(device=points.device, dtype=points.dtype))
        ctx.shape = points.shape
        return torch.from_numpy(sdf).to(device=points.device, dtype=points.dtype).reshape(points.shape[:-1])

    @staticmethod
    def backward(ctx, grad_out: torch.Tensor):
        (grad,) = ctx.saved_tensors
        return (grad_out.reshape(-1, 1) * grad).reshape(ctx.shape), None


def sdf_torch(msdf: MeshSDF, points: torch.Tensor) -> torch.Tensor:
    """Differentiable signed distance of ``points`` (..., 3) to ``msdf``'s mesh.

    Computed on the CPU with numpy; the result has shape (...,) and the dtype and device of
    ``points``. The backward pass uses the gradients of :meth:`MeshSDF.query` (first order only).
    """
    if not isinstance(points, torch.Tensor):
        raise ValueError(f"points must be a torch.Tensor, got {type(points).__name__}")
    if points.ndim == 0 or points.shape[-1] != 3:
        raise ValueError(f"points must have shape (..., 3), got {tuple(points.shape)}")
    return _SdfFunction.apply(points, msdf)


@dataclass
class SdfSamples:
    """DeepSDF-style training samples of one mesh, in the mesh's (canonical) frame.

    Attributes:
        points: (N,3) float32 sample positions (m).
        sdf: (N,) float32 exact signed distances at ``points`` (m, negative inside).
        kind: (N,) uint8: 0 near-surface coarse noise, 1 near-surface fine noise, 2 uniform in the cube.
    """

    points: np.ndarray
    sdf: np.ndarray
    kind: np.ndarray

    KIND_COARSE = 0
    KIND_FINE = 1
    KIND_UNIFORM = 2

    def __len__(self) -> int:
        return len(self.points)


def sample_surface_points(V: np.ndarray, F: np.ndarray, n: int, rng: np.random.Generator) -> np.ndarray:
    """(n,3) area-weighted uniform samples of the surface of a (V,3), (F,3) mesh, drawn from ``rng``."""
    return sample_surface(V, F, n, rng)[0]


def sample_surface(V: np.ndarray, F: np.ndarray, n: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """:func:`sample_surface_points` and the (n,) index of the face each point lies on (the same draws)."""
    tri = V[F]
    e1, e2 = tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]
    area = np.linalg.norm(np.cross(e1, e2), axis=1)
    total = area.sum()
    if not total > 0:
        raise ValueError("the mesh has zero surface area")
    cdf = np.cumsum(area) / total
    face = np.minimum(np.searchsorted(cdf, rng.random(n), side="right"), len(F) - 1)
    uv = rng.random((n, 2))
    flip = uv.sum(1) > 1
    uv[flip] = 1 - uv[flip]
    return tri[face, 0] + uv[:, :1] * e1[face] + uv[:, 1:] * e2[face], face


def sample_sdf(
    mesh: trimesh.Trimesh | MeshSDF,
    n_points: int = 100_000,
    seed: int = 0,
    *,
    uniform_fraction: float = 0.08,
    fine_fraction: float = 0.5,
    sigma_coarse: float | None = None,
    sigma_fine: float | None = None,
    cube_half: float | None = None,
) -> SdfSamples:
    """DeepSDF-style SDF samples of a mesh in its canonical frame, with exact signed distances.

    DeepSDF normalises each shape to the unit sphere, perturbs area-weighted surface samples with
    Gaussian noise of variance 0.0025 and 0.00025 and adds about 8% uniform points in [-1,1]^3.
    We keep metres and scale by the bounding-sphere radius ``r = max |v|`` of the vertices about
    the canonical origin: ``sigma_coarse = sqrt(0.0025) r`` (0.05 r), ``sigma_fine = sqrt(0.00025) r``
    (0.0158 r), uniform points in ``[-1.1 r, 1.1 r]^3`` (``cube_half = 1.1 r``). The noise is
    isotropic, per coordinate.

    Counts: ``n_uniform = round(uniform_fraction * n_points)``; of the remaining near-surface points
    ``round(fine_fraction * n_near)`` get the fine noise and the rest the coarse noise. The default
    100k points take about 1 s for a 20k-face mesh on two CPU cores (DeepSDF used about 250k+25k).

    Args:
        mesh: the mesh (or its :class:`MeshSDF`), canonical frame, m.
        n_points: total number of samples N.
        seed: seed of ``numpy.random.default_rng``; same seed and arguments give identical arrays.
        uniform_fraction, fine_fraction: the count split, each in [0, 1].
        sigma_coarse, sigma_fine: noise standard deviations (m); ``None`` for the defaults above.
        cube_half: half side (m) of the uniform cube centred on the origin; ``None`` for 1.1 r.
    Returns:
        :class:`SdfSamples` ordered coarse, fine, uniform.
    """
    msdf = mesh if isinstance(mesh, MeshSDF) else MeshSDF(mesh)
    n_points = int(n_points)
    if n_points < 1:
        raise ValueError(f"n_points must be >= 1, got {n_points}")
    for name, frac in (("uniform_fraction", uniform_fraction), ("fine_fraction", fine_fraction)):
        if not 0.0 <= frac <= 1.0:
            raise ValueError(f"{name} must lie in [0, 1], got {frac}")
    r = float(np.linalg.norm(msdf.vertices, axis=1).max())
    if not r > 0:
        raise ValueError("the mesh's bounding-sphere radius about the origin is zero")
    s_coarse = np.sqrt(0.0025) * r if sigma_coarse is None else float(sigma_coarse)
    s_fine = np.sqrt(0.00025) * r if sigma_fine is None else float(sigma_fine)
    half = 1.1 * r if cube_half is None else float(cube_half)
    if s_coarse < 0 or s_fine < 0 or half <= 0:
        raise ValueError("sigma_coarse and sigma_fine must be >= 0 and cube_half > 0")

    n_uniform = int(round(uniform_fraction * n_points))
    n_near = n_points - n_uniform
    n_fine = int(round(fine_fraction * n_near))
    n_coarse = n_near - n_fine

    rng = np.random.default_rng(seed)
    surface = sample_surface_points(msdf.vertices, msdf.faces, n_near, rng)
    sigma = np.repeat([s_coarse, s_fine], [n_coarse, n_fine])[:, None]
    near = surface + rng.standard_normal((n_near, 3)) * sigma
    uniform = rng.uniform(-half, half, (n_uniform, 3))
    points = np.concatenate([near, uniform]).astype(np.float32)
    kind = np.repeat(np.array([0, 1, 2], np.uint8), [n_coarse, n_fine, n_uniform])
    sdf = msdf.signed_distance(points.astype(np.float64)).astype(np.float32)
    return SdfSamples(points=points, sdf=sdf, kind=kind)


_SAMPLE_SIGNATURE = inspect.signature(sample_sdf)


def _sample_args(sample_args: dict) -> dict:
    """``sample_args`` completed with :func:`sample_sdf`'s defaults (the mesh left out)."""
    try:
        bound = _SAMPLE_SIGNATURE.bind(None, **sample_args)
    except TypeError as e:
        raise ValueError(f"bad sample_sdf arguments: {e}") from None
    bound.apply_defaults()
    args = dict(bound.arguments)
    del args["mesh"]
    return args


def sdf_cache_key(mesh: trimesh.Trimesh | MeshSDF, **sample_args) -> str:
    """sha256 hex digest of the mesh's vertex (float64) and face (int64) bytes and the full
    :func:`sample_sdf` arguments (defaults filled in)."""
    V, F = (mesh.vertices, mesh.faces) if isinstance(mesh, MeshSDF) else _as_vertices_faces(mesh)
    h = hashlib.sha256(f"chord-sdf-samples-v{_CACHE_VERSION}".encode())
    for a in (V, F):
        h.update(str(a.shape).encode())
        h.update(np.ascontiguousarray(a).tobytes())
    args = json.dumps(_sample_args(sample_args), sort_keys=True, default=lambda o: np.asarray(o).item())
    h.update(args.encode())
    return h.hexdigest()


def _read_cache(path: Path, key: str) -> SdfSamples:
    with np.load(path, allow_pickle=False) as z:
        if str(z["key"]) != key:
            raise ValueError("cache key mismatch")
        samples = SdfSamples(points=z["points"], sdf=z["sdf"], kind=z["kind"])
    n = len(samples.points)
    if samples.points.shape != (n, 3) or samples.sdf.shape != (n,) or samples.kind.shape != (n,):
        raise ValueError("inconsistent array shapes")
    return samples


def cached_sdf_samples(mesh: trimesh.Trimesh | MeshSDF, cache_dir: str | Path, **sample_args) -> SdfSamples:
    """:func:`sample_sdf` of ``mesh`` with ``sample_args``, cached per instance in ``cache_dir``.

    The file is ``cache_dir/sdf_<key>.npz`` with ``key`` from :func:`sdf_cache_key` (first 32 hex
    digits in the name, the full key stored inside and checked), written atomically. A file that
    cannot be read (corrupt, truncated, wrong key or shapes) is regenerated and overwritten
    atomically, with a ``RuntimeWarning`` naming it.
    """
    key = sdf_cache_key(mesh, **sample_args)
    path = Path(cache_dir) / f"sdf_{key[:32]}.npz"
    if path.exists():
        try:
            return _read_cache(path, key)
        except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile) as e:
            warnings.warn(f"unreadable SDF cache file {path} ({e}); regenerating it", RuntimeWarning, stacklevel=2)
    samples = sample_sdf(mesh, **sample_args)
    with atomic_path(path) as tmp, open(tmp, "wb") as f:
        np.savez(f, points=samples.points, sdf=samples.sdf, kind=samples.kind, key=np.array(key))
    return samples
