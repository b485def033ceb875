"""robust: h-MADDPG trained against populations of the scripted panel (issue 23), the
project's extension of the paper, kept apart from the replication.

Runs     per left-out panel member m and seed (3 seeds): the skills pretrained against the
         panel without m, and over them h-MADDPG 3v3 trained against that population (`mix:`,
         one member per arena episode, pipeline.env.population) and against a league of it
         (`_league_`: the population and frozen snapshots of the learner,
         pipeline.training.league, a snapshot every tenth of the budget); per seed (5 seeds)
         the skills pretrained against the whole panel, and over them h-MADDPG against the
         panel at 3v3 and the league of the panel at 3v3, 5v5 and 10v10. Everything else is
         train_high's setting.
Consumes nothing from the paper's stages (its own skills).
Writes   as train_high; `robust_policies` exports every learner run as the policies stage
         does, into results/policies/robust/, where the crossplay stage finds them (Tables
         R23 and R24 of results/REPORT.md). Published a part at a time, so not in the
         registry of `make reproduce`: `python -m pipeline reproduce --stages-module
         stages.robust [--runs PATTERN]`.
"""

from __future__ import annotations

import dataclasses

from pipeline.engine import Profile, RunSpec, Stage
from pipeline.env import SCALES
from pipeline.training.config import LeagueConfig
from pipeline.training.pretrain import PretrainConfig

from . import policies
from ._common import PRETRAIN, TRAIN, learner_config, publish_recordings, run_name, skills_config

PANEL = ("heuristic", "pursuit", "evade", "flank", "hold", "swarm")
"""The tactical members of the panel (docs/panel.md); `random` and `idle` test sanity only."""
LOO_SEEDS = 3


def mix(members: tuple[str, ...]) -> str:
    return "mix:" + "+".join(members)


def skills_run(profile: Profile, seed: int, tag: str, enemy: str) -> RunSpec:
    base = PretrainConfig()
    cfg = dataclasses.replace(base, env=dataclasses.replace(base.env, enemy=enemy))
    return STAGE.run(f"skills_{tag}_s{seed}", PRETRAIN, skills_config(profile, cfg), seed)


def population_run(
    profile: Profile,
    seed: int,
    tag: str,
    members: tuple[str, ...],
    scale: int = 3,
    league: bool = False,
    stage: Stage | None = None,
) -> RunSpec:
    """h-MADDPG against `members` (or a league of them) over skills pretrained against them
    (the skills are this stage's runs whichever `stage` the learner run belongs to)."""
    enemy = mix(members)
    config = learner_config(profile, "hmaddpg", scale, env={"enemy": enemy})
    if league:
        config["league"] = LeagueConfig(snapshot_every=max(1, config["steps"] // 10)).to_dict()
    skills = skills_run(profile, seed, tag, enemy)
    name = run_name("hmaddpg", scale, seed, f"league_{tag}" if league else tag)
    return (stage or STAGE).run(name, TRAIN, config, seed, inputs={"skills": skills})


def left_out(m: str) -> tuple[str, ...]:
    return tuple(x for x in PANEL if x != m)


def runs(profile: Profile) -> list[RunSpec]:
    few = profile.seeds[:LOO_SEEDS]
    loo = [
        population_run(profile, seed, f"loo_{m}", left_out(m), league=league)
        for league in (False, True)
        for m in PANEL
        for seed in few
    ]
    panel = [population_run(profile, seed, "panel", PANEL) for seed in few]
    league = [population_run(profile, seed, "panel", PANEL, n, league=True) for n in SCALES for seed in profile.seeds]
    return loo + panel + league


STAGE = Stage("robust", "1", runs, after=publish_recordings, doc=__doc__.splitlines()[0])
POLICIES = policies.exports("robust_policies", (STAGE,))
ALL = [STAGE, POLICIES]
