"""The Deep Implicit Templates prior: losses, warper, template, instance warps, checkpoints, fitting."""

from __future__ import annotations

import logging

import numpy as np
import pytest
import torch

from chord.config import from_dict, to_dict
from chord.metrics.chamfer import chamfer_mm2
from chord.objects import sample_instance
from chord.objects.sdf import MeshSDF, sample_sdf, sample_surface_points
from chord.prior import build_prior, dit, load_prior
from chord.prior.data import shape_set


@pytest.fixture(autouse=True, scope="module")
def _one_thread():
    """Two torch threads on a loaded 2-core machine slow the small backward passes ~5x."""
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)


# small networks that learn two boxes in ~15 s on 2 cores
FAST = dict(warp_hidden=64, width=64, samples_per_shape=512, mesh_resolution=64)
TINY = dict(latent=8, warp_hidden=16, warp_steps=4, width=32, layers=3, samples_per_shape=256, pair_anchors=16,
            mesh_resolution=24)


def _shapes(meshes, n=20_000, ids=None):
    samples = [sample_sdf(m, n, seed=i) for i, m in enumerate(meshes)]
    return shape_set("box", meshes, [s.points for s in samples], [s.sdf for s in samples], ids)


@pytest.fixture(scope="module")
def two_boxes(tmp_path_factory):
    """A small and a large box (CD between them ~1500 mm^2), trained through build_prior(out=...)."""
    meshes = [sample_instance("box", 1).mesh, sample_instance("box", 2).mesh]
    path = tmp_path_factory.mktemp("dit") / "boxes.prior"
    prior = build_prior("dit", _shapes(meshes), out=path, seed=1, progress=False, epochs=400, **FAST)
    return meshes, prior, path, dit.load_payload(path)


# --------------------------------------------------------------------------- losses and networks


def test_soft_l1_and_huber_values():
    pred, target = torch.tensor([0.05, -0.02, 0.004]), torch.tensor([0.0, 0.01, 0.0])
    # |0.05| - 0.01 = 0.04 (sign(0) = 0: no weight); |-0.03| - 0.01 = 0.02, sign(g) sign(g - p) = +1: x1.5;
    # 0.004 is inside the tolerance
    assert torch.allclose(dit.soft_l1(pred, target, 0.01, 0.5), torch.tensor([0.04, 0.03, 0.0]), atol=1e-7)
    # over-prediction outside (g > 0, p > g): sign(g) sign(g - p) = -1, down-weighted
    assert dit.soft_l1(torch.tensor([0.05]), torch.tensor([0.02]), 0.0, 0.5).item() == pytest.approx(0.015, abs=1e-7)
    x = torch.tensor([0.1, -1.0])
    assert torch.allclose(dit.huber(x, 0.25), torch.tensor([0.005, 0.25 * 1.0 - 0.5 * 0.25**2]))


def test_pointpair_loss_against_a_direct_double_loop():
    rng = np.random.default_rng(0)
    x = rng.uniform(-1, 1, (2, 12, 3))
    d = 0.5 * np.sin(3 * x)  # a non-rigid displacement field, stretching by up to 1.5
    expected = np.mean([
        max(np.linalg.norm(d[s, a] - d[s, b]) / (np.linalg.norm(x[s, a] - x[s, b]) + 1e-3) - 0.5, 0.0)
        for s in range(2) for a in range(4) for b in range(4, 12)
    ])
    got = dit.pointpair_loss(torch.tensor(x), torch.tensor(d), anchors=4, k=0.5).item()
    assert got == pytest.approx(expected, rel=1e-9) and expected > 0.01
    # a translation (the same displacement everywhere) is free; a 2x scaling costs ~1.5 per pair
    assert dit.pointpair_loss(torch.tensor(x), torch.ones(2, 12, 3), 4, 0.5).item() == 0.0
    assert dit.pointpair_loss(torch.tensor(x), torch.tensor(2 * x), 4, 0.5).item() == pytest.approx(1.5, abs=0.01)


def test_warper_steps_scale_and_translate_and_match_lstmcell():
    torch.manual_seed(0)
    w = dit.Warper(latent=5, hidden=16, steps=4)
    codes, pts = torch.randn(50, 5) * 0.3, torch.rand(50, 3) * 2 - 1
    # at initialisation the output layer is ~0: the identity warp
    assert (w(codes, pts)[-1] - pts).abs().max().item() < 1e-3
    # output weights 0, bias (s, t): every step maps p -> (1 + s) p + t
    with torch.no_grad():
        w.out.weight.zero_()
        w.out.bias.copy_(torch.tensor([0.1, 0.0, -0.2, 0.05, -0.1, 0.0]))
    steps = w(codes, pts)
    s, t = torch.tensor([0.1, 0.0, -0.2]), torch.tensor([0.05, -0.1, 0.0])
    expected = pts
    for k in range(4):
        expected = (1 + s) * expected + t
        assert torch.allclose(steps[k], expected, atol=1e-6)
    # the fused LSTM update equals nn.LSTMCell's
    with torch.no_grad():
        w.out.weight.normal_(0, 0.1)
    ref, fast = w.reference_forward(codes, pts), w(codes, pts)
    assert all(torch.allclose(a, b, atol=2e-5) for a, b in zip(ref, fast, strict=True))


def test_config_is_validated():
    with pytest.raises(ValueError, match="^warp_steps: must be a multiple of 4"):
        dit.DITConfig(warp_steps=6)
    dit.DITConfig(warp_steps=6, curriculum=False)
    with pytest.raises(ValueError, match="pair_anchors"):
        dit.DITConfig(pair_anchors=2048, samples_per_shape=1024)
    with pytest.raises(ValueError, match="^colour: Key 'colour' not in 'DITConfig'"):
        from_dict(dit.DITConfig, {"latent": 8, "colour": 1})


# --------------------------------------------------------------------------- the prior


def test_template_of_copies_of_one_shape_is_that_shape():
    box = sample_instance("box", 3).mesh
    prior = build_prior("dit", _shapes([box, box]), progress=False, epochs=150, **FAST)
    other = sample_instance("box", 4).mesh
    cd_same, cd_other = chamfer_mm2(prior.mesh, box, n=10_000), chamfer_mm2(prior.mesh, other, n=10_000)
    # measured 7-8 mm^2 over seeds; 15 mm^2 is an RMS error of ~2.7 mm each way, one marching-cubes
    # voxel (2 x 0.088 m / 63): the network rounds the box's edges; a different box is ~1100 mm^2 away
    assert cd_same < 15.0 and cd_other > 50 * cd_same
    pts = np.random.default_rng(0).uniform(box.bounds[0] * 1.3, box.bounds[1] * 1.3, (500, 3))
    exact = MeshSDF(box).signed_distance(pts)
    clear = np.abs(exact) > 0.004
    assert (np.sign(prior.sdf(pts[clear])) == np.sign(exact[clear])).mean() > 0.98


def test_warped_template_reproduces_each_training_instance(two_boxes):
    meshes, prior, _, payload = two_boxes
    assert chamfer_mm2(meshes[0], meshes[1], n=10_000) > 1000  # really different shapes
    for i, target in enumerate(meshes):
        cd_instance = chamfer_mm2(dit.instance_mesh(payload, i, resolution=48), target, n=10_000)
        cd_template = chamfer_mm2(prior.mesh, target, n=10_000)
        # measured 2.5-8.6 mm^2 over seeds; 15 mm^2 is ~2.7 mm RMS each way, below one voxel of the
        # 48^3 grid (2 x 0.127 m / 47 = 5.4 mm); the template sits between the boxes, 150-650 mm^2 away
        assert cd_instance < 15.0 and cd_instance < cd_template / 8
        # surface points of instance i are warped onto the template's zero level set
        surface = sample_surface_points(target.vertices, target.faces, 2000, np.random.default_rng(i))
        x = torch.tensor(surface, dtype=torch.float32)
        warped = dit.warp_points(payload, payload["codes"][i], x)
        on_template = prior.sdf_fn(warped).abs()
        assert on_template.mean().item() < 0.001 and on_template.mean() < prior.sdf_fn(x).abs().mean() / 5
        # instance SDF = template o warp
        assert torch.allclose(dit.instance_sdf(payload, i)(x), prior.sdf_fn(warped), atol=1e-6)
    with pytest.raises(ValueError, match="out of range"):
        dit.instance_sdf(payload, 2)


def test_prior_file_round_trip(two_boxes, tmp_path):
    _, prior, path, payload = two_boxes
    back = load_prior(path)
    assert back.method == "dit" and back.category == "box" and back.metadata["seed"] == 1
    assert back.metadata["config"] == to_dict(dit.DITConfig(epochs=400, seed=1, **FAST))
    assert back.metadata["training_instances"] == ["box-00000", "box-00001"]
    assert set(back.metadata["final_losses"]) >= {"sdf", "pointwise", "pointpair", "code"}
    pts = np.random.default_rng(1).uniform(-0.1, 0.1, (200, 3))
    assert np.allclose(back.sdf(pts), prior.sdf(pts), atol=1e-7)
    assert np.allclose(back.vertices, prior.vertices)
    x = torch.zeros(3, 3, requires_grad=True)
    back.sdf_fn(x).sum().backward()
    assert x.grad.shape == (3, 3) and torch.isfinite(x.grad).all() and x.grad.abs().sum() > 0
    assert payload["codes"].shape == (2, 64) and payload["instance_ids"] == ["box-00000", "box-00001"]
    # the prior's template mesh is the marching cubes of the template SDF
    assert np.abs(back.sdf(back.vertices)).max() < 1e-3
    voxel = build_prior("voxel", _shapes([sample_instance("box", 1).mesh], 10), out=tmp_path / "v.prior",
                        progress=False, resolution=16, surface_samples=2000)
    with pytest.raises(ValueError, match="v.prior: not a DIT prior file"):
        dit.load_payload(tmp_path / "v.prior")
    with pytest.raises(FileNotFoundError, match="none.prior"):
        dit.load_payload(tmp_path / "none.prior")
    assert voxel.method == "voxel"


def test_fit_instance_recovers_a_shape_with_the_networks_frozen(two_boxes):
    meshes, prior, _, payload = two_boxes
    before = {k: v.clone() for k, v in payload["network"].items()}
    for i, target in enumerate(meshes):
        s = sample_sdf(target, 20_000, seed=100 + i)  # new samples, new code
        fit = dit.fit_instance(payload, s.points, s.sdf, iterations=100, samples=1024, lr=1e-2, seed=i)
        assert fit.code.shape == (64,) and fit.loss < 0.01  # clamped L1, normalised: < 1.3 mm
        cd_fit, cd_template = chamfer_mm2(fit.mesh(48), target, n=10_000), chamfer_mm2(prior.mesh, target, n=10_000)
        cd_other = chamfer_mm2(fit.mesh(48), meshes[1 - i], n=10_000)
        # measured 2.5-8 mm^2 (as the trained codes); the other box is > 1000 mm^2 away
        assert cd_fit < 15.0 and cd_fit < cd_template / 8 and cd_other > 50 * cd_fit
    assert all(torch.equal(before[k], v) for k, v in payload["network"].items())
    with pytest.raises(ValueError, match=r"DIT fit: SDF samples must be \(N,3\) points and \(N,\) values"):
        dit.fit_instance(payload, np.zeros((10, 2)), np.zeros(10))


# --------------------------------------------------------------------------- determinism and checkpoints


def _trained(shapes, seed=0, checkpoint_dir=None, **kw):
    net, codes, _ = dit.train(shapes, dit.DITConfig(**{**TINY, **kw, "seed": seed}), progress=False,
                              checkpoint_dir=checkpoint_dir)
    return {"network": net.state_dict(), "codes": codes}


def _same(a, b) -> bool:
    return torch.equal(a["codes"], b["codes"]) and all(torch.equal(a["network"][k], b["network"][k]) for k in a["network"])


@pytest.fixture(scope="module")
def small_set():
    return _shapes([sample_instance("box", 5).mesh, sample_instance("box", 6).mesh], 3000)


def test_training_is_deterministic_and_logs(small_set, caplog):
    with caplog.at_level(logging.INFO, logger="chord.prior.dit"):
        a = _trained(small_set, seed=3, epochs=6, log_every=3)
    lines = [r.getMessage() for r in caplog.records if r.name == "chord.prior.dit"]
    assert [line.split(":")[0] for line in lines] == ["DIT epoch 3/6", "DIT epoch 6/6"]
    assert all(f" {k} " in lines[1] for k in ("total", "sdf", "pointwise", "pointpair", "code"))
    b = _trained(small_set, seed=3, epochs=6, log_every=3)
    c = _trained(small_set, seed=4, epochs=6, log_every=3)
    assert _same(a, b) and not _same(a, c)
    state = torch.get_rng_state()
    _trained(small_set, seed=3, epochs=1)
    assert torch.equal(state, torch.get_rng_state())  # the caller's torch RNG is untouched


def test_checkpoint_resume_continues_the_same_run(small_set, tmp_path, caplog):
    straight = _trained(small_set, epochs=8, checkpoint_every=4, dropout=0.1, lr_step_epochs=5)
    _trained(small_set, epochs=4, checkpoint_dir=tmp_path, checkpoint_every=4, dropout=0.1, lr_step_epochs=5)
    ck_path = tmp_path / "checkpoints" / "last.ckpt"
    ck = torch.load(ck_path, weights_only=True)
    assert ck["epoch"] == 3 and ck["chord_config"]["epochs"] == 4 and "optimizer_states" in ck
    assert set(ck["state_dict"]) >= {"network.codes.weight", "network.decoder.template.lins.0.bias"}
    with caplog.at_level(logging.INFO, logger="chord.engine.trainer"):
        resumed = _trained(small_set, epochs=8, checkpoint_dir=tmp_path, checkpoint_every=4, dropout=0.1,
                           lr_step_epochs=5)
    assert any("resuming" in r.getMessage() and "(epoch 4 done)" in r.getMessage() for r in caplog.records)
    assert _same(straight, resumed)
    assert torch.load(ck_path, weights_only=True)["epoch"] == 7
    assert not list(tmp_path.glob(".*")) and not list((tmp_path / "checkpoints").glob(".*"))  # no temporaries left
    kw = dict(checkpoint_dir=tmp_path, dropout=0.1, lr_step_epochs=5)
    with pytest.raises(ValueError, match=r"was made with a different config \(width: 32 -> 16\)"):
        _trained(small_set, epochs=8, width=16, **kw)
    with pytest.raises(ValueError, match=r"last.ckpt: the run has 8 epochs, more than the 6 asked"):
        _trained(small_set, epochs=6, **kw)
    other = _shapes([sample_instance("box", 5).mesh, sample_instance("box", 6).mesh], 3000, ["box-00005", "box-00006"])
    with pytest.raises(ValueError, match=r"was trained on other data \(other instance_ids\)"):
        _trained(other, epochs=8, **kw)
    ck_path.write_bytes(b"junk")
    with pytest.raises(ValueError, match="last.ckpt: not a readable training checkpoint"):
        _trained(small_set, epochs=8, **kw)
