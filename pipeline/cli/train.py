"""`python -m pipeline train`: one learner run, resumable.

    python -m pipeline train --algo {iddpg,maddpg} --scale {3,5,10} [--obstacles] --seed S --steps N --out DIR
    python -m pipeline train --algo hmaddpg --scale {3,5,10} [--obstacles] --seed S --steps N \
        --skills PATH/skills.pt [--interval 5] --out DIR

Every flag sets a `TrainConfig` field (`pipeline/cli/flags.py`); `--set KEY=VALUE` sets any
field by its dotted key (`--set env.dt=0.5`, `--set hierarchy.interval=3`), a learner field
also by its bare name (`--set lr_actor=1e-4` is `--set learner.lr_actor=1e-4`).
Running the same command again with the same --out resumes from the last checkpoint.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path

from pipeline.agents.configs import HIERARCHICAL, ON_POLICY, DDPGConfig, PPOConfig
from pipeline.cli.flags import Flag, add_flags, add_set, changes, given
from pipeline.core.device import resolve_device
from pipeline.core.errors import ConfigError, UserError
from pipeline.core.fields import split_set
from pipeline.training.config import LeagueConfig, TrainConfig, train_config

DEFAULTS = TrainConfig()
FLAGS = (
    Flag("algo", required=True),
    Flag("env.n_per_team", "--scale", "UAVs per team (the paper: 3, 5, 10)", required=True),
    Flag("env.obstacles"),
    Flag("seed"),
    Flag("steps"),
    Flag("num_envs"),
    Flag("eval_every"),
    Flag("eval_episodes"),
    Flag("ckpt_every"),
    Flag("threads"),
    Flag("env.state_mode", "--state"),
    Flag(
        "env.enemy",
        "--opponents",
        "blue team: a registered name (default heuristic), mix:NAME+NAME*W (a population: each arena's "
        "episode is flown by one member, drawn by weight) or a policy (as play --enemy takes it)",
    ),
    Flag(
        "learner.action_mask",
        help="let the actors pick unavailable actions (no -inf mask on their logits, paper section 4.4)",
    ),
    Flag(
        "learner.death_mask",
        help="keep dead agents' critic inputs and actor loss (no death masking, paper section 4.4)",
    ),
    Flag("learner.device"),
    Flag("record", help="write no Rerun recordings (an evaluation episode, the curves) after the final evaluation"),
    Flag("keep_checkpoint"),
)
HIERARCHY_FLAGS = (
    Flag(
        "hierarchy.skills",
        help="pretrained skills.pt (`python -m pipeline pretrain`); without it the scripted low level flies the macros",
    ),
    Flag("hierarchy.interval"),
    Flag(
        "hierarchy.fire_interrupt",
        help="a macro runs to the next decision without yielding to Fire (the literal reading)",
    ),
    Flag("hierarchy.smdp_discount"),
    Flag("hierarchy.reward"),
    Flag("hierarchy.obstacle_guard"),
)
TOP = tuple(f.name for f in dataclasses.fields(TrainConfig))
LEARNER = tuple(f.name for f in dataclasses.fields(DDPGConfig))
PPO_FIELDS = tuple(f.name for f in dataclasses.fields(PPOConfig))


def add_arguments(p: argparse.ArgumentParser) -> None:
    add_flags(p, DEFAULTS, FLAGS)
    p.add_argument("--out", required=True, help="run folder (resumed when it holds a checkpoint)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument(
        "--league",
        action="store_true",
        help="train against a league: the --opponents mix and frozen snapshots of the learner "
        "(pipeline/training/league.py; its settings by --set league.KEY=VALUE)",
    )
    add_set(p, "learner.update_every=20 (a learner field also bare: update_every=20)")
    add_flags(p.add_argument_group("hierarchy (--algo hmaddpg)"), DEFAULTS, HIERARCHY_FLAGS)


def _learner_alias(key: str) -> str:
    """A bare learner field of --set names it under `learner.` (`ppo.` for --algo ippo, mappo,
    hmappo: `config_from` moves it)."""
    return f"learner.{key}" if key not in TOP and (key in LEARNER or key in PPO_FIELDS) else key


def _check_bare_keys(items: list[str]) -> None:
    for key, text in split_set(items).items():
        if "." not in key and key not in TOP + LEARNER + PPO_FIELDS:
            raise ConfigError(
                f"--set {key}={text}: unknown key {key!r}: not a TrainConfig field ({', '.join(TOP)}) "
                f"nor a DDPGConfig one ({', '.join(LEARNER)}), which --set takes bare too; "
                f"nested keys are dotted, e.g. env.dt, hierarchy.interval"
            )


def config_from(args: argparse.Namespace) -> TrainConfig:
    """The run's config: the flags given, then --set; a refused value is a UserError naming
    its flag or --set item, raised before anything is written."""
    _check_bare_keys(args.set)
    values, labels = changes(args, DEFAULTS, FLAGS + HIERARCHY_FLAGS, alias=_learner_alias)
    if "env.enemy" in values:  # the policy zoo (torch, pandas) only for a team named: other refusals come at once
        from pipeline.cli.teams import opponents

        opponents(values, labels)
    if args.league and not any(k.startswith("league.") for k in values):
        values["league.snapshot_every"] = LeagueConfig().snapshot_every  # the defaults switched on
        labels["league.snapshot_every"] = "--league"
    if "learner.device" in values:  # the config names the device its numbers come from, never auto
        values["learner.device"] = resolve_device(str(values["learner.device"]).strip(), labels["learner.device"])
    algo = values["algo"]
    if algo in ON_POLICY:  # the masking and device flags set the PPO family's own fields
        values, labels = _to_ppo(values), _to_ppo(labels)
    extra = given(args, DEFAULTS, HIERARCHY_FLAGS)
    if extra and algo not in HIERARCHICAL:
        raise UserError(f"{'/'.join(extra)} is for --algo {'/'.join(HIERARCHICAL)}, not {algo}")
    skills = values.get("hierarchy.skills")
    if isinstance(skills, str) and labels["hierarchy.skills"].startswith("--skills") and not Path(skills).is_file():
        raise UserError(
            f"--skills {skills}: {'is a directory, not a skills.pt' if Path(skills).is_dir() else 'no such file'}"
        )
    return train_config(algo, values, labels)


def _to_ppo(d: dict) -> dict:
    """`learner.KEY` as `ppo.KEY` where the PPO family has that field (its flags, bare --set keys)."""
    return {f"ppo.{k[8:]}" if k.startswith("learner.") and k[8:] in PPO_FIELDS else k: v for k, v in d.items()}


def budget_warning(cfg: TrainConfig) -> str | None:
    """One line saying why a budget this small will show no learning, or None."""
    if cfg.ppo is not None:
        first = cfg.ppo.rollout * cfg.num_envs
        if cfg.steps < first:
            return (
                f"warning: --steps {cfg.steps} ends before the first rollout is full ({cfg.ppo.rollout} steps x "
                f"{cfg.num_envs} arenas, about {first} env steps; --set ppo.rollout=N): the run makes no update"
            )
    starts = cfg.learner.learning_starts if cfg.ppo is None else 0
    if cfg.steps <= starts:
        return (
            f"warning: --steps {cfg.steps} ends before learning starts at {starts} env steps "
            f"(--set learning_starts=N): the run makes no update"
        )
    if cfg.steps < cfg.eval_every:
        return (
            f"warning: --steps {cfg.steps} is under one --eval-every ({cfg.eval_every}): "
            f"the curve has only its first and last evaluations"
        )
    return None


def run(args: argparse.Namespace) -> int:
    cfg = config_from(args)
    # the training loop (torch, pandas, rerun) loads once the config holds: --help and a refused flag answer at once
    import pipeline.zoo  # noqa: F401 - registers the loader of policy:<sha256> teams (league.published, env.enemy)
    from pipeline.training.train import check_run_folder, train

    check_run_folder(cfg, args.out)  # a bad --out is the one line, before any warning
    warning = budget_warning(cfg)
    if warning is not None:
        print(warning, file=sys.stderr)
    table = train(cfg, args.out, progress=not args.no_progress)
    last, n = table.iloc[-1], cfg.env.n_per_team
    print(
        f"{cfg.algo} {n}v{n} seed {cfg.seed}: {int(last.env_steps)} env steps, "
        f"win rate {last.win_rate:.2f} (best {table.win_rate.max():.2f}); table {args.out}/eval.parquet"
    )
    return 0
