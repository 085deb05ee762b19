"""Appearance of chord's synthetic RGB renders: materials, solid textures, lights, backgrounds.

Everything here is deterministic given a ``numpy.random.Generator`` and works in LINEAR
RGB (the renderer converts to sRGB at the very end, see :func:`linear_to_srgb`).

Shading units: a light of ``intensity`` I and ``color`` c lights a white Lambertian surface
facing it to the linear value ``I * c`` (the 1/pi of the Lambert BRDF is folded into the
light, as real-time renderers do for punctual lights). A point light's ``intensity`` is that
value at 1 m; it falls off with the inverse square of the distance.

Solid textures are 3D: evaluated at surface points in the mesh's own frame (e.g. the
object's canonical frame), so the pattern sticks to the object across views. Value noise
is a hashed integer lattice with quintic interpolation, summed over octaves (fBm).
"""

from __future__ import annotations

import colorsys
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from functools import lru_cache

import numpy as np
from scipy.ndimage import gaussian_filter

TEXTURE_KINDS = ("none", "stripes", "checker", "noise", "marble", "dots", "wood", "label")
BACKGROUND_KINDS = ("gradient", "noise", "checker", "stripes", "tiles", "blobs")
SKIN_NAMES = ("hand", "skin")

# Monk Skin Tone scale MST01..MST10 (sRGB, light to dark).
MONK_SKIN_TONES_SRGB = np.array(
    [
        [246, 237, 228],
        [243, 231, 219],
        [247, 234, 208],
        [234, 218, 186],
        [215, 189, 150],
        [160, 126, 86],
        [130, 92, 67],
        [96, 65, 52],
        [58, 49, 42],
        [41, 36, 32],
    ],
    dtype=np.float64,
) / 255.0

# Linear-RGB specular colours (F0) of common metals.
METAL_F0 = {
    "iron": (0.56, 0.57, 0.58),
    "silver": (0.95, 0.93, 0.88),
    "aluminium": (0.91, 0.92, 0.92),
    "gold": (1.00, 0.71, 0.29),
    "copper": (0.95, 0.64, 0.54),
    "chromium": (0.55, 0.56, 0.55),
    "brass": (0.91, 0.78, 0.42),
}

REC709_LUMA = np.array([0.2126, 0.7152, 0.0722])


# --------------------------------------------------------------------------- colour


def srgb_to_linear(c: np.ndarray) -> np.ndarray:
    """sRGB-encoded values in [0,1] (any shape) to linear RGB (IEC 61966-2-1 curve)."""
    c = np.asarray(c, dtype=np.float64)
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)


def linear_to_srgb(c: np.ndarray) -> np.ndarray:
    """Linear RGB (any shape) to sRGB encoding; input clipped to [0,1] first."""
    c = np.clip(np.asarray(c, dtype=np.float64), 0.0, 1.0)
    return np.where(c <= 0.0031308, 12.92 * c, 1.055 * c ** (1.0 / 2.4) - 0.055)


def luminance(c: np.ndarray) -> np.ndarray:
    """Rec. 709 relative luminance of linear RGB (...,3) -> (...)."""
    return np.asarray(c, dtype=np.float64) @ REC709_LUMA


def _rgb(c, name: str) -> np.ndarray:
    a = np.asarray(c, dtype=np.float64).reshape(-1)
    if a.shape != (3,) or not np.isfinite(a).all() or (a < 0).any():
        raise ValueError(f"{name} must be 3 finite non-negative linear RGB values, got {c!r}")
    return a


def _hsv_linear(h: float, s: float, v: float) -> np.ndarray:
    """A colour picked in sRGB HSV, returned in linear RGB."""
    return srgb_to_linear(np.array(colorsys.hsv_to_rgb(h % 1.0, s, v)))


# --------------------------------------------------------------------------- noise


@lru_cache(maxsize=64)
def _lattice(seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Doubled permutation table (512,) and lattice values (512,) in [0,1] of one seed."""
    rng = np.random.default_rng([int(seed) & 0xFFFFFFFF, 0x7E57])
    perm = rng.permutation(256)
    values = rng.random(256)
    perm2 = np.concatenate([perm, perm]).astype(np.intp)
    perm2.flags.writeable = False
    vals2 = np.concatenate([values, values])
    vals2.flags.writeable = False
    return perm2, vals2


def value_noise(points: np.ndarray, seed: int = 0) -> np.ndarray:
    """Single-octave 3D value noise, period 256 lattice cells.

    Random values on the integer lattice (hashed by a seeded permutation table), blended
    with the quintic fade ``6t^5 - 15t^4 + 10t^3`` (C2 continuous).

    Args:
        points: (N,3) coordinates in lattice units.
        seed: selects the lattice.
    Returns:
        (N,) values in [0,1]; at integer points exactly the lattice value.
    """
    p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    cell = np.floor(p)
    f = p - cell
    u = f * f * f * (f * (f * 6.0 - 15.0) + 10.0)
    i = cell.astype(np.int64) & 255
    perm, vals = _lattice(seed)
    x0, y0, z0 = i[:, 0], i[:, 1], i[:, 2]
    a0, a1 = perm[x0], perm[x0 + 1]
    b00, b01 = perm[a0 + y0], perm[a0 + y0 + 1]
    b10, b11 = perm[a1 + y0], perm[a1 + y0 + 1]
    ux, uy, uz = u[:, 0], u[:, 1], u[:, 2]

    def edge(b):  # lerp along z between the two lattice values above b
        lo = vals[perm[b + z0]]
        return lo + uz * (vals[perm[b + z0 + 1]] - lo)

    c00, c01, c10, c11 = edge(b00), edge(b01), edge(b10), edge(b11)
    c0 = c00 + uy * (c01 - c00)
    c1 = c10 + uy * (c11 - c10)
    return c0 + ux * (c1 - c0)


def _band_limit(feature: float | np.ndarray, footprint: np.ndarray | None):
    """How much of a pattern detail of size ``feature`` survives a pixel of ``footprint`` (same units):
    1 when the detail spans two pixels or more, fading to 0 at one pixel (a detail finer than the
    pixel would only alias into noise); ``None`` without a footprint."""
    if footprint is None:
        return None
    return _smoothstep(1.0, 2.0, feature / np.maximum(footprint, 1e-12))


def fbm(points: np.ndarray, seed: int = 0, octaves: int = 4, lacunarity: float = 2.0, gain: float = 0.5,
        footprint: np.ndarray | None = None) -> np.ndarray:
    """Fractal sum of :func:`value_noise` octaves, normalised back to [0,1].

    Octave ``k`` samples ``points * lacunarity**k`` on lattice ``seed + k`` with weight
    ``gain**k``; the weights are normalised to sum to 1 (so the mean stays 0.5 and the
    contrast drops a little with more octaves).

    Args:
        points: (N,3) coordinates in units of the coarsest feature size.
        footprint: optional (N,) size of the pixel each point is seen through, same units: octaves
            finer than two pixels fade to their mean (0.5), so a distant texture does not alias.
    Returns:
        (N,) values in [0,1].
    """
    if octaves < 1:
        raise ValueError(f"fbm needs octaves >= 1, got {octaves}")
    p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    total = np.zeros(len(p))
    weight, freq, norm = 1.0, 1.0, 0.0
    for k in range(octaves):
        # shift each octave so lattice points do not line up across octaves
        fade = _band_limit(1.0 / freq, footprint)
        if fade is None:
            total += weight * value_noise(p * freq + 17.31 * k, seed + 101 * k)
        elif fade.any():
            total += weight * (0.5 + fade * (value_noise(p * freq + 17.31 * k, seed + 101 * k) - 0.5))
        else:
            total += weight * 0.5
        norm += weight
        weight *= gain
        freq *= lacunarity
    return total / norm


def _smoothstep(e0, e1, x):
    t = np.clip((x - e0) / (e1 - e0), 0.0, 1.0)
    return t * t * (3.0 - 2.0 * t)


# --------------------------------------------------------------------------- materials


@dataclass
class SolidTexture:
    """A procedural 3D texture: a weight field ``w(p)`` in [0,1] mixing two colours.

    The pattern coordinates are ``q = rotation @ p / scale + offset`` for local points
    ``p`` (metres in the mesh's own frame).

    Attributes:
        kind: one of ``TEXTURE_KINDS`` except "none": "stripes" (bands across q_x, ``param``
            = fraction of each period in ``color_b``), "checker" (3D cubes of side ``scale``),
            "noise" (fBm, ``param`` = contrast), "marble" (thin veins of ``color_b`` across q_x
            warped by fBm, ``param`` = turbulence), "dots" (spheres on a cubic lattice,
            ``param`` = radius as a fraction of the cell), "wood" (rings around the q_z axis
            warped by fBm, ``param`` = turbulence).
        color_a, color_b: (3,) linear RGB at weight 0 and 1.
        scale: pattern period / feature size, metres.
        rotation: (3,3) pattern-from-local rotation.
        offset: (3,) pattern-space shift.
        seed: noise lattice seed.
        octaves: fBm octaves.
        param: the kind's parameter (see ``kind``).
    """

    kind: str
    color_a: np.ndarray
    color_b: np.ndarray
    scale: float = 0.02
    rotation: np.ndarray = field(default_factory=lambda: np.eye(3))
    offset: np.ndarray = field(default_factory=lambda: np.zeros(3))
    seed: int = 0
    octaves: int = 4
    param: float = 0.5

    def __post_init__(self):
        if self.kind not in TEXTURE_KINDS or self.kind == "none":
            raise ValueError(f"texture kind must be one of {TEXTURE_KINDS[1:]}, got {self.kind!r}")
        if not (np.isfinite(self.scale) and self.scale > 0):
            raise ValueError(f"texture scale must be > 0 metres, got {self.scale}")
        self.color_a = _rgb(self.color_a, "texture color_a")
        self.color_b = _rgb(self.color_b, "texture color_b")
        self.rotation = np.asarray(self.rotation, dtype=np.float64)
        self.offset = np.asarray(self.offset, dtype=np.float64).reshape(3)
        if self.rotation.shape != (3, 3):
            raise ValueError(f"texture rotation must be (3,3), got {self.rotation.shape}")

    def weight(self, points_local: np.ndarray, footprint: np.ndarray | None = None) -> np.ndarray:
        """(N,) pattern weight in [0,1] at (N,3) local points (metres).

        ``footprint`` (N,), optional: the size (m) of the pixel each point is seen through; pattern
        details finer than two pixels fade to their mean instead of aliasing."""
        p = np.asarray(points_local, dtype=np.float64).reshape(-1, 3)
        k = self.kind
        fp = None if footprint is None else np.asarray(footprint, np.float64).reshape(-1) / self.scale
        if k == "label":
            band = 1.0 - _smoothstep(self.param - 0.001, self.param + 0.001, np.abs(p[:, 1] - self.offset[1]))
            marks = fbm(p / self.scale * np.array([1.0, 2.5, 1.0]), self.seed, 2, footprint=fp)
            return band * (1.0 - 0.85 * _smoothstep(0.58, 0.62, marks))
        q = p @ (self.rotation.T / self.scale) + self.offset
        if k in ("noise", "marble", "wood"):
            n = fbm(q * np.array([1.0, 1.0, 0.15]) if k == "wood" else q, self.seed, self.octaves, footprint=fp)
            if k == "noise":
                return np.clip(0.5 + self.param * (n - 0.5), 0.0, 1.0)
            if k == "marble":
                s = np.abs(np.sin(np.pi * (q[:, 0] + self.param * 4.0 * (n - 0.5))))
                return (1.0 - s) ** 4
            r = np.hypot(q[:, 0], q[:, 1]) + self.param * 2.0 * (n - 0.5)
            ring = r - np.floor(r)
            return _smoothstep(0.55, 0.95, ring) * 0.8 + 0.2 * n
        if k == "stripes":
            tri = np.abs(q[:, 0] - np.floor(q[:, 0]) - 0.5) * 2.0  # 0 mid-period, 1 at its ends
            half = np.clip(self.param, 0.02, 0.98)
            w, mean = _smoothstep(1.0 - half - 0.03, 1.0 - half + 0.03, tri), half
        elif k == "checker":
            w, mean = (np.floor(q).astype(np.int64).sum(1) & 1).astype(np.float64), 0.5
        else:  # dots
            d = np.linalg.norm(q - np.round(q), axis=1)
            r = np.clip(self.param, 0.05, 0.5)
            w, mean = 1.0 - _smoothstep(r - 0.04, r + 0.04, d), min(4.19 * r**3, 1.0)
        keep = _band_limit(0.5, fp)  # a period is two features
        return w if keep is None else mean + keep * (w - mean)

    def evaluate(self, points_local: np.ndarray, footprint: np.ndarray | None = None) -> np.ndarray:
        """(N,3) linear RGB at (N,3) local points (``footprint``: see :meth:`weight`)."""
        w = self.weight(points_local, footprint)[:, None]
        return self.color_a + w * (self.color_b - self.color_a)


@dataclass
class Material:
    """A metal/rough material (the glTF / Disney parameterisation).

    Attributes:
        base_color: (3,) linear RGB albedo (metals: the specular colour).
        roughness: perceptual roughness in [0,1] (GGX alpha = roughness^2).
        metalness: 0 dielectric .. 1 metal; metals have no diffuse term and tint the
            specular by the base colour.
        specular: dielectric reflectance in [0,1]: F0 = 0.08 * specular (0.5 -> 4%).
        texture: optional :class:`SolidTexture` replacing ``base_color`` per point.
        wrap: diffuse wrap-around in [0,1] (skin: light bleeding past the terminator, a cheap
            stand-in for subsurface scattering): the diffuse term is ``max(0, (n.l + wrap) / (1 + wrap))``.
    """

    base_color: np.ndarray
    roughness: float = 0.5
    metalness: float = 0.0
    specular: float = 0.5
    texture: SolidTexture | None = None
    wrap: float = 0.0

    def __post_init__(self):
        self.base_color = _rgb(self.base_color, "material base_color")
        for name in ("roughness", "metalness", "specular", "wrap"):
            v = getattr(self, name)
            if not (np.isfinite(v) and 0.0 <= v <= 1.0):
                raise ValueError(f"material {name} must be in [0,1], got {v}")

    def albedo(self, points_local: np.ndarray, footprint: np.ndarray | None = None) -> np.ndarray:
        """(N,3) linear base colour at (N,3) local points (metres); ``footprint`` (N,) the pixel size
        there (m), which band-limits a texture (:meth:`SolidTexture.weight`)."""
        n = len(np.asarray(points_local).reshape(-1, 3))
        if self.texture is None:
            return np.broadcast_to(self.base_color, (n, 3)).copy()
        return self.texture.evaluate(points_local, footprint)


def random_rotation(rng: np.random.Generator) -> np.ndarray:
    """A uniformly random (3,3) rotation matrix."""
    q = rng.normal(size=4)
    w, x, y, z = q / np.linalg.norm(q)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def _random_colour(rng: np.random.Generator, sat=(0.3, 0.95), val=(0.25, 0.95)) -> np.ndarray:
    return _hsv_linear(rng.random(), rng.uniform(*sat), rng.uniform(*val))


def _contrast_colour(rng: np.random.Generator, c: np.ndarray) -> np.ndarray:
    """A second texture colour: a shifted hue, or a darker / lighter shade of ``c``."""
    if rng.random() < 0.5:
        return _random_colour(rng)
    factor = rng.choice([rng.uniform(0.1, 0.45), rng.uniform(1.6, 3.0)])
    return np.clip(c * factor, 0.0, 1.0)


def sample_texture(rng: np.random.Generator, color_a: np.ndarray, kind: str | None = None) -> SolidTexture:
    """A random solid texture over ``color_a`` (kind random unless given)."""
    kind = kind or str(rng.choice(["stripes", "checker", "noise", "marble", "dots", "wood"]))
    color_b = _contrast_colour(rng, color_a)
    scale = float(np.exp(rng.uniform(np.log(0.006), np.log(0.05))))
    param = {
        "stripes": rng.uniform(0.2, 0.6),
        "checker": 0.5,
        "noise": rng.uniform(1.5, 3.0),
        "marble": rng.uniform(0.5, 2.0),
        "dots": rng.uniform(0.15, 0.35),
        "wood": rng.uniform(0.3, 1.2),
    }[kind]
    if kind == "wood":
        color_a = _hsv_linear(rng.uniform(0.05, 0.11), rng.uniform(0.4, 0.7), rng.uniform(0.45, 0.8))
        color_b = color_a * rng.uniform(0.3, 0.6)
    if kind == "marble":
        color_a = _hsv_linear(rng.random(), rng.uniform(0.0, 0.15), rng.uniform(0.75, 0.95))
        color_b = _hsv_linear(rng.random(), rng.uniform(0.0, 0.4), rng.uniform(0.1, 0.5))
    return SolidTexture(
        kind=kind,
        color_a=color_a,
        color_b=color_b,
        scale=scale,
        rotation=random_rotation(rng),
        offset=rng.uniform(-50, 50, size=3),
        seed=int(rng.integers(1 << 30)),
        octaves=int(rng.integers(3, 6)),
        param=float(param),
    )


def sample_object_material(rng: np.random.Generator) -> Material:
    """A random object material: plastic, glossy ceramic, metal, matte paint or textured."""
    family = rng.choice(["plastic", "ceramic", "metal", "paint", "textured"], p=[0.25, 0.15, 0.15, 0.15, 0.3])
    if family == "plastic":
        return Material(_random_colour(rng), rng.uniform(0.25, 0.6), 0.0, rng.uniform(0.4, 0.6))
    if family == "ceramic":
        c = _random_colour(rng, sat=(0.0, 0.5), val=(0.6, 0.95))
        return Material(c, rng.uniform(0.06, 0.25), 0.0, rng.uniform(0.5, 0.7))
    if family == "metal":
        f0 = np.array(list(METAL_F0.values())[rng.integers(len(METAL_F0))])
        f0 = np.clip(f0 * rng.uniform(0.85, 1.0), 0.0, 1.0)
        return Material(f0, rng.uniform(0.12, 0.5), rng.uniform(0.9, 1.0), 0.5)
    if family == "paint":
        return Material(_random_colour(rng, sat=(0.1, 0.9)), rng.uniform(0.6, 0.95), 0.0, rng.uniform(0.2, 0.45))
    base = _random_colour(rng)
    tex = sample_texture(rng, base)
    return Material(tex.color_a, rng.uniform(0.2, 0.8), 0.0, rng.uniform(0.3, 0.6), tex)


def skin_tone(u: float) -> np.ndarray:
    """Linear-RGB skin albedo at ``u`` in [0,1] along the Monk scale (0 lightest, 1 darkest).

    Interpolated linearly (in linear RGB) between adjacent Monk swatches.
    """
    if not 0.0 <= u <= 1.0:
        raise ValueError(f"skin tone position must be in [0,1], got {u}")
    lin = srgb_to_linear(MONK_SKIN_TONES_SRGB)
    x = u * (len(lin) - 1)
    i = min(int(np.floor(x)), len(lin) - 2)
    t = x - i
    return (1 - t) * lin[i] + t * lin[i + 1]


def sample_skin_material(rng: np.random.Generator) -> Material:
    """A random skin: a Monk-scale tone (light to dark), a little redness, faint fBm mottling."""
    tone = skin_tone(float(rng.random()))
    # the swatches are pale as albedos: more saturated (in sRGB HSV), a little darker and redder
    h, s, v = colorsys.rgb_to_hsv(*linear_to_srgb(tone))
    tone = _hsv_linear(h + rng.uniform(-0.015, 0.01), min(1.0, s * rng.uniform(1.3, 1.7) + 0.05), v)
    tone = tone * rng.uniform(0.72, 0.92) * np.array([1.0, rng.uniform(0.9, 0.98), rng.uniform(0.85, 0.97)])
    tex = SolidTexture(
        kind="noise",
        color_a=tone * rng.uniform(0.85, 0.93),
        color_b=np.clip(tone * np.array([1.08, 1.02, 1.0]), 0.0, 1.0),
        scale=rng.uniform(0.004, 0.012),
        rotation=random_rotation(rng),
        offset=rng.uniform(-50, 50, size=3),
        seed=int(rng.integers(1 << 30)),
        octaves=2,
        param=rng.uniform(1.0, 2.0),
    )
    return Material(tone, rng.uniform(0.45, 0.7), 0.0, rng.uniform(0.3, 0.5), tex)


# --------------------------------------------------------------------------- lights


@dataclass
class Light:
    """A punctual light, camera frame.

    Attributes:
        kind: "directional" or "point".
        color: (3,) linear RGB tint (luminance about 1).
        intensity: linear value a white Lambertian surface facing the light gets (point
            lights: at 1 m; inverse-square fall-off).
        direction: (3,) unit vector from the scene TOWARDS the light (directional).
        position: (3,) light position, metres (point).
        casts_shadows: the renderer traces shadow rays towards it (fill lights, which stand
            for large soft sources, do not).
        radius: the source's size, for soft shadows: angular radius (rad) of a directional
            light, radius (m) of a point light; each shadow ray aims at a random point of it
            (0: a hard shadow).
    """

    kind: str
    color: np.ndarray
    intensity: float
    direction: np.ndarray = field(default_factory=lambda: np.array([0.0, 0.0, -1.0]))
    position: np.ndarray = field(default_factory=lambda: np.zeros(3))
    casts_shadows: bool = True
    radius: float = 0.0

    def __post_init__(self):
        if self.kind not in ("directional", "point"):
            raise ValueError(f"light kind must be 'directional' or 'point', got {self.kind!r}")
        self.color = _rgb(self.color, "light color")
        if not (np.isfinite(self.intensity) and self.intensity >= 0):
            raise ValueError(f"light intensity must be >= 0, got {self.intensity}")
        d = np.asarray(self.direction, dtype=np.float64).reshape(3)
        norm = np.linalg.norm(d)
        if self.kind == "directional" and not norm > 0:
            raise ValueError("directional light needs a non-zero direction")
        self.direction = d / norm if norm > 0 else d
        self.position = np.asarray(self.position, dtype=np.float64).reshape(3)

    def incident(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Light arriving at (N,3) camera-frame points.

        Returns:
            l (N,3) unit directions towards the light, radiance (N,3) ``intensity * color``
            (with fall-off), distance (N,) to the light (``inf`` for directional).
        """
        points = np.asarray(points)
        dt = points.dtype if points.dtype in (np.float32, np.float64) else np.float64
        n = len(points)
        radiance = (self.intensity * self.color).astype(dt)
        if self.kind == "directional":
            l = np.broadcast_to(self.direction.astype(dt), (n, 3))
            return l, np.broadcast_to(radiance, (n, 3)), np.full(n, np.inf, dtype=dt)
        d = self.position.astype(dt) - points
        dist = np.maximum(np.sqrt((d * d).sum(1)), 1e-9)
        return d / dist[:, None], radiance / (dist * dist)[:, None], dist


def _light_colour(rng: np.random.Generator) -> np.ndarray:
    """White with a random warm-cool temperature, luminance 1."""
    warm, cool = np.array([1.0, 0.78, 0.55]), np.array([0.75, 0.88, 1.0])
    t = rng.beta(2, 2)
    c = (1 - t) * warm + t * cool
    c = c + rng.normal(0, 0.02, 3)
    c = np.clip(c, 0.05, None)
    return c / luminance(c)


def _direction(theta: float, phi: float) -> np.ndarray:
    """Unit vector at polar angle ``theta`` from the camera-facing axis (-z), azimuth ``phi``."""
    return np.array([np.sin(theta) * np.cos(phi), np.sin(theta) * np.sin(phi), -np.cos(theta)])


def sample_lights(
    rng: np.random.Generator, centre: Sequence[float] = (0.0, 0.0, 0.6)
) -> tuple[list[Light], np.ndarray]:
    """1-3 lights (key, then fill and / or rim) and an ambient colour.

    The key comes from the camera's hemisphere, 15-65 degrees off the view axis, mostly
    from above (image up is -y); a fill from roughly the opposite side, weaker; a rim
    from behind the scene. The fill casts no shadows. About a third are point lights placed 0.3-1.5 m from
    ``centre`` (camera frame, metres) with the intensity they would have there.

    Returns:
        (lights, ambient (3,) linear RGB).
    """
    centre = np.asarray(centre, dtype=np.float64)
    key_phi = -np.pi / 2 + rng.uniform(-1.6, 1.6)
    key_i = rng.uniform(1.0, 2.2)
    specs = [(_direction(rng.uniform(0.26, 1.13), key_phi), key_i, True)]
    n = int(rng.choice([1, 2, 3], p=[0.3, 0.4, 0.3]))
    extra = []
    if n >= 2:
        extra.append("fill" if rng.random() < 0.6 else "rim")
    if n == 3:
        extra.append("rim" if extra[0] == "fill" else "fill")
    for role in extra:
        if role == "fill":
            d = _direction(rng.uniform(0.35, 1.4), key_phi + np.pi + rng.uniform(-0.8, 0.8))
            specs.append((d, key_i * rng.uniform(0.15, 0.5), False))
        else:
            d = _direction(rng.uniform(1.8, 2.6), rng.uniform(0, 2 * np.pi))
            specs.append((d, key_i * rng.uniform(0.4, 1.0), True))
    lights = []
    for d, inten, shadows in specs:
        colour = _light_colour(rng)
        if rng.random() < 0.33:
            dist = rng.uniform(0.3, 1.5)
            lights.append(Light("point", colour, inten * dist**2, position=centre + dist * d, casts_shadows=shadows))
        else:
            lights.append(Light("directional", colour, inten, direction=d, casts_shadows=shadows))
    ambient = _light_colour(rng) * rng.uniform(0.06, 0.3)
    return lights, ambient


# --------------------------------------------------------------------------- backgrounds


def _pixel_grid(height: int, width: int) -> tuple[np.ndarray, np.ndarray]:
    """Pixel-centre coordinates (u, v), each (H,W), normalised by the longer side."""
    s = float(max(height, width))
    v, u = np.meshgrid((np.arange(height) + 0.5) / s, (np.arange(width) + 0.5) / s, indexing="ij")
    return u, v


def _plane_coords(rng: np.random.Generator, height: int, width: int) -> tuple[np.ndarray, np.ndarray]:
    """2D coordinates on a randomly tilted, rotated plane seen in perspective, (H,W) each."""
    u, v = _pixel_grid(height, width)
    f = rng.uniform(0.7, 1.6)
    cu, cv = width / max(height, width) / 2, height / max(height, width) / 2
    rays = np.stack([(u - cu) / f, (v - cv) / f, np.ones_like(u)], axis=-1)
    tilt, az = rng.uniform(0, 0.6), rng.uniform(0, 2 * np.pi)
    n = np.array([np.sin(tilt) * np.cos(az), np.sin(tilt) * np.sin(az), -np.cos(tilt)])
    t = -1.0 / (rays @ n)  # plane n.x = -1 (in front), n.d < 0 for every ray: |ray_xy| < 1.02, sin(0.6) < 0.57 < cos(0.6)
    x = rays * t[..., None]
    e1 = np.cross(n, [0.0, 1.0, 0.0]) if abs(n[1]) < 0.9 else np.cross(n, [1.0, 0.0, 0.0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(n, e1)
    rot = rng.uniform(0, 2 * np.pi)
    a, b = np.cos(rot) * e1 + np.sin(rot) * e2, -np.sin(rot) * e1 + np.cos(rot) * e2
    return x @ a, x @ b


def _palette(rng: np.random.Generator, k: int) -> np.ndarray:
    return np.stack([_random_colour(rng, sat=(0.0, 0.9), val=(0.1, 0.95)) for _ in range(k)])


def sample_background(
    rng: np.random.Generator, height: int, width: int, kind: str | None = None
) -> np.ndarray:
    """A procedural background (H,W,3), linear RGB in [0,1].

    Kinds (``BACKGROUND_KINDS``, random unless given): "gradient" (two or three colours
    along a random direction), "noise" (fractal value noise through a colour ramp),
    "checker" / "stripes" / "tiles" (patterns on a randomly tilted plane in perspective),
    "blobs" (random ellipses and rectangles over a base colour). Most get a faint
    low-frequency shading variation on top.
    """
    if height < 1 or width < 1:
        raise ValueError(f"background size must be positive, got {height}x{width}")
    kind = kind or str(rng.choice(BACKGROUND_KINDS))
    if kind not in BACKGROUND_KINDS:
        raise ValueError(f"background kind must be one of {BACKGROUND_KINDS}, got {kind!r}")
    u, v = _pixel_grid(height, width)
    if kind == "gradient":
        cols = _palette(rng, int(rng.integers(2, 4)))
        ang = rng.uniform(0, 2 * np.pi)
        s = u * np.cos(ang) + v * np.sin(ang)
        s = (s - s.min()) / max(s.max() - s.min(), 1e-9)
        x = s * (len(cols) - 1)
        i = np.minimum(np.floor(x).astype(int), len(cols) - 2)
        t = (x - i)[..., None]
        img = (1 - t) * cols[i] + t * cols[i + 1]
    elif kind == "noise":
        cols = _palette(rng, 3)
        pts = np.stack([u, v, np.full_like(u, rng.uniform(0, 100))], -1).reshape(-1, 3)
        freq = rng.uniform(2.0, 12.0)
        n = fbm(pts * freq + rng.uniform(0, 100, 3), int(rng.integers(1 << 30)), int(rng.integers(3, 6)))
        n = np.clip(0.5 + rng.uniform(1.5, 2.5) * (n - 0.5), 0, 1).reshape(height, width, 1)
        mid = np.clip(n * 2, 0, 1)
        hi = np.clip(n * 2 - 1, 0, 1)
        img = cols[0] + mid * (cols[1] - cols[0]) + hi * (cols[2] - cols[1])
    elif kind in ("checker", "stripes", "tiles"):
        a, b = _plane_coords(rng, height, width)
        period = rng.uniform(0.04, 0.25)
        a, b = a / period, b / period
        c1, c2 = _palette(rng, 2)
        if kind == "checker":
            w = ((np.floor(a).astype(np.int64) + np.floor(b).astype(np.int64)) & 1).astype(float)[..., None]
            img = c1 + w * (c2 - c1)
        elif kind == "stripes":
            w = (a - np.floor(a) < rng.uniform(0.2, 0.7)).astype(float)[..., None]
            img = c1 + w * (c2 - c1)
        else:
            ia, ib = np.floor(a).astype(np.int64), np.floor(b).astype(np.int64)
            jitter = value_noise(np.stack([ia, ib, np.zeros_like(ia)], -1).reshape(-1, 3).astype(float),
                                 int(rng.integers(1 << 30))).reshape(height, width, 1)
            tile = c1 * (0.6 + 0.8 * jitter)
            grout = rng.uniform(0.03, 0.1)
            edge = (np.minimum(a - ia, b - ib) < grout)[..., None]
            img = np.where(edge, c2, tile)
    else:  # blobs
        cols = _palette(rng, 8)
        img = np.broadcast_to(cols[0], (height, width, 3)).copy()
        aspect_w = width / max(height, width)
        aspect_h = height / max(height, width)
        for _ in range(int(rng.integers(8, 40))):
            cu, cv = rng.uniform(0, aspect_w), rng.uniform(0, aspect_h)
            ra, rb = rng.uniform(0.02, 0.3), rng.uniform(0.02, 0.3)
            ang = rng.uniform(0, np.pi)
            du, dv = u - cu, v - cv
            x = (du * np.cos(ang) + dv * np.sin(ang)) / ra
            y = (-du * np.sin(ang) + dv * np.cos(ang)) / rb
            inside = (x * x + y * y <= 1.0) if rng.random() < 0.6 else (np.maximum(abs(x), abs(y)) <= 1.0)
            img[inside] = cols[rng.integers(len(cols))]
    if rng.random() < 0.7:  # faint low-frequency illumination variation
        pts = np.stack([u, v, np.zeros_like(u)], -1).reshape(-1, 3) * rng.uniform(1.0, 3.0)
        shade = fbm(pts, int(rng.integers(1 << 30)), 2).reshape(height, width, 1)
        img = img * (1.0 + rng.uniform(0.2, 0.6) * (shade - 0.5))
    return np.clip(img, 0.0, 1.0)


# --------------------------------------------------------------------------- the look


@dataclass
class Look:
    """Everything but the geometry of one synthetic image.

    Attributes:
        materials: one :class:`Material` per mesh, in the renderer's mesh order.
        lights: the :class:`Light` list.
        ambient: (3,) linear RGB uniform ambient light.
        background: (H,W,3) linear RGB in [0,1] at the output resolution.
        blur_sigma: Gaussian blur of the linear image, output pixels (0: none).
        noise_sigma: std of Gaussian pixel noise added to the sRGB image (0: none).
        noise_seed: seed of that noise (and of the soft shadows' and ambient occlusion's rays).
        ambient_occlusion: strength in [0,1] of ambient occlusion (the ambient term darkened where
            nearby surfaces hide the sky: creases, contacts; 0: none).
        camera: the photo style's camera effects (:class:`chord.render.camera_fx.CameraEffects`),
            applied instead of ``blur_sigma`` / ``noise_sigma``; ``None`` for the classic look.
        sky_up, sky_gradient: a hemispherical ambient: the diffuse ambient is scaled by
            ``1 + sky_gradient * (n . sky_up)`` (``sky_up``: (3,) unit world up, camera frame),
            brighter on surfaces facing the ceiling than the floor (``None`` / 0: uniform).
    """

    materials: list[Material]
    lights: list[Light]
    ambient: np.ndarray
    background: np.ndarray
    blur_sigma: float = 0.0
    noise_sigma: float = 0.0
    noise_seed: int = 0
    ambient_occlusion: float = 0.0
    camera: object = None
    sky_up: np.ndarray | None = None
    sky_gradient: float = 0.0

    def __post_init__(self):
        self.ambient = _rgb(self.ambient, "look ambient")
        self.background = np.asarray(self.background, dtype=np.float64)
        if self.background.ndim != 3 or self.background.shape[2] != 3:
            raise ValueError(f"look background must be (H,W,3), got {self.background.shape}")
        if self.blur_sigma < 0 or self.noise_sigma < 0:
            raise ValueError(f"blur_sigma and noise_sigma must be >= 0, got {self.blur_sigma}, {self.noise_sigma}")

    def to_dict(self) -> dict:
        """A JSON-ready description (materials, lights, ambient, blur, noise; not the background image)."""
        def plain(x):
            if isinstance(x, np.ndarray):
                return np.round(x, 5).tolist()
            if isinstance(x, np.generic):
                return x.item()
            if isinstance(x, dict):
                return {k: plain(v) for k, v in x.items()}
            if isinstance(x, (list, tuple)):
                return [plain(v) for v in x]
            return x

        def lean(d: dict) -> dict:  # fields added with the photo style: left out at their defaults, so
            return {k: v for k, v in d.items() if not (k in ("wrap", "radius") and v == 0)}  # classic looks keep their bytes

        out = {
            "materials": [lean(asdict(m)) for m in self.materials],
            "lights": [lean(asdict(light)) for light in self.lights],
            "ambient": self.ambient,
            "blur_sigma": self.blur_sigma,
            "noise_sigma": self.noise_sigma,
        }
        if self.ambient_occlusion:
            out["ambient_occlusion"] = self.ambient_occlusion
        if self.camera is not None:
            out["camera"] = asdict(self.camera)
        if self.sky_gradient:
            out["sky_up"], out["sky_gradient"] = self.sky_up, self.sky_gradient
        return plain(out)


def sample_look(
    rng: np.random.Generator,
    height: int,
    width: int,
    mesh_names: Sequence[str] = ("hand", "object"),
    centre: Sequence[float] = (0.0, 0.0, 0.6),
) -> Look:
    """A random look for meshes named ``mesh_names`` (in render order).

    Names in ``SKIN_NAMES`` ("hand", "skin") get a skin material, others an object
    material. Lights from :func:`sample_lights` around ``centre`` (camera frame, metres);
    the ambient is tinted a little towards the background's mean colour; blur in 30% and
    pixel noise in 50% of looks.
    """
    materials = [sample_skin_material(rng) if n in SKIN_NAMES else sample_object_material(rng) for n in mesh_names]
    background = sample_background(rng, height, width)
    lights, ambient = sample_lights(rng, centre)
    mean_bg = background.reshape(-1, 3).mean(0)
    tint = mean_bg / max(luminance(mean_bg), 1e-3)
    ambient = ambient * (0.7 + 0.3 * np.clip(tint, 0.2, 3.0))
    blur = float(rng.uniform(0.3, 1.2)) if rng.random() < 0.3 else 0.0
    noise = float(rng.uniform(0.003, 0.02)) if rng.random() < 0.5 else 0.0
    return Look(materials, lights, ambient, background, blur, noise, int(rng.integers(1 << 31)))


# --------------------------------------------------------------------------- the photo style


def sample_photo_object_material(rng: np.random.Generator) -> Material:
    """An object material of the photo style: the classic families plus printed labels, glass-like,
    cardboard and wood, in proportions closer to everyday objects."""
    family = rng.choice(["classic", "label", "glass", "cardboard", "wood"], p=[0.55, 0.2, 0.08, 0.09, 0.08])
    if family == "classic":
        return sample_object_material(rng)
    if family == "label":
        base = sample_object_material(rng)
        band = _random_colour(rng, sat=(0.0, 0.9), val=(0.4, 0.97))
        tex = SolidTexture("label", base.base_color, band, scale=float(rng.uniform(0.002, 0.006)),
                           offset=np.array([0.0, rng.uniform(-0.04, 0.04), 0.0]), seed=int(rng.integers(1 << 30)),
                           param=float(rng.uniform(0.015, 0.05)))
        return Material(base.base_color, min(base.roughness + 0.1, 1.0), base.metalness, base.specular, tex)
    if family == "glass":  # tinted, glossy, dark: beer / medicine bottles
        tint = _hsv_linear(rng.choice([0.08, 0.3, 0.55, rng.random()]), rng.uniform(0.3, 0.9), rng.uniform(0.05, 0.3))
        return Material(tint, rng.uniform(0.02, 0.08), 0.0, 1.0)
    if family == "cardboard":
        kraft = _hsv_linear(rng.uniform(0.07, 0.1), rng.uniform(0.35, 0.55), rng.uniform(0.55, 0.8))
        tex = SolidTexture("noise", kraft * 0.85, kraft * 1.1, scale=float(rng.uniform(0.002, 0.008)),
                           rotation=random_rotation(rng), seed=int(rng.integers(1 << 30)), octaves=3, param=1.5)
        return Material(kraft, rng.uniform(0.75, 0.95), 0.0, 0.2, tex)
    base = _random_colour(rng)
    return Material(base, rng.uniform(0.35, 0.7), 0.0, 0.4, sample_texture(rng, base, "wood"))


PHOTO_SKIN_HSV = np.array([  # sRGB hue, saturation, value of skin as photographed, light to dark (Monk 1, 4, 7, 10)
    [0.060, 0.24, 0.93],
    [0.065, 0.36, 0.82],
    [0.060, 0.48, 0.55],
    [0.050, 0.45, 0.33],
])


def sample_photo_skin_material(rng: np.random.Generator) -> Material:
    """Skin of the photo style: a tone along the Monk scale, with the chroma skin has in photographs
    (:data:`PHOTO_SKIN_HSV`: the Monk swatches themselves are near-white or grey at the light end,
    which renders as plaster), faint fine mottling, and wrap-around diffuse (a soft terminator where
    light grazes, a stand-in for subsurface scattering)."""
    u = float(rng.random()) * (len(PHOTO_SKIN_HSV) - 1)
    i = min(int(u), len(PHOTO_SKIN_HSV) - 2)
    h, s, v = (1 - (u - i)) * PHOTO_SKIN_HSV[i] + (u - i) * PHOTO_SKIN_HSV[i + 1]
    tone = _hsv_linear(h + rng.uniform(-0.015, 0.015), np.clip(s * rng.uniform(0.85, 1.15), 0, 1),
                       np.clip(v * rng.uniform(0.92, 1.05), 0, 1))
    tex = SolidTexture("noise", tone * rng.uniform(0.9, 0.96), np.clip(tone * np.array([1.06, 1.01, 1.0]), 0.0, 1.0),
                       scale=float(rng.uniform(0.003, 0.008)), rotation=random_rotation(rng),
                       offset=rng.uniform(-50, 50, size=3), seed=int(rng.integers(1 << 30)), octaves=3,
                       param=float(rng.uniform(0.3, 0.8)))
    return Material(tone, float(rng.uniform(0.45, 0.65)), 0.0, float(rng.uniform(0.25, 0.45)), tex, wrap=float(rng.uniform(0.2, 0.45)))


def sample_surface_material(rng: np.random.Generator, kind: str) -> Material:
    """A large surface's material: ``kind`` "table" (wood, laminate, stone, tablecloth, painted) or "wall"
    (paint, wallpaper, tiles, wood panelling), evaluated in the plane's frame (its x, z span the plane)."""
    if kind == "table":
        family = rng.choice(["wood", "laminate", "stone", "cloth", "paint"], p=[0.35, 0.2, 0.15, 0.15, 0.15])
    elif kind == "wall":
        family = rng.choice(["paint", "wallpaper", "tiles", "wood"], p=[0.55, 0.2, 0.15, 0.1])
    else:
        raise ValueError(f"surface kind must be 'table' or 'wall', got {kind!r}")
    seed = int(rng.integers(1 << 30))
    if family == "wood":
        a = _hsv_linear(rng.uniform(0.04, 0.11), rng.uniform(0.3, 0.75), rng.uniform(0.3, 0.85))
        tex = SolidTexture("wood", a, a * rng.uniform(0.4, 0.75), scale=float(rng.uniform(0.02, 0.08)),
                           rotation=random_rotation(rng) if rng.random() < 0.3 else np.eye(3)[[1, 2, 0]],
                           offset=rng.uniform(-50, 50, 3), seed=seed, octaves=4, param=float(rng.uniform(0.3, 1.0)))
        return Material(a, rng.uniform(0.3, 0.7), 0.0, 0.4, tex)
    if family in ("laminate", "paint"):
        c = _random_colour(rng, sat=(0.0, 0.5), val=(0.3, 0.95))
        tex = SolidTexture("noise", c * 0.92, np.clip(c * 1.06, 0, 1), scale=float(rng.uniform(0.05, 0.4)),
                           seed=seed, octaves=4, param=1.0)
        return Material(c, rng.uniform(0.4, 0.9), 0.0, rng.uniform(0.2, 0.5), tex)
    if family == "stone":
        tex = sample_texture(rng, np.zeros(3), "marble")
        tex.scale = float(rng.uniform(0.05, 0.2))
        return Material(tex.color_a, rng.uniform(0.15, 0.5), 0.0, 0.5, tex)
    if family == "cloth":
        c1 = _random_colour(rng, sat=(0.1, 0.8), val=(0.3, 0.9))
        kind2 = str(rng.choice(["checker", "stripes", "dots"]))
        tex = sample_texture(rng, c1, kind2)
        tex.scale = float(rng.uniform(0.015, 0.06))
        return Material(c1, rng.uniform(0.8, 1.0), 0.0, 0.2, tex)
    if family == "wallpaper":
        c1 = _random_colour(rng, sat=(0.0, 0.5), val=(0.4, 0.95))
        tex = sample_texture(rng, c1, str(rng.choice(["stripes", "dots", "noise"])))
        tex.scale = float(rng.uniform(0.02, 0.1))
        tex.color_b = np.clip(c1 * rng.uniform(0.6, 1.4), 0, 1)
        return Material(c1, rng.uniform(0.6, 0.95), 0.0, 0.3, tex)
    if family == "tiles":
        c1 = _random_colour(rng, sat=(0.0, 0.4), val=(0.5, 0.95))
        tex = SolidTexture("checker", c1, np.clip(c1 * rng.uniform(0.85, 1.0), 0, 1), scale=float(rng.uniform(0.08, 0.3)),
                           seed=seed)
        return Material(c1, rng.uniform(0.1, 0.4), 0.0, 0.6, tex)
    a = _hsv_linear(rng.uniform(0.05, 0.1), rng.uniform(0.3, 0.6), rng.uniform(0.4, 0.8))
    tex = SolidTexture("wood", a, a * 0.6, scale=float(rng.uniform(0.03, 0.08)), rotation=np.eye(3)[[1, 2, 0]],
                       seed=seed, param=0.6)
    return Material(a, 0.6, 0.0, 0.35, tex)


def sample_photo_lights(
    rng: np.random.Generator, up: np.ndarray, centre: Sequence[float]
) -> tuple[list[Light], np.ndarray]:
    """Lights of the photo style: a key light from above (world ``up``, camera frame), large enough for
    soft shadows (1.5-6 degrees of angular radius, or a 2-8 cm bulb 0.5-2 m away), an optional
    window-like second light from a side, and a brighter sky-like ambient (shaded by ambient
    occlusion in the renderer)."""
    up = np.asarray(up, np.float64) / np.linalg.norm(up)
    centre = np.asarray(centre, dtype=np.float64)

    def from_above(max_tilt: float) -> np.ndarray:
        d = _tilted_unit(rng, up, max_tilt)
        if d[2] > 0.3:  # from behind the scene: mirror towards the camera's side
            d[2] = -d[2]
        return d / np.linalg.norm(d)

    lights = []
    key = rng.uniform(1.2, 2.6)
    d = from_above(np.radians(65))
    if rng.random() < 0.4:
        dist = rng.uniform(0.5, 2.0)
        lights.append(Light("point", _light_colour(rng), key * dist**2, position=centre + dist * d,
                            radius=float(rng.uniform(0.02, 0.08))))
    else:
        lights.append(Light("directional", _light_colour(rng), key, direction=d, radius=float(np.radians(rng.uniform(1.5, 6)))))
    if rng.random() < 0.6:
        side = _tilted_unit(rng, np.cross(up, rng.normal(size=3)), np.radians(40))
        if side[2] > 0:
            side[2] = -side[2]
        lights.append(Light("directional", _light_colour(rng), key * rng.uniform(0.2, 0.6),
                            direction=side / np.linalg.norm(side), radius=float(np.radians(rng.uniform(8, 20)))))
    ambient = _light_colour(rng) * rng.uniform(0.15, 0.45)
    return lights, ambient


def _tilted_unit(rng: np.random.Generator, axis: np.ndarray, max_angle: float) -> np.ndarray:
    """A unit vector within ``max_angle`` (rad) of ``axis`` (uniform in angle and azimuth)."""
    axis = np.asarray(axis, np.float64) / np.linalg.norm(axis)
    perp = np.cross(axis, rng.normal(size=3))
    perp /= max(np.linalg.norm(perp), 1e-12)
    ang = rng.uniform(0.0, max_angle)
    return np.cos(ang) * axis + np.sin(ang) * perp


# --------------------------------------------------------------------------- post-processing


def post_process(
    linear: np.ndarray, blur_sigma: float = 0.0, noise_sigma: float = 0.0, noise_seed: int = 0
) -> np.ndarray:
    """Camera-ish post-processing of a linear image (H,W,3) into sRGB.

    Order: Gaussian blur of the linear image (``blur_sigma`` pixels; optics blur light, so
    in linear), sRGB encoding (linear values clipped to [0,1]), Gaussian pixel noise of
    std ``noise_sigma`` in sRGB units (seeded), clipping to [0,1].

    Returns:
        (H,W,3) float32 sRGB in [0,1].
    """
    img = np.asarray(linear, dtype=np.float64)
    if img.ndim != 3 or img.shape[2] != 3:
        raise ValueError(f"post_process needs an (H,W,3) image, got {img.shape}")
    if blur_sigma > 0:
        img = gaussian_filter(img, sigma=(blur_sigma, blur_sigma, 0.0), mode="nearest", truncate=3.0)
    out = linear_to_srgb(img)
    if noise_sigma > 0:
        out = out + np.random.default_rng(int(noise_seed)).normal(0.0, noise_sigma, out.shape)
    return np.clip(out, 0.0, 1.0).astype(np.float32)
