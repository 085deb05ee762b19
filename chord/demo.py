"""``chord demo``: the whole reconstruction pipeline on freshly generated examples, with a report.

Steps (each a part used elsewhere, nothing demo-only but the page's text):

1. the examples: one small COMIC-style dataset of unseen instances (``chord.data.generate``, the
   ``fast`` grasp preset, a seed no training set uses), ``examples`` images per category. The
   default settings' set ships with chord (:data:`SHIPPED_EXAMPLES`, made by
   ``scripts/make_demo_examples.py``; generating it takes about a minute on two cores) and is copied;
   any other settings generate theirs;
2. reconstruct and score every image exactly as ``chord eval chord`` does
   (:func:`chord.bench.chord.evaluate_chord`): ``metrics.json``, ``samples.csv``,
   ``meshes/``, ``contact_sheet.png``;
3. per image a folder ``<sample_id>/`` with ``input.png``, the meshes (``object`` and
   ``hand``, .ply and .obj, camera frame), ``overlay.png`` and ``two_views.png``;
4. ``report.html``: input, overlay, metrics and a rotatable 3D view per image
   (:func:`chord.viz.report.write_report`).

Poses: ``pose=est`` runs the preceding models (hand keypoints + IK, object pose) on each image;
``pose=gt`` gives G_N and G_S the examples' true poses (the paper's "+GT.pose" rows);
``pose=auto`` (the default) uses ``est`` when a preceding checkpoint is given (``--preceding``),
else ``gt``, and the report says which. The shipped preceding network is not the default: its
median errors on unseen test instances (hand keypoints 55 mm root-relative, object prior 75 mm
and 96 degrees; docs/models.md) would hide what G_N and G_S do; ``pose=est`` runs it.
"""

from __future__ import annotations

import json
import shutil
import time
from dataclasses import dataclass, replace
from pathlib import Path

from PIL import Image

from chord.bench.chord import ChordEvalConfig, evaluate_chord, mean_table, write_chord_report
from chord.config import SEED_MAX, Config, setting, to_dict
from chord.data.generate import PRESETS as DATA_PRESETS
from chord.data.generate import generate
from chord.recon.loading import LoadedModels, eval_pose
from chord.recon.pipeline import ReconConfig, Reconstructor
from chord.viz.contact_sheet import save_image_atomic
from chord.viz.recon import image_uint8, reconstruction_sheet, write_reconstruction
from chord.viz.report import write_report


@dataclass(frozen=True)
class DemoConfig(Config):
    """What ``chord demo`` generates and how it reconstructs."""

    categories: tuple[str, ...] = ()
    """Categories of the examples (empty: every category the weights know)."""
    examples: int = setting(1, ge=1, le=100)
    """Generated images per category (each a new instance)."""
    res: int = setting(256, ge=16, le=1024)
    """Side of the generated images (256: as the training data's crops)."""
    seed: int = setting(2026, ge=0, le=SEED_MAX)
    """Seed of the generated examples (no shipped network was trained on this seed's instances)."""
    pose: str = setting("auto", choices=("auto", "gt", "est"))
    """Poses given to G_N and G_S: the preceding models' (est; the shipped ones unless --preceding is given),
    the examples' true ones (gt), or est when a preceding checkpoint is given, else gt (auto)."""
    recon: ReconConfig = setting(factory=ReconConfig)
    """Surface extraction and IK."""


PRESETS = {"default": DemoConfig()}
"""Named demo settings (``chord config show demo.default``)."""

SHIPPED_EXAMPLES = Path(__file__).resolve().parent / "examples" / "demo"
"""The examples of the default settings, as ``chord.data.generate`` writes them (1.8 MB)."""


def example_config(config: DemoConfig, categories: list[str]):
    """The generator settings of the examples: one grasp and one view per instance, all in one split, in the
    classic look (the look the shipped examples and the shipped networks' training data have; the photo
    style is for the networks trained on it)."""
    return replace(DATA_PRESETS["fast"], categories=tuple(categories), instances=config.examples, grasps=1, views=1,
                   res=config.res, seed=config.seed, split_fractions=(1.0, 0.0, 0.0), sdf_points=2000, style="classic")


def shipped_examples(config, directory: Path = SHIPPED_EXAMPLES) -> Path | None:
    """``directory`` when the dataset there was generated with exactly the generator settings ``config``
    (a :class:`chord.data.generate.GenerateConfig`), else None."""
    manifest = directory / "manifest.json"
    if not manifest.is_file():
        return None
    from chord.data.generate import config_of_manifest

    wanted = json.loads(json.dumps(to_dict(config)))
    stored = json.loads(json.dumps(to_dict(config_of_manifest(json.loads(manifest.read_text())))))
    return directory if stored == wanted else None


def make_examples(out: Path, config, workers: int = 2, progress: bool = True, log=print) -> str:
    """Write the examples of generator settings ``config`` to ``out``: a copy of the shipped set when
    it was made with these settings, else freshly generated. Returns which ("shipped", "generated")."""
    shipped = shipped_examples(config)
    if shipped is not None:
        shutil.copytree(shipped, out, dirs_exist_ok=True)
        log(f"chord demo: {len(list((out / 'samples').glob('*.npz')))} shipped example images ({shipped})")
        return "shipped"
    generate(out, config, workers=workers, progress=progress, log=log)
    return "generated"


def run_demo(out: str | Path, models: LoadedModels, config: DemoConfig = DemoConfig(), workers: int = 2,
             progress: bool = True, log=print) -> dict:
    """Run the demo into ``out`` (see the module docstring) with ``models`` (:func:`chord.recon.loading.load_models`:
    G_N and G_S, and the preceding network, and IKNet for ``recon.hand_pose.ik=iknet``, for the estimated poses);
    returns ``metrics.json``'s content plus ``"report"`` (the page's path) and ``"seconds"`` per step.
    ``workers``: processes generating the examples.

    Raises:
        ValueError: ``pose=est`` without a preceding model; a category the weights do not know.
    """
    out = Path(out)
    pose = eval_pose(config.pose, models.preceding is not None)
    if pose == "est" and models.preceding is None:
        raise ValueError("pose=est needs the preceding network (load_models with 'preceding')")
    chord, hand = models.chord, models.hand
    categories = list(config.categories) or chord.categories
    unknown = [c for c in categories if c not in chord.categories]
    if unknown:
        raise ValueError(f"the weights know no {', '.join(unknown)} (they have {', '.join(chord.categories)})")
    seconds = {}
    start = begin = time.perf_counter()
    made = make_examples(out / "examples", example_config(config, categories), workers, progress, log)
    seconds["generate"] = time.perf_counter() - start
    start = time.perf_counter()
    evaluation = ChordEvalConfig(pose=pose, recon=config.recon)
    rows, refs, results = evaluate_chord(Reconstructor(chord, hand, config.recon), hand, out / "examples", "all",
                                         evaluation, models.preceding, models.iknet, meshes_dir=out / "meshes",
                                         progress=progress)
    seconds["reconstruct"] = time.perf_counter() - start
    start = time.perf_counter()
    metrics = write_chord_report(rows, refs, out, evaluation, {"data": "examples", "split": "all"})
    items = [{**s, "mesh": rec.mesh, "label": s["sample_id"]} for s, rec in results]
    save_image_atomic(reconstruction_sheet(items), out / "contact_sheet.png")
    examples = []
    for (s, rec), row, ref in zip(results, rows, refs, strict=True):
        folder = out / s["sample_id"]
        write_reconstruction(folder, s["image"], s["K"], rec.mesh, s["hand"])
        save_image_atomic(Image.fromarray(image_uint8(s["image"])), folder / "input.png")
        examples.append({"name": f"{s['sample_id']} ({s['category'].replace('_', ' ')})",
                         "image": Path(s["sample_id"], "input.png"), "overlay": Path(s["sample_id"], "overlay.png"),
                         "metrics": {k: row[k] for k in ("cd_mm2", "f5", "f10", "pd_cm", "pv_cm3") if k in row},
                         "reference": ref, "mesh": rec.mesh, "hand": s["hand"], "target": s["target"],
                         "note": rec.message})
    source = ("the preceding models' hand and object poses (+Est.pose)" if pose == "est" else
              "the examples' true hand and object poses (+GT.pose; --set pose=est runs the shipped preceding "
              "models, whose errors docs/models.md gives)")
    intro = (f"CHORD on {len(rows)} generated images of unseen instances, from {source}. Blue: the reconstruction; "
             "skin: the hand; green, translucent: the ground truth. Drag to rotate, scroll to zoom. "
             "Metrics as in `chord eval chord`: Chamfer distance and F-scores against the ground truth, the hand's "
             "penetration depth and intersection volume.")
    report = write_report(out, examples, title="chord demo", intro=intro)
    seconds["pictures"] = time.perf_counter() - start
    seconds["total"] = time.perf_counter() - begin
    log(mean_table(metrics))
    log(f"pose {pose}: {metrics['model']['samples']} reconstructed, {metrics['no_surface']} without a surface; "
        f"{made} examples {seconds['generate']:.0f} s, reconstruct + score {seconds['reconstruct']:.0f} s, "
        f"pictures and report {seconds['pictures']:.0f} s")
    return {**metrics, "report": report, "seconds": seconds, "pose": pose}
