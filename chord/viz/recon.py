"""Pictures of reconstructions: meshes over the input image, two-view renders, contact sheets."""

from __future__ import annotations

import numpy as np
import torch
import trimesh
from PIL import Image

from chord.viz.contact_sheet import grid_image, join_parts, render_meshes
from chord.viz.raster import shade_mesh

OBJECT_RGB = (0.35, 0.62, 0.92)
HAND_RGB = (0.93, 0.72, 0.58)
TARGET_RGB = (0.55, 0.80, 0.45)
PRIOR_RGB = (0.75, 0.75, 0.75)

CAMERA_VIEW = ((0.0, 0.0, -1.0), (0.0, -1.0, 0.0))
"""The input camera's own direction (camera frame: the eye at -z, y down)."""
SIDE_VIEW = ((1.0, -0.3, -0.2), (0.0, -1.0, 0.0))
"""From the right of the object, slightly above."""


def image_uint8(image: torch.Tensor) -> np.ndarray:
    """(3,H,W) float in [0,1] -> (H,W,3) uint8."""
    return (image.clamp(0, 1).permute(1, 2, 0).numpy() * 255 + 0.5).astype(np.uint8)


def overlay(image: torch.Tensor, K: torch.Tensor, parts: list[tuple[trimesh.Trimesh, tuple[float, float, float]]],
            alpha: float = 0.65) -> np.ndarray:
    """Camera-frame meshes shaded through the image's own camera and blended over it: (H,W,3) uint8."""
    base = image_uint8(image)
    if not parts:
        return base
    H, W = base.shape[:2]
    v, f, c = join_parts([(m.vertices, m.faces, colour) for m, colour in parts])
    shaded = shade_mesh(v, f, np.eye(4), K.double().numpy(), H, W, background=(0, 0, 0), face_colors=c)
    covered = shaded.any(-1)
    out = base.astype(float)
    out[covered] = (1 - alpha) * out[covered] + alpha * shaded[covered]
    return (out + 0.5).astype(np.uint8)


def two_views(parts: list[tuple[trimesh.Trimesh, tuple[float, float, float]]], tile: int = 256) -> np.ndarray:
    """The meshes from the camera's direction and from the side, side by side: (tile, 2 tile, 3) uint8."""
    mesh_parts = [(m.vertices, m.faces, c) for m, c in parts]
    return np.concatenate([render_meshes(mesh_parts, d, u, tile) for d, u in (CAMERA_VIEW, SIDE_VIEW)], axis=1)


def reconstruction_sheet(items: list[dict], tile: int = 160) -> Image.Image:
    """Rows of image | overlay | reconstruction + hand | ground truth + hand (side view) per item.

    Each item: ``image`` (3,H,W), ``K``, ``mesh`` (or None), ``target``, ``hand`` (trimesh, camera
    frame), ``label`` (str).
    """
    tiles, labels = [], []
    for it in items:
        img = Image.fromarray(image_uint8(it["image"])).resize((tile, tile), Image.BILINEAR)
        parts = [(it["mesh"], OBJECT_RGB)] if it["mesh"] is not None else []
        over = Image.fromarray(overlay(it["image"], it["K"], parts + [(it["hand"], HAND_RGB)])).resize((tile, tile))
        # both renders framed on the whole scene, so the two columns compare in place
        scene = np.concatenate([m.vertices for m, _ in parts + [(it["target"], 0), (it["hand"], 0)]])
        as_parts = lambda ps: [(m.vertices, m.faces, c) for m, c in ps]  # noqa: E731
        rec = render_meshes(as_parts(parts + [(it["hand"], HAND_RGB)]), *SIDE_VIEW, tile, frame=scene)
        gt = render_meshes(as_parts([(it["target"], TARGET_RGB), (it["hand"], HAND_RGB)]), *SIDE_VIEW, tile, frame=scene)
        tiles += [np.asarray(img), np.asarray(over), rec, gt]
        labels += [it["label"], "overlay", "reconstruction" if parts else "no surface", "ground truth"]
    return grid_image(tiles, labels, columns=4)



def write_reconstruction(out, image: torch.Tensor, K: torch.Tensor, mesh: trimesh.Trimesh | None,
                         hand: trimesh.Trimesh) -> list:
    """Write a reconstruction into the folder ``out``: ``object.ply``/``.obj`` and ``hand.ply``/``.obj``
    (camera frame, metres), ``overlay.png`` (both meshes over the image) and ``two_views.png``
    (camera and side views). Every file is written atomically; returns the paths."""
    from pathlib import Path

    from chord.io.atomic import atomic_path
    from chord.io.mesh import write_obj
    from chord.viz.contact_sheet import save_image_atomic

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    written = []
    for name, m in (("object", mesh), ("hand", hand)):
        if m is None:
            continue
        written.append(write_obj(out / f"{name}.obj", m.vertices, m.faces))
        with atomic_path(out / f"{name}.ply") as tmp:
            m.export(tmp, file_type="ply")
        written.append(out / f"{name}.ply")
    parts = ([(mesh, OBJECT_RGB)] if mesh is not None else []) + [(hand, HAND_RGB)]
    written.append(save_image_atomic(Image.fromarray(overlay(image, K, parts)), out / "overlay.png"))
    written.append(save_image_atomic(Image.fromarray(two_views(parts)), out / "two_views.png"))
    return written
