"""Mugs: a revolved body with a real cavity (open top) and a handle on the +x side.

Styles: body ``straight`` / ``tapered`` (narrower foot) / ``bulged`` (belly); handle ``C``
(round arc), ``D`` (squarish loop), ``ring`` (a small loop high on the body, espresso-cup
style). Every handle is attached to the wall, so a mug has genus 1. Sizes: outer diameter
6.6-10 cm, height 6.5-12 cm, wall 3-6 mm, bottom 4-9 mm.
"""

from __future__ import annotations

import numpy as np

from chord.objects import build as B

BODY_STYLES = ("straight", "tapered", "bulged")
HANDLE_STYLES = ("C", "D", "ring")


def _outer_radius(style: str, radius: float, params: dict):
    """Outer wall radius as a function of the relative height u in [0, 1]."""
    if style == "straight":
        return lambda u: np.full_like(np.asarray(u, float), radius)
    if style == "tapered":
        foot = radius * params["foot_ratio"]
        return lambda u: foot + (radius - foot) * np.asarray(u, float)
    # bulged: quadratic Bezier from the foot through the belly (at u = 0.5) to the mouth;
    # foot and mouth share one ratio, so the belly is centred
    foot, belly, mouth = (radius * params[k] for k in ("mouth_ratio", "belly_ratio", "mouth_ratio"))
    ctrl = 2 * belly - 0.5 * (foot + mouth)
    return lambda u: (1 - np.asarray(u)) ** 2 * foot + 2 * np.asarray(u) * (1 - np.asarray(u)) * ctrl + np.asarray(u) ** 2 * mouth


def build(rng: np.random.Generator):
    body_style = str(rng.choice(BODY_STYLES))
    handle_style = str(rng.choice(HANDLE_STYLES))
    radius = rng.uniform(0.033, 0.046)
    height = rng.uniform(0.065, 0.115) if handle_style != "ring" else rng.uniform(0.065, 0.095)
    wall = rng.uniform(0.003, 0.006)
    bottom = rng.uniform(0.004, 0.009)
    params = {
        "body_style": body_style,
        "handle_style": handle_style,
        "radius": radius,
        "height": height,
        "wall": wall,
        "bottom": bottom,
        "foot_ratio": rng.uniform(0.70, 0.88),
        "belly_ratio": rng.uniform(1.06, 1.14),
        "mouth_ratio": rng.uniform(0.90, 0.97),
    }
    r_out = _outer_radius(body_style, radius, params)

    u = np.linspace(0.0, 1.0, 25)
    ro = r_out(u)
    chamfer = 0.0015
    theta = np.linspace(0.0, np.pi, 9)[1:-1]  # rounded rim joining the outer and inner wall
    rim = np.stack([ro[-1] - wall / 2 + wall / 2 * np.cos(theta), height + wall / 2 * np.sin(theta)], 1)
    inner_u = np.concatenate([u[u * height > bottom + 1e-4][::-1], [bottom / height]])
    profile = np.concatenate(
        [
            [[0.0, 0.0], [ro[0] - chamfer, 0.0], [r_out(chamfer / height), chamfer]],
            np.stack([ro[1:], u[1:] * height], 1),
            rim,
            np.stack([r_out(inner_u) - wall, inner_u * height], 1),
            [[0.0, bottom]],
        ]
    )
    body = B.lathe(profile)
    cavity_u = inner_u[::-1]
    cavity = B.lathe(
        np.concatenate(
            [[[0.0, bottom]], np.stack([r_out(cavity_u) - wall, cavity_u * height], 1),
             [[ro[-1] - wall, height + 0.02], [0.0, height + 0.02]]]
        )
    )

    # Handle, in the xz-symmetric plane z = 0, on the +x side.
    thickness = rng.uniform(0.0035, 0.0055)
    widen = rng.uniform(1.0, 1.5)  # handle cross-section is wider along z
    if handle_style == "ring":
        ring_r = rng.uniform(0.009, 0.014)
        y_c = height * rng.uniform(0.55, 0.72)
        x_wall = r_out(np.array([y_c / height]))[0]
        cx = x_wall + ring_r + thickness * 0.3
        s = np.linspace(0, 2 * np.pi, 25)
        path = np.stack([cx + ring_r * np.cos(s), y_c + ring_r * np.sin(s), 0 * s], 1)
        handle = B.tube(path, thickness)
        handle = B.union(handle, B.tube(np.array([[x_wall - wall / 2, y_c, 0], [cx - ring_r, y_c, 0]]), thickness * 1.1))
        reach, h_handle, y_top, y_bot = 2 * ring_r + thickness, 2 * ring_r, y_c + ring_r, y_c - ring_r
        x_outer = cx + ring_r
    else:
        y_top = height * rng.uniform(0.76, 0.9)
        h_handle = min(height * rng.uniform(0.5, 0.75), y_top - bottom - 0.005)
        y_bot = y_top - h_handle
        reach = rng.uniform(0.022, 0.038)
        s = np.linspace(0, np.pi, 21)
        power = 1.0 if handle_style == "C" else 0.35  # superellipse: D is squarer
        sx = np.sign(np.sin(s)) * np.abs(np.sin(s)) ** power
        sy = np.sign(np.cos(s)) * np.abs(np.cos(s)) ** power
        y_mid = (y_top + y_bot) / 2
        yy = y_mid + h_handle / 2 * sy
        x_wall = r_out(yy / height) - wall * 0.5
        path = np.stack([x_wall + (reach + wall * 0.5) * sx, yy, 0 * s], 1)
        handle = B.tube(path, thickness)
        y_c = y_mid
        x_outer = float(r_out(np.array([y_mid / height]))[0]) + reach
    handle = handle.scale((1.0, 1.0, widen))
    solid = B.union(body, handle) - cavity
    mesh = B.to_trimesh(solid)
    # Grasp stand-in: the same mug with its cavity filled (hands wrap mugs, they do not reach in).
    lid = np.array([[0.0, height + wall / 2]])
    proxy = B.to_trimesh(B.union(B.lathe(np.concatenate([profile[: 3 + len(u) - 1 + len(rim)], lid])), handle))
    params.update(handle_thickness=thickness, handle_widen=widen, handle_reach=reach, handle_height=h_handle)
    x_wall_c = float(r_out(np.array([y_c / height]))[0])
    anchors = {
        "body_axis_bottom": np.array([0.0, 0.0, 0.0]),
        "body_axis_top": np.array([0.0, height, 0.0]),
        "handle_center": np.array([x_wall_c + reach / 2 + thickness, (y_top + y_bot) / 2, 0.0]),
        "handle_outer": np.array([x_outer, (y_top + y_bot) / 2, 0.0]),
        "handle_top": np.array([x_wall_c + reach / 2, y_top, 0.0]),
        "handle_bottom": np.array([x_wall_c + reach / 2, y_bot, 0.0]),
    }
    params["body_radius_max"] = float(np.max(r_out(u)))
    return mesh, params, anchors, proxy
