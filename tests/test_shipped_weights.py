"""The weights shipped in the package: present, checksummed, loadable, within the budget."""

from __future__ import annotations

import torch

from chord.bench.preceding import load_preceding
from chord.hand import load_hand_model
from chord.io.weights import WEIGHTS_DIR, read_manifest, shipped_weights
from chord.models.iknet import load_iknet

BUDGET_BYTES = 25 * 1024 * 1024


def test_the_shipped_weights_load_and_match_their_manifest():
    entries = {e["name"]: e for e in read_manifest()}
    assert {"preceding", "iknet"} <= set(entries)
    assert sum((WEIGHTS_DIR / e["file"]).stat().st_size for e in entries.values()) < BUDGET_BYTES
    for e in entries.values():
        assert {"file", "sha256", "config", "data_command", "training", "test_metrics"} <= set(e)
        assert e["training"]["seconds"] > 0 and e["training"]["hardware"]
    model, experiment = load_preceding(shipped_weights("preceding"))
    assert experiment.model.backbone.depth == entries["preceding"]["config"]["model"]["backbone"]["depth"]
    x = {"image": torch.rand(1, 3, 256, 256), "K": torch.tensor([[[300.0, 0, 128], [0, 300.0, 128], [0, 0, 1]]]),
         "category_index": torch.tensor([0])}
    with torch.no_grad():
        out = model(x)
    assert out.joints_cam.shape == (1, 21, 3) and torch.isfinite(out.joints_cam).all()
    net = load_iknet(shipped_weights("iknet"), load_hand_model())
    assert net.config.width == entries["iknet"]["config"]["model"]["width"]
