"""The config system: validation, dotted overrides, YAML files, presets, resume checks."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, replace

import pytest

from chord.config import (
    Config,
    ConfigError,
    differences,
    field_docs,
    from_dict,
    require_same,
    resolve,
    setting,
    to_dict,
    to_yaml,
)


@dataclass(frozen=True)
class Inner(Config):
    """A nested component."""

    size: tuple[int, int] = setting((4, 3), ge=1)
    """Width and height."""
    rate: float = setting(0.5, gt=0, le=1)
    """A fraction."""


@dataclass(frozen=True)
class Outer(Config):
    """A component with a nested one."""

    names: tuple[str, ...] = setting(("a", "b"), choices=("a", "b", "c"))
    """Some names."""
    count: int = setting(3, ge=0)
    """How many."""
    lo: float = 0.0
    """Lower end."""
    hi: float = 1.0
    """Upper end."""
    flag: bool = True
    """A switch."""
    inner: Inner = setting(factory=Inner)
    """The nested part."""

    def check(self) -> None:
        if self.lo > self.hi:
            raise ConfigError("lo", f"must not exceed hi ({self.hi}), got {self.lo}")


def test_direct_construction_validates_types_ranges_and_rules():
    with pytest.raises(ConfigError, match=r"^count: must be >= 0, got -1$"):
        Outer(count=-1)
    with pytest.raises(ConfigError, match=r"^count: expected int, got 'x'$"):
        Outer(count="x")
    with pytest.raises(ConfigError, match=r"^names: must be one of \['a', 'b', 'c'\], got 'z'$"):
        Outer(names=("a", "z"))
    with pytest.raises(ConfigError, match=r"^lo: must not exceed hi"):
        Outer(lo=2.0)
    with pytest.raises(ConfigError, match=r"^rate: must be <= 1, got 2.0$"):
        Inner(rate=2.0)
    assert Outer(names=["c"]).names == ("c",)  # lists become the declared tuple
    assert Outer(count=2).lo == 0.0 and Outer(lo=1).lo == 1  # an int is a valid float


def test_overrides_are_dotted_typed_and_errors_name_the_full_key():
    cfg = resolve(Outer(), overrides=["count=7", "inner.size=8,9", "names=c", "inner.rate=1e-3", "flag=false"])
    assert cfg == Outer(count=7, names=("c",), flag=False, inner=Inner(size=(8, 9), rate=1e-3))
    cases = {
        "count=abc": r"^count: Value 'abc' of type 'str' could not be converted to Integer \(from --set count=abc\)$",
        "inner.size=1,2,3": r"^inner.size: .*length 3 does not match.*",
        "inner.nope=1": r"^inner.nope: Key 'nope' not in 'Inner'",
        "inner.rate=0": r"^inner.rate: must be > 0, got 0.0$",
        "lo=5": r"^lo: must not exceed hi",
        "count": r"expected KEY=VALUE",
    }
    for override, message in cases.items():
        with pytest.raises(ConfigError, match=message) as e:
            resolve(Outer(), overrides=[override])
        assert "\n" not in str(e.value)


def test_yaml_files_merge_before_overrides(tmp_path):
    f = tmp_path / "c.yaml"
    f.write_text("count: 5\ninner:\n  rate: 0.25\n")
    assert resolve(Outer(), files=[f], overrides=["count=6"]) == Outer(count=6, inner=Inner(rate=0.25))
    assert resolve(Outer(), files=[f]).count == 5
    (tmp_path / "bad.yaml").write_text("inner:\n  colour: red\n")
    with pytest.raises(ConfigError, match=r"^inner.colour: Key 'colour' not in 'Inner' \(from .*bad.yaml\)$"):
        resolve(Outer(), files=[tmp_path / "bad.yaml"])
    with pytest.raises(ConfigError, match="no such config file"):
        resolve(Outer(), files=[tmp_path / "missing.yaml"])
    (tmp_path / "list.yaml").write_text("- 1\n- 2\n")
    with pytest.raises(ConfigError, match="must hold a mapping"):
        resolve(Outer(), files=[tmp_path / "list.yaml"])


def test_yaml_output_round_trips_and_documents_every_field(tmp_path):
    cfg = Outer(count=9, names=("b",), inner=Inner(size=(2, 2), rate=1e-5))
    text = to_yaml(cfg)
    assert "count: 9  # How many." in text and "  rate: 1e-05  # A fraction." in text
    (tmp_path / "out.yaml").write_text(text)
    assert resolve(Outer(), files=[tmp_path / "out.yaml"]) == cfg
    assert field_docs(Outer) == {"names": "Some names.", "count": "How many.", "lo": "Lower end.",
                                 "hi": "Upper end.", "flag": "A switch.", "inner": "The nested part."}


def test_dicts_round_trip_and_differences_are_dotted():
    cfg = Outer(count=2, inner=Inner(size=(5, 6)))
    d = to_dict(cfg)
    assert d["inner"]["size"] == [5, 6] and from_dict(Outer, d) == cfg
    assert from_dict(Outer, {"count": 4}) == Outer(count=4)  # missing keys keep the defaults
    other = to_dict(replace(cfg, count=3, inner=Inner(size=(5, 7))))
    assert differences(d, other) == ["count", "inner.size"]
    assert differences(d, other, ignore=["count"]) == ["inner.size"]
    with pytest.raises(ConfigError, match=r"the run was made with a different config \(count: 2 -> 3; inner.size: \[5, 6\] -> \[5, 7\]\)"):
        require_same(d, replace(cfg, count=3, inner=Inner(size=(5, 7))), "the run")
    require_same(d, cfg, "the run")


def test_every_registered_config_documents_every_field_and_round_trips_as_yaml(tmp_path):
    from chord.cli.registry import all_presets

    presets = all_presets()
    assert {"data.default", "data.fast", "grasp.default", "grasp.fast", "prior.voxel.cpu", "prior.deepsdf.cpu",
            "prior.deepsdf.paper", "prior.dit.cpu", "prior.dit.paper"} <= set(presets)

    def walk(cfg, path):
        docs = field_docs(type(cfg))
        for f in dataclasses.fields(cfg):
            assert docs.get(f.name), f"{path}{f.name} has no docstring"
            if isinstance(getattr(cfg, f.name), Config):
                walk(getattr(cfg, f.name), f"{path}{f.name}.")

    for name, cfg in presets.items():
        walk(cfg, f"{name}: ")
        f = tmp_path / f"{name}.yaml"
        f.write_text(to_yaml(cfg))
        assert resolve(type(cfg)(), files=[f]) == cfg, name


def test_presets_are_derived_from_their_base():
    from chord.data.generate import PRESETS as DATA
    from chord.grasp.synthesis import PRESETS as GRASP
    from chord.prior.dit import PRESETS as DIT

    assert DATA["fast"] == replace(DATA["default"], grasp=GRASP["fast"])
    assert differences(to_dict(GRASP["default"]), to_dict(GRASP["fast"])) == ["approach_iters", "close_iters",
                                                                              "settle_iters"]
    assert DIT["paper"].latent == 256 and DIT["paper"].device == "cuda" and DIT["cpu"].latent == 64


def test_every_integer_setting_has_an_upper_bound():
    """Integers size allocations and loops (a resolution, a count of points, an epoch count): every one a
    config holds is bounded above, so a typo is one line, not an attempt to allocate terabytes."""
    import dataclasses
    import importlib
    import pkgutil

    import chord
    from chord.config import _RULES, Config

    for m in pkgutil.walk_packages(chord.__path__, "chord."):
        if m.name.startswith(("chord.app", "chord.render.blender_script")):
            continue  # needs gradio / runs inside Blender
        importlib.import_module(m.name)

    def subclasses(c):
        for s in c.__subclasses__():
            yield s
            yield from subclasses(s)

    classes = {c for c in subclasses(Config) if c.__module__.startswith("chord.")}
    assert len(classes) > 20
    unbounded = [f"{c.__name__}.{f.name}" for c in classes for f in dataclasses.fields(c)
                 if str(f.type) in ("int", "tuple[int, ...]", "tuple[int, int]")
                 and not {"le", "lt", "choices"} & set(f.metadata.get(_RULES, {}))]
    assert unbounded == []
