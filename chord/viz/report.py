"""``report.html``: a page of local files showing reconstructions, with rotatable 3D views.

Per example: the input image, the overlay, its metrics, and a 3D view (plotly ``Mesh3d``) of the
reconstructed object, the hand and the ground truth. The page needs no network when it is
viewed: the images are files beside it, and plotly's JavaScript (MIT licence) is written from
the installed ``plotly`` package into ``plotly.min.js`` beside the page.
"""

from __future__ import annotations

import html
import json
from pathlib import Path

import numpy as np
import trimesh

from chord.io.atomic import atomic_path
from chord.viz.recon import HAND_RGB, OBJECT_RGB, TARGET_RGB

PLOTLY_JS = "plotly.min.js"
REPORT = "report.html"
METRIC_LABELS = {"cd_mm2": "CD (mm²)", "f5": "F@5mm", "f10": "F@10mm", "pd_cm": "PD (cm)", "pv_cm3": "PV (cm³)"}


def _rgb(colour: tuple[float, float, float]) -> str:
    return "rgb({},{},{})".format(*(int(round(255 * c)) for c in colour))


def mesh_trace(mesh: trimesh.Trimesh, name: str, colour: tuple[float, float, float], opacity: float = 1.0) -> dict:
    """A plotly ``mesh3d`` trace of a camera-frame mesh, in millimetres, with y and z flipped (so +y is up and
    the camera looks into the screen, as in the image)."""
    v = np.asarray(mesh.vertices, np.float64) * 1000.0 * np.array([1.0, -1.0, -1.0])
    f = np.asarray(mesh.faces, np.int64)
    return {"type": "mesh3d", "name": name, "showlegend": True, "color": _rgb(colour), "opacity": opacity,
            "x": np.round(v[:, 0], 2).tolist(), "y": np.round(v[:, 1], 2).tolist(), "z": np.round(v[:, 2], 2).tolist(),
            "i": f[:, 0].tolist(), "j": f[:, 1].tolist(), "k": f[:, 2].tolist(), "flatshading": False,
            "lighting": {"ambient": 0.45, "diffuse": 0.8, "specular": 0.1}, "hoverinfo": "name"}


def scene_traces(mesh: trimesh.Trimesh | None, hand: trimesh.Trimesh, target: trimesh.Trimesh | None) -> list[dict]:
    """The traces of one example: reconstruction (if any), hand, ground truth (if any, translucent)."""
    traces = [mesh_trace(mesh, "reconstruction", OBJECT_RGB)] if mesh is not None else []
    traces.append(mesh_trace(hand, "hand", HAND_RGB))
    if target is not None:
        traces.append(mesh_trace(target, "ground truth", TARGET_RGB, opacity=0.35))
    return traces


_PAGE = """<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>{title}</title>
<script src="{js}"></script>
<style>
body {{ font-family: sans-serif; margin: 1.5em; color: #222; }}
.example {{ display: flex; gap: 1em; align-items: flex-start; border-top: 1px solid #ccc; padding: 1em 0; }}
.example img {{ width: 256px; height: 256px; flex: none; object-fit: contain; image-rendering: auto; }}
.view {{ width: 420px; height: 360px; flex: none; }}
table {{ border-collapse: collapse; }} td, th {{ padding: 2px 8px; text-align: right; }}
th {{ text-align: left; }}
</style></head><body>
<h1>{title}</h1>
<p>{intro}</p>
{body}
<script>
const scenes = {scenes};
for (const [id, traces] of Object.entries(scenes)) {{
  Plotly.newPlot(id, traces, {{margin: {{l: 0, r: 0, t: 0, b: 0}}, legend: {{x: 0, y: 1}},
    scene: {{aspectmode: "data", xaxis: {{title: "x (mm)"}}, yaxis: {{title: "-y (mm)"}}, zaxis: {{title: "-z (mm)"}},
             camera: {{eye: {{x: 0.3, y: 0.4, z: 2.0}}, up: {{x: 0, y: 1, z: 0}}}}}}}}, {{responsive: true}});
}}
</script>
</body></html>
"""


def _metrics_table(metrics: dict | None, reference: dict | None) -> str:
    if metrics is None:  # nothing to score against (a photo)
        return ""
    head = "<tr><th></th><th>CHORD</th>" + ("<th>prior at pose</th>" if reference else "") + "</tr>"
    rows = []
    for key, label in METRIC_LABELS.items():
        if key not in metrics:
            continue
        ref = f"<td>{reference[key]:.2f}</td>" if reference and key in reference else ""
        rows.append(f"<tr><th>{label}</th><td>{metrics[key]:.2f}</td>{ref}</tr>")
    return f"<table>{head}{''.join(rows)}</table>" if rows else "<p>no surface found</p>"


def write_report(out: str | Path, examples: list[dict], title: str = "chord reconstructions", intro: str = "") -> Path:
    """Write ``out/report.html`` (:data:`REPORT`; and ``out/plotly.min.js``), atomically.

    Each example: ``name``, ``image`` and ``overlay`` (paths of PNGs: relative to ``out``, or
    absolute paths inside it), ``metrics`` (dict of :data:`METRIC_LABELS` keys; empty: no surface was found;
    None: no ground truth to score against, no table),
    ``reference`` (the prior-at-pose metrics, or None), ``mesh`` (the reconstruction, or None),
    ``hand``, ``target`` (trimesh, camera frame, metres; optional, may be None), ``note`` (str, optional).
    Returns the page's path.
    """
    from plotly.offline import get_plotlyjs

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    with atomic_path(out / PLOTLY_JS) as tmp:
        tmp.write_text(get_plotlyjs(), encoding="utf-8")
    rel = lambda p: Path(p).relative_to(out.resolve()).as_posix() if Path(p).is_absolute() else Path(p).as_posix()  # noqa: E731
    blocks, scenes = [], {}
    for k, ex in enumerate(examples):
        view = f"view{k}"
        scenes[view] = scene_traces(ex.get("mesh"), ex["hand"], ex.get("target"))
        name = html.escape(ex["name"])
        note = f"<p>{html.escape(ex['note'])}</p>" if ex.get("note") else ""
        blocks.append(
            f'<div class="example"><div><h3>{name}</h3>{note}{_metrics_table(ex.get("metrics", {}), ex.get("reference"))}'
            f'</div><img src="{html.escape(rel(ex["image"]))}" alt="input {name}">'
            f'<img src="{html.escape(rel(ex["overlay"]))}" alt="overlay {name}">'
            f'<div class="view" id="{view}"></div></div>')
    page = _PAGE.format(title=html.escape(title), intro=html.escape(intro), js=PLOTLY_JS, body="\n".join(blocks),
                        scenes=json.dumps(scenes, separators=(",", ":")))
    with atomic_path(out / REPORT) as tmp:
        tmp.write_text(page, encoding="utf-8")
    return out / REPORT
