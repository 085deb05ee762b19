"""Sharded dataset generation: N runs (``--shard K/N``) that together write one run's dataset.

The unit of work is the object instance: an instance and all its grasps and views belong to
one shard. Instance ``j`` of the flattened (category, index) order
(:func:`chord.data.generate.instance_order`) belongs to shard ``(j mod N) + 1``: round robin,
so every shard gets about the same number of instances of every category. Every item is
seeded on its own (``chord.data.generate``), so a shard's files are the same bytes as the
same files of a single run.

A shard run writes only its instances' files, and its record ``shards/K-of-N.json``: the
shard, the config, its instance ids, its status (``"in progress"``, then ``"complete"``),
its files' SHA-256s (when complete) and its run time. It writes ``manifest.json`` (status
``"in progress"``, the same bytes for every shard of a config) only if the folder has none,
and never completes it itself. Two layouts:

* **one shared folder** (a shared filesystem): all N runs write into the same ``--out``. A
  shard deletes only its own instances' stale temporary files (the others' may be files
  being written). The run that completes its record and then finds all N records complete
  writes ``SHA256SUMS`` and the complete manifest, from the records' checksums. Should that
  run die first, ``chord data merge DIR`` (run when no shard is running) finalises the
  folder in place.
* **separate folders**: ``chord data merge --out DIR SHARD_DIR...`` hard-links (or copies)
  every shard's files into ``DIR`` and writes ``SHA256SUMS`` and the manifest there. The
  shard records are not copied: ``DIR`` holds exactly what a single run writes.

Either way the result is byte-identical to one ``chord data generate`` run of the same
config, all npz files and ``SHA256SUMS`` included; the manifest differs only in
``seconds_last_run`` (after sharding: the shards' run times added up). A merge checks that
every shard has the same config (naming the differing fields otherwise), that all are
complete, and that together they cover every instance exactly once (naming the missing
shards and instances otherwise). A shard run into a folder holding another dataset config
or shards of another N is refused. A killed shard resumes like a single run: rerun the same
command.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path

from chord.config import ConfigError, from_dict, require_same, to_dict
from chord.data import comic_format as fmt
from chord.data.generate import (
    GenerateConfig,
    all_files,
    begin_run,
    expected_files,
    finish_dataset,
    instance_order,
    make_items,
    refuse_other_dataset,
)
from chord.io.atomic import atomic_path
from chord.io.checksum import sha256_file

SHARD_FORMAT = "chord-comic-shard"
SHARDS_DIR = "shards"
_RECORD_RE = re.compile(r"^(?P<k>\d+)-of-(?P<n>\d+)\.json$")
_SHARD_RE = re.compile(r"^\s*(?P<k>\d+)\s*/\s*(?P<n>\d+)\s*$")


@dataclass(frozen=True)
class Shard:
    """Shard ``index`` (1-based, K) of ``count`` (N)."""

    index: int
    count: int

    def __post_init__(self):
        if not 1 <= self.index <= self.count:
            raise ValueError(f"--shard wants K/N with 1 <= K <= N, got {self.index}/{self.count}")

    def __str__(self) -> str:
        return f"{self.index}/{self.count}"

    @property
    def record_name(self) -> str:
        """The file name of the shard's record in ``shards/``: ``K-of-N.json``."""
        return f"{self.index}-of-{self.count}.json"


def parse_shard(text: str) -> Shard:
    """``"K/N"`` as a :class:`Shard`.

    Raises:
        ValueError: one line, ``--shard wants K/N with 1 <= K <= N, got '...'``.
    """
    m = _SHARD_RE.match(str(text))
    if m is None or not 1 <= int(m["k"]) <= int(m["n"]):
        raise ValueError(f"--shard wants K/N with 1 <= K <= N, got {text!r}")
    return Shard(int(m["k"]), int(m["n"]))


def shard_of(j: int, count: int) -> int:
    """The shard (1-based) of instance ``j`` of the flattened order, out of ``count``."""
    return j % count + 1


def shard_instances(config: GenerateConfig, shard: Shard) -> list[tuple[str, int]]:
    """The ``(category, index)`` pairs of ``shard``, in the flattened order."""
    return [item for j, item in enumerate(instance_order(config)) if shard_of(j, shard.count) == shard.index]


def shard_instance_ids(config: GenerateConfig, shard: Shard) -> list[str]:
    """The instance ids of ``shard``, in the flattened order."""
    return [fmt.instance_id(c, i) for c, i in shard_instances(config, shard)]


def record_path(root: Path, shard: Shard) -> Path:
    """``root/shards/K-of-N.json``."""
    return Path(root) / SHARDS_DIR / shard.record_name


# ----------------------------------------------------------------------------- records


@dataclass(frozen=True)
class Record:
    """A shard record as read from ``path`` (``data``: its JSON)."""

    path: Path
    shard: Shard
    data: dict

    @property
    def folder(self) -> Path:
        """The dataset folder the record is in."""
        return self.path.parent.parent


def read_records(root: Path) -> list[Record]:
    """The shard records in ``root/shards/``, by shard index.

    Raises:
        ValueError: a record is not valid JSON or not a chord shard record of this format version.
    """
    folder = Path(root) / SHARDS_DIR
    if not folder.is_dir():
        return []
    records = []
    for path in sorted(folder.iterdir()):
        m = _RECORD_RE.match(path.name)
        if m is None or not 1 <= int(m["k"]) <= int(m["n"]):
            continue
        try:
            data = json.loads(path.read_text())
        except json.JSONDecodeError as e:
            raise ValueError(f"{path}: not valid JSON ({e})") from None
        if data.get("format") != SHARD_FORMAT or data.get("version") != fmt.FORMAT_VERSION:
            raise ValueError(f"{path}: not a {SHARD_FORMAT} record of format version {fmt.FORMAT_VERSION}")
        records.append(Record(path, Shard(int(m["k"]), int(m["n"])), data))
    return sorted(records, key=lambda r: (r.shard.count, r.shard.index))


def refuse_other_split(root: Path, config: GenerateConfig, shard: Shard) -> None:
    """Refuse shard ``shard`` in ``root`` if it holds records of another N or another config.

    Raises:
        ValueError: one line naming the other split or the differing config fields.
    """
    for rec in read_records(root):
        if rec.shard.count != shard.count:
            raise ValueError(f"{root} holds shards of a {rec.shard.count}-way split ({rec.path.name}); this run asks "
                             f"for shard {shard}: use --shard K/{rec.shard.count} or another --out")
        require_same(rec.data["config"], config, f"shard {rec.shard} in {root}")


def write_record(root: Path, config: GenerateConfig, shard: Shard, status: str = "in progress",
                 files: dict[str, str] | None = None, seconds: float = 0.0) -> dict:
    """Write (atomically) the record of ``shard`` in ``root``; returns it."""
    ids = shard_instance_ids(config, shard)
    record = {
        "format": SHARD_FORMAT,
        "version": fmt.FORMAT_VERSION,
        "shard": str(shard),
        "config": to_dict(config),
        "instances": ids,
        "status": status,
        "counts": {k: len(v) for k, v in expected_files(config, set(ids)).items()},
        "files": files or {},
        "seconds_last_run": round(seconds, 1),
    }
    fmt.write_json(record_path(root, shard), record)
    return record


def generate_shard(root: str | Path, config: GenerateConfig, shard: Shard, workers: int = 1, progress: bool = True,
                   log: Callable = print) -> dict:
    """Generate (or resume) shard ``shard`` of the dataset of ``config`` in ``root``: its
    instances with all their grasps and views, then its record (:func:`complete_shard`,
    which finalises ``root`` when every shard is complete); returns the record.

    Raises:
        ValueError: ``root`` holds another dataset config, or shards of another N.
    """
    root = Path(root)
    refuse_other_dataset(root, config)
    refuse_other_split(root, config, shard)
    items = shard_instances(config, shard)
    begin_run(root, config, log, {fmt.instance_id(c, i) for c, i in items}, label=f"shard {shard}: ")
    write_record(root, config, shard)
    start = time.time()
    make_items(root, config, items, workers, progress)
    return complete_shard(root, config, shard, time.time() - start, log)


def complete_shard(root: Path, config: GenerateConfig, shard: Shard, seconds: float, log: Callable = print) -> dict:
    """End a shard run: hash its files, mark its record complete, and finalise ``root`` if
    every shard of the split now is; returns the record."""
    own = set(shard_instance_ids(config, shard))
    digests = {p: sha256_file(root / p) for p in all_files(expected_files(config, own))}
    record = write_record(root, config, shard, "complete", digests, seconds)
    records = [r for r in read_records(root) if r.data.get("status") == "complete"]
    done = {r.shard.index for r in records}
    if done == set(range(1, shard.count + 1)):
        _finalise(root, check_records(records), records)
        log(f"chord data generate: shard {shard} complete; all {shard.count} shards are: wrote {root}/manifest.json "
            f"and SHA256SUMS")
    else:
        log(f"chord data generate: shard {shard} complete ({len(done)} of {shard.count} shards complete in {root}: "
            f"in a shared folder the last shard to finish completes the dataset; join separate shard folders with "
            f"`chord data merge --out DIR FOLDER...`)")
    return record


def _finalise(root: Path, config: GenerateConfig, records: Iterable[Record]) -> dict:
    records = list(records)
    digests = {p: d for r in records for p, d in r.data["files"].items()}
    return finish_dataset(root, config, digests, sum(r.data.get("seconds_last_run", 0.0) for r in records))


# ----------------------------------------------------------------------------- merging


def check_records(records: list[Record]) -> GenerateConfig:
    """The config of a complete set of shard records; checks they are one split of one config,
    all complete, covering every instance exactly once.

    Raises:
        ValueError: one line: another N, a differing config (naming the fields), an
            incomplete, repeated or missing shard (naming its instances).
    """
    if not records:
        raise ValueError("no shard records to merge")
    first = records[0]
    counts = sorted({r.shard.count for r in records})
    if len(counts) > 1:
        raise ValueError("the shards are of different splits: " + ", ".join(f"{r.shard} ({r.folder})" for r in records))
    config = from_dict(GenerateConfig, first.data["config"])
    for rec in records[1:]:
        try:
            require_same(first.data["config"], from_dict(GenerateConfig, rec.data["config"]),
                         f"shard {rec.shard} in {rec.folder}, unlike shard {first.shard} in {first.folder},")
        except ConfigError as e:
            raise ValueError(str(e)) from None
    _check_coverage(records, config)
    return config


def _check_coverage(records: list[Record], config: GenerateConfig) -> None:
    count = records[0].shard.count
    seen: dict[int, Record] = {}
    for rec in records:
        k = rec.shard.index
        if k in seen:
            raise ValueError(f"shard {rec.shard} is in both {seen[k].folder} and {rec.folder}: pass each shard once")
        seen[k] = rec
        if rec.data.get("status") != "complete":
            raise ValueError(f"shard {rec.shard} in {rec.folder} is not complete (status {rec.data.get('status')!r}): "
                             f"resume it (the same chord data generate ... --shard {rec.shard} command)")
        ids = shard_instance_ids(config, rec.shard)
        if rec.data.get("instances") != ids or set(rec.data.get("files", {})) != set(
                all_files(expected_files(config, set(ids)))):
            raise ValueError(f"{rec.path}: its instances or files are not those of shard {rec.shard} of its config")
    missing = [Shard(k, count) for k in range(1, count + 1) if k not in seen]
    if missing:
        ids = [i for s in missing for i in shard_instance_ids(config, s)]
        shown = ", ".join(ids[:8]) + (f", ... ({len(ids)} in all)" if len(ids) > 8 else "")
        raise ValueError(f"missing shard{'s' if len(missing) > 1 else ''} {', '.join(map(str, missing))} "
                         f"(instances {shown or 'none'}): generate {'them' if len(missing) > 1 else 'it'} with "
                         f"chord data generate ... --shard K/{count} and merge again")


def _verify_source(src: Path, digest: str, shard: Shard) -> None:
    """Refuse a shard's file whose bytes are not those its record names."""
    if not src.is_file():
        raise ValueError(f"{src}: missing, though shard {shard}'s record lists it: resume that shard")
    if sha256_file(src) != digest:
        raise ValueError(f"{src}: its SHA-256 differs from shard {shard}'s record (changed or corrupt): delete it "
                         f"and resume that shard")


def _place(src: Path, dest: Path, digest: str, link: bool, verify: bool, shard: Shard) -> str:
    """Put ``src`` at ``dest`` (atomically); returns ``"kept"``, ``"linked"`` or ``"copied"``."""
    if verify:
        _verify_source(src, digest, shard)
    if dest.exists() and (os.path.samefile(src, dest) or sha256_file(dest) == digest):
        return "kept"
    with atomic_path(dest) as tmp:
        if link:
            try:
                os.unlink(tmp)
                os.link(src, tmp)
                return "linked"
            except OSError:  # another filesystem, or no hard links there
                pass
        shutil.copyfile(src, tmp)
    return "copied"


def merge(out: str | Path, sources: Iterable[str | Path] = (), link: bool = True, verify: bool = True,
          log: Callable = print) -> dict:
    """Join shard folders into ``out``, or (no ``sources``, or only ``out``) finalise the shared
    folder ``out`` in place; returns the complete manifest.

    Checks the shards (:func:`check_records`), puts every file in ``out`` (hard-linked when
    ``link`` and the filesystem allows, else copied; files already there with the right
    checksum are kept), verifies each against its record's SHA-256 when ``verify``, and
    writes ``SHA256SUMS`` and the manifest. Run it when no shard is writing into ``out``: it
    deletes every stale temporary file there.

    Raises:
        ValueError: a folder without shard records, shards that do not make one dataset
            (see :func:`check_records`), a file differing from its record, or an ``out``
            holding another dataset config.
    """
    out = Path(out)
    folders = list(dict.fromkeys(Path(s).resolve() for s in sources)) or [out.resolve()]
    records = []
    for folder in folders:
        found = read_records(folder)
        if not found:
            raise ValueError(f"{folder} holds no shard records ({SHARDS_DIR}/K-of-N.json): is it an --out of "
                             f"chord data generate --shard?")
        records += found
    config = check_records(records)
    if verify:  # every source first: a bad file refuses the merge before anything is placed
        for rec in records:
            for rel, digest in rec.data["files"].items():
                _verify_source(rec.folder / rel, digest, rec.shard)
    out.mkdir(parents=True, exist_ok=True)
    refuse_other_dataset(out, config)
    fmt.remove_stale_temporaries(out)
    tally = {"kept": 0, "linked": 0, "copied": 0}
    placed: list[Path] = []
    try:
        for rec in records:
            for rel, digest in rec.data["files"].items():
                how = _place(rec.folder / rel, out / rel, digest, link, False, rec.shard)
                tally[how] += 1
                if how != "kept":
                    placed.append(out / rel)
        manifest = _finalise(out, config, records)
    except BaseException:  # a failure or an interrupt: no partial output of this merge stays behind
        for path in placed:
            path.unlink(missing_ok=True)
        raise
    log(f"chord data merge: {len(records)} shards, {sum(tally.values())} files ({tally['linked']} hard-linked, "
        f"{tally['copied']} copied, {tally['kept']} already in place) -> {out}: complete; "
        f"`chord data check {out}` validates it")
    return manifest
