"""Atomic file writes: write to a temporary file beside the target, then rename."""

from __future__ import annotations

import contextlib
import os
import shutil
import tempfile
from collections.abc import Iterator
from pathlib import Path

IN_FLIGHT: set[str] = set()
"""The temporary files and folders of this process's :func:`atomic_path` and :func:`atomic_dir` calls now
in progress (what :func:`remove_in_flight` deletes when a worker is ended abruptly)."""


def remove_in_flight() -> None:
    """Delete every temporary of :data:`IN_FLIGHT` (a process about to end without unwinding its stack)."""
    for tmp in list(IN_FLIGHT):
        if os.path.isdir(tmp):
            shutil.rmtree(tmp, ignore_errors=True)
        elif os.path.exists(tmp):
            os.remove(tmp)
        IN_FLIGHT.discard(tmp)


@contextlib.contextmanager
def atomic_path(path: str | Path) -> Iterator[Path]:
    """Yield a temporary path in the target's folder; on success rename it onto ``path``.

    On an exception the temporary file is removed and an existing ``path`` is untouched.
    The result gets the usual permissions (0666 minus the umask), not mkstemp's 0600.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=path.suffix)
    os.close(fd)
    IN_FLIGHT.add(tmp)
    try:
        yield Path(tmp)
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.remove(tmp)
        IN_FLIGHT.discard(tmp)


OUTPUT_MARKER = ".chord-output"
"""The file :func:`atomic_dir` leaves in every folder it fills: what made it. A folder holding it may be
replaced by the next run of a command; any other non-empty folder never is."""


def check_replaceable(path: str | Path) -> None:
    """Refuse to let :func:`atomic_dir` replace ``path``: it exists and is not a folder, or it is a non-empty
    folder that no :func:`atomic_dir` wrote (a folder of the user's own files is never removed).

    Raises:
        ValueError: one line naming the folder.
    """
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise ValueError(f"{path}: exists and is not a folder")
    if path.is_dir() and any(path.iterdir()) and not (path / OUTPUT_MARKER).is_file():
        raise ValueError(f"{path}: a folder of other files (not an earlier chord output): choose a new or empty --out")


@contextlib.contextmanager
def atomic_dir(path: str | Path, what: str = "chord") -> Iterator[Path]:
    """Yield a new, empty temporary folder beside ``path`` to write a whole result into; on success it
    becomes ``path`` (an earlier output there is removed once the new one is in place), on an exception
    or an interrupt it is removed and ``path`` is left as it was. So a folder never mixes two runs, and a
    failed run leaves nothing.

    ``what`` (the command) is recorded in the folder's :data:`OUTPUT_MARKER`.

    Raises:
        ValueError: ``path`` cannot be replaced (:func:`check_replaceable`), checked before anything is written.
    """
    path = Path(path)
    check_replaceable(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(dir=path.parent, prefix=f".{path.name}.", suffix=".partial"))
    IN_FLIGHT.add(str(tmp))
    try:
        yield tmp
        (tmp / OUTPUT_MARKER).write_text(f"{what}\n")
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o777 & ~umask)
        if path.exists():
            old = Path(tempfile.mkdtemp(dir=path.parent, prefix=f".{path.name}.", suffix=".old"))
            os.replace(path, old / "out")
            os.replace(tmp, path)
            shutil.rmtree(old, ignore_errors=True)
        else:
            os.replace(tmp, path)
    finally:
        if tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)
        IN_FLIGHT.discard(str(tmp))
