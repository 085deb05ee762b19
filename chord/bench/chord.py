"""``chord eval chord``: reconstruct every sample of a split and score it (docs/conventions.md, "Evaluation protocol").

Per sample, in the camera frame: the reconstruction's Chamfer distance (mm^2; the paper's
tables use 10 mm^2), F-scores at 5 and 10 mm (30,000 surface samples each), its normal
consistency with the ground truth, its components and holes (:mod:`chord.metrics.surface`), the penetration
depth (cm) of the hand the pipeline used (ground truth with ``pose=gt``, the IK hand of the
estimated keypoints with ``pose=est``) into the reconstruction and their intersection
volume (cm^3, 0.5 cm voxels), and the MPJPE (mm) of the keypoints the pipeline used (zero, up to
the hand model's rounding, with ``pose=gt``). The reference is the prior placed at the same pose, with no
deformation. With ``pose=est`` the preceding model takes the crop around the true keypoints
(evaluation protocols give the hand's box, as ``chord eval preceding`` does), and the protocol
(``protocol``, at the top of ``metrics.json``) says whether the true wrist position is given
(``root_aligned``, the default) or not (``camera``), as for ``chord eval preceding``.

A sample without a surface counts in ``no_surface`` and is left out of the means.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import torch
import trimesh

from chord.bench.preceding import PROTOCOLS
from chord.bench.public import PublicTestSet
from chord.bench.report import summarise, write_csv, write_json
from chord.config import Config, setting, to_dict
from chord.data.augment import hand_box
from chord.data.comic import ComicDataset
from chord.hand import HandModel
from chord.io.mesh import write_obj
from chord.metrics.chamfer import surface_distances
from chord.metrics.contact import intersection_volume_cm3, penetration_depth_cm
from chord.metrics.pose import mpjpe_mm
from chord.metrics.surface import mesh_topology, normal_consistency
from chord.models.grasp_pose import GraspPose
from chord.models.iknet import IKNet
from chord.models.preceding import PrecedingModel
from chord.recon.objfit import PriorSDFs, refine_prior_pose
from chord.recon.pipeline import (
    Estimate,
    ReconConfig,
    Reconstruction,
    Reconstructor,
    estimate_from_image,
    estimate_from_keypoints,
    estimate_from_sample,
)

METRICS = ("cd_mm2", "f5", "f10", "nc", "components", "holes", "one_piece", "pd_cm", "pv_cm3")
"""The reconstruction's metrics (the prior-at-pose reference has them too): closeness (CD, F-scores),
cleanliness (normal consistency, components, holes, 1 when one watertight component else 0; see
:mod:`chord.metrics.surface`) and contact with the hand."""
HAND_METRICS = ("mpjpe_mm",)
"""The hand estimate's metrics (the model's rows only)."""


ESTIMATE_SOURCES = ("preceding", "landmarks", "true")
"""Where an evaluation's estimated hand can come from (the prior's pose: not ``"landmarks"``, also ``"grasp"``)."""


@dataclass(frozen=True)
class ChordEvalConfig(Config):
    """How ``chord eval chord`` reconstructs and scores."""

    pose: str = setting("gt", choices=("gt", "est"))
    """The poses given to G_N and G_S: ground truth (+GT.pose) or the preceding models' (+Est.pose)."""
    protocol: str = setting("root_aligned", choices=PROTOCOLS)
    """With pose=est: 'root_aligned' gives the true wrist position (the estimated hand and object are moved by
    the offset that puts the estimated wrist on it), 'camera' gives nothing (a photo's case); pose=gt is both."""
    recon: ReconConfig = setting(factory=ReconConfig)
    """Surface extraction and IK."""
    limit: int = setting(0, ge=0, le=10**9)
    """Evaluate at most this many samples per split, spread evenly (0: all)."""
    object_maps: str = setting("gn", choices=("gn", "gt"))
    """G_S's object depth and normal maps: G_N's predictions ('gn', the method) or the sample's true ones ('gt',
    as the paper's Table E evaluates its appearance variants)."""
    hand_from: str = setting("preceding", choices=ESTIMATE_SOURCES)
    """With pose=est, the hand: the preceding network's keypoints on the crop around the true keypoints, fitted by
    the IK ('preceding'); MediaPipe's landmarks on the image, the largest hand fitted as a right hand as the photo
    path fits them (``recon.landmarks_fit``; a sample where it finds none is counted in ``no_hand`` and not
    scored) ('landmarks'); or the true hand ('true': the object's pose alone is estimated)."""
    object_from: str = setting("preceding", choices=("preceding", "grasp", "true"))
    """With pose=est, the prior's pose: the preceding network's, the category's typical grasp relative to the
    estimated hand ('grasp', :class:`chord.models.grasp_pose.GraspPose`), or the truth ('true')."""
    object_fit_rounds: int = setting(0, ge=0, le=10)
    """With pose=est, rounds of G_N at the current prior pose and a fit of the prior's SDF to G_N's object depth
    (:func:`chord.recon.objfit.refine_prior_pose`) after the prior's pose is estimated (0: none)."""


PRESETS = {"gt": ChordEvalConfig(), "est": ChordEvalConfig(pose="est"),
           "est_camera": ChordEvalConfig(pose="est", protocol="camera")}
"""Named evaluation settings (``chord config show eval.chord.gt``)."""


def score(mesh: trimesh.Trimesh, target: trimesh.Trimesh, hand: trimesh.Trimesh) -> dict:
    """The :data:`METRICS` of one mesh against the ground truth and the hand, camera frame."""
    d = surface_distances(mesh, target)
    topo = mesh_topology(mesh)
    return {"cd_mm2": d.chamfer_mm2, "f5": d.fscore_5mm, "f10": d.fscore_10mm, "nc": normal_consistency(mesh, target),
            "components": topo.components, "holes": topo.holes, "one_piece": float(topo.one_watertight_component),
            "pd_cm": penetration_depth_cm(hand.vertices, mesh), "pv_cm3": intersection_volume_cm3(hand, mesh)}


def with_wrist_at(estimate: Estimate, wrist_cam: np.ndarray) -> Estimate:
    """``estimate`` moved rigidly (hand and object prior together) so that its wrist keypoint lies at
    ``wrist_cam`` (3,) (camera frame, m): the root-aligned protocol's estimate."""
    shift = np.asarray(wrist_cam, np.float64) - np.asarray(estimate.joints_cam[0], np.float64)
    T = estimate.T_cam_prior.copy()
    T[:3, 3] += shift
    transforms = estimate.hand_transforms.copy()
    transforms[:, :3, 3] += shift.astype(transforms.dtype)
    return replace(estimate, T_cam_prior=T, hand_vertices=estimate.hand_vertices + shift.astype(estimate.hand_vertices.dtype),
                   hand_transforms=transforms, joints_cam=estimate.joints_cam + shift.astype(estimate.joints_cam.dtype),
                   hand_transl=estimate.hand_transl + shift)


def estimated_poses(sample: dict, hand: HandModel, config: ChordEvalConfig, preceding: PrecedingModel | None,
                    iknet: IKNet | None, grasp_pose: GraspPose | None, landmarker=None) -> Estimate:
    """A dataset sample's +Est.pose estimate from the sources ``config.hand_from`` and ``config.object_from``, under
    ``config.protocol`` (root-aligned: the estimated hand, and the prior's pose estimated with it, moved onto the
    true wrist; a true prior pose stays where it is), before any fit refines the prior's pose."""
    truth = estimate_from_sample(sample, hand)
    net = None
    if "preceding" in (config.hand_from, config.object_from):
        box = hand_box(sample["joints_cam"], sample["K"], preceding.config.crop_expand or 1.5)
        net = estimate_from_image(preceding, sample["image"], sample["K"], sample["category"], hand, config.recon,
                                  iknet, box)
    est = net if config.hand_from == "preceding" else truth
    if config.hand_from == "landmarks":  # raises NoHandError where MediaPipe finds none
        from chord.recon.photo import choose_hand, hand_from_landmarks

        rgb = (sample["image"].permute(1, 2, 0) * 255.0).round().to(torch.uint8).numpy()
        hands = landmarker.detect(rgb, config.recon.landmarks_pad_retry)
        fields = hand_from_landmarks(hands[choose_hand(hands)], sample["K"].double().numpy(), hand, config.recon, iknet)
        est = Estimate(category=sample["category"], T_cam_prior=truth.T_cam_prior, **fields)
    if config.protocol == "root_aligned":  # the estimate (with the network's prior pose) moved onto the true wrist
        est = with_wrist_at(est, sample["joints_cam"][0].double().numpy())
    if config.object_from == "grasp":  # relative to the (moved) estimated hand
        return replace(est, T_cam_prior=grasp_pose.predict(est.hand_transforms[0], sample["category"]))
    return est if config.object_from == "preceding" else replace(est, T_cam_prior=truth.T_cam_prior)


def evaluate_chord(reconstructor: Reconstructor, hand: HandModel, root: str | Path, split: str = "test",
                   config: ChordEvalConfig = ChordEvalConfig(), preceding: PrecedingModel | None = None,
                   iknet: IKNet | None = None, meshes_dir: Path | None = None, progress: bool = True,
                   dataset: PublicTestSet | None = None,
                   grasp_pose: GraspPose | None = None, landmarker=None,
                   no_hand: list[str] | None = None) -> tuple[list[dict], list[dict], list[tuple[dict, Reconstruction]]]:
    """Per-sample rows of the reconstructions and of the prior-at-pose reference.

    ``dataset``: a public dataset's test split (:class:`chord.bench.public.PublicTestSet`) instead of chord's
    ``root``/``split``; there +GT.pose is the prior's fitted pose and the hand fitted to the true keypoints.
    ``grasp_pose``, ``landmarker``: what ``object_from=grasp`` and ``hand_from=landmarks`` estimate with (a
    :class:`chord.recon.landmarks.HandLandmarker`); the samples in which the landmarker finds no hand are not
    scored, their ids appended to ``no_hand``.

    Returns:
        (rows, reference rows, results): rows carry ``sample_id``, ``split``, ``category``,
        ``surface`` (bool), the :data:`METRICS` and timings; results pair each sample with its
        :class:`Reconstruction` (meshes in the camera frame), for pictures.
    Raises:
        ValueError: ``pose=est`` without a preceding model.
    """
    from tqdm import tqdm

    if config.pose == "est" and preceding is None and "preceding" in (config.hand_from, config.object_from):
        raise ValueError("pose=est needs the preceding model (--preceding, or the shipped one)")
    if config.pose == "est" and config.object_from == "grasp" and grasp_pose is None:
        raise ValueError("object_from=grasp needs the grasp pose (--grasp-pose, or the shipped one)")
    if config.pose == "est" and config.hand_from == "landmarks" and landmarker is None:
        raise ValueError("hand_from=landmarks needs MediaPipe's hand landmarker (chord setup landmarker)")
    from chord.recon.photo import NoHandError
    fit_sdfs = PriorSDFs(reconstructor.models.priors)
    splits = ("train", "val", "test") if split == "all" else (split,)
    if dataset is not None:
        splits = ("test",)
    faces = hand.faces.numpy()
    rows, refs, results = [], [], []
    no_hand = no_hand if no_hand is not None else []
    for sp in splits:
        ds = dataset or ComicDataset(root, sp, sdf_points=0, categories=reconstructor.models.categories)
        ids = range(len(ds)) if not config.limit else np.unique(np.linspace(0, len(ds) - 1, config.limit).round().astype(int))
        for i in tqdm(ids, desc=f"reconstruct {sp}", disable=not progress, unit="sample"):
            s = ds[int(i)]
            if config.pose == "gt" and dataset is not None:
                est = estimate_from_keypoints(s["joints_cam"], s["category"], s["T_cam_prior"].numpy(), hand,
                                              config.recon)
            elif config.pose == "gt":
                est = estimate_from_sample(s, hand)
            else:
                try:
                    est = estimated_poses(s, hand, config, preceding, iknet, grasp_pose, landmarker)
                except NoHandError:
                    no_hand.append(s["sample_id"])
                    continue
                if config.object_fit_rounds:
                    est = refine_prior_pose(reconstructor, s["image"], s["K"], est, fit_sdfs, config.object_fit_rounds)
            if config.object_maps == "gt":
                est.obj_maps = (s["obj_depth"].numpy(), s["obj_normal"].numpy())
            rec = reconstructor.reconstruct(s["image"], s["K"], est)
            T = s["T_cam_obj"].double().numpy()
            target = ds.instance_mesh(s["instance_id"]).apply_transform(T)
            hand_mesh = trimesh.Trimesh(est.hand_vertices, faces, process=False)
            prior = reconstructor.models.priors[s["category"]].copy().apply_transform(est.T_cam_prior)
            common = {"sample_id": s["sample_id"], "split": sp, "category": s["category"]}
            mpjpe = mpjpe_mm(torch.as_tensor(est.joints_cam, dtype=torch.float64)[None], s["joints_cam"].double()[None])
            row = {**common, "surface": rec.mesh is not None, "queries": rec.queries, "mpjpe_mm": float(mpjpe[0]),
                   **{f"{k}_s": v for k, v in rec.seconds.items()}}
            if rec.mesh is not None:
                row.update(score(rec.mesh, target, hand_mesh))
                if meshes_dir is not None:
                    meshes_dir.mkdir(parents=True, exist_ok=True)
                    write_obj(meshes_dir / f"{s['sample_id']}.obj", rec.mesh.vertices, rec.mesh.faces)
                    rec.mesh.export(meshes_dir / f"{s['sample_id']}.ply")
            rows.append(row)
            refs.append({**common, **score(prior, target, hand_mesh)})
            results.append(({**common, "image": s["image"], "K": s["K"], "target": target, "hand": hand_mesh,
                             "prior": prior}, rec))
    return rows, refs, results


def write_chord_report(rows: list[dict], ref_rows: list[dict], out: Path, config: ChordEvalConfig, meta: dict) -> dict:
    """``metrics.json`` (the protocol, ``meta`` and the evaluation's config at the top; means and medians per
    category and overall, model and reference) and ``samples.csv``."""
    out.mkdir(parents=True, exist_ok=True)
    scored = [r for r in rows if r["surface"]]
    metrics = {"protocol": config.protocol, **meta, "config": to_dict(config), "no_surface": len(rows) - len(scored),
               "model": summarise(scored, METRICS + HAND_METRICS),
               "reference": summarise(ref_rows, METRICS)}
    write_json(out / "metrics.json", metrics)
    joined = [{**r, **{f"ref_{m}": ref[m] for m in METRICS}} for r, ref in zip(rows, ref_rows, strict=True)]
    timing = sorted({k for r in rows for k in r if k.endswith("_s")})
    write_csv(out / "samples.csv", joined, ["sample_id", "split", "category", "surface", *METRICS, *HAND_METRICS,
                                            *[f"ref_{m}" for m in METRICS], "queries", *timing])
    return metrics


def mean_table(metrics: dict) -> str:
    """A markdown table of the mean metrics per category, model beside reference."""
    lines = ["| category | CD (mm^2) | prior CD | F@5mm | F@10mm | NC | one piece | PD (cm) | PV (cm^3) |",
             "|---|---|---|---|---|---|---|---|---|"]
    cats = list(metrics["model"]["per_category"]) + ["overall"]
    for c in cats:
        m = metrics["model"]["overall"] if c == "overall" else metrics["model"]["per_category"][c]
        r = metrics["reference"]["overall"] if c == "overall" else metrics["reference"]["per_category"].get(c, {})
        get = lambda d, k: d.get(k, {}).get("mean", float("nan"))  # noqa: E731
        lines.append(f"| {c} | {get(m, 'cd_mm2'):.1f} | {get(r, 'cd_mm2'):.1f} | {get(m, 'f5'):.3f} | "
                     f"{get(m, 'f10'):.3f} | {get(m, 'nc'):.3f} | {get(m, 'one_piece') * 100:.0f} % | "
                     f"{get(m, 'pd_cm'):.2f} | {get(m, 'pv_cm3'):.2f} |")
    return "\n".join(lines)

