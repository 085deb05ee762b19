"""The forearm: grown out of the hand's wrist loop into one closed outward mesh, bent as its spec says."""

import numpy as np
import torch
import trimesh

from chord.hand import load_hand_model
from chord.hand.forearm import (
    ForearmSpec,
    arm_rotation,
    attach_forearm,
    elbow_direction,
    sample_forearm,
    sleeve_mesh,
    wrist_opening,
    wrist_radii,
)


def _posed(hand, root=(0.3, 0.5, 0.2), transl=(0.1, 0.2, 0.3)):
    pose = torch.zeros(1, 16, 3, dtype=torch.float64)
    pose[0, 0] = torch.tensor(root)
    out = hand.articulate(pose, None, torch.tensor([transl], dtype=torch.float64))
    return out.vertices[0].numpy(), out.transforms[0, 0].numpy()


def test_wrist_radii_and_the_closing_fan():
    hand = load_hand_model("open").double()
    ry, rz = wrist_radii(hand)
    # the open hand's wrist: about 40 x 49 mm across (back-palm x thumb side)
    assert 0.015 < ry < 0.025 and 0.02 < rz < 0.03 and rz > ry
    op = wrist_opening(hand)
    assert op.cap.sum() == len(op.loop) - 2  # a fan over the loop, no new vertex
    rest = trimesh.Trimesh(hand.v_template.numpy(), hand.faces.numpy()[~op.cap], process=False)
    assert set(np.unique(rest.edges[trimesh.grouping.group_rows(rest.edges_sorted, require_count=1)])) == set(op.loop)


def test_hand_and_arm_are_one_closed_outward_mesh():
    hand = load_hand_model("open").double()
    v_hand, T = _posed(hand)
    spec = ForearmSpec(length=0.4, wrist_radii=wrist_radii(hand), flexion=0.2)
    v, f = attach_forearm(spec, v_hand, hand.faces.numpy(), wrist_opening(hand), T)
    mesh = trimesh.Trimesh(v, f, process=False)
    assert mesh.is_watertight and mesh.is_winding_consistent and mesh.volume > 0
    assert np.array_equal(v[: len(v_hand)], v_hand)  # the hand's vertices first, unchanged
    d = elbow_direction(spec, T)
    assert np.isclose(np.linalg.norm(d), 1.0)
    far = (v[len(v_hand):] - T[:3, 3]) @ d
    assert np.isclose(far.max(), 0.4, atol=0.01)  # the elbow end a length away along it


def test_sleeve_and_bend():
    spec = ForearmSpec(length=0.4, wrist_radii=(0.02, 0.025), flexion=0.3, deviation=-0.1, sleeve_start=0.1)
    R = arm_rotation(spec)
    assert np.allclose(R @ R.T, np.eye(3)) and np.isclose(np.linalg.det(R), 1.0)
    sv, sf = sleeve_mesh(spec, np.eye(4))
    smesh = trimesh.Trimesh(sv, sf, process=False)
    assert smesh.is_watertight and smesh.volume > 0
    along = sv @ R[:, 0]
    assert along.min() >= 0.1 - 1e-6  # starts where the spec says
    assert sleeve_mesh(ForearmSpec(length=0.4, wrist_radii=(0.02, 0.025)), np.eye(4)) is None


def test_sampled_arms_are_seeded_and_in_range():
    a = sample_forearm(np.random.default_rng(3), (0.02, 0.025))
    assert a == sample_forearm(np.random.default_rng(3), (0.02, 0.025))
    arms = [sample_forearm(np.random.default_rng(s), (0.02, 0.025)) for s in range(200)]
    assert all(0.35 <= x.length <= 0.5 and abs(x.flexion) <= 0.35 for x in arms)
    sleeves = np.mean([x.sleeve_start is not None for x in arms])
    assert 0.4 < sleeves < 0.7
