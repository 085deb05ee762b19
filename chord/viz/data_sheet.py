"""Contact sheets of generated samples: RGB, overlay, masks, depth and normal maps."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from PIL import Image, ImageDraw

from chord.geometry.camera import project
from chord.viz.contact_sheet import grid_image

COLUMNS = ("rgb", "overlay", "visible", "obj depth", "hand depth", "obj normal", "hand normal")
OBJECT_LABEL = np.array([230, 140, 40], np.uint8)
HAND_LABEL = np.array([70, 140, 230], np.uint8)
# Bones of the 21 OpenPose-order keypoints (wrist; thumb; index; middle; ring; little).
BONES = [(0, 1 + 4 * f) for f in range(5)] + [(1 + 4 * f + k, 2 + 4 * f + k) for f in range(5) for k in range(3)]

_DEPTH_ANCHORS = np.array(
    [[48, 18, 59], [70, 107, 227], [40, 188, 235], [100, 252, 110], [235, 210, 50], [245, 105, 25], [122, 4, 3]],
    float,
)


def colour_depth(depth: np.ndarray, lo: float, hi: float) -> np.ndarray:
    """(H,W) depth -> (H,W,3) uint8, near = dark blue ... far = red, empty = white."""
    t = np.clip((depth - lo) / max(hi - lo, 1e-6), 0, 1)
    x = np.linspace(0, 1, len(_DEPTH_ANCHORS))
    rgb = np.stack([np.interp(t, x, _DEPTH_ANCHORS[:, c]) for c in range(3)], -1)
    rgb[depth <= 0] = 255
    return rgb.astype(np.uint8)


def colour_normals(normal: np.ndarray) -> np.ndarray:
    """(H,W,3) camera-frame normals -> uint8 (n * 0.5 + 0.5), empty = white."""
    rgb = ((np.asarray(normal, np.float32) * 0.5 + 0.5) * 255).clip(0, 255).astype(np.uint8)
    rgb[np.abs(normal).sum(-1) == 0] = 255
    return rgb


def sample_tiles(d: dict, tile: int) -> list[np.ndarray]:
    """The seven tiles of one stored sample (arrays as in a ``samples/*.npz``)."""
    rgb = d["rgb"]
    vis = d["visible"]
    labels = np.full(rgb.shape, 255, np.uint8)
    labels[vis == 1] = OBJECT_LABEL
    labels[vis == 2] = HAND_LABEL
    depths = np.concatenate([d["obj_depth"][d["obj_depth"] > 0], d["hand_depth"][d["hand_depth"] > 0]])
    lo, hi = (float(depths.min()), float(depths.max())) if len(depths) else (0.0, 1.0)
    blend = (0.55 * rgb + 0.45 * labels).astype(np.uint8)
    blend[vis == 0] = rgb[vis == 0]
    tiles = [
        rgb,
        blend,
        labels,
        colour_depth(d["obj_depth"], lo, hi),
        colour_depth(d["hand_depth"], lo, hi),
        colour_normals(d["obj_normal"]),
        colour_normals(d["hand_normal"]),
    ]
    out = []
    for i, t in enumerate(tiles):
        im = Image.fromarray(t).resize((tile, tile), Image.NEAREST if i else Image.BILINEAR)
        if i == 1:  # projected keypoints and bones on the overlay
            s = tile / rgb.shape[1]
            uv = project(d["joints_cam"], d["K"]) * s
            draw = ImageDraw.Draw(im)
            for a, b in BONES:
                draw.line([tuple(uv[a]), tuple(uv[b])], fill=(255, 255, 255), width=1)
            for p in uv:
                draw.ellipse([p[0] - 1.5, p[1] - 1.5, p[0] + 1.5, p[1] + 1.5], fill=(220, 20, 60))
        out.append(np.asarray(im))
    return out


def dataset_contact_sheet(root: str | Path, n: int = 16, split: str | None = None, seed: int = 0, tile: int = 128):
    """A sheet of ``n`` samples of a dataset (one row each), chosen at random by ``seed``.

    Returns a PIL image; columns are :data:`COLUMNS`.
    """
    from chord.data import comic_format as fmt
    from chord.data.generate import config_of_manifest, expected_files

    root = Path(root)
    manifest = fmt.read_manifest(root)
    files = expected_files(config_of_manifest(manifest))["samples"]
    if split is not None:
        keep = set(manifest["splits"][split])
        files = [p for p in files if fmt.parse_sample_id(Path(p).stem)[0] in keep]
    files = [p for p in files if (root / p).is_file()]
    if not files:
        raise ValueError(f"{root}: no samples to show" + (f" in split {split!r}" if split else ""))
    pick = sorted(np.random.default_rng(seed).choice(len(files), size=min(n, len(files)), replace=False))
    tiles, labels = [], []
    for i in pick:
        d = fmt.read_npz(root / files[i], tuple(fmt.SAMPLE_ARRAYS))
        tiles += sample_tiles(d, tile)
        labels += [Path(files[i]).stem] + list(COLUMNS[1:])
    return grid_image(tiles, labels, columns=len(COLUMNS))
