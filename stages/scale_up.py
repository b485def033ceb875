"""scale_up: swarms past 10 vs 10 (issue 23): h-MADDPG at 20v20 as the paper trains it and
against the league of the panel, beside the expert and random macro references.

Runs     per seed (3 seeds): h-MADDPG 20v20 against the heuristic over the seed's skills
         (pretrain_skills); h-MADDPG 20v20 against the league of the panel over the panel's
         skills (robust); expert and random macros at 20v20 over the seed's skills.
Replay   the paper's 500,000 transitions: a 20v20 ring is about 10 GB as allocated, but
         h-MADDPG writes one row per arena decision, 200,000 in 1M env steps (about 4 GB
         touched), so two jobs fit in 24 GiB.
Consumes the skills of pretrain_skills and robust.
Writes   as train_high; `scale_up_policies` exports every learner run into
         results/policies/scale_up/, where the crossplay stage finds them (Tables R20, R24
         and R26 of results/REPORT.md, figures/scale_up_20v20.png). Published a part at a
         time, as robust is, so not in the registry of `make reproduce`: `python -m pipeline
         reproduce --stages-module stages.scale_up [--runs PATTERN]`.
"""

from __future__ import annotations

from . import policies, pretrain_skills, robust
from ._common import REFERENCES, TRAIN, Profile, RunSpec, Stage, learner_config, publish_recordings, run_name
from .train_high import reference_run

SCALE = 20
SEEDS = 3


def paper_run(profile: Profile, seed: int) -> RunSpec:
    config = learner_config(profile, "hmaddpg", SCALE)
    skills = pretrain_skills.skills_run(profile, seed)
    return STAGE.run(run_name("hmaddpg", SCALE, seed), TRAIN, config, seed, inputs={"skills": skills})


def runs(profile: Profile) -> list[RunSpec]:
    seeds = profile.seeds[:SEEDS]
    league = [robust.population_run(profile, s, "panel", robust.PANEL, SCALE, league=True, stage=STAGE) for s in seeds]
    refs = [reference_run(STAGE, profile, policy, SCALE, s, obstacles=False) for policy in REFERENCES for s in seeds]
    return [paper_run(profile, s) for s in seeds] + league + refs


STAGE = Stage("scale_up", "1", runs, after=publish_recordings, doc=__doc__.splitlines()[0])
ALL = [*robust.ALL, STAGE, policies.exports("scale_up_policies", (STAGE,))]
