"""Repository hygiene: no third-party packages, archives or large files are tracked."""

from __future__ import annotations

import re
import shutil
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
MAX_BYTES = 5 * 1024 * 1024
# tracked files allowed above MAX_BYTES (shipped model weights, each listed by path)
LARGE_FILE_ALLOW_LIST: frozenset[str] = frozenset({
    "chord/weights/chord-gs.pt",  # shipped G_S (8.9 MB, float16); all shipped weights: the 25 MB budget test
})
ARCHIVE_SUFFIXES = (".whl", ".tar.gz", ".tgz", ".zip", ".egg", ".tar", ".7z", ".rar", ".conda")


def tracked_files() -> list[str]:
    if shutil.which("git") is None or not (ROOT / ".git").exists():
        pytest.skip("not a git checkout")
    out = subprocess.run(["git", "ls-files", "-z"], cwd=ROOT, check=True, capture_output=True).stdout
    return [p for p in out.decode().split("\0") if p]


def offending_files(paths: list[str], root: Path = ROOT) -> list[str]:
    """Tracked archives/wheels, and tracked files over MAX_BYTES not on the allow-list."""
    bad = []
    for p in paths:
        if p.lower().endswith(ARCHIVE_SUFFIXES):
            bad.append(f"{p} (archive or wheel)")
        elif p not in LARGE_FILE_ALLOW_LIST and (root / p).is_file() and (root / p).stat().st_size > MAX_BYTES:
            bad.append(f"{p} ({(root / p).stat().st_size / 2**20:.1f} MiB > 5 MiB)")
    return bad


def test_no_archives_or_large_files_tracked():
    assert offending_files(tracked_files()) == []


def test_the_check_catches_wheels_and_large_files(tmp_path):
    (tmp_path / "numpy-2.0-cp311.whl").write_bytes(b"x")
    (tmp_path / "big.bin").write_bytes(b"\0" * (MAX_BYTES + 1))
    (tmp_path / "small.py").write_text("x = 1\n")
    bad = offending_files(["numpy-2.0-cp311.whl", "big.bin", "small.py", "data.tar.gz"], tmp_path)
    assert [b.split(" ")[0] for b in bad] == ["numpy-2.0-cp311.whl", "big.bin", "data.tar.gz"]


def test_gitignore_covers_environments_builds_and_generated_data():
    from fnmatch import fnmatch

    patterns = [ln.strip().rstrip("/") for ln in (ROOT / ".gitignore").read_text().splitlines()
                if ln.strip() and not ln.startswith("#")]
    for name in (".venv", "build", "dist", "x.whl", "__pycache__", ".pytest_cache", "comic_demo"):
        assert any(fnmatch(name, p.lstrip("/")) for p in patterns), name


TEXT_SUFFIXES = (".py", ".md", ".sh", ".toml", ".yaml", ".txt", ".cfg", "")
_UP_PATH = re.compile(r"(?:\.\./)+[\w.-]+")


def references_outside(paths: list[str], root: Path = ROOT) -> list[str]:
    """``path:line`` of every tracked text file line with a relative path (``../...``) that, taken from
    the file's folder, leaves the repository: a clone has nothing there, so nothing may point to it."""
    top = root.resolve()
    hits = []
    for p in paths:
        f = root / p
        if not f.is_file() or f.suffix not in TEXT_SUFFIXES:
            continue
        try:
            lines = f.read_text().splitlines()
        except UnicodeDecodeError:
            continue
        for i, line in enumerate(lines):
            targets = ((f.parent / m.group(0)).resolve() for m in _UP_PATH.finditer(line))
            if any(t != top and top not in t.parents for t in targets):
                hits.append(f"{p}:{i + 1}")
    return hits


def test_nothing_points_outside_the_repository(tmp_path):
    assert references_outside(tracked_files()) == []
    (tmp_path / "docs").mkdir()
    two_up = "/".join(["..", "..", "notes", "spec.md"])  # spelt in parts: this file must not hold such a path itself
    (tmp_path / "docs" / "a.md").write_text(f"see ../README.md\nsee {two_up}\n")
    assert references_outside(["docs/a.md"], tmp_path) == ["docs/a.md:2"]  # the first stays inside
