"""`python -m pipeline calibrate`: print and optionally save the calibration table."""

from __future__ import annotations

import argparse

from .calibrate import calibration_table


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--episodes", type=int, default=1000, help="episodes per row")
    p.add_argument("--scales", type=int, nargs="+", default=[3, 5, 10])
    p.add_argument("--obstacles", choices=["off", "on", "both"], default="both")
    p.add_argument("--out", help="write the table as CSV here")


def run(args: argparse.Namespace) -> int:
    import pandas as pd

    if args.episodes < 1:
        raise SystemExit("--episodes must be >= 1")
    obst = {"off": (False,), "on": (True,), "both": (False, True)}[args.obstacles]
    table = pd.DataFrame(calibration_table(args.episodes, tuple(args.scales), obst))
    print(table.to_string(index=False, float_format=lambda v: f"{v:.3f}"))
    if args.out:
        table.to_csv(args.out, index=False, float_format="%.4f")
    return 0
