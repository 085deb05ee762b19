"""Worker processes that stop with their parent.

A ``multiprocessing`` worker of chord (the dataset generator's pool) calls :func:`guard_worker`
before its first task. From then on:

- it ignores SIGINT: Ctrl-C reaches every process of the terminal's group, and the parent alone
  handles it (it ends the pool, whose workers then stop without printing tracebacks of their own);
- SIGTERM (how a pool ends its workers) deletes the worker's temporaries in progress
  (:data:`chord.io.atomic.IN_FLIGHT`) and exits at once;
- it exits as soon as its parent dies, even by SIGKILL (Linux ``PR_SET_PDEATHSIG``, and on every
  system a watcher thread that polls the parent's pid), so an orphan never goes on writing files.

Everything a worker writes goes through :func:`chord.io.atomic.atomic_path`, so a worker stopped
mid-write leaves a temporary file, never a partial one.
"""

from __future__ import annotations

import ctypes
import multiprocessing as mp
import os
import signal
import threading
import time

POLL_SECONDS = 0.2
"""How often the watcher thread checks that the parent is alive."""
_PR_SET_PDEATHSIG = 1
_guarded = False


def guard_spawning_worker() -> bool:
    """In a spawned worker that is still starting (re-importing the parent's main module), guard it already
    (:func:`guard_worker`): a Ctrl-C or the parent's death while it starts must not leave a traceback or an
    orphan. Does nothing elsewhere; ``chord.cli`` calls it when it is imported."""
    if getattr(mp.current_process(), "_inheriting", False):
        return _guard()
    return False


def _exit_when_orphaned(parent: int) -> None:
    # The kernel hands a process-wide signal to any thread that does not block it, but Python runs its
    # handlers in the main thread only, and only once that thread runs Python code again: a SIGTERM that
    # lands here while the main thread waits on the pool's task-queue lock would never be handled, and
    # the pool's terminate() would wait for this worker forever. So this thread blocks them.
    signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGTERM, signal.SIGINT})
    while True:
        if os.getppid() != parent:
            os._exit(1)
        time.sleep(POLL_SECONDS)


def _exit_on_sigterm(signum, frame) -> None:
    """The pool ends its workers with SIGTERM: delete this worker's temporaries in progress and exit at once
    (no stack unwinding, no exit handlers: nothing can print a traceback or write on)."""
    from chord.io.atomic import remove_in_flight

    try:
        remove_in_flight()
    finally:
        os._exit(128 + signum)


def guard_worker() -> bool:
    """In a ``multiprocessing`` child (and once per process): ignore SIGINT and exit when the parent dies
    (see the module docstring). Does nothing in the main process; returns whether it guarded now."""
    if mp.parent_process() is None:
        return False
    return _guard()


def _guard() -> bool:
    global _guarded
    if _guarded:
        return False
    _guarded = True
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, _exit_on_sigterm)
    parent = os.getppid()
    try:
        ctypes.CDLL(None, use_errno=True).prctl(_PR_SET_PDEATHSIG, signal.SIGKILL)
    except (OSError, AttributeError):  # not Linux: the watcher alone
        pass
    if os.getppid() != parent:  # the parent died before the request took effect
        os._exit(1)
    threading.Thread(target=_exit_when_orphaned, args=(parent,), name="chord-orphan-watch", daemon=True).start()
    return True
