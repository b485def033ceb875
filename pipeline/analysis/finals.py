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

Bit for bit holds only on one kind of CPU (docs/pipeline.md). Where runs differ, `--check` also
gives a verdict per cell (KEYS: algorithm, scale, obstacles, variant, env_steps), `verdicts`:
the final rates of the cell's rerun seeds against those of its published seeds, by the
equivalence test of `pipeline.report.stats.equivalence` (TOST over seeds, margin and level
printed, with its power at the seed counts in hand): "agrees within 0.10", "differs" or "too
few seeds to tell". It says whether the replication holds on this host (each run's spec.json
names it); `--merge` still takes only runs identical bit for bit.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Iterable

import pandas as pd

from pipeline.engine import build_plan, load_stages
from pipeline.engine.profiles import get_profile, parse_overrides
from pipeline.report import stats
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
        learners = learner_rates(_budgeted(runs), KEYS[:-1] + ["budget"])
    references = reference_rates(refs, KEYS[:3]).assign(variant="reference", env_steps=0)
    rows = learners.rename(columns={"budget": "env_steps"}).to_dict("records") + references.to_dict("records")
    return pd.DataFrame(rows, columns=KEYS + RATE_COLUMNS)


def _budgeted(runs: pd.DataFrame) -> pd.DataFrame:
    """The learner rows with their run's budget (its last evaluation's env steps), a key of
    the finals: runs of different budgets are not mixed."""
    return runs.assign(budget=runs.groupby(["run_key"])["env_steps"].transform("max"))


def seed_scores(runs: pd.DataFrame, refs: pd.DataFrame) -> pd.DataFrame:
    """KEYS + seed, run_key, score: one row per run, its final rate (`final_rates`' rule); a
    run a table holds once per stage that declares it counts once per cell."""
    columns = KEYS + ["seed", "run_key", "score"]
    learners = pd.DataFrame(columns=columns)
    if not runs.empty:
        runs = runs.drop_duplicates(["run_key", "variant", "env_steps"])
        scores = stats.final_scores(_budgeted(runs), KEYS[:-1] + ["budget", "run_key"])
        learners = scores.rename(columns={"budget": "env_steps"})
    references = (
        refs.drop_duplicates("run_key").rename(columns={"win_rate": "score"}).assign(variant="reference", env_steps=0)
    )
    return pd.concat([learners[columns], references[columns]], ignore_index=True)


VERDICTS = {"agrees": "agrees within {margin:.2f}", "differs": "differs", "too few seeds": "too few seeds to tell"}
VERDICT_COLUMNS = KEYS + [
    "rerun_seeds",
    "published_seeds",
    "rerun_mean",
    "published_mean",
    "difference",
    "ci_low",
    "ci_high",
    "p_equivalent",
    "p_different",
    "power",
    "verdict",
]


def verdicts(
    runs: pd.DataFrame,
    refs: pd.DataFrame,
    published: Path,
    report: pd.DataFrame,
    margin: float = stats.EQUIVALENCE_MARGIN,
    alpha: float = stats.EQUIVALENCE_ALPHA,
) -> pd.DataFrame:
    """One row per cell (KEYS) holding a run of `runs`/`refs` (the finished runs, collected)
    that `report` (`compare_tables`') finds different: its rerun seeds' final rates against
    its published seeds' by `stats.equivalence`, the verdict in words (module docstring)."""
    mine = seed_scores(runs, refs)
    published_refs = load_references(published)
    theirs = seed_scores(load_runs(published), empty_references() if published_refs is None else published_refs)
    differ = set(report.loc[report["status"] == "differs", "run_key"])
    published_by_cell = {cell: part["score"].to_numpy() for cell, part in theirs.groupby(KEYS, sort=False)}
    rows = []
    for cell, part in mine.groupby(KEYS, sort=True):
        if not differ & set(part["run_key"]):
            continue
        rerun, before = part["score"].to_numpy(), published_by_cell.get(cell, [])
        e = stats.equivalence(rerun, before, margin, alpha)
        rows.append(
            {
                **dict(zip(KEYS, cell)),
                "rerun_seeds": e.n_a,
                "published_seeds": e.n_b,
                "rerun_mean": float(rerun.mean()),
                "published_mean": float(before.mean()) if len(before) else float("nan"),
                "difference": e.difference,
                "ci_low": e.low,
                "ci_high": e.high,
                "p_equivalent": e.p_equivalent,
                "p_different": e.p_different,
                "power": e.power,
                "verdict": VERDICTS[e.verdict].format(margin=margin),
            }
        )
    return pd.DataFrame(rows, columns=VERDICT_COLUMNS)


def verdict_summary(table: pd.DataFrame, margin: float, alpha: float) -> str:
    """The verdicts as `finals --check` prints them, with the test's margin and level."""
    if table.empty:
        return ""
    level = f"{1 - 2 * alpha:.0%}"
    lines = [
        f"equivalence where runs differ: per cell, the rerun seeds' final win rates against the published "
        f"seeds' (two one-sided Welch t tests over seeds, TOST: margin {margin:.2f}, alpha {alpha:.2f}; "
        f"the difference with its {level} interval; power at a true difference of 0)"
    ]
    for r in table.itertuples():
        where = f"{r.algorithm} {r.scale}v{r.scale}{' obstacles' if r.obstacles else ''} {r.variant}"
        budget = f" {r.env_steps:,} env steps" if r.env_steps else ""
        interval = "" if pd.isna(r.ci_low) else f" [{r.ci_low:+.3f}, {r.ci_high:+.3f}]"
        test = "" if pd.isna(r.p_equivalent) else f", TOST p {r.p_equivalent:.3f}, Welch p {r.p_different:.3f}"
        published = "" if pd.isna(r.published_mean) else f" {r.published_mean:.3f}"
        difference = "" if pd.isna(r.difference) else f", difference {r.difference:+.3f}{interval}"
        lines.append(
            f"  {where}{budget}: rerun {_seeds(r.rerun_seeds)} {r.rerun_mean:.3f}, published "
            f"{_seeds(r.published_seeds)}{published}{difference}{test}, power {r.power:.2f}: {r.verdict}"
        )
    return "\n".join(lines) + "\n"


def _seeds(n: int) -> str:
    return f"{n} seed" + ("" if n == 1 else "s")


def hosts(run_dirs: Iterable[Path]) -> str:
    """The hosts the runs were prepared on (their spec.json), with how many runs each."""
    counts: dict[str, int] = {}
    for rdir in run_dirs:
        name = json.loads((rdir / "spec.json").read_text()).get("host") or "not recorded"
        counts[name] = counts.get(name, 0) + 1
    return "; ".join(f"{name} ({n} runs)" for name, n in sorted(counts.items()))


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
            # .item(): the Python number, whose repr is its shortest exact form (0.41, not np.float64(0.41))
            return "differs", f"{column}{at}: {a[column][i].item()!r}, published {b[column][i].item()!r}"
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
