"""What a stage declares: runs (`RunSpec`) and the stage itself (`Stage`).

A run is a pure function call `fn(config, seed, ctx)` named by an importable dotted path, so
a spec pickles to a local worker process or a Ray worker unchanged. Its cache key is a hash
of everything that determines its outputs:

    key = sha256(canonical JSON of {fn, config, seed, {input name: input key}, code_version})[:16]

The stage and run names are labels, not part of the key: two stages that declare the same
call (h-MADDPG, n = 5, no obstacles, seed 0) get one key and the run is computed once.
Upstream runs are consumed by value (`inputs` holds their specs), so changing a value in an
upstream config changes the key of every run downstream of it.
"""

from __future__ import annotations

import hashlib
import importlib
import json
import re
from dataclasses import dataclass, field
from pathlib import Path
from types import ModuleType
from typing import TYPE_CHECKING, Any, Callable

from pipeline.engine.walltime import host

if TYPE_CHECKING:  # pragma: no cover
    from pipeline.engine.profiles import Profile

DEFAULT_REGISTRY = "stages"  # the module whose ALL lists the paper's stages
KEY_LENGTH = 16  # hex digits of the sha256 kept in a key (64 bits)
_FN_PATH = re.compile(r"^[A-Za-z_][\w.]*:[A-Za-z_][\w.]*$")
_NAME = re.compile(r"^[A-Za-z0-9_][A-Za-z0-9_.=+-]*$")


def canonical_json(obj: Any) -> str:
    """The one JSON text of `obj` that the key hashes: sorted keys, no whitespace, no NaN."""
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), allow_nan=False, ensure_ascii=True)


def _jsonable(config: Any, where: str) -> Any:
    try:
        text = canonical_json(config)
    except (TypeError, ValueError) as err:
        raise ValueError(
            f"{where}: the config must be plain JSON (dicts, lists, str, int, finite float, bool, None): {err}"
        ) from None
    return json.loads(text)


def resolve(fn_path: str) -> Callable:
    """Import `module:attr` (attr may be dotted) and return the callable it names."""
    module_name, _, attr = fn_path.partition(":")
    try:
        obj: Any = importlib.import_module(module_name)
    except ImportError as err:
        raise ValueError(f"run function {fn_path!r}: cannot import module {module_name!r}: {err}") from err
    for part in attr.split("."):
        if not hasattr(obj, part):
            raise ValueError(f"run function {fn_path!r}: module {module_name!r} has no attribute {attr!r}")
        obj = getattr(obj, part)
    if not callable(obj):
        raise ValueError(f"run function {fn_path!r} is not callable")
    return obj


@dataclass(frozen=True, eq=False)
class RunSpec:
    """One run: `fn(config, seed, ctx)`, its upstream runs and a code version.

    stage, name   labels: where the run shows up in progress and `status` (results/runs/...)
    fn            "package.module:function", importable in every worker
    config        the resolved configuration (JSON; tuples become lists)
    seed          the run's seed (a plain int)
    inputs        upstream runs it consumes, by the name the run looks them up with
    code_version  bump it when the code behind `fn` changes what it writes
    """

    stage: str
    name: str
    fn: str
    config: dict
    seed: int = 0
    inputs: dict[str, "RunSpec"] = field(default_factory=dict)
    code_version: str = "1"

    def __post_init__(self) -> None:
        where = f"run {self.stage}/{self.name}"
        for label, value in (("stage", self.stage), ("name", self.name)):
            if not isinstance(value, str) or not _NAME.match(value):
                raise ValueError(
                    f"{where}: {label} {value!r} must be a non-empty name of letters, digits "
                    f"and _ . = + - (it becomes a path)"
                )
        if not isinstance(self.fn, str) or not _FN_PATH.match(self.fn):
            raise ValueError(f"{where}: fn {self.fn!r} must be an importable path 'package.module:function'")
        if not isinstance(self.config, dict):
            raise ValueError(f"{where}: config must be a dict, got {type(self.config).__name__}")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int):
            raise ValueError(f"{where}: seed must be an int, got {self.seed!r}")
        if not isinstance(self.code_version, str) or not self.code_version:
            raise ValueError(f"{where}: code_version must be a non-empty string")
        for input_name, spec in self.inputs.items():
            if not isinstance(spec, RunSpec):
                raise ValueError(f"{where}: input {input_name!r} must be a RunSpec, got {type(spec).__name__}")
            if not _NAME.match(input_name):
                raise ValueError(f"{where}: input name {input_name!r} must be a plain name")
        object.__setattr__(self, "config", _jsonable(self.config, where))
        object.__setattr__(self, "inputs", dict(sorted(self.inputs.items())))
        object.__setattr__(self, "_key", self._compute_key())

    def _compute_key(self) -> str:
        identity = {
            "fn": self.fn,
            "config": self.config,
            "seed": self.seed,
            "inputs": {name: spec.key() for name, spec in self.inputs.items()},
            "code_version": self.code_version,
        }
        return hashlib.sha256(canonical_json(identity).encode()).hexdigest()[:KEY_LENGTH]

    def key(self) -> str:
        """The content address of the run's outputs (results/cache/<key>/)."""
        return self._key  # type: ignore[attr-defined]

    @property
    def label(self) -> str:
        return f"{self.stage}/{self.name}"

    def to_json(self) -> dict:
        """What spec.json records (besides the command): enough to read the run without code,
        and the host that prepares it (the worker's, which writes spec.json: `walltime.host`),
        whose CPU decides the last bits of its numbers. Not part of the key."""
        return {
            "key": self.key(),
            "stage": self.stage,
            "name": self.name,
            "fn": self.fn,
            "config": self.config,
            "seed": self.seed,
            "code_version": self.code_version,
            "inputs": {name: spec.key() for name, spec in self.inputs.items()},
            "host": host(),
        }

    def __eq__(self, other: object) -> bool:
        return isinstance(other, RunSpec) and other.key() == self.key()

    def __hash__(self) -> int:
        return hash(self.key())

    def __repr__(self) -> str:
        return f"RunSpec({self.label}, key={self.key()})"


class NotPublished(Exception):
    """An after hook leaves its stage's published files as they are (some run they need is
    not done): an error of an uncut `reproduce`, a note of one cut by `--runs`, whose runs
    are a part of the graph."""


@dataclass(frozen=True)
class StageContext:
    """What a stage's `after` hook gets: its own runs, all done, and where results go."""

    results: Path
    profile: "Profile"
    runs: list[tuple[RunSpec, Path]]  # (spec, run directory) in declaration order


@dataclass(frozen=True)
class Stage:
    """A stage: a name, a code version and a pure declaration of its runs.

    runs(profile) -> list[RunSpec]
        the grid of configs x seeds, built with `profile.apply(base)` and `profile.seeds`;
        upstream runs go into each spec's `inputs` (call the upstream stage's helpers to build
        them, so both sides agree on one key). Must not touch the disk.
    after(ctx: StageContext) -> None, optional
        runs in the driver once every run of the stage is done: cheap work that reads the
        runs' directories (publish a figure, gather a table). It runs on every reproduce,
        so anything expensive belongs in a run instead. One that must leave what the stage
        published as it is raises `NotPublished` with the reason; one that published a part
        returns a one-line note saying what it left (the log shows it), else None.
    plans_after
        the stages whose published files `runs` reads (cross-play reads the policies that
        the policies stage's after hook writes): where one of them is in the same command,
        the engine plans this stage only once that one has finished, as Snakemake
        re-plans after a checkpoint, so one command plays what it published.
    """

    name: str
    code_version: str
    runs: Callable[["Profile"], list[RunSpec]]
    after: Callable[[StageContext], str | None] | None = None
    doc: str = ""
    plans_after: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not _NAME.match(self.name):
            raise ValueError(f"stage name {self.name!r} must be a plain name")
        if not callable(self.runs):
            raise ValueError(f"stage {self.name}: runs must be callable (profile -> list[RunSpec])")
        if self.after is not None and not callable(self.after):
            raise ValueError(f"stage {self.name}: after must be callable or None")
        if not isinstance(self.plans_after, tuple) or not all(isinstance(n, str) for n in self.plans_after):
            raise ValueError(f"stage {self.name}: plans_after must be a tuple of stage names")

    def run(self, name: str, fn: str, config: dict, seed: int = 0, inputs: dict[str, RunSpec] | None = None) -> RunSpec:
        """A RunSpec labelled with this stage and carrying its code version.

        A stage that needs a run another stage owns (the sweep's n = 5 is train_high's
        run) builds it with the owner's helper, so both get the same key: one run."""
        return RunSpec(
            stage=self.name,
            name=name,
            fn=fn,
            config=config,
            seed=seed,
            inputs=dict(inputs or {}),
            code_version=self.code_version,
        )


def load_stages(module_name: str = DEFAULT_REGISTRY) -> list[Stage]:
    """The stage registry: `<module>.ALL`, a list of Stage objects or modules exposing STAGE."""
    try:
        module = importlib.import_module(module_name)
    except ModuleNotFoundError as err:
        if err.name and module_name.startswith(err.name):
            raise ValueError(f"no stage registry: cannot import {module_name!r}") from None
        raise
    registry = getattr(module, "ALL", None)
    if registry is None:
        raise ValueError(
            f"no stage registry: {module_name} must define ALL = [...] (the stages in order, e.g. stages/__init__.py)"
        )
    stages = []
    for item in registry:
        stage = getattr(item, "STAGE", None) if isinstance(item, ModuleType) else item
        if not isinstance(stage, Stage):
            raise ValueError(f"{module_name}.ALL: {item!r} is neither a Stage nor a module exposing STAGE")
        stages.append(stage)
    return stages
