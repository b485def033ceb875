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
"""

from __future__ import annotations

import argparse
import sys

from pipeline.cli.reproduce import add_common_arguments, resolve_common
from pipeline.core.errors import UserError
from pipeline.engine import graph
from pipeline.engine.progress import clock
from pipeline.engine.walltime import invocations, log_dir


def add_arguments(p: argparse.ArgumentParser) -> None:
    add_common_arguments(p)
    p.add_argument("--summary", action="store_true", help="counts per stage only, no run list")
    p.add_argument("--fast", action="store_true", help="check output sizes, not checksums")


def _steps(state) -> str:
    if state.env_steps is None:
        return ""
    return f"{state.env_steps:,}" + (f" / {state.total:,}" if state.total else "") + " env steps"


def run(args: argparse.Namespace) -> int:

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
    width = max((len(plan.runs[k].name) for keys in plan.declared.values() for k in keys), default=0)
    for stage_name, keys in plan.declared.items():
        out.write(f"\n{stage_name}: {len(keys)} runs: {counts(keys)}\n")
        if args.summary:
            continue
        for key in keys:
            st = states[key]
            detail = "  ".join(x for x in (_steps(st), st.reason) if x)
            out.write(f"  {st.state:<8} {plan.runs[key].name:<{width}}  {key}  {detail}".rstrip() + "\n")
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
        f"{log_dir(results, plan.profile.name)}/; {clock(run_seconds)} of run time in the "
        f"{len(done)} done runs"
    )
