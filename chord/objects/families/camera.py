"""Cameras: a rounded body, a lens barrel towards +z, a hand grip at -x, a shutter button
on top of the grip and (for some styles) a viewfinder hump.

Frame: +y up, lens towards +z; the user holds it from behind (looking along +z), so the
grip is on their right, at -x. Styles: ``dslr`` (deep body, big grip, hump, long lens),
``mirrorless`` (flatter, small hump, shorter lens), ``compact`` (thin, small grip bump,
short lens, no hump). Lens: ``plain`` or ``stepped`` barrel.
"""

from __future__ import annotations

import numpy as np
from manifold3d import Manifold

from chord.objects import build as B

STYLES = ("dslr", "mirrorless", "compact")
LENS_STYLES = ("plain", "stepped")


def build(rng: np.random.Generator):
    style = str(rng.choice(STYLES))
    lens_style = str(rng.choice(LENS_STYLES))
    if style == "dslr":
        w, h, d = rng.uniform(0.12, 0.15), rng.uniform(0.075, 0.095), rng.uniform(0.045, 0.065)
        grip_d, lens_r, lens_l, hump_h = rng.uniform(0.018, 0.028), rng.uniform(0.03, 0.038), rng.uniform(0.04, 0.09), \
            rng.uniform(0.014, 0.024)
    elif style == "mirrorless":
        w, h, d = rng.uniform(0.11, 0.135), rng.uniform(0.065, 0.08), rng.uniform(0.032, 0.045)
        grip_d, lens_r, lens_l, hump_h = rng.uniform(0.012, 0.022), rng.uniform(0.025, 0.032), rng.uniform(0.03, 0.06), \
            rng.uniform(0.008, 0.016)
    else:
        w, h, d = rng.uniform(0.09, 0.115), rng.uniform(0.052, 0.068), rng.uniform(0.025, 0.034)
        grip_d, lens_r, lens_l, hump_h = rng.uniform(0.004, 0.01), rng.uniform(0.016, 0.022), rng.uniform(0.01, 0.03), 0.0
    corner = min(rng.uniform(0.004, 0.012), d * 0.35)
    body = B.rounded_box((w, h, d), corner, segments=16)
    # Lens centre: slightly towards +x (away from the grip), a little below the body centre.
    lens_x = rng.uniform(0.0, 0.12) * w
    lens_y = -rng.uniform(0.0, 0.08) * h
    lens_r = min(lens_r, 0.47 * h)
    z0 = d / 2 - 0.002
    lens = B.cylinder((lens_x, lens_y, z0), (lens_x, lens_y, z0 + lens_l), lens_r)
    if lens_style == "stepped":
        r2 = lens_r * rng.uniform(0.8, 0.9)
        lens = B.union(B.cylinder((lens_x, lens_y, z0), (lens_x, lens_y, z0 + lens_l * 0.45), lens_r * 1.05),
                       B.cylinder((lens_x, lens_y, z0), (lens_x, lens_y, z0 + lens_l), r2))
    # Grip: a rounded vertical block on the front, at -x.
    grip_w = min(w * rng.uniform(0.2, 0.28), w / 2 - lens_r + lens_x - 0.002)
    grip_c = np.array([-w / 2 + grip_w / 2, -0.0, d / 2])
    grip = B.rounded_box((grip_w, h * 0.97, grip_d * 2 + 0.004), min(grip_w * 0.45, grip_d + 0.002, 0.02),
                         center=grip_c, segments=16)
    parts = [body, lens, grip]
    top = h / 2
    if hump_h > 0:
        base_w, top_w, hump_d = lens_r * 2.0, lens_r * 1.2, d * 0.75
        hx = lens_x
        hump = Manifold.batch_hull([
            B.rounded_box((base_w, 0.004, hump_d), 0.0015, center=(hx, top - 0.003, 0.0), segments=6),
            B.rounded_box((top_w, 0.004, hump_d * 0.8), 0.0015, center=(hx, top + hump_h - 0.002, -d * 0.05), segments=6),
        ])
        parts.append(hump)
    shutter_c = np.array([grip_c[0], top, d * 0.15 + grip_d * 0.5])
    shutter_r = rng.uniform(0.004, 0.006)
    parts.append(B.cylinder(shutter_c - np.array([0, 0.002, 0]), shutter_c + np.array([0, 0.004, 0]), shutter_r, segments=24))
    mesh = B.to_trimesh(B.union(*parts))
    params = {
        "style": style,
        "lens_style": lens_style,
        "body_width": w,
        "body_height": h,
        "body_depth": d,
        "grip_depth": grip_d,
        "lens_radius": lens_r,
        "lens_length": lens_l,
        "hump_height": hump_h,
    }
    anchors = {
        "grip_center": grip_c + np.array([0.0, 0.0, grip_d]),
        "shutter": shutter_c + np.array([0.0, 0.004, 0.0]),
        "body_center": np.zeros(3),
        "lens_center": np.array([lens_x, lens_y, z0 + lens_l / 2]),
    }
    return mesh, params, anchors
