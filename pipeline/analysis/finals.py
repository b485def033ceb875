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

With `--tables --merge` the published tables are kept and the finished runs are added to
them (a run key already published is replaced by its rerun, which `--check` must first find
identical, or nothing is written): the paper profile does not fit one session on 2 cores, and
its cache does not outlive the session, so its runs are published a part at a time. The
finals table is then over the merged tables.

With `--check` it writes nothing and instead compares every finished run with the rows of
the same run key in the published tables (results/runs.parquet and references.parquet, or
those under `--against DIR`): a rerun on CPU must give every evaluation's numbers exactly.
It lists the runs that differ and exits 1 if any do; runs the tables do not hold yet (and
published runs not rerun yet) are counted, not errors. This is how a rerun of the profile is
checked before `--tables` replaces what was published. The command's options are in
`pipeline.cli.finals`.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Iterable

import pandas as pd

from pipeline.engine import build_plan, load_stages
from pipeline.engine.profiles import get_profile, parse_overrides
from pipeline.report.io import write_parquet
from pipeline.report.table import (
    METRICS,
    REFERENCES_FILE,
    RUNS_FILE,
    ReportError,
    collect_tables,
    empty_references,
    load_references,
    load_runs,
    merge_tables,
)
from pipeline.report.table1 import RATE_COLUMNS, learner_rates, reference_rates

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
    return list(build_plan(load_stages(), get_profile(profile, parse_overrides(overrides or []))).runs)


def finals(
    results: Path, write_tables: bool = False, keys: Iterable[str] | None = None, merge: bool = False
) -> pd.DataFrame:
    runs, refs = collect_tables(finished_runs(results, keys))
    if merge:
        report = compare_tables(runs, refs, results)
        differ = report[report["status"] == "differs"]
        if len(differ):
            raise ReportError(
                f"--merge: {len(differ)} finished run(s) differ from the published tables, "
                f"nothing written:\n{check_summary(report, results)}".rstrip()
            )
        published_refs = load_references(results)
        runs = merge_tables(load_runs(results), runs)
        refs = merge_tables(published_refs if published_refs is not None else empty_references(), refs, references=True)
    if write_tables:
        write_parquet(results / RUNS_FILE, runs)
        write_parquet(results / REFERENCES_FILE, refs)
    return final_rates(runs, refs)


def final_rates(runs: pd.DataFrame, refs: pd.DataFrame) -> pd.DataFrame:
    """One row per configuration (KEYS): its seeds' final rates, mean and 95% CI (Table 1's
    rates, with a learner run's budget among the keys)."""
    learners = pd.DataFrame(columns=KEYS + RATE_COLUMNS)
    if not runs.empty:
        budget = runs.groupby(["run_key"])["env_steps"].transform("max")
        learners = learner_rates(runs.assign(budget=budget), KEYS[:-1] + ["budget"])
    references = reference_rates(refs, KEYS[:3]).assign(variant="reference", env_steps=0)
    rows = learners.rename(columns={"budget": "env_steps"}).to_dict("records") + references.to_dict("records")
    return pd.DataFrame(rows, columns=KEYS + RATE_COLUMNS)


def check_against(results: Path, published: Path, keys: Iterable[str] | None = None) -> pd.DataFrame:
    """One row per finished run (learner or reference) of the cache: its labels and `status`,
    "identical" (every published evaluation of its run key equal, value for value), "differs"
    (with `detail`: the first column and env_steps that disagree) or "unpublished"."""
    return compare_tables(*collect_tables(finished_runs(results, keys)), published)


def compare_tables(runs: pd.DataFrame, refs: pd.DataFrame, published: Path) -> pd.DataFrame:
    """`check_against` for tables already collected."""
    published_runs = load_runs(published)
    published_refs = load_references(published)
    if published_refs is None:
        published_refs = refs.iloc[:0]
    rows = []
    for table, pub, grid in ((runs, published_runs, ["env_steps"]), (refs, published_refs, [])):
        index = ["run_key"] + (["variant"] if "variant" in table.columns else [])
        # a run shared by two stages is published once per stage: compare one copy
        pub = pub.drop_duplicates(index + grid)
        for key, mine in table.groupby(index, sort=True):
            key = key if isinstance(key, tuple) else (key,)
            theirs = pub[(pub[index] == pd.Series(key, index=index)).all(axis=1)]
            first = mine.iloc[0]
            row = {c: first[c] for c in ("stage", "algorithm", "scale", "obstacles", "seed", "run_key")}
            row["variant"] = first.get("variant", "reference")
            row["status"], row["detail"] = _compare(mine, theirs, grid)
            rows.append(row)
    return pd.DataFrame(
        rows, columns=["stage", "algorithm", "scale", "obstacles", "variant", "seed", "run_key", "status", "detail"]
    )


def _compare(mine: pd.DataFrame, theirs: pd.DataFrame, grid: list[str]) -> tuple[str, str]:
    if theirs.empty:
        return "unpublished", ""
    a = mine.sort_values(grid).reset_index(drop=True) if grid else mine.reset_index(drop=True)
    b = theirs.sort_values(grid).reset_index(drop=True) if grid else theirs.reset_index(drop=True)
    if grid and list(a["env_steps"]) != list(b["env_steps"]):
        return "differs", (
            f"evaluated at {len(a)} points up to {a['env_steps'].max():,} env steps, "
            f"published {len(b)} up to {b['env_steps'].max():,}"
        )
    for column in METRICS:
        unequal = (a[column].to_numpy() != b[column].to_numpy()).nonzero()[0]
        if len(unequal):
            i = unequal[0]
            at = f" at {a['env_steps'][i]:,} env steps" if grid else ""
            return "differs", f"{column}{at}: {a[column][i]!r}, published {b[column][i]!r}"
    return "identical", ""


def check_summary(report: pd.DataFrame, published: Path) -> str:
    counts = report["status"].value_counts()
    lines = [
        f"{len(report)} finished runs against {published}: {counts.get('identical', 0)} identical, "
        f"{counts.get('differs', 0)} differ, {counts.get('unpublished', 0)} not published"
    ]
    for r in report[report["status"] == "differs"].itertuples():
        lines.append(
            f"  differs: {r.stage}/{r.algorithm} {r.scale}v{r.scale}{' obstacles' if r.obstacles else ''} "
            f"{r.variant} seed {r.seed} ({r.run_key}): {r.detail}"
        )
    return "\n".join(lines) + "\n"


def to_markdown(df: pd.DataFrame) -> str:
    lines = [
        "# Final win rates of the finished runs (`python -m pipeline finals`)",
        "",
        "Mean of each seed's last 3 evaluations (references: their one evaluation), Student-t 95% CI over seeds.",
        "",
        "| scale | obstacles | algorithm | variant | env steps | seeds (seed:rate) | mean [95% CI] |",
        "| --- | --- | --- | --- | --- | --- | --- |",
    ]
    for r in df.itertuples():
        lines.append(
            f"| {r.scale}v{r.scale} | {'yes' if r.obstacles else 'no'} | {r.algorithm} | {r.variant} | "
            f"{f'{r.env_steps:,}' if r.env_steps else '-'} | {r.per_seed} | {r.mean:.0%} [{r.ci95_low:.0%}, {r.ci95_high:.0%}] |"
        )
    return "\n".join(lines) + "\n"
