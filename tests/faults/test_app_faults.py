"""The app: SIGTERM stops it and removes its temporary folders (users' uploads and meshes)."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time

import pytest


def test_sigterm_stops_the_app_and_removes_its_temporary_folders(tmp_path):
    pytest.importorskip("gradio")
    from chord.recon.landmarks import default_bundle

    if not default_bundle().is_file():
        pytest.skip("chord app needs the hand landmarker: chord setup landmarker")
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    env = {**os.environ, "TMPDIR": str(tmp_path), "GRADIO_ANALYTICS_ENABLED": "False", "PYTHONUNBUFFERED": "1"}
    env.pop("GRADIO_TEMP_DIR", None)
    proc = subprocess.Popen([sys.executable, "-m", "chord.cli", "app", "--port", str(port)], stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True, env=env)
    try:
        deadline = time.time() + 180
        line = ""
        while "serving on" not in line:
            line = proc.stdout.readline()
            assert line or proc.poll() is None, "chord app exited before serving"
            assert time.time() < deadline, "chord app did not start within 180 s"
        ours = sorted(p.name for p in tmp_path.glob("chord-app-*"))
        assert len(ours) == 2  # its request folders and gradio's copies
        proc.send_signal(signal.SIGTERM)
        output = proc.communicate(timeout=60)[0]
    finally:
        if proc.poll() is None:
            proc.kill()
    # 0 when gradio's loop took the stop, 143 when it came before that loop began (chord's one line)
    assert proc.returncode in (0, 143) and "Traceback" not in output, output
    assert not list(tmp_path.glob("chord-app-*"))
