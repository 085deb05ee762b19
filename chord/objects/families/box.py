"""Boxes: cuboids sorted so that +y is the longest side, +x the middle and +z the shortest.

Styles: ``sharp`` (1-2 mm edge radius), ``rounded`` (3-12 mm), ``chamfered`` (45-degree
bevels), ``tin`` (rounded vertical edges, small radius elsewhere). All keep the cuboid's
four proper rotations as symmetries. Sides 2-26 cm.
"""

from __future__ import annotations

import numpy as np
from manifold3d import Manifold

from chord.objects import build as B

STYLES = ("sharp", "rounded", "chamfered", "tin")


def build(rng: np.random.Generator):
    style = str(rng.choice(STYLES))
    # Sample three sides (log-uniform), then sort longest -> y, middle -> x, shortest -> z.
    sides = np.sort(np.exp(rng.uniform(np.log([0.06, 0.04, 0.02]), np.log([0.26, 0.20, 0.13]))))[::-1]
    y, x, z = sides
    extents = np.array([x, y, z])
    if style == "sharp":
        solid = B.rounded_box(extents, rng.uniform(0.001, 0.002), segments=8)
        size = 0.0015
    elif style == "rounded":
        size = min(rng.uniform(0.003, 0.012), 0.3 * z)
        solid = B.rounded_box(extents, size, segments=20)
    elif style == "chamfered":
        size = min(rng.uniform(0.003, 0.01), 0.3 * z)
        c = 2 * size * np.eye(3)
        solid = Manifold.batch_hull([Manifold.cube(tuple(extents - c.sum(0) + c[i]), center=True) for i in range(3)])
    else:  # tin: large radius on the edges parallel to y
        size = min(rng.uniform(0.008, 0.025), 0.45 * z)
        small = 0.0015
        h = extents / 2 - np.array([size, small, size])
        posts = [B.cylinder((sx * h[0], -h[1], sz * h[2]), (sx * h[0], h[1], sz * h[2]), size, segments=32)
                 for sx in (-1, 1) for sz in (-1, 1)]
        core = Manifold.batch_hull(posts)
        solid = Manifold.batch_hull([core, core.translate((0, small, 0)).scale((1, 1, 1)),
                                     B.rounded_box(extents - np.array([2 * size - 2 * small, 0, 2 * size - 2 * small]),
                                                   small, segments=8)])
    mesh = B.to_trimesh(solid)
    params = {"style": style, "size_x": x, "size_y": y, "size_z": z, "edge": size}
    anchors = {"center": np.zeros(3)}
    return mesh, params, anchors
