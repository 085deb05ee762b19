"""A folder of the user's own meshes, per category, for ``chord data generate --objects DIR``.

Layout::

    DIR/<category>/*.obj|*.ply|*.stl      one mesh per file, its category from the folder
    DIR/objects.json                      optional: {"objects": [{"file": "mug/a.obj",
                                          "category": "mug", "up": "+z", "front": "+x",
                                          "units": "mm"}, ...]}

``objects.json`` entries give a listed file its axes and units (any of ``up``, ``front``,
``units``; see :func:`chord.objects.canonical.import_mesh`) and may add files outside the
category folders (then ``category`` is required). Files are taken in category order, then by
path. :func:`load_library` imports every mesh; one that cannot be made usable (unreadable, no
volume, its axes not given where the category needs them...) is skipped with its reason.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

from chord.io.checksum import sha256_file
from chord.objects.canonical import SUPPORTED_EXTENSIONS, ImportedMesh, import_mesh
from chord.objects.categories import category_names, get_category

MANIFEST = "objects.json"
_ENTRY_KEYS = {"file", "category", "up", "front", "units"}


@dataclass(frozen=True)
class MeshSource:
    """One mesh file of a library: ``file`` relative to the library folder (POSIX), its category,
    and the import options (None: estimated / ``"auto"``)."""

    file: str
    category: str
    up: str | None = None
    front: str | None = None
    units: str = "auto"


@dataclass
class LibraryObject:
    """A mesh of the library, imported: its source, sha256, the import and the anchor notes."""

    source: MeshSource
    sha256: str
    imported: ImportedMesh
    anchor_notes: list[str] = field(default_factory=list)

    def record(self) -> dict:
        """The JSON record a dataset manifest keeps of it."""
        return {"file": self.source.file, "category": self.source.category, "up": self.source.up,
                "front": self.source.front, "units": self.imported.units, "sha256": self.sha256,
                "watertight": self.imported.watertight, "report": self.imported.report,
                "anchor_notes": self.anchor_notes}


def scan_library(root: str | Path) -> list[MeshSource]:
    """The mesh files of a library folder with their import options (see the module docstring).

    Raises:
        ValueError: a missing folder, a sub-folder that is not a category, a malformed
            ``objects.json`` (named with the offending entry), or an empty library.
    """
    root = Path(root)
    if not root.is_dir():
        raise ValueError(f"objects folder not found: {root}")
    sources: dict[str, MeshSource] = {}
    for sub in sorted(p for p in root.iterdir() if p.is_dir()):
        try:
            cat = get_category(sub.name).name
        except ValueError:
            raise ValueError(f"{sub}: not a category folder; name folders by category: {', '.join(category_names())}"
                             ) from None
        for f in sorted(sub.iterdir()):
            if f.is_file() and f.suffix.lower() in SUPPORTED_EXTENSIONS:
                rel = f.relative_to(root).as_posix()
                sources[rel] = MeshSource(rel, cat)
    manifest = root / MANIFEST
    if manifest.is_file():
        try:
            entries = json.loads(manifest.read_text())["objects"]
            assert isinstance(entries, list)
        except (ValueError, KeyError, TypeError, AssertionError):
            raise ValueError(f"{manifest}: expected {{\"objects\": [{{\"file\": ..., ...}}, ...]}}") from None
        for e in entries:
            if not isinstance(e, dict) or "file" not in e or set(e) - _ENTRY_KEYS:
                raise ValueError(f"{manifest}: bad entry {e!r}; keys: {', '.join(sorted(_ENTRY_KEYS))} ('file' needed)")
            rel = Path(e["file"]).as_posix()
            known = sources.get(rel)
            if known is None and "category" not in e:
                raise ValueError(f"{manifest}: {rel} is not in a category folder: give its \"category\"")
            cat = get_category(e.get("category", known.category if known else "")).name
            sources[rel] = MeshSource(rel, cat, e.get("up"), e.get("front"), e.get("units", "auto"))
    order = {c: i for i, c in enumerate(category_names())}
    out = sorted(sources.values(), key=lambda s: (order[s.category], s.file))
    if not out:
        raise ValueError(f"{root} holds no meshes ({', '.join(SUPPORTED_EXTENSIONS)} files in category folders)")
    return out


def load_library(root: str | Path, categories=None) -> tuple[list[LibraryObject], list[dict]]:
    """Import every mesh of the library (of ``categories`` only, if given).

    Returns:
        (usable objects in :func:`scan_library` order, skipped ``{"file", "category", "reason"}``).
    """
    from chord.objects.anchors import estimate_anchors

    root = Path(root)
    wanted = None if categories is None else {get_category(c).name for c in categories}
    usable, skipped = [], []
    for src in scan_library(root):
        if wanted is not None and src.category not in wanted:
            continue
        path = root / src.file
        try:
            imported = import_mesh(path, src.category, up=src.up, front=src.front, units=src.units)
            if not imported.watertight:
                raise ValueError("still open after repair and remeshing")
        except (OSError, ValueError) as e:
            skipped.append({"file": src.file, "category": src.category, "reason": str(e)})
            continue
        notes = estimate_anchors(imported.mesh, src.category).notes
        usable.append(LibraryObject(src, sha256_file(path), imported, notes))
    return usable, skipped
