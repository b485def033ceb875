"""`python -m pipeline train`: one learner run, resumable.

    python -m pipeline train --algo {iddpg,maddpg} --scale {3,5,10} [--obstacles] --seed S --steps N --out DIR
    python -m pipeline train --algo hmaddpg --scale {3,5,10} [--obstacles] --seed S --steps N \
        --skills PATH/skills.pt [--interval 5] --out DIR

Running the same command again with the same --out resumes from the last checkpoint.
"""

from __future__ import annotations

import argparse
import dataclasses

from pipeline.env import SwarmConfig

from . import HIERARCHICAL, LEARNERS
from .base import DDPGConfig
from .hmaddpg import HIGH_LEVEL_LEARNER, REWARD_MODES, HierarchyConfig
from .train import TrainConfig

DEFAULTS = TrainConfig()
HDEFAULTS = HierarchyConfig()


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--algo", choices=sorted(LEARNERS), required=True)
    p.add_argument("--scale", type=int, choices=(3, 5, 10), required=True, help="UAVs per team")
    p.add_argument("--obstacles", action="store_true", help="two obstacle discs per episode")
    p.add_argument("--seed", type=int, default=DEFAULTS.seed)
    p.add_argument("--steps", type=int, default=DEFAULTS.steps, help="environment steps (arena-steps)")
    p.add_argument("--out", required=True, help="run folder (resumed when it holds a checkpoint)")
    p.add_argument("--num-envs", type=int, default=DEFAULTS.num_envs, help="arenas stepped at once")
    p.add_argument("--eval-every", type=int, default=DEFAULTS.eval_every, help="environment steps between evaluations")
    p.add_argument("--eval-episodes", type=int, default=DEFAULTS.eval_episodes, help="fixed evaluation episodes")
    p.add_argument("--ckpt-every", type=int, default=DEFAULTS.ckpt_every, help="environment steps between checkpoints")
    p.add_argument("--threads", type=int, default=DEFAULTS.threads, help="torch threads")
    p.add_argument("--state", choices=("agent_specific", "concat"), default="agent_specific",
                   help="critic state: agent-specific global state or concatenated observations")
    p.add_argument("--enemy", default=DEFAULTS.env.enemy, help="blue team policy (a registered name)")
    p.add_argument("--no-action-mask", action="store_true", help="ablation: actor logits unmasked")
    p.add_argument("--no-death-mask", action="store_true", help="ablation: dead agents not masked")
    p.add_argument("--no-record", action="store_true", help="skip the final Rerun recordings")
    p.add_argument("--keep-checkpoint", action="store_true", help="keep ckpt/ (with the replay) after the end")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE",
                   help="override a learner hyperparameter, e.g. --set update_every=20 (repeatable)")
    h = p.add_argument_group("hierarchy (--algo hmaddpg)")
    h.add_argument("--skills", default=None, help="pretrained skills.pt (`python -m pipeline pretrain`); "
                   "without it the scripted low level flies the macros")
    h.add_argument("--interval", type=int, default=HDEFAULTS.interval, help="primitive steps per macro decision")
    h.add_argument("--no-fire-interrupt", action="store_true",
                   help="literal macros: Fire only when the high level chose it")
    h.add_argument("--smdp-discount", action="store_true", help="gamma^k targets instead of eq. 7's gamma")
    h.add_argument("--reward", choices=REWARD_MODES, default=HDEFAULTS.reward,
                   help="each UAV's own reward (paper) or the team's mean")
    h.add_argument("--obstacle-guard", action="store_true",
                   help="the scripted obstacle swerve overrides the skills where it applies [ours, off]")


def parse_overrides(cls, items: list[str], fixed: tuple[str, ...] = ()) -> dict:
    """`--set FIELD=VALUE` items -> field values of the dataclass `cls`, typed by its fields'
    annotations (bool, int, float, a comma-separated tuple of ints, else the string)."""
    types = {f.name: f.type for f in dataclasses.fields(cls)}
    settable = sorted(set(types) - set(fixed))
    values = {}
    for item in items:
        name, _, raw = item.partition("=")
        if name not in settable:
            raise SystemExit(f"--set {item}: unknown or not settable {cls.__name__} field; "
                             f"known: {', '.join(settable)}")
        kind = types[name]
        if kind == "bool":
            values[name] = raw.lower() in ("1", "true", "yes", "on")
        elif kind == "int":
            values[name] = int(raw)
        elif kind == "float":
            values[name] = float(raw)
        elif kind.startswith("tuple"):
            values[name] = tuple(int(x) for x in raw.split(","))
        else:
            values[name] = raw
    return values


def learner_config(overrides: list[str], algo: str = "maddpg", **switches) -> DDPGConfig:
    """The learner's hyperparameters: defaults (the high level's own, HIGH_LEVEL_LEARNER, for
    h-MADDPG), the switches, then --set."""
    base = dict(HIGH_LEVEL_LEARNER) if algo in HIERARCHICAL else {}
    return DDPGConfig(**{**base, **switches, **parse_overrides(DDPGConfig, overrides)})


def run(args: argparse.Namespace) -> int:
    from .train import train

    env = SwarmConfig(n_per_team=args.scale, obstacles=args.obstacles, state_mode=args.state, enemy=args.enemy)
    learner = learner_config(args.set, args.algo, action_mask=not args.no_action_mask,
                             death_mask=not args.no_death_mask)
    hierarchy = None
    if args.algo in HIERARCHICAL:
        hierarchy = HierarchyConfig(skills=args.skills, interval=args.interval, fire_interrupt=not args.no_fire_interrupt,
                                    smdp_discount=args.smdp_discount, reward=args.reward,
                                    obstacle_guard=args.obstacle_guard)
    elif args.skills is not None:
        raise SystemExit(f"--skills is for --algo {'/'.join(HIERARCHICAL)}")
    cfg = TrainConfig(algo=args.algo, seed=args.seed, steps=args.steps, num_envs=args.num_envs,
                      eval_every=args.eval_every, eval_episodes=args.eval_episodes, ckpt_every=args.ckpt_every, threads=args.threads,
                      record=not args.no_record, keep_checkpoint=args.keep_checkpoint, env=env, learner=learner,
                      hierarchy=hierarchy)
    table = train(cfg, args.out, progress=not args.no_progress)
    last = table.iloc[-1]
    print(f"{cfg.algo} {args.scale}v{args.scale} seed {args.seed}: {int(last.env_steps)} env steps, "
          f"win rate {last.win_rate:.2f} (best {table.win_rate.max():.2f}); table {args.out}/eval.parquet")
    return 0
