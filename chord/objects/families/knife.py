"""Knives: a flat blade (extruded outline) on a rounded handle, along +x.

Frame: +x from the handle to the tip, +y the spine (the edge is at -y), +z the flat side.
Styles: blade ``chef`` (edge curving up to the tip), ``utility`` (straight edge, drop
point), ``santoku`` (spine curving down, straight edge), ``bread`` (straight, parallel
sides, round tip); handle ``oval`` or ``slab`` (rounded rectangle), with or without a
``bolster``. Sizes: blade 8-21 cm long, 1.5-5 cm wide, 2-3.5 mm thick; handle 9-13 cm.
"""

from __future__ import annotations

import numpy as np
from manifold3d import Manifold

from chord.objects import build as B

BLADE_STYLES = ("chef", "utility", "santoku", "bread")
HANDLE_STYLES = ("oval", "slab")


def _blade_outline(style: str, length: float, width: float, rng: np.random.Generator) -> np.ndarray:
    """(N,2) blade outline in xy: heel at x = 0, spine at y = 0, edge at y = -width."""
    s = np.linspace(0, 1, 24)
    if style == "chef":
        belly = rng.uniform(0.45, 0.65)  # where the edge starts curving up
        spine = np.where(s < 0.8, 0.0, -0.25 * width * ((s - 0.8) / 0.2) ** 2)
        edge = -width + width * np.clip((s - belly) / (1 - belly), 0, 1) ** 2 * 0.97 + 0.0
        tip = 0.0
    elif style == "utility":
        drop = rng.uniform(0.7, 0.85)
        spine = np.where(s < drop, 0.0, -0.6 * width * np.clip((s - drop) / (1 - drop), 0, 1) ** 1.5)
        edge = -width + width * 0.4 * np.clip((s - 0.85) / 0.15, 0, 1) ** 2
        tip = -0.6 * width
    elif style == "santoku":
        spine = -width * 0.95 * np.clip((s - 0.55) / 0.45, 0, 1) ** 2
        edge = -width + 0.05 * width * np.clip((s - 0.85) / 0.15, 0, 1)
        tip = -0.95 * width
    else:  # bread: parallel sides, round tip
        spine = np.zeros_like(s)
        edge = np.full_like(s, -width)
        tip = None
    x = s * length
    if tip is None:
        t = np.linspace(np.pi / 2, -np.pi / 2, 13)[1:-1]
        nose = np.stack([length + width / 2 * np.cos(t), -width / 2 + width / 2 * np.sin(t)], 1)
        return np.concatenate([np.stack([x, spine], 1), nose, np.stack([x, edge], 1)[::-1]])
    top = np.stack([x[:-1], spine[:-1]], 1)
    bottom = np.stack([x[:-1], edge[:-1]], 1)[::-1]
    return np.concatenate([top, [[length, tip]], bottom])


def build(rng: np.random.Generator):
    blade_style = str(rng.choice(BLADE_STYLES))
    handle_style = str(rng.choice(HANDLE_STYLES))
    bolster = bool(rng.random() < 0.5)
    blade_len = rng.uniform(0.08, 0.21)
    blade_w = {"chef": rng.uniform(0.032, 0.05), "utility": rng.uniform(0.015, 0.028),
               "santoku": rng.uniform(0.035, 0.05), "bread": rng.uniform(0.022, 0.032)}[blade_style]
    blade_t = rng.uniform(0.002, 0.0035)
    handle_len = rng.uniform(0.09, 0.13)
    handle_h = rng.uniform(0.018, 0.026)
    handle_t = rng.uniform(0.012, 0.02)

    outline = _blade_outline(blade_style, blade_len, blade_w, rng)
    # The spine sits a little above the handle's top so the handle centre is near the spine.
    spine_y = handle_h / 2 - 0.002
    blade = B.extrude_z(outline + np.array([0.0, spine_y]), blade_t)
    tang = B.rounded_box((0.02, handle_h * 0.7, blade_t), 0.0005, center=(-0.008, 0.0, 0.0), segments=6)
    if handle_style == "oval":
        butt = B.ellipsoid((-handle_len + handle_h * 0.55, 0, 0), (handle_h * 0.6, handle_h * 0.55, handle_t * 0.55))
        neck = B.ellipsoid((-0.012, 0, 0), (0.012, handle_h * 0.47, handle_t * 0.47))
        mid = B.ellipsoid((-handle_len * 0.5, 0, 0), (handle_len * 0.3, handle_h * 0.5, handle_t * 0.5))
        handle = Manifold.batch_hull([butt, neck, mid])
    else:
        handle = B.rounded_box((handle_len, handle_h, handle_t), min(0.005, handle_t * 0.45),
                               center=(-handle_len / 2, 0, 0), segments=12)
    parts = [blade, tang, handle]
    if bolster:
        parts.append(B.rounded_box((0.008, handle_h * 1.05, handle_t * 1.1), 0.003, center=(-0.002, 0, 0), segments=10))
    mesh = B.to_trimesh(B.union(*parts))
    params = {
        "blade_style": blade_style,
        "handle_style": handle_style,
        "bolster": bolster,
        "blade_length": blade_len,
        "blade_width": blade_w,
        "blade_thickness": blade_t,
        "handle_length": handle_len,
        "handle_height": handle_h,
        "handle_thickness": handle_t,
    }
    anchors = {
        "handle_center": np.array([-handle_len / 2, 0.0, 0.0]),
        "handle_butt": np.array([-handle_len, 0.0, 0.0]),
        "handle_front": np.array([0.0, 0.0, 0.0]),
        "blade_center": np.array([blade_len / 2, spine_y - blade_w / 2, 0.0]),
    }
    return mesh, params, anchors
