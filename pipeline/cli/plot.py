"""`python -m pipeline plot`: the learning curves of runs of yours, from their eval.parquet.

    python -m pipeline plot results/runs/m3                      # -> curves.png
    python -m pipeline plot results/runs/m3 results/runs/h3 --out m3_vs_h3.png

Win, draw and loss rates against env steps, a panel each, a curve per run, labelled from the
run's config.json as a policy is named (maddpg_3v3_s0; the folder's name where two would
read the same); the style of the report's figures (`pipeline.report.figures.runs_figure`). A run still
training plots the evaluations it has so far.
"""

from __future__ import annotations

import argparse
import json
from collections import Counter
from pathlib import Path

from pipeline.core.errors import UserError


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("runs", nargs="+", type=Path, metavar="RUN", help="a run folder of `train` (its eval.parquet)")
    p.add_argument("--out", type=Path, default=Path("curves.png"), help="the PNG to write (default: curves.png)")
    p.add_argument("--force", action="store_true", help="overwrite the PNG if it exists")


def run(args: argparse.Namespace) -> int:
    # pandas and matplotlib load here, not when the parser is built: --help answers at once
    import pandas as pd

    from pipeline.report.figures import runs_figure
    from pipeline.report.io import save_png

    if args.out.is_dir():
        raise UserError(f"--out {args.out}: is a directory, not a .png file")
    if args.out.exists() and not args.force:
        raise UserError(f"--out {args.out}: exists; --force overwrites it, or give another --out")
    tables = []
    for run_dir in args.runs:
        path = run_dir / "eval.parquet"
        if not path.is_file():
            raise UserError(f"{run_dir}: no eval.parquet (a run folder of `python -m pipeline train`)")
        try:
            tables.append(pd.read_parquet(path, columns=["env_steps", "win_rate", "draw_rate", "loss_rate"]))
        except Exception as exc:  # pyarrow raises several kinds for a file that is not its own
            raise UserError(f"{path} is corrupt or not an evaluation table ({exc.__class__.__name__})") from None
    labels = run_labels(args.runs)
    fig = runs_figure(list(zip(labels, tables)))
    try:
        save_png(args.out, fig)
    except OSError as err:
        raise UserError(f"--out {args.out}: cannot be written ({err.strerror})") from None
    print(f"wrote {args.out}: {', '.join(labels)}")
    return 0


def run_labels(runs: list[Path]) -> list[str]:
    """Each run's name from its config.json (`pipeline.zoo.policy.policy_name`: maddpg_3v3_s0),
    its folder's name after it where two would read the same, or alone without a config."""
    from pipeline.zoo.policy import policy_name

    labels = []
    for run_dir in runs:
        try:
            cfg = json.loads((run_dir / "config.json").read_text())
            env = cfg["env"]
            labels.append(policy_name(cfg["algo"], int(env["n_per_team"]), bool(env["obstacles"]), int(cfg["seed"])))
        except (OSError, ValueError, KeyError, TypeError):
            labels.append(run_dir.resolve().name)
    twice = {label for label, count in Counter(labels).items() if count > 1}
    return [f"{label} ({run_dir.resolve().name})" if label in twice else label for label, run_dir in zip(labels, runs)]
