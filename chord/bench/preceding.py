"""Evaluating the preceding model: keypoints, IK hands and object poses on a dataset split.

Two protocols (``protocol``, recorded at the top of ``metrics.json``):

* ``root_aligned`` (default): the true wrist position is given and everything else is
  estimated -- the estimated keypoints and object centre are moved by the same offset that puts
  the estimated wrist on the true one (the protocol of the hand-object literature on datasets
  with a known camera; CHORD estimates the wrist's translation only for photos in the wild);
* ``camera``: nothing is given; the estimates are scored where the network put them, which is
  what a photo gets.

Metrics (camera frame, per sample, then per category and overall; docs/conventions.md):

* ``mpjpe_mm``: mean 21-keypoint error (under ``root_aligned`` equal to ``mpjpe_rr_mm``);
  ``mpjpe_rr_mm``: the same after moving both wrists to the origin; ``pa_mpjpe_mm``: after the
  similarity (rotation, translation, scale) that best aligns the estimate to the truth;
* ``wrist_depth_err_pct``: the network's own wrist depth error, percent of the true depth (what
  ``camera`` adds to ``root_aligned``; reported under both);
* ``hand_v2v_mm``: mean vertex error of the hand that the IK turns the estimated keypoints
  into (``hand_pose.ik``: ``optim``, the LM fit ``fit_keypoints``, or ``iknet``), against the
  true hand mesh; the IK's time per hand goes into the report;
* ``rot_err_deg``: the symmetry-aware rotation error of the object prior
  (:func:`chord.metrics.pose.rotation_error_deg`); ``transl_err_mm``: the error of its centre
  (under the protocol); ``transl_rel_wrist_mm``: the error of the centre relative to the wrist
  (the same under both protocols).

References, computed in the same run from the TRAIN split: the mean training hand
(wrist-relative keypoints, camera frame) placed at the true wrist; the mean training object
rotation of the category (chordal mean, projected onto SO(3)); the mean training offset of
the object centre from the wrist, placed at the true wrist.
"""

from __future__ import annotations

import time
from collections import defaultdict
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from chord.bench.report import summarise, write_csv, write_json
from chord.config import Config, setting
from chord.data.augment import hand_crop
from chord.data.comic import ComicDataset
from chord.hand import load_hand_model
from chord.hand.ik import kabsch
from chord.io.atomic import atomic_path
from chord.metrics.pose import mpjpe_mm, rotation_error_deg
from chord.models.batches import collate, preceding_sample
from chord.models.iknet import HandPoseConfig, IKNet, keypoints_to_hand
from chord.models.preceding import PrecedingModel
from chord.objects.categories import get_category

METRICS = ("mpjpe_mm", "mpjpe_rr_mm", "pa_mpjpe_mm", "wrist_depth_err_pct", "hand_v2v_mm", "rot_err_deg",
           "transl_err_mm", "transl_rel_wrist_mm")
PROTOCOLS = ("root_aligned", "camera")
"""Where the wrist comes from: the ground truth (``root_aligned``) or the estimate (``camera``); see above."""


@dataclass(frozen=True)
class PrecedingEvalConfig(Config):
    """How ``chord eval preceding`` turns the model's outputs into the reported estimates."""

    protocol: str = setting("root_aligned", choices=PROTOCOLS)
    """'root_aligned': the true wrist position is given; 'camera': it is estimated too (see the module docstring)."""
    hand_pose: HandPoseConfig = setting(factory=HandPoseConfig)
    """Keypoints -> hand: which IK and its settings."""
    batch_size: int = setting(16, ge=1, le=65_536)
    """Samples per forward pass (and per batched IK call)."""


PRESETS = {"default": PrecedingEvalConfig(), "camera": PrecedingEvalConfig(protocol="camera")}
"""Named evaluation settings (``chord config show eval.preceding.default``)."""


def _mean_rotation(R: np.ndarray) -> np.ndarray:
    """The chordal L2 mean of (N,3,3) rotations."""
    U, _, Vt = np.linalg.svd(R.mean(0))
    M = U @ Vt
    if np.linalg.det(M) < 0:
        U[:, -1] *= -1
        M = U @ Vt
    return M


def training_references(root: str | Path) -> dict:
    """The references' statistics from the TRAIN split: mean wrist-relative keypoints (21,3),
    mean object-centre offset from the wrist (3,), and per category the mean object rotation."""
    ds = ComicDataset(root, "train", sdf_points=0)
    rel, offsets, rotations = [], [], defaultdict(list)
    for i in range(len(ds)):
        s = ds[i]
        joints = s["joints_cam"].double().numpy()
        rel.append(joints - joints[:1])
        T = s["T_cam_obj"].double().numpy()
        offsets.append(T[:3, 3] - joints[0])
        rotations[s["category"]].append(T[:3, :3])
    return {"keypoints_rel": np.mean(rel, 0), "centre_offset": np.mean(offsets, 0),
            "rotation": {c: _mean_rotation(np.stack(r)) for c, r in rotations.items()}}


def procrustes_aligned(pred: torch.Tensor, gt: torch.Tensor) -> torch.Tensor:
    """(J,3) ``pred`` moved by the similarity (rotation, translation, uniform scale) that best fits it to
    ``gt`` (J,3) in least squares (Umeyama 1991), as PA-MPJPE aligns keypoints: the rotation is the rigid fit's
    (:func:`chord.hand.ik.kabsch`; a scale does not change it), the scale the least-squares one given it."""
    p, g = pred.double(), gt.double()
    R, _ = kabsch(p[None], g[None])
    p0, g0 = p - p.mean(0), g - g.mean(0)
    turned = p0 @ R[0].T
    scale = (turned * g0).sum() / p0.pow(2).sum().clamp_min(1e-30)
    return (scale * turned + g.mean(0)).to(pred.dtype)


def _keypoint_errors(pred: torch.Tensor, gt: torch.Tensor) -> dict[str, float]:
    """MPJPE, root-relative and Procrustes-aligned MPJPE (mm) of (21,3) keypoints."""
    return {"mpjpe_mm": mpjpe_mm(pred[None], gt[None]).item(),
            "mpjpe_rr_mm": mpjpe_mm((pred - pred[:1])[None], (gt - gt[:1])[None]).item(),
            "pa_mpjpe_mm": mpjpe_mm(procrustes_aligned(pred, gt)[None], gt[None]).item()}


def _centre_errors(centre: torch.Tensor, wrist: torch.Tensor, true_centre: torch.Tensor,
                   true_wrist: torch.Tensor) -> dict[str, float]:
    """The object centre's error (mm), absolute and relative to the wrist, from (3,) points (m)."""
    return {"transl_err_mm": (centre - true_centre).norm().item() * 1000.0,
            "transl_rel_wrist_mm": ((centre - wrist) - (true_centre - true_wrist)).norm().item() * 1000.0}


def evaluate_preceding(model: PrecedingModel, root: str | Path, split: str = "test",
                       config: PrecedingEvalConfig = PrecedingEvalConfig(), iknet: IKNet | None = None,
                       progress: bool = True) -> tuple[list[dict], list[dict], dict]:
    """Per-sample metrics of the model and of the references on a split (see the module docstring).

    Args:
        model: the preceding network (eval mode); root: the dataset; split: a split or ``"all"``.
        config: the IK (``hand_pose``) and batch size; iknet: the IKNet for ``hand_pose.ik=iknet``.
    Returns:
        (model rows, reference rows, facts): one dict per sample with ``sample_id``,
        ``category`` and the :data:`METRICS` (the references, placed at the true wrist, have no
        ``hand_v2v_mm`` and ``wrist_depth_err_pct``); facts ``{"protocol", "ik", "ik_ms_per_hand"}``
        (wall time of the batched IK calls, this CPU), for the top of ``metrics.json``.
    """
    from tqdm import tqdm

    splits = ("train", "val", "test") if split == "all" else (split,)
    refs = training_references(root)
    hand = load_hand_model()
    rows, ref_rows = [], []
    ik_seconds = 0.0
    for sp in splits:
        ds = ComicDataset(root, sp, sdf_points=0)
        loader = torch.utils.data.DataLoader(ds, batch_size=config.batch_size, shuffle=False)
        for batch in tqdm(loader, desc=f"eval {sp}", disable=not progress, unit="batch"):
            if model.config.crop_expand > 0:  # the crop around the hand the model was trained on
                crops = [hand_crop({"image": im, "K": k, "joints_cam": j}, model.config.input_size,
                                   model.config.crop_expand) for im, k, j in zip(batch["image"], batch["K"],
                                                                                  batch["joints_cam"], strict=True)]
                batch["image"] = torch.stack([c["image"] for c in crops])
                batch["K"] = torch.stack([c["K"] for c in crops])
            with torch.no_grad():
                out = model(collate([preceding_sample(im, k, c) for im, k, c in zip(batch["image"], batch["K"],
                                                                                   batch["category"], strict=True)]))
            gt_joints, T = batch["joints_cam"], batch["T_cam_obj"]
            joints, centre = out.joints_cam, out.obj_centre_cam
            if config.protocol == "root_aligned":  # the same offset puts the wrist, the hand and the object in place
                shift = gt_joints[:, :1] - joints[:, :1]
                joints, centre = joints + shift, centre + shift[:, 0]
            start = time.perf_counter()
            fit = keypoints_to_hand(joints.double(), hand, config.hand_pose, iknet)
            ik_seconds += time.perf_counter() - start
            with torch.no_grad():
                verts = hand(fit.pose, fit.shape, fit.transl).vertices.float()
            v2v = (verts - batch["hand_verts_cam"]).norm(dim=-1).mean(-1) * 1000.0
            ref_joints = torch.as_tensor(refs["keypoints_rel"], dtype=torch.float32) + gt_joints[:, :1]
            ref_centre = gt_joints[:, 0] + torch.as_tensor(refs["centre_offset"], dtype=torch.float32)
            for b, category in enumerate(batch["category"]):
                sym = get_category(category).symmetry
                R_ref = torch.as_tensor(refs["rotation"].get(category, np.eye(3)), dtype=torch.float32)
                common = {"sample_id": batch["sample_id"][b], "category": category, "split": sp}
                true_depth = gt_joints[b, 0, 2].item()
                rows.append({**common, **_keypoint_errors(joints[b], gt_joints[b]),
                             "wrist_depth_err_pct": abs(out.joints_cam[b, 0, 2].item() - true_depth) / true_depth * 100,
                             "hand_v2v_mm": v2v[b].item(),
                             "rot_err_deg": rotation_error_deg(out.R_cam_obj[b : b + 1], T[b : b + 1, :3, :3], sym).item(),
                             **_centre_errors(centre[b], joints[b, 0], T[b, :3, 3], gt_joints[b, 0])})
                ref_rows.append({**common, **_keypoint_errors(ref_joints[b], gt_joints[b]),
                                 "rot_err_deg": rotation_error_deg(R_ref[None], T[b : b + 1, :3, :3], sym).item(),
                                 **_centre_errors(ref_centre[b], gt_joints[b, 0], T[b, :3, 3], gt_joints[b, 0])})
    facts = {"protocol": config.protocol, "ik": config.hand_pose.ik,
             "ik_ms_per_hand": 1000.0 * ik_seconds / max(1, len(rows))}
    return rows, ref_rows, facts


def cdf_plot(rows: list[dict], ref_rows: list[dict], path: Path) -> None:
    """Error CDFs of the model (solid) and the references (dashed), one panel per metric."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    panels = [("mpjpe_rr_mm", "root-relative MPJPE (mm)"), ("hand_v2v_mm", "IK hand vertices (mm)"),
              ("rot_err_deg", "rotation error (deg, symmetry-aware)"), ("transl_err_mm", "translation error (mm)")]
    fig, axes = plt.subplots(1, len(panels), figsize=(4.2 * len(panels), 3.4))
    for ax, (metric, label) in zip(axes, panels, strict=True):
        for rs, style, name in ((rows, "-", "model"), (ref_rows, "--", "reference")):
            v = np.sort([r[metric] for r in rs if metric in r])
            if len(v):
                ax.plot(v, np.arange(1, len(v) + 1) / len(v), style, label=name)
        ax.set_xlabel(label)
        ax.set_ylabel("fraction of samples")
        ax.grid(alpha=0.3)
        ax.legend(loc="lower right")
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110, format="png")
    plt.close(fig)


def write_report(rows: list[dict], ref_rows: list[dict], out: Path, meta: dict) -> dict:
    """Write ``metrics.json`` (``meta`` at its top: the protocol among it), ``samples.csv`` and ``cdf.png``
    into ``out``; returns the metrics."""
    out.mkdir(parents=True, exist_ok=True)
    metrics = {**meta, "model": summarise(rows, METRICS), "reference": summarise(ref_rows, METRICS)}
    write_json(out / "metrics.json", metrics)
    joined = [{**r, **{f"ref_{m}": ref[m] for m in METRICS if m in ref}} for r, ref in zip(rows, ref_rows, strict=True)]
    write_csv(out / "samples.csv", joined, ["sample_id", "split", "category", *METRICS, *[f"ref_{m}" for m in METRICS]])
    cdf_plot(rows, ref_rows, out / "cdf.png")
    return metrics
