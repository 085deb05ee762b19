"""Training G_N and G_S: the samples (perturbed poses, rendered maps), both stages, resume."""

from __future__ import annotations

import functools
from dataclasses import replace

import numpy as np
import pytest
import torch

import chord.train.chord as chord_training
from chord.data.comic import ComicDataset
from chord.hand import load_hand_model
from chord.models.batches import GNBatch, GSBatch, collate
from chord.models.gn import GNConfig, NormalDepthNet
from chord.models.gs import gs_loss
from chord.objects.categories import category_names
from chord.prior.base import prior_meshes
from chord.recon.inputs import PriorRenderer
from chord.recon.models import load_chord
from chord.train.chord import SampleCache, build_network, stage_experiment, train_chord
from chord.train.chord_data import ChordSamples, downsample_maps
from chord.train.perturb import PerturbConfig
from tests.conftest import tiny_chord_experiment


def test_prior_meshes_read_by_category_and_method(tiny_priors):
    meshes = prior_meshes(tiny_priors, "dit", ["box"])
    assert np.allclose(meshes["box"].extents, [0.08, 0.12, 0.05])
    with pytest.raises(FileNotFoundError, match="no voxel prior of box; build it with `chord prior build"):
        prior_meshes(tiny_priors, "voxel", ["box"])


def test_block_average_of_maps_keeps_half_covered_blocks():
    depth = torch.zeros(4, 4)
    depth[:2, :2] = torch.tensor([[0.4, 0.6], [0.0, 0.0]])  # half covered: kept, mean of the covered
    depth[2, 2] = 0.5  # a quarter covered: empty
    normal = torch.zeros(3, 4, 4)
    normal[2][depth > 0] = -1.0
    d, n = downsample_maps(depth, normal, 2)
    assert torch.allclose(d, torch.tensor([[0.5, 0.0], [0.0, 0.0]]))
    assert torch.allclose(n[:, 0, 0], torch.tensor([0.0, 0.0, -1.0])) and n[:, 1, 1].abs().sum() == 0


def test_unperturbed_samples_render_the_dataset_maps(tiny_dataset, tiny_priors):
    meshes = prior_meshes(tiny_priors, "dit", ["box", "bottle"])
    none = PerturbConfig(rotation_deg=0, translation_mm=0, hand_pose_rad=0, hand_translation_mm=0)
    hand = load_hand_model("open")
    ds = ChordSamples(tiny_dataset, "train", "gs", 64, PriorRenderer(meshes), hand, none, sdf_points=64, progress=False)
    raw = ComicDataset(tiny_dataset, "train", sdf_points=0)[0]
    item = ds[0]
    assert isinstance(item, GSBatch) and item.sdf is not None and item.obj_depth is not None
    assert item.category_index.item() == category_names().index(raw["category"])
    assert torch.allclose(item.T_cam_prior, raw["T_cam_obj"])
    both = (item.hand_depth > 0) & (raw["hand_depth"] > 0)
    assert (item.hand_depth > 0).eq(raw["hand_depth"] > 0).float().mean() > 0.995  # the hand re-rendered
    assert torch.allclose(item.hand_depth[both], raw["hand_depth"][both], atol=5e-4)  # float16 storage (half an ulp at 0.5 m)
    assert item.points_cam.shape == (64, 3) and item.sdf.shape == (64,)
    inst = ds.data._instance(raw["instance_id"])  # the SDF samples are the instance's, moved into the camera
    T = raw["T_cam_obj"].double().numpy()
    pts_obj = (item.points_cam.double().numpy() - T[:3, 3]) @ T[:3, :3]
    d, j = __import__("scipy.spatial", fromlist=["cKDTree"]).cKDTree(inst["sdf_points"]).query(pts_obj)
    assert d.max() < 1e-5 and np.allclose(inst["sdf"][j], item.sdf.numpy(), atol=1e-6)
    gn = ChordSamples(tiny_dataset, "train", "gn", 32, PriorRenderer(meshes), hand, PerturbConfig(), progress=False)
    g = gn[0]
    assert isinstance(g, GNBatch) and g.prior_depth.shape == (32, 32) and g.prior_normal.shape == (3, 32, 32)
    assert g.z_ref.item() == pytest.approx(raw["T_cam_obj"][2, 3].item(), abs=0.03)  # perturbed by ~5 mm
    assert not torch.equal(g.prior_depth, torch.zeros(32, 32))


def brute_force_sdf(vertices: np.ndarray, faces: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Signed distance (negative inside) by brute force: the nearest of all triangles, and the sign from the
    winding number (the triangles' solid angles, van Oosterom and Strackee)."""
    import trimesh

    tri = np.asarray(vertices, np.float64)[np.asarray(faces)]
    out = np.empty(len(points))
    for k, p in enumerate(points):
        closest = trimesh.triangles.closest_point(tri, np.repeat(p[None], len(tri), 0))
        a, b, c = (tri[:, i] - p for i in range(3))
        la, lb, lc = (np.linalg.norm(x, axis=1) for x in (a, b, c))
        num = np.einsum("ij,ij->i", a, np.cross(b, c))
        den = la * lb * lc + np.einsum("ij,ij->i", a, b) * lc + np.einsum("ij,ij->i", a, c) * lb + np.einsum(
            "ij,ij->i", b, c) * la
        winding = np.arctan2(num, den).sum() / (2 * np.pi)
        out[k] = np.linalg.norm(closest - p, axis=1).min() * (-1 if abs(winding) > 0.5 else 1)
    return out


def test_gs_items_mix_in_far_field_samples_from_a_ball_around_the_extraction_cube(tiny_dataset, tiny_priors):
    meshes = prior_meshes(tiny_priors, "dit", ["box", "bottle"])
    none = PerturbConfig(rotation_deg=0, translation_mm=0, hand_pose_rad=0, hand_translation_mm=0)
    common = dict(stage="gs", size=32, priors=PriorRenderer(meshes), hand=load_hand_model("open"), perturb=none,
                  sdf_points=64, progress=False)
    ds = ChordSamples(tiny_dataset, "train", far_fraction=0.25, far_radius=2.4, **common)
    item, raw = ds[0], ComicDataset(tiny_dataset, "train", sdf_points=0)[0]
    T = raw["T_cam_obj"].double().numpy()
    pts_obj = (item.points_cam.double().numpy() - T[:3, 3]) @ T[:3, :3]
    near, far = pts_obj[:48], pts_obj[48:]  # 64 - round(0.25 * 64) from the instance's own samples, then 16 far
    assert item.points_cam.shape == (64, 3)
    prior = meshes[raw["category"]]
    centre = (prior.vertices.min(0) + prior.vertices.max(0)) / 2
    radius = np.linalg.norm(prior.vertices - centre, axis=1).max()
    bank = ds.bank(raw["instance_id"])["far_points"]  # 8192 points, uniform in the ball of 2.4 prior radii
    reach = np.linalg.norm(bank - centre, axis=1) / radius
    assert reach.max() <= 2.4 + 1e-6 and reach.max() > 2.35  # past the cube's corners (1.3 sqrt(3) = 2.25)
    assert np.median(reach) == pytest.approx(2.4 * 0.5 ** (1 / 3), abs=0.03)  # uniform: half the volume inside
    assert __import__("scipy.spatial", fromlist=["cKDTree"]).cKDTree(bank).query(far)[0].max() < 1e-6
    inst = ds.data._instance(raw["instance_id"])
    assert np.allclose(item.sdf.numpy()[48:], brute_force_sdf(inst["vertices"], inst["faces"], far), atol=1e-5)
    d = __import__("scipy.spatial", fromlist=["cKDTree"]).cKDTree(inst["sdf_points"]).query(near)[0]
    assert d.max() < 1e-5
    again = ChordSamples(tiny_dataset, "train", far_fraction=0.25, far_radius=2.4, **common)[0]
    assert torch.equal(again.points_cam, item.points_cam)  # same seed, same draw
    assert len(ChordSamples(tiny_dataset, "train", far_fraction=0.0, **common)[0].points_cam) == 64


def test_samples_on_disk_equal_those_in_memory_and_resume(tiny_dataset, tiny_priors, tmp_path, monkeypatch):
    meshes = prior_meshes(tiny_priors, "dit", ["box", "bottle"])
    common = dict(stage="gs", size=32, priors=PriorRenderer(meshes), hand=load_hand_model("open"), perturb=PerturbConfig(),
                  variants=2, sdf_points=64, far_fraction=0.25, progress=False)
    memory = ChordSamples(tiny_dataset, "train", **common)
    disk = ChordSamples(tiny_dataset, "train", store=tmp_path / "s", **common)
    assert memory.store is None and disk.store == tmp_path / "s" and disk.items is None
    files = sorted((tmp_path / "s").glob("*.npz"))
    assert len(files) == len(disk) == len(memory) and len(list((tmp_path / "s" / "banks").glob("*.npz"))) > 0
    for k in range(len(disk)):
        a, b = memory[k], disk[k]
        for name in ("image", "T_cam_prior", "hand_depth", "obj_depth", "points_cam", "sdf"):
            assert torch.equal(getattr(a, name), getattr(b, name)), name
    # small splits stay in memory below memory_samples
    assert ChordSamples(tiny_dataset, "train", store=tmp_path / "m", memory_samples=10_000, **common).store is None
    # resume: only the missing sample is prepared again
    files[1].unlink()
    calls = []
    original = ChordSamples._prepare
    monkeypatch.setattr(ChordSamples, "_prepare", lambda self, i, *a: calls.append(i) or original(self, i, *a))
    again = ChordSamples(tiny_dataset, "train", store=tmp_path / "s", **common)
    assert calls == [1] and torch.equal(again[1].sdf, memory[1].sdf)
    files[0].write_bytes(b"not an npz")
    with pytest.raises(ValueError, match=r"000000\.npz: an unreadable prepared sample .*delete it and rerun"):
        again[0]


def _clamped_l1(pred: np.ndarray, target: np.ndarray, clamp: float) -> float:
    """G_S's loss written out independently: the mean over every point of |clip(pred) - clip(target)| / clamp."""
    return float(np.mean(np.abs(np.clip(pred, -clamp, clamp) - np.clip(target, -clamp, clamp))) / clamp)


@pytest.mark.slow
def test_both_stages_train_and_resume_and_log_the_validation_loss_of_their_weights(tiny_dataset, tiny_priors,
                                                                                    tmp_path, monkeypatch):
    prepared = []

    class Counted(chord_training.ChordSamples):
        def __init__(self, *args, **kwargs):
            prepared.append(args[1])
            super().__init__(*args, **kwargs)

    monkeypatch.setattr(chord_training, "ChordSamples", Counted)
    e = tiny_chord_experiment(tiny_priors)
    tiny_train = e.gs.train
    cache = SampleCache()
    runs = train_chord(tiny_dataset, tmp_path / "run", e, progress=False, cache=cache)
    assert set(runs) == {"gn", "gs"}
    assert prepared == ["train", "val"] * 2  # each stage prepares its samples
    # the logged validation loss is the loss of the saved weights on the validation samples, computed here anew
    gs_stage = stage_experiment(e, "gs")
    net = load_chord(None, runs["gs"].last).gs
    _, val = cache.samples  # the cache holds the last stage's (G_S's) samples
    preds, targets = [], []
    with torch.no_grad():
        for i in range(len(val)):
            batch = val[i].batched()
            preds.append(net(batch).numpy())
            targets.append(batch.sdf.numpy())
    want = _clamped_l1(np.concatenate(preds, 1), np.concatenate(targets, 1), gs_stage.gs.clamp)
    assert runs["gs"].metrics["val/total"] == pytest.approx(want, rel=1e-5)
    longer = replace(e, gs=replace(e.gs, train=replace(tiny_train, epochs=2)))
    again = train_chord(tiny_dataset, tmp_path / "run", longer, stage="gs", resume=True, progress=False, cache=cache)
    assert again["gs"].resumed_from_epoch == 1
    assert len(prepared) == 4  # the same data, settings, seed and G_N: G_S's samples were taken from the cache
    train_chord(tiny_dataset, tmp_path / "run2", longer, stage="gn", progress=False)
    assert len(prepared) == 6  # no cache given: prepared afresh
    gs = stage_experiment(longer, "gs")
    gn_ckpt = tmp_path / "run" / "gn" / "checkpoints" / "last.ckpt"
    key = chord_training.samples_key(tiny_dataset, gs, ["box", "bottle"], gn_ckpt)
    other_seed = replace(gs, train=replace(gs.train, seed=1))
    assert chord_training.samples_key(tiny_dataset, other_seed, ["box", "bottle"], gn_ckpt) != key
    assert chord_training.samples_key(tiny_dataset, gs, ["box", "bottle"], None) != key
    assert stage_experiment(e, "gs").gs.width == 16 and stage_experiment(e, "gn").gn.channels == 4
    # a later run may take its priors from G_S weights: the meshes they carry, keyed by the weights file
    from_weights = replace(e.data, priors=str(runs["gs"].last))
    carried = chord_training.load_priors(from_weights, ["box", "bottle"])
    for name, mesh in net.prior_meshes().items():
        assert np.array_equal(carried[name].vertices, mesh.vertices) and np.array_equal(carried[name].faces, mesh.faces)
    with pytest.raises(ValueError, match="carries no prior of mug"):
        chord_training.load_priors(from_weights, ["mug"])
    assert chord_training.samples_key(tiny_dataset, replace(gs, data=from_weights), ["box", "bottle"], gn_ckpt) != key
    # a run may start from trained weights (fine-tuning): the network built holds them; another network's refused
    gn_trained = load_chord(gn_ckpt, runs["gs"].last).gn
    tuned = chord_training.build_network(stage_experiment(replace(e, gn=replace(e.gn, init=str(gn_ckpt))), "gn"), {})
    assert all(torch.equal(a, b) for a, b in zip(tuned.state_dict().values(), gn_trained.state_dict().values(), strict=True))
    fresh = chord_training.build_network(stage_experiment(e, "gn"), {})
    assert not all(torch.equal(a, b) for a, b in zip(fresh.state_dict().values(), gn_trained.state_dict().values(),
                                                      strict=True))
    wrong = stage_experiment(replace(e, gn=replace(e.gn, init=str(gn_ckpt), model=replace(e.gn.model, channels=8))), "gn")
    with pytest.raises(ValueError, match="not weights of this GN"):
        chord_training.build_network(wrong, {})


def test_a_few_steps_lower_each_stage_loss_on_a_fixed_batch_and_the_loss_is_the_clamped_l1(tiny_dataset, tiny_priors):
    e = tiny_chord_experiment(tiny_priors)
    meshes = prior_meshes(tiny_priors, "dit", ["box", "bottle"])
    common = dict(size=32, priors=PriorRenderer(meshes), hand=load_hand_model("open"), sdf_points=64, progress=False)
    for stage in ("gn", "gs"):
        s = stage_experiment(e, stage)
        samples = ChordSamples(tiny_dataset, "train", stage, **common)
        batch = collate([samples[i] for i in range(len(samples))])
        torch.manual_seed(0)
        net = build_network(s, meshes)
        loss = chord_training.GNLoss(s.gn) if stage == "gn" else functools.partial(gs_loss, config=s.gs)
        opt = torch.optim.Adam(net.parameters(), lr=1e-2)
        first = loss(net(batch), batch)["total"]
        if stage == "gs":
            with torch.no_grad():
                want = _clamped_l1(net(batch).numpy(), batch.sdf.numpy(), s.gs.clamp)
            assert first.item() == pytest.approx(want, rel=1e-6)
        for _ in range(30):
            opt.zero_grad()
            loss(net(batch), batch)["total"].backward()
            opt.step()
        last = loss(net(batch), batch)["total"].item()
        # measured (30 steps): G_N 0.67 -> 0.11; G_S 0.59 -> 0.35 (it starts at the posed prior, a good start; after
        # 10 steps it had gone only to 0.55, too close to its start for a test that should not fail by chance)
        assert last < {"gn": 0.5, "gs": 0.8}[stage] * first.item(), stage


def test_gs_samples_carry_the_given_gn_prediction(tiny_dataset, tiny_priors):
    meshes = prior_meshes(tiny_priors, "dit", ["box", "bottle"])
    hand = load_hand_model("open")
    torch.manual_seed(0)
    gn = NormalDepthNet(GNConfig(input_size=32, channels=4, downsamples=2, blocks=1))
    common = dict(size=32, priors=PriorRenderer(meshes), hand=hand, sdf_points=8, progress=False)
    with pytest.raises(ValueError, match="stage 'gs' only"):
        ChordSamples(tiny_dataset, "train", "gn", gn=gn, **common)
    ds = ChordSamples(tiny_dataset, "train", "gs", gn=gn, **common)
    maps = ChordSamples(tiny_dataset, "train", "gn", **common)[0]  # the same draw's G_N inputs
    with torch.no_grad():
        want = gn(maps.batched())
    item = ds[0]
    assert torch.allclose(item.obj_depth, want.obj_depth[0], atol=2e-3)  # float16 storage
    assert torch.allclose(item.obj_normal, want.obj_normal[0], atol=2e-3)
    gt = ChordSamples(tiny_dataset, "train", "gs", **common)[0]
    assert not torch.allclose(item.obj_depth, gt.obj_depth)  # an untrained G_N is not the ground truth


def test_gs_stage_asks_for_the_gn_stage_first(tiny_dataset, tiny_priors, tmp_path):
    e = tiny_chord_experiment(tiny_priors)
    e = replace(e, data=replace(e.data, object_maps="gn"))
    with pytest.raises(ValueError, match=r"no trained G_N .* train --stage gn first"):
        train_chord(tiny_dataset, tmp_path / "run", e, stage="gs", progress=False)


def test_samples_store_location_by_setting(tmp_path):
    import hashlib

    from chord.train.chord import ChordDataConfig, samples_store

    digest = hashlib.sha256(b"key").hexdigest()[:16]
    assert samples_store(tmp_path / "run" / "gs", ChordDataConfig(), "key") == (tmp_path / "run" / "samples" / digest, 4000)
    given = ChordDataConfig(store=str(tmp_path / "shared"), memory_samples=7)
    assert samples_store(tmp_path / "run" / "gs", given, "key") == (tmp_path / "shared" / digest, None)
