"""A forearm attached to the hand's wrist, for renders that look like photos of a hand.

The hand models (open hand and MANO) end at the wrist; a photo always shows the arm the
hand belongs to, and detectors trained on photos (MediaPipe's palm detector) rely on it.
:func:`attach_forearm` grows the arm out of the hand's wrist: elliptical sections in the
wrist's joint frame, sized from the hand's own wrist section (:func:`wrist_radii`), widening
towards the muscle belly and narrowing a little towards the elbow (adult means: wrist about
55 x 38 mm, forearm 70-80 x 60 mm). A sleeve (:func:`sleeve_mesh`: a wider, slightly wrinkled
tube from some distance behind the wrist to the elbow) is optional.

Frames: in the wrist's rest frame (chord's hands at rest: fingers towards -x, back of the hand +y,
thumb +z), the arm runs along +x, bent at the wrist by small flexion (about z) and
deviation (about y) angles. ``T_world_wrist`` places it: the hand model's
``transforms[:, 0]`` (world-from-root-joint) of the posed hand.

:func:`attach_forearm` joins the arm to the hand without a seam: chord's hands close their
wrist opening with a fan of triangles (:func:`wrist_opening` finds it); the render mesh drops that
fan and grows the arm out of the opening's own loop of vertices, blending from the hand's wrist
section into the arm's ellipse over the first few centimetres, so hand and arm are one smooth
surface (one set of shading normals, no crease for ambient occlusion to darken).

This is render geometry only: the hand's maps, keypoints and pose features never include it.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np
import torch


@dataclass(frozen=True)
class ForearmSpec:
    """One forearm's geometry, in the wrist's rest frame (metres, radians).

    Attributes:
        length: wrist to the tube's far end.
        wrist_radii: (ry, rz) half thickness (back-palm, +y) and half width (thumb side, +z) at the wrist.
        belly_scale: the section's growth at the muscle belly (40 % of the length), relative to the wrist.
        flexion, deviation: the arm's bend relative to the hand, about the wrist's z and y axes.
        sleeve_start: where a sleeve starts (distance from the wrist), ``None`` for a bare arm.
        sleeve_scale: the sleeve's radii relative to the arm's.
    """

    length: float
    wrist_radii: tuple[float, float]
    belly_scale: float = 1.35
    flexion: float = 0.0
    deviation: float = 0.0
    sleeve_start: float | None = None
    sleeve_scale: float = 1.25


def wrist_radii(hand, shape: torch.Tensor | None = None) -> tuple[float, float]:
    """Half thickness (y) and half width (z) of the hand's rest mesh in the last 12 mm before the wrist (m).

    Args:
        hand: a :class:`chord.hand.HandModel`; shape: (1,10) or (10,) coefficients (default mean).
    """
    dtype = hand.v_template.dtype
    shape = torch.zeros(1, hand.num_betas, dtype=dtype) if shape is None else torch.as_tensor(shape, dtype=dtype).reshape(1, -1)
    with torch.no_grad():
        out = hand.articulate(torch.zeros(1, 16, 3, dtype=dtype), shape)
    v = (out.vertices[0] - out.transforms[0, 0, :3, 3]).double().numpy()
    near = v[v[:, 0] > v[:, 0].max() - 0.012]
    return float(np.abs(near[:, 1]).max()), float(np.abs(near[:, 2]).max())


def sample_forearm(rng: np.random.Generator, radii: tuple[float, float]) -> ForearmSpec:
    """A random forearm for a hand of wrist ``radii`` (:func:`wrist_radii`): 20-30 cm long, bent up to
    about 20 degrees at the wrist, a sleeve in 55 % of arms."""
    sleeve = float(rng.uniform(0.03, 0.16)) if rng.random() < 0.55 else None
    return ForearmSpec(
        length=float(rng.uniform(0.35, 0.5)),
        wrist_radii=(radii[0] * rng.uniform(0.9, 1.0), radii[1] * rng.uniform(0.9, 1.0)),
        belly_scale=float(rng.uniform(1.2, 1.5)),
        flexion=float(np.clip(rng.normal(0.0, 0.18), -0.35, 0.35)),
        deviation=float(np.clip(rng.normal(0.0, 0.1), -0.2, 0.2)),
        sleeve_start=sleeve,
        sleeve_scale=float(rng.uniform(1.15, 1.45)),
    )


def arm_rotation(spec: ForearmSpec) -> np.ndarray:
    """(3,3) wrist-from-arm rotation: the arm's +x is the wrist's +x bent by flexion (about z) then deviation (about y)."""
    cf, sf = np.cos(spec.flexion), np.sin(spec.flexion)
    cd, sd = np.cos(spec.deviation), np.sin(spec.deviation)
    Rz = np.array([[cf, -sf, 0.0], [sf, cf, 0.0], [0.0, 0.0, 1.0]])
    Ry = np.array([[cd, 0.0, sd], [0.0, 1.0, 0.0], [-sd, 0.0, cd]])
    return Ry @ Rz


def _profile(spec: ForearmSpec, s: np.ndarray) -> np.ndarray:
    """(n,) radius scale along the arm at distances ``s`` from the wrist: 1 at the wrist, the belly at 40 %,
    0.9 x belly at the elbow (smooth)."""
    t = np.clip(s / spec.length, 0.0, 1.0)
    rise = np.sin(np.clip(t / 0.4, 0.0, 1.0) * np.pi / 2) ** 2
    fall = np.where(t > 0.4, ((t - 0.4) / 0.6) ** 2 * 0.1, 0.0)
    return 1.0 + (spec.belly_scale - 1.0) * rise - spec.belly_scale * fall


def _tube(spec: ForearmSpec, s: np.ndarray, scale: np.ndarray, wrinkle: float, rng_phase: float,
          segments: int = 28) -> tuple[np.ndarray, np.ndarray]:
    """A closed tube of elliptical sections at arm distances ``s`` (n,), radii ``scale`` x wrist radii."""
    ry, rz = spec.wrist_radii
    a = np.linspace(0.0, 2 * np.pi, segments, endpoint=False)
    bumps = 1.0 + wrinkle * np.sin(3 * a[None, :] + 9.0 * s[:, None] / max(spec.length, 1e-6) + rng_phase)
    y = ry * scale[:, None] * np.sin(a)[None] * bumps
    z = rz * scale[:, None] * np.cos(a)[None] * bumps
    x = np.broadcast_to(s[:, None], y.shape)
    ring = np.stack([x, y, z], -1).reshape(-1, 3)
    n, m = len(s), segments
    i = np.arange(n - 1)[:, None] * m
    j = np.arange(m)[None, :]
    a0, a1 = i + j, i + (j + 1) % m
    b0, b1 = a0 + m, a1 + m
    sides = np.concatenate([np.stack([a0, b1, b0], -1).reshape(-1, 3), np.stack([a0, a1, b1], -1).reshape(-1, 3)])
    caps_v = np.array([[s[0], 0.0, 0.0], [s[-1], 0.0, 0.0]])
    c0, c1 = len(ring), len(ring) + 1
    first = np.stack([np.full(m, c0), (j[0] + 1) % m, j[0]], -1)
    last = np.stack([np.full(m, c1), (n - 1) * m + j[0], (n - 1) * m + (j[0] + 1) % m], -1)
    faces = np.concatenate([sides, first, last])[:, ::-1].astype(np.int64)  # outward
    return np.concatenate([ring, caps_v]), faces


def sleeve_mesh(spec: ForearmSpec, T_world_wrist: np.ndarray, phase: float = 0.0,
                rings: int = 9) -> tuple[np.ndarray, np.ndarray] | None:
    """The arm's sleeve (a wider, slightly wrinkled closed tube from ``spec.sleeve_start`` to the elbow),
    world frame, or ``None`` for a bare arm.

    Args:
        spec: the arm's geometry; T_world_wrist: (4,4) the posed hand's root-joint transform
            (``HandOutput.transforms[0, 0]``), in the frame the mesh is wanted in.
        phase: the wrinkles' phase.
    """
    if spec.sleeve_start is None or spec.sleeve_start >= spec.length - 0.02:
        return None
    T = np.asarray(T_world_wrist, dtype=np.float64)
    R = T[:3, :3] @ arm_rotation(spec)
    ss = np.linspace(spec.sleeve_start, spec.length + 0.01, rings)
    v, f = _tube(spec, ss, _profile(spec, ss) * spec.sleeve_scale, 0.04, phase)
    return v @ R.T + T[:3, 3], f


BLEND_LENGTH = 0.04
"""Over this distance (m) from the wrist the arm's sections blend from the hand's wrist loop into its ellipse."""


@dataclass(frozen=True)
class WristOpening:
    """The fan closing a hand mesh's wrist: ``cap`` (F,) bool, the fan's faces; ``loop`` (n,) the opening's
    vertex ids, ordered as the remaining faces' boundary half-edges run (so a tube that follows it is
    oriented as the hand)."""

    cap: np.ndarray
    loop: np.ndarray


def wrist_opening(hand) -> WristOpening | None:
    """The wrist's closing fan and loop of ``hand`` (found on its rest mesh: faces near the wrist end
    that face along +x), or ``None`` if what remains does not have exactly one boundary loop."""
    return _opening(id(hand), hand)


@lru_cache(maxsize=4)
def _opening(_key: int, hand) -> WristOpening | None:
    dtype = hand.v_template.dtype
    with torch.no_grad():
        out = hand.articulate(torch.zeros(1, 16, 3, dtype=dtype))
    v = (out.vertices[0] - out.transforms[0, 0, :3, 3]).double().numpy()
    f = hand.faces.cpu().numpy().astype(np.int64)
    tri = v[f]
    normal = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    normal /= np.maximum(np.linalg.norm(normal, axis=1, keepdims=True), 1e-30)
    cap = (tri.mean(1)[:, 0] > v[:, 0].max() - 0.012) & (normal[:, 0] > 0.7)
    rest = f[~cap]
    half = {(int(a), int(b)) for a, b in np.concatenate([rest[:, [0, 1]], rest[:, [1, 2]], rest[:, [2, 0]]])}
    boundary = {a: b for a, b in half if (b, a) not in half}
    if not boundary:
        return None
    start = next(iter(boundary))
    loop = [start]
    while boundary.get(loop[-1]) is not None and boundary[loop[-1]] != start and len(loop) <= len(boundary):
        loop.append(boundary[loop[-1]])
    if len(loop) != len(boundary) or boundary.get(loop[-1]) != start:
        return None
    return WristOpening(cap, np.array(loop, dtype=np.int64))


def attach_forearm(spec: ForearmSpec, hand_vertices: np.ndarray, hand_faces: np.ndarray, opening: WristOpening,
                   T_world_wrist: np.ndarray, rings: int = 18) -> tuple[np.ndarray, np.ndarray]:
    """One closed mesh of the posed hand and its forearm, world frame (the hand's vertices come first, in order).

    Args:
        spec: the arm; hand_vertices: (V,3) posed hand, world frame; hand_faces: (F,3);
        opening: :func:`wrist_opening` of the hand model; T_world_wrist: (4,4) the posed root joint.
    Returns:
        vertices (V + rings * n + 1, 3) and faces: the hand without its wrist fan, a tube grown out of the
        wrist loop (n vertices) and a fan closing the elbow end.
    """
    T = np.asarray(T_world_wrist, dtype=np.float64)
    R = T[:3, :3] @ arm_rotation(spec)
    loop = np.asarray(hand_vertices, np.float64)[opening.loop]
    centre = loop.mean(0)
    q = (loop - centre) @ R  # arm frame: x along the arm
    theta = np.arctan2(q[:, 1], q[:, 2])
    ry, rz = spec.wrist_radii
    s = np.linspace(0.0, spec.length, rings + 1)[1:]
    beta = np.clip(s / BLEND_LENGTH, 0.0, 1.0)
    beta = (beta * beta * (3 - 2 * beta))[:, None]
    prof = _profile(spec, s)[:, None]
    x = s[:, None] + (1 - beta) * q[None, :, 0]
    y = (1 - beta) * q[None, :, 1] + beta * ry * prof * np.sin(theta)[None]
    z = (1 - beta) * q[None, :, 2] + beta * rz * prof * np.cos(theta)[None]
    ring_v = np.stack([x, y, z], -1) @ R.T + centre  # (rings, n, 3)
    end = centre + R[:, 0] * spec.length
    V = len(hand_vertices)
    n = len(loop)
    ids = np.concatenate([opening.loop[None], V + np.arange(rings * n).reshape(rings, n)])  # (rings + 1, n)
    a, b = ids[:-1], ids[1:]  # consecutive rings
    a1, b1 = np.roll(a, -1, 1), np.roll(b, -1, 1)
    # each hand boundary half-edge i -> i+1 is met by the tube's i+1 -> i
    tube = np.concatenate([np.stack([a1, a, b], -1).reshape(-1, 3), np.stack([a1, b, b1], -1).reshape(-1, 3)])
    c = V + rings * n
    cap = np.stack([np.roll(ids[-1], -1), ids[-1], np.full(n, c)], -1)
    vertices = np.concatenate([np.asarray(hand_vertices, np.float64), ring_v.reshape(-1, 3), end[None]])
    faces = np.concatenate([np.asarray(hand_faces, np.int64)[~opening.cap], tube, cap])
    return vertices, faces


def elbow_direction(spec: ForearmSpec, T_world_wrist: np.ndarray) -> np.ndarray:
    """(3,) unit world direction from the wrist towards the elbow."""
    T = np.asarray(T_world_wrist, dtype=np.float64)
    return T[:3, :3] @ arm_rotation(spec)[:, 0]
