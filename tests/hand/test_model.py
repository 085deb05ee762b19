import pytest
import torch

from chord.geometry import axis_angle_to_matrix
from chord.geometry.mesh import is_watertight, signed_volume
from chord.hand import joint_limits, load_hand_model, openpose_to_mano_tips, sample_plausible_poses


@pytest.fixture(scope="module")
def hand():
    return load_hand_model()


@pytest.fixture(scope="module")
def batch(hand):
    g = torch.Generator().manual_seed(0)
    pose = sample_plausible_poses(4, joint_limits(hand), generator=g)
    shape = torch.randn(4, 10, generator=g)
    transl = torch.randn(4, 3, generator=g) * 0.2
    return pose, shape, transl


def test_output_shapes(hand, batch):
    out = hand(*batch)
    V = hand.num_vertices
    assert out.vertices.shape == (4, V, 3)
    assert out.joints.shape == (4, 21, 3)
    assert out.transforms.shape == (4, 16, 4, 4)
    assert out.pose.shape == (4, 16, 3) and out.shape.shape == (4, 10)
    assert hand.faces.shape[1] == 3 and hand.faces.max() == V - 1
    assert len(hand.joint_names) == 16 and len(hand.keypoint_names) == 21 and len(hand.parents) == 16


def test_rest_mesh_watertight_and_outward(hand):
    faces = hand.faces.numpy()
    assert is_watertight(faces)
    v = hand().vertices[0].double().numpy()
    assert signed_volume(v, faces) > 0


def test_joints_equal_transform_translations(hand, batch):
    out = hand(*batch)
    joints16 = openpose_to_mano_tips(out.joints)[:, :16]
    torch.testing.assert_close(out.transforms[:, :, :3, 3], joints16)
    # tips are the tip vertices
    torch.testing.assert_close(openpose_to_mano_tips(out.joints)[:, 16:], out.vertices[:, hand.tip_vertex_ids])
    # transforms are rigid
    R = out.transforms[:, :, :3, :3]
    torch.testing.assert_close(R @ R.transpose(-1, -2), torch.eye(3).expand_as(R), atol=1e-5, rtol=0)
    torch.testing.assert_close(out.transforms[:, :, 3], torch.tensor([0.0, 0, 0, 1]).expand(4, 16, 4))


def test_transforms_compose_local_rotations(hand, batch):
    pose, shape, transl = batch
    out = hand(pose, shape, transl)
    R_local = axis_angle_to_matrix(pose)
    for j, p in enumerate(hand.parents):
        expected = R_local[:, j] if p < 0 else out.transforms[:, p, :3, :3] @ R_local[:, j]
        torch.testing.assert_close(out.transforms[:, j, :3, :3], expected, atol=1e-5, rtol=0)


def test_bone_lengths_do_not_depend_on_pose(hand, batch):
    pose, shape, transl = batch
    posed = openpose_to_mano_tips(hand(pose, shape, transl).joints)
    rest = openpose_to_mano_tips(hand(torch.zeros_like(pose), shape, transl).joints)
    for j, p in enumerate(hand.parents):
        if p >= 0:
            torch.testing.assert_close((posed[:, j] - posed[:, p]).norm(dim=-1), (rest[:, j] - rest[:, p]).norm(dim=-1), atol=1e-6, rtol=0)


def test_translation_and_zero_pose(hand, batch):
    pose, shape, transl = batch
    a = hand(pose, shape)
    b = hand(pose, shape, transl)
    torch.testing.assert_close(b.vertices, a.vertices + transl[:, None], atol=1e-6, rtol=0)
    rest = hand(shape=shape)
    expected = hand.v_template + torch.einsum("vck,bk->bvc", hand.shapedirs, shape)
    torch.testing.assert_close(rest.vertices, expected, atol=1e-6, rtol=0)


def test_global_rotation_rotates_about_the_wrist(hand):
    R = axis_angle_to_matrix(torch.tensor([[0.3, -1.2, 0.5]]))
    pose = torch.zeros(1, 16, 3)
    pose[0, 0] = torch.tensor([0.3, -1.2, 0.5])
    rest, posed = hand(), hand(pose)
    wrist = hand.rest_joints()[0, 0]
    expected = (rest.vertices - wrist) @ R[0].T + wrist
    torch.testing.assert_close(posed.vertices, expected, atol=1e-6, rtol=0)


def test_keypoints_fast_path_matches_forward(hand, batch):
    torch.testing.assert_close(hand.keypoints(*batch), hand(*batch).joints, atol=1e-6, rtol=0)


def test_float64_and_gradients(hand, batch):
    pose = batch[0].double().requires_grad_(True)
    out = hand(pose, batch[1].double(), batch[2].double())
    assert out.vertices.dtype == torch.float64
    out.joints.sum().backward()
    assert torch.isfinite(pose.grad).all() and pose.grad.abs().sum() > 0


def test_bad_inputs_raise_clear_errors(hand):
    with pytest.raises(ValueError, match="expects 48"):
        hand(torch.zeros(2, 15, 3))
    with pytest.raises(ValueError, match="shape must be"):
        hand(torch.zeros(2, 16, 3), torch.zeros(2, 7))
    with pytest.raises(ValueError, match="transl must be"):
        hand(torch.zeros(2, 16, 3), None, torch.zeros(3, 3))
    with pytest.raises(ValueError, match="unknown hand model"):
        load_hand_model("smpl")
    with pytest.raises(TypeError, match="unknown option"):
        load_hand_model("open", flat_hand_mean=False)


def test_hand_length_is_wrist_to_middle_fingertip_and_grows_with_scale():
    from chord.hand.measure import hand_length

    hand = load_hand_model()
    shapes = torch.zeros(3, 10)
    shapes[1, 0], shapes[2, 0] = 2.0, -2.0  # coefficient 0: overall scale
    length = hand_length(hand, shapes)
    assert length[0].item() == pytest.approx(0.185, abs=1e-3)  # the calibrated adult mean
    assert length[2] < length[0] < length[1]
    out = hand.articulate(torch.zeros(1, 16, 3), shapes[1:2])
    assert length[1].item() == pytest.approx((out.joints[0, 12] - out.joints[0, 0]).norm().item(), rel=1e-6)
