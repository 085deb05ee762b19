"""``chord config``: the named presets of every component's settings: list them, show one as YAML."""

from __future__ import annotations

import sys
from pathlib import Path

from chord.cli.registry import CLIError, all_presets, command, group

group("config", "named presets of every component's settings: list, show as YAML")


@command("config list", help="every preset name, its config class and what it configures")
def cmd_config_list(args) -> int:
    """``chord config list``: every named preset and what it configures."""
    for name, config in all_presets().items():
        doc = (type(config).__doc__ or "").strip().splitlines()[0]
        print(f"{name:24s} {type(config).__name__:16s} {doc}")
    return 0


def _show_arguments(p) -> None:
    p.add_argument("name", metavar="NAME", help="preset name, e.g. data.default, grasp.fast, prior.dit.paper, "
                   "bench.cpu (see `chord config list`)")
    p.add_argument("--config", action="append", type=Path, default=[], metavar="FILE.yaml",
                   help="YAML settings applied over the preset; repeatable")
    p.add_argument("--set", action="extend", nargs="+", default=[], metavar="KEY=VALUE",
                   help="dotted overrides applied last, e.g. --set view.max_tries=10")
    p.add_argument("--no-comments", action="store_true", help="plain YAML without the field documentation")


@command("config show", help="print a preset as YAML (a --config file), each field explained",
         description="Print preset NAME (see `chord config list`), after any --config files and --set overrides, as "
         "YAML with each field's documentation as a comment. The output is a valid --config file for the command "
         "the preset belongs to.",
         arguments=_show_arguments)
def cmd_config_show(args) -> int:
    """``chord config show NAME``: a preset (after any --config/--set) as YAML, each field explained."""
    from chord.config import resolve, to_yaml

    presets = all_presets()
    if args.name not in presets:
        raise CLIError(f"unknown preset {args.name!r}; choose one of: {', '.join(presets)}")
    config = resolve(presets[args.name], files=args.config, overrides=args.set)
    sys.stdout.write(to_yaml(config, comments=not args.no_comments))
    return 0
