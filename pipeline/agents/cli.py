"""`python -m pipeline train`: one learner run, resumable.

    python -m pipeline train --algo {iddpg,maddpg} --scale {3,5,10} [--obstacles] --seed S --steps N --out DIR
    python -m pipeline train --algo hmaddpg --scale {3,5,10} [--obstacles] --seed S --steps N \
        --skills PATH/skills.pt [--interval 5] --out DIR

Running the same command again with the same --out resumes from the last checkpoint.
"""

from __future__ import annotations

import argparse
import dataclasses
from contextlib import contextmanager
from pathlib import Path

from pipeline.env import SwarmConfig
from pipeline.errors import ConfigError, UserError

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


TRUE, FALSE = ("1", "true", "yes", "on"), ("0", "false", "no", "off")


def parse_overrides(cls, items: list[str], fixed: tuple[str, ...] = ()) -> dict:
    """`--set FIELD=VALUE` items -> field values of the dataclass `cls`, typed by its fields'
    annotations (bool, int, float, a comma-separated tuple of ints, else the string; `X | None`
    as X, with "none" for None). A malformed item, an unknown field or a value of the wrong
    type is a `ConfigError` naming the item and the field."""
    types = {f.name: f.type for f in dataclasses.fields(cls)}
    settable = sorted(set(types) - set(fixed))
    values = {}
    for item in items:
        name, eq, raw = item.partition("=")
        if not eq or not name:
            raise ConfigError(f"--set {item}: expected FIELD=VALUE, e.g. --set {settable[0]}=...")
        if name not in settable:
            raise ConfigError(f"--set {item}: unknown or not settable {cls.__name__} field; "
                              f"known: {', '.join(settable)}")
        values[name] = _parse_value(cls, name, str(types[name]).replace(" ", ""), raw, item)
    return values


def _parse_value(cls, name: str, kind: str, raw: str, item: str):
    def refuse(what: str):
        return ConfigError(f"--set {item}: {cls.__name__}.{name} must be {what}, got {raw!r}")

    if kind.endswith("|None"):
        if raw.lower() in ("none", "null", ""):
            return None
        kind = kind[: -len("|None")]
    if kind == "bool":
        if raw.lower() not in TRUE + FALSE:
            raise refuse(f"a bool ({'/'.join(TRUE)} or {'/'.join(FALSE)})")
        return raw.lower() in TRUE
    try:
        if kind == "int":
            return int(raw)
        if kind == "float":
            return float(raw)
        if kind.startswith("tuple"):
            return tuple(int(x) for x in raw.split(","))
    except ValueError:
        raise refuse({"int": "an integer", "float": "a float"}.get(kind, "comma-separated integers, e.g. 64,64")) from None
    return raw


@contextmanager
def config_errors(overrides: list[str]):
    """Turn the ValueError of a config's construction (a value out of range, from a flag or
    --set) into a UserError; one about a field that --set gave names the --set item."""
    try:
        yield
    except ValueError as err:
        message = str(err)
        for item in overrides:
            if f".{item.partition('=')[0]} " in message and not message.startswith("--set"):
                message = f"--set {item}: {message}"
                break
        if isinstance(err, UserError) and message == str(err):
            raise
        raise UserError(message) from err


def learner_config(overrides: list[str], algo: str = "maddpg", **switches) -> DDPGConfig:
    """The learner's hyperparameters: defaults (the high level's own, HIGH_LEVEL_LEARNER, for
    h-MADDPG), the switches, then --set."""
    base = dict(HIGH_LEVEL_LEARNER) if algo in HIERARCHICAL else {}
    values = parse_overrides(DDPGConfig, overrides)
    with config_errors(overrides):
        return DDPGConfig(**{**base, **switches, **values})


def run(args: argparse.Namespace) -> int:
    from .train import train

    if args.skills is not None and args.algo not in HIERARCHICAL:
        raise UserError(f"--skills is for --algo {'/'.join(HIERARCHICAL)}, not {args.algo}")
    if args.skills is not None and not Path(args.skills).is_file():
        raise UserError(f"--skills {args.skills}: "
                        f"{'is a directory, not a skills.pt' if Path(args.skills).is_dir() else 'no such file'}")
    learner = learner_config(args.set, args.algo, action_mask=not args.no_action_mask,
                             death_mask=not args.no_death_mask)
    with config_errors(args.set):
        env = SwarmConfig(n_per_team=args.scale, obstacles=args.obstacles, state_mode=args.state, enemy=args.enemy)
        hierarchy = None
        if args.algo in HIERARCHICAL:
            hierarchy = HierarchyConfig(skills=args.skills, interval=args.interval,
                                        fire_interrupt=not args.no_fire_interrupt,
                                        smdp_discount=args.smdp_discount, reward=args.reward,
                                        obstacle_guard=args.obstacle_guard)
        cfg = TrainConfig(algo=args.algo, seed=args.seed, steps=args.steps, num_envs=args.num_envs,
                          eval_every=args.eval_every, eval_episodes=args.eval_episodes, ckpt_every=args.ckpt_every,
                          threads=args.threads, record=not args.no_record, keep_checkpoint=args.keep_checkpoint,
                          env=env, learner=learner, hierarchy=hierarchy)
    table = train(cfg, args.out, progress=not args.no_progress)
    last = table.iloc[-1]
    print(f"{cfg.algo} {args.scale}v{args.scale} seed {args.seed}: {int(last.env_steps)} env steps, "
          f"win rate {last.win_rate:.2f} (best {table.win_rate.max():.2f}); table {args.out}/eval.parquet")
    return 0
