"""The ``chord`` entry point: parse, check the common arguments, run the command, turn errors into one line.

Exit statuses: the command's own (0, or 1 where it says so), 2 for a user-facing error (one line
``chord: error: ...``; ``CHORD_DEBUG=1`` prints the traceback too), 130 for Ctrl-C and 143 for SIGTERM (raised
as KeyboardInterrupt, so ``finally`` blocks and context managers remove partial output as for Ctrl-C).
"""

from __future__ import annotations

import logging
import os
import re
import sys
from pathlib import Path

from chord.cli.options import HAND_BACKENDS
from chord.cli.registry import GROUPS, CLIError, build_parser

AXIS_FLAGS = ("--up", "--front")
"""Flags whose values are signed axes (``-x``), which argparse would otherwise take for options."""

USER_ERRORS = (CLIError, FileNotFoundError, ValueError, PermissionError, IsADirectoryError, NotADirectoryError)
"""The errors :func:`main` prints as one line with exit status 2."""


def join_axis_values(argv: list[str]) -> list[str]:
    """``["--up", "-x"]`` -> ``["--up=-x"]`` for the :data:`AXIS_FLAGS` (``--up=-x`` and ``--up +z`` pass as they are)."""
    out: list[str] = []
    i = 0
    while i < len(argv):
        if argv[i] in AXIS_FLAGS and i + 1 < len(argv) and re.fullmatch(r"[+-][xyzXYZ]", argv[i + 1]):
            out.append(f"{argv[i]}={argv[i + 1]}")
            i += 2
        else:
            out.append(argv[i])
            i += 1
    return out


def _log_to_stderr() -> None:
    """chord's log lines (training epochs, resumes) on stderr, once, unless the caller configured logging."""
    logger = logging.getLogger("chord")
    if not logger.handlers and not logging.getLogger().handlers:
        handler = logging.StreamHandler(sys.stderr)
        handler.setFormatter(logging.Formatter("%(message)s"))
        logger.addHandler(handler)
        logger.setLevel(logging.INFO)


def _debug() -> bool:
    """``$CHORD_DEBUG``: "1" shows the traceback of an error as well as its line; "", "0" or unset do not."""
    value = os.environ.get("CHORD_DEBUG", "").strip()
    if value not in ("", "0", "1"):
        print(f"chord: warning: $CHORD_DEBUG must be 0 or 1, got {value!r}; taken as 0", file=sys.stderr)
    return value == "1"


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``chord`` console script; returns the exit status."""
    argv = join_axis_values(sys.argv[1:] if argv is None else list(argv))
    parser = build_parser(argv)
    args = parser.parse_args(argv)
    if getattr(args, "func", None) is None:
        # a group without its subcommand: show that group's help
        if args.command in GROUPS:
            parser.parse_args([args.command, "--help"])
        parser.print_help()
        return 0
    _log_to_stderr()
    previous = _stop_on_sigterm()
    try:
        check_common_arguments(args)
        return args.func(args)
    except USER_ERRORS as e:
        if _debug():  # CHORD_DEBUG=1: the traceback too, to tell an internal bug from bad input
            import traceback

            traceback.print_exc()
        print(f"chord: error: {_one_line(e)}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        name = "SIGTERM" if _TERMINATED else "Ctrl-C"
        print(f"chord: interrupted ({name}); stopped, partial output removed", file=sys.stderr)
        return 143 if _TERMINATED else 130
    finally:
        _TERMINATED.clear()
        if previous is not None:
            import signal

            signal.signal(signal.SIGTERM, previous)


_TERMINATED: list[int] = []
"""Non-empty while a SIGTERM is being handled (it is raised as KeyboardInterrupt, so ``finally`` blocks
and context managers clean up as for Ctrl-C)."""


def _stop_on_sigterm():
    """Turn SIGTERM into KeyboardInterrupt in the main thread; returns the previous handler (None where
    signals cannot be set: another thread)."""
    import signal
    import threading

    if threading.current_thread() is not threading.main_thread():
        return None

    def handler(signum, frame):
        _TERMINATED.append(signum)
        raise KeyboardInterrupt

    return signal.signal(signal.SIGTERM, handler)


def _one_line(e: Exception) -> str:
    """An error's message as one line (a FileNotFoundError raised by the OS: ``PATH: reason``)."""
    if isinstance(e, OSError) and e.filename is not None and e.strerror:
        return f"{e.filename}: {e.strerror}"
    return " ".join(str(e).split()) or type(e).__name__


def check_common_arguments(args) -> None:
    """Before any work: ``--hand`` (or its default, ``$CHORD_HAND_MODEL``) is a backend, ``--out`` can be written
    as the command wants it (a folder or a file; its kind is read from the option's help) and, for the commands
    that replace it whole, holds no other files, and ``--category`` is a chord category (normalised: ``Bottle``
    -> ``bottle``)."""
    from chord.io.validate import check_output_path

    hand = getattr(args, "hand", None)
    if isinstance(hand, str) and hand not in HAND_BACKENDS:  # argparse checks a typed --hand, not its default
        raise CLIError(f"$CHORD_HAND_MODEL: must be one of {', '.join(HAND_BACKENDS)}, got {hand!r}")
    out = getattr(args, "out", None)
    if isinstance(out, Path):
        check_output_path(out, getattr(args, "out_kind", "file"))
        if getattr(args, "replaces_out", False):
            from chord.io.atomic import check_replaceable

            check_replaceable(out)  # these replace --out as a whole at the end: refuse a folder of other files now
    category = getattr(args, "category", None)
    if isinstance(category, str):
        from chord.objects.categories import get_category

        args.category = get_category(category).name
