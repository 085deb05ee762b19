"""The object's pose from the hand holding it: one typical grasp per category.

A hand that holds a mug holds it in few ways, so the hand alone says much of where the
object is. :class:`GraspPose` keeps, per category, one object pose in the wrist's frame,
``T_wrist_obj`` (the wrist joint's frame of the hand model: its ``transforms[:, 0]``), and
predicts ``T_cam_obj = T_cam_wrist @ T_wrist_obj``. The pose kept is the *medoid* of the
training grasps: the grasp whose pose is nearest, summed over all others, to the rest, under
``|t_i - t_j| + ROTATION_METRES * angle(R_i^T R_j)``, so it is a real grasp and not an
average of a body wrap and a handle grasp.

chord uses it where no preceding object-pose network is available (photos with the shipped
weights): the paper takes the object pose from its preceding model (Sec. 3.1), and chord
states which source a reconstruction used.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from chord.objects.categories import category_names

ROTATION_METRES = 0.05
"""How many metres of wrist-frame offset one radian of rotation counts as when choosing the medoid."""
KIND = "grasp_pose"


@dataclass
class GraspPose:
    """Per category the medoid ``T_wrist_obj`` (4,4) of training grasps (see the module docstring).

    Attributes: T_wrist_obj (category -> (4,4) float64); grasps (category -> how many grasps it was chosen from).
    """

    T_wrist_obj: dict[str, np.ndarray]
    grasps: dict[str, int]

    def predict(self, T_cam_wrist: np.ndarray, category: str) -> np.ndarray:
        """(4,4) ``T_cam_obj`` of an object of ``category`` held by a hand whose wrist frame is ``T_cam_wrist`` (4,4).

        Raises:
            ValueError: a category it has no grasps of.
        """
        if category not in self.T_wrist_obj:
            raise ValueError(f"no grasp pose for category {category!r}; have {', '.join(self.T_wrist_obj)}")
        return np.asarray(T_cam_wrist, np.float64) @ self.T_wrist_obj[category]

    def save(self, path: str | Path) -> Path:
        """Write as a chord weights file (``torch.load(..., weights_only=True)``-safe), atomically."""
        from chord.io.atomic import atomic_path

        names = [c for c in category_names() if c in self.T_wrist_obj]
        state = {"T_wrist_obj": torch.from_numpy(np.stack([self.T_wrist_obj[c] for c in names])),
                 "grasps": torch.tensor([self.grasps[c] for c in names])}
        with atomic_path(Path(path)) as tmp:
            torch.save({"kind": KIND, "chord_config": {"categories": names, "rotation_metres": ROTATION_METRES},
                        "state_dict": state}, tmp)
        return Path(path)


def load_grasp_pose(path: str | Path) -> GraspPose:
    """A :meth:`GraspPose.save` file. Raises FileNotFoundError / ValueError (one line) for a missing or wrong file."""
    from chord.io.torch_file import require_finite_tensors
    from chord.io.weights import read_checkpoint

    config, state = read_checkpoint(path, KIND, required=("categories",))
    T, n = state.get("T_wrist_obj"), state.get("grasps")
    names = config["categories"]
    if T is None or n is None or T.shape != (len(names), 4, 4) or n.shape != (len(names),):
        raise ValueError(f"{path}: not a grasp-pose file (needs T_wrist_obj ({len(names)},4,4) and grasps)")
    require_finite_tensors({"T_wrist_obj": T}, path)
    return GraspPose({c: T[i].double().numpy() for i, c in enumerate(names)},
                     {c: int(n[i]) for i, c in enumerate(names)})


def rotation_angle(R_a: np.ndarray, R_b: np.ndarray) -> np.ndarray:
    """Angle (rad) of ``R_a^T R_b`` for (..., 3, 3) rotations (broadcasting)."""
    trace = np.einsum("...ji,...ji->...", R_a, R_b)
    return np.arccos(np.clip((trace - 1) / 2, -1.0, 1.0))


def medoid_pose(T: np.ndarray) -> int:
    """Index of the medoid of (N,4,4) poses under the module's distance."""
    dt = np.linalg.norm(T[:, None, :3, 3] - T[None, :, :3, 3], axis=-1)
    dr = rotation_angle(T[:, None, :3, :3], T[None, :, :3, :3])
    return int(np.argmin((dt + ROTATION_METRES * dr).sum(1)))


def fit_grasp_pose(grasps: Iterable[tuple[str, np.ndarray, np.ndarray]]) -> GraspPose:
    """The medoid grasp per category of ``(category, T_cam_wrist (4,4), T_cam_obj (4,4))`` triples (any camera).

    Raises:
        ValueError: no grasps at all.
    """
    by_category: dict[str, list[np.ndarray]] = {}
    for category, T_cam_wrist, T_cam_obj in grasps:
        by_category.setdefault(category, []).append(np.linalg.inv(T_cam_wrist) @ T_cam_obj)
    if not by_category:
        raise ValueError("no grasps to choose a pose from")
    chosen = {}
    for category, poses in by_category.items():
        T = np.stack(poses)
        chosen[category] = T[medoid_pose(T)]
    return GraspPose(chosen, {c: len(p) for c, p in by_category.items()})


def dataset_grasps(root: str | Path, split: str, hand, views: int | None = None) -> list[tuple[str, np.ndarray, np.ndarray]]:
    """``(category, T_cam_wrist, T_cam_obj)`` of a chord dataset's samples (``views`` per grasp, default all),
    the wrist frame from the hand model ``hand`` at each sample's hand parameters."""
    from chord.data import comic_format as fmt

    manifest = fmt.read_manifest(Path(root))
    cfg = manifest["config"]
    out = []
    for iid in manifest["splits"][split]:
        for g in range(cfg["grasps"]):
            for v in range(min(views or cfg["views"], cfg["views"])):
                d = fmt.read_sample(fmt.sample_path(Path(root), fmt.sample_id(fmt.grasp_id(iid, g), v)))
                with torch.no_grad():
                    posed = hand(torch.as_tensor(d["hand_pose"], dtype=torch.float32).reshape(1, 16, 3),
                                 torch.as_tensor(d["hand_shape"], dtype=torch.float32).reshape(1, -1),
                                 torch.as_tensor(d["hand_transl"], dtype=torch.float32).reshape(1, 3))
                out.append((str(d["category"]), posed.transforms[0, 0].double().numpy(), d["T_cam_obj"]))
    return out
