"""`python -m pipeline pretrain`: pretrain the five low-level skills and report their quality.

    python -m pipeline pretrain --out DIR [--steps N] [--seed S] [--scale 3] [--no-obstacles]

Every flag sets a `PretrainConfig` field (`pipeline/cli/flags.py`); `--set KEY=VALUE` sets any
field by its dotted key (`--set gamma=0.95`, `--set env.dt=0.5`).
Writes DIR/skills.pt (the frozen skills for `train --algo hmaddpg --skills DIR/skills.pt`),
DIR/skill_quality.parquet (pretrained vs scripted vs random on fixed episodes), the learning
log DIR/pretrain.parquet and DIR/config.json. A folder holding a finished run of the same
configuration is reused as it is.
"""

from __future__ import annotations

import argparse

from pipeline.cli.flags import Flag, add_flags, add_set, changes
from pipeline.core.errors import UserError
from pipeline.core.fields import apply_overrides
from pipeline.training.config import PretrainConfig

DEFAULTS = PretrainConfig()
FLAGS = (
    Flag("steps"),
    Flag("seed"),
    Flag("env.n_per_team", "--scale", "UAVs per team of the training arenas"),
    Flag("env.obstacles", help="pretrain in arenas without the obstacle discs"),
    Flag(
        "env.enemy",
        "--opponents",
        "blue team of the training arenas: a registered name, mix:NAME+NAME*W or a policy (as play --enemy takes it)",
    ),
    Flag("num_envs"),
    Flag("interval"),
    Flag("threads"),
)


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", required=True, help="output folder")
    add_flags(p, DEFAULTS, FLAGS)
    # not a plain field: 0 skips the report (the config then keeps 1)
    p.add_argument(
        "--quality-episodes",
        type=int,
        default=DEFAULTS.quality_episodes,
        help=f"episodes of the quality report (0: skip it; default: {DEFAULTS.quality_episodes})",
    )
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    add_set(p, "gamma=0.95")


def config_from(args: argparse.Namespace) -> PretrainConfig:
    """The run's config; a refused flag or --set value is a UserError naming the field."""
    if args.quality_episodes < 0:
        raise UserError(f"--quality-episodes must be >= 0 (0 skips the report), got {args.quality_episodes}")
    values, labels = changes(args, DEFAULTS, FLAGS)
    if "env.enemy" in values:  # the policy zoo (torch, pandas) only for a team named: other refusals come at once
        from pipeline.cli.teams import opponents

        opponents(values, labels)
    values = {"quality_episodes": max(args.quality_episodes, 1), **values}
    labels = {"quality_episodes": f"--quality-episodes {args.quality_episodes}", **labels}
    return apply_overrides(DEFAULTS, values, labels)


def run(args: argparse.Namespace) -> int:
    cfg = config_from(args)
    # the skills' loop (torch) and its table (pandas) load once the config holds: a refused flag answers at once
    import pandas as pd

    from pipeline.training.pretrain import pretrain

    path, table = pretrain(cfg, args.out, progress=not args.no_progress, quality=args.quality_episodes > 0)
    print(f"skills: {path}")
    if table is not None:
        cols = ["low_level", "macro", "r_int", "dist_change_m", "reached", "hits", "died"]
        with pd.option_context("display.width", 200, "display.precision", 3):
            print(
                table[~table.obstacles][cols]
                .pivot(index="macro", columns="low_level", values=["r_int", "reached", "hits"])
                .to_string()
            )
        print(f"quality table: {args.out}/skill_quality.parquet")
    return 0
