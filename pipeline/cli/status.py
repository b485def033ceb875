"""`python -m pipeline status`: which runs are done, partial or missing, stage by stage.

    python -m pipeline status [--profile P] [--stages S ...] [--runs PATTERN ...] [--results DIR] [--set KEY=VALUE ...]

It computes the same keys `reproduce` would (same profile, same --set) and looks each run
directory up; a run counts as done only when its DONE manifest matches its files (--fast
compares sizes only) and no input it consumed was rebuilt with different content since
(graph.plan_status, the check `reproduce` acts on). A partial run's reason says which: "no
DONE marker" resumes in place; "corrupt: ..." and "stale: ..." are moved to
<results>/quarantine/ by the next `reproduce` and run again (status itself moves nothing).
It ends with the profile's wall time so far: the sum over the
`reproduce` invocations logged in `<results>/logs/<profile>/` (`walltime.py`), and the
run-seconds of the done runs. Nothing is written.

Its first lines say what the folder publishes (tables, figures, policies) and, where the
cache is absent (a fresh clone: the cache is not committed), what can be checked without it;
the runs are listed one a line only with --verbose. Without --profile the folder's own profile
is used (its profile.json), else paper.
"""

from __future__ import annotations

import argparse
import sys

from pathlib import Path

from pipeline.cli.reproduce import add_common_arguments, resolve_common
from pipeline.core.errors import UserError
from pipeline.core.stores import POLICY_FILE
from pipeline.engine import graph
from pipeline.engine.profiles import PAPER, folder_profile
from pipeline.engine.progress import clock
from pipeline.engine.walltime import invocations, log_dir

CHECKS = (
    "without it: `python -m pipeline figures` regenerates every figure and table from the published "
    "runs.parquet; `play`, `record` and `--enemy` fly the published policies and `masking` measures "
    "them (docs/usage.md)"
)


def add_arguments(p: argparse.ArgumentParser) -> None:
    add_common_arguments(p)
    profile = next(a for a in p._actions if a.dest == "profile")
    profile.default, profile.help = None, "budgets (default: the --results folder's own profile, else paper)"
    p.add_argument("--verbose", action="store_true", help="every run, one a line, with its reason where partial")
    p.add_argument("--fast", action="store_true", help="check output sizes, not checksums")


def _steps(state) -> str:
    if state.env_steps is None:
        return ""
    return f"{state.env_steps:,}" + (f" / {state.total:,}" if state.total else "") + " env steps"


def run(args: argparse.Namespace) -> int:
    if args.results is not None and not args.results.exists():
        raise UserError(f"--results {args.results}: no such folder")
    if args.profile is None:
        args.profile = (folder_profile(args.results) if args.results is not None else None) or PAPER
    stages, profile = resolve_common(args)
    try:
        plan = graph.build_plan(stages, profile, args.stages, args.runs)
    except ValueError as err:
        raise UserError(str(err)) from None
    states = graph.plan_status(plan, args.results, verify=not args.fast)
    out = sys.stdout

    def counts(keys) -> str:
        tally = {s: sum(states[k].state == s for k in keys) for s in ("done", "partial", "missing")}
        return ", ".join(f"{n} {s}" for s, n in tally.items())

    out.write(f"status (profile {profile.name}, {args.results}/cache): {len(plan.runs)} runs: {counts(plan.runs)}\n")
    out.write(_published(Path(args.results)))
    width = max((len(plan.runs[k].name) for keys in plan.declared.values() for k in keys), default=0)
    for stage_name, keys in plan.declared.items():
        out.write(f"\n{stage_name}: {len(keys)} runs: {counts(keys)}\n")
        if not args.verbose:
            continue
        for key in keys:
            st = states[key]
            detail = "  ".join(x for x in (_steps(st), st.reason) if x)
            out.write(f"  {st.state:<8} {plan.runs[key].name:<{width}}  {key}  {detail}".rstrip() + "\n")
    partial = sum(states[k].state == "partial" for k in plan.runs)
    if partial and not args.verbose:
        out.write(f"\n{partial} partial run(s): --verbose lists every run, and why each partial one is\n")
    rebuild = sum(states[k].rebuild for k in plan.runs)
    if rebuild:
        out.write(
            f"\n{rebuild} corrupt or stale run(s): the next reproduce moves each to "
            f"{args.results}/quarantine/<key>-<n>/ and runs it again from nothing\n"
        )
    out.write("\n" + _time_summary(plan, states, args.results) + "\n")
    return 0


def _time_summary(plan, states, results) -> str:

    done = [states[k] for k in plan.runs if states[k].state == "done"]
    run_seconds = sum(st.seconds or 0.0 for st in done)
    logged = invocations(results, plan.profile.name)
    wall = sum(inv.seconds for inv in logged)
    return (
        f"time: {clock(wall)} of wall time in {len(logged)} reproduce invocation(s) logged in "
        f"{log_dir(results, plan.profile.name)}/ (every reproduction of this folder, here or where "
        f"it was made); {clock(run_seconds)} of run time in the {len(done)} done runs of its cache"
    )


def _published(results: Path) -> str:
    """What the folder publishes, and, without its cache, that the cache is not committed and
    what can be checked without it; empty for a folder that publishes nothing."""
    counts = {
        "tables": len(list((results / "tables").glob("*"))),
        "figures": len(list((results / "figures").glob("*"))),
        "policies": len(list((results / "policies").rglob(POLICY_FILE))),
    }
    if not any(counts.values()):
        return ""
    lines = [f"published in {results}/: " + ", ".join(f"{n} {what} ({results}/{what}/)" for what, n in counts.items())]
    if not (results / "cache").is_dir():
        lines.append(
            f"{results}/cache/ does not exist: the runs themselves are not committed (a fresh clone); {CHECKS}"
        )
    return "".join(line + "\n" for line in lines)
