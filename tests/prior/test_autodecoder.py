"""The auto-decoder priors on the engine: seeded per-shape draws, the code table, the code ball, devices, logs."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from torch import nn

from chord.engine.sampling import EpochShuffle
from chord.prior.autodecoder import AutoDecoder, ShapeDraws, device_settings, item_generator, project_codes
from chord.prior.latent import SampleBank


def _bank() -> SampleBank:
    rng = np.random.default_rng(0)
    pts = [rng.uniform(-1, 1, (500, 3)).astype(np.float32) for _ in range(3)]
    sdf = [(np.linalg.norm(p, axis=1) - 0.3 - 0.1 * i).astype(np.float32) for i, p in enumerate(pts)]
    return SampleBank(pts, sdf, scale=1.0)


def test_shape_draws_are_balanced_and_seeded_by_seed_epoch_and_shape():
    bank = _bank()
    draws = ShapeDraws(bank, 64, seed=3)
    order = EpochShuffle(len(draws), seed=3, tag_epoch=True)
    order.set_epoch(2)
    items = [draws[k] for k in order]
    assert sorted(int(it["index"]) for it in items) == [0, 1, 2] and {int(it["epoch"]) for it in items} == {2}
    it = draws[2 * 3 + 1]  # shape 1 in epoch 2
    assert it["points"].shape == (64, 3) and it["sdf"].shape == (64,)
    assert (it["sdf"] > 0).sum() == 32  # half outside, half inside
    assert torch.allclose(it["sdf"], it["points"].norm(dim=1) - 0.4, atol=1e-6)  # points and values stay paired
    assert torch.equal(draws[7]["points"], ShapeDraws(bank, 64, seed=3)[7]["points"])  # same (seed, epoch, shape)
    assert not torch.equal(draws[7]["points"], draws[4]["points"])  # shape 1, epoch 1
    assert not torch.equal(draws[7]["points"], ShapeDraws(bank, 64, seed=4)[7]["points"])
    a, b = item_generator(3, 2, 1), item_generator(3, 1, 2)
    assert torch.randint(2**62, (1,), generator=a) != torch.randint(2**62, (1,), generator=b)


class Offset(nn.Module):
    """f(z, x) = x_0 + z_0: a decoder whose output shows which code it got."""

    def forward(self, z: torch.Tensor, x: torch.Tensor) -> torch.Tensor:
        return x[:, 0] + z[:, 0]


def test_auto_decoder_looks_up_each_shapes_code_for_its_samples():
    torch.manual_seed(0)
    net = AutoDecoder(Offset(), n_shapes=4, latent=2, init_std=0.0)
    assert torch.equal(net.codes.weight, torch.zeros(4, 2))
    with torch.no_grad():
        net.codes.weight.copy_(torch.tensor([[0.0, 0], [10, 0], [20, 0], [30, 0]]))
    batch = {"index": torch.tensor([2, 0]), "points": torch.zeros(2, 3, 3), "sdf": torch.zeros(2, 3)}
    out = net(batch)
    assert out["codes"].tolist() == [[20, 0], [0, 0]] and out["out"].tolist() == [20, 20, 20, 0, 0, 0]
    bounded = AutoDecoder(Offset(), n_shapes=4, latent=2, init_std=0.0, max_norm=1.0)
    with torch.no_grad():
        bounded.codes.weight.copy_(net.codes.weight)
    assert bounded(batch)["out"].tolist() == pytest.approx([1, 1, 1, 0, 0, 0])  # renormalised when looked up


def test_project_codes_keeps_them_in_the_ball():
    net = AutoDecoder(Offset(), n_shapes=3, latent=2, init_std=0.0)
    with torch.no_grad():
        net.codes.weight.copy_(torch.tensor([[3.0, 4.0], [0.3, 0.4], [0.0, 0.0]]))
        project_codes(1.0, net)
    assert torch.allclose(net.codes.weight, torch.tensor([[0.6, 0.8], [0.3, 0.4], [0.0, 0.0]]))


def test_device_names_map_onto_the_engine():
    assert device_settings("cpu") == {"accelerator": "cpu", "devices": 1, "first_device": 0}
    for bad in ("gpu", "cuda:x", "cpu:1"):
        with pytest.raises(ValueError, match=rf"^device: must be 'cpu', 'cuda' or 'cuda:N', got '{bad}'"):
            device_settings(bad)
    if torch.cuda.is_available():
        assert device_settings("cuda:1") == {"accelerator": "gpu", "devices": 1, "first_device": 1}
    else:
        with pytest.raises(ValueError, match="^device: is 'cuda:1' but CUDA is not available"):
            device_settings("cuda:1")
