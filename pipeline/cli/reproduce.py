"""`python -m pipeline reproduce`: run every stage that is not cached yet.

    python -m pipeline reproduce --profile {smoke,quick,paper} [--executor local|ray] [--jobs N|auto]
                                 [--stages S ...] [--runs PATTERN ...] [--results DIR]
                                 [--device cpu|cuda|auto] [--set KEY=VALUE ...]

The stages come from the registry `stages.ALL` (a list of `Stage`s, or of modules that each
expose `STAGE`). A bad profile, stage, `--set` key or config key is one error line and exit
code 2, before anything is written. `status_cli` shares the arguments below.

Without `--results` a profile works in its own folder (`profiles.default_results`: `results/`
for paper, `results-<profile>/` for the others); a folder another profile owns
(`<results>/profile.json`) is refused before anything is written, and a folder that names no
owner is recorded as this profile's before the first run. The policy stores start with
`<results>/policies/` while the command plans and runs (`policy_store`), so cross-play plays
the policies the folder's own policies stage publishes, in the same command.

`--device D` is `--set learner.device=D` for every learner run, with auto resolved on this
machine first. A `--set` replaces only keys a run's config has; the learner fields a config
dict leaves out at their default (`LEARNER_ADDS`: device, precision) are added to every
learner run instead, where they are not at their default: at the default the keys stay the
published ones. `--jobs auto` picks the runs at once and their torch threads from the machine
(`pipeline.core.device.choose_jobs`) and prints its choice.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import os
import shlex
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

from pipeline.agents.configs import DDPGConfig
from pipeline.cli.flags import add_set
from pipeline.cli.push import add_remote_argument
from pipeline.core.device import CUBLAS_WORKSPACE, JOBS_ENV, available_cores, choose_jobs, resolve_device, this_machine
from pipeline.core.errors import ConfigError, UserError
from pipeline.core.fields import Config, set_path
from pipeline.core.stores import searched_first
from pipeline.engine import graph
from pipeline.engine.executors import _import_ray, make_executor
from pipeline.engine.remote import open_remote, redact_command
from pipeline.engine.sync import pull_plan
from pipeline.engine.profiles import (
    PROFILES,
    Profile,
    check_folder,
    claim_folder,
    default_results,
    get_profile,
    parse_overrides,
)
from pipeline.engine.spec import DEFAULT_REGISTRY, Stage, load_stages

# Nothing here loads torch (the learners' configs and the device helpers are torch-free): --help
# answers at once, here and in status and pull, whose parsers are add_common_arguments too, and
# a graph without learners (the engine's toy graph) plans and runs without it. So --device is
# checked by resolve_device, when the command runs.

LEARNER_ADDS = ("learner.device", "learner.precision")
"""Learner fields that `--set` (and `--device`) add to every learner run (module docstring)."""


@dataclass(frozen=True)
class LearnerProfile(Profile):
    """A profile whose `apply` also sets `learner_changes` (dotted keys) in every learner
    run's config (one with an `algo` and a `learner`), adding the keys it lacks."""

    learner_changes: Mapping[str, Any] = field(default_factory=dict)

    def apply(self, base: Mapping[str, Any] | Config, **aliases: str) -> dict[str, Any]:
        out = super().apply(base, **aliases)
        if "algo" in out and isinstance(out.get("learner"), dict):
            for key, value in self.learner_changes.items():
                set_path(out, key, value)
        return out


def add_common_arguments(p: argparse.ArgumentParser, profile_default: str = "paper") -> None:
    p.add_argument(
        "--profile",
        default=profile_default,
        metavar="{" + ",".join(PROFILES) + "}",
        help=f"budgets: {', '.join(PROFILES)} (default {profile_default})",
    )
    p.add_argument(
        "--stages",
        nargs="+",
        metavar="STAGE",
        help="only these stages (and the runs they consume); default every stage",
    )
    p.add_argument(
        "--runs",
        nargs="+",
        metavar="PATTERN",
        help="only the runs whose stage/name matches one of these shell patterns (and the runs "
        "they consume), e.g. 'obstacles/iddpg_*'; the keys stay the full graph's",
    )
    p.add_argument(
        "--results",
        type=Path,
        default=None,
        help="results directory (default: the profile's own, results/ for paper, results-<profile>/ for the others)",
    )
    add_set(
        p,
        help="override a config value in every run that has KEY (dotted for nested keys, "
        "a budget key changes the budget); repeatable",
        dest="overrides",
    )
    p.add_argument(
        "--device",
        default=None,
        help="torch device of every learner run: cpu, cuda or auto (cuda where there is one); default cpu, "
        "the published runs",
    )
    p.add_argument(
        "--stages-module",
        default=DEFAULT_REGISTRY,
        metavar="MODULE",
        help="the module whose ALL lists the stages (default: stages)",
    )


def add_arguments(p: argparse.ArgumentParser) -> None:
    add_common_arguments(p)
    p.add_argument(
        "--executor", choices=("local", "ray"), default="local", help="local process pool (default) or a Ray cluster"
    )
    p.add_argument(
        "--jobs",
        type=_jobs,
        default=None,
        metavar="N|auto",
        help="runs at once (default: the CPUs of this machine, or of the Ray cluster); auto: from the "
        "machine's cores and GPU memory, with torch threads per run, printed",
    )
    p.add_argument(
        "--ray-address",
        default=None,
        help="Ray cluster to join ('auto' for the running one); default starts a local Ray",
    )
    p.add_argument("--keep-checkpoints", action="store_true", help="keep ckpt/ of finished runs")
    add_remote_argument(p, required=False)  # pulls the runs it holds, pushes those trained


def _jobs(text: str) -> int | str:
    if text == "auto":
        return text
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number of runs or auto, got {text!r}") from None


def resolve_common(args: argparse.Namespace, threads: int = 1) -> tuple[list[Stage], Profile]:
    """The stages and the profile, whose learner changes are `learner_changes` and `threads`
    where it is not 1 (and no --set names threads); a bad --results, profile, --set, device or
    registry is a UserError."""
    check_results(results_folder(args))
    overrides, adds = learner_changes(args)
    if threads != 1 and not any(item.partition("=")[0].strip() == "threads" for item in overrides):
        adds["threads"] = threads
    try:
        profile = get_profile(args.profile, parse_overrides(overrides))
        fields = {f.name: getattr(profile, f.name) for f in dataclasses.fields(profile)}
        stages = [planned_in(stage, args.results) for stage in load_stages(args.stages_module)]
        return stages, LearnerProfile(**fields, learner_changes=adds)
    except ValueError as err:
        raise UserError(str(err)) from None


def learner_changes(args: argparse.Namespace) -> tuple[list[str], dict[str, Any]]:
    """(the --set items left for the profile, the learner changes to add): --device and the
    `LEARNER_ADDS` items of --set (which win), each checked, auto resolved on this machine, and
    kept only where it is not the field's default."""
    given = {"learner.device": args.device} if args.device else {}
    labels = {"learner.device": f"--device {args.device}"}
    rest = []
    for item in args.overrides:
        key, _, text = item.partition("=")
        if key.strip() in LEARNER_ADDS:
            given[key.strip()], labels[key.strip()] = text.strip(), f"--set {item}"
        else:
            rest.append(item)
    if "learner.device" in given:
        given["learner.device"] = resolve_device(given["learner.device"], labels["learner.device"])
    adds = {}
    for key, value in given.items():
        name = key.removeprefix("learner.")
        try:
            DDPGConfig(**{name: value})
        except ConfigError as err:
            raise UserError(f"{labels[key]}: {err}") from None
        if value != getattr(DDPGConfig(), name):
            adds[key] = value
    return rest, adds


def choose(args: argparse.Namespace) -> tuple[int | None, int]:
    """(runs at once, torch threads per run): --jobs N as given, --jobs auto from the machine
    and the learners' device (printed), else (None, 1). Learners on CUDA: the workers get
    cuBLAS's deterministic workspace before they start (they take this environment)."""
    device = learner_changes(args)[1].get("learner.device", "cpu")
    if device == "cuda":
        os.environ.setdefault("CUBLAS_WORKSPACE_CONFIG", CUBLAS_WORKSPACE)
    if args.jobs != "auto":
        jobs, threads = args.jobs, 1
    else:
        choice = choose_jobs(this_machine(), device)
        print(choice.describe(), flush=True)
        jobs, threads = choice.jobs, choice.threads
    if device == "cuda":  # the runs that share the GPU's memory with each replay ring (replay_device)
        os.environ[JOBS_ENV] = str(jobs or available_cores())
    return jobs, threads


def results_folder(args: argparse.Namespace) -> Path:
    """--results, or without it the profile's own folder (kept in `args.results`)."""
    if args.results is None:
        args.results = default_results(args.profile)
    return args.results


def check_results(results: Path) -> None:
    """A --results that exists must be a folder (one that does not is made when runs start)."""
    blocking = next((p for p in (results, *results.parents) if p.exists() and not p.is_dir()), None)
    if blocking is not None:
        raise UserError(f"--results {results}: {blocking} is a file, not a directory")


def policy_store(results: Path) -> contextlib.AbstractContextManager:
    """The policy stores (`pipeline.zoo.stores`) with `<results>/policies` first while the
    block runs: through `$PIPELINE_POLICIES`, so the workers the block starts search it too."""
    return searched_first((Path(results) / "policies").resolve())


def planned_in(stage: Stage, results: Path) -> Stage:
    """`stage` as planned for the folder `results`: a stage that plans after another reads
    what that one published there (cross-play: the policies), so its runs are declared under
    `policy_store(results)`, for `status` as for `reproduce`."""
    if not stage.plans_after:
        return stage

    def runs(profile: Profile) -> list:
        with policy_store(results):
            return stage.runs(profile)

    return dataclasses.replace(stage, runs=runs)


def run(args: argparse.Namespace) -> int:
    with policy_store(results_folder(args)):
        return _run(args)


def _run(args: argparse.Namespace) -> int:

    if isinstance(args.jobs, int) and args.jobs < 1:
        raise UserError(f"--jobs must be >= 1, got {args.jobs}")
    jobs, threads = choose(args)
    try:
        stages, profile = resolve_common(args, threads)
        check_folder(args.results, profile.name)
        plan = graph.build_plan(stages, profile, args.stages, args.runs)
        graph.check_configs(plan)
        if args.executor == "ray":
            _import_ray()
        remote = open_remote(args.remote) if args.remote else None
    except (ValueError, RuntimeError) as err:  # build_plan's and check_configs' refusals, a missing Ray
        raise UserError(str(err)) from None

    def executor():

        return make_executor(args.executor, jobs, address=args.ray_address, remote=remote)

    command = "python -m pipeline " + " ".join(shlex.quote(a) for a in redact_command(sys.argv[1:]))
    claim_folder(args.results, profile.name)
    try:
        if remote is not None:
            pull_plan(plan, args.results, remote, sys.stderr)
        summary = graph.execute(
            plan, args.results, executor, jobs, command=command, keep_checkpoints=args.keep_checkpoints
        )
    except RuntimeError as err:  # the results lock, a missing Ray
        raise UserError(str(err)) from None
    return summary.exit_code
