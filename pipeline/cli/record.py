"""`python -m pipeline record`: play one episode and write it to a Rerun .rrd file."""

from __future__ import annotations

import argparse
from pathlib import Path

from pipeline.cli.play import enemy_name
from pipeline.core.errors import UserError
from pipeline.env import SwarmConfig
from pipeline.record.episode import make_policy, play_episode, policy_names, write_recording
from pipeline.zoo import load_policy


def add_arguments(p: argparse.ArgumentParser) -> None:

    p.add_argument(
        "--scale", type=int, default=None, help="UAVs per team (the paper: 3, 5, 10; default 3, or the policy's)"
    )
    p.add_argument("--obstacles", action="store_true", help="place the obstacle discs")
    p.add_argument(
        "--policy",
        default="heuristic",
        help=f"red team: one of {', '.join(policy_names())} (random: uniform over available actions), "
        "or a published policy (its policy.pt, its folder or policy:<sha256>)",
    )
    p.add_argument(
        "--enemy", type=enemy_name, default="heuristic", help="blue team: a registered name or policy:<sha256>"
    )
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--arena", type=int, default=0, help="replay this arena of a batch under --seed")
    p.add_argument("--no-detection", action="store_true", help="leave out the detection-range circles")
    p.add_argument("--out", type=Path, help="the .rrd file (default: results/recordings/cli/...)")


def run(args: argparse.Namespace) -> int:

    for flag, value in (("--seed", args.seed), ("--arena", args.arena)):
        if value < 0:
            raise UserError(f"{flag} must be >= 0, got {value}")
    cfg, policy, labels = _red_team(args)
    out = args.out or default_out(args, cfg)
    if out.is_dir():  # refused before the episode is played
        raise UserError(f"--out {out}: is a directory, not an .rrd file")
    try:
        trace = play_episode(cfg, policy, args.seed, arena=args.arena, labels_fn=labels)
    except ValueError as err:  # a learned enemy of another scale
        raise UserError(str(err)) from None
    try:
        write_recording(trace, cfg, out, detection=not args.no_detection)
    except UserError as err:
        raise UserError(f"--out {out}: " + str(err).removeprefix(f"cannot write {out}: ")) from None
    verdict = {1: "red wins", 0: "draw", -1: "blue wins"}[trace.outcome]
    print(f"wrote {out}: {trace.length} steps, {verdict} (red lost {trace.red_lost}, blue lost {trace.blue_lost})")
    print(f"open it with: rerun {out}")
    return 0


def _red_team(args: argparse.Namespace):
    """(scenario, policy, labels_fn) of --policy: a scripted team at --scale, or a published
    policy at its own scale (its scenario, with --obstacles added)."""
    if args.policy in policy_names():
        try:
            cfg = SwarmConfig(n_per_team=args.scale or 3, obstacles=args.obstacles, enemy=args.enemy)
        except ValueError as e:
            raise UserError(str(e)) from None
        return cfg, make_policy(cfg, args.policy, args.seed), None
    learned = load_policy(args.policy)
    cfg = learned.config.env.replace(enemy=args.enemy, obstacles=args.obstacles or learned.config.env.obstacles)
    if args.scale is not None and args.scale != cfg.n_per_team:
        raise UserError(f"--scale {args.scale}: policy {learned.name} flies {cfg.n_per_team}v{cfg.n_per_team}")
    policy, labels = learned.recorder_policy()
    policy.__name__ = learned.name
    return cfg, policy, labels


def default_out(args: argparse.Namespace, cfg: SwarmConfig) -> Path:
    n = cfg.n_per_team
    obst = "_obstacles" if cfg.obstacles else ""
    who = args.policy if args.policy in policy_names() else Path(str(args.policy)).name.removesuffix(".pt")
    name = f"{who}_{n}v{n}{obst}_seed{args.seed}_arena{args.arena}.rrd"
    return Path("results/recordings/cli") / name
