"""`python -m pipeline pull --remote URL`: bring a profile's runs that a remote cache holds.

    python -m pipeline pull --remote URL [--profile P] [--stages S ...] [--runs PATTERN ...] [--results DIR]

The runs are those `reproduce` with the same arguments would run (their keys); each that is
not done here and that the remote holds is downloaded, checked file by file against the
remote's manifest and its DONE (pipeline/engine/remote.py), and only then put in the cache;
one that fails is moved to `<results>/quarantine/` and left for `reproduce` to train (exit
status 1). Policy files are not pulled: this folder's plan names only the ones its stores
hold (a worker without them pulls them itself). `reproduce --remote URL` does this first.
"""

from __future__ import annotations

import argparse
import sys

from pipeline.cli.push import add_remote_argument
from pipeline.cli.reproduce import add_common_arguments, resolve_common
from pipeline.core.errors import UserError
from pipeline.engine import graph
from pipeline.engine.remote import open_remote
from pipeline.engine.sync import pull_plan


def add_arguments(p: argparse.ArgumentParser) -> None:
    add_remote_argument(p)
    add_common_arguments(p)


def run(args: argparse.Namespace) -> int:
    remote = open_remote(args.remote)
    stages, profile = resolve_common(args)
    try:
        plan = graph.build_plan(stages, profile, args.stages, args.runs)
    except ValueError as err:
        raise UserError(str(err)) from None
    try:
        pulled, refused = pull_plan(plan, args.results, remote, sys.stderr)
    except RuntimeError as err:  # the results lock
        raise UserError(str(err)) from None
    print(f"pull ({profile.name}): {len(plan.runs)} runs, {pulled} pulled from {remote.shown}, {refused} refused")
    return 1 if refused else 0
