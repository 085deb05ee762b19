"""The image -> mesh pipeline: the maps G_N and G_S take, the models in order, surface extraction.

What the command line, the demo, the app and the benchmarks share: :func:`load_models` (the networks a run
uses, given or shipped, each recorded) and :func:`reconstruct_image` (one image, the hand and the object's
pose from where the caller says). Imported on use: ``import chord.recon`` stays light.
"""

from __future__ import annotations

__all__ = ["GivenHand", "LoadedModels", "load_models", "networks_needed", "reconstruct_image"]


def __getattr__(name: str):
    if name in ("LoadedModels", "load_models", "networks_needed"):
        from chord.recon import loading

        return getattr(loading, name)
    if name in ("GivenHand", "reconstruct_image"):
        from chord.recon import photo

        return getattr(photo, name)
    raise AttributeError(f"module 'chord.recon' has no attribute {name!r}")
