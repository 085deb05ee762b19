"""What the auto-decoder priors share: balanced sample draws, level sets, multi-start code fits."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from torch import nn

from chord.metrics.chamfer import chamfer_mm2
from chord.prior.latent import CodeSDF, SampleBank, fit_code, level_set_mesh


class SphereAtCode(nn.Module):
    """f(z, x) = |x - z| - r: a sphere of radius r (normalised units) centred at the 3-vector code."""

    def __init__(self, radius: float = 0.3):
        super().__init__()
        self.radius = nn.Parameter(torch.tensor(radius))

    def forward(self, codes: torch.Tensor, x: torch.Tensor) -> torch.Tensor:
        return (x - codes).norm(dim=1) - self.radius


def _sphere_samples(centre, radius, n=20_000, seed=0):
    rng = np.random.default_rng(seed)
    p = rng.uniform(-1, 1, (n, 3)).astype(np.float32)
    return p, (np.linalg.norm(p - np.asarray(centre), axis=1) - radius).astype(np.float32)


def test_balanced_draws_are_half_positive_and_repeatable():
    p, s = _sphere_samples([0, 0, 0], 0.2)  # ~3 % of the cube inside
    bank = SampleBank([p * 0.1], [s * 0.1], scale=0.1, names=["ball"])
    assert torch.allclose(bank.points[0], torch.from_numpy(p), atol=1e-6)  # normalised by the scale
    x, t = bank.draw(0, 1000, torch.Generator().manual_seed(3))
    assert (t > 0).sum() == 500 and (t <= 0).sum() == 500
    assert torch.allclose(t, (x.norm(dim=1) - 0.2), atol=1e-5)  # points and values stay paired
    x2, _ = bank.draw(0, 1000, torch.Generator().manual_seed(3))
    x3, _ = bank.draw(0, 1000, torch.Generator().manual_seed(4))
    assert torch.equal(x, x2) and not torch.equal(x, x3)
    assert (bank.draw(0, 1000, torch.Generator().manual_seed(0), balanced=False)[1] <= 0).sum() < 100
    with pytest.raises(ValueError, match=r"ball: SDF samples must be \(N,3\) points and \(N,\) values"):
        SampleBank([p[:, :2]], [s], 1.0, ["ball"])
    with pytest.raises(ValueError, match="ball: SDF samples contain NaN"):
        SampleBank([p], [np.full_like(s, np.nan)], 1.0, ["ball"])


def test_code_sdf_is_metric_and_meshes_its_level_set():
    net = SphereAtCode(0.5)
    sdf = CodeSDF(net, torch.tensor([0.2, 0.0, 0.0]), scale=0.1)  # a 5 cm ball centred at x = 2 cm
    assert sdf(torch.tensor([[0.02, 0.0, 0.0], [0.1, 0.0, 0.0]])).tolist() == pytest.approx([-0.05, 0.03], abs=1e-6)
    mesh = sdf.mesh(48)
    assert np.allclose(mesh.bounds, [[-0.03, -0.05, -0.05], [0.07, 0.05, 0.05]], atol=1.5e-3)
    with pytest.raises(ValueError, match="the empty ball has no surface in the normalised unit cube"):
        level_set_mesh(lambda x: torch.ones(len(x)), 0.1, 16, "the empty ball")


def test_fit_code_keeps_the_best_of_several_starts():
    """A start whose prediction lies beyond the clamp everywhere near the target gets no gradient; a second
    start (the training code that explains the samples best) recovers the shape, and it is the one kept."""
    net = SphereAtCode(0.3)
    centre = np.array([0.4, -0.2, 0.1])
    p, s = _sphere_samples(centre, 0.3)
    training = {"train:far": torch.tensor([-0.6, 0.6, 0.0]), "train:near": torch.tensor([0.3, -0.1, 0.2]),
                "train:other": torch.tensor([0.0, 0.7, -0.5])}
    start = {"mean": torch.tensor([-0.5, 0.5, -0.4])}  # its sphere misses the target's band entirely
    one = fit_code(net, 1.0, p, s, clamp=0.1, start_codes=start, starts=1, iterations=200, samples=2000, lr=0.01)
    many = fit_code(net, 1.0, p, s, clamp=0.1, start_codes=start, training_codes=training, starts=2, iterations=200,
                    samples=2000, lr=0.01)
    assert one.start == "mean" and np.linalg.norm(one.code.numpy() - centre) > 0.5
    assert set(many.start_losses) == {"mean", "train:near"} and many.start == "train:near"
    assert np.linalg.norm(many.code.numpy() - centre) < 0.01 and many.loss < 0.1 * one.loss
    assert many.loss <= many.start_losses["train:near"] < many.start_losses["mean"]
    assert chamfer_mm2(many.mesh(40), CodeSDF(net, torch.tensor(centre), 1.0).mesh(40), n=5000) < 0.05 * chamfer_mm2(
        one.mesh(40), CodeSDF(net, torch.tensor(centre), 1.0).mesh(40), n=5000)
    assert len(many.losses) == 200 and many.losses[-1] < many.losses[0]
    assert net.radius.requires_grad is False  # the network stays frozen
    again = fit_code(net, 1.0, p, s, clamp=0.1, start_codes=start, training_codes=training, starts=2, iterations=200,
                     samples=2000, lr=0.01)
    assert torch.equal(again.code, many.code)  # same seed, same fit
    with pytest.raises(ValueError, match="no starting code"):
        fit_code(net, 1.0, p, s, clamp=0.1, start_codes={})
