"""The table of ``chord`` commands: each command module registers its commands here, one place per command.

A command is its words (``("data", "generate")``), its parser setup (``arguments``), its handler (``run``) and,
for a command with settings, its :class:`Settings` (presets, the config's flags): defined together with
:func:`command` in the module of its group (:data:`MODULES`). :func:`build_parser` turns the table into the
argument parser, :func:`all_presets` into the named presets of ``chord config list``. Adding a command touches
its module only (a new group module: one line of :data:`MODULES`).
"""

from __future__ import annotations

import argparse
import importlib
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path

MODULES = ("info", "hand", "objects", "data", "prior", "train", "recon", "eval", "bench", "config")
"""The command modules of :mod:`chord.cli`, in the order their commands are listed by ``chord --help``."""


class CLIError(Exception):
    """A user-facing error: printed as one line, exit status 2."""


@dataclass(frozen=True)
class Settings:
    """A command's config: ``--preset`` (one of ``presets()``, default ``default``), ``--config FILE.yaml``,
    ``--set KEY=VALUE`` and one flag per field named in ``flags``; ``what`` heads the help's settings group,
    ``example`` is the ``--set`` example. ``chord config list`` names the presets ``<listed_as>.<preset>``, or
    as ``listing()`` returns them where given (a command whose presets are several components')."""

    presets: Callable[[], Mapping[str, object]]
    default: str
    listed_as: str
    what: str = ""
    example: str = ""
    flags: tuple[str, ...] = ()
    listing: Callable[[], Mapping[str, object]] | None = None

    def listed(self) -> dict[str, object]:
        """The presets by their public names (``data.fast``)."""
        if self.listing is not None:
            return dict(self.listing())
        return {f"{self.listed_as}.{k}": v for k, v in self.presets().items()}


@dataclass(frozen=True)
class Command:
    """One ``chord`` command (see the module docstring). ``description``: the text of its ``--help`` (a callable
    where making it imports components); ``replaces_out``: the command replaces ``--out`` as a whole at the end,
    so a folder of other files is refused before any work."""

    path: tuple[str, ...]
    help: str
    run: Callable[[argparse.Namespace], int]
    arguments: Callable[[argparse.ArgumentParser], None] | None = None
    description: str | Callable[[], str] | None = None
    settings: Settings | None = None
    replaces_out: bool = False


COMMANDS: list[Command] = []
"""Every registered command, in registration order."""
GROUPS: dict[str, str] = {}
"""Command groups (``data``, ``train``, ...) and their help line, in registration order."""


def group(name: str, help: str) -> None:
    """Register the command group ``name`` (``chord NAME COMMAND``) with its help line."""
    GROUPS[name] = help


def command(words: str, help: str, arguments: Callable[[argparse.ArgumentParser], None] | None = None,
            description: str | Callable[[], str] | None = None, settings: Settings | None = None,
            replaces_out: bool = False):
    """Decorator registering the handler it wraps as the command ``words`` (``"data generate"``)."""

    def register(run: Callable[[argparse.Namespace], int]):
        path = tuple(words.split())
        if len(path) == 2 and path[0] not in GROUPS:
            raise ValueError(f"command {words!r}: register its group {path[0]!r} first")
        COMMANDS.append(Command(path, help, run, arguments, description, settings, replaces_out))
        return run

    return register


def load_commands() -> list[Command]:
    """Import every command module (each registers its commands once); returns :data:`COMMANDS`."""
    for name in MODULES:
        importlib.import_module(f"chord.cli.{name}")
    return COMMANDS


def all_presets() -> dict:
    """Every named preset, ``{"data.fast": GenerateConfig(...), "prior.dit.paper": DITConfig(...), ...}``: the
    presets of every registered command's :class:`Settings` by their public names (each component owns its
    presets, a ``PRESETS`` mapping beside its config)."""
    out: dict = {}
    for cmd in load_commands():
        if cmd.settings is not None:
            out |= cmd.settings.listed()
    return out


# ----------------------------------------------------------------------------- settings on the command line


def _flag_value_text(value) -> str:
    return ",".join(str(v) for v in value) if isinstance(value, tuple) else str(value)


def add_settings(p: argparse.ArgumentParser, settings: Settings) -> None:
    """``--preset``, ``--config FILE.yaml``, ``--set KEY=VALUE`` and one flag per field of ``settings.flags``;
    the flags' types, help and defaults come from the config's fields."""
    from chord.config import field_docs, is_sequence_field

    presets = dict(settings.presets())
    base = presets[settings.default]
    cls, docs = type(base), field_docs(type(base))
    g = p.add_argument_group(
        "settings",
        f"{settings.what or cls.__name__}: applied in order preset < --config files < the flags below < --set. "
        f"`chord config show` prints a preset as YAML with every field explained.",
    )
    for name in settings.flags:
        seq = is_sequence_field(cls, name)
        g.add_argument("--" + name.replace("_", "-"), dest=f"config_flag_{name}", default=None,
                       metavar="A,B,..." if seq else name.upper(),
                       help=f"{docs[name]} (config field {name}; default: {_flag_value_text(getattr(base, name))})")
    g.add_argument("--preset", choices=sorted(presets), default=settings.default,
                   help=f"named settings to start from (default: {settings.default}; `chord config list` lists them "
                   f"as {settings.listed_as}.NAME)")
    g.add_argument("--config", action="append", type=Path, default=[], metavar="FILE.yaml",
                   help="YAML file of settings (nested keys as in `chord config show`); repeatable, later files win")
    g.add_argument("--set", action="extend", nargs="+", default=[], metavar="KEY=VALUE",
                   help=f"override settings by their dotted keys, e.g. --set {settings.example or 'seed=3'} "
                   "(lists: a,b or [a,b]); repeatable")
    p.set_defaults(config_presets=presets, config_flags=settings.flags)


def resolve_config(args: argparse.Namespace, base=None):
    """The config a command runs with: its preset (or ``base``), then ``--config``, flags and ``--set``."""
    from chord.config import resolve

    base = args.config_presets[args.preset] if base is None else base
    flags = [f"{n}={getattr(args, 'config_flag_' + n)}" for n in args.config_flags
             if getattr(args, "config_flag_" + n) is not None]
    return resolve(base, files=args.config, overrides=[*flags, *args.set])


# ----------------------------------------------------------------------------- the parser


def command_path(argv: list[str]) -> list[str]:
    """The subcommand words at the start of ``argv`` (``["data", "generate"]``)."""
    words = []
    for a in argv:
        if a.startswith("-") or len(words) == 2:
            break
        words.append(a)
    return words


def _add_command(parent: argparse._SubParsersAction, cmd: Command, full: bool) -> None:
    """The parser of ``cmd`` under ``parent``: with ``full``, its options; else its name and help line only."""
    if not full:
        parent.add_parser(cmd.path[-1], help=cmd.help)
        return
    description = cmd.description() if callable(cmd.description) else cmd.description
    p = parent.add_parser(cmd.path[-1], help=cmd.help, description=description)
    if cmd.arguments is not None:
        cmd.arguments(p)
    if cmd.settings is not None:
        add_settings(p, cmd.settings)
    p.set_defaults(func=cmd.run, replaces_out=cmd.replaces_out)


def build_parser(argv: list[str] | None = None) -> argparse.ArgumentParser:
    """The argument parser of every registered command.

    With ``argv``, only the command ``argv`` names gets its options (and its group's commands their names and
    help lines): building a command's options imports its components (torch among them), which ``chord --help``
    and the light commands need not wait for.
    """
    commands = load_commands()
    parser = argparse.ArgumentParser(
        prog="chord",
        description="chord: reconstruct hand-held objects from one RGB image (CHORD, ICCV 2023). "
        "Runs offline; every default runs on CPU.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    named = None if argv is None else command_path(argv)
    groups: dict[str, argparse._SubParsersAction] = {}
    for cmd in commands:
        parent = sub
        if len(cmd.path) == 2:
            name = cmd.path[0]
            if name not in groups:
                g = sub.add_parser(name, help=GROUPS[name])
                groups[name] = g.add_subparsers(dest=f"{name}_command", metavar=f"{name.upper()}_COMMAND")
            parent = groups[name]
        _add_command(parent, cmd, named is None or named[: len(cmd.path)] == list(cmd.path))
    tag_out_kinds(parser)
    return parser


def tag_out_kinds(parser: argparse.ArgumentParser) -> None:
    """Give every subcommand with ``--out`` the default ``out_kind``: ``"folder"`` where its help says the
    output is a folder, else ``"file"`` (read by :func:`chord.cli.entry.check_common_arguments`)."""
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for sub in action.choices.values():
                tag_out_kinds(sub)
        elif action.dest == "out":
            parser.set_defaults(out_kind="folder" if "folder" in (action.help or "") else "file")
