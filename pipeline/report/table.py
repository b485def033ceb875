"""The tidy tables the report reads: `results/runs.parquet` and `results/references.parquet`.

runs.parquet -- one row per learner run and evaluation point:

    column       dtype    meaning
    stage        str      the stage that declared the run (train_high, baselines, ...)
    algorithm    str      hmaddpg | maddpg | iddpg
    scale        int64    UAVs per team (3, 5, 10)
    obstacles    bool     obstacle discs on
    variant      str      default | no_action_mask | no_death_mask | concat_obs | interval_<n>
                          (any lower-case name is accepted; the figures know these)
    seed         int64    the run's training seed
    env_steps    int64    the evaluation's point on the run's grid: k * eval_every, or the
                          budget for the last one (see `grid_steps`)
    win_rate     float64  red wins / evaluation episodes, in [0, 1]
    draw_rate    float64  in [0, 1]; win + draw + loss = 1
    loss_rate    float64  in [0, 1]
    mean_return  float64  mean per-UAV extrinsic return of an evaluation episode
    kills        float64  mean blue UAVs destroyed per episode
    losses       float64  mean red UAVs destroyed per episode
    run_key      str      the run's cache key (results/cache/<run_key>/)

Which stage fills which rows (DESIGN.md section 7): train_high -> hmaddpg default without
obstacles; baselines -> maddpg and iddpg default without obstacles; obstacles -> all three
default with obstacles; ablations -> hmaddpg no_action_mask, no_death_mask, concat_obs
without obstacles; interval_sweep -> hmaddpg interval_<n> for n != 5 without obstacles (its
n = 5 run is train_high's run: the report reads variant "default" of hmaddpg as interval_5,
an explicit "interval_5" is accepted too).

references.parquet -- the macro reference policies, one row per (algorithm, scale,
obstacles, seed), kept apart from the learner table because they have no learning curve
(no env_steps) and no variant: the columns of runs.parquet without variant and env_steps,
with algorithm in expert | random. The file is optional: without it the figures draw no
reference lines and Table 1's expert/random rows stay empty.

`collect(run_dirs)` builds both tables from finished run directories and writes them; the
per-run facts it needs (`RunLabels`) come from each run's spec.json by `labels_from_spec`,
or from the stage code, which may pass them explicitly.
"""

from __future__ import annotations

import json
import math
import os
import re
from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import Any, Iterable, Mapping

import numpy as np
import pandas as pd

from pipeline.report.io import write_parquet

RUNS_FILE = "runs.parquet"
REFERENCES_FILE = "references.parquet"
METRICS_FILES = ("metrics.parquet", "eval.parquet")  # first found in a run directory wins
SPEC_FILE = "spec.json"

ALGORITHMS = ("hmaddpg", "maddpg", "iddpg")
REFERENCE_POLICIES = ("expert", "random")
DEFAULT_INTERVAL = 5  # the macro interval of the "default" h-MADDPG runs (DESIGN.md 5)
METRICS = ("win_rate", "draw_rate", "loss_rate", "mean_return", "kills", "losses")
RATES = ("win_rate", "draw_rate", "loss_rate")

RUN_COLUMNS: dict[str, str] = {
    "stage": "str",
    "algorithm": "str",
    "scale": "int64",
    "obstacles": "bool",
    "variant": "str",
    "seed": "int64",
    "env_steps": "int64",
    **{m: "float64" for m in METRICS},
    "run_key": "str",
}
REFERENCE_COLUMNS: dict[str, str] = {k: v for k, v in RUN_COLUMNS.items() if k not in ("variant", "env_steps")}
RUN_IDENTITY = ("algorithm", "scale", "obstacles", "variant", "seed", "env_steps")
REFERENCE_IDENTITY = ("algorithm", "scale", "obstacles", "seed")

_VARIANT = re.compile(r"^[a-z][a-z0-9_]*$")
_INTERVAL = re.compile(r"^interval_(\d+)$")
SUM_TOLERANCE = 1e-6


class SchemaError(ValueError):
    """A table does not have the schema above; the message names the column and the value."""


class ReportError(Exception):
    """results/ cannot be read (a missing or corrupt table); the message says what to do."""


def interval_of(variant: str) -> int | None:
    """The macro interval a variant stands for: interval_<n> -> n, default -> 5, else None."""
    if variant == "default":
        return DEFAULT_INTERVAL
    m = _INTERVAL.match(variant)
    return int(m.group(1)) if m else None


# ---- validation -------------------------------------------------------------------------


def validate(df: pd.DataFrame) -> pd.DataFrame:
    """Check the runs table and return it with exactly the schema's dtypes (extra columns
    are kept as they are). Raises SchemaError naming the first missing column or bad value."""
    return _validate(df, RUN_COLUMNS, ALGORITHMS, RUN_IDENTITY, "runs table")


def validate_references(df: pd.DataFrame) -> pd.DataFrame:
    """The same for the references table (algorithm in expert, random)."""
    return _validate(df, REFERENCE_COLUMNS, REFERENCE_POLICIES, REFERENCE_IDENTITY, "references table")


def _validate(
    df: pd.DataFrame, columns: Mapping[str, str], algorithms: tuple[str, ...], identity: tuple[str, ...], what: str
) -> pd.DataFrame:
    if not isinstance(df, pd.DataFrame):
        raise SchemaError(f"{what}: expected a pandas DataFrame, got {type(df).__name__}")
    missing = [c for c in columns if c not in df.columns]
    if missing:
        raise SchemaError(
            f"{what}: missing column {missing[0]!r}"
            + (f" (and {', '.join(map(repr, missing[1:]))})" if len(missing) > 1 else "")
            + f"; the schema is {', '.join(columns)}"
        )
    out = df.reset_index(drop=True).copy()

    def bad(col: str, row: int, why: str):
        raise SchemaError(f"{what}: column {col!r}, row {row}: bad value {out[col].iloc[row]!r} ({why})")

    for col, dtype in columns.items():
        values = out[col]
        if dtype == "str":
            for i, v in enumerate(values):
                if not isinstance(v, str) or not v:
                    bad(col, i, "expected a non-empty string")
            out[col] = values.astype(object)
        elif dtype == "bool":
            for i, v in enumerate(values):
                if not isinstance(v, (bool, np.bool_)):
                    bad(col, i, "expected True or False")
            out[col] = values.astype(bool)
        elif dtype == "int64":
            for i, v in enumerate(values):
                if (
                    isinstance(v, (bool, np.bool_))
                    or not isinstance(v, (int, np.integer, float, np.floating))
                    or not math.isfinite(v)
                    or v != int(v)
                    or v < 0
                ):
                    bad(col, i, "expected a whole number >= 0")
            out[col] = values.astype(np.int64)
        else:
            arr = pd.to_numeric(values, errors="coerce").to_numpy(np.float64)
            for row in np.flatnonzero(~np.isfinite(arr)):
                bad(col, int(row), "expected a finite number")
            out[col] = arr
    for i, a in enumerate(out["algorithm"]):
        if a not in algorithms:
            bad("algorithm", i, f"expected one of {', '.join(algorithms)}")
    for i, s in enumerate(out["scale"]):
        if s < 1:
            bad("scale", i, "expected UAVs per team >= 1")
    if "variant" in columns:
        for i, v in enumerate(out["variant"]):
            if not _VARIANT.match(v) or (v.startswith("interval_") and not interval_of(v)):
                bad(
                    "variant",
                    i,
                    "expected a lower-case name such as default, no_action_mask, "
                    "no_death_mask, concat_obs or interval_<n> with n >= 1",
                )
    for col in RATES:
        arr = out[col].to_numpy()
        for row in np.flatnonzero((arr < 0) | (arr > 1)):
            bad(col, int(row), "a rate must lie in [0, 1]")
    total = out[list(RATES)].sum(axis=1).to_numpy()
    for row in np.flatnonzero(np.abs(total - 1) > SUM_TOLERANCE):
        bad("win_rate", int(row), f"win_rate + draw_rate + loss_rate = {total[row]:.6g}, not 1")
    for col in ("kills", "losses"):
        arr = out[col].to_numpy()
        for row in np.flatnonzero(arr < 0):
            bad(col, int(row), "a count must be >= 0")
    dup = out.duplicated(list(identity), keep="first").to_numpy()
    if dup.any():
        i = int(np.flatnonzero(dup)[0])
        key = ", ".join(f"{k}={out[k].iloc[i]!r}" for k in identity)
        raise SchemaError(
            f"{what}: row {i} repeats an earlier row's {key} "
            f"(two runs claim the same configuration, seed and evaluation point)"
        )
    return out


def empty_runs() -> pd.DataFrame:
    return validate(pd.DataFrame({c: pd.Series(dtype=object if d == "str" else d) for c, d in RUN_COLUMNS.items()}))


def empty_references() -> pd.DataFrame:
    return validate_references(
        pd.DataFrame({c: pd.Series(dtype=object if d == "str" else d) for c, d in REFERENCE_COLUMNS.items()})
    )


# ---- what the report needs to know about a run -------------------------------------------


@dataclass(frozen=True)
class RunLabels:
    """The labels of one run's rows (the columns that are not metrics).

    algorithm   hmaddpg | maddpg | iddpg, or expert | random for a reference run
    variant     "default" unless the run is an ablation or a sweep point (table doc above)
    """

    stage: str
    algorithm: str
    scale: int
    obstacles: bool
    seed: int
    run_key: str
    variant: str = "default"


def labels_from_spec(spec: Mapping[str, Any]) -> RunLabels:
    """The adapter from a run's spec.json (pipeline.engine.spec.RunSpec.to_json) to its labels.

    stage, seed and run_key are spec["stage"], spec["seed"], spec["key"]. From spec["config"],
    taking the shallowest occurrence of a key in the nested dicts:
      algorithm  "algo", "algorithm" or "policy"
      scale      "n_per_team" or "scale"
      obstacles  "obstacles"
      variant    "variant" if the config names one; else derived from the switches that
                 differ from the default: action_mask false -> no_action_mask, death_mask
                 false -> no_death_mask, state_mode "concat" -> concat_obs, "interval" or
                 "macro_interval" != 5 -> interval_<n>; none of them -> default.
    A run that needs anything else passes RunLabels to `collect` itself.
    """
    config = spec.get("config") or {}
    where = f"spec of run {spec.get('key', '?')}"
    algorithm = _find(config, ("algo", "algorithm", "policy"), where)
    scale = _find(config, ("n_per_team", "scale"), where)
    obstacles = _find(config, ("obstacles",), where)
    variant = _find(config, ("variant",), where, required=False)
    if variant is None:
        changed = []
        if _find(config, ("action_mask",), where, required=False) is False:
            changed.append("no_action_mask")
        if _find(config, ("death_mask",), where, required=False) is False:
            changed.append("no_death_mask")
        if _find(config, ("state_mode",), where, required=False) == "concat":
            changed.append("concat_obs")
        interval = _find(config, ("interval", "macro_interval"), where, required=False)
        if interval is not None and int(interval) != DEFAULT_INTERVAL:
            changed.append(f"interval_{int(interval)}")
        if len(changed) > 1:
            raise ValueError(
                f"{where}: the config changes {', '.join(changed)} at once; "
                f"pass RunLabels with a variant name to collect()"
            )
        variant = changed[0] if changed else "default"
    return RunLabels(
        stage=str(spec["stage"]),
        algorithm=str(algorithm),
        scale=int(scale),
        obstacles=bool(obstacles),
        seed=int(spec["seed"]),
        run_key=str(spec["key"]),
        variant=str(variant),
    )


def _find(config: Mapping[str, Any], names: tuple[str, ...], where: str, required: bool = True) -> Any:
    """Breadth-first: the value of the first of `names` at the shallowest depth of `config`."""
    level = [config]
    while level:
        for name in names:
            for d in level:
                if name in d:
                    return d[name]
        level = [v for d in level for v in d.values() if isinstance(v, Mapping)]
    if required:
        raise ValueError(f"{where}: the config has none of the keys {', '.join(names)}")
    return None


def read_metrics(run_dir: str | os.PathLike) -> pd.DataFrame:
    """A run's own evaluation table: metrics.parquet, or the training loop's eval.parquet."""
    run_dir = Path(run_dir)
    for name in METRICS_FILES:
        if (run_dir / name).exists():
            return pd.read_parquet(run_dir / name)
    raise FileNotFoundError(f"run {run_dir}: none of {', '.join(METRICS_FILES)} exists")


# ---- collecting ------------------------------------------------------------------------


def collect_tables(
    run_dirs: Iterable[str | os.PathLike | tuple[str | os.PathLike, RunLabels | Mapping]],
) -> tuple[pd.DataFrame, pd.DataFrame]:
    """(runs, references) from run directories, validated and sorted.

    Each item is a run directory (labels from its spec.json by `labels_from_spec`) or a
    (directory, RunLabels or a mapping of its fields) pair. A learner run contributes every
    row of its metrics table (env_steps required); a reference run (algorithm expert or
    random) exactly one row. The same run listed twice (a run shared by two stages) counts once.
    """
    runs: list[pd.DataFrame] = []
    refs: list[pd.DataFrame] = []
    seen: set[tuple[str, str]] = set()
    for item in run_dirs:
        run_dir, labels = item if isinstance(item, tuple) else (item, None)
        run_dir = Path(run_dir)
        config = None
        if labels is None:
            spec_path = run_dir / SPEC_FILE
            try:
                spec = json.loads(spec_path.read_text())
                labels = labels_from_spec(spec)
            except (OSError, ValueError) as err:
                raise ValueError(f"run {run_dir}: cannot label it from {SPEC_FILE}: {err}") from None
            config = spec.get("config")
        elif isinstance(labels, Mapping):
            labels = RunLabels(**labels)
        if (labels.run_key, labels.variant) in seen:
            continue
        seen.add((labels.run_key, labels.variant))
        metrics = read_metrics(run_dir)
        if config is not None and "env_steps" in metrics.columns:
            metrics = metrics.assign(env_steps=grid_steps(metrics["env_steps"], config))
        is_ref = labels.algorithm in REFERENCE_POLICIES
        needed = METRICS if is_ref else ("env_steps",) + METRICS
        absent = [c for c in needed if c not in metrics.columns]
        if absent:
            raise SchemaError(f"run {run_dir}: its metrics table has no column {absent[0]!r}")
        if is_ref and len(metrics) != 1:
            raise SchemaError(f"reference run {run_dir}: expected one row of metrics, got {len(metrics)}")
        part = metrics[list(needed)].copy()
        tags = asdict(labels)
        for name in [f.name for f in fields(RunLabels)]:
            if is_ref and name == "variant":
                continue
            part[name] = tags[name]
        (refs if is_ref else runs).append(part)
    runs_df = _tidy(runs, RUN_COLUMNS, validate, empty_runs)
    refs_df = _tidy(refs, REFERENCE_COLUMNS, validate_references, empty_references)
    return runs_df, refs_df


def grid_steps(env_steps: pd.Series, config: Mapping[str, Any]) -> pd.Series:
    """The evaluation grid point of each evaluation of a run whose config has `eval_every` and
    `steps` (a TrainConfig); other runs' env_steps are returned unchanged.

    The training loop evaluates at the first batched step at or past k * eval_every, so the
    env_steps it records run up to one batched step past the grid point (64 arena-steps, or
    64 macro intervals for h-MADDPG, whose arenas take a seed-dependent number of primitive
    steps). Seeds are averaged at equal env_steps, so their evaluations are put back on the
    grid: floor(env_steps / eval_every) * eval_every, and the final one at the budget `steps`.
    """
    every, budget = config.get("eval_every"), config.get("steps")
    if not isinstance(every, int) or not isinstance(budget, int) or every < 1:
        return env_steps
    actual = env_steps.to_numpy(np.int64)
    snapped = np.where(actual >= budget, budget, actual // every * every)
    if len(np.unique(snapped)) != len(snapped):
        raise SchemaError(f"two evaluations of one run fall on one grid point ({list(actual)}, eval_every {every})")
    return pd.Series(snapped, index=env_steps.index)


def _tidy(parts: list[pd.DataFrame], columns: Mapping[str, str], check, empty) -> pd.DataFrame:
    if not parts:
        return empty()
    df = pd.concat(parts, ignore_index=True)[list(columns)]
    df = check(df)
    order = [c for c in ("stage", "algorithm", "scale", "obstacles", "variant", "seed", "env_steps") if c in columns]
    return df.sort_values(order, kind="stable").reset_index(drop=True)


def merge_tables(published: pd.DataFrame, fresh: pd.DataFrame, references: bool = False) -> pd.DataFrame:
    """`fresh` plus the rows of `published` whose run key `fresh` does not hold, validated and
    sorted as `collect_tables` sorts: how runs finished in different caches (sessions) add up
    to one table."""
    kept = published[~published["run_key"].isin(set(fresh["run_key"]))]
    columns, check, empty = (
        (REFERENCE_COLUMNS, validate_references, empty_references)
        if references
        else (RUN_COLUMNS, validate, empty_runs)
    )
    return _tidy([part for part in (kept, fresh) if not part.empty], columns, check, empty)


def collect(run_dirs: Iterable, results: str | os.PathLike | None = "results") -> pd.DataFrame:
    """Build the tables from `run_dirs` (see `collect_tables`) and, unless `results` is None,
    write results/runs.parquet and results/references.parquet atomically. Call it once with
    every run the figures use: both files are replaced. Returns the runs table."""
    runs, refs = collect_tables(run_dirs)
    if results is not None:
        write_parquet(Path(results) / RUNS_FILE, runs)
        write_parquet(Path(results) / REFERENCES_FILE, refs)
    return runs


# ---- loading ---------------------------------------------------------------------------


def load_runs(results: str | os.PathLike = "results") -> pd.DataFrame:
    """results/runs.parquet, validated. ReportError when it is missing, unreadable or invalid."""
    path = Path(results) / RUNS_FILE
    if not path.exists():
        raise ReportError(f"{path} does not exist: run `python -m pipeline reproduce` first (or pass --results DIR)")
    return _load(path, validate)


def load_references(results: str | os.PathLike = "results") -> pd.DataFrame | None:
    """results/references.parquet validated, or None when there is none (not an error)."""
    path = Path(results) / REFERENCES_FILE
    return _load(path, validate_references) if path.exists() else None


def _load(path: Path, check) -> pd.DataFrame:
    try:
        df = pd.read_parquet(path)
    except Exception as err:  # pyarrow raises several types for a damaged file
        raise ReportError(
            f"{path} is corrupt ({type(err).__name__}: {err}); rebuild it with `python -m pipeline reproduce`"
        ) from None
    try:
        return check(df)
    except SchemaError as err:
        raise ReportError(f"{path}: {err}") from None
