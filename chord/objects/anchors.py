"""Grasp anchors estimated from the geometry of a mesh in its category's canonical frame.

The grasp templates (:mod:`chord.grasp.templates`) place the hand from named anchor points
and a few size parameters that the procedural generators record. An imported mesh has
neither, so :func:`estimate_anchors` measures them from the surface, per category:

=============== ==========================================================================
knife           handle vs blade from the thickness (z extent) profile along +x: the handle
                is the thick run from the butt; its centre, length and thickness
bottle          body vs neck from the radius profile along +y: body radius and height, cap
                radius, centre and top
box             the three side lengths; a note if even the shortest side is wider than a
                hand spans
mug             the body axis and radius from horizontal slices, the handle as the surface
                outside the body on the +x side (centre, outer bar, top, bottom, tube
                radius), and a grasp stand-in with the cavity filled (a solid of revolution
                of the body's profile joined to the mesh)
camera          body width, height and depth on the grip side (-x), the shutter as the
                highest surface point above the grip
trigger_sprayer the bottle axis and radius from the lower half, the collar (neck) radius as
                the narrowest back-side radius below the head, the trigger as the lowest part
                of what reaches out in front (+x) of the neck
=============== ==========================================================================

Every estimate checks what it relies on (a thick handle and a thin blade, a neck narrower
than the body, a handle outside the mug's body...). When a check fails the estimate says why
in ``notes`` and returns no anchors: :func:`chord.grasp.templates.choose_template` then falls
back to the generic wrap. Lengths are metres, points (3,) in the canonical frame.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import trimesh

from chord.objects.categories import ObjectInstance, get_category
from chord.objects.sdf import sample_surface_points

N_SURFACE_POINTS = 30_000
"""Surface samples the profiles are measured on."""
HAND_SPAN_M = 0.11
"""Widest side a hand closes around in a box side grasp (thumb tip to finger tips, adult)."""


class AnchorError(ValueError):
    """The geometry does not show what the category's templates need (the message says what)."""


@dataclass
class AnchorEstimate:
    """What :func:`estimate_anchors` measured.

    Attributes:
        params: the template parameters (e.g. ``handle_thickness``), metres; empty on failure.
        anchors: named (3,) points, canonical frame (m); empty on failure.
        proxy: a closed grasp stand-in (the mug with its cavity filled) or None.
        notes: one line per finding or failure, for reports.
        ok: whether the category's templates can be used.
    """

    params: dict = field(default_factory=dict)
    anchors: dict[str, np.ndarray] = field(default_factory=dict)
    proxy: trimesh.Trimesh | None = None
    notes: list[str] = field(default_factory=list)
    ok: bool = False


def _points(mesh: trimesh.Trimesh, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng([int(seed), 11])
    return sample_surface_points(np.asarray(mesh.vertices, float), np.asarray(mesh.faces), N_SURFACE_POINTS, rng)


def profile(coord: np.ndarray, values: np.ndarray, n_bins: int, reduce) -> tuple[np.ndarray, np.ndarray]:
    """Per-bin ``reduce(values in bin)`` over ``n_bins`` equal bins of ``coord``'s range; returns
    (bin centres (n,), values (n,), NaN for empty bins)."""
    lo, hi = float(coord.min()), float(coord.max())
    edges = np.linspace(lo, hi, n_bins + 1)
    idx = np.clip(np.searchsorted(edges, coord, side="right") - 1, 0, n_bins - 1)
    out = np.full(n_bins, np.nan)
    for b in range(n_bins):
        v = values[idx == b]
        if len(v):
            out[b] = reduce(v)
    return (edges[:-1] + edges[1:]) / 2, out


def _run_from_start(mask: np.ndarray) -> int:
    """Length of the leading run of True in ``mask``."""
    off = np.flatnonzero(~mask)
    return int(off[0]) if len(off) else len(mask)


def knife_handle_bins(thickness: np.ndarray) -> int | None:
    """Bins from the butt (index 0) to the handle's front, given the (n,) z thickness profile along
    +x: the handle runs while thicker than 2.2x the blade (the median of the front 30%); None
    when no bin near the butt is that thick."""
    blade = float(np.median(thickness[-int(0.3 * len(thickness)):]))
    near_butt = thickness[: int(0.4 * len(thickness))] > 2.2 * blade
    if not near_butt.any():
        return None
    start = int(np.argmax(near_butt))
    return start + _run_from_start(thickness[start:] > 2.2 * blade)


def knife_anchors(mesh: trimesh.Trimesh, pts: np.ndarray) -> AnchorEstimate:
    """Handle from the butt (-x) while the z thickness stays above 2.2x the blade's."""
    centres, thick = profile(pts[:, 0], pts[:, 2], 40, np.ptp)
    thick = np.nan_to_num(thick)
    blade = float(np.median(thick[-12:]))
    n = knife_handle_bins(thick)
    if n is None:
        raise AnchorError(f"no handle thicker than the blade (thickest near the butt {np.max(thick[:16]) * 1000:.1f} "
                          f"mm, blade {blade * 1000:.1f} mm)")
    start = int(np.argmax(thick > 2.2 * blade))
    step = centres[1] - centres[0]
    x0, x1 = float(pts[:, 0].min()), float(centres[n - 1] + step / 2)
    inside = pts[(pts[:, 0] >= x0) & (pts[:, 0] <= x1)]
    length = x1 - x0
    if length < 0.04:
        raise AnchorError(f"the handle found is only {length * 100:.1f} cm long")
    y_mid = float((inside[:, 1].min() + inside[:, 1].max()) / 2)
    thickness = float(np.median(thick[start:n]))
    c = np.array([(x0 + x1) / 2, y_mid, 0.0])
    return AnchorEstimate(
        params={"handle_length": length, "handle_thickness": thickness,
                "handle_height": float(np.ptp(inside[:, 1])), "blade_thickness": blade},
        anchors={"handle_center": c, "handle_butt": np.array([x0, y_mid, 0.0]),
                 "handle_front": np.array([x1, y_mid, 0.0])},
        notes=[f"knife: handle {length * 100:.1f} cm long, {thickness * 1000:.0f} mm thick; "
               f"blade {blade * 1000:.1f} mm thick"], ok=True)


def bottle_anchors(mesh: trimesh.Trimesh, pts: np.ndarray) -> AnchorEstimate:
    """Body: the run from the bottom with radius above 85% of the largest; cap: the top run
    within 1.25x the top radius."""
    r = np.linalg.norm(pts[:, [0, 2]], axis=1)
    centres, radius = profile(pts[:, 1], r, 48, np.max)
    radius = np.nan_to_num(radius)
    r_max = float(radius.max())
    body = int(np.flatnonzero(radius > 0.85 * r_max).max()) + 1  # a waist may dip below in between
    y0, y1 = float(pts[:, 1].min()), float(pts[:, 1].max())
    step = centres[1] - centres[0]
    body_h = float(centres[body - 1] + step / 2 - y0)
    cap_r = float(np.median(radius[-3:]))
    if not cap_r < 0.7 * r_max:
        raise AnchorError(f"no neck: the top is {cap_r * 1000:.0f} mm in radius, the body {r_max * 1000:.0f} mm")
    top_down = radius[::-1][1:]
    cap_n = _run_from_start((top_down <= 1.25 * cap_r) & (top_down >= 0.92 * cap_r)) + 1  # to the neck or shoulder
    cap_h = float(min(cap_n * step, 0.5 * (y1 - y0)))
    return AnchorEstimate(
        params={"radius": r_max, "body_height": body_h, "cap_radius": cap_r, "cap_height": cap_h, "height": y1 - y0},
        anchors={"body_center": np.array([0.0, y0 + body_h / 2, 0.0]), "body_top": np.array([0.0, y0 + body_h, 0.0]),
                 "cap_center": np.array([0.0, y1 - cap_h / 2, 0.0]), "cap_top": np.array([0.0, y1, 0.0])},
        notes=[f"bottle: body {r_max * 2000:.0f} mm wide, {body_h * 100:.1f} cm high; cap {cap_r * 2000:.0f} mm wide"],
        ok=True)


def box_anchors(mesh: trimesh.Trimesh, pts: np.ndarray) -> AnchorEstimate:
    """Side lengths from the extents (x middle, y longest, z shortest in the canonical frame)."""
    x, y, z = (float(e) for e in np.ptp(pts, axis=0))
    notes = [f"box: {x * 100:.1f} x {y * 100:.1f} x {z * 100:.1f} cm"]
    if z > HAND_SPAN_M:
        notes.append(f"box: even its thinnest side ({z * 100:.1f} cm) is wider than a hand spans "
                     f"({HAND_SPAN_M * 100:.0f} cm): the side grasp may not close")
    return AnchorEstimate(params={"size_x": x, "size_y": y, "size_z": z}, anchors={"center": np.zeros(3)},
                          notes=notes, ok=True)


def _cavity_filled(mesh: trimesh.Trimesh, x_axis: float, ys: np.ndarray, radii: np.ndarray) -> trimesh.Trimesh:
    """The mug joined to a solid of revolution of its body's (radius, y) profile: no cavity."""
    from manifold3d import Manifold, Mesh

    from chord.objects import build as B

    profile = np.concatenate([[[0.0, ys[0]]], np.stack([radii * 0.97, ys], 1), [[0.0, ys[-1]]]])
    plug = B.lathe(profile).translate((x_axis, 0.0, 0.0))
    body = Manifold(Mesh(vert_properties=np.asarray(mesh.vertices, np.float32),
                         tri_verts=np.asarray(mesh.faces, np.uint32)))
    if body.status().name != "NoError":
        raise AnchorError(f"the mug mesh is not a closed solid ({body.status().name}): its cavity cannot be filled")
    return B.to_trimesh(B.union(body, plug))


def mug_anchors(mesh: trimesh.Trimesh, pts: np.ndarray) -> AnchorEstimate:
    """Body radius per height from the z extent of each slice (the handle is narrower than the
    body along z), the axis at ``x_min + radius``; the handle: points > 3 mm outside the body on +x.
    Its outer, top and bottom anchors are on the tube's centreline (the surface's extremes less the
    tube radius), as :mod:`chord.objects.families.mug` records them."""
    y0, y1 = float(pts[:, 1].min()), float(pts[:, 1].max())
    centres, half_z = profile(pts[:, 1], pts[:, 2], 24, lambda v: np.ptp(v) / 2)
    _, x_min = profile(pts[:, 1], pts[:, 0], 24, np.min)
    ok = np.isfinite(half_z)
    mid = ok & (centres > y0 + 0.3 * (y1 - y0)) & (centres < y0 + 0.7 * (y1 - y0))
    if not mid.any():
        raise AnchorError("too few surface points to measure the body")
    x_axis = float(np.median(x_min[mid] + half_z[mid]))
    r_at = np.interp(pts[:, 1], centres[ok], half_z[ok])
    handle = pts[(np.hypot(pts[:, 0] - x_axis, pts[:, 2]) > r_at + 0.003) & (pts[:, 0] > x_axis)]
    if len(handle) < 0.01 * len(pts):
        raise AnchorError("no handle outside the body on the +x side")
    hy0, hy1 = float(handle[:, 1].min()), float(handle[:, 1].max())
    cy = (hy0 + hy1) / 2
    x_outer = float(handle[:, 0].max())
    bar = handle[(np.abs(handle[:, 1] - cy) < 0.1 * (hy1 - hy0) + 0.002) & (handle[:, 0] > x_outer - 0.02)]
    thickness = float(np.clip((x_outer - bar[:, 0].min()) / 2, 0.003, 0.015)) if len(bar) else 0.006
    r_max = float(np.nanmax(half_z))
    hx = float(handle[:, 0].mean())
    est = AnchorEstimate(
        params={"body_radius_max": r_max, "handle_thickness": thickness, "height": y1 - y0},
        anchors={"body_axis_bottom": np.array([x_axis, y0, 0.0]), "body_axis_top": np.array([x_axis, y1, 0.0]),
                 # the handle's tube centreline, as the generator records it: its surface lies a tube radius out
                 "handle_center": np.array([hx, cy, 0.0]), "handle_outer": np.array([x_outer - thickness, cy, 0.0]),
                 "handle_top": np.array([hx, hy1 - thickness, 0.0]),
                 "handle_bottom": np.array([hx, hy0 + thickness, 0.0])},
        notes=[f"mug: body {r_max * 2000:.0f} mm wide, handle {(hy1 - hy0) * 100:.1f} cm high reaching "
               f"{(x_outer - x_axis - r_max) * 1000:.0f} mm out"], ok=True)
    try:
        ys = np.concatenate([[y0 + 0.001], centres[ok], [y1 - 0.001]])
        rs = np.concatenate([[half_z[ok][0]], half_z[ok], [half_z[ok][-1]]])
        est.proxy = _cavity_filled(mesh, x_axis, ys, rs)
        est.notes.append("mug: grasp stand-in with the cavity filled")
    except (AnchorError, ValueError) as e:
        est.notes.append(f"mug: {e}; the hand may reach into the cavity")
    return est


def camera_anchors(mesh: trimesh.Trimesh, pts: np.ndarray) -> AnchorEstimate:
    """Body size on the grip side (-x third); shutter = the top surface point above the grip."""
    x0, x1 = float(pts[:, 0].min()), float(pts[:, 0].max())
    w = x1 - x0
    grip = pts[pts[:, 0] < x0 + w / 3]
    top_zone = pts[(pts[:, 0] > x0 + 0.06 * w) & (pts[:, 0] < x0 + 0.22 * w)]
    if len(grip) < 100 or len(top_zone) < 100:
        raise AnchorError("too few surface points on the grip side")
    shutter = top_zone[int(np.argmax(top_zone[:, 1]))] + np.array([0.0, 0.004, 0.0])
    return AnchorEstimate(
        params={"body_width": w, "body_height": float(np.ptp(grip[:, 1])), "body_depth": float(np.ptp(grip[:, 2]))},
        anchors={"shutter": shutter, "body_center": np.zeros(3)},
        notes=[f"camera: {w * 100:.1f} cm wide; shutter at {np.round(shutter * 1000).astype(int).tolist()} mm"],
        ok=True)


def sprayer_anchors(mesh: trimesh.Trimesh, pts: np.ndarray) -> AnchorEstimate:
    """Bottle axis and radius from 15-45% of the height; collar = the narrowest back-side (-x)
    half-width between 45% and 85%; trigger = the lowest 40% of what reaches > 4 mm in front of
    the collar above the neck's bottom."""
    y0, y1 = float(pts[:, 1].min()), float(pts[:, 1].max())
    h = y1 - y0
    low = pts[(pts[:, 1] > y0 + 0.15 * h) & (pts[:, 1] < y0 + 0.45 * h)]
    x_axis = float((low[:, 0].min() + low[:, 0].max()) / 2)
    r_bottle = float(np.ptp(low[:, 0]) / 2)
    upper = pts[pts[:, 1] > y0 + 0.45 * h]
    centres, back = profile(upper[:, 1], x_axis - upper[:, 0], 24, np.max)
    neck = np.isfinite(back) & (centres < y0 + 0.85 * h)
    if not neck.any():
        raise AnchorError("no neck between the bottle and the head")
    collar = float(np.min(back[neck]))
    if collar > 0.8 * r_bottle:
        raise AnchorError(f"no neck narrower than the bottle (neck {collar * 2000:.0f} mm, bottle {r_bottle * 2000:.0f} mm)")
    neck_bottom = float(centres[neck & (back < 1.3 * collar)].min())
    front = upper[(upper[:, 1] > neck_bottom) & (upper[:, 0] > x_axis + collar + 0.004)]
    if len(front) < 0.005 * len(pts):
        raise AnchorError("no head reaching out in front (+x) of the neck")
    fy0, fy1 = float(front[:, 1].min()), float(front[:, 1].max())
    trigger = front[front[:, 1] < fy0 + 0.4 * (fy1 - fy0)].mean(0)
    trigger[2] = 0.0
    return AnchorEstimate(
        params={"collar_radius": collar, "bottle_radius": r_bottle},
        anchors={"trigger_center": trigger, "bottle_center": np.array([x_axis, y0 + 0.3 * h, 0.0])},
        notes=[f"trigger sprayer: bottle {r_bottle * 2000:.0f} mm wide, neck {collar * 2000:.0f} mm, trigger at "
               f"{np.round(trigger * 1000).astype(int).tolist()} mm"], ok=True)


ESTIMATORS = {"knife": knife_anchors, "bottle": bottle_anchors, "box": box_anchors, "mug": mug_anchors,
              "camera": camera_anchors, "trigger_sprayer": sprayer_anchors}


def estimate_anchors(mesh: trimesh.Trimesh, category: str, seed: int = 0) -> AnchorEstimate:
    """Measure the grasp anchors of ``mesh`` (canonical frame of ``category``, m).

    Returns:
        :class:`AnchorEstimate`; on failure ``ok`` is False, anchors are empty and ``notes``
        says why (the generic wrap is used then).
    """
    cat = get_category(category).name
    pts = _points(mesh, seed)
    try:
        return ESTIMATORS[cat](mesh, pts)
    except AnchorError as e:
        return AnchorEstimate(notes=[f"{cat}: {e}; using the generic wrap"])


def imported_instance(imported, seed: int = 0) -> ObjectInstance:
    """An :class:`ObjectInstance` of an :class:`~chord.objects.canonical.ImportedMesh`, with
    anchors estimated from its geometry (``params["anchor_notes"]`` says what was found)."""
    est = estimate_anchors(imported.mesh, imported.category, seed)
    params = {**est.params, "imported": True, "anchor_notes": est.notes}
    return ObjectInstance(imported.mesh, imported.category, int(seed), params, est.anchors, est.proxy)
