"""`python -m pipeline calibrate`: print and optionally save a calibration table.

Without `--macro`, scripted red teams against the enemy (`pipeline.env.calibrate`, DESIGN.md
section 3); with it, the macro references over the scripted low level in every setting of
`pipeline.hierarchy.calibrate.SETTINGS`, a line per row as it is done.
"""

from __future__ import annotations

import argparse
import csv
import os
from pathlib import Path

from pipeline.core.errors import UserError
from pipeline.core.progress import progress
from pipeline.env.config import SwarmConfig
from pipeline.env.rng import CALIBRATION_SEED

OBSTACLES = {"off": (False,), "on": (True,), "both": (False, True)}


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--macro",
        action="store_true",
        help="the macro references over the scripted low level, per setting (interval, fire interrupt)",
    )
    p.add_argument("--episodes", type=int, default=1000, help="episodes per row")
    p.add_argument(
        "--scales", type=int, nargs="+", default=[3, 5, 10], help="UAVs per team, a row each (default 3 5 10)"
    )
    p.add_argument("--obstacles", choices=list(OBSTACLES), default=None, help="default: both; with --macro, off")
    p.add_argument(
        "--seed",
        type=int,
        default=CALIBRATION_SEED,
        help=f"the episodes' stream (default {CALIBRATION_SEED}, the calibration seed)",
    )
    p.add_argument("--out", help="write the table as CSV here")


def run(args: argparse.Namespace) -> int:
    # pandas and the hierarchy load here, not when the parser is built: --help answers at once
    import pandas as pd

    from pipeline.env.calibrate import calibration_table
    from pipeline.hierarchy.calibrate import settings_table

    check_arguments(args)
    obst = OBSTACLES[args.obstacles or ("off" if args.macro else "both")]
    if args.macro:
        rows = [
            row
            for o in obst
            for row in settings_table(args.episodes, tuple(args.scales), obstacles=o, seed=args.seed, verbose=True)
        ]
        if args.out:
            _write(args.out, lambda out: _write_rows(out, rows))
        return 0
    rows = calibration_table(
        args.episodes, tuple(args.scales), obst, seed=args.seed, each=lambda cases: progress(cases, "calibrate", "row")
    )
    table = pd.DataFrame(rows)
    print(table.to_string(index=False, float_format=lambda v: f"{v:.3f}"))
    if args.out:
        _write(args.out, lambda out: table.to_csv(out, index=False, float_format="%.4f"))
    return 0


def check_arguments(args: argparse.Namespace) -> None:
    """Refused now, not after the first scale's episodes."""
    if args.episodes < 1:
        raise UserError(f"--episodes must be >= 1, got {args.episodes}")
    if args.seed < 0:
        raise UserError(f"--seed must be >= 0, got {args.seed}")
    for n in args.scales:
        try:
            SwarmConfig(n_per_team=n)
        except ValueError as err:
            raise UserError(f"--scales {n}: {err}") from None
    if args.out:
        check_out(Path(args.out))


def check_out(out: Path) -> None:
    """Refuse an --out the table cannot be written to before the episodes are played."""
    if out.is_dir():
        raise UserError(f"--out {out}: is a directory, not a .csv file")
    if not out.parent.is_dir():
        raise UserError(f"--out {out}: {out.parent} is not an existing directory")
    if not os.access(out.parent, os.W_OK) or (out.exists() and not os.access(out, os.W_OK)):
        raise UserError(f"--out {out}: not writable")


def _write(out: str, write) -> None:
    """`write(out)`, an error there one line naming --out."""
    try:
        write(out)
    except OSError as err:
        raise UserError(f"--out {out}: cannot write: {err.strerror or err}") from None


def _write_rows(out: str, rows: list[dict]) -> None:
    with open(out, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
