"""The gallery of real photos: does ``chord reconstruct`` find the hand, and where does it put the object?

Usage: .venv/bin/python benchmarks/photos.py [--photos DIR] [--gallery docs/gallery] [--only NAME,...]
       [--json benchmarks/results/photos.json] [--figure docs/photo_gallery.png] [--figure-all-pixels]
       [--threads N] [--landmarker BUNDLE]

The gallery (``docs/gallery/manifest.json``) lists real photos of a hand holding an object of
one of chord's categories, taken from public repositories (the repository, commit, path and
licence of each, and the SHA-256 of the original file). Those whose licence allows it are in
the gallery folder (very large ones downscaled, as the manifest says); the others are read
from ``--photos DIR`` under the gallery's file name, and used only when their SHA-256 is the
manifest's (the masks were drawn on those exact files): a photo that is absent or differs is
skipped with a message naming where it comes from. The script fetches nothing.

Each photo has a polygon mask of the held object's visible outline, drawn by hand in the
original image's pixels (``<name>.mask.json`` beside the manifest: ``{"image", "size": [w, h],
"polygons": [[[x, y], ...], ...], "holes": [...]}``; a pixel is the object's where its centre
is inside a polygon and in no hole).

Every photo runs through the photo path of ``chord reconstruct`` with its defaults
(:func:`chord.recon.photo.reconstruct_image`: MediaPipe's landmarks fitted by the IK, the
object pose from the category's typical grasp, the shipped weights, the default
:class:`chord.recon.pipeline.ReconConfig`; the camera from the photo's EXIF, else the default
guess, :func:`chord.recon.camera.photo_camera`), with the networks and the landmarker loaded
once. Reported per photo and overall:

- ``hand_found``: MediaPipe found a hand (a photo without one counts as a failure, IoU 0);
- ``iou``: the intersection over union of the hand-drawn mask and the reconstructed object's
  silhouette, its mesh's faces rasterised through the same camera into the photo
  (:func:`chord.viz.raster.rasterize`); 0 where no hand or no surface was found;
- ``seconds``: the wall time from reading the file to the meshes (after start-up: models
  loaded once), median and max over the photos whose hand was found (a photo without one
  stops after the landmarker, in a few hundredths of a second); the target is checked on the
  median. The machine's load average is stored with them (other work on the CPU slows them).

It writes the results as JSON (``--json``) and a figure (``--figure``): per photo, the photo
cropped around the object with the mask's outline (green), and the reconstruction over it
(object blue, hand skin-coloured; the mask's outline green), captioned with the category,
whether the hand was found, the IoU and the time; a failure is framed in red and says why.
The figure shows the pixels of the shipped photos only (it is committed, and the others'
licences do not allow redistributing them): an unshipped photo's tiles are drawn on a grey
canvas of its size, the first with the mask filled green and MediaPipe's landmarks (yellow),
the second with the reconstructed hand (skin) and the object's silhouette (blue, the one the
IoU scores), both with the mask's outline and "photo not redistributed". ``--figure-all-pixels``
draws every photo (for a figure kept to oneself, from one's own copies).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import subprocess
import sys
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
from PIL import Image

ROOT = Path(__file__).resolve().parents[1]
GALLERY = ROOT / "docs" / "gallery"
MANIFEST = "manifest.json"
TARGETS = {"hand_found_rate": 0.9, "mean_iou": 0.5, "seconds_per_photo": 5.0}
"""The issue's targets (must): hand found in at least 90 % of the photos, mean IoU 0.5, 5 s a photo (median)."""


# ----------------------------------------------------------------------------- masks


@dataclass(frozen=True)
class PolygonMask:
    """A hand-drawn mask: ``polygons`` and ``holes`` as lists of (N,2) float arrays of (x, y) pixel
    coordinates of the original image of ``size`` (width, height); x right, y down, the top-left
    corner of the top-left pixel at (0, 0)."""

    image: str
    size: tuple[int, int]
    polygons: list[np.ndarray]
    holes: list[np.ndarray] = field(default_factory=list)

    def raster(self, width: int | None = None, height: int | None = None) -> np.ndarray:
        """(H,W) bool: the mask at ``width`` x ``height`` pixels (default its own size; another size scales
        the polygons with it, for a downscaled copy of the photo)."""
        w0, h0 = self.size
        width, height = width or w0, height or h0
        scale = np.array([width / w0, height / h0])
        inside = polygon_mask([p * scale for p in self.polygons], width, height)
        if self.holes:
            inside &= ~polygon_mask([p * scale for p in self.holes], width, height)
        return inside


def polygon_mask(polygons: list[np.ndarray], width: int, height: int) -> np.ndarray:
    """(H,W) bool: the pixels whose centre (x + 0.5, y + 0.5) lies inside any of the polygons (each (N,2)
    (x, y) pixel coordinates, closed implicitly, even-odd rule within a polygon). A centre exactly on an
    edge counts where the edge is the polygon's left or top one (half-open rule), so a square from
    (x0, y0) to (x1, y1) with integer corners covers exactly (x1 - x0) (y1 - y0) pixels."""
    out = np.zeros((height, width), bool)
    yc, xc = np.arange(height) + 0.5, np.arange(width) + 0.5
    for poly in polygons:
        p = np.asarray(poly, np.float64)
        if p.ndim != 2 or p.shape[1] != 2 or len(p) < 3:
            raise ValueError(f"a polygon needs at least 3 (x, y) points, got shape {list(p.shape)}")
        a, b = p, np.roll(p, -1, axis=0)
        crosses = (a[:, 1][:, None] <= yc) != (b[:, 1][:, None] <= yc)  # (E,H): the edge spans the row's centre
        with np.errstate(divide="ignore", invalid="ignore"):
            t = (yc - a[:, 1][:, None]) / (b[:, 1] - a[:, 1])[:, None]
        x_at = np.where(crosses, a[:, 0][:, None] + t * (b[:, 0] - a[:, 0])[:, None], np.inf)  # (E,H)
        x_at = np.sort(x_at, axis=0)
        for row in np.nonzero(crosses.any(0))[0]:
            xs = x_at[:, row]
            out[row] ^= (np.searchsorted(xs[np.isfinite(xs)], xc, side="right") % 2).astype(bool)
    return out


def mask_iou(a: np.ndarray, b: np.ndarray) -> float:
    """Intersection over union of two (H,W) bool masks (1.0 where both are empty)."""
    if a.shape != b.shape:
        raise ValueError(f"masks of different sizes: {a.shape} and {b.shape}")
    union = np.logical_or(a, b).sum()
    return 1.0 if union == 0 else float(np.logical_and(a, b).sum() / union)


def read_mask(path: str | Path) -> PolygonMask:
    """The mask JSON at ``path`` (see the module docstring).

    Raises:
        ValueError: not such a JSON, a size that is not two positive integers, a polygon with fewer than 3
        points, or a point outside the image (0 <= x <= w, 0 <= y <= h).
    """
    try:
        d = json.loads(Path(path).read_text())
        size = tuple(int(v) for v in d["size"])
        polygons = [np.asarray(p, np.float64) for p in d["polygons"]]
        holes = [np.asarray(p, np.float64) for p in d.get("holes", [])]
    except (OSError, ValueError, KeyError, TypeError) as e:
        raise ValueError(f"{path}: not a polygon mask ({type(e).__name__}: {e})") from None
    if len(size) != 2 or min(size) <= 0:
        raise ValueError(f"{path}: size must be [width, height] in pixels, got {d['size']}")
    if not polygons:
        raise ValueError(f"{path}: no polygon")
    for p in polygons + holes:
        if p.ndim != 2 or p.shape[1] != 2 or len(p) < 3:
            raise ValueError(f"{path}: a polygon needs at least 3 [x, y] points, got shape {list(p.shape)}")
        if (p < 0).any() or (p > np.array(size)).any():
            raise ValueError(f"{path}: a point outside the {size[0]}x{size[1]} image")
    return PolygonMask(str(d.get("image", "")), size, polygons, holes)


# ----------------------------------------------------------------------------- the gallery


@dataclass(frozen=True)
class GalleryPhoto:
    """One entry of the manifest: ``file`` (the gallery's name for it), ``category`` (chord's), ``object`` (what
    it is), ``shipped`` (the file is in the gallery folder), ``sha256`` (of the original file), ``mask`` (the mask
    JSON's name), ``source`` (repository, commit, path, licence), ``why_not_shipped`` / ``downscaled`` /
    ``shipped_sha256`` (the gallery copy's, where it is not the original), ``note``."""

    file: str
    category: str
    object: str
    shipped: bool
    sha256: str
    mask: str
    source: dict
    why_not_shipped: str = ""
    downscaled: str = ""
    shipped_sha256: str = ""
    note: str = ""


def read_manifest(gallery: str | Path = GALLERY) -> list[GalleryPhoto]:
    """The photos of ``gallery/manifest.json``.

    Raises:
        ValueError: a missing or malformed manifest, an entry without its fields or of an unknown category, a file
        named twice, or an unshipped photo without a reason.
    """
    from chord.objects.categories import category_names

    path = Path(gallery) / MANIFEST
    try:
        photos = [GalleryPhoto(**p) for p in json.loads(path.read_text())["photos"]]
    except (OSError, ValueError, KeyError, TypeError) as e:
        raise ValueError(f"{path}: not a gallery manifest ({type(e).__name__}: {e})") from None
    names = [p.file for p in photos]
    if len(set(names)) != len(names):
        raise ValueError(f"{path}: a file listed twice")
    for p in photos:
        if p.category not in category_names():
            raise ValueError(f"{path}: {p.file}: unknown category {p.category!r}")
        if not p.shipped and not p.why_not_shipped:
            raise ValueError(f"{path}: {p.file}: not shipped, but no reason given")
        missing = {"repository", "commit", "path", "licence"} - set(p.source)
        if missing:
            raise ValueError(f"{path}: {p.file}: its source lacks {', '.join(sorted(missing))}")
    return photos


def where_from(photo: GalleryPhoto) -> str:
    """``owner/repo@commit:path (licence)``: where the original file comes from."""
    s = photo.source
    return f"{s['repository']}@{s['commit']}:{s['path']} ({s['licence']})"


def locate(photo: GalleryPhoto, gallery: Path, photos_dir: Path | None) -> tuple[Path | None, str]:
    """The file to read for ``photo``: the gallery's copy when shipped, else ``photos_dir/<file>`` when it is there
    with the manifest's SHA-256; else None and the reason (absent, or another file)."""
    from chord.io.checksum import sha256_file

    if photo.shipped:
        return gallery / photo.file, ""
    if photos_dir is None or not (photos_dir / photo.file).is_file():
        where = "no --photos folder" if photos_dir is None else f"not in {photos_dir}"
        return None, (f"{photo.file}: skipped, {where} (not shipped: {photo.why_not_shipped}; the original is "
                      f"{where_from(photo)}, sha256 {photo.sha256})")
    digest = sha256_file(photos_dir / photo.file)
    if digest != photo.sha256:
        return None, (f"{photo.file}: skipped, {photos_dir / photo.file} has sha256 {digest}, not the manifest's "
                      f"{photo.sha256} (the original is {where_from(photo)})")
    return photos_dir / photo.file, ""


# ----------------------------------------------------------------------------- one photo


@dataclass
class PhotoResult:
    """What the benchmark measured on one photo (see the module docstring)."""

    file: str
    category: str
    shipped: bool
    status: str  # "reconstructed", "no hand", "no surface", "error" (the pipeline refused the photo) or "skipped"
    hand_found: bool | None = None
    hand_side: str | None = None
    hands: int | None = None
    iou: float | None = None
    seconds: float | None = None
    stages: dict = field(default_factory=dict)
    camera: str = ""
    object_pose_source: str = ""
    vertices: int | None = None
    message: str = ""


def silhouette(mesh, K: np.ndarray, height: int, width: int) -> np.ndarray:
    """(H,W) bool: the pixels a camera-frame mesh (trimesh, metres) covers through intrinsics K (3,3); all
    False for None."""
    from chord.viz.raster import rasterize

    if mesh is None:
        return np.zeros((height, width), bool)
    _, face_id = rasterize(np.asarray(mesh.vertices), np.asarray(mesh.faces), np.asarray(K, np.float64), height,
                           width)
    return face_id >= 0


@dataclass
class Shown:
    """What the figure draws for one photo: the image, the mask, the reconstruction (None where it failed)."""

    rgb: np.ndarray
    mask: PolygonMask
    photo: object | None
    sil: np.ndarray


class Runner:
    """The photo path of ``chord reconstruct`` with its defaults, models and landmarker loaded once."""

    def __init__(self, landmarker: Path | None = None):
        from chord.recon.landmarks import HandLandmarker
        from chord.recon.loading import load_models, networks_needed
        from chord.recon.photo import source_names
        from chord.recon.pipeline import PRESETS, Reconstructor

        self.hand_from, self.object_from = "landmarks", "grasp"  # chord reconstruct's defaults without --preceding
        config = PRESETS["default"]
        self.models = load_models(networks_needed(*source_names(self.hand_from, self.object_from),
                                                  config.hand_pose.ik))
        self.reconstructor = Reconstructor(self.models.chord, self.models.hand, config)
        self.landmarker = HandLandmarker(landmarker)

    def close(self) -> None:
        self.landmarker.close()

    def run(self, photo: GalleryPhoto, path: Path, mask: PolygonMask) -> tuple[PhotoResult, Shown]:
        """Reconstruct one photo and score its silhouette against ``mask``."""
        from chord.recon.camera import photo_camera
        from chord.recon.photo import NoHandError, read_photo, reconstruct_image

        start = time.perf_counter()
        rgb = read_photo(path)
        H, W = rgb.shape[:2]
        camera = photo_camera(path, W, H)
        result = PhotoResult(photo.file, photo.category, photo.shipped, "reconstructed", camera=camera.describe())
        try:
            rec = reconstruct_image(rgb, photo.category, self.reconstructor, self.models, self.hand_from,
                                    self.object_from, K=camera.K, landmarker=self.landmarker)
        except ValueError as e:  # NoHandError, or a photo the pipeline refuses: a failure, the others go on
            result.seconds = time.perf_counter() - start
            result.status = "no hand" if isinstance(e, NoHandError) else "error"
            result.hand_found, result.iou, result.message = False if result.status == "no hand" else None, 0.0, str(e)
            return result, Shown(rgb, mask, None, np.zeros((H, W), bool))
        result.seconds = time.perf_counter() - start
        result.hand_found, result.hand_side, result.hands = True, "left" if rec.left else "right", len(rec.hands)
        result.stages = {k: round(v, 3) for k, v in rec.seconds.items()}
        result.object_pose_source = rec.object_pose_source
        if rec.mesh is None:
            result.status, result.message = "no surface", rec.message
        else:
            result.vertices = len(rec.mesh.vertices)
        sil = silhouette(rec.mesh, rec.K, H, W)
        result.iou = mask_iou(sil, mask.raster(W, H))
        return result, Shown(rgb, mask, rec, sil)


def summary(results: list[PhotoResult]) -> dict:
    """The overall figures over the photos run (skipped ones left out; a failure's IoU counts as 0)."""
    ran = [r for r in results if r.status != "skipped"]
    out = {"listed": len(results), "run": len(ran), "skipped": [r.file for r in results if r.status == "skipped"],
           "categories": sorted({r.category for r in ran})}
    if not ran:
        return out
    found = [r for r in ran if r.hand_found]
    seconds = [r.seconds for r in found] or [r.seconds for r in ran]
    reconstructed = [r for r in ran if r.status == "reconstructed"]
    out |= {
        "hand_found": sum(bool(r.hand_found) for r in ran),
        "hand_found_rate": sum(bool(r.hand_found) for r in ran) / len(ran),
        "reconstructed": len(reconstructed),
        "mean_iou": float(np.mean([r.iou for r in ran])),
        "median_iou": float(np.median([r.iou for r in ran])),
        "mean_iou_reconstructed": float(np.mean([r.iou for r in reconstructed])) if reconstructed else None,
        "seconds_median": statistics.median(seconds),
        "seconds_max": max(seconds),
        "seconds_of": "photos whose hand was found (the whole pipeline ran)" if found else "every photo run",
        "per_category": {c: {"photos": len(rs), "hand_found": sum(bool(r.hand_found) for r in rs),
                             "mean_iou": float(np.mean([r.iou for r in rs]))}
                         for c in out["categories"] for rs in [[r for r in ran if r.category == c]]},
    }
    out["targets"] = {"hand_found_rate": out["hand_found_rate"] >= TARGETS["hand_found_rate"],
                      "mean_iou": out["mean_iou"] >= TARGETS["mean_iou"],
                      "seconds_per_photo": out["seconds_median"] <= TARGETS["seconds_per_photo"]}
    return out


# ----------------------------------------------------------------------------- the figure

MASK_RGB = (40, 200, 60)
FAIL_RGB = (220, 40, 40)
GREY = (128, 128, 128)
KEYPOINT_RGB = (255, 240, 60)


def crop_square(shown: Shown, margin: float = 0.15) -> tuple[float, float, float]:
    """``(x0, y0, side)`` of the square (pixels of the photo) around the mask, the object's silhouette and the
    hand, grown by ``margin`` of its side each way."""
    from chord.geometry.camera import project

    H, W = shown.rgb.shape[:2]
    pts = [np.concatenate(shown.mask.polygons) * np.array([W / shown.mask.size[0], H / shown.mask.size[1]])]
    ys, xs = np.nonzero(shown.sil)
    if len(xs):
        pts.append(np.stack([xs, ys], 1).astype(float))
    if shown.photo is not None:
        uv = project(np.asarray(shown.photo.hand_mesh.vertices), shown.photo.K)
        pts.append(uv[(uv[:, 0] >= 0) & (uv[:, 0] <= W) & (uv[:, 1] >= 0) & (uv[:, 1] <= H)])
    p = np.concatenate(pts)
    lo, hi = p.min(0), p.max(0)
    side = float((hi - lo).max()) * (1 + 2 * margin)
    centre = (lo + hi) / 2
    return float(centre[0] - side / 2), float(centre[1] - side / 2), side


def _photo_tiles(shown: Shown, box: tuple[int, int, int, int], tile: int) -> tuple[Image.Image, Image.Image]:
    """The photo and the reconstruction's meshes shaded over it (object blue, hand skin), cropped to ``box``."""
    from chord.recon.photo import image_tensor
    from chord.viz.recon import HAND_RGB, OBJECT_RGB, overlay

    rec = shown.photo
    if rec is not None:
        import torch

        parts = ([(rec.mesh, OBJECT_RGB)] if rec.mesh is not None else []) + [(rec.hand_mesh, HAND_RGB)]
        over = overlay(image_tensor(shown.rgb), torch.from_numpy(rec.K).float(), parts)
    else:
        over = (0.5 * shown.rgb + 0.5 * 128).astype(np.uint8)
    return tuple(Image.fromarray(img).crop(box).resize((tile, tile), Image.BILINEAR) for img in (shown.rgb, over))


def _blend(img: np.ndarray, where: np.ndarray, rgb: tuple[int, int, int], alpha: float) -> np.ndarray:
    """(H,W,3) uint8: ``img`` with the pixels of the (H,W) bool ``where`` blended towards ``rgb``."""
    out = img.astype(float)
    out[where] = (1 - alpha) * out[where] + alpha * np.array(rgb, float)
    return (out + 0.5).astype(np.uint8)


def _pixel_free_tiles(shown: Shown, box: tuple[int, int, int, int], tile: int) -> tuple[Image.Image, Image.Image]:
    """The two tiles without the photo's pixels, on a grey canvas of the photo's size: the hand-drawn mask filled
    (green) with the hand's detected landmarks; the reconstructed hand shaded (skin) with the object's silhouette,
    the one the IoU scores, filled over it (blue)."""
    from chord.recon.photo import image_tensor
    from chord.viz.recon import HAND_RGB, OBJECT_RGB, overlay

    H, W = shown.rgb.shape[:2]
    grey = np.full((H, W, 3), GREY, np.uint8)
    found = _blend(grey, shown.mask.raster(W, H), MASK_RGB, 0.6)
    rec = shown.photo
    if rec is not None:
        import torch

        hand = overlay(image_tensor(grey), torch.from_numpy(rec.K).float(), [(rec.hand_mesh, HAND_RGB)])
        made = _blend(hand, shown.sil, tuple(round(255 * c) for c in OBJECT_RGB), 0.75)
    else:
        made = grey
    return tuple(Image.fromarray(img).crop(box).resize((tile, tile), Image.BILINEAR) for img in (found, made))


def tiles_of(shown: Shown, result: PhotoResult, tile: int, pixels: bool) -> tuple[list[np.ndarray], list[str]]:
    """Two (tile,tile,3) uint8 tiles for one photo and their captions: with ``pixels``, the photo with the mask's
    outline and the reconstruction over it; without, the same drawn on grey without the photo
    (:func:`_pixel_free_tiles`, the detected landmarks on the first, a note that the photo is not redistributed)."""
    from PIL import ImageDraw

    from chord.hand.joints import OPENPOSE_PARENTS

    x0, y0, side = crop_square(shown)
    box = (round(x0), round(y0), round(x0 + side), round(y0 + side))
    scale = tile / (box[2] - box[0])
    H, W = shown.rgb.shape[:2]

    def to_tile(p: np.ndarray) -> list[tuple[float, float]]:  # (N,2) photo pixels -> tile pixels
        return [(float((x - box[0]) * scale), float((y - box[1]) * scale)) for x, y in p]

    outline = [to_tile(p * np.array([W / shown.mask.size[0], H / shown.mask.size[1]]))
               for p in shown.mask.polygons + shown.mask.holes]
    out = list((_photo_tiles if pixels else _pixel_free_tiles)(shown, box, tile))
    for im in out:
        draw = ImageDraw.Draw(im)
        for pts in outline:
            draw.line(pts + pts[:1], fill=MASK_RGB, width=2)
    if not pixels:
        draw = ImageDraw.Draw(out[0])
        if shown.photo is not None and shown.photo.landmarks is not None:
            uv = to_tile(shown.photo.landmarks.uv)
            for i, parent in enumerate(OPENPOSE_PARENTS):
                if parent >= 0:
                    draw.line([uv[parent], uv[i]], fill=KEYPOINT_RGB, width=2)
            for x, y in uv:
                draw.ellipse((x - 2, y - 2, x + 2, y + 2), fill=KEYPOINT_RGB)
        draw.rectangle((0, tile - 30, tile - 1, tile - 1), fill=(60, 60, 60))
        draw.text((6, tile - 27), "photo not redistributed", fill=(255, 255, 255))
        draw.text((6, tile - 15), "(see docs/gallery/manifest.json)", fill=(255, 255, 255))
    draw = ImageDraw.Draw(out[1])
    if result.status != "reconstructed":
        draw.rectangle((0, 0, tile - 1, tile - 1), outline=FAIL_RGB, width=4)
        draw.text((8, 8), result.status.upper(), fill=FAIL_RGB)
    captions = [f"{result.file[:30]} ({result.category})",
                f"hand {({True: 'yes', False: 'NO'}).get(result.hand_found, '?')}, IoU {result.iou:.2f}, {result.seconds:.1f} s"]
    return [np.asarray(t) for t in out], captions


def write_figure(path: Path, shown: list[Shown], results: list[PhotoResult], tile: int = 220,
                 per_row: int = 3, all_pixels: bool = False) -> Path:
    """The gallery figure: per photo, two tiles (:func:`tiles_of`), ``per_row`` photos a row, as PNG. The photo's
    pixels are drawn only for the shipped photos, unless ``all_pixels`` (for a figure kept to oneself: the others'
    licences do not allow redistributing them)."""
    from chord.viz.contact_sheet import grid_image, save_image_atomic

    tiles, labels = [], []
    for s, r in zip(shown, results, strict=True):
        t, c = tiles_of(s, r, tile, pixels=all_pixels or r.shipped)
        tiles += t
        labels += c
    path.parent.mkdir(parents=True, exist_ok=True)
    return save_image_atomic(grid_image(tiles, labels, columns=2 * per_row), path)


# ----------------------------------------------------------------------------- main


def _commit() -> str:
    """The repository's commit, marked where the package's files differ from it (the code measured is not it)."""
    git = ["git", "-C", str(ROOT)]
    try:
        head = subprocess.run([*git, "rev-parse", "--short", "HEAD"], capture_output=True, text=True,
                              check=True).stdout.strip()
        changed = subprocess.run([*git, "status", "--porcelain", "--", "chord"], capture_output=True, text=True,
                                 check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"
    return f"{head} (chord/ modified)" if changed else head


def command_words(argv: list[str]) -> list[str]:
    """The arguments as recorded with the results: the ``--photos`` folder (the user's own) written ``PHOTOS``."""
    words, after_photos = [], False
    for a in argv:
        words.append("PHOTOS" if after_photos else "--photos=PHOTOS" if a.startswith("--photos=") else a)
        after_photos = a == "--photos"
    return words


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--photos", type=Path, default=None, metavar="DIR",
                    help="folder holding the unshipped originals under their gallery file names (the manifest says "
                    "where each comes from); without it only the shipped photos run")
    ap.add_argument("--gallery", type=Path, default=GALLERY,
                    help="the gallery folder: manifest.json, the shipped photos and the masks (default docs/gallery)")
    ap.add_argument("--only", default=None, metavar="NAME,...", help="run only these gallery files (comma-separated)")
    ap.add_argument("--json", type=Path, default=ROOT / "benchmarks" / "results" / "photos.json",
                    help="where the results go (default benchmarks/results/photos.json)")
    ap.add_argument("--figure", type=Path, default=ROOT / "docs" / "photo_gallery.png",
                    help="where the figure goes (default docs/photo_gallery.png); 'none' for no figure")
    ap.add_argument("--figure-all-pixels", action="store_true",
                    help="draw the pixels of every photo in the figure, the unshipped ones too (not for "
                    "redistribution: by default only the shipped photos' pixels are drawn)")
    ap.add_argument("--threads", type=int, default=None, help="torch threads (default: torch's own)")
    ap.add_argument("--landmarker", type=Path, default=None,
                    help="MediaPipe hand landmarker .task bundle (default: the one `chord setup landmarker` wrote)")
    return ap.parse_args(argv)


def main(argv: list[str] | None = None) -> int:
    """Run the gallery (see the module docstring); 0 when at least one photo ran, 1 when none did."""
    args = parse_args(argv)
    photos = read_manifest(args.gallery)
    if args.only:
        wanted = set(args.only.split(","))
        unknown = wanted - {p.file for p in photos}
        if unknown:
            raise SystemExit(f"photos.py: --only names files the gallery lacks: {', '.join(sorted(unknown))}")
        photos = [p for p in photos if p.file in wanted]
    todo, results, load = [], [], os.getloadavg()
    for p in photos:
        path, why = locate(p, args.gallery, args.photos)
        if path is None:
            print(why, file=sys.stderr)
            results.append(PhotoResult(p.file, p.category, p.shipped, "skipped", message=why))
        else:
            todo.append((p, path))
    shown, run_results = [], {}
    if todo:
        import torch

        if args.threads:
            torch.set_num_threads(args.threads)
        start = time.perf_counter()
        runner = Runner(args.landmarker)
        startup = time.perf_counter() - start
        print(f"start-up (models and landmarker loaded): {startup:.1f} s")
        try:
            for p, path in todo:
                r, s = runner.run(p, path, read_mask(args.gallery / p.mask))
                run_results[p.file] = r
                shown.append(s)
                print(f"{p.file}: {r.status}, hand {({True: 'found', False: 'not found'}).get(r.hand_found, '?')}, IoU {r.iou:.3f}, "
                      f"{r.seconds:.2f} s" + (f" ({r.message})" if r.message else ""), flush=True)
        finally:
            runner.close()
        weights = runner.models.weights.entries
    else:
        startup, weights = None, []
    results = [run_results.get(p.file) or next(r for r in results if r.file == p.file) for p in photos]
    overall = summary(results)
    command = " ".join(["benchmarks/photos.py", *command_words(argv if argv is not None else sys.argv[1:])])
    report = {"command": command.strip(), "commit": _commit(), "date": time.strftime("%Y-%m-%d", time.gmtime()),
              "machine": f"{platform.machine()}, {os.cpu_count()} cpus, {torch.get_num_threads() if todo else '?'} torch "
                         f"threads", "load_average": [round(v, 2) for v in load], "load_average_after": [
                             round(v, 2) for v in os.getloadavg()],
              "startup_seconds": startup, "weights": weights, "targets": TARGETS, "overall": overall,
              "photos": [asdict(r) for r in results]}
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps(report, indent=2) + "\n")
    print(f"wrote {args.json}")
    if str(args.figure) != "none" and shown:
        figure_results = [run_results[p.file] for p, _ in todo]
        print(f"wrote {write_figure(args.figure, shown, figure_results, all_pixels=args.figure_all_pixels)}")
    if overall.get("run"):
        print(f"overall: {overall['run']} photos run ({len(overall['skipped'])} skipped), hand found in "
              f"{overall['hand_found']} ({100 * overall['hand_found_rate']:.0f} %), mean IoU {overall['mean_iou']:.3f} "
              f"(median {overall['median_iou']:.3f}), {overall['seconds_median']:.2f} s median, "
              f"{overall['seconds_max']:.2f} s max per photo")
    return 0 if overall["run"] else 1


if __name__ == "__main__":
    sys.exit(main())
