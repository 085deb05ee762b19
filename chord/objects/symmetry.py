"""Object symmetries, declared per category, for pose estimation and evaluation.

A symmetry is a set of proper rotations ``R`` (in the canonical object frame) that map the
category's shapes onto themselves: ``mesh.vertices @ R.T`` is the same surface. Three kinds:

* ``none``       -- only the identity;
* ``continuous`` -- every rotation about ``axis`` (through the canonical origin);
* ``discrete``   -- a finite group, listed in ``rotations``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

KINDS = ("none", "continuous", "discrete")


def rotation_about(axis: np.ndarray, angle: float) -> np.ndarray:
    """(3,3) rotation by ``angle`` radians about the unit ``axis`` (Rodrigues)."""
    a = np.asarray(axis, dtype=float)
    a = a / np.linalg.norm(a)
    K = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    return np.eye(3) + math.sin(angle) * K + (1 - math.cos(angle)) * K @ K


@dataclass(frozen=True)
class Symmetry:
    """A category's symmetry in its canonical frame.

    Attributes:
        kind: ``"none"``, ``"continuous"`` or ``"discrete"``.
        axis: (3,) unit axis of a continuous symmetry (the canonical +y for our categories).
        rotations: for ``discrete``, the group's (K,3,3) proper rotations, identity included.
    """

    kind: str
    axis: tuple[float, float, float] = (0.0, 1.0, 0.0)
    rotations: tuple = field(default=())

    def __post_init__(self):
        if self.kind not in KINDS:
            raise ValueError(f"unknown symmetry kind {self.kind!r}; choose one of {KINDS}")
        if self.kind == "discrete" and len(self.rotations) == 0:
            raise ValueError("a discrete symmetry needs its rotations")

    def rotation_set(self, n_continuous: int = 36) -> np.ndarray:
        """(K,3,3) rotations of the group; a continuous symmetry is sampled at
        ``n_continuous`` equally spaced angles. The identity is always first."""
        if self.kind == "none":
            return np.eye(3)[None]
        if self.kind == "continuous":
            angles = 2 * math.pi * np.arange(n_continuous) / n_continuous
            return np.stack([rotation_about(np.array(self.axis), a) for a in angles])
        return np.asarray(self.rotations, dtype=float)


NO_SYMMETRY = Symmetry("none")
REVOLUTION_Y = Symmetry("continuous", axis=(0.0, 1.0, 0.0))
# The proper rotations of a cuboid with three different side lengths (the Klein four-group).
CUBOID = Symmetry(
    "discrete",
    rotations=tuple(
        tuple(map(tuple, R))
        for R in (np.eye(3), np.diag([1.0, -1, -1]), np.diag([-1.0, 1, -1]), np.diag([-1.0, -1, 1]))
    ),
)
