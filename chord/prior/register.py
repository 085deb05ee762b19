"""The pose of a category prior on an object mesh of another frame (the public datasets' object models).

chord's own data places every instance in its category's canonical frame, so the prior's
pose there is the instance's (``T_cam_prior = T_cam_obj``). The public datasets (OakInk,
DexYCB) give each object in the frame of its own model file, whose axes follow no category
convention. :func:`prior_pose_on_mesh` finds the prior's pose in that frame: centred on the
mesh's bounding box and turned by the proper rotation, among the 24 that map axes onto axes
(object models are scanned or designed axis-aligned, in any order and sign), that brings the
prior's surface nearest to the mesh's (Chamfer distance over surface samples). Sizes differ
(the prior is the category's mean shape), so this is a fit of orientation and position only:
what the +GT.pose setting of the paper means for a category-level prior.
"""

from __future__ import annotations

import itertools

import numpy as np
import trimesh
from scipy.spatial import cKDTree


def axis_rotations() -> np.ndarray:
    """(24,3,3) the proper rotations that map the coordinate axes onto (signed) coordinate axes."""
    out = []
    for perm in itertools.permutations(range(3)):
        for signs in itertools.product((1.0, -1.0), repeat=3):
            R = np.zeros((3, 3))
            R[np.arange(3), perm] = signs
            if np.linalg.det(R) > 0:
                out.append(R)
    return np.stack(out)


def _chamfer(a: np.ndarray, b: np.ndarray) -> float:
    """Symmetric mean squared nearest-neighbour distance of two (N,3) point sets."""
    return float((cKDTree(b).query(a)[0] ** 2).mean() + (cKDTree(a).query(b)[0] ** 2).mean())


def prior_pose_on_mesh(prior: trimesh.Trimesh, mesh: trimesh.Trimesh, samples: int = 3000,
                       seed: int = 0) -> np.ndarray:
    """(4,4) ``T_mesh_prior``: the prior (canonical frame, metres) placed on ``mesh`` (its own frame, metres).

    The prior's bounding-box centre goes to the mesh's; its rotation is the one of :func:`axis_rotations`
    with the smallest Chamfer distance between ``samples`` surface points of each (ties: the first).
    """
    rng = np.random.default_rng(seed)
    p = trimesh.sample.sample_surface(prior, samples, seed=int(rng.integers(1 << 31)))[0]
    m = trimesh.sample.sample_surface(mesh, samples, seed=int(rng.integers(1 << 31)))[0]
    p = p - prior.bounds.mean(0)
    centre = mesh.bounds.mean(0)
    m = m - centre
    costs = [_chamfer(p @ R.T, m) for R in axis_rotations()]  # R: prior (canonical) axes -> mesh axes
    T = np.eye(4)
    T[:3, :3] = axis_rotations()[int(np.argmin(costs))]
    T[:3, 3] = centre - T[:3, :3] @ prior.bounds.mean(0)
    return T
