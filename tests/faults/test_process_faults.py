"""Processes: Ctrl-C and SIGTERM end a command with one line and exit 130 / 143, its workers included, leaving
no temporary files; workers exit when their parent is killed."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")

CHORD = [sys.executable, "-m", "chord.cli"]


def _children(pid: int) -> list[int]:
    try:
        text = Path(f"/proc/{pid}/task/{pid}/children").read_text()
    except OSError:
        return []
    return [int(p) for p in text.split()]


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state not in ("Z", "X")


def _guarded_workers(pid: int) -> list[int]:
    """The pool workers of ``pid`` that ignore SIGINT already (chord guards a worker as it starts)."""
    out = []
    for child in _children(pid):
        try:
            cmdline = Path(f"/proc/{child}/cmdline").read_bytes()
            ignored = int(next(line.split()[1] for line in Path(f"/proc/{child}/status").read_text().splitlines()
                               if line.startswith("SigIgn:")), 16)
        except (OSError, StopIteration):
            continue
        if b"spawn_main" in cmdline and ignored & (1 << (signal.SIGINT - 1)):
            out.append(child)
    return out


def _start(out: Path) -> subprocess.Popen:
    """A generation with two workers that runs long enough to be interrupted; returns once both workers are
    guarded and one has written a file (they are at work)."""
    cmd = [*CHORD, "data", "generate", "--out", str(out), "--preset", "fast", "--categories", "box",
           "--instances", "60", "--views", "1", "--res", "32", "--sdf-points", "200", "--workers", "2",
           "--no-progress"]
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    # As from a terminal: Ctrl-C at its default, whatever this test process inherited or was left with
    # (an ignored SIGINT is inherited across exec, and Python then installs no KeyboardInterrupt handler).
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env,
                            start_new_session=True, preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    deadline = time.time() + 240
    while len(_guarded_workers(proc.pid)) < 2 or not list((out / "instances").glob("*.npz")):
        assert proc.poll() is None, proc.communicate()
        assert time.time() < deadline, "the workers never started"
        time.sleep(0.05)
    return proc


@pytest.mark.parametrize("sig, status, name", [(signal.SIGINT, 130, "Ctrl-C"), (signal.SIGTERM, 143, "SIGTERM")],
                         ids=["SIGINT", "SIGTERM"])
def test_an_interrupt_is_one_line_and_leaves_no_temporaries(tmp_path, sig, status, name):
    out = tmp_path / "data"
    proc = _start(out)
    workers = _guarded_workers(proc.pid)
    if sig == signal.SIGINT:
        os.killpg(proc.pid, sig)  # Ctrl-C reaches the terminal's whole process group
    else:
        proc.send_signal(sig)  # `kill PID`: the main process alone
    try:
        _, err = proc.communicate(timeout=120)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        out, err = proc.communicate()
        pytest.fail(f"the interrupted run did not stop within 120 s (this process's SIGINT handler: "
                    f"{signal.getsignal(signal.SIGINT)}); its last output: {(out + err)[-1500:]}")
    assert proc.returncode == status, err
    assert "Traceback" not in err and "KeyboardInterrupt" not in err, err
    assert [line for line in err.splitlines() if line.startswith("chord:")] == [
        f"chord: interrupted ({name}); stopped, partial output removed"]
    deadline = time.time() + 10
    while any(_alive(w) for w in workers) and time.time() < deadline:
        time.sleep(0.1)
    assert not any(_alive(w) for w in workers)
    assert not [p for p in out.rglob(".*") if p.is_file()]  # no temporary file left behind


def test_workers_exit_when_their_parent_is_killed(tmp_path):
    out = tmp_path / "data"
    proc = _start(out)
    workers = _guarded_workers(proc.pid)
    assert len(workers) >= 2
    proc.kill()
    proc.wait(timeout=30)  # (not communicate: a live orphan would hold the pipes open)
    proc.stdout.close()
    proc.stderr.close()
    deadline = time.time() + 5
    while any(_alive(w) for w in workers) and time.time() < deadline:
        time.sleep(0.05)
    alive = [w for w in workers if _alive(w)]
    for w in alive:  # do not leave them running if the test fails
        os.kill(w, signal.SIGKILL)
    assert not alive, "orphaned workers went on running"


def test_a_workers_orphan_watcher_leaves_sigterm_to_the_main_thread():
    """Python runs signal handlers in the main thread only: a SIGTERM the kernel handed to the watcher thread
    would never run while the main thread waits on the pool's queue lock (a pool's terminate() then hangs),
    so the watcher blocks SIGTERM and SIGINT, and the main thread does not."""
    code = (
        "import threading, chord.io.process as p\n"
        "assert p._guard()\n"
        "[w] = [t for t in threading.enumerate() if t.name == 'chord-orphan-watch']\n"
        "import time; time.sleep(0.2)\n"
        "def blocked(tid):\n"
        "    line = [x for x in open(f'/proc/self/task/{tid}/status') if x.startswith('SigBlk:')][0]\n"
        "    return int(line.split()[1], 16)\n"
        "print(blocked(w.native_id), blocked(threading.main_thread().native_id))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60, check=True)
    watcher, main = (int(x) for x in out.stdout.split())
    for sig in (signal.SIGTERM, signal.SIGINT):
        bit = 1 << (int(sig) - 1)
        assert watcher & bit and not main & bit
