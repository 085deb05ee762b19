"""Datasets: chord's COMIC-style generator and format, and loaders for the public datasets.

Every dataset returns the sample dict of :mod:`chord.data.sample`.

>>> from chord.data import ComicDataset
>>> ds = ComicDataset("data/comic", "train")
>>> s = ds[0]; s["image"].shape, s["obj_depth"].shape, s["joints_cam"].shape
"""

from __future__ import annotations

import importlib

_LAZY = {
    "ComicDataset": "chord.data.comic",
    "OakInkImage": "chord.data.oakink",
    "DexYCB": "chord.data.dexycb",
    "HO3D": "chord.data.ho3d",
    "ObMan": "chord.data.obman",
}


def __getattr__(name: str):
    if name in _LAZY:
        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'chord.data' has no attribute {name!r}")


__all__ = sorted(_LAZY)
