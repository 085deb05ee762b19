"""The DeepSDF latent-mean prior: decoder, loss, training, checkpoints, inference, prior files."""

from __future__ import annotations

import logging
from dataclasses import replace

import numpy as np
import pytest
import torch

from chord.config import to_dict
from chord.metrics.chamfer import chamfer_mm2
from chord.objects import sample_instance
from chord.objects.sdf import MeshSDF, sample_sdf
from chord.prior import build_prior, deepsdf, load_prior
from chord.prior.autodecoder import ShapeDraws
from chord.prior.data import shape_set
from chord.prior.deepsdf import DeepSDFConfig, DeepSDFDecoder, clamped_l1, fit_instance, train_config

# a small decoder that fits a box in a few seconds on one core
TINY = dict(latent_size=8, width=64, layers=4, latent_in=2, samples_per_shape=2048, mesh_resolution=48,
            lr_decoder=2e-3, lr_codes=2e-3, lr_interval=100, log_every=1000)


def _box(seed: int, n: int = 20_000):
    mesh = sample_instance("box", seed).mesh
    s = sample_sdf(mesh, n, seed=seed)
    return mesh, s


def _shapes(items):
    return shape_set("box", [m for m, _ in items], [s.points for _, s in items], [s.sdf for _, s in items])


def _state(decoder, codes):
    return {**{k: v.clone() for k, v in decoder.state_dict().items()}, "codes": codes.clone()}


def _equal(a: dict, b: dict) -> bool:
    return a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)


@pytest.fixture(scope="module", autouse=True)
def one_thread():
    """Small networks gain nothing from threads; one keeps the timing steady on a busy 2-core machine."""
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)


@pytest.fixture(scope="module")
def box3():
    return _box(3)


@pytest.fixture(scope="module")
def copies_prior(box3):
    """The prior of three copies of one box (300 epochs of the tiny decoder, about 5 s)."""
    return build_prior("deepsdf", _shapes([box3] * 3), progress=False, epochs=300, **TINY)


# ----------------------------------------------------------------------------------------- pieces


def test_decoder_matches_a_hand_written_forward_with_the_latent_skip():
    torch.manual_seed(0)
    dec = DeepSDFDecoder(latent_size=5, width=24, layers=4, latent_in=2, weight_norm=True).eval()
    # DeepSDF's widths: the layer before the skip leaves room for [z, x] (24 - 8 = 16 outputs)
    assert [tuple(lin.weight.shape) for lin in dec.layers] == [(24, 8), (16, 24), (24, 24), (24, 24), (1, 24)]
    assert all(hasattr(lin, "parametrizations") for lin in dec.layers[:4]) and not hasattr(dec.layers[4], "parametrizations")
    z, x = torch.randn(7, 5), torch.randn(7, 3)
    inp = torch.cat([z, x], 1)
    W = [(lin.weight.detach(), lin.bias.detach()) for lin in dec.layers]
    h = torch.relu(inp @ W[0][0].T + W[0][1])
    h = torch.relu(h @ W[1][0].T + W[1][1])
    h = torch.cat([h, inp], 1)
    h = torch.relu(h @ W[2][0].T + W[2][1])
    h = torch.relu(h @ W[3][0].T + W[3][1])
    expected = torch.tanh(h @ W[4][0].T + W[4][1]).squeeze(1)
    assert torch.allclose(dec(z, x), expected, atol=1e-6)


def test_clamped_l1_and_the_engine_settings():
    pred, target = torch.tensor([0.05, 0.3, -0.2, 0.02]), torch.tensor([0.0, 0.15, -0.05, -0.5])
    # |0.05-0| + |0.1-0.1| + |-0.1+0.05| + |0.02+0.1| over 4
    assert clamped_l1(pred, target, 0.1).item() == pytest.approx((0.05 + 0.0 + 0.05 + 0.12) / 4)
    from chord.engine.config import lr_scale
    from chord.prior.deepsdf import PAPER

    t = train_config(replace(PAPER, device="cpu"), 100)  # DeepSDF's schedule: both rates halved every 500 epochs
    assert (t.epochs, t.batch_size, t.lr, t.lr_every, t.lr_factor, t.accelerator) == (2000, 8, 5e-4, 500, 0.5, "cpu")
    assert t.log_every_steps == 13 and t.checkpoint_every_epochs == 50 and t.monitor == ""  # 100 shapes: 13 steps
    assert [lr_scale(t, e) for e in (0, 499, 500, 1000)] == [1.0, 1.0, 0.5, 0.25]
    with pytest.raises(ValueError, match=r"^device: must be 'cpu', 'cuda' or 'cuda:N', got 'tpu'"):
        train_config(DeepSDFConfig(device="tpu"), 1)


def test_bad_configs_and_samples_are_refused(box3):
    with pytest.raises(ValueError, match=r"^latent_in: must lie in \[1, layers-1\] = \[1, 7\], got 8"):
        DeepSDFConfig(latent_in=8)
    with pytest.raises(ValueError, match=r"^width: \(64\) must exceed latent_size \+ 3 \(67\)"):
        DeepSDFConfig(width=64, latent_size=64)
    mesh, s = box3
    bad = shape_set("box", [mesh], [s.points], [s.sdf[:-1]])
    with pytest.raises(ValueError, match="box-00000: SDF samples must be"):
        build_prior("deepsdf", bad, progress=False, epochs=1, **TINY)


# ----------------------------------------------------------------------------------------- training


def test_prior_of_copies_of_one_shape_is_that_shape(copies_prior, box3):
    mesh, _ = box3
    other = sample_instance("box", 4).mesh
    cd_same, cd_other = chamfer_mm2(copies_prior.mesh, mesh), chamfer_mm2(copies_prior.mesh, other)
    # protocol CD (30k points): the sampling alone gives 0.8 mm^2 (the box against itself), marching
    # cubes of the exact SDF on the same 48^3 grid (4.5 mm) 0.8 too; the trained prior measured
    # 0.9-2.6 mm^2 over seeds 0-3 (the small ReLU decoder rounds the edges); another box is > 1000 away
    assert cd_same < 5.0 and cd_other > 100 * cd_same
    # the SDF is in metres: within a few mm of the exact distance in the clamp band (0.1 x 10.7 cm)
    pts = np.random.default_rng(0).uniform(mesh.bounds[0] * 1.3, mesh.bounds[1] * 1.3, (2000, 3))
    exact = MeshSDF(mesh).signed_distance(pts)
    band = np.abs(exact) < 0.008
    err = np.abs(copies_prior.sdf(pts[band]) - exact[band])
    assert band.sum() > 100 and np.median(err) < 0.0015
    far = np.abs(exact) > 0.006
    assert (np.sign(copies_prior.sdf(pts[far])) == np.sign(exact[far])).mean() > 0.99


def test_the_loss_decreases_and_is_recorded(copies_prior):
    losses, l1 = copies_prior.metadata["losses"], copies_prior.metadata["losses_l1"]
    assert len(losses) == len(l1) == 300
    # measured: the last 10 epochs at 0.10-0.15 x the first epoch, 0.5-0.6 x epochs 140-150
    assert np.mean(losses[-10:]) < 0.25 * losses[0] and np.mean(losses[-10:]) < 0.8 * np.mean(losses[140:150])
    assert all(t >= a for t, a in zip(losses, l1, strict=True))  # total = L1 + a non-negative code term
    assert copies_prior.metadata["config"]["epochs"] == 300 and copies_prior.metadata["resumed_from_epoch"] is None


def test_training_is_deterministic_and_leaves_the_global_rng_alone(box3):
    shapes = _shapes([box3, _box(4)])
    cfg = DeepSDFConfig(epochs=4, dropout=0.2, **TINY)
    before = torch.get_rng_state()
    a = _state(*deepsdf.train(shapes, replace(cfg, seed=1), progress=False)[:2])
    assert torch.equal(torch.get_rng_state(), before)
    b = _state(*deepsdf.train(shapes, replace(cfg, seed=1), progress=False)[:2])
    c = _state(*deepsdf.train(shapes, replace(cfg, seed=2), progress=False)[:2])
    assert _equal(a, b)
    assert not torch.allclose(a["codes"], c["codes"])


def test_log_lines_every_n_epochs(box3, caplog):
    cfg = DeepSDFConfig(epochs=4, **{**TINY, "log_every": 2})
    with caplog.at_level(logging.INFO, logger="chord.prior.deepsdf"):
        deepsdf.train(_shapes([box3]), cfg, progress=False)
    lines = [r.getMessage() for r in caplog.records if r.name == "chord.prior.deepsdf"]
    assert len(lines) == 2 and lines[0].startswith("deepsdf epoch 2/4: total") and lines[1].startswith("deepsdf epoch 4/4")
    assert "l1" in lines[1] and "code" in lines[1]


# ----------------------------------------------------------------------------------------- checkpoints


def test_resume_from_a_checkpoint_ends_equal_to_an_uninterrupted_run(box3, tmp_path, monkeypatch):
    shapes = _shapes([box3, _box(4)])
    cfg = DeepSDFConfig(epochs=6, checkpoint_every=2, dropout=0.1, **{**TINY, "lr_interval": 3})  # a rate step at 3
    reference, ref_codes, ref_log = deepsdf.train(shapes, replace(cfg, seed=5), progress=False)

    real_item = ShapeDraws.__getitem__

    def crash_in_epoch_4(self, k):
        if k // len(self) == 3:  # the epoch-tagged index of the 4th epoch
            raise RuntimeError("simulated interruption")
        return real_item(self, k)

    monkeypatch.setattr(ShapeDraws, "__getitem__", crash_in_epoch_4)
    with pytest.raises(RuntimeError, match="simulated interruption"):
        deepsdf.train(shapes, replace(cfg, seed=5), progress=False, checkpoint_dir=tmp_path)
    ck_path = tmp_path / "checkpoints" / "last.ckpt"
    assert torch.load(ck_path, weights_only=True)["epoch"] == 1  # 0-based: 2 epochs done
    monkeypatch.setattr(ShapeDraws, "__getitem__", real_item)

    decoder, codes, log = deepsdf.train(shapes, replace(cfg, seed=5), progress=False, checkpoint_dir=tmp_path)
    assert log["resumed_from_epoch"] == 2
    assert _equal(_state(decoder, codes), _state(reference, ref_codes))
    assert log["losses"] == ref_log["losses"] and len(log["losses"]) == 6
    ck = torch.load(ck_path, weights_only=True)
    assert ck["epoch"] == 5 and ck["chord_config"] == to_dict(replace(cfg, seed=5))
    assert {"config.yaml", "code.json", "data.json"} <= {p.name for p in tmp_path.iterdir()}

    # a finished run extended to more epochs equals a run of that length (the schedule ignores the total)
    longer = replace(cfg, epochs=8)
    ext, ext_codes, ext_log = deepsdf.train(shapes, replace(longer, seed=5), progress=False, checkpoint_dir=tmp_path)
    direct, direct_codes, _ = deepsdf.train(shapes, replace(longer, seed=5), progress=False)
    assert ext_log["resumed_from_epoch"] == 6 and _equal(_state(ext, ext_codes), _state(direct, direct_codes))
    assert codes.norm(dim=1).max() <= cfg.code_bound + 1e-6


def test_a_checkpoint_of_another_run_is_refused(box3, tmp_path):
    shapes = _shapes([box3])
    deepsdf.train(shapes, DeepSDFConfig(epochs=2, **TINY), progress=False, checkpoint_dir=tmp_path)
    with pytest.raises(ValueError, match=rf"the run in {tmp_path} was made with a different config \(width: 64 -> 72\)"):
        deepsdf.train(shapes, DeepSDFConfig(epochs=2, **{**TINY, "width": 72}), progress=False, checkpoint_dir=tmp_path)
    with pytest.raises(ValueError, match=r"seed: 0 -> 1"):
        deepsdf.train(shapes, DeepSDFConfig(epochs=2, seed=1, **TINY), progress=False, checkpoint_dir=tmp_path)
    with pytest.raises(ValueError, match=r"last.ckpt: the run has 2 epochs, more than the 1 asked"):
        deepsdf.train(shapes, DeepSDFConfig(epochs=1, **TINY), progress=False, checkpoint_dir=tmp_path)
    with pytest.raises(ValueError, match=rf"the run in {tmp_path} was trained on other data \(other scale\)"):
        deepsdf.train(_shapes([_box(4)]), DeepSDFConfig(epochs=2, **TINY), progress=False, checkpoint_dir=tmp_path)
    (tmp_path / "checkpoints" / "last.ckpt").write_bytes(b"not a checkpoint")
    with pytest.raises(ValueError, match=r"last.ckpt: not a readable training checkpoint"):
        deepsdf.train(shapes, DeepSDFConfig(epochs=2, **TINY), progress=False, checkpoint_dir=tmp_path)


# ----------------------------------------------------------------------------------------- inference and files


def test_fit_instance_beats_the_mean_code_on_a_training_shape(box3):
    box4 = _box(4)
    mesh_n, payload, _ = deepsdf.build(_shapes([box3, box4]), DeepSDFConfig(epochs=200, **TINY), progress=False)
    mesh, s = box3
    held_out = sample_sdf(mesh, 4000, seed=99)  # other points than the fitted ones
    band = np.abs(held_out.sdf) < 0.01

    def sdf_error(fn) -> float:
        with torch.no_grad():
            pred = fn(torch.from_numpy(held_out.points[band])).numpy()
        return float(np.mean(np.abs(pred - held_out.sdf[band])))

    fit = fit_instance(payload, s.points, s.sdf, iterations=150, samples=4000, seed=0, starts=1)  # DeepSDF's own
    assert fit.start == "mean"
    err_mean, err_fit = sdf_error(deepsdf.sdf_from_payload(payload)), sdf_error(fit.sdf_fn)
    assert err_fit < 0.3 * err_mean  # measured 0.10-0.13 over seeds 0-2
    assert fit.code.shape == (8,) and np.mean(fit.losses[-10:]) < np.mean(fit.losses[:10])
    assert chamfer_mm2(fit.mesh(40), mesh, n=5000) < 0.2 * chamfer_mm2(mesh_n, mesh, n=5000)  # measured 0.06-0.075
    with pytest.raises(ValueError, match=r"deepsdf fit: SDF samples must be \(N,3\) points and \(N,\) values"):
        fit_instance(payload, s.points[:, :2], s.sdf)


def test_prior_file_round_trip(box3, tmp_path):
    shapes = _shapes([box3, box3])
    kwargs = dict(epochs=120, **TINY)
    live = build_prior("deepsdf", shapes, seed=4, progress=False, **kwargs)
    path = tmp_path / "box.prior"
    saved = build_prior("deepsdf", shapes, out=path, seed=4, progress=False, **kwargs)
    back = load_prior(path)
    assert back.method == "deepsdf" and back.metadata["seed"] == 4 and back.metadata["config"]["width"] == 64
    assert np.array_equal(back.vertices, live.vertices) and np.array_equal(saved.faces, live.faces)
    pts = np.random.default_rng(1).uniform(-0.1, 0.1, (300, 3))
    assert np.array_equal(back.sdf(pts), live.sdf(pts))
    payload = torch.load(path, weights_only=True)["payload"]
    assert torch.allclose(payload["mean_code"], payload["codes"].mean(0)) and payload["codes"].shape == (2, 8)
    p = torch.from_numpy(pts[:5]).float().requires_grad_(True)
    back.sdf_fn(p).sum().backward()
    assert p.grad.shape == (5, 3) and torch.isfinite(p.grad).all() and p.grad.abs().sum() > 0
