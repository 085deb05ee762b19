"""Training CHORD's deformation networks in the paper's stages: G_N, then G_S (Appendix A).

``chord train chord --data DIR --priors DIR --out RUN [--stage gn|gs|all]`` runs
:func:`train_chord`. The preceding models train on their own (``chord train preceding``);
G_N and G_S train on perturbed ground-truth poses (:mod:`chord.train.chord_data`); G_S's
object maps are G_N's predictions (``data.object_maps=gn``, so stage gs needs RUN/gn, unless G_S has no
appearance stream and so reads no maps) or the ground truth's (``gt``). Each stage is its own resumable run folder::

    RUN/gn/   G_N's run (config.yaml, checkpoints/, logs/, tensorboard/)
    RUN/gs/   G_S's run

Presets: ``cpu`` (the default; trains the shipped networks on a 2-core CPU) and ``paper``
(Appendix A: ResNet-34, 256^2 images, batch 32, 100 epochs, learning rate 1e-4 decayed to
1e-5 after 70 epochs, the paper's decoder width 512 and pix2pixHD's generator size; a GPU).
"""

from __future__ import annotations

import functools
import json
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path

from torch import nn
from torch.utils.data import Dataset

from chord.config import Config, setting, to_dict
from chord.data.augment import AugmentConfig
from chord.engine.config import PAPER as PAPER_TRAIN
from chord.engine.config import TrainConfig
from chord.engine.datamodule import DataModule
from chord.engine.module import TaskModule
from chord.engine.trainer import FitResult, fit
from chord.hand import load_hand_model
from chord.models.backbone import BackboneConfig
from chord.models.batches import collate
from chord.models.gn import GNConfig, NormalDepthNet, PerceptualLoss, gn_loss
from chord.models.gs import ChordSDF, GSConfig, gs_loss, prior_frames
from chord.prior.base import prior_meshes
from chord.recon.inputs import PriorRenderer
from chord.recon.models import load_gn, load_gs, stage_checkpoint
from chord.train.chord_data import ChordSamples
from chord.train.perturb import PerturbConfig
from chord.train.validation import validation_samples

STAGES = ("gn", "gs")


@dataclass(frozen=True)
class ChordDataConfig(Config):
    """What both stages train on."""

    priors: str = ""
    """Folder of the category priors, ``<category>_<prior_method>.prior`` (chord prior build), or G_S weights
    (a ``.pt`` or ``.ckpt`` file, e.g. the shipped ``chord/weights/chord-gs.pt``): the priors they carry, as
    they were re-extracted for them (``prior_method`` and ``prior_resolution`` then do not apply)."""
    prior_method: str = setting("dit", choices=("voxel", "deepsdf", "dit"))
    """Which prior files to use (the paper's best: dit)."""
    prior_resolution: int = setting(40, ge=0, le=256)
    """The priors are re-extracted at this many grid points per axis (0: as stored): light meshes to render
    and to ship, the same in training and reconstruction."""
    image_size: int = setting(128, ge=16, le=1024)
    """Side of the networks' images and maps (the dataset's side divided by an integer)."""
    sdf_points: int = setting(1024, ge=1, le=1_000_000)
    """SDF samples per G_S training item (drawn afresh every epoch)."""
    far_fraction: float = setting(0.125, ge=0, le=1)
    """Share of each G_S item's SDF samples drawn from the far field: uniform points in the ball of radius
    ``far_radius`` prior bounding-sphere radii about the prior (with the instance's exact SDF). The instance's
    own samples reach 1.1 of *its* radius, while meshes are extracted in a cube of half side 1.3 of the
    *prior's* (``ReconConfig.cube_scale``): without these most of that cube is never seen in training, and G_S
    grew sheets there (docs/chord.md). 0: none."""
    far_radius: float = setting(2.4, gt=0)
    """Radius of the far-field ball, in prior bounding-sphere radii (:func:`chord.geometry.mesh.bounding_sphere`).
    The extraction cube is axis-aligned in the camera frame, so in the prior's frame it is turned any way: its
    corners reach 1.3 x sqrt(3) = 2.25 radii. 2.4 leaves room for the prior's pose error."""
    variants: int = setting(1, ge=1, le=1000)
    """Perturbation draws per sample, rendered once (epoch e uses draw e % variants)."""
    perturb: PerturbConfig = setting(factory=PerturbConfig)
    """Sizes of the pose perturbations."""
    augment: AugmentConfig = setting(factory=lambda: AugmentConfig(scale=0.0, shift=0.0, rotation_deg=0.0))
    """Colour jitter of the training images (geometric augmentations would stale the rendered maps: off)."""
    categories: tuple[str, ...] = ()
    """Train on these categories only (empty: every category of the dataset)."""
    store: str = ""
    """Folder for samples prepared on disk: one file per sample (and instance), under a subfolder named by the
    hash of what they are made from (:func:`samples_key`), so training holds a batch, not the split, in memory
    and a later run with the same inputs (a resumed run, the next stage's rerun, another bench row) reads them
    instead of preparing them again. Given, every split goes there; empty, a split of more than
    ``memory_samples`` samples goes to ``<run folder>/samples`` (beside RUN/gn and RUN/gs)."""
    memory_samples: int = setting(4000, ge=0, le=10_000_000)
    """Without ``store``, splits of at most this many samples are prepared in memory (about 0.45 MB each per
    variant at 128^2; a large set's 24,000 would need 11 GB)."""
    object_maps: str = setting("gn", choices=("gn", "gt"))
    """G_S's object depth and normal maps in training: 'gn' the run's trained G_N's predictions (RUN/gn, what
    G_S gets at test time), 'gt' the ground truth's."""


@dataclass(frozen=True)
class GNTraining(Config):
    """G_N's network and training."""

    model: GNConfig = setting(factory=lambda: GNConfig(blocks=2))
    """The network and its loss (cpu: 2 residual blocks, half the cost of 4)."""
    train: TrainConfig = setting(factory=lambda: TrainConfig(epochs=9, batch_size=16, lr=1e-3, lr_milestones=(7,)))
    """Optimiser, schedule, hardware."""
    init: str = ""
    """Weights to start from instead of random ones (a G_N checkpoint or exported weights of the same network, e.g.
    the shipped ``chord/weights/chord-gn.pt``: fine-tuning); empty: from scratch. A resumed run ignores it."""


@dataclass(frozen=True)
class GSTraining(Config):
    """G_S's network and training."""

    model: GSConfig = setting(factory=lambda: GSConfig(backbone=BackboneConfig(depth=18, width=32), shape_resolution=24,
                                                       shape_channels=8))
    """The network and its loss (cpu: a 24^3 shape volume; a width-32 encoder, which oneDNN runs faster than 16)."""
    train: TrainConfig = setting(factory=lambda: TrainConfig(epochs=14, batch_size=16, lr=5e-4, lr_milestones=(11,)))
    """Optimiser, schedule, hardware."""
    init: str = ""
    """Weights to start from (a G_S checkpoint or exported weights of the same network and priors); empty: from
    scratch. A resumed run ignores it."""


@dataclass(frozen=True)
class ChordExperiment(Config):
    """Everything that determines a CHORD training run (both stages)."""

    data: ChordDataConfig = setting(factory=ChordDataConfig)
    """The training data of both stages."""
    gn: GNTraining = setting(factory=GNTraining)
    """Stage 1: G_N."""
    gs: GSTraining = setting(factory=GSTraining)
    """Stage 2: G_S."""


@dataclass(frozen=True)
class StageExperiment(Config):
    """One stage's run: what its run folder records (and checks on resume)."""

    stage: str = setting("gn", choices=STAGES)
    """Which network: gn | gs."""
    data: ChordDataConfig = setting(factory=ChordDataConfig)
    """The training data."""
    gn: GNConfig = setting(factory=GNConfig)
    """G_N's settings (stage gn)."""
    gs: GSConfig = setting(factory=GSConfig)
    """G_S's settings (stage gs)."""
    train: TrainConfig = setting(factory=TrainConfig)
    """The stage's training."""
    init: str = ""
    """The weights the stage started from (empty: random; :attr:`GNTraining.init`)."""


_PAPER_TRAIN = replace(PAPER_TRAIN, num_workers=4)
PRESETS = {
    "cpu": ChordExperiment(),
    "paper": ChordExperiment(
        data=replace(ChordDataConfig(), image_size=256, sdf_points=2048, variants=4),
        gn=GNTraining(model=replace(GNConfig(), input_size=256, channels=64, downsamples=4, blocks=9), train=_PAPER_TRAIN),
        gs=GSTraining(model=replace(GSConfig(), backbone=BackboneConfig(depth=34, width=64), input_size=256, width=512,
                                    shape_resolution=32, shape_channels=32), train=_PAPER_TRAIN)),
}
"""Named experiments (``chord config show train.chord.paper``)."""


def stage_experiment(experiment: ChordExperiment, stage: str) -> StageExperiment:
    """The part of ``experiment`` that one stage's run depends on."""
    if stage not in STAGES:
        raise ValueError(f"unknown stage {stage!r}; choose one of {STAGES}")
    part = experiment.gn if stage == "gn" else experiment.gs
    other = {"gs": GSConfig()} if stage == "gn" else {"gn": GNConfig()}  # the other network's settings: defaults
    return StageExperiment(stage=stage, data=experiment.data, train=part.train, init=part.init, **{stage: part.model},
                           **other)


class GNLoss(nn.Module):
    """G_N's loss with its (optional, frozen) perceptual network; not part of the checkpoint."""

    def __init__(self, config: GNConfig):
        super().__init__()
        self.config = config
        vgg = PerceptualLoss(config.perceptual_weights) if config.perceptual_weights else None
        object.__setattr__(self, "_vgg", vgg)  # unregistered: the checkpoint holds G_N only

    def forward(self, out, batch):
        vgg = self._vgg.to(out.raw.device) if self._vgg is not None else None
        return gn_loss(out, batch, self.config, vgg)


def priors_are_weights(data: ChordDataConfig) -> bool:
    """Whether ``data.priors`` names G_S weights (whose carried priors to use) rather than a folder of prior files."""
    return Path(data.priors).suffix in (".pt", ".ckpt")


def load_priors(data: ChordDataConfig, categories) -> dict:
    """The prior meshes of ``categories`` from ``data.priors``."""
    if not data.priors:
        raise ValueError("no priors folder: pass --priors DIR (or --set data.priors=DIR) holding "
                         f"<category>_{data.prior_method}.prior files")
    if priors_are_weights(data):
        carried = load_gs(data.priors)[0].prior_meshes()
        missing = sorted(set(categories) - set(carried))
        if missing:
            raise ValueError(f"{data.priors} carries no prior of {', '.join(missing)} (it has {', '.join(sorted(carried))})")
        return {c: carried[c] for c in categories}
    return prior_meshes(data.priors, data.prior_method, list(categories), data.prior_resolution)


def dataset_categories(root: str | Path, wanted: tuple[str, ...]) -> list[str]:
    """The categories a training run covers: ``wanted``, else every category of the dataset."""
    from chord.data import comic_format as fmt

    have = list(fmt.read_manifest(Path(root))["config"]["categories"])
    missing = [c for c in wanted if c not in have]
    if missing:
        raise ValueError(f"{root}: the dataset has no {', '.join(missing)} (it has {', '.join(have)})")
    return list(wanted) or have


def build_network(stage: StageExperiment, meshes: dict) -> nn.Module:
    """The stage's plain network (G_S anchors its codes on the priors ``meshes``), its weights those of
    ``stage.init`` when given.

    Raises:
        ValueError: ``stage.init`` holds another network's weights (one line naming the file)."""
    if stage.stage == "gn":
        net = NormalDepthNet(stage.gn)
    else:
        net = ChordSDF(stage.gs, prior_frames(meshes, stage.gs.anchors, stage.gs.cube_margin, seed=stage.train.seed,
                                              grid=stage.gs.prior_grid))
    if stage.init:
        start = (load_gn if stage.stage == "gn" else load_gs)(stage.init)[0]
        try:
            net.load_state_dict(start.state_dict())
        except RuntimeError as e:
            raise ValueError(f"{stage.init}: not weights of this {stage.stage.upper()} ({str(e).splitlines()[0]})") from None
    return net


def _trained_gn(run: Path) -> NormalDepthNet:
    """The G_N of a run folder, for G_S's training maps (one-line error when stage gn has not run)."""
    path = stage_checkpoint(run, "gn")
    if not path.is_file():
        raise ValueError(f"{path}: no trained G_N to predict G_S's object maps; train --stage gn first "
                         "(or --set data.object_maps=gt)")
    return load_gn(path)[0]


class SampleCache:
    """Prepared training samples kept for the next stage run with the same inputs (one set at a time).

    Preparing renders and runs G_N over every sample (~10 minutes on comic6 with 2 cores); a ``chord bench``
    table trains one G_S per row on the same samples, so its harness makes one cache and passes it to every
    :func:`train_chord` call. The key is everything the samples are made from (:func:`samples_key`); a new key
    replaces the set held.
    """

    def __init__(self):
        self.key: str | None = None
        self.samples: tuple[Dataset, Dataset | None] | None = None

    def get(self, key: str, prepare: Callable[[], tuple[Dataset, Dataset | None]]) -> tuple[Dataset, Dataset | None]:
        """The (train, val) samples of ``key``: those held, else ``prepare()``'s (which then replace them)."""
        if self.key != key:
            self.key, self.samples = None, None  # free the old set before preparing the new one
            self.samples, self.key = prepare(), key
        return self.samples


def samples_key(data: str | Path, stage: StageExperiment, categories: list[str], gn_path: Path | None) -> str:
    """What a stage's prepared samples are made from, as a string: the dataset (its path and checksums), the data
    settings, the stage, the seed, the prior files and the G_N checkpoint whose maps they hold (with their
    modification times)."""
    from chord.data import comic_format as fmt

    def stamp(path: Path) -> list:
        return [str(path), path.stat().st_mtime_ns]

    d = stage.data
    priors = [stamp(Path(d.priors))] if priors_are_weights(d) else [stamp(Path(d.priors) / f"{c}_{d.prior_method}.prior")
                                                     for c in categories]
    settings = {k: v for k, v in to_dict(d).items() if k not in ("store", "memory_samples")}  # where, not what
    return json.dumps([str(Path(data).resolve()), fmt.read_manifest(Path(data)).get("sha256sums"), settings,
                       stage.stage, stage.train.seed, priors, stamp(gn_path) if gn_path else None], sort_keys=True)


def samples_store(out: str | Path, data: ChordDataConfig, key: str) -> tuple[Path, int | None]:
    """Where a stage's samples of ``key`` go on disk, and the split size above which they do (None: always):
    ``data.store`` (always) or ``<run folder>/samples`` (above ``data.memory_samples``), in a subfolder named by
    the first 16 hex digits of the key's SHA-256."""
    import hashlib

    digest = hashlib.sha256(key.encode()).hexdigest()[:16]
    if data.store:
        return Path(data.store) / digest, None
    return Path(out).parent / "samples" / digest, data.memory_samples


def train_stage(data: str | Path, out: str | Path, stage: StageExperiment, resume: bool = False,
                progress: bool = True, cache: SampleCache | None = None) -> FitResult:
    """Train one stage on the ``train`` split of ``data`` (validating on ``val``) in the run folder ``out``.

    With ``cache``, prepared samples of the same data, data settings, stage, seed and G_N checkpoint are taken
    from it, and the ones prepared here are left in it (:class:`SampleCache`)."""
    d, t = stage.data, stage.train
    categories = dataset_categories(data, d.categories)
    meshes = load_priors(d, categories)
    renderer, hand = PriorRenderer(meshes), load_hand_model("open")
    common = dict(stage=stage.stage, size=d.image_size, priors=renderer, hand=hand, perturb=d.perturb,
                  variants=d.variants, sdf_points=d.sdf_points, far_fraction=d.far_fraction, far_radius=d.far_radius,
                  seed=t.seed, categories=tuple(categories),
                  progress=progress)
    gn_path = None
    if stage.stage == "gs" and d.object_maps == "gn" and stage.gs.reads_object_maps:
        gn_path = stage_checkpoint(Path(out).parent, "gn").resolve()
        common["gn"] = _trained_gn(Path(out).parent)

    key = samples_key(data, stage, categories, gn_path)
    store, memory_samples = samples_store(out, d, key)

    def prepare() -> tuple[Dataset, Dataset | None]:
        train = ChordSamples(data, "train", augment=d.augment, store=store / "train", memory_samples=memory_samples,
                             **common)
        val = validation_samples(data, categories, f"stage {stage.stage}", lambda: ChordSamples(
            data, "val", **{**common, "variants": 1}, store=store / "val", memory_samples=memory_samples))
        return train, val

    train, val = (cache or SampleCache()).get(key, prepare)
    loss = GNLoss(stage.gn) if stage.stage == "gn" else functools.partial(gs_loss, config=stage.gs)
    return fit(lambda: TaskModule(build_network(stage, meshes), loss, t),
               DataModule(train, val, t, collate=collate, tag_epoch=True), stage, out, resume=resume, progress=progress)


def train_chord(data: str | Path, out: str | Path, experiment: ChordExperiment = PRESETS["cpu"], stage: str = "all",
                resume: bool = False, progress: bool = True, cache: SampleCache | None = None) -> dict[str, FitResult]:
    """Train G_N and/or G_S (``stage`` gn | gs | all) into ``out/gn`` and ``out/gs`` (``cache``: see
    :func:`train_stage`)."""
    stages = STAGES if stage == "all" else (stage,)
    if any(s not in STAGES for s in stages):
        raise ValueError(f"unknown stage {stage!r}; choose gn, gs or all")
    return {s: train_stage(data, Path(out) / s, stage_experiment(experiment, s), resume, progress, cache)
            for s in stages}
