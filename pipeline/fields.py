"""Config fields that carry their own bounds, checked in one place.

Every config dataclass of the project (the scenario, the learners, the hierarchy, the
pretraining, the training loop) declares each field's range beside its default:

    lr_actor: float = bounded(4e-4, gt=0, le=1)
    reward: str = bounded("agent", choices=("agent", "team"))

and calls `check_fields(self)` first thing in `__post_init__`, so a bad value is refused on
construction, before anything is written, by an error that names the class and the field.
`@strict_init` makes an unknown field (or too many positional arguments) a `ConfigError` that
names it, instead of the dataclass's bare TypeError. The bounds live in the fields' metadata,
which `dataclasses.asdict` ignores: the config dicts, and with them the run keys, are unchanged.

Types come from the annotation: int (bool refused), float (int accepted, non-finite refused),
bool, str, `tuple[int, ...]` and `X | None` of these. Annotations of other dataclasses are
left to that class's own checks.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from dataclasses import dataclass, field
from typing import Any, Iterable

from .errors import ConfigError

_KEY = "bounds"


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
        return not ((self.gt is not None and not value > self.gt) or (self.ge is not None and not value >= self.ge)
                    or (self.lt is not None and not value < self.lt) or (self.le is not None and not value <= self.le))


def bounded(default: Any = dataclasses.MISSING, *, gt: float | None = None, ge: float | None = None,
            lt: float | None = None, le: float | None = None, choices: Iterable | None = None,
            default_factory: Any = dataclasses.MISSING) -> Any:
    """A dataclass field whose value must satisfy the bounds (each element, for a tuple)."""
    bounds = Bounds(gt, ge, lt, le, None if choices is None else tuple(choices))
    if default_factory is not dataclasses.MISSING:
        return field(default_factory=default_factory, metadata={_KEY: bounds})
    return field(default=default, metadata={_KEY: bounds})


def bounds_of(cls: type, name: str) -> Bounds | None:
    """The declared bounds of field `name` of the dataclass `cls` (None when it has none)."""
    for f in dataclasses.fields(cls):
        if f.name == name:
            return f.metadata.get(_KEY)
    raise KeyError(name)


def _type_error(value: Any, kind: str) -> str | None:
    """Why `value` is not of annotation `kind`, or None when it is (or `kind` is not ours)."""
    kind = kind.replace(" ", "")
    if kind.endswith("|None"):
        return None if value is None else _type_error(value, kind[: -len("|None")])
    if kind == "bool":
        return None if isinstance(value, bool) else "must be a bool"
    if kind == "int":
        return None if isinstance(value, int) and not isinstance(value, bool) else "must be an integer"
    if kind == "float":
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            return "must be a number"
        return None if math.isfinite(value) else "must be a finite number"
    if kind == "str":
        return None if isinstance(value, str) else "must be a string"
    if kind.startswith("tuple["):
        if not isinstance(value, (tuple, list)) or not value:
            return "must be a non-empty sequence"
        inner = kind[len("tuple["):-1].split(",")[0]
        bad = [v for v in value if _type_error(v, inner) is not None]
        return None if not bad else f"must hold only {inner} values (got {bad[0]!r})"
    return None


def check_fields(obj: Any) -> None:
    """Check every field of the dataclass instance `obj` against its type and declared bounds;
    raise ConfigError("Class.field must be ..., got value") on the first that fails."""
    cls = type(obj).__name__
    for f in dataclasses.fields(obj):
        value = getattr(obj, f.name)
        why = _type_error(value, f.type) if isinstance(f.type, str) else None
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
    init = cls.__init__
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


def from_mapping(cls: type, values: Any) -> Any:
    """`cls(**values)` for a mapping from JSON or the command line, naming any unknown key."""
    if not isinstance(values, dict):
        raise ConfigError(f"{cls.__name__}: expected a mapping of fields, got {type(values).__name__}")
    return cls(**values)
