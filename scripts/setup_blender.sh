#!/usr/bin/env bash
# Create the separate Python environment for chord's optional Blender Cycles renderer
# (chord.render.blender). bpy needs numpy < 2 and Python 3.11, chord uses numpy 2, so bpy
# lives in its own venv and chord runs it as a subprocess.
#
# Usage: scripts/setup_blender.sh [VENV_DIR]      (default: .venv-blender)
# Environment: PYTHON (a Python 3.11 interpreter, default: python3.11, else python3),
#              BPY_VERSION (default 5.0.1).
# Prints the CHORD_BLENDER_PYTHON=... line to export.
set -euo pipefail

VENV="${1:-.venv-blender}"
BPY_VERSION="${BPY_VERSION:-5.0.1}"
if [[ -z "${PYTHON:-}" ]]; then
    if command -v python3.11 >/dev/null 2>&1; then PYTHON=python3.11; else PYTHON=python3; fi
fi

version="$("$PYTHON" -c 'import sys; print("%d.%d" % sys.version_info[:2])' 2>/dev/null || echo "unusable")"
if [[ "$version" != "3.11" ]]; then
    echo "error: bpy $BPY_VERSION needs Python 3.11, but $PYTHON is Python $version (set PYTHON=/path/to/python3.11)" >&2
    exit 1
fi

"$PYTHON" -m venv "$VENV"
"$VENV/bin/python" -m pip install "bpy==$BPY_VERSION" "numpy<2"
"$VENV/bin/python" -c 'import bpy, numpy; print("bpy", bpy.app.version_string, "numpy", numpy.__version__)'

# keep the venv's bin/python path as is (it is a symlink; resolving it would lose the venv)
py="$(cd "$VENV" && pwd)/bin/python"
echo
echo "Blender Python ready. Use it with:"
echo "export CHORD_BLENDER_PYTHON=$py"
