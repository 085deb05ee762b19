"""``chord bench``: train, evaluate and report every row of one of the paper's tables (:mod:`chord.bench.tables`).

:func:`run_table` turns each row into a :class:`chord.train.chord.ChordExperiment` (the
preset's, with the row's overrides), trains what the row needs, evaluates it on the test
split under each of the table's pose settings (``Table.poses``: ground-truth poses, ``+GT.pose``,
for every table; Table A adds the shipped preceding network's, ``+Est.pose``) and writes::

    OUT/runs/gn-<key>/gn/      a G_N run, shared by every row whose G_N config, data and priors agree
    OUT/runs/row-<key>/gn      -> ../gn-<key>/gn (a relative symlink; a copy where links are refused)
    OUT/runs/row-<key>/gs/     the row's G_S run (trained on that G_N's predicted maps)
    OUT/runs/row-<key>/eval/<eval-key>/   metrics.json and samples.csv of one evaluation (one per pose)
    OUT/rows/<table>-<row>.json           the row's record (written atomically when the row is done): its
                                          metrics, every test sample's CD (:func:`sample_scores`), config
    OUT/<table>/results.csv, table.md     the table (:mod:`chord.bench.table_report`); chart.png (the CLI)

Only the rows whose G_S reads G_N's maps train and link a G_N (:func:`reads_gn`); a record's ``gn_key`` is
None for the others.

Tables share OUT: each writes its own folder ``OUT/<table>/`` and reuses the others' runs. With a
second G_S seed (``seed=``, ``chord bench --seed S``) the folder is ``OUT/<table>-seed<S>/`` and
the records ``OUT/rows/<table>-seed<S>-<row>.json``.

Keys. A row's key is a short SHA-256 of its resolved experiment (:func:`chord.config.to_dict`,
less the priors folder's path), the dataset's manifest ``sha256sums`` and each prior's content
fingerprint (:func:`chord.prior.base.prior_fingerprint`: a rebuilt prior differs from the first
build only in its build time, which the fingerprint leaves out); G_N's key
is the same over the G_N stage's config only, with the data settings that only G_S reads
(``object_maps``, ``sdf_points``) at their defaults. A row without G_S's appearance stream keys
``object_maps`` at its default too (:func:`keyed_experiment`). Rows of different tables with the same
configuration (Table C's ``dit`` is Table B's ``I+S``; Table E's ``none`` is B's ``I+S+P``; Table F is
B's ``I+A+S+P``) share runs when they share OUT, and evaluations where their evaluation settings agree.

Resuming. A row whose record exists with the same key and evaluation settings is skipped. A
stage whose last checkpoint holds its final epoch is reused; one with a run folder but
fewer epochs resumes from its last checkpoint (``resume=True``); an evaluation whose
metrics.json exists is read back. A killed run therefore picks up at the row (and stage) it
was on. Two processes must not share one OUT at the same time.

Budget. Every row of a table trains with the preset's epochs, batch and schedule (rows may
not override ``*.train.*``). Presets (:data:`PRESETS`):

* ``tiny`` -- tests: 32^2 images, a tiny G_N and G_S (a width-8 ResNet-18), one epoch, batch 2,
  2 test samples, a 16^3 coarse grid; ~20 s a row on the tests' tiny dataset (2 CPU cores).
* ``cpu`` -- a whole table in at most about 3 hours on a 2-core CPU: the shipped cpu networks
  (G_N 9 epochs, ~24 min on comic6's 1344 training images, trained once per G_N config), G_S
  cut from 14 to 10 epochs (lr drop after 8; the shipped G_S's validation loss is within 3 % of
  its final value by then), evaluated on 64 test samples spread evenly over the test split
  (about 11 per category on comic6). Measured on comic6 with the machine to itself
  (2026-12-17): preparing G_S's samples (rendering the perturbed poses, G_N over every image)
  ~5 min once per table run (:func:`run_table` keeps them in one :class:`chord.train.chord.SampleCache`
  for all its rows; name several tables in one ``chord bench --table B,A,F`` to share it), a G_S epoch 1.1-1.5 min (0.75-1.05 s a step,
  84 steps), ~3 s a test sample. Table B: 24 + 5 + 8 x (15 + 3.3) = ~175 min; Table C (two
  more G_N, one per prior method) ~100 min. Anything else on the 2 cores slows a row by 2-4x.
  With 5 G_S epochs (measured first) every row's mesh was worse than the undeformed prior
  (benchmarks/results/README.md).
* ``paper`` -- Appendix A on a GPU (``train.chord.paper``: ResNet-34, 256^2 images, batch 32,
  100 epochs, lr 1e-4 decayed to 1e-5 after 70), every test sample.
"""

from __future__ import annotations

import csv
import functools
import hashlib
import json
import os
import platform
import shutil
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from datetime import UTC, datetime
from pathlib import Path

from chord.bench.chord import HAND_METRICS, METRICS, ChordEvalConfig, evaluate_chord, write_chord_report
from chord.bench.report import write_json
from chord.bench.table_report import record_poses, write_table
from chord.bench.tables import Row, Table, row_overrides_ok
from chord.config import Config, resolve, setting, to_dict
from chord.io.version import code_version
from chord.models.backbone import BackboneConfig
from chord.prior.base import prior_fingerprint
from chord.recon.pipeline import ReconConfig
from chord.train.chord import PRESETS as CHORD_PRESETS
from chord.train.chord import (
    ChordDataConfig,
    ChordExperiment,
    SampleCache,
    dataset_categories,
    stage_experiment,
    train_chord,
)


@dataclass(frozen=True)
class BenchPreset(Config):
    """What every row of a table is trained and evaluated with."""

    experiment: ChordExperiment = setting(factory=ChordExperiment)
    """Both stages' networks and training (each row overrides some fields of it)."""
    eval: ChordEvalConfig = setting(factory=ChordEvalConfig)
    """The evaluation of each row on the test split (pose, extraction, sample limit)."""


def _tiny_experiment() -> ChordExperiment:
    e = CHORD_PRESETS["cpu"]
    t = replace(e.gn.train, epochs=1, batch_size=2, num_workers=0)
    return ChordExperiment(
        data=replace(e.data, image_size=32, sdf_points=64),
        gn=replace(e.gn, model=replace(e.gn.model, input_size=32, channels=4, downsamples=2, blocks=1), train=t),
        gs=replace(e.gs, model=replace(e.gs.model, backbone=BackboneConfig(depth=18, width=8), input_size=32, width=16,
                                       anchors=16, shape_resolution=8, shape_channels=4, prior_grid=8), train=t))


_CPU = CHORD_PRESETS["cpu"]
PRESETS: dict[str, BenchPreset] = {
    "tiny": BenchPreset(_tiny_experiment(), ChordEvalConfig(limit=2, recon=ReconConfig(coarse=16))),
    "cpu": BenchPreset(replace(_CPU, gs=replace(_CPU.gs, train=replace(_CPU.gs.train, epochs=10, lr_milestones=(8,)))),
                       ChordEvalConfig(limit=64)),
    "paper": BenchPreset(CHORD_PRESETS["paper"], ChordEvalConfig()),
}
"""The harness's presets (see the module docstring for their times)."""


# ----------------------------------------------------------------------------- keys


def short_hash(data: object) -> str:
    """12 hex digits of the SHA-256 of ``data`` as canonical JSON."""
    return hashlib.sha256(json.dumps(data, sort_keys=True).encode()).hexdigest()[:12]


def data_fingerprint(data: str | Path) -> str:
    """The dataset's manifest ``sha256sums`` field (the checksum over its files).

    Raises:
        FileNotFoundError: no manifest. ValueError: a manifest without ``sha256sums``.
    """
    from chord.data import comic_format as fmt

    manifest = fmt.read_manifest(Path(data))
    if not manifest.get("sha256sums"):
        raise ValueError(f"{data}/manifest.json has no sha256sums; regenerate the dataset (chord data generate)")
    return str(manifest["sha256sums"])


def priors_fingerprint(config: ChordDataConfig, categories: Sequence[str]) -> dict[str, str]:
    """``{file name: fingerprint}`` of the prior files a run reads (``<category>_<method>.prior``): the SHA-256
    of their content without the build time (:func:`chord.prior.base.prior_fingerprint`), so priors rebuilt on a
    new machine from the same data give the same keys as the committed records.

    Raises:
        ValueError: no priors folder. FileNotFoundError: a category's prior file is missing.
    """
    if not config.priors:
        raise ValueError("no priors folder: pass --priors DIR holding <category>_<method>.prior files")
    out = {}
    for c in categories:
        path = Path(config.priors) / f"{c}_{config.prior_method}.prior"
        if not path.is_file():
            raise FileNotFoundError(f"{path}: no {config.prior_method} prior of {c}; build it with `chord prior "
                                    f"build --category {c} --method {config.prior_method} --data DIR --out {path}`")
        out[path.name] = prior_fingerprint(path)
    return out


def row_experiment(base: ChordExperiment, row: Row, priors: str | Path | None) -> ChordExperiment:
    """The row's resolved experiment: ``base`` with ``data.priors`` (absolute) and the row's overrides.

    Raises:
        ValueError: an override of the training budget. ConfigError: a bad override.
    """
    row_overrides_ok(row)
    if priors is not None:
        base = replace(base, data=replace(base.data, priors=str(Path(priors).resolve())))
    return resolve(base, overrides=row.overrides)


def gn_experiment(experiment: ChordExperiment) -> ChordExperiment:
    """The experiment G_N is trained with: ``experiment`` with the data settings only G_S reads at their defaults."""
    d = ChordDataConfig()
    return replace(experiment, data=replace(experiment.data, object_maps=d.object_maps, sdf_points=d.sdf_points,
                                            far_fraction=d.far_fraction, far_radius=d.far_radius))


@dataclass(frozen=True)
class RowPlan:
    """Where one row's runs live and what identifies them."""

    experiment: ChordExperiment
    key: str
    gn_key: str
    run: Path
    gn_run: Path


@dataclass(frozen=True)
class EvalData:
    """Where a table's rows are evaluated: the test split of chord's dataset (``comic``, the training data's) or
    of a public dataset at ``root`` (``oakink`` | ``dexycb``, Table F; :mod:`chord.bench.public`)."""

    name: str = "comic"
    root: str = ""

    def key(self) -> dict:
        """What evaluation keys and records add for it (nothing for chord's data, so earlier keys hold)."""
        return {} if self.name == "comic" else {"dataset": self.name, "root": str(Path(self.root).resolve())}


KEY_NEUTRAL_DEFAULTS: dict[tuple[str, ...], object] = {
    ("gs", "model", "appearance_maps"): "separate",  # ChordExperiment
    ("gs", "appearance_maps"): "separate",  # StageExperiment (G_N's key)
    ("gs", "model", "pose_feature"): "chord48",
    ("gs", "pose_feature"): "chord48",
    ("object_maps",): "gn",  # ChordEvalConfig
}
"""Settings added after rows were first run: at these values they are left out of the keys, so the rows and
evaluations made before keep their keys (and are reused)."""

GN_KEY_NEUTRAL_DEFAULTS: dict[tuple[str, ...], object] = {
    **KEY_NEUTRAL_DEFAULTS,
    ("data", "far_fraction"): ChordDataConfig().far_fraction,  # G_S-only data settings: G_N's runs keep their keys
    ("data", "far_radius"): ChordDataConfig().far_radius,
}
"""What G_N's key leaves out besides: data settings only G_S reads, added after G_N runs were made (rows that
use them do change key: they train differently)."""


def key_dict(config, neutral: dict[tuple[str, ...], object] = KEY_NEUTRAL_DEFAULTS) -> dict:
    """:func:`chord.config.to_dict` of ``config`` without the ``neutral`` settings at their defaults (by default
    :data:`KEY_NEUTRAL_DEFAULTS`) and without the priors folder's path (``data.priors``; the priors' content is
    in the keys): what keys and records are computed from."""
    d = to_dict(config)
    for path, default in neutral.items():
        node = d
        for part in path[:-1]:
            node = node.get(part) if isinstance(node, dict) else None
        if isinstance(node, dict) and node.get(path[-1], object()) == default:
            del node[path[-1]]
    if isinstance(d.get("data"), dict):  # where the priors lie: their content counts (priors_fingerprint)
        d["data"].pop("priors", None)
    return d


def keyed_experiment(experiment: ChordExperiment) -> ChordExperiment:
    """What a row's key is computed from: ``experiment``, with ``data.object_maps`` at its default when G_S has
    no appearance stream (it never reads the object maps then, so Table E's ``none`` shares Table B's
    ``I+S+P`` run instead of training the same network again)."""
    if experiment.gs.model.use_appearance:
        return experiment
    return replace(experiment, data=replace(experiment.data, object_maps=ChordDataConfig().object_maps))


def reads_gn(experiment: ChordExperiment, evaluation: ChordEvalConfig) -> bool:
    """Whether a row needs G_N: its G_S reads object maps (the appearance stream) and they are G_N's, in training
    (``data.object_maps=gn``) or at test time (the evaluation's ``object_maps=gn``). The other rows train and are
    evaluated without one (Table B's rows without appearance, Table C's shape-only rows, Table E's rows on the true
    maps); G_N is not used by them, so leaving it out changes no figure."""
    return experiment.gs.model.use_appearance and "gn" in (experiment.data.object_maps, evaluation.object_maps)


def plan_row(base: ChordExperiment, row: Row, data: str | Path, out: Path, priors: str | Path | None,
             data_sha: str | None = None) -> RowPlan:
    """The row's experiment, its keys and run folders under ``out/runs`` (see the module docstring)."""
    e = row_experiment(base, row, priors)
    sha = data_sha or data_fingerprint(data)
    prior_sha = priors_fingerprint(e.data, dataset_categories(data, e.data.categories))
    key = short_hash({"experiment": key_dict(keyed_experiment(e)), "data": sha, "priors": prior_sha})
    gn_key = short_hash({"gn": key_dict(stage_experiment(gn_experiment(e), "gn"), GN_KEY_NEUTRAL_DEFAULTS),
                         "data": sha, "priors": prior_sha})
    return RowPlan(e, key, gn_key, out / "runs" / f"row-{key}", out / "runs" / f"gn-{gn_key}")


# ----------------------------------------------------------------------------- training and evaluation


def stage_done(stage_dir: Path, epochs: int) -> bool:
    """Whether the run folder ``stage_dir`` holds a last checkpoint of its final epoch (``epochs``)."""
    from chord.engine.trainer import read_resume_epoch

    last = Path(stage_dir) / "checkpoints" / "last.ckpt"
    if not last.is_file():
        return False
    return read_resume_epoch(last) + 1 >= epochs


def _timing(run: Path) -> dict:
    path = run / "timing.json"
    return json.loads(path.read_text()) if path.is_file() else {}


def _train(data: str | Path, run: Path, experiment: ChordExperiment, stage: str, progress: bool,
           log: Callable[[str], None], what: str, cache: SampleCache) -> dict:
    """Train (or resume, or reuse) one stage in ``run/<stage>`` (prepared samples from and into ``cache``); returns
    ``{"seconds", "reused", "resumed"}``."""
    folder = run / stage
    epochs = (experiment.gn if stage == "gn" else experiment.gs).train.epochs
    if stage_done(folder, epochs):
        log(f"  {what}: reusing {folder}")
        return {"seconds": _timing(run).get(stage, float("nan")), "reused": True, "resumed": False}
    resume = (folder / "config.yaml").is_file()
    log(f"  {what}: {'resuming' if resume else 'training'} in {folder}")
    t = time.perf_counter()
    train_chord(data, run, experiment, stage=stage, resume=resume, progress=progress, cache=cache)
    seconds = time.perf_counter() - t
    write_json(run / "timing.json", {**_timing(run), stage: seconds})
    return {"seconds": seconds, "reused": False, "resumed": resume}


def _link_gn(plan: RowPlan) -> None:
    """``RUN/gn`` -> the shared G_N run (a relative symlink, else a copy)."""
    link, target = plan.run / "gn", plan.gn_run / "gn"
    if link.exists():
        return
    plan.run.mkdir(parents=True, exist_ok=True)
    if link.is_symlink():  # dangling
        link.unlink()
    try:
        link.symlink_to(os.path.relpath(target, plan.run), target_is_directory=True)
    except OSError:
        shutil.copytree(target, link)


def cpu_model() -> str:
    """The CPU's model name (``/proc/cpuinfo``; the platform's processor string elsewhere)."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def hardware(accelerator: str) -> dict:
    """The machine a row ran on: the device's name, CPU count and model, the vector instructions torch's CPU kernels
    use (AVX2 and AVX512 kernels round differently, so the same seed can give other bytes on another CPU), the
    torch version, the platform."""
    import torch

    gpu = accelerator in ("gpu", "cuda", "auto") and torch.cuda.is_available()
    return {"device": torch.cuda.get_device_name(0) if gpu else (platform.processor() or platform.machine()),
            "accelerator": "cuda" if gpu else "cpu", "cpus": os.cpu_count(), "cpu": cpu_model(),
            "cpu_capability": torch.backends.cpu.get_cpu_capability(), "torch": torch.__version__,
            "platform": platform.platform()}


def eval_folder(run: Path, eval_key: dict) -> Path:
    """``RUN/eval/<hash>/``: where the evaluation with settings ``eval_key`` (a row record's ``eval``, with its
    ``pose``) of the run ``run`` writes ``metrics.json`` and ``samples.csv``."""
    return Path(run) / "eval" / short_hash(eval_key)


@functools.cache
def shipped_preceding():
    """The shipped preceding network (``chord/weights/preceding.pt``, SHA-256 checked) and its file's SHA-256:
    what ``+Est.pose`` evaluations estimate the hand and the prior's pose with."""
    from chord.recon.loading import load_models

    models = load_models({"preceding"})
    return models.preceding, models.weights.entries[0]["sha256"]


def evaluate_run(run: Path, data: str | Path, config: ChordEvalConfig, progress: bool,
                 log: Callable[[str], None], eval_data: EvalData = EvalData(),
                 gn: bool = True) -> tuple[dict, float, bool, Path]:
    """Reconstruct and score the test split (of ``data``, or of ``eval_data``'s public dataset) with ``run``'s G_N
    (unless ``gn`` is False: :func:`reads_gn`) and G_S (or read back a finished evaluation); ``config.pose ==
    "est"`` takes the poses from :func:`shipped_preceding` (optimisation IK by default).

    Returns:
        (the metrics of :func:`chord.bench.chord.write_chord_report`, seconds, whether it was read back, the
        evaluation's folder, :func:`eval_folder`).
    """
    from chord.hand import load_hand_model
    from chord.recon.models import load_chord, stage_checkpoint
    from chord.recon.pipeline import Reconstructor

    folder = eval_folder(run, {**key_dict(config), **eval_data.key()})
    where = "" if eval_data.name == "comic" else f" of {eval_data.name}"
    if (folder / "metrics.json").is_file():
        metrics = json.loads((folder / "metrics.json").read_text())
        log(f"  evaluation ({config.pose} pose{where}): reusing {folder}")
        return metrics, float(metrics.get("seconds", float("nan"))), True, folder
    log(f"  evaluation ({config.pose} pose{where}): {config.limit or 'every'} test samples into {folder}")
    t = time.perf_counter()
    hand = load_hand_model()
    preceding, meta = None, {}
    if config.pose == "est":
        preceding, sha = shipped_preceding()
        meta = {"preceding_sha256": sha}
    models = load_chord(stage_checkpoint(run, "gn") if gn else None, stage_checkpoint(run, "gs"))
    dataset = None
    if eval_data.name != "comic":
        from chord.bench.public import PublicTestSet, open_loader

        dataset = PublicTestSet(open_loader(eval_data.name, eval_data.root, list(models.categories)), models.priors)
    rows, refs, _ = evaluate_chord(Reconstructor(models, hand, config.recon), hand, data, "test", config,
                                   preceding=preceding, progress=progress, dataset=dataset)
    seconds = time.perf_counter() - t
    source = {"data": str(data)} if dataset is None else eval_data.key()
    metrics = write_chord_report(rows, refs, folder, config, {"ckpt": str(run), **source, "split": "test",
                                                              "seconds": seconds, **meta})
    return metrics, seconds, False, folder


def sample_scores(folder: Path) -> list[dict]:
    """Each test sample's Chamfer distance in an evaluation folder's ``samples.csv``: ``[{"sample_id", "category",
    "cd_mm2", "ref_cd_mm2"}]`` in mm², ``cd_mm2`` None where the reconstruction had no surface. A row record keeps
    them, so the paired comparisons of ``benchmarks/bench_spread.py`` need only the records, not the run folders."""
    with open(Path(folder) / "samples.csv") as f:
        rows = list(csv.DictReader(f))
    number = lambda v: None if v in ("", "nan") else float(v)  # noqa: E731
    return [{"sample_id": r["sample_id"], "category": r["category"], "cd_mm2": number(r["cd_mm2"]),
             "ref_cd_mm2": number(r["ref_cd_mm2"])} for r in rows]


def final_val_loss(stage_dir: Path, log: Callable[[str], None]) -> float:
    """The last logged ``val/total`` of a stage's run folder: G_S's clamped SDF loss on the validation split, what
    the row learned independently of the mesh extraction. NaN when the run has none, with a warning line through
    ``log`` naming the reason (no training logs, or no validation logged)."""
    from chord.engine.curves import read_metrics

    try:
        metrics = read_metrics(stage_dir)[0]
    except ValueError as e:
        log(f"  warning: no validation loss for the record: {e}")
        return float("nan")
    if "val/total" not in metrics:
        log(f"  warning: no validation loss for the record: {stage_dir} logged no val/total (no val split?)")
        return float("nan")
    return float(metrics["val/total"][1][-1])


def _means(summary: dict) -> dict:
    return {m: summary[m]["mean"] for m in (*METRICS, *HAND_METRICS) if m in summary}


def _record_metrics(metrics: dict) -> dict:
    """A row record's metrics: the means overall and per category, the reference's, the sample counts."""
    model = metrics["model"]
    return {"overall": _means(model["overall"]), "per_category": {c: _means(s) for c, s in model["per_category"].items()},
            "reference": _means(metrics["reference"]["overall"]), "samples": model["samples"],
            "no_surface": metrics["no_surface"]}


def run_row(table: Table, row: Row, plan: RowPlan, data: str | Path, record_path: Path, preset: str,
            config: BenchPreset, data_sha: str, progress: bool, log: Callable[[str], None],
            eval_data: EvalData = EvalData(), cache: SampleCache | None = None) -> dict:
    """Train (or reuse) and evaluate one row under each of ``table.poses``; writes its record to
    ``record_path`` (:func:`row_record_path`) and returns it. ``cache``: the prepared training samples shared with
    the table's other rows (a fresh one by default)."""
    cache = cache if cache is not None else SampleCache()
    e = plan.experiment
    uses_gn = reads_gn(e, config.eval)
    if uses_gn:
        gn = _train(data, plan.gn_run, gn_experiment(e), "gn", progress, log, f"G_N gn-{plan.gn_key}", cache)
        _link_gn(plan)
    else:
        log("  G_N: not needed (this G_S reads no G_N maps)")
        gn = {"seconds": None, "reused": True}
    gs = _train(data, plan.run, e, "gs", progress, log, f"G_S row-{plan.key}", cache)
    by_pose, samples, eval_s, eval_reused = {}, {}, {}, {}
    for pose in table.poses:
        metrics, eval_s[pose], eval_reused[pose], folder = evaluate_run(plan.run, data, replace(config.eval, pose=pose),
                                                                        progress, log, eval_data, uses_gn)
        by_pose[pose] = _record_metrics(metrics)
        samples[pose] = sample_scores(folder)
    main = table.poses[0]
    record = {
        "table": table.name, "row": row.name, "key": plan.key, "gn_key": plan.gn_key if uses_gn else None,
        "preset": preset,
        "eval": {**key_dict(replace(config.eval, pose=main)), **eval_data.key()}, "data": str(data),
        "data_sha256sums": data_sha,
        "date": datetime.now(UTC).isoformat(timespec="seconds"),
        "metrics": by_pose[main], "by_pose": by_pose, "samples": samples,
        "val_loss": {"gs": final_val_loss(plan.run / "gs", log)},
        "seconds": {"train_gn": gn["seconds"], "train_gs": gs["seconds"], "eval": eval_s[main],
                    **{f"eval_{p}": eval_s[p] for p in table.poses[1:]}},
        "trained": {"gn": not gn["reused"], "gs": not gs["reused"], "eval": not eval_reused[main]},
        "seeds": {"gn": e.gn.train.seed, "gs": e.gs.train.seed},
        "hardware": hardware(e.gs.train.accelerator),
        "run": str(plan.run), "overrides": list(row.overrides), "config": to_dict(e), "code": code_version(),
    }
    write_json(record_path, record)
    return record


def table_tag(table: Table, seed: int | None = None, eval_data: EvalData = EvalData()) -> str:
    """The name of a table's outputs: its letter, ``-<dataset>`` for a public test set, ``-seed<S>`` for a G_S
    seed other than the preset's."""
    return (table.name + ("" if eval_data.name == "comic" else f"-{eval_data.name}")
            + ("" if seed is None else f"-seed{seed}"))


def row_record_path(out: Path, table: Table, row: Row, seed: int | None = None, eval_data: EvalData = EvalData()) -> Path:
    """``OUT/rows/<table tag>-<row>.json`` (:func:`table_tag`)."""
    return Path(out) / "rows" / f"{table_tag(table, seed, eval_data)}-{row.name}.json"


def finished_record(path: Path, key: str, config: BenchPreset, poses: Sequence[str] = ("gt",),
                    eval_data: EvalData = EvalData()) -> dict | None:
    """The row record at ``path`` when it is of ``key``, the same evaluation settings and test set, and has every
    pose of ``poses`` evaluated, else None."""
    if not path.is_file():
        return None
    try:
        record = json.loads(path.read_text())
    except json.JSONDecodeError:
        return None
    if record.get("key") != key or record.get("eval") != {**key_dict(replace(config.eval, pose=poses[0])),
                                                          **eval_data.key()}:
        return None
    return record if set(poses) <= set(record_poses(record)) else None


def run_table(table: Table, data: str | Path, out: str | Path, preset: str | BenchPreset = "cpu",
              priors: str | Path | None = None, progress: bool = True, log: Callable[[str], None] = print,
              rows: Sequence[str] | None = None, seed: int | None = None, eval_data: EvalData = EvalData(),
              cache: SampleCache | None = None) -> list[dict]:
    """Train, evaluate and report the rows of ``table`` (all, or those named in ``rows``) on dataset ``data``.

    Args:
        table: from :data:`chord.bench.tables.TABLES`. data: a chord dataset (train/val/test splits).
        out: the output folder (see the module docstring). preset: a :data:`PRESETS` name or a
            :class:`BenchPreset`. priors: the folder of ``<category>_<method>.prior`` files (default: the
            preset experiment's ``data.priors``). progress: progress bars. log: one call per line of news.
        rows: row names to run (default: every row); the table written still lists every row with a finished
            record of the current settings, so running a few rows never drops the others from it.
        seed: G_S's training seed (initialisation, pose perturbations, SDF samples, batch order) instead of
            the preset's, to measure the spread of a row; G_N keeps the preset's and is shared. The table's
            outputs go to ``OUT/<table>-seed<S>/`` and its records to ``OUT/rows/<table>-seed<S>-<row>.json``.
        eval_data: evaluate on a public dataset's test split instead of ``data``'s (Table F only; the rows still
            train on ``data``); outputs ``OUT/F-<dataset>/``.
        cache: the prepared training samples to share with other tables run in this process (a fresh one by
            default; the table's rows share it either way).
    Returns:
        The selected rows' records (those of ``OUT/rows/*.json``), in the table's order.
    Raises:
        TableUnavailable: the table needs what chord does not have yet. ValueError: an unknown
            preset or row name, no priors folder, a public test set for a table other than F.
            FileNotFoundError: a missing dataset or prior file.
    """
    table.check_available()
    if eval_data.name != "comic" and not table.per_category:
        raise ValueError(f"table {table.name} evaluates on chord's data only; a public dataset ({eval_data.name}) "
                         "is for Table F (per category)")
    if isinstance(preset, str):
        if preset not in PRESETS:
            raise ValueError(f"no bench preset {preset!r}; choose one of {', '.join(PRESETS)}")
        name, config = preset, PRESETS[preset]
    else:
        name, config = "custom", preset
    if table.eval_overrides:
        config = replace(config, eval=resolve(config.eval, overrides=table.eval_overrides))
    if seed is not None:
        e = config.experiment
        config = replace(config, experiment=replace(e, gs=replace(e.gs, train=replace(e.gs.train, seed=seed))))
    out, selected, tag = Path(out), table.select(rows), table_tag(table, seed, eval_data)
    data_sha = data_fingerprint(data)
    plans = {r.name: plan_row(config.experiment, r, data, out, priors, data_sha) for r in selected}
    records, cache = {}, cache if cache is not None else SampleCache()
    # the rows without G_N first, then those with it: G_S's prepared training samples (which hold G_N's maps where
    # it reads them; one set at a time in ``cache``) are made once per group instead of at every switch
    for i, row in enumerate(sorted(selected, key=lambda r: reads_gn(plans[r.name].experiment, config.eval)), 1):
        path = row_record_path(out, table, row, seed, eval_data)
        record = finished_record(path, plans[row.name].key, config, table.poses, eval_data)
        if record is not None:
            log(f"[table {tag}] row {i}/{len(selected)} {row.name}: done before, reusing its record")
        else:
            log(f"[table {tag}] row {i}/{len(selected)} {row.name} ({', '.join(row.overrides) or 'defaults'})")
            record = run_row(table, row, plans[row.name], data, path, name, config, data_sha, progress, log,
                             eval_data, cache)
        records[row.name] = record

    def finished(row: Row) -> dict | None:  # an unselected row's record, if it is finished and current
        try:
            key = plan_row(config.experiment, row, data, out, priors, data_sha).key
        except FileNotFoundError:  # its priors are not built, so it has no current record either
            return None
        return finished_record(row_record_path(out, table, row, seed, eval_data), key, config, table.poses,
                               eval_data)

    # the table lists every row with a finished record, so running a few rows never drops the others from it
    shown = [records[r.name] if r.name in records else finished(r) for r in table.rows]
    write_table(out / tag, table, [r for r in shown if r is not None],
                {"preset": name, "data": str(data), "data_sha256sums": data_sha,
                 "limit": config.eval.limit, "seed_gs": config.experiment.gs.train.seed,
                 **({"test_set": f"{eval_data.name} at {eval_data.root}"} if eval_data.name != "comic" else {})})
    log(f"[table {tag}] wrote {out / tag}/results.csv, table.md")
    return [records[r.name] for r in selected]
