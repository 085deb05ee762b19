"""Trigger sprayers: a bottle, a screw collar, a sprayer head reaching towards +x with a
nozzle at its front, and a trigger hanging under the head's front.

Frame: +y up, nozzle towards +x. Styles: bottle ``round`` or ``oval`` (elliptic section,
narrower along z); head ``boxy`` or ``sleek`` (tapered nose); trigger ``straight`` or
``curved``. Sizes: total height 19-32 cm, bottle 7-11 cm wide.
"""

from __future__ import annotations

import numpy as np
from manifold3d import Manifold

from chord.objects import build as B

BOTTLE_STYLES = ("round", "oval")
HEAD_STYLES = ("boxy", "sleek")
TRIGGER_STYLES = ("straight", "curved")


def build(rng: np.random.Generator):
    bottle_style = str(rng.choice(BOTTLE_STYLES))
    head_style = str(rng.choice(HEAD_STYLES))
    trigger_style = str(rng.choice(TRIGGER_STYLES))
    radius = rng.uniform(0.035, 0.052)
    height = rng.uniform(0.12, 0.2)
    shoulder = rng.uniform(0.02, 0.04)
    neck_r = rng.uniform(0.013, 0.017)
    depth_ratio = rng.uniform(0.6, 0.8) if bottle_style == "oval" else 1.0
    base_round = rng.uniform(0.004, 0.01)

    pts = [[0.0, 0.0]]
    pts += B.base_fillet(radius, base_round)
    y_body = height - shoulder
    pts += [[radius, y_body]]
    s = np.linspace(0, 1, 10)[1:]
    pts += np.stack([neck_r + (radius - neck_r) * np.cos(s * np.pi / 2), y_body + shoulder * np.sin(s * np.pi / 2)], 1).tolist()
    pts += [[neck_r, height + 0.01], [0.0, height + 0.01]]
    bottle = B.lathe(np.array(pts)).scale((1.0, 1.0, depth_ratio))

    collar_r = neck_r + rng.uniform(0.003, 0.006)
    collar_h = rng.uniform(0.014, 0.022)
    y0 = height + 0.005
    collar = B.cylinder((0, y0, 0), (0, y0 + collar_h, 0), collar_r)
    # Head: from above the collar, reaching forward (+x) to the nozzle.
    head_h = rng.uniform(0.035, 0.055)
    head_len = rng.uniform(0.06, 0.09)
    head_w = rng.uniform(0.024, 0.034)
    yh = y0 + collar_h
    back = B.rounded_box((0.035, head_h, head_w), 0.006, center=(-0.005, yh + head_h / 2 - 0.003, 0), segments=12)
    nose_h = head_h * (0.55 if head_style == "sleek" else 0.85)
    nose_w = head_w * (0.7 if head_style == "sleek" else 0.95)
    nose_x = head_len - 0.01
    nose = B.rounded_box((0.02, nose_h, nose_w), 0.004, center=(nose_x, yh + head_h - nose_h / 2 - 0.002, 0), segments=12)
    head = Manifold.batch_hull([back, nose])
    nozzle_y = yh + head_h - nose_h / 2 - 0.002
    nozzle_l = rng.uniform(0.006, 0.014)
    nozzle = B.rounded_box((nozzle_l + 0.004, nose_h * 0.6, nose_w * 0.8), 0.002,
                           center=(nose_x + 0.01 + nozzle_l / 2, nozzle_y, 0), segments=8)
    # Trigger: an extruded plate under the head's front, thickness along z.
    trig_len = rng.uniform(0.035, 0.055)
    trig_t = rng.uniform(0.012, 0.018)
    trig_x = nose_x - rng.uniform(0.0, 0.012)
    top_y = yh + head_h - nose_h - 0.002 + 0.004  # 4 mm into the nose, so the trigger is attached
    bend = 0.012 if trigger_style == "curved" else 0.004
    u = np.linspace(0, 1, 12)
    front = np.stack([trig_x + 0.006 - bend * np.sin(np.pi * u * 0.9) - 0.01 * u, top_y - trig_len * u], 1)
    back_edge = front[::-1] - np.array([0.011, 0.0])
    outline = np.concatenate([front, back_edge])
    trigger = B.extrude_z(outline, trig_t)
    mesh = B.to_trimesh(B.union(bottle, collar, head, nozzle, trigger))
    params = {
        "bottle_style": bottle_style,
        "head_style": head_style,
        "trigger_style": trigger_style,
        "bottle_radius": radius,
        "bottle_depth_ratio": depth_ratio,
        "bottle_height": height,
        "neck_radius": neck_r,
        "collar_radius": collar_r,
        "head_height": head_h,
        "head_length": head_len,
        "trigger_length": trig_len,
    }
    anchors = {
        "bottle_center": np.array([0.0, height * 0.5, 0.0]),
        "neck_center": np.array([0.0, y0 + collar_h * 0.5, 0.0]),
        "trigger_center": np.array([trig_x - 0.01, top_y - trig_len * 0.5, 0.0]),
        "head_center": np.array([head_len * 0.4, yh + head_h * 0.5, 0.0]),
        "nozzle": np.array([nose_x + 0.01 + nozzle_l, nozzle_y, 0.0]),
    }
    return mesh, params, anchors
