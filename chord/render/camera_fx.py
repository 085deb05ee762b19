"""What a real camera does to the light it gets: the photo style's post-processing.

:func:`apply_camera` turns a linear render (plus its per-pixel depth) into the sRGB image a
phone or webcam would have recorded, in this order:

1. auto exposure: the image's log-average luminance is brought to middle grey (0.18) and
   shifted by ``exposure`` stops; white balance: per-channel ``wb_gains`` (a mis-set white point);
2. depth of field: a thin-lens blur whose Gaussian sigma in pixels is ``aperture * |1/z - 1/focus|``
   (z in metres; pixels with no surface count as infinitely far), blended from a stack of blurs,
   so the hand in focus stays sharp and the room behind it does not;
3. camera shake (a line kernel of ``motion_px`` pixels at ``motion_angle``) and lens softness
   (a Gaussian of ``blur_sigma``);
4. the sensor's resolution: the crop was seen by ``1 / resolution`` as many pixels per side (a hand
   cropped out of a webcam or video frame is upsampled to the stored size): the image is averaged
   down to that size here, and, after the steps below, resized back up (bilinear);
   vignetting (``1 - vignette * r^2``, r = 1 at the image's corners);
5. sensor noise: Poisson-like shot noise (variance ``shot_noise * x``) plus read noise
   (variance ``read_noise``), in linear values;
6. a tone curve with a soft shoulder (extended Reinhard, white point ``white``), sRGB encoding;
7. JPEG compression at ``jpeg_quality`` (0: none), decoded back.

Everything is seeded (``seed``); the geometry maps are never touched, so they stay aligned.
"""

from __future__ import annotations

import io
from dataclasses import dataclass

import numpy as np
from scipy.ndimage import convolve, gaussian_filter

from chord.render.appearance import linear_to_srgb, luminance

DOF_LEVELS = (0.0, 0.8, 1.6, 3.2, 6.4)
"""The Gaussian sigmas (pixels) of the depth-of-field blur stack; larger blurs are clipped to the last."""


@dataclass
class CameraEffects:
    """The photo style's camera (see the module docstring for each step)."""

    exposure: float = 0.0
    wb_gains: tuple[float, float, float] = (1.0, 1.0, 1.0)
    focus: float = 0.5
    aperture: float = 0.0
    motion_px: float = 0.0
    motion_angle: float = 0.0
    blur_sigma: float = 0.0
    vignette: float = 0.0
    shot_noise: float = 0.0
    read_noise: float = 0.0
    white: float = 3.0
    jpeg_quality: int = 0
    resolution: float = 1.0
    seed: int = 0

    def __post_init__(self):
        if not (self.focus > 0 and self.aperture >= 0 and self.motion_px >= 0 and self.blur_sigma >= 0
                and 0 <= self.vignette < 1 and self.shot_noise >= 0 and self.read_noise >= 0 and self.white > 0):
            raise ValueError(f"camera effects out of range: {self}")
        if not 1.0 <= self.resolution <= 8.0:
            raise ValueError(f"resolution must be in [1, 8] (output pixels per sensor pixel), got {self.resolution}")
        if not 0 <= int(self.jpeg_quality) <= 100:
            raise ValueError(f"jpeg_quality must be in [0, 100], got {self.jpeg_quality}")


def sample_camera(rng: np.random.Generator, focus: float) -> CameraEffects:
    """A random camera focused at ``focus`` metres: exposure +-0.5 stop (std), white balance off by a
    few hundred kelvin, depth of field from none to a phone's portrait mode, shake in 10 % and lens
    softness in 60 % of images, some vignetting, ISO 100-1200-like noise, JPEG in 75 % (quality 45-95), and in
    half a crop that the sensor saw at 1-2 x fewer pixels per side."""
    t = rng.normal(0.0, 0.07)
    gains = np.array([1.0 + t, 1.0, 1.0 - t]) * (1.0 + rng.normal(0.0, 0.02, 3))
    gains = gains / luminance(gains)
    iso = np.exp(rng.uniform(np.log(1.0), np.log(12.0)))
    return CameraEffects(
        exposure=float(np.clip(rng.normal(0.0, 0.45), -1.2, 1.2)),
        wb_gains=tuple(float(g) for g in gains),
        focus=float(focus),
        aperture=float(rng.choice([0.0, rng.uniform(0.5, 2.0), rng.uniform(2.0, 5.0)], p=[0.2, 0.5, 0.3])),
        motion_px=float(rng.uniform(1.5, 5.0)) if rng.random() < 0.1 else 0.0,
        motion_angle=float(rng.uniform(0.0, np.pi)),
        blur_sigma=float(rng.uniform(0.4, 1.2)) if rng.random() < 0.6 else 0.0,
        vignette=float(rng.uniform(0.0, 0.35)),
        shot_noise=float(1e-4 * iso),
        read_noise=float(4e-7 * iso**2),
        white=float(rng.uniform(1.5, 4.0)),
        jpeg_quality=int(rng.integers(45, 96)) if rng.random() < 0.75 else 0,
        resolution=float(np.exp(rng.uniform(0.0, np.log(2.0)))) if rng.random() < 0.5 else 1.0,
        seed=int(rng.integers(1 << 31)),
    )


def _depth_of_field(img: np.ndarray, depth: np.ndarray, cam: CameraEffects) -> np.ndarray:
    if cam.aperture <= 0:
        return img
    with np.errstate(divide="ignore"):
        inv = np.where(np.isfinite(depth) & (depth > 0), 1.0 / depth, 0.0)
    sigma = np.clip(cam.aperture * np.abs(inv - 1.0 / cam.focus), 0.0, DOF_LEVELS[-1])
    levels = np.asarray(DOF_LEVELS)
    k = np.clip(np.searchsorted(levels, sigma, side="right") - 1, 0, len(levels) - 2)
    t = ((sigma - levels[k]) / (levels[k + 1] - levels[k]))[..., None]
    needed = np.unique(np.concatenate([k, k + 1]))
    stack = {int(i): img if levels[i] == 0 else gaussian_filter(img, (levels[i], levels[i], 0), mode="nearest")
             for i in needed}
    out = np.empty_like(img)
    for i in np.unique(k):
        sel = k == i
        out[sel] = (1 - t[sel]) * stack[int(i)][sel] + t[sel] * stack[int(i) + 1][sel]
    return out


def _motion_kernel(length: float, angle: float) -> np.ndarray:
    n = int(np.ceil(length)) | 1
    c = n // 2
    ker = np.zeros((n, n))
    for s in np.linspace(-length / 2, length / 2, 4 * n):
        ker[int(round(c + s * np.sin(angle))), int(round(c + s * np.cos(angle)))] += 1.0
    return ker / ker.sum()


def apply_camera(linear: np.ndarray, depth: np.ndarray, cam: CameraEffects) -> np.ndarray:
    """The recorded image of a linear render.

    Args:
        linear: (H,W,3) linear RGB; depth: (H,W) camera z per pixel, metres (``inf`` where empty).
        cam: the camera.
    Returns:
        (H,W,3) float32 sRGB in [0,1] (quantised to 8 bits by the JPEG step when it runs).
    """
    img = np.asarray(linear, dtype=np.float64)
    if img.ndim != 3 or img.shape[2] != 3 or depth.shape != img.shape[:2]:
        raise ValueError(f"apply_camera needs an (H,W,3) image and its (H,W) depth, got {img.shape}, {depth.shape}")
    rng = np.random.default_rng(cam.seed)
    lum = np.maximum(luminance(img), 1e-4)
    scale = 0.18 * 2.0**cam.exposure / float(np.exp(np.log(lum).mean()))
    img = img * scale * np.asarray(cam.wb_gains)[None, None]
    img = _depth_of_field(img, depth, cam)
    if cam.motion_px > 0:
        ker = _motion_kernel(cam.motion_px, cam.motion_angle)
        img = np.stack([convolve(img[..., c], ker, mode="nearest") for c in range(3)], -1)
    if cam.blur_sigma > 0:
        img = gaussian_filter(img, (cam.blur_sigma, cam.blur_sigma, 0), mode="nearest")
    H, W = img.shape[:2]
    h, w = max(int(round(H / cam.resolution)), 8), max(int(round(W / cam.resolution)), 8)
    if (h, w) != (H, W):  # the sensor saw the crop at fewer pixels
        img = _resize(img, h, w)
    if cam.vignette > 0:
        v, u = np.meshgrid(np.linspace(-1, 1, img.shape[0]), np.linspace(-1, 1, img.shape[1]), indexing="ij")
        img = img * (1.0 - cam.vignette * (u * u + v * v) / 2)[..., None]
    if cam.shot_noise > 0 or cam.read_noise > 0:
        std = np.sqrt(cam.shot_noise * np.maximum(img, 0.0) + cam.read_noise)
        img = img + std * rng.standard_normal(img.shape)
    img = np.maximum(img, 0.0)
    img = img * (1.0 + img / cam.white**2) / (1.0 + img)  # extended Reinhard: white -> 1
    out = linear_to_srgb(img)
    if cam.jpeg_quality > 0:
        from PIL import Image

        buf = io.BytesIO()
        Image.fromarray(np.round(out * 255).astype(np.uint8)).save(buf, "JPEG", quality=int(cam.jpeg_quality))
        buf.seek(0)
        out = np.asarray(Image.open(buf).convert("RGB"), dtype=np.float64) / 255.0
    if out.shape[:2] != (H, W):
        out = _resize(out, H, W)
    return np.clip(out, 0.0, 1.0).astype(np.float32)


def _resize(img: np.ndarray, h: int, w: int) -> np.ndarray:
    """(H,W,3) float image resampled to (h,w,3): area averaging down, bilinear up (as image libraries do)."""
    from PIL import Image

    method = Image.BOX if h < img.shape[0] else Image.BILINEAR
    return np.stack([np.asarray(Image.fromarray(img[..., c].astype(np.float32), mode="F").resize((w, h), method))
                     for c in range(3)], -1).astype(np.float64)
