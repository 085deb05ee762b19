"""One config system for every component of chord that has settings.

A component's settings are a frozen dataclass that derives from :class:`Config`:

* typed fields, each followed by its docstring (a string literal on the next line, as
  PEP 257 attribute docstrings; :func:`field_docs` reads them for ``--help`` and YAML);
* value rules with :func:`setting` (``ge``/``gt``/``le``/``lt`` bounds, ``choices``) and
  cross-field rules in :meth:`Config.check`; a violation is a :class:`ConfigError` whose
  one-line message names the field by its dotted path (``view.max_tries: must be >= 1, got 0``);
* nested components are fields holding another :class:`Config`;
* named presets are derived configs (``dataclasses.replace(base, ...)``), never copies.

OmegaConf structured configs do the typed merging: a preset, then YAML files
(``--config FILE.yaml``), then dotted overrides (``--set a.b.c=VALUE``), each checked against
the dataclass's types; :func:`resolve` turns the result back into the dataclass and
validates it. :func:`to_dict` is what gets written beside every output (dataset
manifests, prior files, checkpoints, benchmark results) and :func:`differences` is how a
resume compares the stored config with the asked one.
"""

from __future__ import annotations

import ast
import contextvars
import dataclasses
import functools
import inspect
import json
import math
import textwrap
import typing
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any, TypeVar

C = TypeVar("C", bound="Config")

_RULES = "chord.rules"
_DEFER = contextvars.ContextVar("chord_config_defer_validation", default=False)


class ConfigError(ValueError):
    """A bad config value, key or file; ``str(error)`` is one line naming the field (``key``)."""

    def __init__(self, key: str | None, message: str):
        self.key, self.message = key, message
        super().__init__(f"{key}: {message}" if key else message)


SEED_MAX = 2**63 - 1
"""The largest seed a config takes (numpy's generators take any non-negative integer; torch's, 64 bits)."""


def setting(default: Any = dataclasses.MISSING, *, factory: Any = dataclasses.MISSING, ge: float | None = None,
            gt: float | None = None, le: float | None = None, lt: float | None = None,
            choices: Iterable | None = None) -> Any:
    """A dataclass field with value rules, checked on construction and by :func:`resolve`.

    Bounds apply to a number, or to every element of a tuple of numbers; ``choices`` to a
    string, or to every element of a tuple of strings.
    """
    rules = {k: v for k, v in (("ge", ge), ("gt", gt), ("le", le), ("lt", lt)) if v is not None}
    if choices is not None:
        rules["choices"] = tuple(choices)
    return dataclasses.field(default=default, default_factory=factory, metadata={_RULES: rules})


class Config:
    """Base of every settings dataclass: validates on construction (see the module docstring)."""

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):  # lists given in Python become the declared tuples
            value = getattr(self, f.name)
            if isinstance(value, list):
                object.__setattr__(self, f.name, tuple(value))
        if not _DEFER.get():
            validate(self)

    def check(self) -> None:
        """Cross-field rules of the component; raise ``ConfigError(field_name, message)``."""


# ----------------------------------------------------------------------------- introspection


@functools.cache
def field_docs(cls: type) -> dict[str, str]:
    """``{field name: docstring}`` of a config dataclass, from the string literal after each field
    (inherited fields included); whitespace is collapsed to single spaces."""
    docs: dict[str, str] = {}
    for klass in reversed(cls.__mro__):
        if not dataclasses.is_dataclass(klass) or klass is object:
            continue
        try:
            tree = ast.parse(textwrap.dedent(inspect.getsource(klass)))
        except (OSError, TypeError):
            continue
        body = tree.body[0].body
        for node, nxt in zip(body, body[1:], strict=False):
            if (isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name) and isinstance(nxt, ast.Expr)
                    and isinstance(nxt.value, ast.Constant) and isinstance(nxt.value.value, str)):
                docs[node.target.id] = " ".join(nxt.value.value.split())
    return docs


@functools.cache
def _hints(cls: type) -> dict[str, Any]:
    return typing.get_type_hints(cls)


def field_type(cls: type, name: str) -> Any:
    """The resolved type annotation of field ``name`` of a config dataclass."""
    return _hints(cls)[name]


def type_name(hint: Any) -> str:
    """A short readable name of a field type (``int``, ``tuple[float, float]``, ``ViewSettings``)."""
    if isinstance(hint, type):
        return hint.__name__
    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if origin is tuple:
        return "tuple[" + ", ".join("..." if a is Ellipsis else type_name(a) for a in args) + "]"
    return str(hint).replace("typing.", "")


def is_sequence_field(cls: type, name: str) -> bool:
    return typing.get_origin(field_type(cls, name)) is tuple


# ----------------------------------------------------------------------------- validation


def _type_ok(value: Any, hint: Any) -> bool:
    if hint is float:
        return isinstance(value, (int, float)) and not isinstance(value, bool)
    if hint is int:
        return isinstance(value, int) and not isinstance(value, bool)
    if typing.get_origin(hint) is tuple:
        args = typing.get_args(hint)
        if not isinstance(value, tuple):
            return False
        if len(args) == 2 and args[1] is Ellipsis:
            return all(_type_ok(v, args[0]) for v in value)
        return len(value) == len(args) and all(_type_ok(v, a) for v, a in zip(value, args, strict=True))
    if isinstance(hint, type):
        return isinstance(value, hint)
    return True


def _check_rules(key: str, value: Any, rules: dict) -> None:
    items = value if isinstance(value, tuple) else (value,)
    for v in items:
        if isinstance(v, float) and not math.isfinite(v):
            raise ConfigError(key, f"must be a finite number, got {value!r}")
        for op, bound, ok in (("ge", ">=", lambda x, b: x >= b), ("gt", ">", lambda x, b: x > b),
                              ("le", "<=", lambda x, b: x <= b), ("lt", "<", lambda x, b: x < b)):
            if op in rules and not ok(v, rules[op]):
                raise ConfigError(key, f"must be {bound} {rules[op]}, got {value!r}")
        if "choices" in rules and v not in rules["choices"]:
            raise ConfigError(key, f"must be one of {list(rules['choices'])}, got {v!r}")


def validate(config: Config, prefix: str = "") -> None:
    """Check types, value rules and :meth:`Config.check` of ``config`` and its nested configs.

    Raises:
        ConfigError: the first violation, keyed by its dotted path below ``prefix``.
    """
    cls = type(config)
    for f in dataclasses.fields(config):
        key, value, hint = prefix + f.name, getattr(config, f.name), field_type(cls, f.name)
        if not _type_ok(value, hint):
            raise ConfigError(key, f"expected {type_name(hint)}, got {value!r}")
        if isinstance(value, Config):
            validate(value, key + ".")
        _check_rules(key, value, f.metadata.get(_RULES, {}))
    try:
        config.check()
    except ConfigError as e:
        raise ConfigError(prefix + e.key if e.key else prefix.rstrip(".") or None, e.message) from None


# ----------------------------------------------------------------------------- merging


def _one_line(e: Exception) -> str:
    text = str(getattr(e, "msg", None) or e).strip().splitlines()
    line = text[0] if text else type(e).__name__
    # OmegaConf leaves its template unfilled for tuple elements
    return line.replace("Value '$VALUE' of type '$VALUE_TYPE'", "An element")


def _refuse_interpolations(tree: Any, source: str, prefix: str = "") -> None:
    """Refuse OmegaConf interpolations (``${...}``, ``${oc.env:VAR}``) anywhere in a config's values: a
    setting is the value written, never one read from the environment or another key (and an error
    message never echoes an environment variable's value)."""
    if isinstance(tree, dict):
        for k, v in tree.items():
            _refuse_interpolations(v, source, f"{prefix}{k}.")
    elif isinstance(tree, (list, tuple)):
        for i, v in enumerate(tree):
            _refuse_interpolations(v, source, f"{prefix}{i}.")
    elif isinstance(tree, str) and "${" in tree:
        raise ConfigError(prefix.rstrip(".") or None,
                          f"interpolations (${{...}}) are not allowed in settings (from {source})")


def _merge(node, other, source: str, key_hint: str | None = None):
    from omegaconf import OmegaConf
    from omegaconf.errors import OmegaConfBaseException

    try:
        return OmegaConf.merge(node, other)
    except OmegaConfBaseException as e:
        key = getattr(e, "full_key", None) or key_hint
        raise ConfigError(key, f"{_one_line(e)} (from {source})") from None


def _override_value(cls: type, key: str, raw: str) -> str:
    """``a,b`` for a tuple field becomes ``[a,b]`` (the comma list users type)."""
    target: Any = cls
    parts = key.split(".")
    for part in parts[:-1]:
        if not (dataclasses.is_dataclass(target) and part in _hints(target)):
            return raw
        target = _hints(target)[part]
    if dataclasses.is_dataclass(target) and parts[-1] in _hints(target) and is_sequence_field(target, parts[-1]):
        stripped = raw.strip()
        if not stripped.startswith("["):
            return "[" + stripped + "]" if stripped else "[]"
    return raw


def resolve(base: C, files: Iterable[str | Path] = (), overrides: Iterable[str] = (),
            data: Iterable[Mapping] = ()) -> C:
    """``base`` (a preset) updated by mappings ``data``, then YAML ``files``, then ``KEY=VALUE``
    ``overrides`` (dotted keys), validated.

    Raises:
        ConfigError: an unknown key, a value of the wrong type or out of range, a missing
            or unreadable file; the one-line message names the key and where it came from.
    """
    from omegaconf import OmegaConf
    from omegaconf.errors import OmegaConfBaseException

    cls = type(base)
    node = OmegaConf.structured(base)
    for d in data:
        node = _merge(node, OmegaConf.create(dict(d)), "stored config")
    for f in files:
        path = Path(f)
        if not path.is_file():
            raise ConfigError(None, f"{path}: no such config file")
        try:
            loaded = OmegaConf.load(path)
        except Exception as e:  # yaml's scanner and parser errors
            raise ConfigError(None, f"{path}: not a YAML config ({_one_line(e)})") from None
        if not hasattr(loaded, "keys"):
            raise ConfigError(None, f"{path}: a config file must hold a mapping of fields, got a list")
        _refuse_interpolations(OmegaConf.to_container(loaded, resolve=False), str(path))
        node = _merge(node, loaded, str(path))
    for item in overrides:
        key, sep, raw = item.partition("=")
        key = key.strip()
        if not sep or not key:
            raise ConfigError(None, f"--set {item!r}: expected KEY=VALUE, e.g. view.max_tries=10")
        _refuse_interpolations({key: raw}, f"--set {key}")
        try:
            dot = OmegaConf.from_dotlist([f"{key}={_override_value(cls, key, raw)}"])
        except OmegaConfBaseException as e:
            raise ConfigError(key, f"{_one_line(e)} (from --set {item})") from None
        node = _merge(node, dot, f"--set {item}", key)
    token = _DEFER.set(True)
    try:
        config = OmegaConf.to_object(node)
    except OmegaConfBaseException as e:
        raise ConfigError(getattr(e, "full_key", None), _one_line(e)) from None
    finally:
        _DEFER.reset(token)
    validate(config)
    return config


def from_dict(base: C | type[C], data: Mapping) -> C:
    """The config of a stored :func:`to_dict` (fields it lacks keep ``base``'s values; unknown keys are an error)."""
    return resolve(base() if isinstance(base, type) else base, data=[data])


# ----------------------------------------------------------------------------- output


def _plain(value: Any) -> Any:
    if isinstance(value, Config):
        return {f.name: _plain(getattr(value, f.name)) for f in dataclasses.fields(value)}
    if isinstance(value, (tuple, list)):
        return [_plain(v) for v in value]
    return value


def to_dict(config: Config) -> dict:
    """The config as plain JSON-able containers (tuples as lists), nested configs as dicts."""
    return _plain(config)


def to_yaml(config: Config, comments: bool = True) -> str:
    """YAML of the config (loadable by :func:`resolve` as a file), each field's docstring as a comment."""

    def lines(cfg: Config, indent: str) -> list[str]:
        docs, out = field_docs(type(cfg)), []
        for f in dataclasses.fields(cfg):
            value = getattr(cfg, f.name)
            note = f"  # {docs[f.name]}" if comments and f.name in docs else ""
            if isinstance(value, Config):
                out.append(f"{indent}{f.name}:{note}")
                out += lines(value, indent + "  ")
            else:
                out.append(f"{indent}{f.name}: {json.dumps(_plain(value))}{note}")
        return out

    return "\n".join(lines(config, "")) + "\n"


def differences(stored: Mapping, current: Mapping, ignore: Iterable[str] = (), prefix: str = "") -> list[str]:
    """Dotted keys whose values differ between two :func:`to_dict` outputs (``ignore``: keys not compared)."""
    ignore = set(ignore)
    out = []
    for k in sorted(set(stored) | set(current)):
        key = prefix + k
        if key in ignore:
            continue
        a, b = stored.get(k), current.get(k)
        if isinstance(a, Mapping) and isinstance(b, Mapping):
            out += differences(a, b, ignore, key + ".")
        elif a != b:
            out.append(key)
    return out


def require_same(stored: Mapping, current: Config, what: str, ignore: Iterable[str] = ()) -> None:
    """Refuse to resume ``what`` with another config.

    Raises:
        ConfigError: naming every differing field with its stored and asked value.
    """
    now = to_dict(current)
    try:  # fields added since the stored config was written read as their defaults
        stored = to_dict(from_dict(type(current), stored))
    except Exception:  # noqa: BLE001 -- a stored config this version cannot read: compare it as it is
        pass
    diff = differences(stored, now, ignore)
    if diff:
        def get(d, key):
            for part in key.split("."):
                d = d.get(part) if isinstance(d, Mapping) else None
            return d

        detail = "; ".join(f"{k}: {get(stored, k)!r} -> {get(now, k)!r}" for k in diff)
        raise ConfigError(None, f"{what} was made with a different config ({detail})")
