"""Which code made a result: chord's version, and the git commit it ran from with a dirty flag.

Recorded in every dataset manifest (``code``), bench record (``code``), training run folder
(``RUN/code.json``) and shipped-weights manifest entry (``code``), so that results made by different
code can be told apart.
"""

from __future__ import annotations

import subprocess
from functools import lru_cache
from pathlib import Path

import chord

REPOSITORY = Path(chord.__file__).resolve().parents[1]


@lru_cache(maxsize=1)
def code_version() -> dict:
    """``{"chord": version, "commit": 40-hex or None, "dirty": bool or None}``.

    ``commit`` and ``dirty`` come from git when chord runs from a checkout (None from an installed
    copy, or where git is missing); ``dirty`` means tracked files differ from the commit.
    Computed once per process.
    """

    def git(*args: str) -> str | None:
        try:
            done = subprocess.run(["git", "-C", str(REPOSITORY), *args], capture_output=True, text=True, timeout=10)
        except (OSError, subprocess.SubprocessError):
            return None
        return done.stdout if done.returncode == 0 else None

    commit = git("rev-parse", "--verify", "HEAD")
    if commit is None or not (REPOSITORY / "chord" / "__init__.py").is_file():
        return {"chord": chord.__version__, "commit": None, "dirty": None}
    status = git("status", "--porcelain", "--untracked-files=no")
    return {"chord": chord.__version__, "commit": commit.strip(), "dirty": None if status is None else bool(status.strip())}
