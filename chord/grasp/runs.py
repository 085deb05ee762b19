"""Grasps of several instances (or several grasps of one mesh), each scored and simulated: what
``chord grasp`` runs, as a library call.

:func:`grasp_instances` yields one :class:`GraspOutcome` per grasp, as it is made, so a caller
can report progress; :func:`grasp_record` is a grasp's record in ``grasps.json``.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass

from chord.grasp.physics import SIM_MAX_DISPLACEMENT_CM, SimResult, simulate_instance_grasp
from chord.grasp.quality import hand_part_labels
from chord.grasp.synthesis import GraspResult, GraspSettings, HandGeometry, synthesize_grasp
from chord.hand import HandModel
from chord.objects import ObjectInstance, sample_instance


def plausible_rule(simulated: bool) -> str:
    """The plausibility rule in words, as ``grasps.json`` states it."""
    rule = "penetration <= 5 mm, intersection <= 2 cm3, >= 3 fingers in contact, thumb opposition >= 90 deg"
    return rule + (f", simulation displacement <= {SIM_MAX_DISPLACEMENT_CM} cm" if simulated else "")


def grasp_record(grasp: GraspResult, hand: HandModel, seed: int, name: str, object_file: str,
                 sim: SimResult | None) -> tuple[dict, str, str]:
    """One grasp's ``grasps.json`` record, its printed line and its contact-sheet note (``sim``: the
    simulation's result, None without one)."""
    q = grasp.quality
    record = {"object": object_file, "hand": f"{name}_hand.obj", "seed": seed,
              "template": grasp.template, "hand_model": hand.backend,
              "pose": grasp.pose.tolist(), "shape": grasp.shape.tolist(), "transl": grasp.transl.tolist(),
              "quality": q.to_dict(), "plausible": q.plausible}
    line = (f"{name}: {grasp.template}; penetration {q.penetration_depth_mm:.2f} mm, "
            f"intersection {q.intersection_volume_cm3:.2f} cm3, fingers in contact: "
            f"{', '.join(q.contact_fingers) or 'none'}, thumb opposition {q.opposition_deg:.0f} deg")
    note = f"opp {q.opposition_deg:.0f}"
    if sim is not None:
        record["simulation"] = {"displacement_cm": sim.displacement_cm, "rotation_deg": sim.rotation_deg,
                                "stable": sim.stable, "object_parts": sim.object_parts}
        record["plausible"] = q.plausible and sim.stable
        line += f", simulation displacement {sim.displacement_cm:.1f} cm"
        note += f" sim {sim.displacement_cm:.1f}cm"
    return record, f"{line}; plausible {record['plausible']}", note


@dataclass
class GraspOutcome:
    """One grasp of :func:`grasp_instances`: the instance and grasp (object frame), its name
    (``<category>_<seed>`` or ``<mesh>_g<seed>``), the object's file name, the simulation (or None),
    and its record, printed line and contact-sheet note (:func:`grasp_record`)."""

    instance: ObjectInstance
    grasp: GraspResult
    name: str
    object_file: str
    sim: SimResult | None
    record: dict
    line: str
    note: str


def grasp_instances(hand: HandModel, category: str, n: int, seed: int = 0, settings: GraspSettings | None = None,
                    template: str | None = None, imported: ObjectInstance | None = None, mesh_name: str = "mesh",
                    simulate: bool = True) -> Iterator[GraspOutcome]:
    """``n`` grasps, seeds ``seed .. seed+n-1``: one of each generated instance of ``category`` (instance
    seed = grasp seed), or all of ``imported`` (named ``mesh_name``); each scored and, with
    ``simulate``, simulated (:func:`chord.grasp.physics.simulate_instance_grasp`).

    Raises:
        ValueError: ``n < 1``, or an unknown ``template`` for the category.
    """
    if n < 1:
        raise ValueError(f"-n must be at least 1, got {n}")
    geometry = HandGeometry(hand)
    labels = hand_part_labels(hand.weights.detach().cpu().numpy())
    for s in range(seed, seed + n):
        inst = imported if imported is not None else sample_instance(category, s)
        grasp = synthesize_grasp(hand, inst, seed=s, template=template, settings=settings, geometry=geometry)
        name = f"{mesh_name}_g{s:03d}" if imported is not None else f"{category}_{s:05d}"
        object_file = f"{mesh_name}_object.obj" if imported is not None else f"{name}_object.obj"
        sim = simulate_instance_grasp(grasp.vertices, labels, inst) if simulate else None
        record, line, note = grasp_record(grasp, hand, s, name, object_file, sim)
        yield GraspOutcome(inst, grasp, name, object_file, sim, record, line, note)
