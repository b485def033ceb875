"""`python -m pipeline record`: play one episode and write it to a Rerun .rrd file.

    python -m pipeline record --policy pursuit --enemy flank --scale 5
    python -m pipeline record --policy results/runs/m3 --enemy heuristic --obstacles

The default file, results/recordings/cli/<red>_vs_<blue>_<scale>[_obstacles]_seed<S>_arena<A>.rrd,
names both teams, so that two recordings that differ in anything the flags set are two files;
an existing file is kept unless --force.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from pipeline.cli.play import ENEMY_HELP, POLICY_HELP
from pipeline.core.errors import UserError
from pipeline.core.fields import in_flag_words


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--scale", type=int, default=None, help="UAVs per team (the paper: 3, 5, 10; default 3, or the policy's)"
    )
    p.add_argument("--obstacles", action="store_true", help="place the obstacle discs")
    p.add_argument(
        "--policy",
        default="heuristic",
        help=f"red team: random, a scripted team as for --enemy (default heuristic), or a policy ({POLICY_HELP})",
    )
    p.add_argument("--enemy", default="heuristic", help=ENEMY_HELP)
    p.add_argument("--seed", type=int, default=0, help="the batch's seed, as in play and evaluation (default 0)")
    p.add_argument("--arena", type=int, default=0, help="replay this arena of a batch under --seed (default 0)")
    p.add_argument("--no-detection", action="store_true", help="leave out the detection-range circles")
    p.add_argument("--out", type=Path, help="the .rrd file (default: results/recordings/cli/..., module docstring)")
    p.add_argument("--force", action="store_true", help="overwrite the .rrd file if it exists")


def run(args: argparse.Namespace) -> int:
    # the simulator, torch and rerun load here, not when the parser is built: --help answers at once
    from pipeline.cli import teams
    from pipeline.record.episode import play_episode, write_recording

    for flag, value in (("--seed", args.seed), ("--arena", args.arena)):
        if value < 0:
            raise UserError(f"{flag} must be >= 0, got {value}")
    enemy = teams.enemy(args.enemy)
    cfg, policy, labels, red = _red_team(args, enemy)
    for line in teams.conditions_warnings(enemy, cfg):
        print(line, file=sys.stderr)
    out = args.out or default_out(red, cfg, args)
    if out.is_dir():  # refused before the episode is played
        raise UserError(f"--out {out}: is a directory, not an .rrd file")
    if out.exists() and not args.force:
        raise UserError(f"--out {out}: exists; --force overwrites it, or give another --out")
    try:
        trace = play_episode(cfg, policy, args.seed, arena=args.arena, labels_fn=labels)
    except ValueError as err:  # a learned enemy of another scale
        raise UserError(f"--enemy {args.enemy}: {err}") from None
    try:
        write_recording(trace, cfg, out, detection=not args.no_detection)
    except UserError as err:
        raise UserError(f"--out {out}: " + str(err).removeprefix(f"cannot write {out}: ")) from None
    verdict = {1: "red wins", 0: "draw", -1: "blue wins"}[trace.outcome]
    print(f"wrote {out}: {trace.length} steps, {verdict} (red lost {trace.red_lost}, blue lost {trace.blue_lost})")
    print(f"open it with: python -m pipeline view {out}")
    return 0


def _red_team(args: argparse.Namespace, enemy: str):
    """(scenario, policy, labels_fn, red's name) of --policy: a scripted team at --scale, or a
    policy at its own scale (its scenario, with --obstacles added)."""
    from pipeline.cli import teams
    from pipeline.env import SwarmConfig
    from pipeline.record.episode import make_policy, policy_names

    if args.policy in policy_names():
        try:
            cfg = SwarmConfig(n_per_team=3 if args.scale is None else args.scale, obstacles=args.obstacles, enemy=enemy)
        except ValueError as e:
            raise UserError(f"--scale {args.scale}: {in_flag_words('--scale', str(e))}") from None
        return cfg, make_policy(cfg, args.policy, args.seed), None, args.policy
    learned = teams.learned(args.policy, "--policy", policy_names())
    mine = learned.config.env
    cfg = mine.replace(enemy=enemy, obstacles=args.obstacles or mine.obstacles)
    if args.scale is not None and args.scale != cfg.n_per_team:
        raise UserError(
            f"--scale {args.scale}: policy {learned.name} was trained at scale {mine.n_per_team} and flies only there"
        )
    if cfg.obstacles and not mine.obstacles:
        print(
            f"warning: red policy {learned.name} was trained without obstacles; here it flies among them",
            file=sys.stderr,
        )
    policy, labels = learned.recorder_policy()
    policy.__name__ = learned.name
    n = mine.n_per_team
    return cfg, policy, labels, learned.name.replace(f"_{n}v{n}", "").replace("_obstacles", "")


def default_out(red: str, cfg, args: argparse.Namespace) -> Path:
    from pipeline.cli.teams import file_label

    n = cfg.n_per_team
    obst = "_obstacles" if cfg.obstacles else ""
    name = f"{file_label(red)}_vs_{file_label(cfg.enemy)}_{n}v{n}{obst}_seed{args.seed}_arena{args.arena}.rrd"
    return Path("results/recordings/cli") / name
