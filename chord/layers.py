"""The layers of the ``chord`` package, lowest first: the one record of the import order.

A module may import from its own layer and the layers below it, never from a layer above
(``tests/test_layers.py`` walks every import, module-level and function-local, and fails
otherwise). Data flows one way: image and estimates -> features -> signed distances ->
mesh -> metrics; the layers follow it (``docs/conventions.md``, "Layers").
"""

from __future__ import annotations

LAYERS: tuple[tuple[str, ...], ...] = (
    ("layers", "config", "geometry", "io"),  # conventions, the config system, math, files
    ("hand", "objects"),  # the hand model, the object categories and their SDFs
    ("grasp", "render", "metrics"),  # grasp synthesis, depth/normal/RGB rendering, scores of meshes
    ("data",),  # the dataset generator, its format, the loaders
    ("engine",),  # the training engine every network trains on (Lightning: config, data module, fit, curves)
    ("prior",),  # categorical object priors (DeepSDF and DIT train on the engine)
    ("models",),  # the networks
    ("recon",),  # the image -> mesh pipeline that runs the models
    ("train",),  # the task wiring of the pipeline's networks (preceding, IKNet, G_N, G_S) on the engine
    ("bench",),  # the experiment tables
    ("viz",),  # pictures: contact sheets, overlays, reports
    ("demo",),  # the main job: generate examples, reconstruct them, write the report
    ("app",),  # the local web app: photos in the browser, served by gradio
    ("cli",),  # the ``chord`` command (and its table of named presets)
)


def layer_of(module: str) -> int:
    """The layer index (0 = lowest) of a ``chord`` module name, e.g. ``"chord.prior.dit"`` -> 5.

    Raises:
        ValueError: not a chord module, or its top-level part is in no layer.
    """
    parts = module.split(".")
    if parts[0] != "chord" or len(parts) < 2:
        raise ValueError(f"{module!r} is not a module inside the chord package")
    for i, names in enumerate(LAYERS):
        if parts[1] in names:
            return i
    raise ValueError(f"chord.{parts[1]} is in no layer of chord.layers.LAYERS; add it there")
