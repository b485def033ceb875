"""`python -m pipeline finals`: the final win rates of every finished run in the cache, per
configuration and seed, while the graph is still running (or after).

The figures stage needs every run of the profile; this reads whatever learner and reference
runs of the profile's graph (`--profile`, `--set` as for `reproduce`) are done under
results/cache/ (their DONE manifest), labels them from their spec.json as the report does, and
writes

    results/tables/finals.csv   one row per (algorithm, scale, obstacles, variant): seeds,
                                each seed's final rate, the mean and its Student-t 95% CI
    results/tables/finals.md    the same as a table

A learner's final rate is the mean of its last 3 evaluations (Table 1's rule); a reference has
one evaluation. Runs of different budgets are not mixed: `env_steps` (the budget of the
learner runs in the row) is part of the key. Runs the cache still holds from an earlier
configuration (a changed hyperparameter gives new keys) are not the profile's and are left out.

With `--tables` it also writes results/runs.parquet and references.parquet of those runs, so
`python -m pipeline figures` draws what is done so far (the figures stage replaces both with
the whole graph's tables when it runs).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Iterable

import pandas as pd

from . import stats
from .io import write_bytes, write_parquet
from .table import REFERENCES_FILE, RUNS_FILE, collect_tables

RUN_FUNCTIONS = ("train_learner", "evaluate_reference")
KEYS = ["algorithm", "scale", "obstacles", "variant", "env_steps"]


def finished_runs(results: Path, keys: Iterable[str] | None = None) -> list[Path]:
    """Run directories under results/cache with a DONE manifest whose run is a learner or a
    reference; with `keys`, only those runs (a profile's graph)."""
    wanted = None if keys is None else set(keys)
    out = []
    for done in sorted((results / "cache").glob("*/DONE")):
        if wanted is not None and done.parent.name not in wanted:
            continue
        spec = json.loads((done.parent / "spec.json").read_text())
        if spec["fn"].rsplit(":", 1)[-1] in RUN_FUNCTIONS:
            out.append(done.parent)
    return out


def profile_keys(profile: str, overrides: list[str] | None = None) -> list[str]:
    """The run keys of `profile`'s graph (what `reproduce --profile` would run)."""
    from pipeline.engine import build_plan
    from pipeline.engine.cli import load_stages
    from pipeline.engine.profiles import get_profile, parse_overrides

    return list(build_plan(load_stages(), get_profile(profile, parse_overrides(overrides or []))).runs)


def finals(results: Path, write_tables: bool = False, keys: Iterable[str] | None = None) -> pd.DataFrame:
    runs, refs = collect_tables(finished_runs(results, keys))
    if write_tables:
        write_parquet(results / RUNS_FILE, runs)
        write_parquet(results / REFERENCES_FILE, refs)
    rows = []
    if not runs.empty:
        budget = runs.groupby(["run_key"])["env_steps"].transform("max")
        scores = stats.final_scores(runs.assign(budget=budget), KEYS[:-1] + ["budget"])
        for key, part in scores.groupby(KEYS[:-1] + ["budget"], sort=True):
            rows.append(_row(dict(zip(KEYS, key)), part.sort_values("seed")))
    for key, part in refs.groupby(["algorithm", "scale", "obstacles"], sort=True):
        rows.append(_row({**dict(zip(KEYS[:3], key)), "variant": "reference", "env_steps": 0},
                         part.sort_values("seed").rename(columns={"win_rate": "score"})))
    return pd.DataFrame(rows, columns=KEYS + ["seeds", "per_seed", "mean", "ci95_low", "ci95_high"])


def _row(labels: dict, part: pd.DataFrame) -> dict:
    mean, low, high, n = stats.t_interval(part["score"].to_numpy())
    per_seed = " / ".join(f"{s}:{v:.2f}" for s, v in zip(part["seed"], part["score"]))
    return {**labels, "seeds": n, "per_seed": per_seed, "mean": mean, "ci95_low": low, "ci95_high": high}


def to_markdown(df: pd.DataFrame) -> str:
    lines = ["# Final win rates of the finished runs (`python -m pipeline finals`)", "",
             "Mean of each seed's last 3 evaluations (references: their one evaluation), "
             "Student-t 95% CI over seeds.", "",
             "| scale | obstacles | algorithm | variant | env steps | seeds (seed:rate) | mean [95% CI] |",
             "| --- | --- | --- | --- | --- | --- | --- |"]
    for r in df.itertuples():
        lines.append(f"| {r.scale}v{r.scale} | {'yes' if r.obstacles else 'no'} | {r.algorithm} | {r.variant} | "
                     f"{f'{r.env_steps:,}' if r.env_steps else '-'} | {r.per_seed} | {r.mean:.0%} [{r.ci95_low:.0%}, {r.ci95_high:.0%}] |")
    return "\n".join(lines) + "\n"


def add_graph_arguments(p: argparse.ArgumentParser) -> None:
    """--results, --profile and --set: which cache, and which graph's runs in it."""
    p.add_argument("--results", type=Path, default=Path("results"), help="the results folder (default: results)")
    p.add_argument("--profile", default="paper", help="whose runs (default paper)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="as for reproduce: the graph whose runs are read")


def graph_of(args: argparse.Namespace) -> tuple[Path, list[str]]:
    """(results folder, run keys of the graph) from `add_graph_arguments`' options."""
    results = Path(args.results)
    if not (results / "cache").is_dir():
        raise SystemExit(f"error: {results / 'cache'} does not exist: nothing has run yet")
    try:
        return results, profile_keys(args.profile, args.overrides)
    except ValueError as err:
        raise SystemExit(f"error: {err}") from None


def add_arguments(p: argparse.ArgumentParser) -> None:
    add_graph_arguments(p)
    p.add_argument("--tables", action="store_true",
                   help="also write results/runs.parquet and references.parquet of the finished runs")


def run(args: argparse.Namespace) -> int:
    results, keys = graph_of(args)
    df = finals(results, write_tables=args.tables, keys=keys).sort_values(["obstacles", "scale", "variant", "algorithm", "env_steps"], kind="stable")
    tables = results / "tables"
    write_bytes(tables / "finals.csv", df.to_csv(index=False, float_format="%.4f").encode())
    write_bytes(tables / "finals.md", to_markdown(df).encode())
    print(to_markdown(df), end="")
    return 0
