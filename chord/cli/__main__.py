"""``python -m chord.cli``: the ``chord`` command."""

import sys

from chord.cli import main

if __name__ == "__main__":
    import importlib.util

    # A spawned worker (the dataset generator's pool) re-imports its parent's main module as it starts, but not
    # one named "*.__main__": named "chord.cli", it runs this file again as "__mp_main__", whose first import runs
    # chord.cli's guard_spawning_worker, so a Ctrl-C while the workers start is the parent's (as with `chord`).
    __spec__ = importlib.util.find_spec("chord.cli")
    sys.exit(main())
