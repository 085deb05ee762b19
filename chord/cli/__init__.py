"""The ``chord`` command line: one module per command group, each registering its commands
(:mod:`chord.cli.registry`); :func:`main` (:mod:`chord.cli.entry`) is the console script."""

from chord.io.process import guard_spawning_worker

guard_spawning_worker()  # a dataset worker importing this package as it starts: Ctrl-C is the parent's

from chord.cli.entry import main  # noqa: E402

__all__ = ["main"]
