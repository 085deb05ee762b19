"""The networks one run uses, loaded once: the user's files where given, else the shipped ones, each recorded.

:func:`load_models` is the one preamble of everything that reconstructs (``chord reconstruct``, ``chord eval``,
``chord demo``, ``chord app``): G_N and G_S of a ``chord train chord`` run folder or the shipped ones, the hand
model, and whichever of the preceding network, IKNet and the grasp pose the run needs (:func:`networks_needed`
says which, from where the hand and the object's pose come from). Every weights file loaded is listed in
:attr:`LoadedModels.weights` (name, file, SHA-256, shipped or not), stored with the run's results; a file the
user gave is hashed and announced (``note``) before it is loaded, so one that then fails to load is named by
its digest too.
"""

from __future__ import annotations

from collections.abc import Callable, Collection, Mapping
from dataclasses import dataclass, field
from pathlib import Path

from chord.hand import HandModel, load_hand_model
from chord.models.grasp_pose import GraspPose
from chord.models.iknet import IKNet
from chord.models.preceding import PrecedingModel
from chord.recon.models import ChordModels, load_chord, load_preceding, stage_checkpoint

NETWORKS = ("chord", "preceding", "iknet", "grasp-pose")
"""What :func:`load_models` can load: G_N and G_S, the preceding network, IKNet, the grasp pose."""

HINTS = {"chord": "--ckpt RUN", "preceding": "--preceding RUN/checkpoints/best.ckpt",
         "iknet": "--set hand_pose.ik=optim", "grasp-pose": "--grasp-pose FILE"}
"""How a user gives their own file of each network instead of the shipped one (the command line's words); the
first word labels a given file in the SHA-256 line, the whole is the advice when nothing is shipped."""


@dataclass
class WeightsUsed:
    """The weights files a run loaded, in order: ``entries`` of ``{"name", "file", "sha256", "shipped"}``.
    ``note`` gets one line per file the user gave: ``"<label> <path>: sha256 <hex digest>"``."""

    note: Callable[[str], None] | None = None
    entries: list[dict] = field(default_factory=list)

    def given(self, path: str | Path, name: str, label: str) -> Path:
        """A file the user gave for weights ``name``: hashed, announced and recorded (a missing file is left
        for its loader to report)."""
        from chord.io.checksum import sha256_file

        path = Path(path)
        if path.is_file():
            digest = sha256_file(path)
            if self.note is not None:
                self.note(f"{label} {path}: sha256 {digest}")
            self.entries.append({"name": name, "file": str(path), "sha256": digest, "shipped": False})
        return path

    def file(self, given: str | Path | None, name: str, hint: str) -> Path:
        """``given`` (:meth:`given`, labelled by the first word of ``hint``), else the shipped weights ``name``
        (checked against the manifest).

        Raises:
            FileNotFoundError: nothing given and nothing shipped (the message ends ``pass <hint>``).
            ValueError: a shipped file that fails its manifest check.
        """
        if given is not None:
            return self.given(given, name, hint.split()[0])
        from chord.io.weights import read_manifest, shipped_weights

        try:
            path = shipped_weights(name)
        except FileNotFoundError as e:
            raise FileNotFoundError(f"{e}; pass {hint}") from None
        digest = next(e["sha256"] for e in read_manifest() if e["name"] == name)
        self.entries.append({"name": name, "file": str(path), "sha256": digest, "shipped": True})
        return path


@dataclass
class LoadedModels:
    """What a run reconstructs with: ``chord`` (G_N, G_S and the priors; None where not needed), the ``hand``
    model, the ``preceding`` network, ``iknet`` and the ``grasp_pose`` (each None where not needed), and the
    ``weights`` files loaded (:class:`WeightsUsed`)."""

    chord: ChordModels | None
    hand: HandModel
    preceding: PrecedingModel | None = None
    iknet: IKNet | None = None
    grasp_pose: GraspPose | None = None
    weights: WeightsUsed = field(default_factory=WeightsUsed)


def networks_needed(hand_from: str, object_from: str, ik: str) -> set[str]:
    """The :data:`NETWORKS` a reconstruction needs besides G_N and G_S.

    Args:
        hand_from: ``"given"`` (hand parameters), ``"landmarks"`` or ``"preceding"`` (the preceding network's
            keypoints); object_from: ``"given"`` (a pose), ``"grasp"`` or ``"preceding"``; ik: the IK method of
            :class:`chord.models.iknet.HandPoseConfig` (``"iknet"`` needs IKNet wherever keypoints are fitted).
    """
    needed = {"chord"}
    if hand_from == "preceding" or object_from == "preceding":
        needed.add("preceding")
    if object_from == "grasp":
        needed.add("grasp-pose")
    if ik == "iknet" and (hand_from != "given" or object_from == "preceding"):
        needed.add("iknet")
    return needed


def eval_pose(pose: str, preceding_given: bool) -> str:
    """The poses an evaluation gives G_N and G_S: ``"est"`` (the preceding models') or ``"gt"`` (the true ones);
    ``"auto"`` is ``est`` when the user gave a preceding network, else ``gt``."""
    return pose if pose != "auto" else ("est" if preceding_given else "gt")


def evaluation_networks(pose: str, ik: str, hand_from: str = "preceding", object_from: str = "preceding") -> set[str]:
    """The :data:`NETWORKS` reconstructing a dataset's images needs: G_N and G_S, and with ``pose="est"`` those of
    the estimate's sources (``hand_from``: ``"preceding"`` or ``"true"``; ``object_from``: also ``"grasp"``; IKNet
    for ``ik="iknet"``); ``"gt"`` takes the true hand and pose."""
    if pose != "est":
        return networks_needed("given", "given", ik)
    given = lambda source: "given" if source == "true" else source  # noqa: E731
    return networks_needed(given(hand_from), given(object_from), ik)


def load_models(needs: Collection[str] = ("chord",), *, ckpt: str | Path | None = None,
                preceding: str | Path | None = None, iknet: str | Path | None = None,
                grasp_pose: str | Path | None = None, hints: Mapping[str, str] | None = None,
                hand: HandModel | None = None, note: Callable[[str], None] | None = None) -> LoadedModels:
    """Load the networks ``needs`` names (:data:`NETWORKS`), each from the given file, else the shipped one.

    Args:
        ckpt: a ``chord train chord`` run folder (its RUN/gn and RUN/gs best checkpoints, else last).
            preceding / iknet / grasp_pose: files of those networks. hints: per network, how to give one's own (default :data:`HINTS`).
        hand: the hand model (default: the shipped open hand). note: gets each given file's SHA-256 line.
    Raises:
        ValueError: an unknown network name; a file that is not usable weights (one line naming it).
        FileNotFoundError: a missing file, or no shipped weights where none is given.
    """
    unknown = set(needs) - set(NETWORKS)
    if unknown:
        raise ValueError(f"load_models: unknown network(s) {sorted(unknown)}; choose from {', '.join(NETWORKS)}")
    hints = {**HINTS, **(hints or {})}
    weights = WeightsUsed(note)
    hand = load_hand_model() if hand is None else hand
    loaded = LoadedModels(None, hand, weights=weights)
    if "chord" in needs:
        if ckpt is None:
            loaded.chord = load_chord(weights.file(None, "chord-gn", hints["chord"]),
                                      weights.file(None, "chord-gs", hints["chord"]))
        else:
            label = hints["chord"].split()[0]
            loaded.chord = load_chord(weights.given(stage_checkpoint(ckpt, "gn"), "chord-gn", label),
                                      weights.given(stage_checkpoint(ckpt, "gs"), "chord-gs", label))
    if "preceding" in needs:
        loaded.preceding = load_preceding(weights.file(preceding, "preceding", hints["preceding"]))
    if "iknet" in needs:
        from chord.models.iknet import load_iknet

        loaded.iknet = load_iknet(weights.file(iknet, "iknet", hints["iknet"]), hand)
    if "grasp-pose" in needs:
        from chord.models.grasp_pose import load_grasp_pose

        loaded.grasp_pose = load_grasp_pose(weights.file(grasp_pose, "grasp-pose", hints["grasp-pose"]))
    return loaded
