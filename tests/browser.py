"""Headless Debian chromium for tests of local pages: console messages and screenshots.

WebGL (plotly's 3D views) needs SwiftShader in headless mode (chromium's software GL; software WebGL is otherwise refused).
"""

from __future__ import annotations

import re
import subprocess
from pathlib import Path

import numpy as np
from PIL import Image

FLAGS = ["--headless", "--no-sandbox", "--use-gl=swiftshader", "--enable-unsafe-swiftshader", "--hide-scrollbars",
         "--virtual-time-budget=15000", "--enable-logging=stderr", "--v=0"]
_CONSOLE = re.compile(r":CONSOLE(?:\(\d+\))?:?\d*\] (.*)$")
NOTICES = ("GL Driver Message (OpenGL, Performance", "Canvas2D: Multiple readback operations")
"""The software renderer's performance notices: logged on every WebGL page, not errors."""


def _run(args: list[str], timeout: float = 120) -> subprocess.CompletedProcess:
    return subprocess.run(["chromium", *FLAGS, *args], capture_output=True, text=True, timeout=timeout, check=False)


def load_page(page: Path | str, png: Path, size: tuple[int, int] = (1200, 800)) -> tuple[np.ndarray, list[str]]:
    """Load a page (a file, or an ``http://`` URL) once: its screenshot at ``size`` (width, height) as (H,W,3)
    uint8 (also written to ``png``) and every console message or uncaught error it logged, but :data:`NOTICES`."""
    url = page if str(page).startswith(("http://", "https://")) else Path(page).resolve().as_uri()
    proc = _run([f"--screenshot={png}", f"--window-size={size[0]},{size[1]}", str(url)])
    if not Path(png).is_file():
        raise RuntimeError(f"chromium wrote no screenshot: {proc.stderr[-500:]}")
    found = [m.group(1) for line in proc.stderr.splitlines() if (m := _CONSOLE.search(line))]
    return np.asarray(Image.open(png).convert("RGB")), [m for m in found if not any(n in m for n in NOTICES)]
