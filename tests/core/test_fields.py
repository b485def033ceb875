"""The one config mechanism (`pipeline/core/fields.py`): validator, from_dict/to_dict, the
dotted --set parser and the overrides, on hand-made configs and the project's own."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pytest

from pipeline.core.errors import ConfigError
from pipeline.core.fields import Config, apply_overrides, bounded, dotted, from_dict, parse_set, split_set, strict_init
from pipeline.training.config import TrainConfig, train_config


@strict_init
@dataclass(frozen=True)
class Inner(Config):
    rate: float = bounded(0.5, gt=0, le=1)
    widths: tuple[int, ...] = bounded((4, 4), ge=1)
    later: bool = bounded(False, omit_default=True)


@strict_init
@dataclass(frozen=True)
class Outer(Config):
    n: int = bounded(3, ge=1)
    mode: str = bounded("a", choices=("a", "b"))
    path: str | None = None
    inner: Inner = field(default_factory=Inner)
    extra: Inner | None = bounded(None, omit_default=True)


@pytest.mark.parametrize(
    "changes, message",
    [
        ({"n": True}, "Outer.n must be an integer, got True"),
        ({"n": 0}, r"Outer.n must be >= 1, got 0"),
        ({"mode": "c"}, "Outer.mode must be one of 'a', 'b'"),
        ({"inner": {"rate": 0.5}}, "Outer.inner must be a Inner"),
        ({"path": 3}, "Outer.path must be a string"),
    ],
)
def test_the_validator_reads_annotations_and_bounds(changes, message):
    with pytest.raises(ConfigError, match=message):
        Outer(**changes)


def test_values_are_normalised_before_the_check():
    cfg = Outer(n=np.int64(2), inner=Inner(widths=[8, 8], rate=np.float32(0.25)))
    assert cfg.n == 2 and type(cfg.n) is int and cfg.inner.widths == (8, 8) and type(cfg.inner.rate) is float
    with pytest.raises(ConfigError, match=r"Inner.rate must be a finite number"):
        Inner(rate=float("nan"))


def test_dicts_round_trip_and_omit_defaults():
    cfg = Outer(inner=Inner(widths=(2,)))
    d = cfg.to_dict()
    assert d == {"n": 3, "mode": "a", "path": None, "inner": {"rate": 0.5, "widths": [2]}}
    assert Outer.from_dict(d) == cfg
    on = Outer(extra=Inner(later=True))
    assert on.to_dict()["extra"] == {"rate": 0.5, "widths": [4, 4], "later": True}
    assert Outer.from_dict(on.to_dict()) == on
    with pytest.raises(ConfigError, match=r"unknown Inner field\(s\): inner.bogus \(known: rate, widths, later\)"):
        from_dict(Outer, {"inner": {"bogus": 1}})


def test_set_items_parse_once():
    assert parse_set(["a.b=1", "c=1e-3", "d=none", "e=True", "f=[64, 64]", "g=x=y", " h =abc"]) == {
        "a.b": 1,
        "c": 0.001,
        "d": None,
        "e": True,
        "f": [64, 64],
        "g": "x=y",
        "h": "abc",
    }
    assert split_set(["a=1"]) == {"a": "1"}
    with pytest.raises(ConfigError, match="--set novalue: expected KEY=VALUE"):
        parse_set(["novalue"])


def test_overrides_parse_text_by_the_field_type_and_name_the_key():
    cfg = apply_overrides(
        Outer(), {"n": "5", "inner.rate": "1", "inner.widths": "8,16", "path": "none", "extra.later": "yes"}
    )
    assert cfg == Outer(n=5, inner=Inner(rate=1.0, widths=(8, 16)), extra=Inner(later=True))
    assert type(cfg.inner.rate) is float
    assert apply_overrides(Outer(), {"inner.rate": 1}).inner.rate == 1  # a typed value is kept as given
    for changes, message in [
        ({"inner.rate": "abc"}, "--set inner.rate=abc: Inner.rate must be a float, got 'abc'"),
        ({"inner.rate": "2"}, r"--set inner.rate=2: Inner.rate must be in \(0, 1\], got 2.0"),
        ({"inner.nope": "1"}, "--set inner.nope=1: unknown key 'inner.nope': no field 'nope' of Inner"),
        ({"n.x": "1"}, "--set n.x=1: unknown key 'n.x': no field 'x'"),
    ]:
        with pytest.raises(ConfigError, match=message):
            apply_overrides(Outer(), changes)
    with pytest.raises(ConfigError, match="^--steps 0: must be >= 1$"):  # the flag names the value
        apply_overrides(TrainConfig(), {"steps": 0}, {"steps": "--steps 0"})


def test_a_plain_dict_gets_only_the_keys_it_has():
    d = {"a": 1, "b": {"c": 2}}
    assert apply_overrides(d, {"b.c": 3, "b.x": 4, "z": 5}) == {"a": 1, "b": {"c": 3}}
    assert d == {"a": 1, "b": {"c": 2}}
    assert dotted({"env": {"dt": 2}, "learner": {}, "seed": 1}) == {"env.dt": 2, "seed": 1}


def test_the_shared_builder_gives_the_high_level_its_learner_defaults():
    h = train_config("hmaddpg", {"env.n_per_team": 5, "hierarchy.interval": "3"})
    assert h.learner.logit_reg == 1e-2 and h.env.n_per_team == 5 and h.hierarchy.interval == 3
    assert "hierarchy" not in train_config("maddpg").to_dict()
    assert "obstacle_guard" not in h.to_dict()["hierarchy"]
    with pytest.raises(ConfigError, match=r"--set hierarchy.interval=3: TrainConfig.hierarchy is for"):
        train_config("maddpg", {"hierarchy.interval": "3"})
