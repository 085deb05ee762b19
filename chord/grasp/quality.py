"""Grasp quality figures of a posed hand mesh against an object mesh: penetration, intersection
volume, contacts per hand part and finger, thumb opposition, and a plausibility flag (the
physics test, simulation displacement, is :mod:`chord.grasp.physics`).

Hand parts follow the MANO joint order: 0 wrist/palm; 1-3 index; 4-6 middle; 7-9 little (pinky);
10-12 ring; 13-15 thumb. Part j > 0 is the phalanx rotated by joint j (3 = index distal, ...).
Hand and object are given in the same frame, metres.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
import trimesh

from chord.hand import joints as J
from chord.objects.sdf import MeshSDF

N_PARTS = 16
PALM = 0
FINGERS: dict[str, tuple[int, int, int]] = {
    ("little" if name == "pinky" else name): chain for name, chain in J.FINGER_JOINTS.items()
}
"""Finger name -> (proximal, middle, distal) part ids, thumb first."""

PLAUSIBLE_MAX_PENETRATION_MM = 5.0
"""A plausible grasp has no hand vertex deeper than this inside the object (mm)."""
PLAUSIBLE_MAX_INTERSECTION_CM3 = 2.0
"""... a hand/object intersection volume of at most this (cm^3) ..."""
PLAUSIBLE_MIN_CONTACT_FINGERS = 3
"""... at least this many fingers (thumb included) in contact ..."""
PLAUSIBLE_MIN_OPPOSITION_DEG = 90.0
"""... and the thumb opposing the fingers: the angle between the object's mean surface normal
under the thumb's contacts and under the other fingers' and the palm's at least this."""

_GRID_CHUNK = 1_000_000  # grid points per winding-number call (bounds memory)


@dataclass(frozen=True)
class GraspQuality:
    """Quality figures of one grasp (see :func:`grasp_quality`).

    Attributes:
        penetration_depth_mm: max over hand vertices of ``max(0, -sdf_object)``, mm.
        intersection_volume_cm3: volume of hand ∩ object, cm^3 (grid estimate).
        contact_parts: sorted part ids (0..15) with a vertex at ``sdf <= contact_threshold``.
        contact_fingers: finger names with any part in contact, in :data:`FINGERS` order.
        fingertip_contacts: finger names whose distal part is in contact, same order.
        n_contact_fingers: ``len(contact_fingers)``.
        palm_contact: whether part 0 (wrist/palm) is in contact.
        opposition_deg: angle (deg) between the mean outward object normal at the thumb's
            contacts and the mean one at the other fingers' and the palm's; 180 is a perfect
            opposition (an antipodal pinch), 0 none; 0 when the thumb or all others lack contact.
        plausible: penetration and intersection within the ``PLAUSIBLE_*`` limits, at least
            :data:`PLAUSIBLE_MIN_CONTACT_FINGERS` fingers in contact and the thumb opposed
            (:data:`PLAUSIBLE_MIN_OPPOSITION_DEG`).
    """

    penetration_depth_mm: float
    intersection_volume_cm3: float
    contact_parts: tuple[int, ...]
    contact_fingers: tuple[str, ...]
    fingertip_contacts: tuple[str, ...]
    n_contact_fingers: int
    palm_contact: bool
    opposition_deg: float
    plausible: bool

    def to_dict(self) -> dict:
        """JSON-ready dict (lists for tuples, plain Python numbers)."""
        d = asdict(self)
        for k, v in d.items():
            if isinstance(v, tuple):
                d[k] = list(v)
        return d


def hand_part_labels(weights: np.ndarray) -> np.ndarray:
    """Dominant skinning joint per vertex.

    Args:
        weights: (V,16) skinning weights, MANO joint order.
    Returns:
        (V,) int64 part ids in 0..15 (ties go to the lower joint id).
    """
    w = np.asarray(weights, dtype=np.float64)
    if w.ndim != 2 or w.shape[1] != N_PARTS:
        raise ValueError(f"weights must be (V,{N_PARTS}), got shape {w.shape}")
    return np.argmax(w, axis=1).astype(np.int64)


def _bounds(vertices: np.ndarray) -> np.ndarray:
    return np.stack([vertices.min(0), vertices.max(0)])


def intersection_volume(hand: MeshSDF, obj: MeshSDF, voxel: float) -> float:
    """Volume (m^3) of the intersection of two meshes, on a regular grid.

    Cell centres ``lo + (i + 1/2) voxel`` cover the overlap ``[lo, hi]`` of the two bounding
    boxes; a centre counts when its winding number is > 0.5 for both meshes; the volume is the
    count times ``voxel^3``. Error is of the order of (surface area of the intersection) x voxel / 2
    before cancellation; about 1-3% for a 20 cm^3 lens at 1 mm.
    """
    if not voxel > 0:
        raise ValueError(f"voxel must be > 0, got {voxel}")
    hb, ob = _bounds(hand.vertices), _bounds(obj.vertices)
    lo, hi = np.maximum(hb[0], ob[0]), np.minimum(hb[1], ob[1])
    if np.any(hi <= lo):
        return 0.0
    n = np.ceil((hi - lo) / voxel).astype(np.int64)
    axes = [lo[k] + (np.arange(n[k]) + 0.5) * voxel for k in range(3)]
    count = 0
    yz = n[1] * n[2]
    step = max(1, _GRID_CHUNK // max(1, yz))
    for i0 in range(0, n[0], step):
        gx, gy, gz = np.meshgrid(axes[0][i0 : i0 + step], axes[1], axes[2], indexing="ij")
        pts = np.stack([gx.ravel(), gy.ravel(), gz.ravel()], axis=1)
        in_obj = obj.inside(pts)
        if in_obj.any():
            count += int(hand.inside(pts[in_obj]).sum())
    return count * voxel**3


def thumb_opposition_deg(contact: np.ndarray, labels: np.ndarray, obj: MeshSDF, hand_vertices: np.ndarray) -> float:
    """Angle (deg) between the mean outward object normal under the thumb's contact vertices and
    under the other contact vertices (fingers and palm); 0 if either set is empty.

    Args:
        contact: (V,) bool, the hand vertices in contact; labels: (V,) part ids.
        obj: the object's :class:`MeshSDF`; hand_vertices: (V,3), object frame.
    """
    thumb = contact & np.isin(labels, FINGERS["thumb"])
    others = contact & ~np.isin(labels, FINGERS["thumb"])
    if not thumb.any() or not others.any():
        return 0.0
    _, face, _ = obj.closest(hand_vertices[thumb | others])
    normals = np.zeros_like(hand_vertices)
    normals[thumb | others] = obj.face_normals[face]
    a, b = normals[thumb].mean(0), normals[others].mean(0)
    denom = np.linalg.norm(a) * np.linalg.norm(b)
    if not denom > 0:
        return 0.0
    return float(np.degrees(np.arccos(np.clip(a @ b / denom, -1.0, 1.0))))


def grasp_quality(
    hand_vertices: np.ndarray,
    hand_faces: np.ndarray,
    part_labels: np.ndarray,
    obj: trimesh.Trimesh | MeshSDF,
    contact_threshold: float = 0.002,
    voxel: float = 0.002,
) -> GraspQuality:
    """Penetration, intersection volume and contacts of a hand mesh against an object.

    Args:
        hand_vertices: (V,3) posed hand vertices, object frame, m.
        hand_faces: (F,3) hand triangles (outward; the wrist opening may stay open, the
            winding number tolerates it).
        part_labels: (V,) part id 0..15 per vertex (e.g. :func:`hand_part_labels`).
        obj: the object mesh, or its :class:`~chord.objects.sdf.MeshSDF` (reused, faster).
        contact_threshold: a vertex is in contact when its object SDF is <= this (m): within
            2 mm of the surface by default, or inside.
        voxel: grid spacing (m) of the intersection-volume estimate (see :func:`intersection_volume`);
            2 mm by default, i.e. 0.008 cm^3 per cell.
    Returns:
        :class:`GraspQuality`. Penetration is measured at the hand vertices only.
    """
    hv = np.asarray(hand_vertices, dtype=np.float64)
    labels = np.asarray(part_labels)
    if hv.ndim != 2 or hv.shape[1] != 3 or len(hv) == 0:
        raise ValueError(f"hand_vertices must be a non-empty (V,3) array, got shape {hv.shape}")
    if labels.shape != (len(hv),) or not np.issubdtype(labels.dtype, np.integer):
        raise ValueError(f"part_labels must be ({len(hv)},) integers, got shape {labels.shape} dtype {labels.dtype}")
    if labels.min() < 0 or labels.max() >= N_PARTS:
        raise ValueError(f"part_labels must lie in 0..{N_PARTS - 1}, got {labels.min()}..{labels.max()}")
    msdf = obj if isinstance(obj, MeshSDF) else MeshSDF(obj)
    hand = MeshSDF(hv, hand_faces)

    sdf = msdf.signed_distance(hv)
    depth_mm = float(max(0.0, -sdf.min()) * 1000.0)
    volume_cm3 = intersection_volume(hand, msdf, voxel) * 1e6

    in_contact = np.zeros(N_PARTS, bool)
    in_contact[np.unique(labels[sdf <= contact_threshold])] = True
    parts = tuple(int(p) for p in np.flatnonzero(in_contact))
    fingers = tuple(name for name, ids in FINGERS.items() if in_contact[list(ids)].any())
    tips = tuple(name for name, ids in FINGERS.items() if in_contact[ids[-1]])
    opposition = thumb_opposition_deg(sdf <= contact_threshold, labels, msdf, hv)
    plausible = (
        depth_mm <= PLAUSIBLE_MAX_PENETRATION_MM
        and volume_cm3 <= PLAUSIBLE_MAX_INTERSECTION_CM3
        and len(fingers) >= PLAUSIBLE_MIN_CONTACT_FINGERS
        and opposition >= PLAUSIBLE_MIN_OPPOSITION_DEG
    )
    return GraspQuality(
        penetration_depth_mm=depth_mm,
        intersection_volume_cm3=float(volume_cm3),
        contact_parts=parts,
        contact_fingers=fingers,
        fingertip_contacts=tips,
        n_contact_fingers=len(fingers),
        palm_contact=bool(in_contact[PALM]),
        opposition_deg=float(opposition),
        plausible=bool(plausible),
    )
