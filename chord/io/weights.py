"""Shipped model weights: ``chord/weights/manifest.json`` lists each file with its SHA-256.

Manifest format::

    {"weights": [{"name": "preceding", "file": "preceding.pt", "kind": "preceding", "sha256": "...", "config": {...},
                  "data_command": "...", "training": {"seconds": ..., "hardware": "..."},
                  "test_metrics": {...}}]}

:func:`shipped_weights` returns a file's path only after its checksum matches; the caller
then reads it with ``torch.load(..., weights_only=True)``.
"""

from __future__ import annotations

import json
from pathlib import Path

from chord.io.checksum import sha256_file

WEIGHTS_DIR = Path(__file__).resolve().parents[1] / "weights"
BUDGET_BYTES = 25 * 1024 * 1024
"""All shipped weights together stay under this (every version stays in the repository's history)."""


def read_manifest(directory: str | Path | None = None) -> list[dict]:
    """The manifest's entries in ``directory`` (default :data:`WEIGHTS_DIR`; an empty list when it ships none)."""
    path = Path(directory or WEIGHTS_DIR) / "manifest.json"
    if not path.is_file():
        return []
    try:
        entries = json.loads(path.read_text())["weights"]
    except (json.JSONDecodeError, KeyError, TypeError) as e:
        raise ValueError(f"{path}: not a weights manifest ({e})") from None
    return list(entries)


def shipped_weights(name: str, directory: str | Path | None = None) -> Path:
    """The path of the shipped weights ``name``, its SHA-256 checked against the manifest.

    Raises:
        FileNotFoundError: no such entry or file (the message lists what is shipped).
        ValueError: the file's checksum differs from the manifest's.
    """
    entries = {e["name"]: e for e in read_manifest(directory)}
    if name not in entries:
        raise FileNotFoundError(f"this chord ships no {name!r} weights (shipped: {sorted(entries) or 'none'})")
    entry = entries[name]
    path = Path(directory or WEIGHTS_DIR) / entry["file"]
    if not path.is_file():
        raise FileNotFoundError(f"{path}: the manifest lists it but the file is missing")
    actual = sha256_file(path)
    if actual != entry["sha256"]:
        raise ValueError(f"{path}: SHA-256 {actual[:16]}... does not match the manifest's {entry['sha256'][:16]}...; "
                         "the file is corrupt or was replaced")
    return path


def read_checkpoint(path: str | Path, kind: str, required: tuple[str, ...] = ()) -> tuple[dict, dict]:
    """The ``(chord config dict, network state_dict)`` of a training checkpoint or exported weights.

    Reads with ``weights_only=True``; the state is returned in float32 with the engine's
    ``network.`` prefix removed.

    Args:
        path: a ``chord train`` checkpoint (``RUN/checkpoints/*.ckpt``) or :func:`export_weights` output.
        kind: what it should be (``"preceding"``, ``"iknet"``), for the error messages.
        required: top-level config keys that a checkpoint of this kind has.
    Raises:
        FileNotFoundError: no such file. ValueError: unreadable or damaged (:func:`chord.io.torch_file.read_torch_file`),
        not a chord checkpoint, of another kind, or weights holding NaN or inf.
    """
    import torch

    from chord.io.torch_file import read_torch_file, require_finite_tensors

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such checkpoint")
    ck = read_torch_file(path, f"{kind} checkpoint")
    if not isinstance(ck, dict) or not isinstance(ck.get("chord_config"), dict) or "state_dict" not in ck:
        raise ValueError(f"{path}: not a chord training checkpoint")
    config = ck["chord_config"]
    missing = [k for k in required if k not in config]
    if missing or ck.get("kind", kind) != kind:
        raise ValueError(f"{path}: not a chord {kind} checkpoint (its config lacks {missing or 'nothing'}, "
                         f"kind {ck.get('kind', 'unknown')!r})")
    state = dequantize(ck["state_dict"]) if ck.get("storage") == "int8" else ck["state_dict"]
    state = {k.removeprefix("network."): v.float() if torch.is_floating_point(v) else v for k, v in state.items()}
    require_finite_tensors(state, path, allow_inf=True)  # the network's own check: chord.io.torch_file
    return config, state


QUANT_SUFFIX = ".int8_scale"
"""``state[name + QUANT_SUFFIX]`` holds the scales (one per slice of the first dimension) of an int8-stored
``state[name]``."""


def quantize(state: dict) -> dict:
    """Float weights of two or more dimensions (and 256+ values) as int8 with one float16 scale per slice
    of the first dimension (a convolution's or linear layer's output channel)
    (symmetric: ``w ~ q * scale``, ``|q| <= 127``); other floats (biases, norms) as float16.

    Halves float16's size for a network of convolutions and linear layers; the error per weight is
    at most half a step, ``max|w| / 254`` of its output channel.
    """
    import torch

    out = {}
    for k, v in state.items():
        if not torch.is_floating_point(v):
            out[k] = v
        elif v.ndim >= 2 and v.numel() >= 256:
            flat = v.float().reshape(v.shape[0], -1)
            scale = (flat.abs().amax(dim=1) / 127.0).clamp_min(1e-7).half().float()  # rounded as stored
            out[k] = (flat / scale[:, None]).round().clamp(-127, 127).to(torch.int8).reshape(v.shape)
            out[k + QUANT_SUFFIX] = scale.half()
        else:
            out[k] = v.half()
    return out


def dequantize(state: dict) -> dict:
    """The inverse of :func:`quantize` (float32 weights)."""
    out = {}
    for k, v in state.items():
        if k.endswith(QUANT_SUFFIX):
            continue
        scale = state.get(k + QUANT_SUFFIX)
        out[k] = v.float() * scale.float().reshape(-1, *[1] * (v.ndim - 1)) if scale is not None else v
    return out


def export_weights(checkpoint: str | Path, out: str | Path, kind: str, storage: str = "float32") -> Path:
    """Write a checkpoint's network weights and config only (no optimiser state).

    ``storage``: "float32", "float16" or "int8" (:func:`quantize`: per-channel int8
    weights, float16 elsewhere). The file (``{"kind", "chord_config", "state_dict", "storage"}``) is
    written atomically and loads with ``torch.load(..., weights_only=True)``; :func:`read_checkpoint`
    reads it like the checkpoint, in float32.
    """
    import torch

    from chord.io.atomic import atomic_path

    if storage not in ("float32", "float16", "int8"):
        raise ValueError(f"storage must be float32, float16 or int8, got {storage!r}")
    config, state = read_checkpoint(checkpoint, kind)
    if storage == "float16":
        state = {k: v.half() if torch.is_floating_point(v) else v for k, v in state.items()}
    elif storage == "int8":
        state = quantize(state)
    out = Path(out)
    with atomic_path(out) as tmp:
        torch.save({"kind": kind, "chord_config": config, "state_dict": state, "storage": storage}, tmp)
    return out
