"""`python -m pipeline calibrate`: print and optionally save the calibration table."""

from __future__ import annotations

import argparse
import os
from pathlib import Path

from .calibrate import calibration_table


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--episodes", type=int, default=1000, help="episodes per row")
    p.add_argument("--scales", type=int, nargs="+", default=[3, 5, 10])
    p.add_argument("--obstacles", choices=["off", "on", "both"], default="both")
    p.add_argument("--out", help="write the table as CSV here")


def run(args: argparse.Namespace) -> int:
    import pandas as pd

    from pipeline.errors import UserError

    from .config import SwarmConfig

    if args.episodes < 1:
        raise UserError(f"--episodes must be >= 1, got {args.episodes}")
    for n in args.scales:             # refused now, not after the first scale's episodes
        try:
            SwarmConfig(n_per_team=n)
        except ValueError as err:
            raise UserError(f"--scales {n}: {err}") from None
    if args.out:
        check_out(Path(args.out))
    obst = {"off": (False,), "on": (True,), "both": (False, True)}[args.obstacles]
    table = pd.DataFrame(calibration_table(args.episodes, tuple(args.scales), obst))
    print(table.to_string(index=False, float_format=lambda v: f"{v:.3f}"))
    if args.out:
        try:
            table.to_csv(args.out, index=False, float_format="%.4f")
        except OSError as err:
            raise UserError(f"--out {args.out}: cannot write: {err.strerror or err}") from None
    return 0


def check_out(out: Path) -> None:
    """Refuse an --out the table cannot be written to before the episodes are played."""
    from pipeline.errors import UserError

    if out.is_dir():
        raise UserError(f"--out {out}: is a directory, not a .csv file")
    if not out.parent.is_dir():
        raise UserError(f"--out {out}: {out.parent} is not an existing directory")
    if not os.access(out.parent, os.W_OK) or (out.exists() and not os.access(out, os.W_OK)):
        raise UserError(f"--out {out}: not writable")
