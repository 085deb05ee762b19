"""Where a hand's skin looks different: palms, nails, finger creases, fingertips.

Real hands are not one colour: palms and the palmar side of the fingers are lighter than the
back of the hand (much lighter on darker skin), nails are pale and glossy, the creases at the
finger joints are darker lines, fingertips and knuckles are redder. :func:`skin_regions` finds
these regions on the hand model's rest mesh (per vertex, weights in [0,1]) from its joints and
skinning weights alone, so they work for the open hand and for MANO; :func:`skin_tint` turns
them into per-vertex colour multipliers of a skin tone for the renderer.

Rest frame (chord's hands): fingers towards -x, back of the hand +y, thumb +z.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np
import torch

from chord.hand import joints as J

DISTAL = (3, 6, 9, 12, 15)
"""MANO indices of the distal joints (index, middle, pinky, ring, thumb)."""
CHILD_TIP = {3: 1, 6: 2, 9: 4, 12: 3, 15: 0}
"""Distal joint -> index of its fingertip in the hand model's ``tip_vertex_ids`` (thumb, index, middle, ring, pinky)."""


@dataclass(frozen=True)
class SkinRegions:
    """Per-vertex weights in [0,1], (V,) each: ``palm`` (palmar side), ``nail``, ``crease``
    (palmar lines at the finger joints), ``tip`` (the distal segments)."""

    palm: np.ndarray
    nail: np.ndarray
    crease: np.ndarray
    tip: np.ndarray


def _smooth(e0: float, e1: float, x: np.ndarray) -> np.ndarray:
    t = np.clip((x - e0) / (e1 - e0), 0.0, 1.0)
    return t * t * (3 - 2 * t)


def _vertex_normals(v: np.ndarray, f: np.ndarray) -> np.ndarray:
    n = np.zeros_like(v)
    fn = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
    for k in range(3):
        np.add.at(n, f[:, k], fn)
    return n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)


def skin_regions(hand) -> SkinRegions:
    """The regions of ``hand`` (a :class:`chord.hand.HandModel`), on its mean-shape rest mesh."""
    return _regions(id(hand), hand)


@lru_cache(maxsize=4)
def _regions(_key: int, hand) -> SkinRegions:
    dtype = hand.v_template.dtype
    with torch.no_grad():
        out = hand.articulate(torch.zeros(1, 16, 3, dtype=dtype))
    v = out.vertices[0].double().numpy()
    f = hand.faces.cpu().numpy().astype(np.int64)
    joints = out.transforms[0, :, :3, 3].double().numpy()
    tips = v[hand.tip_vertex_ids.cpu().numpy()]
    w = hand.weights.double().cpu().numpy()  # (V,16)
    n = _vertex_normals(v, f)
    owner = w.argmax(1)
    # palmar side: the palm faces -y; the thumb's pad faces roughly -y and -z
    thumb = np.isin(owner, (13, 14, 15))
    palmar_dir = np.where(thumb[:, None], np.array([0.0, -0.6, -0.8]), np.array([0.0, -1.0, 0.0]))
    palm = _smooth(0.1, 0.6, (n * palmar_dir).sum(1))
    nail = np.zeros(len(v))
    tip = np.zeros(len(v))
    crease = np.zeros(len(v))
    for d in DISTAL:
        on = owner == d
        base, end = joints[d], tips[CHILD_TIP[d]]
        axis = (end - base) / np.linalg.norm(end - base)
        s = ((v - base) @ axis) / np.linalg.norm(end - base)  # 0 at the distal joint, 1 at the tip
        tip = np.maximum(tip, on * _smooth(-0.2, 0.5, s))
        dorsal = -palmar_dir[on][0] if on.any() else np.array([0.0, 1.0, 0.0])
        dorsal = dorsal - (dorsal @ axis) * axis
        dorsal /= np.linalg.norm(dorsal)
        nail = np.maximum(nail, on * _smooth(0.35, 0.5, s) * (1 - _smooth(0.85, 0.97, s)) * _smooth(0.45, 0.75, n @ dorsal))
    for j in range(1, 16):  # a crease across the palmar side at every finger joint
        parent = J.MANO_PARENTS[j]
        child = [c for c in range(16) if J.MANO_PARENTS[c] == j]
        nxt = joints[child[0]] if child else tips[CHILD_TIP[j]]
        axis = (nxt - joints[j]) / np.linalg.norm(nxt - joints[j])
        if parent == 0:  # the palm's distal crease lies a little before the knuckle
            centre = joints[j] - 0.25 * np.linalg.norm(nxt - joints[j]) * axis
        else:
            centre = joints[j]
        d = np.abs((v - centre) @ axis)
        lateral = np.linalg.norm((v - centre) - np.outer((v - centre) @ axis, axis), axis=1)
        near = (w[:, j] + w[:, parent]) > 0.5
        crease = np.maximum(crease, near * (1 - _smooth(0.0015, 0.0035, d)) * (lateral < 0.03) * palm)
    return SkinRegions(palm, nail, crease, tip)


def skin_tint(regions: SkinRegions, tone: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """(V,3) per-vertex colour multipliers of a skin ``tone`` (linear RGB albedo (3,)).

    Palms lighter (by 15-35 % on light skin, up to about 2.5x on the darkest), nails towards a pale
    pink, creases 25-45 % darker, fingertips a little redder.
    """
    tone = np.asarray(tone, np.float64)
    lum = float(tone @ np.array([0.2126, 0.7152, 0.0722]))
    darkness = np.clip((0.35 - lum) / 0.33, 0.0, 1.0)  # 0 light .. 1 darkest tones
    palm_lift = rng.uniform(0.12, 0.3) + darkness * rng.uniform(0.6, 1.2)
    palm_colour = np.array([1.0, 0.93, 0.88]) * (1 + palm_lift)  # palms are pinker as well as lighter
    nail_colour = np.clip(np.array([0.75, 0.55, 0.5]) * rng.uniform(0.8, 1.1) / np.maximum(tone, 1e-3), 0.5, 6.0)
    red = np.array([1.08, 0.94, 0.92])
    tint = np.ones((len(regions.palm), 3))
    tint = tint * (1 + regions.palm[:, None] * (palm_colour - 1))
    tint = tint * (1 + regions.tip[:, None] * (red - 1))
    tint = tint * (1 - regions.crease[:, None] * rng.uniform(0.25, 0.45))
    tint = tint * (1 - regions.nail[:, None]) + regions.nail[:, None] * nail_colour
    return tint
