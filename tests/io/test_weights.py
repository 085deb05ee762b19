"""Shipped weights: the manifest's SHA-256 is checked before a file is used."""

from __future__ import annotations

import json

import pytest

from chord.io.checksum import sha256_file
from chord.io.weights import read_manifest, shipped_weights


def test_shipped_weights_check_the_sha256(tmp_path):
    (tmp_path / "net.ckpt").write_bytes(b"weights")
    manifest = {"weights": [{"name": "net", "file": "net.ckpt", "sha256": sha256_file(tmp_path / "net.ckpt")}]}
    (tmp_path / "manifest.json").write_text(json.dumps(manifest))
    assert shipped_weights("net", tmp_path) == tmp_path / "net.ckpt"
    assert [e["name"] for e in read_manifest(tmp_path)] == ["net"]
    with pytest.raises(FileNotFoundError, match=r"ships no 'other' weights \(shipped: \['net'\]\)"):
        shipped_weights("other", tmp_path)
    (tmp_path / "net.ckpt").write_bytes(b"tampered")
    with pytest.raises(ValueError, match=r"net.ckpt: SHA-256 .* does not match the manifest's"):
        shipped_weights("net", tmp_path)
    (tmp_path / "net.ckpt").unlink()
    with pytest.raises(FileNotFoundError, match="the manifest lists it but the file is missing"):
        shipped_weights("net", tmp_path)
    assert read_manifest(tmp_path / "nowhere") == []
    (tmp_path / "manifest.json").write_text("[1, 2]")
    with pytest.raises(ValueError, match="not a weights manifest"):
        read_manifest(tmp_path)


def test_int8_export_quarters_the_file_and_keeps_each_weight_within_half_a_step(tmp_path):
    import torch

    from chord.io.weights import dequantize, export_weights, quantize, read_checkpoint

    g = torch.Generator().manual_seed(0)
    state = {"network.conv.weight": torch.randn(64, 32, 3, 3, generator=g), "network.fc.weight": torch.randn(64, 256, generator=g),
             "network.fc.bias": torch.randn(64, generator=g), "network.bn.num_batches_tracked": torch.tensor(7)}
    state["network.conv.weight"][3] *= 100.0  # one channel of large weights: its own scale
    torch.save({"kind": "net", "chord_config": {"model": {}}, "state_dict": state}, tmp_path / "last.ckpt")
    sizes = {}
    for storage in ("float32", "int8"):
        path = export_weights(tmp_path / "last.ckpt", tmp_path / f"{storage}.pt", "net", storage=storage)
        sizes[storage] = path.stat().st_size
        config, got = read_checkpoint(path, "net")
        assert config == {"model": {}} and set(got) == {k.removeprefix("network.") for k in state}
        assert got["conv.weight"].dtype == torch.float32 and got["bn.num_batches_tracked"].item() == 7
        for k, v in state.items():
            if not torch.is_floating_point(v):
                continue
            step = v.reshape(v.shape[0], -1).abs().amax(1) / 127.0 if v.ndim >= 2 else v.abs() * 2**-10
            err = (got[k.removeprefix("network.")] - v).reshape(v.shape[0], -1).abs().amax(1)
            assert (err <= 0.5 * step * 1.01 + 1e-7).all(), k  # float16 scales: 0.1 % slack
    assert sizes["int8"] < 0.3 * sizes["float32"]
    q = quantize({"w": torch.randn(8, 40, generator=g)})
    assert q["w"].dtype == torch.int8 and q["w"].abs().max() == 127 and q["w.int8_scale"].shape == (8,)
    assert set(dequantize(q)) == {"w"}
    with pytest.raises(ValueError, match="storage must be float32, float16 or int8"):
        export_weights(tmp_path / "last.ckpt", tmp_path / "x.pt", "net", storage="int4")
