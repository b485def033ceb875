"""`python -m pipeline reproduce`: run every stage that is not cached yet.

    python -m pipeline reproduce --profile {smoke,quick,paper} [--executor local|ray] [--jobs N]
                                 [--stages S ...] [--runs PATTERN ...] [--results DIR]
                                 [--set KEY=VALUE ...]

The stages come from the registry `stages.ALL` (a list of `Stage`s, or of modules that each
expose `STAGE`). A bad profile, stage, `--set` key or config key is one error line and exit
code 2, before anything is written. `status_cli` shares the arguments below.
"""

from __future__ import annotations

import argparse
import shlex
import sys
from pathlib import Path

from pipeline.cli.flags import add_set
from pipeline.core.errors import UserError
from pipeline.engine import graph
from pipeline.engine.executors import _import_ray, make_executor
from pipeline.engine.profiles import PROFILES, Profile, get_profile, parse_overrides
from pipeline.engine.spec import DEFAULT_REGISTRY, Stage, load_stages

DEFAULT_RESULTS = Path("results")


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
    p.add_argument("--results", type=Path, default=DEFAULT_RESULTS, help="results directory (default results/)")
    add_set(
        p,
        help="override a config value in every run that has KEY (dotted for nested keys, "
        "a budget key changes the budget); repeatable",
        dest="overrides",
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
        "--jobs", type=int, default=None, help="runs at once (default: the CPUs of this machine, or of the Ray cluster)"
    )
    p.add_argument(
        "--ray-address",
        default=None,
        help="Ray cluster to join ('auto' for the running one); default starts a local Ray",
    )
    p.add_argument("--keep-checkpoints", action="store_true", help="keep ckpt/ of finished runs")


def resolve_common(args: argparse.Namespace) -> tuple[list[Stage], Profile]:
    """The stages and the profile; a bad --results, profile, --set or registry is a UserError."""
    check_results(args.results)
    try:
        profile = get_profile(args.profile, parse_overrides(args.overrides))
        return load_stages(args.stages_module), profile
    except ValueError as err:
        raise UserError(str(err)) from None


def check_results(results: Path) -> None:
    """A --results that exists must be a folder (one that does not is made when runs start)."""
    blocking = next((p for p in (results, *results.parents) if p.exists() and not p.is_dir()), None)
    if blocking is not None:
        raise UserError(f"--results {results}: {blocking} is a file, not a directory")


def run(args: argparse.Namespace) -> int:

    if args.jobs is not None and args.jobs < 1:
        raise UserError(f"--jobs must be >= 1, got {args.jobs}")
    try:
        stages, profile = resolve_common(args)
        plan = graph.build_plan(stages, profile, args.stages, args.runs)
        graph.check_configs(plan)
        if args.executor == "ray":
            _import_ray()
    except (ValueError, RuntimeError) as err:  # build_plan's and check_configs' refusals, a missing Ray
        raise UserError(str(err)) from None

    def executor():

        return make_executor(args.executor, args.jobs, address=args.ray_address)

    command = "python -m pipeline " + " ".join(shlex.quote(a) for a in sys.argv[1:])
    try:
        summary = graph.execute(
            plan, args.results, executor, args.jobs, command=command, keep_checkpoints=args.keep_checkpoints
        )
    except RuntimeError as err:  # the results lock, a missing Ray
        raise UserError(str(err)) from None
    return summary.exit_code
