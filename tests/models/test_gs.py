"""G_S: its feature streams on hand-made cases, the switches, and an overfit on one object."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
import torch
import trimesh

from chord.geometry.rotations import axis_angle_to_matrix
from chord.models.batches import GSBatch
from chord.models.features import appearance_features, map_pyramid, project_normalised, sample_maps
from chord.models.gs import VARIANTS, ChordSDF, GSConfig, gs_loss, prior_frames
from chord.models.shape_codes import ShapeCodeVolume
from chord.objects.categories import category_names

K = torch.tensor([[[100.0, 0, 32], [0, 100.0, 24], [0, 0, 1]]])


def _pixel_point(u: float, v: float, z: float) -> torch.Tensor:
    """The camera point at depth z that projects to pixel position (u, v)."""
    return torch.tensor([(u - 32) * z / 100, (v - 24) * z / 100, z])


def test_a_point_projecting_to_a_pixel_centre_samples_that_pixel():
    maps = torch.arange(48 * 64, dtype=torch.float32).reshape(1, 1, 48, 64)
    p = _pixel_point(10.5, 7.5, 0.4)[None, None]  # the centre of row 7, column 10
    grid = project_normalised(p, K, (48, 64))
    assert sample_maps(maps, grid).item() == pytest.approx(7 * 64 + 10)
    behind = torch.tensor([[[0.0, 0.0, -0.1]]])
    assert sample_maps(maps + 1, project_normalised(behind, K, (48, 64))).item() == 0.0


def test_mapping_the_pyramid_before_sampling_equals_mapping_the_samples():
    g = torch.Generator().manual_seed(0)
    pyramid = [torch.randn(2, c, s, s, generator=g) for c, s in ((4, 16), (8, 8), (16, 4))]
    weight = torch.randn(5, 28, generator=g)
    grid = torch.rand(2, 30, 2, generator=g) * 2.2 - 1.1  # some outside the image (zero padding)
    mapped = sum(sample_maps(level, grid) for level in map_pyramid(pyramid, weight))
    sampled = torch.cat([sample_maps(level, grid) for level in pyramid], dim=-1)  # (B,N,28)
    assert torch.allclose(mapped, sampled @ weight.T, atol=1e-5)
    with pytest.raises(ValueError, match="a map of 27 channels for a pyramid of 28"):
        map_pyramid(pyramid, weight[:, :27])


def test_appearance_feature_equals_the_map_values_at_a_pixel():
    H, W = 48, 64
    hand_depth, obj_depth = torch.zeros(1, H, W), torch.zeros(1, H, W)
    hand_n, obj_n = torch.zeros(1, 3, H, W), torch.zeros(1, 3, H, W)
    hand_depth[0, 5:10, 8:14] = 0.45
    hand_n[0, :, 5:10, 8:14] = torch.tensor([0.0, 0.6, -0.8])[:, None, None]
    obj_depth[0, 7, 10] = 0.5
    obj_n[0, :, 7, 10] = torch.tensor([0.0, 0.0, -1.0])
    f = appearance_features(_pixel_point(10.5, 7.5, 0.4)[None, None], K, hand_depth, hand_n, obj_depth, obj_n)[0, 0]
    assert f.shape == (8,)
    assert torch.allclose(f[:6], torch.tensor([0.0, 0.6, -0.8, 0.0, 0.0, -1.0]))
    assert f[6].item() == pytest.approx((0.45 - 0.4) / 0.1, abs=1e-5)  # the point lies 5 cm in front of the hand
    assert f[7].item() == pytest.approx((0.5 - 0.4) / 0.1, abs=1e-5)
    off = appearance_features(_pixel_point(40.5, 30.5, 0.4)[None, None], K, hand_depth, hand_n, obj_depth, obj_n)
    assert torch.equal(off, torch.zeros(1, 1, 8))  # empty maps there


def test_appearance_variants_are_parts_of_the_separate_maps_or_their_z_buffer():
    g = torch.Generator().manual_seed(1)
    H, W = 48, 64
    hand_depth = torch.where(torch.rand(1, H, W, generator=g) > 0.5, 0.4 + 0.1 * torch.rand(1, H, W, generator=g), 0)
    obj_depth = torch.where(torch.rand(1, H, W, generator=g) > 0.5, 0.4 + 0.1 * torch.rand(1, H, W, generator=g), 0)
    hand_n, obj_n = torch.randn(1, 3, H, W, generator=g), torch.randn(1, 3, H, W, generator=g)
    pts = torch.stack([_pixel_point(u + 0.5, v + 0.5, 0.42) for u, v in ((10, 7), (30, 20), (50, 40))])[None]
    args = (pts, K, hand_depth, hand_n, obj_depth, obj_n)
    sep = appearance_features(*args)
    assert torch.equal(appearance_features(*args, maps="normals"), sep[..., :6])
    assert torch.equal(appearance_features(*args, maps="depths"), sep[..., 6:])
    joint = appearance_features(*args, maps="joint")
    assert joint.shape == (1, 3, 4)
    for k, (u, v) in enumerate(((10, 7), (30, 20), (50, 40))):  # at a pixel centre: the nearer surface's values
        dh, do = hand_depth[0, v, u].item(), obj_depth[0, v, u].item()
        hand_first = dh > 0 and (do <= 0 or dh <= do)
        n = (hand_n if hand_first else obj_n)[0, :, v, u]
        d = dh if hand_first else do
        assert torch.allclose(joint[0, k, :3], n if d > 0 else torch.zeros(3), atol=1e-6)
        assert joint[0, k, 3].item() == pytest.approx((d - 0.42) / 0.1 if d > 0 else 0.0, abs=1e-5)
    with pytest.raises(ValueError, match="unknown appearance maps 'rgb'"):
        appearance_features(*args, maps="rgb")
    widths = {m: replace(GSConfig(), appearance_maps=m).input_width() for m in ("separate", "joint", "normals", "depths")}
    assert widths == {"separate": 94, "joint": 90, "normals": 92, "depths": 88}


def test_shape_volume_scatters_codes_to_their_voxels_and_samples_them_back():
    anchors = torch.tensor([[[0.01, 0.02, 0.03], [-0.05, 0.0, 0.04]]])
    vol = ShapeCodeVolume(anchors, cube_lo=torch.tensor([[-0.08, -0.08, -0.08]]), cube_side=torch.tensor([0.16]),
                          code_dim=4, out_dim=3, resolution=8)
    grid = vol.scatter(torch.tensor([0]))
    assert grid.shape == (1, 4, 8, 8, 8)
    ix = vol.voxel_index(anchors, torch.tensor([0]))[0]
    assert ix.tolist() == [[4, 5, 5], [1, 4, 6]]  # floor((p + 0.08) / 0.02)
    assert torch.allclose(grid[0, :, 4, 5, 5], vol.codes[0, 0]) and torch.allclose(grid[0, :, 1, 4, 6], vol.codes[0, 1])
    assert (grid.abs().sum(1) > 0).sum() == 2
    # sampling at a voxel centre returns that voxel of the volume, in (ix, iy, iz) order
    volumes = torch.randn(1, 3, 8, 8, 8)
    centre = torch.tensor([[[-0.08 + 0.02 * 2.5, -0.08 + 0.02 * 6.5, -0.08 + 0.02 * 1.5]]])
    assert torch.allclose(vol.sample(volumes, centre, torch.tensor([0]))[0, 0], volumes[0, :, 2, 6, 1], atol=1e-6)
    outside = torch.tensor([[[0.5, 0.0, 0.0]]])
    assert torch.equal(vol.sample(volumes, outside, torch.tensor([0])), torch.zeros(1, 1, 3))


def _frames(anchors: int = 64):
    meshes = {name: trimesh.creation.box(extents=[0.06 + 0.01 * i, 0.1, 0.05]) for i, name in enumerate(category_names())}
    return prior_frames(meshes, anchors=anchors, margin=1.3)


def _batch(B: int = 2, N: int = 50, H: int = 64) -> GSBatch:
    g = torch.Generator().manual_seed(0)
    T = torch.eye(4).repeat(B, 1, 1)
    T[:, :3, :3] = axis_angle_to_matrix(torch.randn(B, 3, generator=g) * 0.5)
    T[:, :3, 3] = torch.tensor([0.0, 0.0, 0.45])
    hand = torch.eye(4).repeat(B, 16, 1, 1)
    hand[..., :3, 3] = torch.randn(B, 16, 3, generator=g) * 0.03 + torch.tensor([0.0, 0.0, 0.45])
    Kb = torch.tensor([[200.0, 0, H / 2], [0, 200.0, H / 2], [0, 0, 1]]).repeat(B, 1, 1)
    centre = torch.tensor([0.0, 0.0, 0.45])
    return GSBatch(image=torch.rand(B, 3, H, H, generator=g), K=Kb, T_cam_prior=T, hand_transforms=hand,
                   hand_keypoints=torch.randn(B, 21, 3, generator=g) * 0.03 + centre,
                   hand_surface=torch.randn(B, 40, 3, generator=g) * 0.03 + centre,
                   hand_surface_normals=torch.nn.functional.normalize(torch.randn(B, 40, 3, generator=g), dim=-1),
                   hand_depth=torch.rand(B, H, H, generator=g), hand_normal=torch.randn(B, 3, H, H, generator=g),
                   obj_depth=torch.rand(B, H, H, generator=g), obj_normal=torch.randn(B, 3, H, H, generator=g),
                   category_index=torch.tensor([0, 3])[:B],
                   points_cam=torch.randn(B, N, 3, generator=g) * 0.05 + centre,
                   sdf=torch.randn(B, N, generator=g) * 0.01)


def test_feature_widths_follow_the_switches():
    frames = _frames()
    batch = _batch()
    assert GSConfig().input_width() == 94  # the paper's 94-d input
    for name, config, width in [("chord", VARIANTS["chord"], 94), ("alignsdf_c", VARIANTS["alignsdf_c"], 22),
                                ("ihoi_c", VARIANTS["ihoi_c"], 70),
                                ("no shape", replace(GSConfig(), use_shape=False), 78),
                                ("no image", replace(GSConfig(), use_image=False), 78)]:
        net = ChordSDF(replace(config, input_size=64), frames)
        assert net.decoder.in_dim == width, name
        assert net.features(net.encode(batch), batch.points_cam).shape == (2, 50, width), name
        assert hasattr(net, "backbone") == config.use_image and hasattr(net, "shape") == config.use_shape
    with pytest.raises(ValueError, match="every feature stream is off"):
        GSConfig(use_points=False, use_image=False, use_appearance=False, use_shape=False, use_pose=False)


def test_points_and_pose_streams_on_hand_made_frames():
    frames = _frames()
    batch = _batch(B=1, N=1)
    net = ChordSDF(replace(GSConfig(), input_size=64, use_image=False, use_appearance=False, use_shape=False), frames)
    T = batch.T_cam_prior[0]
    on_prior = torch.tensor([0.02, -0.03, 0.01])
    x = (T[:3, :3] @ on_prior + T[:3, 3])[None, None]  # a point of the posed prior
    f = net.features(net.encode(batch), x)[0, 0]
    assert torch.allclose(f[3:6] * 0.1, on_prior, atol=1e-6)  # the canonical x is that point on the prior
    joint = batch.hand_transforms[0, 5, :3, 3][None, None]  # a joint's own origin
    f = net.features(net.encode(batch), joint)[0, 0]
    assert torch.allclose(f[6 + 15 : 6 + 18], torch.zeros(3), atol=1e-6)  # is zero in that joint's frame


def test_prior_frames_mark_the_categories_without_a_prior():
    one = prior_frames({"box": trimesh.creation.box(extents=[0.1, 0.2, 0.1])}, anchors=8, margin=1.2)
    assert one.known.tolist() == [name == "box" for name in category_names()]
    with pytest.raises(ValueError, match="got \\['cup'\\]"):
        prior_frames({"cup": trimesh.creation.box()}, anchors=8, margin=1.2)
    f = _frames(anchors=32)
    assert f.anchors.shape == (6, 32, 3) and f.cube_side[0].item() == pytest.approx(0.1 * 1.3, rel=1e-5)


def _fit(net: ChordSDF, batch: GSBatch, steps: int, lr: float) -> None:
    """``steps`` Adam steps of G_S's loss on one batch."""
    opt = torch.optim.Adam(net.parameters(), lr=lr)
    for _ in range(steps):
        loss = gs_loss(net(batch), batch, net.config)["total"]
        opt.zero_grad()
        loss.backward()
        opt.step()


@pytest.mark.slow
def test_overfit_one_object_reaches_a_small_sdf_error():
    torch.manual_seed(0)
    frames = _frames()
    batch = _batch(B=1, N=512)
    R, t = batch.T_cam_prior[0, :3, :3], batch.T_cam_prior[0, :3, 3]
    g = torch.Generator().manual_seed(1)
    can = (torch.rand(512, 3, generator=g) - 0.5) * 0.12
    batch.points_cam = (can @ R.T + t)[None]
    batch.sdf = (can.norm(dim=-1) - 0.04)[None]  # a 4 cm sphere at the prior's centre
    config = replace(GSConfig(), input_size=64, width=64, clamp=0.05, use_image=False,  # BatchNorm at B=1 is noise
                     shape_resolution=8)
    net = ChordSDF(config, frames)
    _fit(net, batch, steps=300, lr=2e-3)
    net.eval()
    with torch.no_grad():
        err = (net(batch) - batch.sdf).abs().mean().item()
    assert err < 2e-3  # under 2 mm mean error on a shape with SDF values up to 6 cm
    assert np.isfinite(err)


def test_the_weights_carry_their_priors():
    meshes = {"box": trimesh.creation.box(extents=[0.1, 0.2, 0.1]), "mug": trimesh.creation.icosphere(radius=0.05)}
    net = ChordSDF(replace(GSConfig(), input_size=64), prior_frames(meshes, anchors=16, margin=1.2))
    back = net.prior_meshes()
    assert sorted(back) == ["box", "mug"]
    for name, mesh in meshes.items():
        assert np.allclose(back[name].vertices, mesh.vertices, atol=1e-7) and np.array_equal(back[name].faces, mesh.faces)
    assert {"prior_vertices", "prior_faces", "prior_counts", "known_categories"} <= set(net.state_dict())


def test_sparse_shape_network_stays_near_the_anchors():
    pytest.importorskip("spconv")
    anchors = torch.tensor([[[0.0, 0.0, 0.0], [0.01, 0.0, 0.0]]])
    vol = ShapeCodeVolume(anchors, cube_lo=torch.tensor([[-0.08, -0.08, -0.08]]), cube_side=torch.tensor([0.16]),
                          code_dim=4, out_dim=3, resolution=16, channels=4, conv="sparse")
    v = vol.volumes(torch.tensor([0]))
    assert v.shape == (1, 3, 16, 16, 16)
    active = v.abs().sum(1)[0] > 0
    near = torch.zeros(16, 16, 16, dtype=torch.bool)
    near[5:13, 5:12, 5:12] = True  # the anchors' voxels (8, 8, 8) and (9, 8, 8) grown by three voxels
    assert active.any() and not (active & ~near).any()
    v.sum().backward()
    assert vol.codes.grad is not None and vol.codes.grad.abs().sum() > 0
    net = ChordSDF(replace(GSConfig(), input_size=64, shape_conv="sparse", shape_resolution=8), _frames())
    batch = _batch()
    assert net(batch).shape == (2, 50)


def test_an_untrained_residual_form_returns_the_posed_prior():
    box = trimesh.creation.box(extents=[0.06, 0.1, 0.04])
    frames = prior_frames({"mug": box}, anchors=16, margin=1.3, grid=32)
    net = ChordSDF(replace(GSConfig(), input_size=64, use_image=False, use_shape=False), frames)  # as built: no zeroing
    batch = _batch(B=1, N=1)
    batch.category_index = torch.tensor([category_names().index("mug")])
    T = batch.T_cam_prior[0]
    can = torch.tensor([[0.0, 0.0, 0.0], [0.0, 0.05, 0.0], [0.0, 0.03, 0.0], [0.0, 0.2, 0.0]])  # centre, face, inside, far
    x = (can @ T[:3, :3].T + T[:3, 3])[None]
    d = net.query(net.encode(batch), x)[0]
    assert d[0].item() == pytest.approx(-0.02, abs=3e-3)  # 2 cm inside (trilinear on 4 mm cells) (the nearest faces: z = +-2 cm)
    assert abs(d[1].item()) < 3e-3 and d[2].item() == pytest.approx(-0.02, abs=3e-3)
    assert d[3].item() > 0.01  # beyond the grid: its positive border value, no spurious surface


def _sphere_prior_net(**changes) -> tuple[ChordSDF, GSBatch]:
    frames = prior_frames({"mug": trimesh.creation.icosphere(subdivisions=4, radius=0.03)}, anchors=16, margin=2.0,
                          grid=48)
    net = ChordSDF(replace(GSConfig(), input_size=64, prior_scale=True, decoder=False, **changes), frames)
    batch = _batch(B=1, N=1)
    batch.category_index = torch.tensor([category_names().index("mug")])
    batch.prior_depth, batch.prior_normal = batch.hand_depth.clone(), batch.hand_normal.clone()
    return net, batch


def test_the_scaled_prior_is_stretched_along_its_own_axes():
    net, batch = _sphere_prior_net()
    ctx = net.encode(batch)
    T = batch.T_cam_prior[0]
    can = torch.tensor([[0.03, 0.0, 0.0], [0.06, 0.0, 0.0], [0.0, 0.03, 0.0], [0.0, 0.0, 0.0]])
    x = (can @ T[:3, :3].T + T[:3, 3])[None]
    untrained = net.query(ctx, x)[0]  # the head starts at zero: the prior itself (a 3 cm sphere)
    assert abs(untrained[0].item()) < 1e-3 and untrained[1].item() == pytest.approx(0.03, abs=2e-3)  # 2.5 mm cells
    ctx.prior_log_scale = torch.tensor([[float(np.log(2.0)), 0.0, 0.0]])  # twice as long along canonical x
    ctx.prior_shift = torch.tensor([[0.0, 0.01, 0.0]])
    d = net.query(ctx, x)[0]
    assert abs(d[1].item()) < 2e-3  # the surface moved from x = 3 to 6 cm
    assert d[2].item() == pytest.approx(-0.01, abs=2e-3)  # y = 3 cm is now 1 cm inside the shifted sphere ...
    assert d[3].item() == pytest.approx(-0.02, abs=2e-3)  # ... whose centre is at y = 1 cm
    scale, shift = ChordSDF.prior_scaling(ctx)
    assert np.allclose(scale, [[2, 1, 1]]) and np.allclose(shift, [[0, 0.01, 0]])


def test_a_short_training_run_teaches_the_scale_head_a_larger_instance():
    torch.manual_seed(0)
    net, batch = _sphere_prior_net(scale_width=8)
    T = batch.T_cam_prior[0]
    g = torch.Generator().manual_seed(2)
    can = (torch.rand(256, 3, generator=g) - 0.5) * 0.1
    batch.points_cam = (can @ T[:3, :3].T + T[:3, 3])[None]
    batch.sdf = (can / torch.tensor([0.04, 0.03, 0.03])).norm(dim=-1)[None] * 0.03 - 0.03  # an ellipsoid, 4 cm on x
    first = gs_loss(net(batch), batch, net.config)["total"].item()
    _fit(net, batch, steps=60, lr=3e-3)
    last = gs_loss(net(batch), batch, net.config)["total"].item()
    scale, _ = ChordSDF.prior_scaling(net.encode(batch))
    assert last < 0.3 * first and scale[0, 0] == pytest.approx(4 / 3, abs=0.08)
    assert scale[0, 1] == pytest.approx(1.0, abs=0.08) and scale[0, 2] == pytest.approx(1.0, abs=0.08)


def test_the_prior_only_forms_need_the_prior_residual():
    from chord.config import ConfigError

    with pytest.raises(ConfigError, match="need prior_residual=true"):
        replace(GSConfig(), prior_residual=False, prior_scale=True).check()
    with pytest.raises(ConfigError, match="need prior_residual=true"):
        replace(GSConfig(), prior_residual=False, decoder=False).check()
    net, batch = _sphere_prior_net()
    assert net.decoder is None and not hasattr(net, "backbone")
    batch.prior_depth = None
    with pytest.raises(ValueError, match="prior_depth"):
        net.encode(batch)


def test_the_exact_prior_sdf_keeps_a_blade_the_grid_loses():
    blade = trimesh.creation.box(extents=[0.2, 0.03, 0.002])  # a 2 mm blade in a 26 cm cube: 5 mm grid cells
    frames = prior_frames({"knife": blade}, anchors=16, margin=1.3, grid=48)
    batch = _batch(B=1, N=1)
    batch.category_index = torch.tensor([category_names().index("knife")])
    T = batch.T_cam_prior[0]
    x = (torch.tensor([[0.05, 0.0, 0.0]]) @ T[:3, :3].T + T[:3, 3])[None]  # inside the blade, 1 mm from both faces
    for prior_sdf, inside in (("grid", False), ("mesh", True)):
        net = ChordSDF(replace(GSConfig(), input_size=64, decoder=False, prior_sdf=prior_sdf), frames)
        d = net.query(net.encode(batch), x)[0, 0].item()
        assert (d < 0) == inside
        if inside:
            assert d == pytest.approx(-0.001, abs=1e-5)
