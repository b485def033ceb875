"""`python -m pipeline push --remote URL`: share a results folder's done runs and policy files.

    python -m pipeline push --remote URL [--results DIR]

Every run of `<results>/cache/` that is done (its DONE manifest checked against its files)
and whose DONE the remote does not hold already is uploaded under a prefix of its own, its
pointer written last (pipeline/engine/remote.py), so a push killed halfway leaves the remote
as it was. Every policy and skills file of the folder's own store, `<results>/policies/`, is
uploaded under `<url>/policies/<sha256>/` where the remote lacks it (`reproduce --executor
ray --remote` pushes those of every store its runs name). Runs that are not done are left
out and counted.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from pipeline.core.errors import UserError
from pipeline.engine import cache
from pipeline.engine.remote import open_remote


def add_remote_argument(p: argparse.ArgumentParser, required: bool = True) -> None:
    p.add_argument(
        "--remote",
        required=required,
        metavar="URL",
        help="a remote cache: any fsspec URL (file:///srv/cache, s3://bucket/prefix); credentials "
        "from the backend's own places (for S3 the AWS environment and config files)",
    )


def add_arguments(p: argparse.ArgumentParser) -> None:
    add_remote_argument(p)
    p.add_argument("--results", type=Path, default=Path("results"), help="results directory (default results/)")


def run(args: argparse.Namespace) -> int:
    remote = open_remote(args.remote)
    root = cache.cache_root(args.results)
    if not args.results.is_dir():
        raise UserError(f"--results {args.results}: no such folder")
    pushed = held = not_done = 0
    for rdir in sorted(p for p in root.iterdir() if p.is_dir() and not p.name.startswith(".")) if root.is_dir() else []:
        if cache.inspect(rdir).state != "done":
            not_done += 1
        elif remote.push_run(rdir, rdir.name):
            pushed += 1
        else:
            held += 1
    policies = remote.push_policies([args.results / "policies"])
    print(
        f"push: {pushed} run(s) uploaded to {remote.shown}, {held} already there, {not_done} not done (left out); "
        f"{policies} policy file(s) uploaded"
    )
    return 0
