"""The hand model layer: one MANO-compatible interface, two backends.

>>> from chord.hand import load_hand_model
>>> hand = load_hand_model()                       # the open default hand
>>> out = hand(pose, shape, transl)                # (B,16,3), (B,10), (B,3)
>>> out.vertices, out.joints, out.transforms       # (B,V,3), (B,21,3), (B,16,4,4)

``load_hand_model("mano", path="MANO_RIGHT.pkl")`` gives exact MANO from a user's file.
"""

from __future__ import annotations

from chord.hand.joints import (
    MANO_JOINT_NAMES,
    MANO_PARENTS,
    MANO_TIPS_NAMES,
    MANO_TIPS_TO_OPENPOSE,
    OPENPOSE_NAMES,
    OPENPOSE_TO_MANO_TIPS,
    mano_tips_to_openpose,
    openpose_to_mano_tips,
)
from chord.hand.limits import (
    JointLimits,
    clamp_to_limits,
    joint_limits,
    limit_penalty,
    sample_plausible_poses,
)
from chord.hand.model import HandModel, HandOutput

BACKENDS = ("open", "mano")


def load_hand_model(name: str = "open", **options) -> HandModel:
    """Build a hand model.

    Args:
        name: ``"open"`` (default, shipped) or ``"mano"``.
        **options: for ``"open"``: optional ``path`` to a converted .npz. For ``"mano"``:
            ``path`` (required) to the user's ``MANO_RIGHT.pkl``, ``use_pca`` (bool),
            ``num_pca_comps`` (int, default 6), ``flat_hand_mean`` (bool, default True).
    Returns:
        :class:`HandModel` (a ``torch.nn.Module``).
    """
    if name == "open":
        from chord.hand.open_hand import load_open_hand

        unknown = set(options) - {"path"}
        if unknown:
            raise TypeError(f"unknown option(s) for the open hand: {sorted(unknown)}")
        return load_open_hand(options.get("path"))
    if name == "mano":
        from chord.hand.mano import load_mano

        if "path" not in options:
            raise TypeError("the mano backend needs path= to your MANO_RIGHT.pkl")
        return load_mano(**options)
    raise ValueError(f"unknown hand model {name!r}; choose one of {BACKENDS}")


__all__ = [
    "BACKENDS",
    "HandModel",
    "HandOutput",
    "JointLimits",
    "MANO_JOINT_NAMES",
    "MANO_PARENTS",
    "MANO_TIPS_NAMES",
    "MANO_TIPS_TO_OPENPOSE",
    "OPENPOSE_NAMES",
    "OPENPOSE_TO_MANO_TIPS",
    "clamp_to_limits",
    "joint_limits",
    "limit_penalty",
    "load_hand_model",
    "mano_tips_to_openpose",
    "openpose_to_mano_tips",
    "sample_plausible_poses",
]
