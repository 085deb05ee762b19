"""Convert the CC0 MakeHuman right hand shipped in ``anny`` into chord's open hand model.

Run once (about a minute; needs ``pip install -e ".[convert]"``):

    python scripts/convert_anny_hand.py --out chord/hand/data/open_hand_right.npz

What it does, in order (every choice is written down in the output's ``notes``):

1. Builds ``anny.Anny(rig='anny-hand.R', topology='hand.R')`` at its default phenotype
   and reads the rest mesh (1609 vertices), the 21-bone rig and its skinning weights.
   The mesh geometry is MakeHuman's, released under CC0 1.0; anny's code is Apache-2.0.
2. Folds the rig into MANO's 16-joint tree: root, wrist and the four fixed metacarpal
   bones become the MANO wrist (their skinning weights are summed); the phalanx bones
   map one to one (thumb: CMC, MCP, IP; fingers: MCP, PIP, DIP).
3. Picks one fingertip vertex per finger: the vertex of the distal segment farthest along
   the distal bone.
4. Closes the wrist: the single boundary loop is capped by a fan of triangles from one of
   its vertices (no new vertex), so the mesh is watertight (genus 0).
5. Flattens the hand (a MANO-like rest pose): each of the four fingers is rotated, joint by
   joint with the model's own skinning, so that its phalanges lie in the palm plane; the
   thumb metacarpal is lifted towards the palm plane (a quarter of its drop kept) and the
   thumb's MCP and IP bends are straightened.
6. Moves it into a MANO-like frame: wrist at the origin, fingers pointing to -x, the back
   of the hand facing +y (palm facing -y), the thumb on the +z side.
7. Calibrates bone lengths to adult anthropometric means: the palm is scaled so that the
   wrist-to-middle-MCP distance makes the wrist-to-middle-fingertip length 185 mm, and each
   phalanx is stretched along its axis to the mean joint-to-joint lengths below. Vertices
   follow by blending per-bone affine maps with the skinning weights.
8. Builds a linear 10-d shape space from semantic bone-scaling modes (one unit = about one
   population standard deviation): overall scale, palm length, palm width, finger length,
   finger thickness, thumb length, index-vs-ring length, little-finger length, palm
   thickness, proximal-vs-distal phalanx proportion. Joint positions get the matching
   linear blend shapes, so ``joints = joint_template + joint_shapedirs @ shape`` exactly.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from chord.geometry.mesh import close_holes, is_watertight, signed_volume
from chord.io.atomic import atomic_path

# MANO joint -> anny bone index (anny-hand.R rig, see ``bone_labels``).
ANNY_BONE_FOR_MANO = {
    0: "wrist.R",
    1: "finger2-1.R", 2: "finger2-2.R", 3: "finger2-3.R",
    4: "finger3-1.R", 5: "finger3-2.R", 6: "finger3-3.R",
    7: "finger5-1.R", 8: "finger5-2.R", 9: "finger5-3.R",
    10: "finger4-1.R", 11: "finger4-2.R", 12: "finger4-3.R",
    13: "finger1-1.R", 14: "finger1-2.R", 15: "finger1-3.R",
}
MANO_PARENTS = np.array([-1, 0, 1, 2, 0, 4, 5, 0, 7, 8, 0, 10, 11, 0, 13, 14])
# Fingers as MANO joint chains (proximal -> distal), tips in MANO+tips order.
FINGERS = {"thumb": (13, 14, 15), "index": (1, 2, 3), "middle": (4, 5, 6), "ring": (10, 11, 12), "pinky": (7, 8, 9)}

# Adult joint-to-joint lengths in metres (phalanx bone lengths, Buryanov & Kotiuk 2010 and
# similar anthropometric tables; the last segment runs to the fingertip surface, so it is
# the distal phalanx plus ~4 mm of pulp). Thumb: metacarpal, proximal, distal.
TARGET_SEGMENTS = {
    "thumb": (0.046, 0.031, 0.027),
    "index": (0.0398, 0.0224, 0.0198),
    "middle": (0.0446, 0.0263, 0.0214),
    "ring": (0.0414, 0.0257, 0.0213),
    "pinky": (0.0327, 0.0181, 0.0200),
}
TARGET_HAND_LENGTH = 0.185  # wrist joint to middle fingertip, flat hand (adult mean ~18-19 cm)
# MakeHuman's fingers and palm are slender for an average adult: after the length
# calibration the index middle phalanx measures ~16 mm across and the palm ~26 mm thick at
# the knuckles; adult means are ~17-18 mm and ~29-30 mm.
FINGER_THICKNESS_SCALE = 1.08
PALM_THICKNESS_SCALE = 1.12
THUMB_DROP_KEPT = 0.25  # fraction of the thumb metacarpal's palmar drop kept in the rest pose

SHAPE_MODE_NAMES = (
    "overall_scale",
    "palm_length",
    "palm_width",
    "finger_length",
    "finger_thickness",
    "thumb_length",
    "index_vs_ring_length",
    "pinky_length",
    "palm_thickness",
    "proximal_vs_distal",
)
# One unit of each mode, as a relative change (about one population standard deviation).
SHAPE_MODE_SIGMA = (0.055, 0.04, 0.05, 0.04, 0.07, 0.05, 0.03, 0.05, 0.07, 0.04)


# --------------------------------------------------------------------------------------
# 1. extraction
# --------------------------------------------------------------------------------------
def extract_anny_hand() -> dict:
    """Rest mesh, rig and weights of anny's right hand at its default phenotype."""
    import anny
    import torch

    model = anny.Anny(rig="anny-hand.R", topology="hand.R")
    with torch.no_grad():
        out = model()
    n_vertices = out["rest_vertices"].shape[1]
    weights = np.zeros((n_vertices, len(model.bone_labels)))
    np.add.at(
        weights,
        (np.repeat(np.arange(n_vertices), model.vertex_bone_indices.shape[1]), model.vertex_bone_indices.numpy().ravel()),
        model.vertex_bone_weights.numpy().ravel(),
    )
    return {
        "vertices": out["rest_vertices"][0].double().numpy(),
        "bone_heads": out["rest_bone_heads"][0].double().numpy(),
        "faces": model.faces.numpy().astype(np.int64),
        "weights": weights,
        "bone_labels": list(model.bone_labels),
        "bone_parents": [int(p) for p in model.bone_parents],
        "anny_version": getattr(anny, "__version__", "unknown"),
    }


# --------------------------------------------------------------------------------------
# helpers
# --------------------------------------------------------------------------------------
def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def _rotation_between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Smallest rotation taking unit vector a to unit vector b."""
    a, b = _unit(a), _unit(b)
    axis = np.cross(a, b)
    s, c = np.linalg.norm(axis), float(a @ b)
    if s < 1e-12:
        return np.eye(3)
    k = axis / s
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    angle = np.arctan2(s, c)
    return np.eye(3) + np.sin(angle) * K + (1 - np.cos(angle)) * (K @ K)


def fold_to_mano(raw: dict) -> tuple[np.ndarray, np.ndarray]:
    """Joint positions (16,3) and skinning weights (V,16) in MANO's 16-joint tree."""
    labels = raw["bone_labels"]
    joints = np.stack([raw["bone_heads"][labels.index(ANNY_BONE_FOR_MANO[j])] for j in range(16)])
    weights = np.zeros((raw["weights"].shape[0], 16))
    for j in range(16):
        weights[:, j] = raw["weights"][:, labels.index(ANNY_BONE_FOR_MANO[j])]
    folded = [i for i, name in enumerate(labels) if name not in ANNY_BONE_FOR_MANO.values()]
    weights[:, 0] += raw["weights"][:, folded].sum(1)  # root + metacarpals -> wrist
    return joints, weights / weights.sum(1, keepdims=True)


def pick_tips(vertices: np.ndarray, joints: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """Fingertip vertex per finger (thumb, index, middle, ring, little)."""
    tips = []
    for chain in FINGERS.values():
        dip = chain[2]
        direction = _unit(joints[dip] - joints[chain[1]])
        candidates = np.where(weights[:, dip] > 0.5)[0]
        proj = (vertices[candidates] - joints[dip]) @ direction
        tips.append(int(candidates[proj.argmax()]))
    return np.array(tips)


def lbs_rest_pose(vertices, joints, weights, global_rotations):
    """Skin the rest mesh with per-joint global rotations about the rest joints (numpy LBS)."""
    posed_joints = np.zeros_like(joints)
    for j in range(16):
        p = MANO_PARENTS[j]
        if p < 0:
            posed_joints[j] = joints[j]
        else:
            posed_joints[j] = posed_joints[p] + global_rotations[p] @ (joints[j] - joints[p])
    # v' = sum_j w_j (R_j (v - J_j) + J'_j)
    per_joint = np.einsum("jab,vjb->vja", global_rotations, vertices[:, None, :] - joints[None]) + posed_joints[None]
    return np.einsum("vj,vja->va", weights, per_joint), posed_joints


def palm_frame(joints: np.ndarray, tips_pos: np.ndarray) -> np.ndarray:
    """Rows: x (fingers point to -x), y (back of the hand), z (thumb side) in input coordinates."""
    forward = _unit(joints[4] - joints[0])  # wrist -> middle MCP
    lateral = _unit(joints[1] - joints[7])  # little MCP -> index MCP (towards the thumb)
    normal = _unit(np.cross(forward, lateral))
    # Fingers flex towards the palm: the middle fingertip lies on the palm side of the MCP line.
    if (tips_pos[2] - joints[4]) @ normal > 0:
        normal = -normal
    x = -forward
    y = normal  # dorsal
    z = _unit(np.cross(x, y))
    y = np.cross(z, x)
    if z @ lateral < 0:
        raise RuntimeError("frame handedness check failed: the thumb must be on +z for a right hand")
    return np.stack([x, y, z])


def flatten_fingers(vertices, joints, weights, tips):
    """Rotate the finger joints so every phalanx lies in the palm plane (a flat hand)."""
    frame = palm_frame(joints, vertices[tips])
    dorsal = frame[1]
    rotations = np.tile(np.eye(3), (16, 1, 1))
    for name, chain in FINGERS.items():
        for k, j in enumerate(chain):
            parent = MANO_PARENTS[j]
            child = joints[chain[k + 1]] if k + 1 < 3 else vertices[tips[list(FINGERS).index(name)]]
            bone = rotations[parent] @ (child - joints[j])  # direction after the parents moved
            if name == "thumb":
                if k == 0:
                    # MakeHuman's relaxed thumb hangs ~40 degrees below the palm; MANO's rest
                    # thumb lies near the palm plane. Lift it, keeping a quarter of the drop.
                    target = bone - (1.0 - THUMB_DROP_KEPT) * (bone @ dorsal) * dorsal
                    rotations[j] = _rotation_between(bone, target) @ rotations[parent]
                    continue
                # straighten the thumb MCP/IP bends: align with the parent segment
                parent_dir = rotations[parent] @ (joints[j] - joints[parent])
                target = _unit(parent_dir) * np.linalg.norm(bone)
            else:
                target = bone - (bone @ dorsal) * dorsal  # drop the palm-normal component
            rotations[j] = _rotation_between(bone, target) @ rotations[parent]
    return lbs_rest_pose(vertices, joints, weights, rotations)


def to_mano_frame(vertices, joints, tips):
    frame = palm_frame(joints, vertices[tips])
    origin = joints[0]
    return (vertices - origin) @ frame.T, (joints - origin) @ frame.T


# --------------------------------------------------------------------------------------
# bone-scaling deformation (used for calibration and for the shape modes)
# --------------------------------------------------------------------------------------
def bone_axes(joints, vertices, tips):
    """Unit axis of each MANO joint's bone (towards its child keypoint); wrist: -x."""
    axes = np.zeros((16, 3))
    axes[0] = np.array([-1.0, 0, 0])
    for f, chain in enumerate(FINGERS.values()):
        for k, j in enumerate(chain):
            child = joints[chain[k + 1]] if k + 1 < 3 else vertices[tips[f]]
            axes[j] = _unit(child - joints[j])
    return axes


def deform(vertices, joints, weights, axes, palm_linear, axial, radial):
    """Blend per-bone affine maps with the skinning weights.

    palm_linear: (3,3) linear map of the wrist/palm about the wrist joint.
    axial, radial: (16,) scale factors of each phalanx bone along / across its axis.
    Each bone's head follows its parent's map, so the skeleton stays connected.
    """
    maps_A = np.zeros((16, 3, 3))
    maps_head = np.zeros((16, 3))
    maps_A[0] = palm_linear
    maps_head[0] = joints[0]
    for j in range(1, 16):
        p = MANO_PARENTS[j]
        maps_head[j] = maps_head[p] + maps_A[p] @ (joints[j] - joints[p])
        u = axes[j][:, None]
        maps_A[j] = axial[j] * (u @ u.T) + radial[j] * (np.eye(3) - u @ u.T)
    per_joint = np.einsum("jab,vjb->vja", maps_A, vertices[:, None] - joints[None]) + maps_head[None]
    return np.einsum("vj,vja->va", weights, per_joint), maps_head


def finger_segment_lengths(joints, vertices, tips):
    out = {}
    for f, (name, chain) in enumerate(FINGERS.items()):
        pts = [joints[j] for j in chain] + [vertices[tips[f]]]
        out[name] = np.array([np.linalg.norm(pts[i + 1] - pts[i]) for i in range(3)])
    return out


def calibrate(vertices, joints, weights, tips):
    """Scale palm and phalanges to the target anthropometry (iterated to convergence)."""
    for iteration in range(6):
        axes = bone_axes(joints, vertices, tips)
        seg = finger_segment_lengths(joints, vertices, tips)
        axial = np.ones(16)
        for name, chain in FINGERS.items():
            for k, j in enumerate(chain):
                axial[j] = TARGET_SEGMENTS[name][k] / seg[name][k]
        middle_finger = sum(TARGET_SEGMENTS["middle"])
        palm_scale = (TARGET_HAND_LENGTH - middle_finger) / np.linalg.norm(joints[4] - joints[0])
        radial = np.full(16, palm_scale)
        palm = palm_scale * np.eye(3)
        if iteration == 0:  # thickness corrections, once
            fingers = [j for name, chain in FINGERS.items() if name != "thumb" for j in chain]
            radial[fingers] *= FINGER_THICKNESS_SCALE
            palm[1, 1] *= PALM_THICKNESS_SCALE
        # The thumb metacarpal (CMC->MCP) is calibrated by its axial factor; the palm map
        # positions the CMC joint.
        vertices, joints = deform(vertices, joints, weights, axes, palm, axial, radial)
    return vertices, joints


def shape_mode(k: int, joints, vertices, weights, tips, eps: float = 1e-4):
    """Linear blend shapes (V,3), (16,3) of semantic mode k, per unit coefficient."""
    axes = bone_axes(joints, vertices, tips)

    def params(t):
        palm = np.eye(3)
        axial = np.ones(16)
        radial = np.ones(16)
        s = SHAPE_MODE_SIGMA[k] * t
        name = SHAPE_MODE_NAMES[k]
        fingers = [j for chain in FINGERS.values() for j in chain]
        if name == "overall_scale":
            palm *= 1 + s
            axial[fingers] *= 1 + s
            radial[fingers] *= 1 + s
        elif name == "palm_length":
            palm[0, 0] += s
        elif name == "palm_width":
            palm[2, 2] += s
        elif name == "finger_length":
            axial[fingers] *= 1 + s
        elif name == "finger_thickness":
            radial[fingers] *= 1 + s
        elif name == "thumb_length":
            axial[list(FINGERS["thumb"])] *= 1 + s
        elif name == "index_vs_ring_length":
            axial[list(FINGERS["index"])] *= 1 + s
            axial[list(FINGERS["ring"])] *= 1 - s
        elif name == "pinky_length":
            axial[list(FINGERS["pinky"])] *= 1 + s
        elif name == "palm_thickness":
            palm[1, 1] += s
        elif name == "proximal_vs_distal":
            for chain in FINGERS.values():
                axial[chain[0]] *= 1 + s
                axial[chain[2]] *= 1 - s
        return palm, axial, radial

    v_plus, j_plus = deform(vertices, joints, weights, axes, *params(eps))
    v_minus, j_minus = deform(vertices, joints, weights, axes, *params(-eps))
    return (v_plus - v_minus) / (2 * eps), (j_plus - j_minus) / (2 * eps)


def convert(raw: dict) -> dict:
    joints, weights = fold_to_mano(raw)
    vertices = raw["vertices"]
    tips = pick_tips(vertices, joints, weights)
    faces = close_holes(raw["faces"])  # the wrist opening: a fan, no new vertex
    vertices, joints = flatten_fingers(vertices, joints, weights, tips)
    vertices, joints = to_mano_frame(vertices, joints, tips)
    vertices, joints = calibrate(vertices, joints, weights, tips)
    if not is_watertight(faces):
        raise RuntimeError("the closed hand mesh is not watertight")
    if signed_volume(vertices, faces) < 0:  # make the triangles face outwards
        faces = faces[:, ::-1].copy()
    shapedirs = np.zeros((len(vertices), 3, 10))
    joint_shapedirs = np.zeros((16, 3, 10))
    for k in range(10):
        shapedirs[:, :, k], joint_shapedirs[:, :, k] = shape_mode(k, joints, vertices, weights, tips)
    notes = {
        "source": "MakeHuman right hand (CC0 1.0) as packaged in anny (Apache-2.0), rig anny-hand.R, topology hand.R",
        "anny_version": raw["anny_version"],
        "converted_by": "scripts/convert_anny_hand.py",
        "frame": "metres; wrist joint at origin; fingers point to -x; back of hand +y; thumb +z (right hand)",
        "rest_pose": "flat hand: fingers' phalanges in the palm plane, thumb lifted towards it, thumb MCP/IP straightened",
        "calibration": {
            "hand_length_m": TARGET_HAND_LENGTH,
            "segments_m": TARGET_SEGMENTS,
            "finger_thickness_scale": FINGER_THICKNESS_SCALE,
            "palm_thickness_scale": PALM_THICKNESS_SCALE,
        },
        "shape_modes": dict(zip(SHAPE_MODE_NAMES, SHAPE_MODE_SIGMA, strict=True)),
    }
    return {
        "v_template": vertices.astype(np.float32),
        "faces": faces.astype(np.int32),
        "weights": weights.astype(np.float32),
        "shapedirs": shapedirs.astype(np.float32),
        "joint_template": joints.astype(np.float32),
        "joint_shapedirs": joint_shapedirs.astype(np.float32),
        "parents": MANO_PARENTS.astype(np.int32),
        "tip_vertex_ids": tips.astype(np.int32),
        "shape_mode_names": np.array(SHAPE_MODE_NAMES),
        "notes_json": np.array(json.dumps(notes)),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--out", type=Path, default=Path("chord/hand/data/open_hand_right.npz"), help="output .npz file")
    parser.add_argument("--raw-cache", type=Path, default=None, help="optional .npz cache of anny's raw hand (skips rebuilding anny)")
    args = parser.parse_args()
    if args.raw_cache is not None and args.raw_cache.exists():
        with np.load(args.raw_cache, allow_pickle=False) as f:
            raw = {k: f[k] for k in f.files}
        raw["bone_labels"] = list(raw["bone_labels"])
        raw["anny_version"] = str(raw["anny_version"])
    else:
        raw = extract_anny_hand()
        if args.raw_cache is not None:
            np.savez(args.raw_cache, **{k: np.asarray(v) for k, v in raw.items()})
    data = convert(raw)
    with atomic_path(args.out) as tmp:
        np.savez_compressed(tmp, **data)
    print(f"wrote {args.out}: {len(data['v_template'])} vertices, {len(data['faces'])} faces")


if __name__ == "__main__":
    main()
