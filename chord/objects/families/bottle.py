"""Bottles: one revolved profile (solid), so every instance is symmetric about +y.

Styles: shoulder ``round`` (quarter-ellipse), ``conical`` (straight taper), ``long``
(wine-bottle S-curve); body ``straight`` or ``waisted`` (label recess / grip waist); cap
``flat`` or ``dome``. Sizes: height 14-32 cm, diameter 5-9.5 cm.
"""

from __future__ import annotations

import numpy as np

from chord.objects import build as B

SHOULDER_STYLES = ("round", "conical", "long")
BODY_STYLES = ("straight", "waisted")
CAP_STYLES = ("flat", "dome")


def build(rng: np.random.Generator):
    shoulder_style = str(rng.choice(SHOULDER_STYLES))
    body_style = str(rng.choice(BODY_STYLES))
    cap_style = str(rng.choice(CAP_STYLES))
    radius = rng.uniform(0.025, 0.045)
    height = rng.uniform(0.14, 0.30)
    neck_r = rng.uniform(0.011, min(0.018, radius * 0.6))
    cap_r = neck_r + rng.uniform(0.001, 0.004)
    cap_h = rng.uniform(0.012, 0.028)
    neck_h = rng.uniform(0.008, 0.045)
    shoulder_h = {"round": rng.uniform(0.6, 1.2), "conical": rng.uniform(0.8, 1.6), "long": rng.uniform(1.6, 2.6)}[
        shoulder_style
    ] * (radius - neck_r)
    body_h = height - cap_h - neck_h - shoulder_h
    base_round = rng.uniform(0.002, 0.008)
    waist_depth = rng.uniform(0.002, 0.006) if body_style == "waisted" else 0.0
    waist_at = rng.uniform(0.4, 0.6)

    pts = [[0.0, 0.0]]
    pts += B.base_fillet(radius, base_round)
    yb = np.linspace(base_round, body_h, 16)[1:]
    waist = waist_depth * np.exp(-(((yb / body_h - waist_at) / 0.17) ** 2))
    pts += [[radius - w, y] for w, y in zip(waist, yb, strict=True)]
    s = np.linspace(0, 1, 13)[1:]
    if shoulder_style == "round":
        r_sh = neck_r + (radius - neck_r) * np.cos(s * np.pi / 2)
        y_sh = body_h + shoulder_h * np.sin(s * np.pi / 2)
    elif shoulder_style == "conical":
        r_sh = radius - (radius - neck_r) * s
        y_sh = body_h + shoulder_h * s
    else:  # smooth S curve (cosine ease), wine-bottle like
        r_sh = neck_r + (radius - neck_r) * 0.5 * (1 + np.cos(np.pi * s))
        y_sh = body_h + shoulder_h * s
    pts += np.stack([r_sh, y_sh], 1).tolist()
    y_neck = body_h + shoulder_h + neck_h
    pts += [[neck_r, y_neck], [cap_r, y_neck]]
    if cap_style == "flat":
        e = min(0.002, cap_h / 3)
        pts += [[cap_r, y_neck + cap_h - e], [cap_r - e, y_neck + cap_h], [0.0, y_neck + cap_h]]
    else:
        dome = min(cap_r * 0.6, cap_h * 0.5)
        t = np.linspace(0, np.pi / 2, 8)
        pts += [[cap_r, y_neck + cap_h - dome]]
        pts += [[cap_r * np.cos(v), y_neck + cap_h - dome + dome * np.sin(v)] for v in t[1:-1]]
        pts += [[0.0, y_neck + cap_h]]
    mesh = B.to_trimesh(B.lathe(np.array(pts)))
    params = {
        "shoulder_style": shoulder_style,
        "body_style": body_style,
        "cap_style": cap_style,
        "radius": radius,
        "height": height,
        "body_height": body_h,
        "shoulder_height": shoulder_h,
        "neck_radius": neck_r,
        "neck_height": neck_h,
        "cap_radius": cap_r,
        "cap_height": cap_h,
        "waist_depth": waist_depth,
    }
    anchors = {
        "body_center": np.array([0.0, body_h * 0.5, 0.0]),
        "body_top": np.array([0.0, body_h, 0.0]),
        "cap_center": np.array([0.0, y_neck + cap_h * 0.5, 0.0]),
        "cap_top": np.array([0.0, y_neck + cap_h, 0.0]),
    }
    return mesh, params, anchors
