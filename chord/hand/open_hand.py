"""The open default hand: the CC0 MakeHuman right hand converted into a MANO-like model.

The data file ``data/open_hand_right.npz`` is produced by ``scripts/convert_anny_hand.py``
from the hand in the ``anny`` package (Apache-2.0 code; MakeHuman mesh data, CC0 1.0).
Credit: the MakeHuman community (https://static.makehumancommunity.org/) and NAVER LABS
Europe's anny. See that script for every conversion step; ``metadata["notes"]`` repeats
them.

Rest frame: metres, wrist joint at the origin, fingers pointing to -x, back of the hand
facing +y, thumb on the +z side; zero pose is the flat hand. 1609 vertices
(MakeHuman's), 3214 triangles (the wrist closed by a fan), watertight. No pose blend shapes (plain
LBS). Shape: 10 semantic modes, one unit about one adult standard deviation:
overall_scale, palm_length, palm_width, finger_length, finger_thickness, thumb_length,
index_vs_ring_length, pinky_length, palm_thickness, proximal_vs_distal.
"""

from __future__ import annotations

import json
from importlib import resources
from pathlib import Path

import numpy as np
import torch

from chord.hand.model import HandModel

DATA_FILE = "open_hand_right.npz"


def open_hand_path() -> Path:
    """Path of the shipped open-hand data file."""
    return Path(str(resources.files("chord.hand") / "data" / DATA_FILE))


def load_open_hand(path: str | Path | None = None) -> HandModel:
    """Build the open hand model from its data file (default: the shipped one).

    Args:
        path: optional .npz written by ``scripts/convert_anny_hand.py``.
    Returns:
        :class:`HandModel` with backend ``"open"``.
    """
    path = Path(path) if path is not None else open_hand_path()
    if not path.exists():
        raise FileNotFoundError(f"open hand data file not found: {path}")
    with np.load(path, allow_pickle=False) as f:
        d = {k: f[k] for k in f.files}
    t = {k: torch.from_numpy(np.ascontiguousarray(v)) for k, v in d.items() if v.dtype.kind in "fiu"}
    return HandModel(
        backend="open",
        v_template=t["v_template"],
        faces=t["faces"],
        weights=t["weights"],
        shapedirs=t["shapedirs"],
        joint_template=t["joint_template"],
        joint_shapedirs=t["joint_shapedirs"],
        tip_vertex_ids=t["tip_vertex_ids"],
        shape_mode_names=tuple(str(s) for s in d["shape_mode_names"]),
        metadata={"path": str(path), "notes": json.loads(str(d["notes_json"]))},
    )
