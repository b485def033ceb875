"""The one config mechanism: fields that carry their bounds, one validator, one `from_dict`,
one `to_dict` and one dotted `--set key=value` syntax.

Every config dataclass of the project (the scenario, the learners, the hierarchy, the
pretraining, the training loop) is a `Config` and declares each field's range beside its
default:

    lr_actor: float = bounded(4e-4, gt=0, le=1)
    reward: str = bounded("agent", choices=("agent", "team"))

`Config.__post_init__` runs `check_fields(self)`, so a bad value is refused on construction,
before anything is written, by an error that names the class and the field. `@strict_init`
makes an unknown field (or too many positional arguments) a `ConfigError` that names it,
instead of the dataclass's bare TypeError. The bounds live in the fields' metadata, which
`dataclasses.asdict` ignores: the config dicts, and with them the run keys, are unchanged.

Types come from the annotation: int (bool refused), float (int accepted, non-finite refused),
bool, str, `tuple[int, ...]`, another config dataclass, and `X | None` of these.

A field declared `bounded(..., omit_default=True)` is left out of `to_dict` while it holds its
default: a field added after runs were published keeps those runs' dicts, and so their keys.

Overrides are dotted keys (`learner.lr_actor=1e-4`). `split_set` splits command-line items,
`parse_set` also parses their values without a type (for plain dicts, the profiles' `--set`),
and `apply_overrides` replaces fields of a config, parsing text by each field's annotation.
"""

from __future__ import annotations

import dataclasses
import re
import functools
import json
import math
import os
import types
import typing
from dataclasses import dataclass, field
from typing import Any, Iterable, Mapping

import numpy as np

from pipeline.core.errors import ConfigError

_KEY = "bounds"
_OMIT = "omit_default"
TRUE, FALSE = ("1", "true", "yes", "on"), ("0", "false", "no", "off")
NONE = ("none", "null")


@dataclass(frozen=True)
class Bounds:
    gt: float | None = None
    ge: float | None = None
    lt: float | None = None
    le: float | None = None
    choices: tuple | None = None

    def describe(self) -> str:
        if self.choices is not None:
            return "one of " + ", ".join(map(repr, self.choices))
        lo, lo_open = (self.gt, True) if self.gt is not None else (self.ge, False)
        hi, hi_open = (self.lt, True) if self.lt is not None else (self.le, False)
        if lo is not None and hi is not None:
            return f"in {'(' if lo_open else '['}{lo:g}, {hi:g}{')' if hi_open else ']'}"
        if lo is not None:
            return f"{'>' if lo_open else '>='} {lo:g}"
        return f"{'<' if hi_open else '<='} {hi:g}" if hi is not None else "valid"

    def holds(self, value: Any) -> bool:
        if self.choices is not None:
            return value in self.choices
        return not (
            (self.gt is not None and not value > self.gt)
            or (self.ge is not None and not value >= self.ge)
            or (self.lt is not None and not value < self.lt)
            or (self.le is not None and not value <= self.le)
        )


def bounded(
    default: Any = dataclasses.MISSING,
    *,
    gt: float | None = None,
    ge: float | None = None,
    lt: float | None = None,
    le: float | None = None,
    choices: Iterable | None = None,
    default_factory: Any = dataclasses.MISSING,
    omit_default: bool = False,
) -> Any:
    """A dataclass field whose value must satisfy the bounds (each element, for a tuple);
    `omit_default` leaves it out of `to_dict` while it holds its default (module docstring)."""
    metadata = {_KEY: Bounds(gt, ge, lt, le, None if choices is None else tuple(choices)), _OMIT: omit_default}
    if default_factory is not dataclasses.MISSING:
        return field(default_factory=default_factory, metadata=metadata)
    return field(default=default, metadata=metadata)


def bounds_of(cls: type, name: str) -> Bounds | None:
    """The declared bounds of field `name` of the dataclass `cls` (None when it has none)."""
    for f in dataclasses.fields(cls):
        if f.name == name:
            return f.metadata.get(_KEY)
    raise KeyError(name)


_HINTS: dict[type, dict[str, Any]] = {}


def field_types(cls: type) -> dict[str, Any]:
    """The resolved annotation of every field of the dataclass `cls`."""
    if cls not in _HINTS:
        _HINTS[cls] = typing.get_type_hints(cls)
    return _HINTS[cls]


def _optional(kind: Any) -> Any | None:
    """X for an annotation `X | None`, else None."""
    if typing.get_origin(kind) in (typing.Union, types.UnionType):
        rest = [k for k in typing.get_args(kind) if k is not type(None)]
        return rest[0] if len(rest) == 1 else None
    return None


def config_class(kind: Any) -> type | None:
    """The dataclass an annotation names (`X` or `X | None`), else None."""
    kind = _optional(kind) or kind
    return kind if isinstance(kind, type) and dataclasses.is_dataclass(kind) else None


# ---- the validator --------------------------------------------------------------------


def _type_error(value: Any, kind: Any) -> str | None:
    """Why `value` is not of annotation `kind`, or None when it is (or `kind` is not ours)."""
    inner = _optional(kind)
    if inner is not None:
        return None if value is None else _type_error(value, inner)
    if kind is bool:
        return None if isinstance(value, bool) else "must be a bool"
    if kind is int:
        return None if isinstance(value, int) and not isinstance(value, bool) else "must be an integer"
    if kind is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            return "must be a number"
        return None if math.isfinite(value) else "must be a finite number"
    if kind is str:
        return None if isinstance(value, str) else "must be a string"
    if typing.get_origin(kind) is tuple:
        if not isinstance(value, (tuple, list)) or not value:
            return "must be a non-empty sequence"
        element = typing.get_args(kind)[0]
        bad = [v for v in value if _type_error(v, element) is not None]
        return None if not bad else f"must hold only {element.__name__} values (got {bad[0]!r})"
    if config_class(kind) is not None:
        return None if isinstance(value, kind) else f"must be a {kind.__name__}"
    return None


def _normalised(value: Any, kind: Any) -> Any:
    """`value` as the field keeps it: numpy scalars (from np.arange, pandas, ...) as Python
    numbers and JSON's lists as tuples, so that configs compare, hash and serialise the same
    whatever built them; a path as its string."""
    if isinstance(value, np.generic):
        return value.item()
    kind = _optional(kind) or kind
    if isinstance(value, list) and typing.get_origin(kind) is tuple:
        return tuple(value)
    if isinstance(value, os.PathLike) and kind is str:
        return os.fspath(value)
    return value


def check_fields(obj: Any) -> None:
    """Normalise, then check every field of the dataclass instance `obj` against its type
    and declared bounds; raise ConfigError("Class.field must be ..., got value") on the
    first that fails."""
    cls, kinds = type(obj).__name__, field_types(type(obj))
    for f in dataclasses.fields(obj):
        value = _normalised(getattr(obj, f.name), kinds[f.name])
        object.__setattr__(obj, f.name, value)
        why = _type_error(value, kinds[f.name])
        if why is not None:
            raise ConfigError(f"{cls}.{f.name} {why}, got {value!r}")
        bounds: Bounds | None = f.metadata.get(_KEY)
        if bounds is None or value is None:
            continue
        for item in value if isinstance(value, (tuple, list)) else (value,):
            if not bounds.holds(item):
                raise ConfigError(f"{cls}.{f.name} must be {bounds.describe()}, got {value!r}")


def strict_init(cls: type) -> type:
    """Make an unknown keyword (or one positional argument too many) in `cls(...)` a
    ConfigError naming it and the known fields. Apply above @dataclass."""
    init = cls.__init__  # type: ignore[misc]
    names = [f.name for f in dataclasses.fields(cls) if f.init]

    @functools.wraps(init)
    def __init__(self, *args: Any, **kwargs: Any) -> None:
        unknown = sorted(set(kwargs) - set(names))
        if unknown:
            raise ConfigError(f"unknown {cls.__name__} field(s): {', '.join(unknown)} (known: {', '.join(names)})")
        if len(args) > len(names):
            raise ConfigError(f"{cls.__name__} takes at most {len(names)} fields, got {len(args)} positional values")
        init(self, *args, **kwargs)

    cls.__init__ = __init__  # type: ignore[misc]
    return cls


# ---- dicts ----------------------------------------------------------------------------


def from_dict(cls: type, values: Any, prefix: str = "") -> Any:
    """`cls` from a mapping (JSON, the command line), nested configs from nested mappings;
    missing keys take their defaults, an unknown key is a ConfigError naming its dotted path."""
    if not isinstance(values, Mapping):
        raise ConfigError(
            f"{prefix.rstrip('.') or cls.__name__}: expected a mapping of {cls.__name__} fields, "
            f"got {type(values).__name__}"
        )
    names = [f.name for f in dataclasses.fields(cls) if f.init]
    unknown = sorted(set(values) - set(names))
    if unknown:
        raise ConfigError(
            f"unknown {cls.__name__} field(s): {', '.join(prefix + k for k in unknown)} (known: {', '.join(names)})"
        )
    kinds = field_types(cls)
    kwargs = {}
    for name, value in values.items():
        nested = config_class(kinds[name])
        kwargs[name] = from_dict(nested, value, f"{prefix}{name}.") if nested and isinstance(value, Mapping) else value
    return cls(**kwargs)


def _plain(obj: Any) -> Any:
    """A config as nested dicts, leaving out the `omit_default` fields at their default."""
    if not dataclasses.is_dataclass(obj):
        return obj
    out = {}
    for f in dataclasses.fields(obj):
        value = getattr(obj, f.name)
        if f.metadata.get(_OMIT) and value == _default(f):
            continue
        out[f.name] = _plain(value)
    return out


def _default(f: dataclasses.Field) -> Any:
    return f.default_factory() if f.default_factory is not dataclasses.MISSING else f.default


def to_dict(obj: Any) -> dict:
    """The config as JSON would give it back (tuples as lists), `omit_default` fields left out
    at their default: the dict that run keys, checkpoints and config.json hold."""
    return json.loads(json.dumps(_plain(obj)))


@dataclass(frozen=True)
class Config:
    """The base of every config dataclass: checked on construction, to and from dicts."""

    def __post_init__(self) -> None:
        check_fields(self)

    @classmethod
    def from_dict(cls, values: Mapping[str, Any]) -> Any:
        """Build from a mapping, naming any key that is not a field (ConfigError)."""
        return from_dict(cls, values)

    def to_dict(self) -> dict:
        return to_dict(self)

    def replace(self, **changes: Any) -> Any:
        return from_dict(type(self), {**dataclasses.asdict(self), **changes})


# ---- overrides: --set key=value -------------------------------------------------------


def split_set(items: Iterable[str] | None) -> dict[str, str]:
    """`["learner.lr_actor=1e-4", ...]` -> {"learner.lr_actor": "1e-4"}, the values as typed;
    a malformed item is a ConfigError naming it."""
    out: dict[str, str] = {}
    for item in items or []:
        key, sep, text = item.partition("=")
        if not sep or not key.strip():
            raise ConfigError(f"--set {item}: expected KEY=VALUE, a dotted key (e.g. --set learner.lr_actor=1e-4)")
        out[key.strip()] = text
    return out


def parse_value(text: str) -> Any:
    """A value without a type to go by: none/null -> None, true/false -> a bool, then JSON
    (numbers, lists), else the string itself."""
    word = text.strip().lower()
    if word in NONE or word in ("true", "false"):
        return None if word in NONE else word == "true"
    try:
        return json.loads(text)
    except ValueError:
        return text


def parse_set(items: Iterable[str] | None) -> dict[str, Any]:
    """`["a.b=1", "tag=x"]` -> {"a.b": 1, "tag": "x"} (`split_set`, then `parse_value`)."""
    return {key: parse_value(text) for key, text in split_set(items).items()}


def parse_typed(kind: Any, text: str, where: str) -> Any:
    """Command-line `text` as a value of annotation `kind` (ConfigError naming `where`):
    bool from 1/true/yes/on or 0/false/no/off, int, float, a tuple of ints from "64,64",
    None from none/null (or nothing) for `X | None`, else the text."""
    inner = _optional(kind)
    if inner is not None:
        return None if text.strip().lower() in NONE + ("",) else parse_typed(inner, text, where)
    if kind is bool:
        if text.lower() not in TRUE + FALSE:
            raise ConfigError(f"{where} must be a bool ({'/'.join(TRUE)} or {'/'.join(FALSE)}), got {text!r}")
        return text.lower() in TRUE
    try:
        if kind is int:
            return int(text)
        if kind is float:
            return float(text)
        if typing.get_origin(kind) is tuple:
            return tuple(int(x) for x in text.strip("[]() ").split(","))
    except ValueError:
        what = {int: "an integer", float: "a float"}.get(kind, "comma-separated integers, e.g. 64,64")
        raise ConfigError(f"{where} must be {what}, got {text!r}") from None
    return text


def resolve(cls: type, key: str) -> tuple[Any, list[str]]:
    """The annotation of the dotted `key` of config class `cls`, and the `Class.field` names
    along its path; an unknown key is a ConfigError listing the known ones."""
    kind: Any = None
    names: list[str] = []
    node: type | None = cls
    for part in key.split("."):
        if node is None:
            raise ConfigError(f"unknown key {key!r}: no field {part!r}")
        known = [f.name for f in dataclasses.fields(node)]
        if part not in known:
            raise ConfigError(f"unknown key {key!r}: no field {part!r} of {node.__name__} ({', '.join(known)})")
        kind = field_types(node)[part]
        names.append(f"{node.__name__}.{part}")
        node = config_class(kind)
    return kind, names


def apply_overrides(config: Any, overrides: Mapping[str, Any], labels: Mapping[str, str] | None = None) -> Any:
    """`config` with the dotted keys of `overrides` replaced, later keys winning.

    A config instance gives a new instance, built and checked again: each key must name a
    field (`learner.lr_actor`, `hierarchy.interval` on a config without a hierarchy), a
    string value is parsed by the field's annotation (`parse_typed`); an error names the
    key's label (`labels[key]`, default `--set key=value`). A plain dict gets a copy in which
    only the keys whose path it has are replaced, values as given (keys are never added)."""
    if not dataclasses.is_dataclass(config):
        out = json.loads(json.dumps(config))
        for key, value in overrides.items():
            set_path(out, key, value, create=False)
        return out
    label = {k: (labels or {}).get(k, f"--set {k}={v}") for k, v in overrides.items()}
    d = dataclasses.asdict(typing.cast(Any, config))
    paths = {}
    for key, value in overrides.items():
        try:
            kind, paths[key] = resolve(type(config), key)
            set_path(d, key, parse_typed(kind, value, paths[key][-1]) if isinstance(value, str) else value)
        except ConfigError as err:
            raise ConfigError(f"{label[key]}: {err}") from None
    try:
        return from_dict(type(config), d)
    except ConfigError as err:
        blamed = [k for k in reversed(list(paths)) if _blames(str(err), paths[k])]
        if not blamed:
            raise
        raise ConfigError(f"{label[blamed[0]]}: {in_flag_words(label[blamed[0]], str(err))}") from None


FIELD_MESSAGE = re.compile(r"(?P<field>\w+\.\w+) (?P<why>.+), got .+")


def in_flag_words(label: str, message: str) -> str:
    """A field's error as the user wrote it: after a flag (`--scale 0`), which names the
    value, without the config's own name for the field and the value again (`must be in [1,
    1000]`); after `--set key=value`, whose key is the field's, as it is."""
    m = FIELD_MESSAGE.fullmatch(message)
    return m["why"] if m and label.startswith("--") and not label.startswith("--set ") else message


def _blames(message: str, names: list[str]) -> bool:
    """Whether the validator's `message` is about one of the fields `names` ("Class.field ...")."""
    return any(message.startswith((name + " ", name + "=")) for name in names)


def set_path(d: dict, key: str, value: Any, create: bool = True) -> bool:
    """Set `d[a][b]` for the dotted key "a.b"; a missing (or None) level is made when
    `create`, else nothing is set. Reports whether it was."""
    *parents, last = key.split(".")
    node = d
    for part in parents:
        if create and node.get(part) is None:
            node[part] = {}
        if not isinstance(node.get(part), dict):
            return False
        node = node[part]
    if not create and last not in node:
        return False
    node[last] = value
    return True


def has_path(d: Mapping[str, Any], key: str) -> bool:
    """Whether the dotted key "a.b" names an entry `d[a][b]` (of any value)."""
    node: Any = d
    for part in key.split("."):
        if not isinstance(node, Mapping) or part not in node:
            return False
        node = node[part]
    return True


def dotted(values: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """Nested mappings as dotted keys: {"env": {"dt": 2}} -> {"env.dt": 2}."""
    out: dict[str, Any] = {}
    for key, value in values.items():
        if isinstance(value, Mapping):
            out.update(dotted(value, f"{prefix}{key}."))
        else:
            out[prefix + key] = value
    return out
