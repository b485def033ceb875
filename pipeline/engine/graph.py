"""The stage graph: collect the declared runs, deduplicate them by key, order them by their
inputs, and execute what is not done yet.

    plan = build_plan(stages, profile, select=None, only=None)  # pure: validates, writes nothing
    check_configs(plan)                                 # imports run functions, asks them
    summary = execute(plan, results, executor, jobs)    # runs missing and partial runs
    table = plan_status(plan, results)                  # done / partial / missing per stage

A run starts as soon as every run it consumes is done (and nothing upstream of those is still
to run), with at most `jobs` in flight; among the runs ready to start, the first in plan order
(the stages' registry order) goes first. A run that fails is reported with its log file; runs
that do not depend on it go on; the runs downstream of it are not started; the exit code is
non-zero. `reproduce(...)` does all four.

A stage that plans after another stage of the command (`Stage.plans_after`: cross-play reads
the policy files the policies stage publishes) is left out of the first round; once the
stages it plans after have finished (runs done, after hooks run), it is planned again from
what they published and executed in a round of its own (Snakemake's checkpoints), so one
uncut `reproduce` reaches the state a second leaves unchanged. A plan cut by `--runs` is
executed as planned, in one round. An after hook that raises `NotPublished` (its stage left
its published files as they were) is an error of an uncut `reproduce` and a note of a cut one;
a hook that published a part returns a note, which the log shows.

A run whose DONE fails its check (corrupt, or stale: an input it consumed was rebuilt with
different content, cache.py) is moved whole to results/quarantine/<key>-<n>/ by the driver,
under the results lock, before it is submitted, and runs again from nothing; the log says
where it went. When a run finishes, each done run that consumed it is compared with its new
digest, and moved aside and run again if it differs. `status` uses the same check
(`plan_status`) and moves nothing.
"""

from __future__ import annotations

import bisect
import contextlib
import fcntl
import fnmatch
import os
import sys
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Iterable, TextIO

from pipeline.core.fields import has_path
from pipeline.engine import cache, walltime
from pipeline.engine.executors import Executor, make_executor
from pipeline.engine.profiles import BUDGET_KEYS, Profile
from pipeline.engine.progress import Progress
from pipeline.engine.spec import NotPublished, RunSpec, Stage, StageContext, resolve
from pipeline.engine.worker import Job, RunResult

LOCK = ".lock"
LINKS_DIR = "runs"


@dataclass
class Plan:
    profile: Profile
    stages: list[Stage]  # the selected stages, in registry order
    declared: dict[str, list[str]]  # stage name -> keys of the runs it declares (or pulls in)
    runs: dict[str, RunSpec]  # key -> spec, inputs before the runs that consume them
    cut: bool = False  # cut by --runs (`only`): executed as planned, in one round

    def consumers(self) -> dict[str, list[str]]:
        out: dict[str, list[str]] = defaultdict(list)
        for key, spec in self.runs.items():
            for inp in spec.inputs.values():
                out[inp.key()].append(key)
        return out


def build_plan(
    stages: Iterable[Stage], profile: Profile, select: Iterable[str] | None = None, only: Iterable[str] | None = None
) -> Plan:
    """Collect and check the runs of the selected stages (all by default) and of everything
    upstream of them; with `only` (shell patterns over "stage/name"), keep just the runs that
    match and the runs they consume. Raises ValueError on any inconsistency; touches no file."""
    plan = _collect(stages, profile, select)
    for dotted in profile.config_overrides:
        if not any(has_path(spec.config, dotted) for spec in plan.runs.values()):
            raise ValueError(
                f"--set {dotted}: no run of the selected stages has a config key {dotted!r} "
                f"(budget keys: {', '.join(BUDGET_KEYS)})"
            )
    return _only(plan, list(only)) if only else plan


def _collect(stages: Iterable[Stage], profile: Profile, select: Iterable[str] | None = None) -> Plan:
    """`build_plan` before the `--set` keys are checked and the plan is cut (a stage planned
    again in a later round is checked with the whole command's runs, not alone)."""
    stages = list(stages)
    by_name: dict[str, Stage] = {}
    for stage in stages:
        if not isinstance(stage, Stage):
            raise ValueError(f"stage registry: {stage!r} is not a Stage")
        if stage.name in by_name:
            raise ValueError(f"stage registry: two stages are named {stage.name!r}")
        by_name[stage.name] = stage
    if select:
        select = list(select)
        unknown = [s for s in select if s not in by_name]
        if unknown:
            raise ValueError(f"unknown stage(s) {', '.join(map(repr, unknown))} (known: {', '.join(by_name)})")
        chosen = [s for s in stages if s.name in select]
    else:
        chosen = stages

    runs: dict[str, RunSpec] = {}
    label_key: dict[str, str] = {}
    declared: dict[str, list[str]] = {s.name: [] for s in stages}

    def visit(spec: RunSpec, path: tuple[str, ...]) -> None:
        key = spec.key()
        other = label_key.setdefault(spec.label, key)
        if other != key:
            raise ValueError(
                f"run {spec.label} is declared twice with different contents "
                f"(keys {other} and {key}): give the runs different names"
            )
        if key in runs:
            return
        if key in path:  # pragma: no cover - impossible with immutable specs, kept as a guard
            raise ValueError(f"run {spec.label} consumes itself")
        for inp in spec.inputs.values():
            visit(inp, path + (key,))
        runs[key] = spec

    for stage in chosen:
        try:
            specs = stage.runs(profile)
        except ValueError as err:
            raise ValueError(f"stage {stage.name}: {err}") from None
        if not isinstance(specs, (list, tuple)) or not all(isinstance(s, RunSpec) for s in specs):
            raise ValueError(f"stage {stage.name}: runs(profile) must return a list of RunSpec")
        for spec in specs:
            visit(spec, ())
            if spec.key() not in declared[stage.name]:
                declared[stage.name].append(spec.key())
    # runs pulled in from upstream only: listed under their own stage label
    claimed = {k for keys in declared.values() for k in keys}
    for key, spec in runs.items():
        if key not in claimed:
            declared.setdefault(spec.stage, []).append(key)
            claimed.add(key)
    declared = {name: keys for name, keys in declared.items() if keys}
    for name, keys in declared.items():
        seen_names: dict[str, str] = {}
        for key in keys:
            other = seen_names.setdefault(runs[key].name, key)
            if other != key:
                raise ValueError(
                    f"stage {name} declares two different runs named {runs[key].name!r} "
                    f"({runs[other].label} and {runs[key].label}): give them different names"
                )

    return Plan(profile=profile, stages=chosen, declared=declared, runs=runs)


def _only(plan: Plan, patterns: list[str]) -> Plan:
    """The plan cut down to the runs whose "stage/name" (under any stage that declares them)
    matches one of `patterns`, plus their inputs: the whole graph is still built and checked
    first, so the keys are the ones a full `reproduce` would use."""
    matched: set[str] = set()
    unused = []
    for pattern in patterns:
        hits = {
            key
            for stage, keys in plan.declared.items()
            for key in keys
            if fnmatch.fnmatchcase(f"{stage}/{plan.runs[key].name}", pattern)
        }
        if not hits:
            unused.append(pattern)
        matched |= hits
    if unused:
        raise ValueError(
            f"--runs {' '.join(map(repr, unused))}: no run of the selected stages matches "
            f"(patterns are over stage/name, e.g. 'obstacles/iddpg_*')"
        )
    return _closure(plan, matched, plan.stages, cut=True)


def _closure(plan: Plan, keys: Iterable[str], stages: list[Stage], cut: bool = False) -> Plan:
    """The plan of `stages` cut down to the runs `keys` and every run upstream of them."""
    keep: set[str] = set()
    stack = list(keys)
    while stack:
        key = stack.pop()
        if key not in keep:
            keep.add(key)
            stack.extend(inp.key() for inp in plan.runs[key].inputs.values())
    declared = {stage: [k for k in keys if k in keep] for stage, keys in plan.declared.items()}
    return Plan(
        profile=plan.profile,
        stages=stages,
        runs={k: s for k, s in plan.runs.items() if k in keep},
        declared={stage: keys for stage, keys in declared.items() if keys},
        cut=cut,
    )


def _split(plan: Plan) -> tuple[Plan, list[Stage]]:
    """(the plan's first round, the stages planned after it): a stage that plans after a
    stage of the plan waits for it (module docstring); a cut plan is one round."""
    names = {stage.name for stage in plan.stages}
    later = [] if plan.cut else [s for s in plan.stages if names & set(s.plans_after)]
    if not later:
        return plan, []
    first = [s for s in plan.stages if s not in later]
    wanted = {key for stage, keys in plan.declared.items() if stage not in {s.name for s in later} for key in keys}
    return _closure(plan, wanted, first), later


def check_configs(plan: Plan) -> None:
    """Import every run function; where it has a `check_config(config)` attribute, call it on
    each of its runs' configs so a bad key fails here, before anything is written."""
    by_fn: dict[str, list[RunSpec]] = defaultdict(list)
    for spec in plan.runs.values():
        by_fn[spec.fn].append(spec)
    for fn_path, specs in by_fn.items():
        fn = resolve(fn_path)
        check = getattr(fn, "check_config", None)
        if check is None:
            continue
        for spec in specs:
            try:
                check(spec.config)
            except (ValueError, TypeError, KeyError) as err:
                raise ValueError(f"run {spec.label}: bad config: {err}") from None


def plan_status(plan: Plan, results: str | os.PathLike, verify: bool = True) -> dict[str, cache.RunState]:
    """Each run's state: its directory against its DONE (cache.inspect), then, for a done run,
    its recorded input digests against its inputs' DONEs (cache.stale_reason): a stale run is
    partial, to be rebuilt. What `status` shows and what `execute` acts on."""
    states: dict[str, cache.RunState] = {}
    for key, spec in plan.runs.items():  # inputs come before their consumers
        st = cache.inspect(cache.run_dir(results, key), key, verify)
        if st.state == "done" and spec.inputs:
            why = cache.stale_reason(spec, st, results, states)
            if why:
                st = cache.RunState("partial", why, st.env_steps, st.total, rebuild=True)
        states[key] = st
    return states


@dataclass
class Summary:
    ran: list[RunResult] = field(default_factory=list)  # every run executed this time
    failed: list[RunResult] = field(default_factory=list)
    blocked: list[tuple[str, str, str]] = field(default_factory=list)  # (key, label, why)
    after_errors: list[str] = field(default_factory=list)
    cached: int = 0  # runs already done at the start (of the round that planned them)
    interrupted: bool = False
    planned: int = 0  # the runs of every round
    finished: set[str] = field(default_factory=set)  # the stages whose after hook ran (or had none)

    @property
    def ok(self) -> bool:
        return not (self.failed or self.blocked or self.after_errors or self.interrupted)

    @property
    def exit_code(self) -> int:
        return 130 if self.interrupted else (0 if self.ok else 1)


class ResultsLock:
    """One reproduce at a time per results directory (released by the kernel if killed)."""

    def __init__(self, results: Path):
        self.path = cache.cache_root(results) / LOCK
        self._fd: int | None = None

    def __enter__(self) -> "ResultsLock":
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(self._fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(self._fd)
            raise RuntimeError(
                f"another reproduce is running on {self.path.parent.parent}; wait for it or use another --results"
            ) from None
        return self

    def __exit__(self, *exc) -> None:
        if self._fd is not None:
            fcntl.flock(self._fd, fcntl.LOCK_UN)
            os.close(self._fd)


def _link_runs(plan: Plan, results: Path, keys: Iterable[str]) -> None:
    """results/runs/<profile>/<stage>/<name> -> ../../../cache/<key> for every stage that
    declares the run: a convenience for humans browsing, never read by the engine."""
    base = results / LINKS_DIR / plan.profile.name
    keys = set(keys)
    for stage_name, stage_keys in plan.declared.items():
        for key in (k for k in stage_keys if k in keys):
            link = base / stage_name / plan.runs[key].name
            try:
                link.parent.mkdir(parents=True, exist_ok=True)
                target = os.path.relpath(cache.run_dir(results, key), link.parent)
                if link.is_symlink() and os.readlink(link) == target:
                    continue
                tmp = link.with_name(f".{link.name}.tmp")
                if tmp.is_symlink() or tmp.exists():
                    tmp.unlink()
                os.symlink(target, tmp)
                os.replace(tmp, link)
            except OSError:
                return  # a file system without symlinks: the links are a convenience only


def execute(
    plan: Plan,
    results: str | os.PathLike,
    executor: str | Executor | Callable[[], Executor] = "local",
    jobs: int | None = None,
    stream: TextIO | None = None,
    command: str | None = None,
    keep_checkpoints: bool = False,
    tty: bool | None = None,
    interval: float = 2.0,
) -> Summary:
    """Execute every run of the plan that is not done, then each selected stage's `after`;
    the stages planned after others, round by round (module docstring)."""
    results = Path(results).resolve()
    stream = stream or sys.stderr
    command = command if command is not None else " ".join(sys.argv)
    summary = Summary()
    workers = _Workers(executor, jobs)
    display = Progress(total=0, stream=stream, tty=tty, interval=interval)
    seen: set[str] = set()
    with ResultsLock(results), contextlib.ExitStack() as logs:
        current, later = _split(plan)
        cancel = False
        try:
            while True:
                states = plan_status(current, results)
                todo = [k for k in current.runs if states[k].state != "done"]
                new = [k for k in current.runs if k not in seen]
                seen.update(new)
                cached = sum(states[k].state == "done" for k in new)
                summary.planned, summary.cached = len(seen), summary.cached + cached
                display.planned(len(new), cached)
                if todo and display.log is None:
                    display.log = logs.enter_context(walltime.open_log(results, plan.profile.name, command))
                ran = len(summary.ran)
                if todo:
                    _run_todo(current, results, todo, states, workers, display, command, keep_checkpoints, summary)
                this_round = summary.ran[ran:]
                finished = {r.key for r in this_round if r.ok}
                rerun = {r.key for r in this_round} | {r.key for r in summary.failed}
                _link_runs(
                    current, results, [k for k in current.runs if (k not in todo and k not in rerun) or k in finished]
                )
                if summary.interrupted:
                    break
                _run_after_hooks(current, results, summary, stream)
                if not later:
                    break
                current, later = _replan(plan, later, summary)
        except BaseException:
            cancel = True
            raise
        finally:
            workers.close(cancel=cancel or summary.interrupted)
            display.close()
    _report(summary, plan.profile.name, stream)
    return summary


def _replan(plan: Plan, later: list[Stage], summary: Summary) -> tuple[Plan, list[Stage]]:
    """The next round: the stages of `later` whose `plans_after` stages of the command all
    finished, planned now (from what those published), and the stages still to wait; a stage
    that cannot be planned is an error of the summary, and so are the stages waiting on it."""
    names = {stage.name for stage in plan.stages}
    ready = []
    for stage in later:
        waits = [n for n in stage.plans_after if n in names and n not in summary.finished]
        if waits and not any(n in {s.name for s in later} for n in waits):
            summary.after_errors.append(f"stage {stage.name}: not planned: stage {', '.join(waits)} did not finish")
        else:
            ready.append(stage)
    if not ready:
        return Plan(plan.profile, [], {}, {}), []
    try:
        nxt = _collect(ready, plan.profile)
        check_configs(nxt)
    except ValueError as err:
        summary.after_errors.append(f"stages {', '.join(s.name for s in ready)}: not planned: {err}")
        return Plan(plan.profile, [], {}, {}), []
    return _split(nxt)


class _Workers:
    """The executor of every round of one `execute`, made when the first run is submitted."""

    def __init__(self, executor: str | Executor | Callable[[], Executor], jobs: int | None):
        self._given, self.jobs = executor, jobs
        self._ex: Executor | None = None

    def get(self) -> Executor:
        if self._ex is None:
            given = self._given
            if isinstance(given, str):
                ex: Executor = make_executor(given, self.jobs)
            elif callable(given) and not hasattr(given, "submit"):
                ex = given()
            else:
                ex = given  # type: ignore[assignment]
            self._ex = ex
        return self._ex

    def close(self, cancel: bool) -> None:
        if self._ex is not None:
            self._ex.close(cancel=cancel)
            self._ex = None


def _set_aside(plan: Plan, results: Path, key: str, reason: str, display: Progress) -> RunResult | None:
    """Move a run whose DONE failed its check to results/quarantine/ (in the driver, under
    the results lock, before it is submitted), so it runs again in a fresh directory; a
    failed result if it cannot be moved (it is then not run: that would bless its files)."""
    label = plan.runs[key].label
    try:
        where = cache.quarantine(results, key)
    except OSError as err:
        display.note(f"{label} ({key}) is {reason}; could not move it aside: {err}")
        return RunResult(
            key,
            label,
            False,
            f"is {reason.split(':')[0]} and could not be moved to {cache.quarantine_root(results)}/: {err}",
            str(cache.run_dir(results, key) / cache.LOG),
        )
    display.note(f"{label} ({key}) is {reason}; moved it to {where}; running it again from nothing")
    return None


def _run_todo(
    plan: Plan,
    results: Path,
    todo: list[str],
    states: dict[str, cache.RunState],
    workers: _Workers,
    display: Progress,
    command: str,
    keep_checkpoints: bool,
    summary: Summary,
) -> None:
    consumers = plan.consumers()
    pending = set(todo)
    done = {k for k in plan.runs if states[k].state == "done"}
    order = {k: i for i, k in enumerate(plan.runs)}

    def settled(key: str) -> bool:
        # every input done, and nothing upstream of them still to run: a done input whose own
        # input is rebuilt may yet be found stale and moved aside, so it is not read until then
        return all(i.key() in done and settled(i.key()) for i in plan.runs[key].inputs.values())

    for key in todo:
        if states[key].rebuild:
            unmovable = _set_aside(plan, results, key, states[key].reason, display)
            if unmovable is not None:
                summary.failed.append(unmovable)
                display.finished(key, False, 0.0, unmovable.error, unmovable.log)
                pending.discard(key)
                _block_downstream(plan, key, consumers, pending, summary)
    ready = [k for k in todo if k in pending and settled(k)]
    ready_set = set(ready)
    ex = workers.get()
    limit = max(1, min(workers.jobs or ex.jobs, ex.jobs))
    in_flight: dict[object, str] = {}
    try:
        while ready or in_flight:
            while ready and len(in_flight) < limit:
                key = ready.pop(0)
                spec = plan.runs[key]
                display.started(key, spec.label, cache.run_dir(results, key))
                in_flight[ex.submit(Job(spec, str(results), command, keep_checkpoints))] = key
            for handle, res in ex.wait(list(in_flight), timeout=min(display.interval, 2.0)):
                key = in_flight.pop(handle)
                pending.discard(key)
                summary.ran.append(res)
                display.finished(key, res.ok, res.seconds, res.error, res.log)
                if res.ok:
                    done.add(key)
                    for nxt in _stale_consumers(plan, results, key, consumers, done, states):
                        # a done run that consumed this one before it was rebuilt differently
                        done.discard(nxt)
                        summary.cached -= 1
                        display.requeued()
                        unmovable = _set_aside(plan, results, nxt, states[nxt].reason, display)
                        if unmovable is None:
                            pending.add(nxt)
                        else:
                            summary.failed.append(unmovable)
                            display.finished(nxt, False, 0.0, unmovable.error, unmovable.log)
                            _block_downstream(plan, nxt, consumers, pending, summary)
                    for nxt in sorted(pending, key=order.__getitem__):
                        if nxt not in ready_set and settled(nxt):
                            # start runs in plan order (stage registry order), so a run
                            # whose inputs just finished goes before later stages' runs
                            bisect.insort(ready, nxt, key=order.__getitem__)
                            ready_set.add(nxt)
                else:
                    summary.failed.append(res)
                    _block_downstream(plan, key, consumers, pending, summary)
            display.tick()
    except KeyboardInterrupt:
        summary.interrupted = True
        display.note(f"interrupted: {len(in_flight)} run(s) in flight left partial; run again to resume them")


def _stale_consumers(
    plan: Plan,
    results: Path,
    key: str,
    consumers: dict[str, list[str]],
    done: set[str],
    states: dict[str, cache.RunState],
) -> list[str]:
    """The done runs that consumed `key` (just finished) as it was before: their recorded
    digest of it differs from its new DONE's. Their states become partial, with the reason."""
    out: list[str] = []
    rdir = cache.run_dir(results, key)
    try:
        new = {key: cache.RunState("done", done=cache.read_done(rdir))}
    except (OSError, ValueError):
        return out
    for nxt in consumers.get(key, []):
        st = states[nxt]
        if nxt not in done or st.state != "done" or nxt in out:
            continue
        why = cache.stale_reason(plan.runs[nxt], st, results, new)
        if why:
            states[nxt] = cache.RunState("partial", why, st.env_steps, st.total, rebuild=True)
            out.append(nxt)
    return out


def _block_downstream(
    plan: Plan, failed: str, consumers: dict[str, list[str]], pending: set[str], summary: Summary
) -> None:
    """Every run still to run downstream of `failed`, through done runs too (a done run whose
    input failed to rebuild is not read: its consumers wait for it, so they are blocked)."""
    stack = list(consumers.get(failed, []))
    seen: set[str] = set()
    while stack:
        key = stack.pop()
        if key in seen:
            continue
        seen.add(key)
        if key in pending:
            pending.discard(key)
            direct = any(i.key() == failed for i in plan.runs[key].inputs.values())
            why = (
                f"its input {plan.runs[failed].label} failed"
                if direct
                else f"{plan.runs[failed].label}, upstream of it, failed"
            )
            summary.blocked.append((key, plan.runs[key].label, why))
        stack.extend(consumers.get(key, []))


def _run_after_hooks(plan: Plan, results: Path, summary: Summary, stream: TextIO) -> None:
    bad = {r.key for r in summary.failed} | {key for key, _, _ in summary.blocked}
    for stage in plan.stages:
        keys = plan.declared.get(stage.name, [])
        if stage.after is None:
            if not any(k in bad for k in keys):
                summary.finished.add(stage.name)
            continue
        if not keys:  # cut away by --runs: publishing nothing must not overwrite
            continue  # what an earlier reproduce of the stage published
        if any(k in bad for k in keys):
            summary.after_errors.append(f"stage {stage.name}: not finished (some of its runs failed)")
            continue
        ctx = StageContext(
            results=results, profile=plan.profile, runs=[(plan.runs[k], cache.run_dir(results, k)) for k in keys]
        )
        try:
            note = stage.after(ctx)
        except NotPublished as why:
            if plan.cut:  # a part of the graph: the other parts' published files stay
                stream.write(f"{stage.name}: {why}\n")
            else:
                summary.after_errors.append(f"stage {stage.name}: {why}")
        except Exception as err:  # noqa: BLE001 - reported, the exit code says it
            summary.after_errors.append(f"stage {stage.name}: after() failed: {type(err).__name__}: {err}")
        else:
            if note:
                stream.write(f"{stage.name}: {note}\n")
            summary.finished.add(stage.name)


def _report(summary: Summary, profile: str, stream: TextIO) -> None:
    ran_ok = sum(r.ok for r in summary.ran)
    stream.write(
        f"reproduce ({profile}): {summary.planned} runs, {summary.cached} already done, "
        f"{ran_ok} run now, {len(summary.failed)} failed, {len(summary.blocked)} not started\n"
    )
    for res in summary.failed:
        stream.write(f"error: run {res.label} ({res.key}) failed: {res.error}\n       log: {res.log}\n")
    for _, label, why in summary.blocked:
        stream.write(f"error: run {label} not started: {why}\n")
    for text in summary.after_errors:
        stream.write(f"error: {text}\n")
    stream.flush()


def reproduce(
    stages: Iterable[Stage],
    profile: Profile,
    results: str | os.PathLike,
    executor: str | Executor | Callable[[], Executor] = "local",
    jobs: int | None = None,
    select: Iterable[str] | None = None,
    only: Iterable[str] | None = None,
    **kwargs,
) -> Summary:
    """build_plan + check_configs (both raise ValueError before anything is written) + execute."""
    plan = build_plan(stages, profile, select, only)
    check_configs(plan)
    return execute(plan, results, executor, jobs, **kwargs)
