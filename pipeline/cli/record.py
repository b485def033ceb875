"""`python -m pipeline record`: play one episode and write it to a Rerun .rrd file."""

from __future__ import annotations

import argparse
from pathlib import Path

from pipeline.core.errors import UserError
from pipeline.env import ENEMY_POLICIES, SwarmConfig
from pipeline.record.episode import make_policy, play_episode, policy_names, write_recording


def add_arguments(p: argparse.ArgumentParser) -> None:

    p.add_argument("--scale", type=int, default=3, help="UAVs per team (the paper: 3, 5, 10)")
    p.add_argument("--obstacles", action="store_true", help="place the obstacle discs")
    p.add_argument(
        "--policy",
        choices=policy_names(),
        default="heuristic",
        help="red team policy (random: uniform over available actions)",
    )
    p.add_argument("--enemy", choices=sorted(ENEMY_POLICIES), default="heuristic", help="blue team policy")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--arena", type=int, default=0, help="replay this arena of a batch under --seed")
    p.add_argument("--no-detection", action="store_true", help="leave out the detection-range circles")
    p.add_argument("--out", type=Path, help="the .rrd file (default: results/recordings/cli/...)")


def run(args: argparse.Namespace) -> int:

    for flag, value in (("--seed", args.seed), ("--arena", args.arena)):
        if value < 0:
            raise UserError(f"{flag} must be >= 0, got {value}")
    try:
        cfg = SwarmConfig(n_per_team=args.scale, obstacles=args.obstacles, enemy=args.enemy)
    except ValueError as e:
        raise UserError(str(e)) from None
    out = args.out or default_out(args)
    if out.is_dir():  # refused before the episode is played
        raise UserError(f"--out {out}: is a directory, not an .rrd file")
    trace = play_episode(cfg, make_policy(cfg, args.policy, args.seed), args.seed, arena=args.arena)
    try:
        write_recording(trace, cfg, out, detection=not args.no_detection)
    except UserError as err:
        raise UserError(f"--out {out}: " + str(err).removeprefix(f"cannot write {out}: ")) from None
    verdict = {1: "red wins", 0: "draw", -1: "blue wins"}[trace.outcome]
    print(f"wrote {out}: {trace.length} steps, {verdict} (red lost {trace.red_lost}, blue lost {trace.blue_lost})")
    print(f"open it with: rerun {out}")
    return 0


def default_out(args: argparse.Namespace) -> Path:
    n = args.scale
    obst = "_obstacles" if args.obstacles else ""
    name = f"{args.policy}_{n}v{n}{obst}_seed{args.seed}_arena{args.arena}.rrd"
    return Path("results/recordings/cli") / name
