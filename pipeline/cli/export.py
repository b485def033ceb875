"""`python -m pipeline export`: a finished run of yours as a policy file, to play, record, fly as
an enemy or share.

    python -m pipeline export results/runs/m3                 # -> results/runs/m3/policy
    python -m pipeline export results/runs/m3 --out my_policies/m3

The file is what `pipeline.zoo.export_policy` writes (an h-MADDPG run's skills file beside it,
under skills/); `play`, `record` and `--enemy` take the run folder itself as well, exporting it
the same way for as long as they run.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from pipeline.core.errors import UserError


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("run", type=Path, help="a finished run folder (`python -m pipeline train --out`)")
    p.add_argument("--out", type=Path, help="the policy's folder (default: RUN/policy); must not hold one yet")


def run(args: argparse.Namespace) -> int:
    from pipeline.zoo.policy import POLICY_FILE, RUN_FILE, export_policy, run_source

    if not (args.run / RUN_FILE).is_file():
        what = "does not exist" if not args.run.exists() else f"holds no {RUN_FILE} (not a finished run)"
        raise UserError(f"{args.run} {what}")
    out = args.out or args.run / "policy"
    if (out / POLICY_FILE).exists():
        raise UserError(f"--out {out}: already holds a {POLICY_FILE}; give another --out")
    if out.exists() and not out.is_dir():
        raise UserError(f"--out {out}: is a file, not a folder")
    hashes = export_policy(args.run, out, run_source(args.run))
    print(f"wrote {out / POLICY_FILE}: policy:{hashes['policy']}")
    print(f"play it: python -m pipeline play --policy {out}  (as blue: --enemy {out})")
    return 0
