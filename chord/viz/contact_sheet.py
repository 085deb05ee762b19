"""Contact sheets: grids of labelled images, and the hand model's poses-and-shapes sheet."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch
from PIL import Image, ImageDraw

from chord.io.atomic import atomic_path
from chord.viz.raster import shade_mesh, view_camera


def grid_image(tiles: list[np.ndarray], labels: list[str], columns: int, pad: int = 4) -> Image.Image:
    """Arrange equally sized (H,W,3) uint8 tiles in a grid with a caption under each.

    Returns a PIL image.
    """
    h, w = tiles[0].shape[:2]
    caption = 14
    rows = (len(tiles) + columns - 1) // columns
    sheet = Image.new("RGB", (columns * (w + pad) + pad, rows * (h + caption + pad) + pad), "white")
    draw = ImageDraw.Draw(sheet)
    for i, (tile, label) in enumerate(zip(tiles, labels, strict=True)):
        r, c = divmod(i, columns)
        x, y = pad + c * (w + pad), pad + r * (h + caption + pad)
        sheet.paste(Image.fromarray(tile), (x, y))
        draw.text((x + 2, y + h + 1), label, fill=(20, 20, 20))
    return sheet


def save_image_atomic(image: Image.Image, path: str | Path) -> Path:
    """Write a PNG through a temporary file and a rename, so a crash leaves no half file."""
    with atomic_path(path) as tmp:
        image.save(tmp, format="PNG")
    return Path(path)


# Views in the hand's rest frame (fingers -x, back +y, thumb +z): direction to the eye, up.
HAND_VIEWS = {
    "back": ((0.0, 1.0, 0.0), (-1.0, 0.0, 0.0)),
    "palm": ((0.0, -1.0, 0.0), (-1.0, 0.0, 0.0)),
    "thumb side": ((0.2, 0.3, 1.0), (0.0, 1.0, 0.0)),
}


def hand_contact_sheet(hand, seed: int = 0, n_poses: int = 6, tile: int = 200) -> Image.Image:
    """Render the hand model: the rest pose from three views, +-2 units of each shape mode,
    and random plausible poses (back and palm views).

    Args:
        hand: a :class:`chord.hand.HandModel`.
        seed: seed of the sampled poses.
        n_poses: number of sampled poses.
        tile: tile size in pixels.
    Returns:
        PIL image of the sheet.
    """
    from chord.hand.limits import joint_limits, sample_plausible_poses

    faces = hand.faces.cpu().numpy()
    tiles, labels = [], []

    def add(vertices: torch.Tensor, view: str, label: str) -> None:
        v = vertices.detach().cpu().double().numpy()
        direction, up = HAND_VIEWS[view]
        T, K = view_camera(v, np.array(direction), np.array(up), tile)
        tiles.append(shade_mesh(v, faces, T, K, tile, tile))
        labels.append(label)

    with torch.no_grad():
        rest = hand().vertices[0]
        for view in HAND_VIEWS:
            add(rest, view, f"rest, {view}")
        names = hand.shape_mode_names or tuple(f"beta{k}" for k in range(hand.num_betas))
        for k, name in enumerate(names):
            for sign in (-2.0, 2.0):
                shape = torch.zeros(1, hand.num_betas)
                shape[0, k] = sign
                add(hand(shape=shape).vertices[0], "back", f"{name} {sign:+.0f}")
        limits = joint_limits(hand)
        g = torch.Generator().manual_seed(seed)
        poses = sample_plausible_poses(n_poses, limits, generator=g, random_root=False)
        for i in range(n_poses):
            out = hand.articulate(poses[i : i + 1]).vertices[0]
            add(out, "thumb side", f"pose {i} side")
            add(out, "palm", f"pose {i} palm")
    return grid_image(tiles, labels, columns=6)


# Default 3/4 view of an object in its canonical frame (+y up): front-right-above.
OBJECT_VIEW = ((1.0, 0.9, 1.6), (0.0, 1.0, 0.0))
# Per-category view directions where the default hides the shape (a knife is seen edge-on).
CATEGORY_VIEWS = {"knife": (0.35, 0.7, 1.0)}
OBJECT_COLOR = (0.55, 0.70, 0.88)
HAND_COLOR = (0.87, 0.68, 0.58)


def join_parts(parts: list[tuple[np.ndarray, np.ndarray, tuple[float, float, float]]]):
    """Several (vertices, faces, RGB) meshes as one: vertices (V,3), faces (F,3), per-face colours (F,3)."""
    vertices, faces, colors, offset = [], [], [], 0
    for v, f, c in parts:
        vertices.append(np.asarray(v, float))
        faces.append(np.asarray(f, np.int64) + offset)
        colors.append(np.tile(np.asarray(c, float), (len(f), 1)))
        offset += len(v)
    return np.concatenate(vertices), np.concatenate(faces), np.concatenate(colors)


def render_meshes(
    parts: list[tuple[np.ndarray, np.ndarray, tuple[float, float, float]]],
    direction=OBJECT_VIEW[0],
    up=OBJECT_VIEW[1],
    tile: int = 200,
    frame: np.ndarray | None = None,
) -> np.ndarray:
    """Shade several meshes together, framed from ``direction``.

    Args:
        parts: list of (vertices (V,3), faces (F,3), RGB colour in [0,1]) in one world frame.
        direction: (3,) from the scene centre towards the eye; up: (3,) world up.
        frame: (N,3) points to frame instead of the meshes' own (renders that share a camera).
    Returns:
        (tile, tile, 3) uint8 image.
    """
    v, f, colors = join_parts(parts)
    T, K = view_camera(v if frame is None else frame, np.asarray(direction, float), np.asarray(up, float), tile)
    return shade_mesh(v, f, T, K, tile, tile, face_colors=colors)


def object_contact_sheet(instances, tile: int = 200, columns: int = 8) -> Image.Image:
    """One tile per :class:`chord.objects.ObjectInstance`, 3/4 view, labelled with seed and styles."""
    tiles, labels = [], []
    for inst in instances:
        direction = CATEGORY_VIEWS.get(inst.category, OBJECT_VIEW[0])
        tiles.append(render_meshes([(inst.mesh.vertices, inst.mesh.faces, OBJECT_COLOR)], direction, tile=tile))
        styles = "/".join(str(v) for k, v in inst.params.items() if k.endswith("style"))
        ext = "x".join(f"{e * 100:.0f}" for e in inst.mesh.extents)
        labels.append(f"#{inst.seed} {styles} {ext}cm")
    return grid_image(tiles, labels, columns=min(columns, len(tiles)))


GRASP_VIEWS = ((1.0, 0.9, 1.6), (-1.0, 0.5, -1.2))


def grasp_contact_sheet(items, hand_faces: np.ndarray, tile: int = 220, names: list[str] | None = None,
                        notes: list[str] | None = None) -> Image.Image:
    """Two views (front-right and back-left) of each grasp: object blue, hand skin-coloured.

    Args:
        items: list of (:class:`chord.objects.ObjectInstance`, :class:`chord.grasp.GraspResult`).
        hand_faces: (F,3) hand triangles.
        names: per grasp, the first view's label (default ``#seed template``).
        notes: per grasp, appended to the second view's label (e.g. the simulation displacement).
    """
    tiles, labels = [], []
    for i, (inst, grasp) in enumerate(items):
        parts = [(inst.mesh.vertices, inst.mesh.faces, OBJECT_COLOR), (grasp.vertices, hand_faces, HAND_COLOR)]
        q = grasp.quality
        for k, direction in enumerate(GRASP_VIEWS):
            tiles.append(render_meshes(parts, direction=direction, tile=tile))
            labels.append((names[i] if names else f"#{inst.seed} {grasp.template}") if k == 0 else
                          f"PD {q.penetration_depth_mm:.1f}mm IV {q.intersection_volume_cm3:.1f} n{q.n_contact_fingers}"
                          + (f" {notes[i]}" if notes else ""))
    return grid_image(tiles, labels, columns=min(6, len(tiles)))


def prior_sheet(rows: list[tuple[str, list[tuple[str, np.ndarray, np.ndarray]]]], tile: int = 200) -> Image.Image:
    """Priors side by side: one row per category, one tile per method.

    Args:
        rows: ``[(category, [(label, vertices (V,3), faces (F,3)), ...]), ...]``, canonical frame;
            a tile whose mesh is empty (no vertices) is left blank.
    """
    tiles, labels = [], []
    columns = max(len(items) for _, items in rows)
    for category, items in rows:
        direction = CATEGORY_VIEWS.get(category, OBJECT_VIEW[0])
        for label, v, f in items:
            if len(v) and len(f):
                tiles.append(render_meshes([(v, f, OBJECT_COLOR)], direction, tile=tile))
            else:
                tiles.append(np.full((tile, tile, 3), 255, np.uint8))
            labels.append(f"{category}: {label}")
        for _ in range(columns - len(items)):
            tiles.append(np.full((tile, tile, 3), 255, np.uint8))
            labels.append("")
    return grid_image(tiles, labels, columns)
