"""`python -m pipeline pretrain`: pretrain the five low-level skills and report their quality.

    python -m pipeline pretrain --out DIR [--steps N] [--seed S] [--scale 3] [--no-obstacles]

Writes DIR/skills.pt (the frozen skills for `train --algo hmaddpg --skills DIR/skills.pt`),
DIR/skill_quality.parquet (pretrained vs scripted vs random on fixed episodes), the learning
log DIR/pretrain.parquet and DIR/config.json. A folder holding a finished run of the same
configuration is reused as it is.
"""

from __future__ import annotations

import argparse

from pipeline.env import SwarmConfig
from pipeline.errors import UserError

from .cli import config_errors, parse_overrides
from .pretrain import PretrainConfig

DEFAULTS = PretrainConfig()


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--steps", type=int, default=DEFAULTS.steps, help="environment steps (arena-steps) of collection")
    p.add_argument("--seed", type=int, default=DEFAULTS.seed)
    p.add_argument("--scale", type=int, default=DEFAULTS.env.n_per_team, help="UAVs per team of the training arenas")
    p.add_argument("--no-obstacles", action="store_true", help="train in arenas without obstacles")
    p.add_argument("--num-envs", type=int, default=DEFAULTS.num_envs, help="arenas stepped at once")
    p.add_argument("--interval", type=int, default=DEFAULTS.interval, help="primitive steps a drawn macro is held")
    p.add_argument("--quality-episodes", type=int, default=DEFAULTS.quality_episodes,
                   help="episodes of the quality report (0: skip it)")
    p.add_argument("--threads", type=int, default=DEFAULTS.threads, help="torch threads")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE",
                   help="override a PretrainConfig field, e.g. --set gamma=0.95 (repeatable)")


def config_from(args: argparse.Namespace) -> PretrainConfig:
    """The run's config; a refused flag or --set value is a UserError naming the field."""
    values = parse_overrides(PretrainConfig, args.set, fixed=("env", "steps", "seed"))
    if args.quality_episodes < 0:
        raise UserError(f"--quality-episodes must be >= 0 (0 skips the report), got {args.quality_episodes}")
    with config_errors(args.set):
        env = SwarmConfig(n_per_team=args.scale, obstacles=not args.no_obstacles)
        return PretrainConfig(**{"seed": args.seed, "steps": args.steps, "env": env, "num_envs": args.num_envs,
                                 "interval": args.interval, "quality_episodes": max(args.quality_episodes, 1),
                                 "threads": args.threads, **values})


def run(args: argparse.Namespace) -> int:
    import pandas as pd

    from .pretrain import pretrain

    cfg = config_from(args)
    path, table = pretrain(cfg, args.out, progress=not args.no_progress, quality=args.quality_episodes > 0)
    print(f"skills: {path}")
    if table is not None:
        cols = ["low_level", "macro", "r_int", "dist_change_m", "reached", "hits", "died"]
        with pd.option_context("display.width", 200, "display.precision", 3):
            print(table[~table.obstacles][cols].pivot(index="macro", columns="low_level",
                                                      values=["r_int", "reached", "hits"]).to_string())
        print(f"quality table: {args.out}/skill_quality.parquet")
    return 0
