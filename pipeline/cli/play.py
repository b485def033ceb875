"""`python -m pipeline play`: a published policy against a blue team, at the policy's own scale.

    python -m pipeline play --policy results/policies/train_high/hmaddpg_3v3_s0 --enemy pursuit
    python -m pipeline play --policy policy:<sha256> --enemy policy:<sha256 of another> --episodes 500 --seed 77000

The episodes are episode 0 of arenas 0..episodes-1 of a SwarmBatch seeded with --seed
(`pipeline.zoo.Policy.evaluate`); the default seed is the scale's evaluation seed.
"""

from __future__ import annotations

import argparse
import dataclasses
import json

from pipeline.core.errors import UserError
from pipeline.env import ENEMY_POLICIES
from pipeline.env.registry import is_enemy
from pipeline.env.rng import eval_seed
from pipeline.zoo import load_policy


def enemy_name(text: str) -> str:
    """A registered team policy's name or `policy:<sha256>` (argparse type)."""
    if not is_enemy(text):
        raise argparse.ArgumentTypeError(
            f"{text!r} is neither a registered team ({', '.join(sorted(ENEMY_POLICIES))}) nor policy:<sha256>"
        )
    return text


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--policy", required=True, help="a policy.pt, its folder, or policy:<sha256>")
    p.add_argument(
        "--enemy", type=enemy_name, default="heuristic", help="blue team: a registered name or policy:<sha256>"
    )
    p.add_argument("--episodes", type=int, default=100, help="episodes, one per arena (default 100)")
    p.add_argument("--seed", type=int, default=None, help="the episodes' stream (default: the scale's evaluation seed)")
    p.add_argument("--json", action="store_true", help="print every statistic as one JSON object")


def run(args: argparse.Namespace) -> int:
    if args.episodes < 1:
        raise UserError(f"--episodes must be >= 1, got {args.episodes}")
    if args.seed is not None and args.seed < 0:
        raise UserError(f"--seed must be >= 0, got {args.seed}")
    policy = load_policy(args.policy)
    env = dataclasses.replace(policy.config.env, enemy=args.enemy)
    seed = eval_seed(env) if args.seed is None else args.seed
    try:
        stats = policy.evaluate(env, args.episodes, seed)
    except ValueError as err:  # an enemy policy of another scale
        raise UserError(str(err)) from None
    if args.json:
        print(
            json.dumps({"policy": policy.name, "enemy": args.enemy, "episodes": args.episodes, "seed": seed, **stats})
        )
        return 0
    n = env.n_per_team
    print(
        f"{policy.name} vs {args.enemy} ({n}v{n}, {args.episodes} episodes, seed {seed}): "
        f"win_rate {stats['win_rate']:.4f}  draw_rate {stats['draw_rate']:.4f}  loss_rate {stats['loss_rate']:.4f}"
    )
    return 0
