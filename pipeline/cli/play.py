"""`python -m pipeline play`: a policy against a blue team, at the policy's own scale.

    python -m pipeline play --policy results/policies/train_high/hmaddpg_3v3_s0 --enemy pursuit
    python -m pipeline play --policy results/runs/m3 --enemy results/runs/m2   # your own runs
    python -m pipeline play --policy c80555c6 --enemy policy:<sha256 of another> --episodes 500 --seed 77000

The episodes are episode 0 of arenas 0..episodes-1 of a SwarmBatch seeded with --seed
(`pipeline.zoo.Policy.evaluate`); the default seed is the scale's evaluation seed.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys

from pipeline.core.errors import UserError
from pipeline.core.progress import progress_bar

POLICY_HELP = (
    "a finished run folder, a policy folder or its policy.pt, policy:<sha256>, "
    "or a unique prefix of 8 or more of its hex digits"
)
ENEMY_HELP = f"blue team: a scripted team (default heuristic), mix:NAME+NAME*W, or a policy ({POLICY_HELP})"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--policy", required=True, help=f"red team: {POLICY_HELP}")
    p.add_argument("--enemy", default="heuristic", help=ENEMY_HELP)
    p.add_argument("--episodes", type=int, default=100, help="episodes, one per arena (default 100)")
    p.add_argument("--seed", type=int, default=None, help="the episodes' stream (default: the scale's evaluation seed)")
    p.add_argument("--json", action="store_true", help="print every statistic as one JSON object")


def run(args: argparse.Namespace) -> int:
    # the policies' modules (torch) load here, not when the parser is built: --help answers at once
    from pipeline.cli import teams
    from pipeline.env.rng import eval_seed

    if args.episodes < 1:
        raise UserError(f"--episodes must be >= 1, got {args.episodes}")
    if args.seed is not None and args.seed < 0:
        raise UserError(f"--seed must be >= 0, got {args.seed}")
    policy = teams.learned(args.policy, "--policy")
    enemy = teams.enemy(args.enemy)
    env = dataclasses.replace(policy.config.env, enemy=enemy)
    seed = eval_seed(env) if args.seed is None else args.seed
    for line in teams.conditions_warnings(enemy, env):
        print(line, file=sys.stderr)
    # every arena plays at once, so the bar counts the simulator's steps, not episodes
    with progress_bar(env.max_steps, f"{policy.name} vs {args.enemy}") as bar:
        try:
            stats = policy.evaluate(env, args.episodes, seed, on_step=lambda _: bar.update(1))
        except ValueError as err:  # an enemy policy of another scale
            raise UserError(f"--enemy {args.enemy}: {err}") from None
    if args.json:
        print(json.dumps({"policy": policy.name, "enemy": enemy, "episodes": args.episodes, "seed": seed, **stats}))
        return 0
    n = env.n_per_team
    print(
        f"{policy.name} vs {args.enemy} ({n}v{n}, {args.episodes} episodes, seed {seed}): "
        f"win_rate {stats['win_rate']:.4f}  draw_rate {stats['draw_rate']:.4f}  loss_rate {stats['loss_rate']:.4f}"
    )
    return 0
